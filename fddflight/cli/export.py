"""``fddflight export DIR --eta NAME``: the tuned detector as JSON and as a C function.

Writes ``detector.json`` (the discrete residual filter, the Narendra recursion, eta,
J_th, where they came from) and ``<prefix>.h`` / ``<prefix>.c`` (plain C99: a state
struct, ``<prefix>_init(&s, y0, u0)``, ``<prefix>_step(&s, y, u) -> {r, theta,
alarm}``) into ``--out`` (default ``DIR/export/<NAME>/``). See
``fddflight.fdd.export`` for the recursion.

NAME is ``nominal`` (the scenario's ``fdd.evaluation``), a tuning result by its eta
label (``min_cdt``: ``DIR/tuning/min_cdt.json``; ``fast/min_cdt``: the named tuning
``DIR/tunings/fast/min_cdt.json``; labels as ``fddflight.evidence.discover_etas``) or a
JSON file with an ``eta`` mapping
(``alpha, beta, gamma[, a]``). J_th is the tuning stage's, ``(1 + eps) J_f`` on the
grid (the file's ``criteria.J_th``, or its top-level ``J_th``; for ``nominal``
without ``tuning/nominal.json`` the scenario's fixed ``fdd.threshold``), or
``--threshold``.

Exit codes: 0 written; 2 bad input (not a results folder, unknown NAME, a file
without eta or J_th, a bad prefix), nothing written.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fddflight.cli import UserError, plain

if TYPE_CHECKING:
    from fddflight.store import Location

#: where the tuning stage writes its per-problem results, relative to the results folder


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "export",
        help="write a tuned detector as JSON and as a dependency-free C99 function",
        description=plain(__doc__.split("\n\n")[1].replace("\n", " ")),
    )
    parser.add_argument("dir", metavar="DIR", help="results folder of a campaign")
    parser.add_argument(
        "--eta",
        required=True,
        metavar="NAME|FILE",
        help="'nominal', a tuning result (min_crb, min_cdt, ...: DIR/tuning/NAME.json; "
        "TUNING/min_cdt: a named tuning's DIR/tunings/TUNING/min_cdt.json) or a JSON file "
        "with an 'eta' mapping",
    )
    parser.add_argument(
        "--threshold", type=float, metavar="J_TH", help="J_th to use instead of the tuned one"
    )
    parser.add_argument("--out", metavar="OUTDIR", help="output folder (default DIR/export/NAME)")
    parser.add_argument(
        "--prefix",
        default="fdd_detector",
        help="C prefix of the names and files (default fdd_detector)",
    )
    parser.set_defaults(handler=_export)


def _read_json(path: Location) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UserError(f"{path}: cannot read JSON: {exc}") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: not a JSON object")
    return data


def _eta_of(data: dict[str, Any], path: Location) -> dict[str, float | None]:
    """``{alpha, beta, gamma, a}`` of a tuning document (``gamma_1ps``/``a_1ps`` accepted)."""
    eta = data.get("eta")
    if not isinstance(eta, dict):
        raise UserError(f"{path}: eta: missing (an 'eta' mapping with alpha, beta, gamma)")
    eta = dict(eta)
    for long, short in (("gamma_1ps", "gamma"), ("a_1ps", "a")):
        if long in eta and short not in eta:
            eta[short] = eta.pop(long)
    out: dict[str, float | None] = {}
    for key in ("alpha", "beta", "gamma", "a"):
        value = eta.get(key)
        if value is None and key == "a":
            out[key] = None
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UserError(f"{path}: eta.{key}: expected a number, got {value!r}")
        out[key] = float(value)
    return out


def _threshold_of(data: dict[str, Any]) -> float | None:
    crit = data.get("criteria")
    value = crit.get("J_th") if isinstance(crit, dict) else data.get("J_th")
    return None if value is None else float(value)


def resolve_eta(
    root: Location, name: str, scenario: Any
) -> tuple[str, dict[str, Any], float | None, str]:
    """``(label, eta, J_th, source)`` for ``--eta NAME`` on results folder ``root``.

    ``NAME`` is a label of :func:`fddflight.evidence.discover_etas` (``nominal``,
    ``min_cdt``, ``fast/min_cdt`` of a named tuning) or a JSON file. ``J_th`` is the
    tuning stage's (``criteria.J_th`` of the file), the scenario's fixed threshold for
    ``nominal`` without a tuning file, or None; ``source`` says where the eta came from.
    """
    from fddflight.evidence import discover_etas

    as_file = Path(name)
    if name.endswith(".json") or (as_file.is_file() and name != "nominal"):
        data = _read_json(as_file)
        return as_file.stem, _eta_of(data, as_file), _threshold_of(data), str(as_file)
    etas = discover_etas(root, scenario)
    for c in etas:
        if c.label != name:
            continue
        if c.source.endswith(".json"):
            path = root / c.source
            data = _read_json(path)
            return name, _eta_of(data, path), _threshold_of(data), str(path)
        return name, c.as_dict(), c.threshold, "fdd.evaluation of the scenario"
    have = [c.label for c in etas]
    raise UserError(
        f"{root}: no tuning result {name!r} (nor a .json file); have: "
        f"{', '.join(have)}" + ("" if len(have) > 1 else " (run fddflight tune first)")
    )


def build_exported_detector(scenario: Any, eta: dict[str, Any], threshold: float) -> Any:
    """The campaign's online detector for the scenario with ``eta`` and ``J_th``.

    Goes through the scenario's FDD model (validated,
    :func:`fddflight.evidence.detector.fdd_with_eta`) and the campaign's detector
    builder, so the exported coefficients are those a campaign run would fly.
    """
    from fddflight.evidence.detector import build_detector, fdd_with_eta

    try:
        config = fdd_with_eta(scenario.fdd, eta, threshold)
    except ValueError as exc:
        raise UserError(f"eta: {exc}") from None
    return build_detector(config, scenario.sim.dt_s)


def _export(args: argparse.Namespace) -> int:
    from fddflight.fdd.export import detector_document, export_files
    from fddflight.store import Store, StoreError, atomic_write_bytes, location

    root = location(args.dir)  # a folder or an object-store prefix; the export goes below it
    try:
        store = Store.open(root)
        scenario = store.scenario()
    except StoreError as exc:
        raise UserError(str(exc)) from None
    label, eta, j_th, source = resolve_eta(root, args.eta, scenario)
    if args.threshold is not None:
        j_th, thr_source = args.threshold, "--threshold"
    else:
        thr_source = (
            f"{source} (criteria.J_th)"
            if source.endswith(".json")
            else "fdd.threshold of the scenario"
        )
    if j_th is not None and not (math.isfinite(j_th) and j_th > 0):
        raise UserError(f"--eta {args.eta}: J_th must be a finite number > 0, got {j_th!r}")
    if j_th is None:
        raise UserError(
            f"--eta {args.eta}: no J_th ({source} has none: the scenario's threshold is "
            "derived by tuning); run `fddflight tune` first or give --threshold"
        )
    detector = build_exported_detector(scenario, eta, j_th)
    meta = {
        "results": str(root),
        "scenario": scenario.name,
        "store_key": store.scenario_hash,
        "eta_name": label,
        "eta_source": source,
        "threshold_source": thr_source,
        "eta": eta,
    }
    try:
        doc = detector_document(
            detector.residual, detector.narendra, detector.threshold, source=meta
        )
        files = export_files(doc, args.prefix)
    except ValueError as exc:
        raise UserError(f"export: {exc}") from None
    out = location(args.out) if args.out else root / "export" / label
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            atomic_write_bytes(out / name, text.encode("utf-8"))
    except OSError as exc:
        raise UserError(f"{out}: cannot write: {exc.strerror or exc}") from None
    print(
        f"{out}: detector {label!r} (alpha {eta['alpha']:.4g}, beta {eta['beta']:.4g}, gamma "
        f"{eta['gamma']:.4g}, J_th {j_th:.6g}): {', '.join(files)}"
    )
    return 0
