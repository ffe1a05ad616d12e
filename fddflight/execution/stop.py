"""Early stop of search runs: a fault run ends at the last row its criteria read.

The worst-case search and the ``C_LF`` bisection fly thousands of fault runs, yet a
fault run's criteria read only a prefix of it (``fddflight.fdd.criteria.run_metrics``,
with the onset row of :func:`fddflight.scenario.timing.onset_row` and the window of
:func:`fddflight.fdd.criteria.window_samples`):

- ``max_theta_pre``: rows ``[0, onset)``;
- ``window_max`` (``J_d``, and all ``C_LF`` decides on): rows ``[onset, onset + nw)``
  with ``nw = window_samples(t_d, dt)``, so the last is ``onset + nw - 1``;
- ``detection_time`` (``C_DT``) for an eta with threshold ``J_th``: rows up to the
  first ``theta >= J_th`` at or after the onset; ``inf`` only after the whole run.

So a run whose criteria are read for the detectors ``(eta, J_th)`` of a
:class:`StopRule` is complete at row ``max(onset + nw - 1, first crossing of every
detector)``: nothing after it changes a criterion, a map point or a table value
(``max_theta`` of a fault run, which no criterion reads, is then the max over the
rows flown). The plant keeps exactly the rows up to that one, status ``ok``, and
records ``stopped_at_s`` and ``stop_reason`` (``docs/store.md``). A detector that
never crosses lets the run fly to its end (a miss needs every row).

The crossing is found with the evidence layer's own arithmetic (the trace set's
``|r|``, one ``lfilter`` pass of the Narendra coefficients, the same first-crossing
rule) on the rows flown so far, checked at the window's end, then after
:data:`CHECK_EVERY_S` or a third of the time flown since, whichever is longer (a check
costs a pass over the rows so far: a run that flies to its end pays a few dozen), and
at the end; every filter is causal, so a prefix gives the very numbers the full trace
gives on those rows, and the rows kept do not depend on when the checks fall.

A run stopped under one rule is another stored result than under another (other
detectors or thresholds, other ``t_d``): records carry the rule's :attr:`StopRule.digest`
(``stop_rule``) and :func:`fddflight.execution.batch.run_batch` reuses a finished run
only under the same digest (fault-free runs never stop: their digest is None).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from fddflight.evidence.detector import residual_for
from fddflight.fdd.criteria import Eta, TraceSet, window_samples
from fddflight.fdd.decision import first_crossing, window_mask
from fddflight.fdd.iir import lfilter
from fddflight.scenario.timing import NEVER_ROW, onset_row

__all__ = [
    "CHECK_EVERY_S",
    "STOP_REASON",
    "STOP_VERSION",
    "RunStop",
    "StopRule",
    "stop_for",
    "stopped_fields",
]

#: bump when the stopping rule changes what a stopped trace holds (part of the digest)
STOP_VERSION = 1
#: how often (simulated seconds) a run past its window looks for the missing crossings
CHECK_EVERY_S = 0.5
#: the reason recorded with a stopped run
STOP_REASON = "criteria complete"


@dataclass(frozen=True)
class StopRule:
    """When a search fault run's criteria are complete (small and picklable).

    Attributes
    ----------
    t_d_s : float
        Detectability window [s].
    detectors : tuple of (alpha, beta, gamma, a, J_th)
        The etas whose detection times are read, each with its threshold (``a`` None:
        the scenario's residual pole). Empty: only the window is read (``C_LF``).
    """

    t_d_s: float
    detectors: tuple[tuple[float, float, float, float | None, float], ...] = ()

    @classmethod
    def of(cls, t_d_s: float, detectors: Iterable[tuple[Any, float]] = ()) -> StopRule:
        """A rule from ``(eta, J_th)`` pairs; pairs without a finite threshold are left
        out (their detection time is not evaluated)."""
        dets = []
        for eta, thr in detectors:
            if thr is None or not math.isfinite(float(thr)):
                continue
            e = Eta.coerce(eta)
            a = None if e.a is None else float(e.a)
            dets.append((float(e.alpha), float(e.beta), float(e.gamma), a, float(thr)))
        return cls(float(t_d_s), tuple(sorted(set(dets), key=repr)))

    @property
    def digest(self) -> str:
        """Identity of the rule: what a run stopped under it holds."""
        text = json.dumps(
            {"version": STOP_VERSION, "t_d_s": self.t_d_s, "detectors": self.detectors},
            sort_keys=True,
            separators=(",", ":"),
            allow_nan=False,
        )
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def applies(self, run: Any) -> bool:
        """Only fault runs with a finite onset stop; fault-free runs fly to the end."""
        return run.fault is not None and math.isfinite(float(run.fault.onset_s))

    def digest_for(self, run: Any) -> str | None:
        """The ``stop_rule`` a finished record of ``run`` must carry to be reused."""
        return self.digest if self.applies(run) else None


class RunStop:
    """The stop of one run, as :func:`fddflight.plant.sim.simulate` uses it.

    The plant calls :meth:`keep_row` at row :attr:`next_row` (after storing the row;
    :meth:`keep_row` moves it on) and once after its loop: ``-1`` while the criteria
    are incomplete, else the last row they read (the plant keeps rows ``[0, keep]``).
    The crossings are found on the plant's own rows of ``y`` and ``u`` (:meth:`watch`),
    so the online detector steps as in any other run (inline in the compiled loop).
    """

    reason = STOP_REASON

    def __init__(self, rule: StopRule, run: Any, fdd_config: Any) -> None:
        dt = float(run.sim.dt_s)
        self.dt = dt
        self.onset = onset_row(float(run.fault.onset_s), dt)
        self.first_row = self.onset + window_samples(rule.t_d_s, dt) - 1
        if self.onset >= NEVER_ROW:
            self.first_row = NEVER_ROW
        self.next_row = self.first_row
        self.every = max(1, int(round(CHECK_EVERY_S / dt)))
        self._y: np.ndarray | None = None
        self._u: np.ndarray | None = None
        self._pending = list(rule.detectors)
        self._last = self.first_row  # the latest crossing found so far (or the window)
        self._residual: Any = None
        self._k0: float | None = None
        if self._pending:
            if fdd_config is None:
                raise ValueError("a stop rule with detectors needs the run's FDD config")
            self._residual, self._k0 = residual_for(fdd_config, dt)

    def watch(self, y: np.ndarray, u: np.ndarray) -> None:
        """The plant's rows of ``y`` and ``u`` (views it fills as it flies): the crossings
        are found on ``[0, n]`` of them when :meth:`keep_row` is asked at row ``n``."""
        self._y, self._u = y, u

    def keep_row(self, n: int) -> int:
        """The last row the criteria read when rows ``[0, n]`` are flown; -1: not yet."""
        if n < self.first_row:
            return -1
        if self._pending:
            self._find_crossings(n)
            if self._pending:
                self.next_row = n + max(self.every, (n - self.first_row) // 3)
                return -1
        return self._last

    def _find_crossings(self, n: int) -> None:
        if self._y is None or self._u is None:
            raise RuntimeError("RunStop.keep_row before watch(y, u): the plant gave no rows")
        if n >= len(self._y):  # row n is stored before it is asked about
            raise RuntimeError(f"RunStop.keep_row({n}) past the plant's {len(self._y)} rows")
        y, u = self._y[: n + 1], self._u[: n + 1]  # views: from_runs copies them
        ts = TraceSet.from_runs(
            [y], [u], self.dt, [self.onset], k0=self._k0, residual=self._residual
        )
        valid = window_mask((1, y.size), np.array([self.onset]), np.array([y.size]))
        still = []
        for det in self._pending:
            alpha, beta, gamma, a, thr = det
            eta = Eta(alpha, beta, gamma, a)
            b, den = eta.narendra(self.dt).theta_coefficients()
            theta = lfilter(b, den, ts.abs_residual(eta.a), axis=-1)
            idx = int(first_crossing(theta, thr, valid)[0])
            if idx >= 0:
                self._last = max(self._last, idx)
            else:
                still.append(det)
        self._pending = still


def stop_for(rule: StopRule | None, run: Any, fdd_config: Any) -> RunStop | None:
    """The stop to fly ``run`` with: the rule's :class:`RunStop` for a fault run, else
    None (no rule, or a fault-free run)."""
    if rule is None or not rule.applies(run):
        return None
    return RunStop(rule, run, fdd_config)


def stopped_fields(metadata: Any) -> dict[str, Any]:
    """``stopped_at_s`` and ``stop_reason`` of a plant's metadata (None: ran to its end)."""
    meta = dict(metadata or {})
    return {"stopped_at_s": meta.get("stopped_at_s"), "stop_reason": meta.get("stop_reason")}
