"""The whole pipeline: the campaign stage, then tune, worst case, Monte Carlo and report.

The one place that composes the stages (each stage package imports none of the others;
``tests/test_layering.py``). ``fddflight campaign run`` calls :func:`run_pipeline`.
"""

from __future__ import annotations

import os
from typing import Any

from fddflight.campaign.runner import AheadFn, CampaignSummary, StageFn, run_campaign
from fddflight.report.stage import run_stage as report_stage
from fddflight.tune.stage import run_stage as tune_stage
from fddflight.worstcase.ahead import start as worstcase_ahead
from fddflight.worstcase.stage import run_stage as worstcase_stage

__all__ = ["AHEAD", "STAGES", "run_pipeline"]


def montecarlo_stage(ctx: Any) -> Any:
    """:func:`fddflight.montecarlo.stage.run_stage`, imported when it runs: it brings
    scipy.stats, about a second to import, which no other stage needs before its own
    work (``campaign run`` imports this module before its first run starts)."""
    from fddflight.montecarlo.stage import run_stage

    return run_stage(ctx)


#: the later stages by the name a scenario's ``stages`` list uses, in pipeline order
STAGES: dict[str, StageFn] = {
    "tune": tune_stage,
    "worstcase": worstcase_stage,
    "montecarlo": montecarlo_stage,
    "report": report_stage,
}

#: work of a stage started while the stage before it runs (``campaign.runner.run_stages``):
#: the worst case's first fault-free search, on CPU time the tuning leaves idle
AHEAD: dict[str, AheadFn] = {"worstcase": worstcase_ahead}


def run_pipeline(
    scenario_path: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None, **kw: Any
) -> CampaignSummary:
    """:func:`fddflight.campaign.runner.run_campaign` with every stage of :data:`STAGES`
    and the work ahead of :data:`AHEAD` (keyword arguments as its)."""
    kw.setdefault("ahead", AHEAD)
    return run_campaign(scenario_path, out_dir, stages=STAGES, **kw)
