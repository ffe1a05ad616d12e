"""``fddflight campaign run FILE`` and ``fddflight campaign status DIR``.

Exit codes of ``run``: 0 every run ok; 1 some run failed, diverged, did not trim, is
missing or a later stage failed (they are listed); 2 bad input (invalid scenario, a
store of another scenario without ``--restart``, a folder in use); 130 Ctrl-C
(finished runs are kept: rerun the same command to resume).

``status``: 0 the store is complete (every expected run has a record and none is an
``error``), 1 it is not, 2 it is not a results folder.

Testing hook: with ``FDDFLIGHT_FAKE_PLANT`` set (JSON options of
:class:`fddflight.campaign.fake.FakePlant`, or ``1``), ``run`` flies the fake plant
instead of JSBSim.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from fddflight.cli import UserError, positive_int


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
    run.add_argument("--out", metavar="DIR", help="results folder (default results/<name>)")
    run.add_argument(
        "--jobs", type=positive_int, metavar="N", help="worker processes (default: all cores)"
    )
    run.add_argument(
        "--scheduler",
        metavar="ADDRESS|local",
        help="run on a Dask cluster: a scheduler address (workers must share the results "
        "folder's filesystem), or 'local' to start a local Dask cluster of --jobs workers",
    )
    run.add_argument(
        "--restart",
        action="store_true",
        help="start afresh: move an existing results folder aside (to <DIR>.old-<time>)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    run.set_defaults(handler=_run)

    status = sub.add_parser(
        "status",
        help="what a results folder holds: runs done, failed, missing",
        description="Count the runs of a results folder per status, list the failed ones, "
        "tell whether it is complete, and rebuild runs.parquet from the run records.",
    )
    status.add_argument("dir", metavar="DIR", help="results folder")
    status.add_argument("--json", action="store_true", help="machine-readable output")
    status.set_defaults(handler=_status)


def _run(args: argparse.Namespace) -> int:
    from fddflight.campaign.executor import ExecutorError
    from fddflight.campaign.expand import ExpansionError
    from fddflight.campaign.fake import from_env
    from fddflight.campaign.runner import run_campaign
    from fddflight.scenario.loader import ScenarioError
    from fddflight.store import StoreError

    try:
        fake = from_env()
    except (ValueError, TypeError) as exc:
        raise UserError(f"FDDFLIGHT_FAKE_PLANT: {exc}") from None
    try:
        summary = run_campaign(
            args.file,
            out_dir=args.out,
            jobs=args.jobs,
            scheduler=args.scheduler,
            restart=args.restart,
            quiet=args.quiet,
            simulate=fake,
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
    from fddflight.store import Store, StoreError

    try:
        store = Store.open(args.dir)
    except StoreError as exc:
        raise UserError(str(exc)) from None
    rebuilt = True
    try:
        with store.locked():
            store.clean_temp()
            from fddflight.campaign.summary import METRIC_TYPES

            store.consolidate(types=METRIC_TYPES)
    except StoreError:
        rebuilt = False  # a campaign is writing it right now: count, do not rewrite
    st = store.status()
    last = store.manifest.get("last_campaign") or {}
    if args.json:
        out = {
            "dir": str(store.root),
            "name": st.name,
            "scenario_hash": st.scenario_hash,
            "expected": st.expected,
            "done": st.done,
            "counts": st.counts,
            "missing": st.missing,
            "invalid": st.invalid,
            "complete": st.complete,
            "failed": st.failed_ids,
            "runs_parquet_rebuilt": rebuilt,
            "created": store.manifest.get("created"),
            "updated": store.manifest.get("updated"),
            "stages": last.get("stages"),
        }
        print(json.dumps(out, indent=2))
        return 0 if st.complete else 1
    counts = ", ".join(f"{k} {v}" for k, v in st.counts.items())
    expected = "?" if st.expected is None else str(st.expected)
    missing = "?" if st.missing is None else str(st.missing)
    lines = [
        f"{store.root}: scenario {st.name} (store key {st.scenario_hash[:12]})",
        f"  runs: {expected} expected, {st.done} done ({counts}), {missing} missing",
    ]
    if st.invalid:
        lines.append(f"  {st.invalid} unreadable record(s) or trace(s): those runs will be redone")
    if st.failed_ids:
        lines.append(f"  not ok ({st.done - st.counts.get('ok', 0)}):")
        lines += [f"    {f}" for f in st.failed_ids[:20]]
    if last.get("stages"):
        lines.append("  stages: " + "; ".join(f"{k} {v}" for k, v in last["stages"].items()))
    if st.complete:
        lines.append("  complete: yes")
    elif not rebuilt:
        lines.append("  complete: no (a campaign is writing this folder right now)")
    else:
        lines.append("  complete: no (rerun `fddflight campaign run` to finish it)")
    print("\n".join(lines))
    return 0 if st.complete else 1
