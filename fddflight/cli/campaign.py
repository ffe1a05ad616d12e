"""``fddflight campaign run FILE`` and ``fddflight campaign status DIR``.

Exit codes of ``run``: 0 every run ok; 1 some run failed, diverged, did not trim, is
missing or a later stage failed (they are listed); 2 bad input (invalid scenario, a
store of another scenario without ``--restart``, a folder in use); 130 Ctrl-C
(finished runs are kept: rerun the same command to resume).

``status``: 0 the store is complete (every expected run has a record and none is an
``error``, and every trace matches its record's checksum), 1 it is not (damaged runs
are named: run id and flight condition), 2 it is not a results folder.

``verify``: checks every record and trace of a store (size, XXH3 checksum, Parquet page
checksums); 0 all intact, 1 some damaged (each named), 2 not a results folder.

A full disk (or a read-only filesystem) stops any command at once with one line
naming the folder and the space needed, exit code 3 (see ``fddflight.cli.main``).

Testing hook: with ``FDDFLIGHT_FAKE_PLANT`` set (JSON options of
:class:`fddflight.execution.fake.FakePlant`, or ``1``), ``run`` flies the fake plant
instead of JSBSim.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from fddflight.cli import UserError, fake_plant, positive_int


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "campaign", help="run a scenario's campaign into a results folder; show its status"
    )
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser(
        "run",
        help="simulate every run of a scenario (resumable), then its later stages",
        description="Simulate every run of FILE into results/<name>/ (or --out), skipping "
        "runs already finished there; then run the scenario's later stages.",
    )
    run.add_argument("file", metavar="FILE", help="scenario YAML file")
    run.add_argument(
        "--out",
        metavar="DIR|URL",
        help="results folder (default results/<name>), or a prefix on an object store, "
        "e.g. s3://bucket/prefix (stages simulate and tune; credentials and endpoint from "
        "AWS_* / FSSPEC_S3_* variables)",
    )
    run.add_argument(
        "--jobs", type=positive_int, metavar="N", help="worker processes (default: all cores)"
    )
    run.add_argument(
        "--scheduler",
        metavar="ADDRESS|local",
        help="run on a Dask cluster: a scheduler address (workers must share the results "
        "folder's filesystem, or --out is an s3:// URL they reach), or 'local' to start a "
        "local Dask cluster of --jobs workers",
    )
    run.add_argument(
        "--batch-size",
        type=positive_int,
        metavar="N",
        help="Dask only: runs per Dask task (default: enough batches to keep every worker "
        "busy, at most 100)",
    )
    run.add_argument(
        "--restart",
        action="store_true",
        help="start afresh: move an existing results folder aside (to <DIR>.old-<time>)",
    )
    run.add_argument(
        "--stages",
        metavar="LIST",
        type=_stage_list,
        help="comma-separated stages to run, e.g. simulate,tune or report (default: the "
        "scenario's stages); each runs only if out of date (its inputs changed since its "
        "output was written), and the summary says what was skipped and why",
    )
    run.add_argument(
        "--force", action="store_true", help="rerun the selected later stages even if up to date"
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    run.set_defaults(handler=_run)

    status = sub.add_parser(
        "status",
        help="what a results folder holds: runs done, failed, missing",
        description="Count the runs of a results folder per status, list the failed ones, "
        "tell whether it is complete, and rebuild runs.parquet from the run records.",
    )
    status.add_argument("dir", metavar="DIR", help="results folder (or an s3:// URL)")
    status.add_argument("--json", action="store_true", help="machine-readable output")
    status.set_defaults(handler=_status)

    verify = sub.add_parser(
        "verify",
        help="check every trace of a results folder against its record's checksum",
        description="Read every record and trace of DIR and check the trace's size, "
        "checksum and Parquet page checksums; name each damaged run (id and flight "
        "condition). A damaged run is re-simulated by the next `campaign run`.",
    )
    verify.add_argument("dir", metavar="DIR", help="results folder (or a worstcase/ or clf/ store)")
    verify.add_argument("--json", action="store_true", help="machine-readable output")
    verify.set_defaults(handler=_verify)


def _stage_list(text: str) -> tuple[str, ...]:
    # the scenario's names (equal to the pipeline's, tests/test_campaign.py): parsing
    # must not import the pipeline, which _run's early forkserver start is there to hide
    from fddflight.scenario import STAGES as known

    names = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [n for n in names if n not in known]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f"unknown stage(s) {', '.join(bad) or repr(text)}; known: {', '.join(known)}"
        )
    return names


def _run(args: argparse.Namespace) -> int:
    if args.scheduler is None and Path(args.file).is_file():
        # local workers: their forkserver imports its preload on the other core while
        # this process imports the pipeline (about 0.6 s sooner to the first run); a
        # scenario that then fails to load costs that preload's CPU, nothing else
        from fddflight.execution.context import campaign_context

        campaign_context()
    from fddflight.execution.executor import ExecutorError
    from fddflight.execution.expand import ExpansionError
    from fddflight.pipeline import run_pipeline
    from fddflight.scenario.loader import ScenarioError
    from fddflight.store import StoreError

    fake = fake_plant()
    try:
        summary = run_pipeline(
            args.file,
            out_dir=args.out,
            jobs=args.jobs,
            scheduler=args.scheduler,
            batch_size=args.batch_size,
            restart=args.restart,
            quiet=args.quiet,
            simulate=fake,
            only=args.stages,
            force=args.force,
        )
    except (ScenarioError, StoreError, ExpansionError, ExecutorError) as exc:
        raise UserError(str(exc)) from None
    if summary.moved_aside is not None and not args.quiet:
        print(f"previous results moved to {summary.moved_aside}", file=sys.stderr)
    code = summary.exit_code()
    if code == 130:
        print(
            "fddflight: interrupted; finished runs are kept, rerun the same command to resume",
            file=sys.stderr,
        )
    return code


def _status(args: argparse.Namespace) -> int:
    from fddflight.campaign.status import campaign_status
    from fddflight.store import StoreError

    try:
        status = campaign_status(args.dir)
    except StoreError as exc:
        raise UserError(str(exc)) from None
    print(json.dumps(status.as_dict(), indent=2) if args.json else status.format())
    return 0 if status.complete else 1


def _verify(args: argparse.Namespace) -> int:
    from fddflight.store import Store, StoreError, location
    from fddflight.store.records import record_files

    root = location(args.dir)
    try:
        store = Store.open(root)
    except StoreError as exc:
        if not (root / "runs").is_dir():
            raise UserError(str(exc)) from None
        store = Store(root, {})  # a search store (worstcase/, clf/) may have no manifest
    n = len(record_files(root))
    intact, damaged = 0, []
    for _, _, bad in store.checked():  # counts and the damaged runs only
        if bad is None:
            intact += 1
        else:
            damaged.append(bad)
    if args.json:
        out = {
            "dir": str(root),
            "records": n,
            "intact": intact,
            "damaged": [
                {"run_id": b.run_id, "reason": b.reason, "label": b.describe()} for b in damaged
            ],
        }
        print(json.dumps(out, indent=2))
    else:
        print(f"{root}: {n} record(s), {intact} intact, {len(damaged)} damaged")
        for b in damaged:
            print(f"  {b.describe()}")
        if damaged:
            print("  rerun `fddflight campaign run` to re-simulate them")
    return 1 if damaged else 0
