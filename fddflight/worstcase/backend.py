"""The simulation backend: measure runs (grid runs from the campaign store, others simulated).

Traces are read and measured through the evidence layer (:func:`fddflight.evidence.
load_traces`, :func:`fddflight.evidence.run_metrics`): the same rules and the same
numbers as the tuning's Table 1 and the report.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from fddflight.evidence import LabelledEta, Traces, load_traces, run_metrics
from fddflight.evidence.threads import thread_map
from fddflight.execution.batch import (
    BatchStats,
    LocalPool,
    finished_records,
    run_batch,
)
from fddflight.execution.stop import StopRule
from fddflight.scenario import RunSpec, Scenario
from fddflight.store import Location, location
from fddflight.worstcase.errors import WorstCaseError

# --------------------------------------------------------------------------- measuring points


@dataclass
class Measured:
    """What a backend returns for one run: status and, per eta label, the metrics.

    Metrics: ``max_theta`` (max over the run), and for fault runs ``max_theta_pre``
    (before t_f), ``window_max`` (on [t_f, t_f + t_d]) and ``t_det`` (detection time
    with the eta's J_th, ``inf`` when missed). NaN when the run has no usable trace.
    """

    status: str
    reason: str = ""
    mach: float | None = None
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)


class Backend(Protocol):
    def measure(
        self, runs: Sequence[RunSpec], etas: Sequence[LabelledEta], jth: Mapping[str, float]
    ) -> list[Measured]: ...


def _nan_metrics(fault: bool) -> dict[str, float]:
    keys = ("max_theta", "max_theta_pre", "window_max", "t_det") if fault else ("max_theta",)
    return dict.fromkeys(keys, math.nan)


def point_metrics(
    traces: Traces, etas: Sequence[LabelledEta], jth: Mapping[str, float], t_d: float
) -> dict[str, dict[str, dict[str, float]]]:
    """``{run_id: {label: metrics}}`` of loaded traces (see :class:`Measured`).

    Each eta's detection times use ``jth[label]`` (the grid's threshold; missing or not
    finite: ``t_det`` is NaN).
    """
    out: dict[str, dict[str, dict[str, float]]] = {rid: {} for rid in traces.run_ids}
    ts = traces.trace_set
    if ts is None:
        return out
    ids, nf = ts.run_ids, ts.n_free

    def metrics_of(spec: LabelledEta) -> Any:
        thr = jth.get(spec.label)
        thr = math.nan if thr is None or not math.isfinite(thr) else float(thr)
        return run_metrics(ts, spec.eta, t_d, threshold=thr)

    for spec, m in zip(etas, thread_map(metrics_of, etas), strict=True):  # an eta a thread
        for i in range(nf):
            out[ids[i]][spec.label] = {"max_theta": float(m.max_theta[i])}
        for i in range(nf, ts.n_runs):
            out[ids[i]][spec.label] = {
                "max_theta": float(m.max_theta[i]),
                "max_theta_pre": float(m.max_theta_pre[i]),
                "window_max": float(m.window_max[i]),
                "t_det": float(m.detection_time[i]),
            }
    return out


class StoreBackend:
    """Measure runs from the stores: the campaign's (grid runs) or the worst-case one.

    A run already finished in the main store (a grid run) is read from there; any other
    is run with :func:`fddflight.execution.batch.run_batch` into ``wc_root`` (which skips
    those already finished there). Traces are loaded by the evidence layer (``u, y`` and
    the Mach number at row 0) and every eta is evaluated on them.

    With ``early_stop`` (the default) a new fault run ends at the last row its
    criteria read for every eta with its ``J_th`` (:mod:`fddflight.execution.stop`):
    ``window_max``, ``max_theta_pre`` and ``t_det`` are those of the full run, and
    ``max_theta`` of a fault run is the max over the rows flown.

    :meth:`measure` may be called from two threads at once (the fault-free and the fault
    searches) when :attr:`concurrent`: their batches share the local pool's workers, and
    :meth:`abort` ends both. On Dask (``scheduler``) the batches go one at a time: a batch
    there is a client of its own, and two in one process share Dask's default client
    state (``distributed.as_completed`` takes the newest client's loop).
    """

    def __init__(
        self,
        scenario: Scenario,
        main_root: str | os.PathLike[str] | Location,
        wc_root: str | os.PathLike[str] | Location,
        *,
        jobs: int | None = None,
        scheduler: str | None = None,
        quiet: bool = True,
        simulate: Callable[..., Any] | None = None,
        stats: BatchStats | None = None,
        pool: LocalPool | None = None,
        early_stop: bool = True,
    ) -> None:
        self.scenario = scenario
        self.early_stop = early_stop
        self.pool = pool
        self.main_root = location(main_root)
        self.wc_root = location(wc_root)
        self.jobs = jobs
        self.scheduler = scheduler
        self.quiet = quiet
        self.simulate = simulate
        self.stats = stats if stats is not None else BatchStats()
        self.read_main = 0  # grid traces read from the main store
        self.read_wc = 0
        self.aborted = False
        self._lock = threading.Lock()  # the counters, under two searching threads
        #: whether two threads may measure at once (see the class docstring)
        self.concurrent = scheduler is None

    def abort(self) -> None:
        """Stop: the simulations in flight are killed (local pool) or finish (Dask), and
        every call of :meth:`measure` from now on raises KeyboardInterrupt."""
        self.aborted = True
        if self.pool is not None:
            self.pool.abort()

    def measure(
        self, runs: Sequence[RunSpec], etas: Sequence[LabelledEta], jth: Mapping[str, float]
    ) -> list[Measured]:
        if self.aborted:
            raise KeyboardInterrupt
        ids = [r.run_id for r in runs]
        main = finished_records(self.main_root, ids)
        rest = [r for r in runs if r.run_id not in main]
        records: dict[str, dict[str, Any]] = dict(main)
        if rest:
            t_d = float(self.scenario.requirements.t_d_s)
            rule = (
                StopRule.of(t_d, [(e.eta, jth.get(e.label)) for e in etas])
                if self.early_stop
                else None
            )
            recs = run_batch(
                rest,
                self.scenario.fdd,
                self.wc_root,
                self.jobs,
                self.scheduler,
                self.quiet,
                t_d_s=float(self.scenario.requirements.t_d_s),
                simulate=self.simulate,
                desc="worstcase",
                stats=self.stats,
                pool=self.pool,
                stop=rule,
            )
            records.update({r.run_id: rec for r, rec in zip(rest, recs, strict=True)})
            if self.aborted:
                raise KeyboardInterrupt
        return self._from_records(runs, records, main, etas, jth)

    def _from_records(self, runs, records, main, etas, jth) -> list[Measured]:
        out = {
            r.run_id: Measured(
                str(records[r.run_id].get("status")), str(records[r.run_id].get("reason") or "")
            )
            for r in runs
        }
        t_d = float(self.scenario.requirements.t_d_s)
        metrics: dict[str, dict[str, dict[str, float]]] = {}
        for root, in_main in ((self.main_root, True), (self.wc_root, False)):
            ids = [r.run_id for r in runs if (r.run_id in main) == in_main]
            if not ids:
                continue
            loaded = load_traces(
                root,
                self.scenario,
                run_ids=ids,
                records={rid: records[rid] for rid in ids},
                columns=("mach",),
            )
            bad = [e for e in loaded.excluded if e.status == "unreadable"]
            if bad:
                raise WorstCaseError(f"{root}: trace of {bad[0].run_id}: {bad[0].reason}")
            for rid, mach in zip(loaded.info["run_id"], loaded.info["mach"], strict=True):
                out[rid].mach = float(mach) if math.isfinite(mach) else None
            with self._lock:
                if in_main:
                    self.read_main += len(loaded.run_ids)
                else:
                    self.read_wc += len(loaded.run_ids)
            metrics.update(point_metrics(loaded, etas, jth, t_d))
        for run in runs:
            got = metrics.get(run.run_id)
            out[run.run_id].metrics = (
                got if got else {e.label: _nan_metrics(run.fault is not None) for e in etas}
            )
        return [out[r.run_id] for r in runs]
