"""Fault detection: residual generation, Narendra evaluation, decision and criteria.

numpy/scipy (paper eq. 8-16 and 26), with the one recursion every filter here is
compiled (Cython, scipy's bits: :mod:`~fddflight.fdd.iir`); never imports jsbsim or
another fddflight subpackage (but :mod:`fddflight.compiled`, the stale-build rule).
All signals follow the sampling convention of ``docs/architecture.md``: row ``n`` is
``t_n = n dt``, the residual at row ``n`` may use ``y_n, y_{n-1}, ...`` and
``u_{n-1}, u_{n-2}, ...``.

Modules
-------
residual
    :class:`LinearResidual` (eq. 26 exact for the ZOH actuator, or from continuous
    transfer functions).
evaluation
    :class:`Narendra` evaluation filter (eq. 8).
iir
    :func:`~fddflight.fdd.iir.lfilter`: scipy's ``lfilter`` to the bit, first-order
    filters compiled.
decision
    Threshold test (eq. 9) and detection times.
detector
    :class:`OnlineDetector`, the plant's monitor protocol.
criteria
    The criteria ``J_f, J_d, C_RB, C_DT`` (eq. 10-13) on arrays, and on a
    :class:`TraceSet` through one kernel: :func:`run_metrics` (per-run metrics) and
    :func:`criteria_of` (their reduction); :func:`evaluate` is both.
clf
    ``C_LF`` (eq. 14-16): :func:`least_detectable_fault`.
export
    The detector's exact recursion as JSON and as a dependency-free C99 function.
"""

from fddflight.fdd.criteria import (
    Criteria,
    Eta,
    LeastDetectableFault,
    RunMetrics,
    TraceSet,
    criteria_of,
    detectability_bound,
    detection_time_criterion,
    evaluate,
    false_alarm_bound,
    least_detectable_fault,
    robustness,
    run_metrics,
    window_samples,
)
from fddflight.fdd.decision import alarm, detection_times, first_alarm_index
from fddflight.fdd.detector import OnlineDetector
from fddflight.fdd.evaluation import Narendra, NarendraStepper
from fddflight.fdd.residual import LinearResidual, ResidualStepper

__all__ = [
    "Criteria",
    "Eta",
    "LeastDetectableFault",
    "LinearResidual",
    "Narendra",
    "NarendraStepper",
    "OnlineDetector",
    "ResidualStepper",
    "RunMetrics",
    "TraceSet",
    "alarm",
    "criteria_of",
    "detectability_bound",
    "detection_time_criterion",
    "detection_times",
    "evaluate",
    "false_alarm_bound",
    "first_alarm_index",
    "least_detectable_fault",
    "robustness",
    "run_metrics",
    "window_samples",
]
