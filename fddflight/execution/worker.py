"""What a worker does for one run: build the detector, fly, write the trace and the record.

:func:`execute_run` builds the online detector from the FDD config, flies the run
(``fddflight.plant.sim.simulate`` unless a ``simulate`` hook is given, e.g.
:class:`fddflight.execution.fake.FakePlant` in tests), writes the trace, summarises it
and writes the record, in that order. It never raises for a bad run: an exception
becomes an ``error`` record.
"""

from __future__ import annotations

import datetime as _dt
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from fddflight.evidence.detector import build_detector
from fddflight.evidence.summary import METRICS, summarize
from fddflight.execution.executor import one_line
from fddflight.execution.stop import StopRule, stop_for, stopped_fields
from fddflight.store import KEY_COLUMNS, Store, record_path, write_record, write_trace

Simulate = Callable[..., Any]


def _real_simulate() -> Simulate:
    from fddflight.plant.sim import simulate

    return simulate


def _status(value: Any) -> str:
    return str(getattr(value, "value", value))


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def trace_metadata_of(
    run: Any, status: str, reason: str, plant_metadata: Any, fdd_config: Any
) -> dict[str, Any]:
    """The key-value metadata of a trace (``fddflight.<key>``, keys in ``docs/store.md``).

    One definition for the campaign's traces and ``fddflight sim run``'s. The plant's
    traceback (of an error) is left out: it holds paths of this machine.
    """
    plant = {k: v for k, v in dict(plant_metadata or {}).items() if k != "traceback"}
    return {
        "run": run.to_dict(),
        "status": status,
        "reason": reason,
        "plant": plant,
        "fdd": None if fdd_config is None else fdd_config.model_dump(mode="json"),
    }


def base_record(run: Any) -> dict[str, Any]:
    """``run_id``, ``status``/``reason`` placeholders and the run's flattened inputs."""
    inputs = run.to_dict()
    inputs.pop("run_id", None)
    return {"run_id": run.run_id, "status": "error", "reason": "", **inputs}


#: record fields of a run flown under a stop rule (``docs/store.md``)
STOP_FIELDS = ("stop_rule", "stopped_at_s", "stop_reason")

#: the online detector's columns, never written to a trace: each is derived from the
#: trace's own u and y (``evidence.build_detector(fdd, dt).offline(y, u)``, equal to the
#: flight's to round-off; the trace's metadata holds the ``fdd`` flown), every reader
#: recomputes them for the eta it shows (the report, ``fddflight plot``), and the run's
#: record keeps what they gave in flight (``max_theta``, ``first_alarm_s``, ...). They
#: were a sixth of a trace's bytes.
DETECTOR_COLUMNS = ("r_deg", "theta", "alarm")

#: the trace columns kept for search runs (worst case, C_LF): what the criteria, the
#: maps and a look at the flight need; a campaign's grid runs keep every column but
#: :data:`DETECTOR_COLUMNS`
SEARCH_TRACE_COLUMNS = (
    "t_s",
    "u_deg",
    "x_deg",
    "y_deg",
    "altitude_ft",
    "cas_kt",
    "mach",
    "alpha_deg",
    "bank_deg",
    "nz_g",
    "load_factor",
)


def execute_run(
    run: Any,
    fdd_config: Any,
    store_dir: str | os.PathLike[str],
    *,
    simulate: Simulate | None = None,
    t_d_s: float | None = None,
    trace_columns: tuple[str, ...] | None = None,
    stop_rule: StopRule | None = None,
) -> dict[str, Any]:
    """Fly one run, write its trace and its record to the store; return the record.

    The trace is written first, the record last (the record is the proof the run is
    finished). A run without rows (trim failure, early error) has no trace file.
    ``trace_columns`` keeps only those columns in the trace (the summary metrics are
    computed from all of them first); None keeps every column but the online
    detector's (:data:`DETECTOR_COLUMNS`). ``stop_rule`` (search
    runs, :mod:`fddflight.execution.stop`) ends a fault run at the last row its criteria
    read; the record then holds ``stop_rule``, ``stopped_at_s`` and ``stop_reason``.
    """
    t0 = time.perf_counter()
    record = base_record(run)
    metrics: dict[str, Any] = dict.fromkeys(METRICS)
    trace: tuple[str | None, int, int | None, str | None] = (None, 0, None, None)
    try:
        monitor = build_detector(fdd_config, run.sim.dt_s) if fdd_config is not None else None
        stop = stop_for(stop_rule, run, fdd_config)
        fly = simulate or _real_simulate()
        result = fly(run, monitor=monitor) if stop is None else fly(run, monitor=monitor, stop=stop)
        status, reason = _status(result.status), str(result.reason or "")
        columns = result.columns or {}
        n = len(next(iter(columns.values()))) if columns else 0
        if stop_rule is not None:
            stopped = {"stop_rule": stop_rule.digest_for(run), **stopped_fields(result.metadata)}
        if n > 0:
            meta = trace_metadata_of(run, status, reason, result.metadata, fdd_config)
            if stop_rule is not None:
                meta["stop"] = stopped
            kept = {
                k: v
                for k, v in columns.items()
                if k not in DETECTOR_COLUMNS and (trace_columns is None or k in trace_columns)
            }
            keys = {k: record.get(k) for k in KEY_COLUMNS}  # what the run is, for a filter
            written = write_trace(store_dir, run.run_id, kept, meta, keys=keys)
            trace = (f"traces/{written.path.name}", *written[1:])
        onset = None if run.fault is None else float(run.fault.onset_s)
        thr = None if monitor is None else float(monitor.threshold)
        metrics = summarize(
            columns, dt_s=run.sim.dt_s, fault_onset_s=onset, t_d_s=t_d_s, threshold=thr
        )
    except Exception as exc:  # noqa: BLE001 - a bad run is a result, not a crash
        if getattr(exc, "stop_execution", False):
            raise  # a full disk: no run can finish, stop them all (see the executor)
        status, reason = "error", one_line(exc)
    record.update(status=status, reason=reason, **metrics)
    if stop_rule is not None:
        record.update(stopped if status != "error" else dict.fromkeys(STOP_FIELDS))
    record.update(
        wall_time_s=round(time.perf_counter() - t0, 6),
        worker=worker_name(),
        finished_at=_dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds"),
        trace_file=trace[0],
        trace_rows=trace[1],
        trace_bytes=trace[2],
        trace_checksum=trace[3],
    )
    write_record(store_dir, record)
    return record


@dataclass(frozen=True)
class RunTask:
    """What a worker receives for one run (small and picklable)."""

    run: Any
    fdd: Any
    store_dir: str
    t_d_s: float | None = None
    simulate: Simulate | None = None
    trace_columns: tuple[str, ...] | None = None
    stop_rule: StopRule | None = None


def execute_task(task: RunTask) -> dict[str, Any]:
    """The executor's worker function: :func:`execute_run` on a :class:`RunTask`."""
    return execute_run(
        task.run,
        task.fdd,
        task.store_dir,
        simulate=task.simulate,
        t_d_s=task.t_d_s,
        trace_columns=task.trace_columns,
        stop_rule=task.stop_rule,
    )


def lost_record(store_dir: str) -> Callable[[str, Any, str], dict[str, Any]]:
    """The executor's ``on_lost``: record a run whose worker returned none as ``error``."""

    def on_lost(run_id: str, payload: Any, reason: str) -> dict[str, Any]:
        record = base_record(payload.run) if isinstance(payload, RunTask) else {}
        record.update(run_id=run_id, status="error", reason=reason, **dict.fromkeys(METRICS))
        record.update(
            wall_time_s=None,
            worker=None,
            finished_at=_dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds"),
            trace_file=None,
            trace_rows=0,
            trace_bytes=None,
            trace_checksum=None,
        )
        write_record(store_dir, record)
        return record

    return on_lost


@dataclass(frozen=True)
class FinishedRecord:
    """The executor's ``recover`` (Dask batches): the stored record of a run finished
    at or after ``since`` (Unix time), else None.

    What a worker death mid-batch keeps: a run with such a record, and its trace intact
    (the record's size and checksum: a node that died with its files not yet written
    back can leave a record beside a torn trace), is not flown again. A record from
    before (a failed run that this execution redoes) does not count. The record's
    ``finished_at`` is the worker's clock, ``since`` the parent's: clocks may differ by
    less than the time between two executions (NTP keeps them to ms).
    """

    store_dir: str

    def __call__(self, run_id: str, payload: Any, since: float) -> dict[str, Any] | None:
        record, problem = Store(self.store_dir, {}).check_record(
            record_path(self.store_dir, run_id)
        )
        if record is None or problem is not None:
            return None
        try:
            finished = _dt.datetime.fromisoformat(str(record.get("finished_at")))
        except ValueError:
            return None
        return record if finished.timestamp() >= since - 1e-3 else None  # ms in the file


__all__ = [
    "FinishedRecord",
    "DETECTOR_COLUMNS",
    "SEARCH_TRACE_COLUMNS",
    "STOP_FIELDS",
    "RunTask",
    "base_record",
    "execute_run",
    "execute_task",
    "lost_record",
]
