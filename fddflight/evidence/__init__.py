"""fddflight.evidence: one path from stored traces to every verdict.

Tune, worst case, report, ``fddflight check`` and ``campaign status`` read a results
folder only through this layer, so Table 1, Table 2, the maps and the gate show numbers
of one computation under one set of rules.

- :mod:`~fddflight.evidence.traces`: :func:`load_traces` (one NaN rule, one time-step
  rule, one onset rule; stacked traces, each run's info, what was excluded and why);
- :mod:`~fddflight.evidence.detector`: :func:`residual_for` and :func:`build_detector`
  (the residual generator and online detector of the scenario's ``fdd`` section);
- :mod:`~fddflight.evidence.metrics`: :func:`run_metrics` (per-run max theta, max
  before onset, window max, detection time for one eta) and :func:`criteria`
  (``J_f, J_d, C_RB, C_DT`` built on them);
- :mod:`~fddflight.evidence.etas`: :class:`LabelledEta` and :func:`discover_etas` (a
  results folder's etas, in one order);
- :mod:`~fddflight.evidence.summary`: the per-run metrics of ``runs.parquet`` (the
  online detector's, written by the worker).

Imports: fdd, store, scenario (never plant, execution or a stage).
"""

from fddflight.evidence.detector import build_detector, residual_for
from fddflight.evidence.etas import (
    LabelledEta,
    discover_etas,
    eta_from_mapping,
    load_eta_file,
    nominal_eta,
)
from fddflight.evidence.metrics import RunMetrics, criteria, evaluate_eta, run_metrics
from fddflight.evidence.traces import (
    EvidenceError,
    ExcludedRun,
    Traces,
    load_traces,
    scenario_of_results,
)

__all__ = [
    "EvidenceError",
    "ExcludedRun",
    "LabelledEta",
    "RunMetrics",
    "Traces",
    "build_detector",
    "criteria",
    "discover_etas",
    "eta_from_mapping",
    "evaluate_eta",
    "load_eta_file",
    "load_traces",
    "nominal_eta",
    "residual_for",
    "run_metrics",
    "scenario_of_results",
]
