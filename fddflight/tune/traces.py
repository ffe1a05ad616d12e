"""Load a finished campaign store into a :class:`~fddflight.fdd.criteria.TraceSet`.

Only the ``u_deg`` and ``y_deg`` columns of each trace are read (pyarrow column
projection, several files at once on threads): that is all the residual needs, and
every criterion of the tuning derives from the residual.

Which runs go in:

- the store's expected runs (``run_ids.txt``; every record when there is none) with
  status ``ok``: the fault-free runs build ``J_f``, the fault runs ``J_d``/``C_DT``;
- a run that is not ``ok`` (``diverged``, ``trim_failed``, ``error``), has no record
  (``missing``), whose trace cannot be read (``unreadable``) or whose fault run ends
  before its onset (``no_post_fault_rows``) is **excluded and reported**:
  :attr:`LoadedTraces.excluded` lists each with its status and reason, and
  :meth:`LoadedTraces.describe` says how many. Nothing is dropped silently.

The fault onset row is the first row ``n`` with ``n dt >= onset_s - 1e-9`` (the
plant applies a fault to the command of every row with ``t >= onset_s - 1e-9``, so
``y_{n+1}`` is the first faulty measurement; see ``docs/architecture.md``).

Each run keeps a label (:data:`LABEL_KEYS`: point, maneuver, disturbance, fault)
in ``TraceSet.labels`` for plots and for naming the worst runs.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fddflight.fdd.criteria import TraceSet
from fddflight.fdd.residual import LinearResidual
from fddflight.plant.faults import onset_row
from fddflight.store import Store, StoreError, iter_records, read_columns

__all__ = [
    "LABEL_KEYS",
    "TRACE_COLUMNS",
    "ExcludedRun",
    "LoadedTraces",
    "TuneError",
    "load_trace_set",
    "residual_for",
    "scenario_from_store",
]

#: the trace columns the tuning reads
TRACE_COLUMNS = ("u_deg", "y_deg")
#: record keys copied into each run's label
LABEL_KEYS = (
    "run_id",
    "altitude_ft",
    "cas_kt",
    "mass_t",
    "cg_mac",
    "maneuver_id",
    "disturbance_id",
    "fault_id",
    "fault_kind",
    "fault_amplitude",
    "fault_onset_s",
)


class TuneError(ValueError):
    """Traces or settings the tuning cannot work with; ``str()`` is one line."""


@dataclass(frozen=True)
class ExcludedRun:
    """A run left out of the trace set, and why."""

    run_id: str
    status: str
    reason: str = ""

    def as_dict(self) -> dict[str, str]:
        return {"run_id": self.run_id, "status": self.status, "reason": self.reason}


@dataclass(frozen=True)
class LoadedTraces:
    """A store's usable runs as a trace set, with the runs left out.

    Attributes
    ----------
    trace_set : TraceSet
        Fault-free runs first, then fault runs (see :class:`TraceSet`); labels hold
        :data:`LABEL_KEYS` of each run.
    excluded : tuple of ExcludedRun
        Runs left out (not ``ok``, missing, unreadable), in run-id order.
    store_dir : Path
        The store read.
    dt : float
        Sample time [s].
    ignored_extra : int
        Records in the store that are not among its expected runs (not used).
    """

    trace_set: TraceSet
    excluded: tuple[ExcludedRun, ...]
    store_dir: Path
    dt: float
    ignored_extra: int = 0
    records: Mapping[str, Mapping[str, Any]] = field(default_factory=dict, repr=False)

    @property
    def excluded_ids(self) -> list[str]:
        return [e.run_id for e in self.excluded]

    def excluded_counts(self) -> dict[str, int]:
        return dict(sorted(Counter(e.status for e in self.excluded).items()))

    def describe(self, max_ids: int = 10) -> str:
        """One line: runs used and runs excluded (count per status, first ids)."""
        ts = self.trace_set
        text = f"{ts.n_free} fault-free + {ts.n_fault} fault runs"
        if self.excluded:
            counts = ", ".join(f"{k} {v}" for k, v in self.excluded_counts().items())
            ids = ", ".join(self.excluded_ids[:max_ids])
            more = len(self.excluded) - max_ids
            text += f"; excluded {len(self.excluded)} ({counts}): {ids}"
            if more > 0:
                text += f" and {more} more"
        else:
            text += "; none excluded"
        return text


def residual_for(fdd: Any, dt: float) -> tuple[LinearResidual, float | None]:
    """The residual generator of a scenario's ``fdd`` section and its ``k0`` (or None)."""
    res = fdd.residual
    if res.kind == "actuator_first_order":
        k0 = float(res.k0_1ps)
        return LinearResidual.actuator_first_order(float(res.a_1ps), k0, dt), k0
    if res.kind == "transfer_function":
        lin = LinearResidual.from_continuous(
            res.y_num, res.y_den, res.u_num, res.u_den, dt, method=res.method
        )
        return lin, None
    raise TuneError(f"unknown residual kind {res.kind!r}")  # pragma: no cover


def _label(record: Mapping[str, Any]) -> dict[str, Any]:
    return {k: record.get(k) for k in LABEL_KEYS}


def _is_missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def load_trace_set(
    store: Store | Path | str,
    *,
    fdd: Any = None,
    dt: float | None = None,
    residual: LinearResidual | None = None,
    run_ids: Iterable[str] | None = None,
    threads: int = 8,
    require_fault: bool = True,
) -> LoadedTraces:
    """The ok runs of a finished store as a :class:`TraceSet`; the others reported.

    Parameters
    ----------
    store : Store or path
        The results folder (``results/<name>``).
    fdd : FDDConfig, optional
        The scenario's ``fdd`` section: sets the trace set's default residual
        generator (and ``k0`` for a tuned pole ``a``). Default: the store
        manifest's scenario.
    dt : float, optional
        Sample time; default the records' ``sim_dt_s``.
    residual : LinearResidual, optional
        Overrides the residual built from ``fdd``.
    run_ids : iterable of str, optional
        Runs to load (default: the store's expected runs, else every record).
    threads : int
        Files read at once.
    require_fault : bool
        Raise :class:`TuneError` when no fault-free or no fault run is usable.

    Returns
    -------
    LoadedTraces
    """
    root = store.root if isinstance(store, Store) else Path(store)
    if not (root / "manifest.json").exists() and fdd is None:
        raise TuneError(f"{root}: not a fddflight results folder (no manifest.json)")
    if fdd is None:
        fdd = _manifest_scenario(root).fdd
    records = {r["run_id"]: r for r in iter_records(root)}
    if run_ids is None:
        expected_path = root / "run_ids.txt"
        if expected_path.exists():
            wanted = [ln for ln in expected_path.read_text().splitlines() if ln]
        else:
            wanted = sorted(records)
    else:
        wanted = list(run_ids)
    wanted_set = set(wanted)
    extra = sum(1 for r in records if r not in wanted_set)

    excluded: list[ExcludedRun] = []
    usable: list[str] = []
    for rid in sorted(wanted):
        rec = records.get(rid)
        if rec is None:
            excluded.append(ExcludedRun(rid, "missing", "no record in the store"))
        elif rec.get("status") != "ok":
            excluded.append(ExcludedRun(rid, str(rec.get("status")), str(rec.get("reason") or "")))
        else:
            usable.append(rid)
    if dt is None:
        dts = {float(records[r]["sim_dt_s"]) for r in usable if "sim_dt_s" in records[r]}
        if not dts:
            raise TuneError(f"{root}: no usable run with a sim_dt_s (nothing to tune on)")
        if len(dts) > 1 and max(dts) - min(dts) > 1e-12 * max(dts):
            raise TuneError(f"{root}: runs with different time steps {sorted(dts)}")
        dt = dts.pop()
    dt = float(dt)
    if residual is None:
        residual, k0 = residual_for(fdd, dt)
    else:
        k0 = getattr(fdd.residual, "k0_1ps", None) if fdd is not None else None

    data = read_columns(root, usable, TRACE_COLUMNS, threads=threads, records=records)
    ys: list[np.ndarray] = []
    us: list[np.ndarray] = []
    onsets: list[int | None] = []
    ids: list[str] = []
    labels: list[dict[str, Any]] = []
    for rid, cols in zip(usable, data, strict=True):
        rec = records[rid]
        if isinstance(cols, str):
            excluded.append(ExcludedRun(rid, "unreadable", cols))
            continue
        y, u = cols["y_deg"], cols["u_deg"]
        if y.size == 0 or not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
            excluded.append(ExcludedRun(rid, "unreadable", "empty or non-finite u/y"))
            continue
        onset_s = rec.get("fault_onset_s")
        onset = None
        if not _is_missing(rec.get("fault_id")) and not _is_missing(onset_s):
            onset = onset_row(float(onset_s), dt)
            if onset >= y.size:
                excluded.append(
                    ExcludedRun(rid, "no_post_fault_rows", f"{y.size} rows end before onset")
                )
                continue
        ys.append(y)
        us.append(u)
        onsets.append(onset)
        ids.append(rid)
        labels.append(_label(rec))
    excluded.sort(key=lambda e: e.run_id)
    n_fault = sum(o is not None for o in onsets)
    if require_fault and (n_fault == 0 or n_fault == len(onsets)):
        raise TuneError(
            f"{root}: need usable fault-free and fault runs, got {len(onsets) - n_fault} and "
            f"{n_fault} ({len(excluded)} excluded)"
        )
    if not ids:
        raise TuneError(f"{root}: no usable run ({len(excluded)} excluded)")
    ts = TraceSet.from_runs(
        ys, us, dt, onsets, run_ids=ids, labels=labels, k0=k0, residual=residual
    )
    return LoadedTraces(
        trace_set=ts,
        excluded=tuple(excluded),
        store_dir=root,
        dt=dt,
        ignored_extra=extra,
        records={rid: records[rid] for rid in ids},
    )


def _manifest_scenario(root: Path) -> Any:
    return scenario_from_store(root)


def scenario_from_store(store: Store | Path | str) -> Any:
    """The validated :class:`~fddflight.scenario.Scenario` a store was run with (its manifest)."""
    try:
        return (store if isinstance(store, Store) else Store.open(Path(store))).scenario()
    except StoreError as exc:
        raise TuneError(str(exc)) from None
