"""The ``tune`` stage of ``fddflight campaign run``: :func:`run_stage`.

Runs :func:`fddflight.tune.run.run_tuning` on the campaign's store with the
scenario's ``tuning`` section and prints Table 1 (unless quiet). ``C_LF`` amplitudes
(problems ``min_clf``, ``weighted``) are simulated through ``ctx.run_batch`` when
the context has one, else through :class:`fddflight.tune.batch.CampaignRunBatch`
with the campaign's jobs, scheduler and plant hook. Returns the one-line summary
the campaign prints.
"""

from __future__ import annotations

import contextlib
from typing import Any

from fddflight.tune.batch import CampaignRunBatch
from fddflight.tune.run import default_log, run_tuning

__all__ = ["run_stage"]


def run_stage(ctx: Any) -> str:
    """Tune on ``ctx.store`` (``ctx.scenario``, ``.jobs``, ``.scheduler``, ``.quiet``)."""
    quiet = bool(getattr(ctx, "quiet", False))
    with contextlib.ExitStack() as stack:
        run_batch = getattr(ctx, "run_batch", None)
        if not callable(run_batch):
            run_batch = stack.enter_context(
                CampaignRunBatch(
                    jobs=getattr(ctx, "jobs", None),
                    scheduler=getattr(ctx, "scheduler", None),
                    quiet=quiet,
                    simulate=getattr(ctx, "simulate", None),
                    t_d_s=float(ctx.scenario.requirements.t_d_s),
                )
            )
        report = run_tuning(
            ctx.store, scenario=ctx.scenario, run_batch=run_batch, log=default_log(quiet)
        )
    if not quiet:
        print(report.format(), flush=True)
    excluded = report.loaded.excluded
    if excluded:  # the campaign exits non-zero (see CampaignSummary.exit_code)
        return f"{report.summary()}; EXCLUDED {len(excluded)} run(s): {excluded[0].run_id}, ..."
    return report.summary()
