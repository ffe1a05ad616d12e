"""``fddflight tune DIR``: solve the tuning problems (17)-(20) on a finished campaign.

Reads the scenario from the store's manifest, solves ``--problem`` (default the
scenario's ``tuning.problems``) by differential evolution on the stored traces and
writes ``DIR/tuning/`` (``docs/tuning.md``), or with ``--name NAME`` its own folder
``DIR/tunings/NAME/`` whose etas are labelled ``NAME/<problem>``; prints Table 1. The
folder is replaced whole (no stale file of an earlier tuning of that name survives);
other tunings are untouched. Options override the
scenario's tuning settings for this call only (the store is not changed). It does
not take the store's lock: it only reads the campaign's files, and what it writes
(``tuning/``, ``clf/``) is written atomically, so it can run beside a worst-case
search or a report on the same folder. It holds ``clf/`` shared (other tunings share
its C_LF runs) and compacts it when done, unless another command is using it.

Exit codes: 0 done (also when a constrained problem has no feasible point: that is
a result, reported in the table); 1 done, but runs were excluded from the grid (not
ok, missing, or a trace that does not match its checksum: each is named; with
``--allow-excluded`` this exits 0); 2 bad input (not a results folder, no tuning
section, unknown problem, no usable fault-free or fault runs); 3 a full disk; 1 also
when ``clf/`` could not be compacted after (one line; the tuning is written); 130 Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from fddflight.cli import UserError, compacted_after, fake_plant, positive_int

PROBLEM_NAMES = ("min_crb", "min_cdt", "min_clf", "weighted")


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1 and value != -1:
        raise argparse.ArgumentTypeError(f"must be at least 1, or -1 for all cores, got {value}")
    return value


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "tune",
        help="tune the detector (paper problems 17-20) on a finished campaign's traces",
        description="Solve the tuning problems on the stored traces of results folder DIR "
        "and write DIR/tuning/ (per-problem JSON, Table 1 as Markdown and CSV, the "
        "Pareto front). Prints Table 1.",
    )
    parser.add_argument("dir", metavar="DIR", help="results folder of a finished campaign")
    parser.add_argument(
        "--name",
        metavar="NAME",
        help="keep this tuning beside the others as DIR/tunings/NAME/ (etas labelled "
        "NAME/<problem>); default: the campaign's own tuning, DIR/tuning/",
    )
    parser.add_argument(
        "--problem",
        action="append",
        choices=PROBLEM_NAMES,
        metavar="NAME",
        help="problem to solve (repeatable): min_crb (17), min_cdt (18), min_clf (19), "
        "weighted (20); default: the scenario's tuning.problems",
    )
    parser.add_argument(
        "--workers",
        type=_workers,
        metavar="N",
        help="processes evaluating the objective (default tuning.workers; -1 all cores); "
        "the answer does not depend on it",
    )
    parser.add_argument("--seed", type=int, metavar="N", help="DE seed (default: scenario seed)")
    parser.add_argument("--maxiter", type=positive_int, metavar="N", help="DE generations")
    parser.add_argument("--popsize", type=positive_int, metavar="N", help="DE population factor")
    parser.add_argument(
        "--clf",
        action="store_true",
        help="also compute C_LF (new simulations of tuning.clf_fault) for every Table 1 row",
    )
    parser.add_argument(
        "--clf-bracket",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="amplitude bracket of the C_LF bisection (default tuning.clf_bracket)",
    )
    parser.add_argument(
        "--pareto-levels",
        type=int,
        default=0,
        metavar="N",
        help="add N epsilon-constraint solves (min C_DT s.t. C_RB <= c) to the Pareto front",
    )
    parser.add_argument(
        "--jobs",
        type=positive_int,
        metavar="N",
        help="worker processes for C_LF simulations (default: all cores)",
    )
    parser.add_argument(
        "--allow-excluded",
        action="store_true",
        help="exit 0 even when runs were excluded from the grid (they are still listed)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress, no table")
    parser.set_defaults(handler=_tune)


def _tune(args: argparse.Namespace) -> int:
    from fddflight.evidence.traces import EvidenceError, scenario_of_results
    from fddflight.store import Store, StoreError
    from fddflight.tune.batch import CampaignRunBatch
    from fddflight.tune.run import default_log, run_tuning

    fake = fake_plant()
    try:
        store = Store.open(args.dir)
        scenario = scenario_of_results(args.dir)
    except (StoreError, EvidenceError) as exc:
        raise UserError(str(exc)) from None
    if scenario.tuning is None:
        raise UserError(f"{args.dir}: scenario {scenario.name!r} has no tuning section")
    if args.name is not None:
        from fddflight.evidence import check_tuning_name

        try:
            check_tuning_name(args.name)
        except ValueError as exc:
            raise UserError(f"--name: {exc}") from None
    run_batch = CampaignRunBatch(
        jobs=args.jobs,
        quiet=args.quiet,
        simulate=fake,
        t_d_s=float(scenario.requirements.t_d_s),
    )
    try:
        with run_batch:
            report = run_tuning(
                store,
                scenario=scenario,
                problems=args.problem,
                workers=args.workers,
                seed=args.seed,
                maxiter=args.maxiter,
                popsize=args.popsize,
                run_batch=run_batch,
                clf=True if args.clf else "auto",
                clf_bracket=None if args.clf_bracket is None else tuple(args.clf_bracket),
                pareto_levels=args.pareto_levels,
                log=default_log(args.quiet),
                name=args.name,
            )
    except (EvidenceError, StoreError) as exc:
        raise UserError(str(exc)) from None
    if not args.quiet:
        print(report.format())
    code = excluded_exit(report.loaded.excluded, allow=args.allow_excluded)
    return max(code, compacted_after("tune", store.root))


def excluded_exit(excluded: Any, *, allow: bool, what: str = "tune") -> int:
    """1 (and one line per excluded run on stderr) when runs were left out, else 0."""
    if not excluded:
        return 0
    lines = [f"fddflight: {what}: {len(excluded)} run(s) excluded from the grid:"]
    lines += [f"  {e.run_id}: {e.status}: {e.reason}" for e in list(excluded)[:20]]
    if len(excluded) > 20:
        lines.append(f"  ... {len(excluded) - 20} more (tuning/*.json lists them)")
    print("\n".join(lines), file=sys.stderr)
    return 0 if allow else 1
