"""``fddflight report DIR``: write the self-contained HTML report of a results folder.

Writes ``DIR/report.html`` (or ``--out``) with tables 1 and 2, the detection-time
maps, theta plots, the Pareto front, the scenario and the versions, and the figure
files under ``DIR/report/`` (maps as PNG and SVG). Exit codes: 0 written (parts
whose stage has not run say "not run"); 1 written, but runs were left out of the
criteria (not ok, or a trace that does not match its checksum: each is named on
stderr; ``--allow-excluded`` exits 0 then); 2 bad input (not a results folder, an
unknown ``--problem``, a malformed ``--eta``).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from fddflight.cli import UserError


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "report",
        help="write the self-contained HTML report (tables, maps, theta plots) of a results folder",
        description="Write DIR/report.html: requirement verdict, runs, tables 1 and 2, "
        "detection-time envelope maps and theta plots for the nominal and every tuned eta, "
        "the Pareto front, the scenario and the versions; one file, images embedded.",
    )
    parser.add_argument("dir", metavar="DIR", help="results folder")
    parser.add_argument("--out", metavar="FILE", help="HTML file (default DIR/report.html)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument(
        "--problem", metavar="NAME", help="eta whose requirement verdict heads the report"
    )
    which.add_argument("--eta", metavar="ALPHA,BETA,GAMMA[,A]", help="that eta given directly")
    parser.add_argument(
        "--allow-excluded",
        action="store_true",
        help="exit 0 even when runs were left out of the criteria (they are still listed)",
    )
    parser.add_argument(
        "--bins",
        choices=("requirement", "paper"),
        default="requirement",
        help="map colour bins: the requirement's (t_req/2, t_req, t_d, over, missed; "
        "default) or the paper's (1, 2, 3, 6 s)",
    )
    parser.add_argument(
        "--svg", action="store_true", help="also write every map as SVG under DIR/report/maps/"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress")
    parser.set_defaults(handler=_report)


def _report(args: argparse.Namespace) -> int:
    from fddflight.report.data import ReportInputError
    from fddflight.report.html import build_report

    try:
        out = build_report(args.dir, args.out, problem=args.problem, eta=args.eta, bins=args.bins)
    except ReportInputError as exc:
        raise UserError(str(exc)) from None
    print(f"{out.html}: {out.summary()}")
    for note in out.notes:
        print(f"  not drawn: {note}")
    if out.excluded:
        lines = [f"fddflight: report: {len(out.excluded)} run(s) left out of the criteria:"]
        lines += [f"  {e}" for e in out.excluded[:20]]
        print("\n".join(lines), file=sys.stderr)
        return 0 if args.allow_excluded else 1
    return 0
