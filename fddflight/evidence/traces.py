"""One loader from a results folder to stacked traces: :func:`load_traces`.

Every verdict (Table 1, Table 2, the maps, the report, ``fddflight check``) is computed
from traces loaded here, under one set of rules:

- **Which runs**: the given ``run_ids``, else the folder's expected runs
  (``run_ids.txt``), else every record, in run-id order.
- **Status**: only runs that finished ``ok`` enter; any other status (``diverged``,
  ``trim_failed``, ``error``) and a run without a record (``missing``) is excluded.
- **Time step**: every run must have the scenario's ``sim.dt_s`` (its record's
  ``sim_dt_s``, relative tolerance 1e-12); another step is excluded (``other_dt``).
- **NaN**: a run whose ``u`` or ``y`` is not finite somewhere is excluded
  (``non_finite``, naming the first such row), never cut: a healthy run has finite
  signals, and a cut run would enter the criteria with a part of its flight.
- **Onset**: a fault run's first faulty row is
  :func:`fddflight.scenario.timing.onset_row` ``(fault_onset_s, dt)``, the plant's row;
  a fault run ending at or before it is excluded (``no_post_fault_rows``).
- An unreadable or empty trace is excluded (``unreadable``).

Nothing is dropped silently: :attr:`Traces.excluded` lists every run left out with its
status and reason. Each stacked run keeps its info (flight condition, maneuver,
disturbance, fault, onset) in :attr:`Traces.info`, in the trace set's row order
(fault-free runs first, then fault runs, each by run id).
"""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from fddflight.evidence.detector import residual_for
from fddflight.fdd.criteria import TraceSet
from fddflight.scenario.timing import onset_row
from fddflight.store import Store, StoreError, iter_records, location, read_columns

__all__ = [
    "INFO_KEYS",
    "SIGNALS",
    "EvidenceError",
    "ExcludedRun",
    "Traces",
    "is_fault_record",
    "load_traces",
    "scenario_of_results",
]

#: the signals every criterion derives from (the residual is linear in them)
SIGNALS = ("u_deg", "y_deg")
#: record keys kept in :attr:`Traces.info`: what a run is (people see these, not a hash)
INFO_KEYS = (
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
#: relative tolerance of the time-step rule
DT_RTOL = 1e-12


class EvidenceError(ValueError):
    """A results folder the evidence layer cannot read; ``str()`` is one line."""


@dataclass(frozen=True)
class ExcludedRun:
    """A run left out of a trace set, and why (``status``: the run's, or the rule's)."""

    run_id: str
    status: str
    reason: str = ""

    def as_dict(self) -> dict[str, str]:
        return {"run_id": self.run_id, "status": self.status, "reason": self.reason}

    def text(self) -> str:
        return f"{self.run_id}: {self.status}" + (f": {self.reason}" if self.reason else "")


@dataclass(frozen=True, eq=False)
class Traces:
    """Stacked traces of a results folder, each run's info, and the runs left out.

    Attributes
    ----------
    root : Path
        The folder read.
    dt : float
        The common sample time [s] (the scenario's).
    trace_set : TraceSet or None
        Fault-free runs first, then fault runs; None when no run is usable.
    info : pandas.DataFrame
        One row per trace-set row, same order: :data:`INFO_KEYS`, the first value of
        each extra column read (e.g. ``mach``), ``onset_row`` (-1 fault-free),
        ``onset_s`` (NaN fault-free), ``length`` and ``is_fault``.
    excluded : tuple of ExcludedRun
        Runs left out, by run id.
    ignored_extra : int
        Records in the folder that are not among the runs asked for (not used).
    records : mapping
        The record of each stacked run, by run id.
    """

    root: Path
    dt: float
    trace_set: TraceSet | None
    info: pd.DataFrame
    excluded: tuple[ExcludedRun, ...] = ()
    ignored_extra: int = 0
    records: Mapping[str, Mapping[str, Any]] = field(default_factory=dict, repr=False)

    @property
    def n_free(self) -> int:
        return 0 if self.trace_set is None else self.trace_set.n_free

    @property
    def n_fault(self) -> int:
        return 0 if self.trace_set is None else self.trace_set.n_fault

    @property
    def has_both(self) -> bool:
        """Fault-free and fault runs: what the criteria J_f, J_d, C_RB, C_DT need."""
        return self.n_free > 0 and self.n_fault > 0

    @property
    def free_info(self) -> pd.DataFrame:
        return self.info.iloc[: self.n_free]

    @property
    def fault_info(self) -> pd.DataFrame:
        return self.info.iloc[self.n_free :]

    @property
    def run_ids(self) -> tuple[str, ...]:
        return () if self.trace_set is None else self.trace_set.run_ids

    @property
    def excluded_ids(self) -> list[str]:
        return [e.run_id for e in self.excluded]

    def excluded_counts(self) -> dict[str, int]:
        return dict(sorted(Counter(e.status for e in self.excluded).items()))

    def describe(self, max_ids: int = 10) -> str:
        """One line: runs used and runs excluded (count per status, first ids)."""
        text = f"{self.n_free} fault-free + {self.n_fault} fault runs"
        if not self.excluded:
            return text + "; none excluded"
        counts = ", ".join(f"{k} {v}" for k, v in self.excluded_counts().items())
        text += f"; excluded {len(self.excluded)} ({counts}): "
        text += ", ".join(self.excluded_ids[:max_ids])
        more = len(self.excluded) - max_ids
        return text + (f" and {more} more" if more > 0 else "")


def is_fault_record(record: Mapping[str, Any]) -> bool:
    """A record of a fault run (a ``fault_id`` that is not None/NaN)."""
    fid = record.get("fault_id")
    return fid is not None and not (isinstance(fid, float) and math.isnan(fid))


def _wanted(root: Path, records: Mapping[str, Any], run_ids: Iterable[str] | None) -> list[str]:
    if run_ids is not None:
        return sorted(dict.fromkeys(run_ids))
    expected = root / "run_ids.txt"
    if expected.exists():
        return sorted(ln for ln in expected.read_text().splitlines() if ln)
    return sorted(records)


def load_traces(
    root: str | os.PathLike[str],
    scenario: Any = None,
    *,
    run_ids: Iterable[str] | None = None,
    records: Mapping[str, Mapping[str, Any]] | None = None,
    columns: Sequence[str] = (),
    threads: int | None = None,
) -> Traces:
    """Load a folder's usable runs under the rules of the module docstring.

    Parameters
    ----------
    root : path
        A results folder (``runs/<id>.json`` + ``traces/<id>.parquet``): the campaign's,
        or a stage's own (worst case, C_LF).
    scenario : Scenario, optional
        Gives the time step and the residual generator (``fdd``); default the one in
        the folder's manifest (:func:`scenario_of_results`).
    run_ids : iterable of str, optional
        Runs to load (default: ``run_ids.txt``, else every record).
    records : mapping, optional
        The records by run id, when the caller has them (else read from ``root``).
    columns : sequence of str
        Extra trace columns whose first value goes into :attr:`Traces.info`
        (e.g. ``("mach",)``); a run without one gets NaN.
    threads : int, optional
        Trace files read at once (default :func:`fddflight.store.traces.read_threads`:
        1 from a local folder, more from an object store).

    Returns
    -------
    Traces
    """
    root = location(root)
    if scenario is None:
        scenario = scenario_of_results(root)
    if records is None:
        records = {r["run_id"]: r for r in iter_records(root)}
    wanted = _wanted(root, records, run_ids)
    wanted_set = set(wanted)
    extra = sum(1 for r in records if r not in wanted_set)
    dt = float(scenario.sim.dt_s)
    excluded: list[ExcludedRun] = []
    usable: list[str] = []
    for rid in wanted:
        rec = records.get(rid)
        if rec is None:
            excluded.append(ExcludedRun(rid, "missing", "no record in the store"))
        elif rec.get("status") != "ok":
            excluded.append(ExcludedRun(rid, str(rec.get("status")), str(rec.get("reason") or "")))
        elif abs(float(rec.get("sim_dt_s", dt)) - dt) > DT_RTOL * dt:
            excluded.append(
                ExcludedRun(rid, "other_dt", f"step {rec['sim_dt_s']!r} s, the scenario's {dt!r} s")
            )
        else:
            usable.append(rid)

    extra_cols = tuple(c for c in columns if c not in SIGNALS)
    # the extra columns in the same pass as the signals: each file is read and verified once
    data = read_columns(
        root, usable, SIGNALS, threads=threads, records=records, optional=extra_cols
    )
    firsts = {
        rid: {c: _first_value(cols.get(c)) for c in extra_cols}
        for rid, cols in zip(usable, data, strict=True)
        if not isinstance(cols, str)
    }
    free: list[tuple[str, np.ndarray, np.ndarray, int]] = []
    fault: list[tuple[str, np.ndarray, np.ndarray, int]] = []
    for rid, cols in zip(usable, data, strict=True):
        if isinstance(cols, str):
            excluded.append(ExcludedRun(rid, "unreadable", cols))
            continue
        y, u = cols["y_deg"], cols["u_deg"]
        if y.size == 0:
            excluded.append(ExcludedRun(rid, "unreadable", "no rows"))
            continue
        bad = ~(np.isfinite(y) & np.isfinite(u))
        if bad.any():
            k = int(np.argmax(bad))
            excluded.append(ExcludedRun(rid, "non_finite", f"u/y not finite from row {k}"))
            continue
        rec = records[rid]
        if not is_fault_record(rec):
            free.append((rid, y, u, -1))
            continue
        on = onset_row(float(rec["fault_onset_s"]), dt)
        if on >= y.size:
            excluded.append(
                ExcludedRun(rid, "no_post_fault_rows", f"{y.size} rows end before onset row {on}")
            )
            continue
        fault.append((rid, y, u, on))
    excluded.sort(key=lambda e: e.run_id)
    runs = free + fault
    rows = []
    for rid, y, _, on in runs:
        rec = records[rid]
        row = {k: rec.get(k) for k in INFO_KEYS}
        row.update({c: firsts.get(rid, {}).get(c, math.nan) for c in extra_cols})
        row.update(
            onset_row=on,
            onset_s=float(rec["fault_onset_s"]) if on >= 0 else math.nan,
            length=int(y.size),
            is_fault=on >= 0,
        )
        rows.append(row)
    info = pd.DataFrame.from_records(
        rows, columns=[*INFO_KEYS, *extra_cols, "onset_row", "onset_s", "length", "is_fault"]
    )
    ts = None
    if runs:
        residual, k0 = residual_for(scenario.fdd, dt)
        ts = TraceSet.from_runs(
            [r[1] for r in runs],
            [r[2] for r in runs],
            dt,
            [None if r[3] < 0 else r[3] for r in runs],
            run_ids=[r[0] for r in runs],
            labels=[{k: records[r[0]].get(k) for k in INFO_KEYS} for r in runs],
            k0=k0,
            residual=residual,
        )
    return Traces(
        root=root,
        dt=dt,
        trace_set=ts,
        info=info,
        excluded=tuple(excluded),
        ignored_extra=extra,
        records={r[0]: records[r[0]] for r in runs},
    )


def _first_value(values: np.ndarray | None) -> float:
    """Row 0 of an extra column (NaN when the trace lacks it, it is empty or not finite)."""
    v = float(values[0]) if values is not None and values.size else math.nan
    return v if math.isfinite(v) else math.nan


def scenario_of_results(root: str | os.PathLike[str]) -> Any:
    """The validated scenario a results folder was run with (its manifest).

    Raises
    ------
    EvidenceError
        Not a fddflight results folder, or its manifest holds no valid scenario.
    """
    try:
        return Store.open(location(root)).scenario()
    except StoreError as exc:
        raise EvidenceError(str(exc)) from None
