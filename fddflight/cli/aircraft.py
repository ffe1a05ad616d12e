"""``fddflight aircraft check NAME [--scenario FILE]``: is an aircraft folder ready to fly?

Runs the checks of docs/aircraft.md (:func:`fddflight.plant.check.check_aircraft`) at
the corners and the reference of a scenario that flies the aircraft: ``--scenario``,
else the first ``scenarios/*.yaml`` that names it. Prints one line per check; exits 1
when one fails, 2 on bad input.
"""

from __future__ import annotations

import argparse
from pathlib import Path

#: where scenarios naming an aircraft are looked for when --scenario is not given
SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``aircraft`` command group."""
    parser = subparsers.add_parser("aircraft", help="check an aircraft data folder")
    commands = parser.add_subparsers(dest="command", required=True)
    check = commands.add_parser(
        "check",
        help="load, redirect, trim at the envelope corners, fly a 30 deg turn",
        description="Check aircraft folder NAME (aircraft/NAME/ or on "
        "$FDDFLIGHT_AIRCRAFT_PATH): the model loads, the pitch channel is redirected, the "
        "gear is up after trim, it trims at the corners of the scenario's envelope, and a "
        "30 deg turn each way holds altitude and matches JSBSim's turn trim.",
    )
    check.add_argument("name", metavar="NAME", help="aircraft folder name")
    check.add_argument(
        "--scenario",
        type=Path,
        help="scenario whose envelope corners and reference to use "
        "(default: the first scenarios/*.yaml naming NAME)",
    )
    check.set_defaults(handler=_check)


def _scenario_for(name: str, path: Path | None):
    from fddflight.cli import UserError
    from fddflight.scenario import ScenarioError, load_scenario

    candidates = [path] if path is not None else sorted(SCENARIO_DIR.glob("*.yaml"))
    for file in candidates:
        try:
            scenario = load_scenario(file)
        except ScenarioError as exc:
            if path is not None:
                raise UserError(str(exc)) from None
            continue
        if scenario.aircraft == name:
            return scenario
        if path is not None:
            raise UserError(f"{path}: aircraft: names {scenario.aircraft!r}, not {name!r}")
    raise UserError(
        f"no scenario in {SCENARIO_DIR} flies {name!r}: pass --scenario FILE with aircraft: {name}"
    )


def _check(args: argparse.Namespace) -> int:
    from fddflight.cli import UserError
    from fddflight.plant.check import CHECKS, check_aircraft
    from fddflight.scenario.aircraft import aircraft_dir

    try:
        folder = aircraft_dir(args.name)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    scenario = _scenario_for(args.name, args.scenario)
    from fddflight.scenario import CornersSampling, sample_points

    corners = sample_points(scenario.envelope, CornersSampling(), scenario.seed)
    print(f"aircraft {args.name} ({folder}), envelope of scenario {scenario.name!r}")
    items = check_aircraft(args.name, scenario.reference, corners)
    for item in items:
        print(f"  {'ok  ' if item.ok else 'FAIL'} {item.name}: {item.detail}")
    ok = all(i.ok for i in items) and len(items) == CHECKS
    print(f"{args.name}: {'ready to fly' if ok else 'not ready'}")
    return 0 if ok else 1
