"""``fddflight sim run``: fly one closed-loop run of a scenario and write its trace.

    fddflight sim run scenarios/turn.yaml \\
        --point altitude_ft=17750,cas_kt=275,mass_t=62,cg_mac=25 \\
        --disturbance light_turbulence --fault jam_turn_left \\
        --out trace.parquet

``--eta NAME|FILE`` flies a tuned detector instead of the scenario's ``fdd.evaluation``:
a label of the results folder ``--results`` (default ``results/<scenario name>``):
``nominal``, ``min_cdt``, ``fast/min_cdt`` of a named tuning, or a tuning JSON file;
its ``J_th`` is the tuning's, so the trace's ``alarm`` column is that detector's.

Axes left out of ``--point`` take the scenario's reference values; ``--fault``
implies its maneuver; the seed defaults to the one the campaign would derive for
the same inputs, so the trace equals the campaign's. The trace is a Parquet file
(zstd) with the columns of ``docs/store.md`` and the run's inputs, trim and status
as key-value metadata; it is written to a temporary name and renamed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fddflight.cli import UserError, plain


def register(subparsers) -> None:
    sim = subparsers.add_parser("sim", help="fly single closed-loop runs")
    sub = sim.add_subparsers(dest="command", required=True)
    run = sub.add_parser(
        "run",
        help="fly one run of a scenario and write its trace",
        description=plain(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    run.add_argument("scenario", type=Path, help="scenario YAML file")
    run.add_argument(
        "--point",
        default="",
        help="envelope point, e.g. altitude_ft=17750,cas_kt=275,mass_t=62,cg_mac=25",
    )
    run.add_argument("--maneuver", help="maneuver id (default: the fault's, else the first)")
    run.add_argument("--disturbance", help="disturbance id (default: the first)")
    run.add_argument("--fault", help="fault id (default: none, a fault-free run)")
    run.add_argument("--seed", type=int, help="run seed (default: derived as in a campaign)")
    run.add_argument(
        "--eta",
        metavar="NAME|FILE",
        help="fly this tuned detector: an eta label of --results (nominal, min_cdt, "
        "TUNING/min_cdt) or a tuning JSON file (default: the scenario's fdd section)",
    )
    run.add_argument(
        "--results",
        type=Path,
        metavar="DIR",
        help="results folder whose tunings --eta names (default results/<scenario name>)",
    )
    run.add_argument("--out", type=Path, default=Path("trace.parquet"), help="output Parquet file")
    run.set_defaults(handler=_run)


def _parse_point(text: str, reference, aircraft: str):
    from pydantic import ValidationError

    from fddflight.scenario import ENVELOPE_AXES, EnvelopePoint
    from fddflight.scenario.aircraft import load_limits

    values = reference.model_dump()
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or key not in ENVELOPE_AXES:
            raise UserError(
                f"--point: {item!r}: expected AXIS=VALUE with AXIS one of "
                f"{', '.join(ENVELOPE_AXES)}"
            )
        try:
            values[key] = float(value)
        except ValueError:
            raise UserError(f"--point: {key}: {value!r} is not a number") from None
    limits = load_limits(aircraft)
    for key in ENVELOPE_AXES:
        if (msg := limits.violation(key, values[key])) is not None:
            raise UserError(f"--point: {key}: {msg}")
    try:
        return EnvelopePoint(**values)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise UserError(f"--point: {'.'.join(map(str, err['loc']))}: {err['msg']}") from None


def _pick(items, wanted: str | None, option: str):
    if wanted is None:
        return items[0]
    for item in items:
        if item.id == wanted:
            return item
    raise UserError(f"{option}: unknown id {wanted!r} (known: {', '.join(i.id for i in items)})")


def resolve_run(args):
    """The scenario and the :class:`~fddflight.scenario.RunSpec` that ``args`` name.

    Raises :class:`UserError` for a bad scenario, point or id; simulates nothing.
    """
    from fddflight.execution.expand import make_run
    from fddflight.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        raise UserError(str(exc)) from None
    point = _parse_point(args.point, scenario.reference, scenario.aircraft)
    fault = None if args.fault in (None, "none") else _pick(scenario.faults, args.fault, "--fault")
    maneuver_id = args.maneuver or (fault.maneuver if fault is not None else None)
    maneuver = _pick(scenario.maneuvers, maneuver_id, "--maneuver")
    disturbance = _pick(scenario.disturbances, args.disturbance, "--disturbance")
    run = make_run(scenario, point, maneuver, disturbance, fault)
    if args.seed is not None:
        run = run.model_copy(update={"seed": args.seed})
    return scenario, run


def resolve_fdd(args, scenario):
    """``(fdd config, what it is)`` to fly: the scenario's, or ``--eta``'s with its J_th."""
    if args.eta is None:
        return scenario.fdd, "the scenario's fdd section"
    from fddflight.cli.export import resolve_eta
    from fddflight.evidence.detector import fdd_with_eta

    root = args.results or Path("results") / scenario.name
    is_file = args.eta.endswith(".json") or Path(args.eta).is_file()
    if not is_file and not (root / "manifest.json").is_file():
        raise UserError(
            f"--eta {args.eta}: {root} is not a results folder of scenario {scenario.name!r} "
            "(give --results DIR or a tuning JSON file)"
        )
    label, eta, j_th, source = resolve_eta(root, args.eta, scenario)
    try:
        fdd = fdd_with_eta(scenario.fdd, eta, j_th)
    except ValueError as exc:
        raise UserError(f"--eta {args.eta}: {exc}") from None
    thr = "no J_th (theta only)" if j_th is None else f"J_th {j_th:.6g}"
    return fdd, f"eta {label} from {source}, {thr}"


def _run(args) -> int:
    from fddflight.execution.single import fly_and_write, run_line
    from fddflight.plant.sim import RunStatus
    from fddflight.scenario.naming import run_name

    scenario, run = resolve_run(args)
    fdd, what = resolve_fdd(args, scenario)
    result = fly_and_write(run, fdd, args.out)
    info = {
        **run.point.model_dump(),
        "maneuver_id": run.maneuver.id,
        "disturbance_id": run.disturbance.id,
        "fault_id": None if run.fault is None else run.fault.id,
    }
    print(run_line(run, result, args.out))
    print(f"  run: {run_name(info)}; detector: {what}")
    return 0 if result.status is RunStatus.OK else 1
