"""``fddflight check DIR [--junit FILE]``: the requirements gate of a results folder.

Exit codes: 0 every requirement is met; 1 one or more failed (each named, with the
offending runs); 2 bad input (not a results folder, no traces to check, an unknown
``--problem``, a malformed ``--eta``).

The requirements (``fddflight.report.requirements``): all runs flown, C_RB <= 1,
C_DT <= requirements.detection_time_s, no false alarm, no missed detection; for the
eta in use: ``--eta``, else ``--problem``'s tuning result, else the tuned eta when
tuning ran (min_cdt first), else the scenario's ``fdd.evaluation``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from fddflight.cli import UserError


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "check",
        help="exit 1 when a results folder violates a requirement (CI gate), with JUnit XML",
        description="Check a results folder against the scenario's requirements: all runs "
        "flown, C_RB <= 1, C_DT <= requirements.detection_time_s, no false alarm and no "
        "missed detection, for the eta in use. Exit 0: all met; 1: some failed (named); "
        "2: bad input.",
    )
    parser.add_argument("dir", metavar="DIR", help="results folder")
    parser.add_argument("--junit", metavar="FILE", help="also write JUnit XML to FILE")
    which = parser.add_mutually_exclusive_group()
    which.add_argument(
        "--problem",
        metavar="NAME",
        help="check the eta of tuning/NAME.json ('scenario': fdd.evaluation; default: the "
        "tuned eta if tuning ran, min_cdt first, else the scenario's)",
    )
    which.add_argument("--eta", metavar="ALPHA,BETA,GAMMA[,A]", help="check this eta instead")
    parser.add_argument("--quiet", action="store_true", help="print only failures")
    parser.set_defaults(handler=_check)


def _check(args: argparse.Namespace) -> int:
    from fddflight.report.data import ReportInputError, load_results
    from fddflight.report.requirements import check_requirements, junit_xml
    from fddflight.store import atomic_write_bytes, location

    t0 = time.perf_counter()
    try:
        results = load_results(args.dir)
        report = check_requirements(results, problem=args.problem, eta=args.eta)
    except ReportInputError as exc:
        raise UserError(str(exc)) from None
    if args.junit:
        path = location(args.junit)  # a local file (CI) or a key on an object store
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(path, junit_xml(report, time.perf_counter() - t0).encode())
        except OSError as exc:
            raise UserError(f"--junit {args.junit}: {exc.strerror or exc}") from None
    text = report.format(quiet=args.quiet)
    if text:
        print(text)
    return report.exit_code()
