"""``fddflight worstcase DIR``: worst case over the continuous envelope (Table 2).

Runs on a finished campaign's results folder: for the nominal eta and every tuned eta
in ``DIR/tuning/*.json`` (or only those given with ``--eta``), a differential evolution
over the continuous envelope and the maneuver / fault / disturbance sets maximises
``J_f``, minimises ``J_d`` and maximises the detection time, with new simulations into
``DIR/worstcase/`` (resumable: rerun the same command to continue or to reuse them).
Writes ``DIR/worstcase/table2.md``, ``table2.csv`` and ``points.parquet``; prints Table 2.
Then compacts ``DIR/worstcase/``'s new runs into parts, as a campaign does after the stage.

Exit codes: 0 done; 1 done, but its store could not be compacted after (one line);
2 bad input (not a results folder, no finished runs, a bad eta file, a folder in use);
3 a full disk; 130 Ctrl-C (finished simulations are kept).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from fddflight.cli import UserError, compacted_after, fake_plant, plain, positive_int


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "worstcase",
        help="worst case over the continuous envelope for the nominal and tuned etas (Table 2)",
        description=plain(__doc__.split("\n\n")[1].replace("\n", " ")),
    )
    parser.add_argument(
        "dir", metavar="DIR", help="a campaign's results folder (or its s3://bucket/prefix)"
    )
    parser.add_argument(
        "--eta",
        action="append",
        metavar="FILE|nominal",
        help="search only this eta: 'nominal' or a JSON file with an 'eta' mapping "
        "(alpha, beta, gamma[, a]); repeatable. Default: nominal and every DIR/tuning/*.json",
    )
    parser.add_argument(
        "--jobs", type=positive_int, metavar="N", help="parallel simulations (default: all cores)"
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS|local",
        help="simulate on a Dask cluster (a scheduler address, or 'local')",
    )
    parser.add_argument("--maxiter", type=positive_int, help="override worstcase.maxiter")
    parser.add_argument("--popsize", type=positive_int, help="override worstcase.popsize")
    parser.add_argument(
        "--no-refine", action="store_true", help="skip the local refinement of the best point"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress and no table")
    parser.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from fddflight.evidence import EvidenceError
    from fddflight.scenario import ScenarioError
    from fddflight.store import StoreError, location
    from fddflight.worstcase import run_worstcase, scenario_of_store

    fake = fake_plant()
    try:
        scenario = scenario_of_store(location(args.dir))
        options = scenario.worstcase_options
        update = {}
        if args.maxiter:
            update["maxiter"] = args.maxiter
        if args.popsize:
            update["popsize"] = args.popsize
        if args.no_refine:
            update["refine"] = False
        if update:
            options = options.model_validate({**options.model_dump(), **update})
        result = run_worstcase(
            args.dir,
            scenario=scenario,
            etas=args.eta,
            jobs=args.jobs,
            scheduler=args.scheduler,
            quiet=args.quiet,
            simulate=fake,
            options=options,
        )
    except (EvidenceError, ScenarioError, StoreError) as exc:
        raise UserError(str(exc)) from None
    if not args.quiet:
        print(location(result.paths["table2_md"]).read_text(), end="")
        print(f"written: {result.paths['table2_md']}, {result.paths['points']}", file=sys.stderr)
    return compacted_after("worstcase", location(args.dir))
