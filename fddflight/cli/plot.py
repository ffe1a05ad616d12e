"""``fddflight plot DIR RUN``: one stored run's signals as a PNG.

RUN is a run id, a run name as the tables print it (``jam_turn_left, calm, 20500 ft
290 kt 42 t 25 %MAC``) or a unique part of either. Draws the elevator command ``u``,
rod ``x`` and measurement ``y``; the residual ``r``; ``theta`` with the threshold
``J_th`` (onset and first alarm marked); altitude; bank; CAS. ``r`` and ``theta`` are
recomputed from the trace for ``--eta`` (an eta label: ``nominal``, ``min_cdt``,
``TUNING/min_cdt``; default the eta in use, as ``fddflight check``), with that eta's
``J_th`` on the grid.

Exit codes: 0 written; 2 bad input (not a results folder, no such run or several, an
unknown eta, no trace).
"""

from __future__ import annotations

import argparse
from typing import Any

from fddflight.cli import UserError, plain


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "plot",
        help="draw one stored run's signals (u, x, y, r, theta and J_th, altitude, bank, CAS)",
        description=plain(__doc__),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("dir", metavar="DIR", help="results folder")
    parser.add_argument("run", metavar="RUN", help="run id, run name, or a unique part of one")
    parser.add_argument(
        "--eta", metavar="LABEL", help="eta label (default: the eta in use, as fddflight check)"
    )
    parser.add_argument("--out", metavar="FILE", help="PNG file (default DIR/plots/<run id>.png)")
    parser.set_defaults(handler=_plot)


def _plot(args: argparse.Namespace) -> int:
    from fddflight.report.data import ReportInputError, choose_eta, evaluate_eta, load_results
    from fddflight.report.runplot import draw_run_plot, find_run, run_plot_data

    try:
        results = load_results(args.dir)
        row = find_run(results, args.run)
        choice = choose_eta(results, problem=args.eta)
        threshold = choice.threshold
        if threshold is None:
            threshold = evaluate_eta(results.traces(), choice, results.scenario).J_th
        data = run_plot_data(results, row, choice, threshold)
    except ReportInputError as exc:
        raise UserError(str(exc)) from None
    from fddflight.report.mapdraw import save_figure
    from fddflight.store import location

    # beside the store's other files by default (also on an object store), or --out
    out = location(args.out) if args.out else results.root / "plots" / f"{data.run_id}.png"
    stem = out.with_suffix("")
    try:
        (path,) = save_figure(draw_run_plot(data), stem, ("png",))
    except OSError as exc:
        raise UserError(f"{out}: cannot write: {exc.strerror or exc}") from None
    alarm = (
        "no alarm" if data.first_alarm_s is None else f"first alarm at {data.first_alarm_s:.2f} s"
    )
    print(f"{path}: {data.name}; eta {choice.label}, J_th {threshold:.6g}, {alarm}")
    return 0
