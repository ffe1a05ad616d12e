"""fddflight.evidence: one path from stored traces to every verdict.

Tune, worst case, report, ``fddflight check`` and ``campaign status`` read a results
folder only through this layer, so Table 1, Table 2, the maps and the gate show numbers
of one computation under one set of rules.

- :mod:`~fddflight.evidence.traces`: :func:`load_traces` (one NaN rule, one time-step
  rule, one onset rule; stacked traces, each run's info, what was excluded and why);
- :mod:`~fddflight.evidence.detector`: :func:`residual_for` and :func:`build_detector`
  (the residual generator and online detector of the scenario's ``fdd`` section);
- :mod:`~fddflight.evidence.metrics`: :func:`run_metrics` (per-run max theta, max
  before onset, window max, detection time for one eta) and :func:`criteria_of`
  (``J_f, J_d, C_RB, C_DT`` built on them);
- :mod:`~fddflight.evidence.etas`: :class:`LabelledEta` and :func:`discover_etas` (a
  results folder's etas, in one order);
- :mod:`~fddflight.evidence.summary`: the per-run metrics of ``runs.parquet`` (the
  online detector's, written by the worker).

Imports: fdd, store, scenario (never plant, execution or a stage).
"""

from fddflight.evidence.detector import build_detector, residual_for
from fddflight.evidence.etas import (
    TUNING_DIR,
    TUNINGS_DIR,
    LabelledEta,
    check_tuning_name,
    discover_etas,
    eta_from_mapping,
    eta_label,
    load_eta_file,
    named_tunings,
    nominal_eta,
    tuning_dir,
)
from fddflight.evidence.metrics import RunMetrics, criteria_of, evaluate_eta, run_metrics
from fddflight.evidence.traces import (
    EvidenceError,
    ExcludedRun,
    Traces,
    load_traces,
    scenario_of_results,
)

__all__ = [
    "TUNINGS_DIR",
    "TUNING_DIR",
    "EvidenceError",
    "ExcludedRun",
    "LabelledEta",
    "RunMetrics",
    "Traces",
    "build_detector",
    "check_tuning_name",
    "criteria_of",
    "discover_etas",
    "eta_from_mapping",
    "eta_label",
    "evaluate_eta",
    "load_eta_file",
    "load_traces",
    "named_tunings",
    "nominal_eta",
    "residual_for",
    "run_metrics",
    "scenario_of_results",
    "tuning_dir",
]
