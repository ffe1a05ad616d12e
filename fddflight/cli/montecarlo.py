"""``fddflight montecarlo DIR``: statistical verification by Monte Carlo draws.

Runs on a campaign's results folder: flies the scenario's ``montecarlo`` draws (new
turbulence seed, sensor noise and gust per draw, at the grid or Latin hypercube
points) into ``DIR/montecarlo/`` (resumable: rerun to continue, or after adding
draws), evaluates the nominal and every tuned eta with its grid threshold on the
stored draws, and writes estimates with confidence bounds (``estimates.json``,
``estimates.csv``, ``estimates.parquet``, ``draws.parquet``); then compacts the new
draws' traces and records into parts, as a campaign does after the stage.

Exit codes: 0 done; 1 done, but its store could not be compacted after (one line);
2 bad input (not a results folder, no montecarlo section, no grid runs for J_th, a
folder in use); 3 a full disk; 130 Ctrl-C (finished draws are kept).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from fddflight.cli import UserError, compacted_after, fake_plant, plain, positive_int


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "montecarlo",
        help="false-alarm and missed-detection probabilities with confidence bounds",
        description=plain(__doc__.split("\n\n")[1].replace("\n", " ")),
    )
    parser.add_argument("dir", metavar="DIR", help="a campaign's results folder")
    parser.add_argument(
        "--scenario",
        metavar="FILE",
        help="use this scenario file's montecarlo section (it must simulate what DIR holds); "
        "default: the scenario in DIR/manifest.json",
    )
    parser.add_argument(
        "--jobs", type=positive_int, metavar="N", help="parallel simulations (default: all cores)"
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS|local",
        help="simulate on a Dask cluster (a scheduler address, or 'local')",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress and no summary")
    parser.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from fddflight.montecarlo.stage import MonteCarloError, headline, run_montecarlo
    from fddflight.scenario import ScenarioError, load_scenario
    from fddflight.store import StoreError, location

    fake = fake_plant()
    try:
        scenario = load_scenario(args.scenario) if args.scenario else None
        result = run_montecarlo(
            args.dir,
            scenario=scenario,
            jobs=args.jobs,
            scheduler=args.scheduler,
            quiet=args.quiet,
            simulate=fake,
        )
    except (MonteCarloError, ScenarioError, StoreError) as exc:
        raise UserError(str(exc)) from None
    if not args.quiet:
        print(headline(result))
        print(f"written: {result.paths['estimates_csv']}", file=sys.stderr)
    return compacted_after("montecarlo", location(args.dir))
