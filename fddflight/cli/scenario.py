"""``fddflight scenario check FILE...`` and ``fddflight scenario schema [--out FILE]``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``scenario`` command group."""
    parser = subparsers.add_parser(
        "scenario", help="validate scenario files, export their JSON Schema"
    )
    commands = parser.add_subparsers(dest="command", required=True)

    check = commands.add_parser(
        "check",
        help="validate scenario files and print what they expand to",
        description="Validate scenario files (base chains resolved). Prints a summary per "
        "file, with its store key (results of another key are refused in the same folder; "
        "campaign status shows the folder's); on the first invalid file prints one line "
        "FILE: field.path: message and exits with 2. Writes nothing.",
    )
    check.add_argument("files", nargs="+", metavar="FILE", help="scenario YAML file")
    check.set_defaults(handler=_check)

    schema = commands.add_parser(
        "schema",
        help="print the JSON Schema of scenario files (for editors)",
        description="Print the JSON Schema (draft 2020-12) of scenario files, or write it "
        "to --out. Standard keywords only; a file with base: is checked as an overlay "
        "(keys may be left to the base).",
    )
    schema.add_argument("--out", metavar="FILE", help="write to FILE instead of stdout")
    schema.add_argument(
        "--aircraft",
        metavar="NAME",
        help="bound the envelope by this aircraft's limits.yaml (default: the widest "
        "limits of every known aircraft)",
    )
    schema.set_defaults(handler=_schema)


def _check(args: argparse.Namespace) -> int:
    from fddflight.cli import UserError
    from fddflight.execution.expand import campaign_identity
    from fddflight.scenario import ScenarioError, load_scenario

    summaries = []
    for file in args.files:  # validate all before printing: stdout stays empty on error
        try:
            scenario = load_scenario(file)
        except ScenarioError as exc:
            raise UserError(str(exc)) from None
        summaries.append(_summary(file, scenario, campaign_identity(scenario)[2]))
    print("\n".join(summaries))
    return 0


def _summary(file: str, scenario, store_key: str) -> str:  # noqa: ANN001
    """The summary of one file; ``store_key`` is what its results folder is keyed by
    (the value ``campaign status`` shows: same key, same simulations)."""
    c = scenario.run_counts()
    plan = scenario.sampling.plan
    return (
        f"{file}: ok: scenario {scenario.name!r} (store key {store_key[:12]}), "
        f"aircraft {scenario.aircraft}\n"
        f"  {c['points']} points ({plan}) x {c['maneuvers']} maneuvers x "
        f"{c['disturbances']} disturbances, {c['faults']} faults\n"
        f"  {c['runs']} runs: {c['fault_free_runs']} fault-free + {c['fault_runs']} with a fault, "
        f"{scenario.sim.duration_s:g} s each at dt {scenario.sim.dt_s:.6g} s\n"
        f"  stages: {', '.join(scenario.stages)}"
    )


def _schema(args: argparse.Namespace) -> int:
    from fddflight.cli import UserError
    from fddflight.scenario import export_json_schema
    from fddflight.scenario.aircraft import AircraftLimitsError, AircraftNotFoundError

    try:
        schema = export_json_schema(aircraft=args.aircraft)
    except (AircraftLimitsError, AircraftNotFoundError) as exc:
        raise UserError(f"--aircraft: {exc}") from None
    text = json.dumps(schema, indent=2, sort_keys=False) + "\n"
    if args.out is None:
        sys.stdout.write(text)
        return 0
    from fddflight.store import atomic_write_bytes

    out = Path(args.out)
    if out.is_dir():
        raise UserError(f"{out}: is a directory")
    if not out.parent.is_dir():
        raise UserError(f"{out}: directory {out.parent} does not exist")
    try:  # temporary file + rename: never a half-written schema; mode from the umask
        atomic_write_bytes(out, text.encode("utf-8"))
    except OSError as exc:
        raise UserError(f"{out}: cannot write: {exc.strerror}") from None
    print(f"wrote {out}")
    return 0
