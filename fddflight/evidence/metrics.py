"""Per-run metrics of one eta on a trace set, and the criteria built on them.

One computation, in :mod:`fddflight.fdd.criteria` (pure numpy, re-exported here):
:func:`run_metrics` gives, for every run of a :class:`~fddflight.fdd.criteria.TraceSet`
and one ``eta``, ``max_theta``, ``max_theta_pre``, ``window_max`` and ``detection_time``
(:class:`RunMetrics`); :func:`criteria_of` reduces them to ``J_f, J_d, C_RB, C_DT`` (a
:class:`~fddflight.fdd.criteria.Criteria`). :func:`fddflight.fdd.criteria.evaluate` is
that same composition, so every table, map and check that shows a criterion and a run's
share of it, and the tuning that optimises it, show numbers of one computation.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from fddflight.fdd.criteria import (
    Criteria,
    Eta,
    RunMetrics,
    TraceSet,
    criteria_of,
    run_metrics,
)

__all__ = ["RunMetrics", "criteria_of", "evaluate_eta", "run_metrics"]


def evaluate_eta(
    trace_set: TraceSet,
    eta: Eta | Sequence[float] | Mapping[str, float],
    t_d: float,
    eps: float,
    threshold: float | None = None,
) -> tuple[Criteria, RunMetrics]:
    """:func:`criteria_of` of :func:`run_metrics`: the criteria and the runs' shares."""
    m = run_metrics(trace_set, eta, t_d, eps=eps, threshold=threshold)
    return criteria_of(m, eps), m
