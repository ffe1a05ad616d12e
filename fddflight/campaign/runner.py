"""The campaign: a scenario file in, a complete results folder out, resumable.

:func:`run_campaign` loads and validates the scenario, opens (or creates) the store,
expands the runs, skips those already finished, executes the rest (worker body:
:func:`execute_run`), consolidates ``runs.parquet`` and then runs the scenario's later
stages through :data:`STAGES`.

:func:`execute_run` is what a worker does for one run: build the online detector from
the FDD config, fly the run (``fddflight.plant.sim.simulate`` unless a ``simulate``
hook is given, e.g. :class:`fddflight.campaign.fake.FakePlant` in tests), write the
trace, summarise it and write the record, in that order. It never raises for a bad
run: an exception becomes an ``error`` record.
"""

from __future__ import annotations

import datetime as _dt
import importlib
import math
import os
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from fddflight.campaign.executor import ExecSummary, execute, one_line
from fddflight.campaign.expand import (
    EXPAND_VERSION,
    campaign_identity,
    check_unique,
    iter_runs,
)
from fddflight.campaign.summary import METRIC_TYPES, METRICS, summarize
from fddflight.store import RETRY_STATUSES, DiskFull, Store, as_disk_full, write_record, write_trace

Simulate = Callable[..., Any]

#: later stages, by name: "module:function" called as ``function(ctx: StageContext)``
#: after the simulation stage. A stage whose module does not exist yet is reported
#: as skipped ("not built yet"), never silently dropped. Builders of tune, worstcase
#: and report add their entry point here.
STAGES: dict[str, str] = {
    "tune": "fddflight.tune.stage:run_stage",
    "worstcase": "fddflight.campaign.worstcase:run_stage",
    "report": "fddflight.report.stage:run_stage",
}

#: a stage outcome holding this left runs out (a damaged trace...): the campaign exits 1
STAGE_EXCLUDED = "EXCLUDED"

#: imported once by the forkserver, so every local worker starts with them loaded
PRELOAD = ("fddflight.campaign.runner", "fddflight.fdd.detector", "fddflight.plant.sim")

# --------------------------------------------------------------------------- worker side


def build_detector(fdd_config: Any, dt_s: float) -> Any:
    """The online detector (``fddflight.fdd.detector.OnlineDetector``) for an FDD config.

    ``threshold: null`` (derive ``(1 + eps) J_f`` later) gives an infinite threshold
    online: theta and r are still logged, the alarm column stays False.
    """
    from fddflight.fdd.detector import OnlineDetector
    from fddflight.fdd.evaluation import Narendra
    from fddflight.fdd.residual import LinearResidual

    res = fdd_config.residual
    if res.kind == "actuator_first_order":
        residual = LinearResidual.actuator_first_order(a=res.a_1ps, k0=res.k0_1ps, dt=dt_s)
    elif res.kind == "transfer_function":
        residual = LinearResidual.from_continuous(
            res.y_num, res.y_den, res.u_num, res.u_den, dt_s, method=res.method
        )
    else:  # pragma: no cover - the scenario union is closed
        raise ValueError(f"unknown residual kind {res.kind!r}")
    ev = fdd_config.evaluation
    narendra = Narendra(ev.alpha, ev.beta, ev.gamma_1ps, dt_s)
    threshold = math.inf if fdd_config.threshold is None else fdd_config.threshold
    return OnlineDetector(residual, narendra, threshold)


def _real_simulate() -> Simulate:
    from fddflight.plant.sim import simulate

    return simulate


def _status(value: Any) -> str:
    return str(getattr(value, "value", value))


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def base_record(run: Any) -> dict[str, Any]:
    """``run_id``, ``status``/``reason`` placeholders and the run's flattened inputs."""
    inputs = run.to_dict()
    inputs.pop("run_id", None)
    return {"run_id": run.run_id, "status": "error", "reason": "", **inputs}


#: the trace columns kept for search runs (worst case, C_LF): what the criteria, the
#: maps and a look at the flight need; a campaign's grid runs keep every column
SEARCH_TRACE_COLUMNS = (
    "t_s",
    "u_deg",
    "x_deg",
    "y_deg",
    "r_deg",
    "theta",
    "alarm",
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
) -> dict[str, Any]:
    """Fly one run, write its trace and its record to the store; return the record.

    The trace is written first, the record last (the record is the proof the run is
    finished). A run without rows (trim failure, early error) has no trace file.
    ``trace_columns`` keeps only those columns in the trace (the summary metrics are
    computed from all of them first); None keeps every column.
    """
    t0 = time.perf_counter()
    record = base_record(run)
    metrics: dict[str, Any] = dict.fromkeys(METRICS)
    trace: tuple[str | None, int, int | None, str | None] = (None, 0, None, None)
    try:
        monitor = build_detector(fdd_config, run.sim.dt_s) if fdd_config is not None else None
        result = (simulate or _real_simulate())(run, monitor=monitor)
        status, reason = _status(result.status), str(result.reason or "")
        columns = result.columns or {}
        n = len(next(iter(columns.values()))) if columns else 0
        if n > 0:
            meta = {
                "run": run.to_dict(),
                "status": status,
                "reason": reason,
                "plant": dict(result.metadata or {}),
                "fdd": None if fdd_config is None else fdd_config.model_dump(mode="json"),
            }
            kept = (
                columns
                if trace_columns is None
                else {k: v for k, v in columns.items() if k in trace_columns}
            )
            written = write_trace(store_dir, run.run_id, kept, meta)
            trace = (f"traces/{written.path.name}", *written[1:])
        onset = None if run.fault is None else float(run.fault.onset_s)
        metrics = summarize(columns, dt_s=run.sim.dt_s, fault_onset_s=onset, t_d_s=t_d_s)
    except Exception as exc:  # noqa: BLE001 - a bad run is a result, not a crash
        if getattr(exc, "stop_execution", False):
            raise  # a full disk: no run can finish, stop them all (see the executor)
        status, reason = "error", one_line(exc)
    record.update(status=status, reason=reason, **metrics)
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


def execute_task(task: RunTask) -> dict[str, Any]:
    """The executor's worker function: :func:`execute_run` on a :class:`RunTask`."""
    return execute_run(
        task.run,
        task.fdd,
        task.store_dir,
        simulate=task.simulate,
        t_d_s=task.t_d_s,
        trace_columns=task.trace_columns,
    )


# --------------------------------------------------------------------------- parent side


@dataclass
class StageContext:
    """What a later stage gets: the scenario, the store and how the campaign runs."""

    scenario: Any
    store: Store
    simulation: CampaignSummary
    jobs: int | None
    scheduler: str | None
    quiet: bool
    simulate: Simulate | None = None


@dataclass
class CampaignSummary:
    """The outcome of :func:`run_campaign`."""

    name: str
    store_dir: Path
    scenario_hash: str
    expected: int = 0
    skipped: int = 0  # finished before this campaign started (resume)
    execution: ExecSummary = field(default_factory=ExecSummary)
    totals: dict[str, int] = field(default_factory=dict)  # whole store, after the run
    missing: int = 0
    stages: dict[str, str] = field(default_factory=dict)  # stage -> done/skipped (why)/failed
    failures: list[str] = field(default_factory=list)  # "id: status: reason" (capped)
    redone: list[str] = field(default_factory=list)  # damaged runs simulated again
    moved_aside: Path | None = None

    @property
    def interrupted(self) -> bool:
        return self.execution.interrupted

    @property
    def failed(self) -> int:
        return sum(v for k, v in self.totals.items() if k != "ok")

    @property
    def all_ok(self) -> bool:
        return self.missing == 0 and self.failed == 0 and not self.interrupted

    def exit_code(self) -> int:
        """0: every run ok; 1: a run failed, diverged, is missing or a stage failed; 130: Ctrl-C."""
        if self.interrupted:
            return 130
        if not self.all_ok or any(
            v.startswith("failed") or STAGE_EXCLUDED in v for v in self.stages.values()
        ):
            return 1
        return 0

    def format(self) -> str:
        ex = self.execution
        lines = [
            f"campaign {self.name}: {self.expected} runs, {self.skipped} already finished, "
            f"{ex.done} run now in {ex.wall_time_s:.1f} s ({ex.runs_per_s:.2f} runs/s)"
            + (" -- interrupted" if self.interrupted else ""),
            "  store: "
            + ", ".join(f"{k} {v}" for k, v in self.totals.items())
            + f", missing {self.missing}",
        ]
        if ex.crashes:
            lines.append(f"  worker crashes: {ex.crashes}")
        if self.redone:
            lines.append(f"  damaged runs simulated again ({len(self.redone)}):")
            lines += [f"    {r}" for r in self.redone[:20]]
        if self.failures:
            lines.append(f"  not ok ({self.failed}):")
            lines += [f"    {f}" for f in self.failures[:20]]
            if self.failed > 20:
                lines.append(f"    ... {self.failed - 20} more: fddflight campaign status DIR")
        if self.stages:
            lines.append("  stages: " + "; ".join(f"{k} {v}" for k, v in self.stages.items()))
        lines.append(f"  results: {self.store_dir}")
        return "\n".join(lines)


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


def _resolve_stage(spec: str) -> Callable[[StageContext], Any] | None:
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            return None
        raise
    return getattr(module, attr, None)


def run_stages(ctx: StageContext, requested: tuple[str, ...]) -> dict[str, str]:
    """Run the requested later stages in order; ``{stage: outcome}``."""
    out: dict[str, str] = {}
    for name in requested:
        if name == "simulate":
            continue
        if ctx.simulation.interrupted:
            out[name] = "skipped (interrupted)"
            continue
        spec = STAGES.get(name)
        try:
            fn = _resolve_stage(spec) if spec else None
            if fn is None:
                out[name] = "skipped (not built yet)"
                continue
            result = fn(ctx)
        except Exception as exc:  # noqa: BLE001 - reported, the simulation is kept
            full = as_disk_full(exc)
            if full is not None:
                raise full from None  # a full disk stops the campaign, one line
            out[name] = f"failed ({one_line(exc)})"
            continue
        out[name] = "done" if result is None else f"done ({result})"
    return out


def run_campaign(
    scenario_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    restart: bool = False,
    quiet: bool = False,
    *,
    simulate: Simulate | None = None,
    max_in_flight: int | None = None,
    stream: TextIO | None = None,
) -> CampaignSummary:
    """Run a scenario file's campaign into ``out_dir`` (default ``results/<name>``).

    Raises ``fddflight.scenario.ScenarioError`` for an invalid file and
    ``fddflight.store.StoreError`` for a store that cannot be used (another
    scenario's results without ``restart``, a folder in use); nothing is simulated
    then. Prints the summary to ``stream`` (default stdout) unless ``quiet``.

    ``simulate`` replaces ``fddflight.plant.sim.simulate`` (a picklable callable with
    its signature, e.g. :class:`fddflight.campaign.fake.FakePlant`); ``max_in_flight``
    bounds the tasks submitted at once (default ``2 * jobs``). Local workers are
    forked from a forkserver that imports the calling script as ``__mp_main__``: as
    with any multiprocessing code, guard a script's entry point with
    ``if __name__ == "__main__":``.
    """
    from fddflight.campaign.preflight import check_scheduler
    from fddflight.scenario.loader import load_scenario

    scenario = load_scenario(scenario_path)
    root = Path(out_dir) if out_dir is not None else Path("results") / scenario.name
    name, data, digest = campaign_identity(scenario)
    check_scheduler(scheduler)  # before anything is created
    store = Store.open_for(
        root,
        name=name,
        scenario=data,
        scenario_hash=digest,
        restart=restart,
        extra={"expand_version": EXPAND_VERSION},
    )
    summary = CampaignSummary(
        name=name, store_dir=root, scenario_hash=digest, moved_aside=store.moved_aside
    )
    with store.locked():
        store.clean_temp()
        ids = check_unique(r.run_id for r in iter_runs(scenario))
        store.write_run_ids(ids)
        summary.expected = len(ids)
        if "simulate" in scenario.stages:
            check = store.verify(ids)  # sizes and checksums: a damaged run is redone
            finished = {
                k: r["status"]
                for k, r in check.records.items()
                if r["status"] not in RETRY_STATUSES
            }
            summary.redone = [b.describe() for b in check.bad]
            summary.skipped = len(finished)
            store_dir = str(root)
            t_d_s = float(scenario.requirements.t_d_s)
            tasks = (
                (run.run_id, RunTask(run, scenario.fdd, store_dir, t_d_s, simulate))
                for run in iter_runs(scenario)
                if run.run_id not in finished
            )
            try:
                summary.execution = execute(
                    tasks,
                    execute_task,
                    jobs=jobs,
                    scheduler=scheduler,
                    max_in_flight=max_in_flight,
                    total=len(ids) - summary.skipped,
                    quiet=quiet,
                    desc=name,
                    on_lost=lost_record(store_dir),
                    preload=PRELOAD,
                )
            except DiskFull as exc:
                raise exc.needing(_space_needed(store, ids)) from None
            summary.stages["simulate"] = "interrupted" if summary.interrupted else "done"
        else:
            summary.stages["simulate"] = "skipped (not in the scenario's stages)"
        store.clean_temp()
        store.consolidate(types=METRIC_TYPES)
        status = store.status()
        summary.totals = status.counts
        summary.missing = status.missing or 0
        summary.failures = status.failed_ids
        ctx = StageContext(scenario, store, summary, jobs, scheduler, quiet, simulate)
        summary.stages.update(run_stages(ctx, tuple(scenario.stages)))
        store.update_manifest(
            last_campaign={
                "finished": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                "runs": summary.expected,
                "counts": summary.totals,
                "missing": summary.missing,
                "ran": summary.execution.done,
                "wall_time_s": round(summary.execution.wall_time_s, 3),
                "jobs": jobs or os.cpu_count(),
                "scheduler": scheduler,
                "stages": summary.stages,
                "interrupted": summary.interrupted,
            }
        )
    if not quiet:
        print(summary.format(), file=stream or sys.stdout)
    return summary


def _space_needed(store: Store, ids: list[str]) -> int:
    """Bytes the runs not finished yet will take, from the mean of those finished."""
    done = sum(1 for p in store.runs_dir.glob("*.json"))
    return store.bytes_per_run() * max(1, len(ids) - done)


def campaign_status(store_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """What a results folder holds (for ``fddflight campaign status``)."""
    store = Store.open(store_dir)
    st = store.status()
    return {
        "name": st.name,
        "scenario_hash": st.scenario_hash,
        "expected": st.expected,
        "counts": st.counts,
        "done": st.done,
        "missing": st.missing,
        "invalid": st.invalid,
        "complete": st.complete,
        "failed": st.failed_ids,
        "manifest": store.manifest,
    }


__all__ = [
    "STAGES",
    "CampaignSummary",
    "RunTask",
    "StageContext",
    "build_detector",
    "campaign_status",
    "execute_run",
    "execute_task",
    "run_campaign",
    "run_stages",
]
