"""The simulation backend: measure runs (grid runs from the campaign store, others simulated)."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from fddflight.execution.batch import (
    BatchStats,
    LocalPool,
    finished_records,
    run_batch,
)
from fddflight.plant.faults import onset_row
from fddflight.scenario import RunSpec, Scenario
from fddflight.store import read_columns
from fddflight.worstcase.etas import EtaSpec, WorstCaseError

#: the columns the search reads of each run's trace (Mach for the worst-point tables)
_SEARCH_READ_COLUMNS = ("t_s", "y_deg", "u_deg", "mach")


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
        self, runs: Sequence[RunSpec], etas: Sequence[EtaSpec], jth: Mapping[str, float]
    ) -> list[Measured]: ...


def _nan_metrics(fault: bool) -> dict[str, float]:
    keys = ("max_theta", "max_theta_pre", "window_max", "t_det") if fault else ("max_theta",)
    return dict.fromkeys(keys, math.nan)


def default_residual(scenario: Scenario) -> tuple[Any, float | None]:
    """The scenario's residual generator (LinearResidual) and its k0 (None if not first order)."""
    from fddflight.fdd.residual import LinearResidual

    res = scenario.fdd.residual
    dt = scenario.sim.dt_s
    if res.kind == "actuator_first_order":
        return LinearResidual.actuator_first_order(a=res.a_1ps, k0=res.k0_1ps, dt=dt), res.k0_1ps
    return (
        LinearResidual.from_continuous(
            res.y_num, res.y_den, res.u_num, res.u_den, dt, method=res.method
        ),
        None,
    )


def trace_metrics(
    traces: Sequence[tuple[str, np.ndarray, np.ndarray, int | None]],
    etas: Sequence[EtaSpec],
    jth: Mapping[str, float],
    *,
    dt: float,
    t_d: float,
    residual: Any,
    k0: float | None,
) -> dict[str, dict[str, dict[str, float]]]:
    """Per-run metrics of logged ``(y, u)`` traces for every eta.

    Parameters
    ----------
    traces : sequence of (run_id, y, u, onset_row)
        ``onset_row`` None for a fault-free run; a fault run must extend past it.
    etas : sequence of EtaSpec
    jth : mapping label -> J_th
        Threshold of each eta for the detection time (missing: ``t_det`` is NaN).
    dt, t_d : float
        Sample time and detectability window [s].
    residual, k0
        Default residual generator and actuator gain (for an eta with a pole ``a``).

    Returns
    -------
    dict
        ``{run_id: {label: metrics}}`` (see :class:`Measured`); the same values as
        ``fddflight.fdd.criteria.evaluate`` gives per run (``free_max``,
        ``window_max``, ``detection_times``).
    """
    from fddflight.fdd.criteria import TraceSet, window_samples
    from fddflight.fdd.decision import detection_times

    out: dict[str, dict[str, dict[str, float]]] = {t[0]: {} for t in traces}
    if not traces:
        return out
    ts = TraceSet.from_runs(
        [t[1] for t in traces],
        [t[2] for t in traces],
        dt,
        [t[3] for t in traces],
        run_ids=[t[0] for t in traces],
        k0=k0,
        residual=residual,
    )
    nw = window_samples(t_d, dt)
    n = ts.n_samples
    lengths = ts.lengths
    onset = ts.onset
    col = np.arange(n)[None, :]
    valid = col < lengths[:, None]
    fault = ts.fault
    f_on, f_len = onset[fault], lengths[fault]
    in_window = (col >= f_on[:, None]) & (col < np.minimum(f_on + nw, f_len)[:, None])
    pre = col < f_on[:, None]
    for spec in etas:
        theta = ts.theta(spec.fdd_eta())
        tmax = np.where(valid, theta, -np.inf).max(axis=1)
        th_f = theta[fault]
        wmax = np.where(in_window, th_f, -np.inf).max(axis=1)
        pmax = np.where(pre, th_f, -np.inf).max(axis=1)
        thr = jth.get(spec.label)
        if thr is not None and math.isfinite(thr) and th_f.shape[0]:
            tdet = detection_times(th_f, f_on, thr, dt, f_len)
        else:
            tdet = np.full(th_f.shape[0], math.nan)
        for i, rid in enumerate(ts.run_ids[: ts.n_free]):
            out[rid][spec.label] = {"max_theta": float(tmax[i])}
        for j, rid in enumerate(ts.run_ids[ts.n_free :]):
            out[rid][spec.label] = {
                "max_theta": float(tmax[ts.n_free + j]),
                "max_theta_pre": float(pmax[j]) if np.isfinite(pmax[j]) else math.nan,
                "window_max": float(wmax[j]),
                "t_det": float(tdet[j]),
            }
    return out


class StoreBackend:
    """Measure runs from the stores: the campaign's (grid runs) or the worst-case one.

    A run already finished in the main store (a grid run) is read from there; any other
    is run with :func:`fddflight.execution.batch.run_batch` into ``wc_root`` (which skips
    those already finished there). Traces are read back (``t_s, y_deg, u_deg, mach``)
    and every eta is evaluated on them.
    """

    def __init__(
        self,
        scenario: Scenario,
        main_root: str | os.PathLike[str],
        wc_root: str | os.PathLike[str],
        *,
        jobs: int | None = None,
        scheduler: str | None = None,
        quiet: bool = True,
        simulate: Callable[..., Any] | None = None,
        stats: BatchStats | None = None,
        pool: LocalPool | None = None,
    ) -> None:
        self.scenario = scenario
        self.pool = pool
        self.main_root = Path(main_root)
        self.wc_root = Path(wc_root)
        self.jobs = jobs
        self.scheduler = scheduler
        self.quiet = quiet
        self.simulate = simulate
        self.stats = stats if stats is not None else BatchStats()
        self.residual, self.k0 = default_residual(scenario)
        self.read_main = 0  # grid traces read from the main store
        self.read_wc = 0

    def measure(
        self, runs: Sequence[RunSpec], etas: Sequence[EtaSpec], jth: Mapping[str, float]
    ) -> list[Measured]:
        ids = [r.run_id for r in runs]
        main = finished_records(self.main_root, ids)
        rest = [r for r in runs if r.run_id not in main]
        records: dict[str, dict[str, Any]] = dict(main)
        if rest:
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
            )
            records.update({r.run_id: rec for r, rec in zip(rest, recs, strict=True)})
        return self._from_records(runs, records, main, etas, jth)

    def _from_records(self, runs, records, main, etas, jth) -> list[Measured]:
        out: dict[str, Measured] = {}
        to_read: dict[Path, list[str]] = {}
        for run in runs:
            rec = records[run.run_id]
            m = Measured(str(rec.get("status")), str(rec.get("reason") or ""))
            out[run.run_id] = m
            if rec.get("trace_file") and m.status == "ok":
                # as the tuning: only runs that finished ok enter the criteria
                root = self.main_root if run.run_id in main else self.wc_root
                to_read.setdefault(Path(root), []).append(run.run_id)
        data: dict[str, dict[str, np.ndarray]] = {}
        for root, ids in to_read.items():
            for rid, cols in zip(ids, read_columns(root, ids, _SEARCH_READ_COLUMNS), strict=True):
                if isinstance(cols, str):
                    raise WorstCaseError(f"{root}: trace of {rid}: {cols}")
                data[rid] = cols
        self.read_main += sum(1 for rid in data if rid in main)
        self.read_wc += sum(1 for rid in data if rid not in main)
        traces = []
        for run in runs:
            cols = data.get(run.run_id)
            if cols is None or cols["t_s"].size == 0:
                continue
            t = cols["t_s"]
            mach = cols["mach"]
            out[run.run_id].mach = float(mach[0]) if np.isfinite(mach[0]) else None
            on = None if run.fault is None else onset_row(run.fault.onset_s, run.sim.dt_s)
            if on is not None and on >= t.size:
                continue  # ended before its fault: nothing to detect
            y, u = cols["y_deg"], cols["u_deg"]
            if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
                good = np.isfinite(y) & np.isfinite(u)
                stop = int(np.argmin(good)) if not good.all() else t.size
                if stop == 0 or (on is not None and on >= stop):
                    continue
                y, u = y[:stop], u[:stop]
            traces.append((run.run_id, y, u, on))
        sc = self.scenario
        metrics = trace_metrics(
            traces,
            etas,
            jth,
            dt=sc.sim.dt_s,
            t_d=float(sc.requirements.t_d_s),
            residual=self.residual,
            k0=self.k0,
        )
        for run in runs:
            m = out[run.run_id]
            got = metrics.get(run.run_id)
            m.metrics = got if got else {e.label: _nan_metrics(run.fault is not None) for e in etas}
        return [out[r.run_id] for r in runs]
