"""The campaign: a scenario file in, a complete results folder out, resumable.

:func:`run_campaign` loads and validates the scenario, opens (or creates) the store,
expands the runs, skips those already finished, executes the rest (worker body:
:func:`execute_run`), consolidates ``runs.parquet`` and then runs the scenario's later
stages it is given (:mod:`fddflight.pipeline` composes them).

The worker body (:func:`fddflight.execution.worker.execute_run`) lives in
:mod:`fddflight.execution`, so tune and worst case run new simulations without
importing this stage.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TextIO

from fddflight.evidence.summary import METRIC_TYPES
from fddflight.execution.context import PRELOAD, campaign_context
from fddflight.execution.executor import ExecSummary, execute, one_line
from fddflight.execution.expand import (
    EXPAND_VERSION,
    campaign_identity,
    check_unique,
    iter_runs,
)
from fddflight.execution.worker import (
    FinishedRecord,
    RunTask,
    execute_task,
    lost_record,
)
from fddflight.store import (
    RETRY_STATUSES,
    DiskFull,
    Store,
    as_disk_full,
    location,
)
from fddflight.store.background import BackgroundCompaction
from fddflight.store.compact import compact_stores, compaction_enabled

Simulate = Callable[..., Any]

#: a later stage: called with the campaign's :class:`StageContext` after the simulation,
#: returns a one-line outcome (or None). The stages are composed by
#: :mod:`fddflight.pipeline` (this stage imports no other stage).
StageFn = Callable[["StageContext"], Any]


class Ahead(Protocol):
    """A later stage's work started while the stage before it runs (on CPU time that
    stage leaves idle; ``fddflight.worstcase.ahead``)."""

    def stop(self, during: str) -> str:
        """End it; what it did, ``"done ..."`` or ``"not done ..."``."""
        ...


#: ``ahead(ctx) -> Ahead | None``: start a stage's work ahead (None: nothing to do)
AheadFn = Callable[["StageContext"], Ahead | None]

#: the stores of search runs later stages write below the results folder (worst case,
#: C_LF amplitude cache, Monte Carlo draws): compacted after each stage
SEARCH_STORES = ("worstcase", "clf", "montecarlo")
#: the search store each stage reads and writes (no stage touches another's): after a
#: stage, the others are compacted in the background while the next stage runs
STAGE_STORES: dict[str, tuple[str, ...]] = {
    "tune": ("clf",),
    "worstcase": ("worstcase",),
    "montecarlo": ("montecarlo",),
}

#: a stage outcome holding this left runs out (a damaged trace...): the campaign exits 1
STAGE_EXCLUDED = "EXCLUDED"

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
            lines.append("  stages:")
            lines += [f"    {k}: {v}" for k, v in self.stages.items()]
            if all(
                v.startswith(("skipped (up to date", "skipped (not")) for v in self.stages.values()
            ):
                lines.append("  nothing to do: every stage is up to date")
        lines.append(f"  results: {self.store_dir}")
        return "\n".join(lines)


def run_stages(
    ctx: StageContext,
    requested: tuple[str, ...],
    stages: Mapping[str, StageFn],
    *,
    force: bool = False,
    ahead: Mapping[str, AheadFn] | None = None,
) -> dict[str, str]:
    """Run the requested later stages in order, each only when out of date (or
    ``force``); ``{stage: outcome}`` says what ran, what was skipped and why
    (:mod:`fddflight.campaign.uptodate`). While a stage runs, the next one's ``ahead``
    hook (if any) works beside it; its line is ``"<next> ahead"``."""
    from fddflight.campaign.uptodate import stage_inputs, stamp_time, why_out_of_date, write_stamp

    out: dict[str, str] = {}
    root = ctx.store.root
    compaction: BackgroundCompaction | None = None
    for name in requested:
        ahead_line: dict[str, str] = {}
        if name == "simulate":
            continue
        if ctx.simulation.interrupted:
            out[name] = "skipped (interrupted)"
            continue
        try:
            inputs = stage_inputs(root, name, ctx.scenario)
            reason = "forced (--force)" if force else why_out_of_date(root, name, inputs)
            if reason is None:
                out[name] = (
                    f"skipped (up to date: its inputs are unchanged since {stamp_time(root, name)})"
                )
                continue
            if compaction is not None and set(compaction.folders) & set(STAGE_STORES.get(name, ())):
                _settled(compaction, out)  # its store is this stage's
                compaction = None
            later = [s for s in requested[requested.index(name) + 1 :] if s != "simulate"]
            fly = _start_ahead(
                (ahead or {}).get(later[0]) if later else None, ctx, later, ahead_line
            )
            try:
                result = stages[name](ctx)
            finally:
                if fly is not None:  # its line follows the stage's own
                    ahead_line = {f"{later[0]} ahead": _stop_ahead(fly, name)}
            if compaction_enabled(root):
                # the search stores, each but the next stage's, while that stage runs
                _settled(compaction, out)
                busy = set(STAGE_STORES.get(later[0], ())) if later else set()
                compaction = _start_compaction(
                    root, [s for s in SEARCH_STORES if s not in busy], out
                )
            write_stamp(root, name, inputs)
        except Exception as exc:  # noqa: BLE001 - reported, the simulation is kept
            _stop_on(exc)
            out[name] = f"failed ({one_line(exc)})"
            out.update(ahead_line)
            continue
        why = f"out of date: {reason}" if not force else reason
        out[name] = f"done ({why})" if result is None else f"done ({result}; {why})"
        out.update(ahead_line)
    _settled(compaction, out)
    return out


def _stop_ahead(fly: Ahead, during: str) -> str:
    """``fly.stop(during)``; a failure to stop is its line, not the stage's."""
    try:
        return fly.stop(during)
    except Exception as exc:  # noqa: BLE001 - reported; the stage's own outcome stands
        _stop_on(exc)
        return f"not done (could not be stopped: {one_line(exc)})"


def _start_ahead(
    fn: AheadFn | None, ctx: StageContext, later: list[str], line: dict[str, str]
) -> Ahead | None:
    """The next stage's work ahead, or None; one that cannot start is its ``line``, not
    a failure (the stage itself does all its work then)."""
    if fn is None:
        return None
    try:
        return fn(ctx)
    except Exception as exc:  # noqa: BLE001 - reported; the next stage runs in full
        _stop_on(exc)
        line[f"{later[0]} ahead"] = f"not done (could not start: {one_line(exc)})"
        return None


def _start_compaction(
    root: Path, folders: list[str], out: dict[str, str]
) -> BackgroundCompaction | None:
    """A background compaction of ``folders``; one that cannot start (no process: too many
    open files, no memory) is the campaign's ``compaction: failed`` line, not the stage's."""
    try:
        return BackgroundCompaction(root, folders, context=campaign_context())
    except Exception as exc:  # noqa: BLE001 - reported; the per-run files stay
        _stop_on(exc)
        _note_compaction(out, f"failed ({one_line(exc)})")
        return None


def _settled(compaction: BackgroundCompaction | None, out: dict[str, str]) -> None:
    """Wait for a background compaction. What stops the campaign is raised; another
    error is ``out["compaction"]`` (the campaign exits 1; the stages' outputs are
    complete, and the per-run files it left are compacted after a later stage)."""
    if compaction is None:
        return
    try:
        result = compaction.wait()
    except Exception as exc:  # noqa: BLE001 - reported, as a stage's failure is
        _stop_on(exc)
        _note_compaction(out, f"failed ({one_line(exc)})")
        return
    if result.skipped:
        _note_compaction(out, skipped_note(result.skipped))


def _note_compaction(out: dict[str, str], line: str) -> None:
    """Add ``line`` to ``out["compaction"]``: every compaction of a campaign is noted,
    and a failure stays first (the exit code reads how the line starts)."""
    old = out.get("compaction")
    if old is None:
        out["compaction"] = line
    elif line in old:
        return
    elif line.startswith("failed") and not old.startswith("failed"):
        out["compaction"] = f"{line}; {old}"
    else:
        out["compaction"] = f"{old}; {line}"


def skipped_note(folders: Sequence[str]) -> str:
    """The one line for search stores a compaction left alone (another command's)."""
    names = ", ".join(f"{f}/" for f in folders)
    return f"{names} not compacted (in use by another fddflight command; a later stage compacts it)"


def compact_stage_store(root: object, stage: str) -> str | None:
    """After a stage run on its own (``fddflight tune``, ``worstcase``, ``montecarlo``):
    compact its search store (:data:`STAGE_STORES`), as the campaign does after it. The
    note for the user when the store was in use and left alone, else None. A full disk
    raises (``DiskFull``: the command's one line, exit 3)."""
    if not compaction_enabled(root):
        return None
    result = compact_stores(Path(str(root)), STAGE_STORES[stage])
    return skipped_note(result.skipped) if result.skipped else None


def _stop_on(exc: Exception) -> None:
    """Raise what stops the campaign: a full disk (one line), a lost store, workers
    that cannot start (any error with ``stop_execution``)."""
    full = as_disk_full(exc)
    if full is not None:
        raise full from None  # a full disk stops the campaign, one line
    if getattr(exc, "stop_execution", False):
        raise exc  # the store is gone (object store unreachable): no later stage can run


def _named_failures(root: Path, failures: list[str]) -> list[str]:
    """``"id: status: reason"`` lines as ``"<run name> [id]: status: reason"``
    (:func:`fddflight.scenario.naming.run_label`, from each run's record)."""
    if not failures:
        return failures
    from fddflight.scenario.naming import run_label
    from fddflight.store import find_record, parse_record

    out = []
    for line in failures:
        rid, sep, rest = line.partition(": ")
        record = parse_record(find_record(root, rid))
        out.append(f"{run_label(record)}{sep}{rest}" if record else line)
    return out


def _stage_order(only: Sequence[str], stages: Mapping[str, StageFn]) -> tuple[str, ...]:
    """``only`` in pipeline order (simulate first, then the order of ``stages``);
    ValueError for an unknown name."""
    known = ("simulate", *stages)
    bad = [s for s in only if s not in known]
    if bad:
        raise ValueError(f"unknown stage(s) {', '.join(bad)}; known: {', '.join(known)}")
    return tuple(s for s in known if s in set(only))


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
    batch_size: int | None = None,
    stream: TextIO | None = None,
    stages: Mapping[str, StageFn] | None = None,
    only: Sequence[str] | None = None,
    force: bool = False,
    ahead: Mapping[str, AheadFn] | None = None,
) -> CampaignSummary:
    """Run a scenario file's campaign into ``out_dir`` (default ``results/<name>``).

    Raises ``fddflight.scenario.ScenarioError`` for an invalid file and
    ``fddflight.store.StoreError`` for a store that cannot be used (another
    scenario's results without ``restart``, a folder in use); nothing is simulated
    then. Prints the summary to ``stream`` (default stdout) unless ``quiet``.

    ``simulate`` replaces ``fddflight.plant.sim.simulate`` (a picklable callable with
    its signature, e.g. :class:`fddflight.execution.fake.FakePlant`); ``max_in_flight``
    bounds the tasks submitted at once (default ``2 * jobs``); ``batch_size`` is the
    runs per Dask task (default: automatic, at most 100). Local workers are
    forked from a forkserver that imports the calling script as ``__mp_main__``: as
    with any multiprocessing code, guard a script's entry point with
    ``if __name__ == "__main__":``.

    ``stages`` maps the scenario's later stages (``tune``, ``worstcase``, ``report``)
    to their functions (:data:`fddflight.pipeline.STAGES`, which ``fddflight campaign
    run`` passes); a requested stage without one is a ``ValueError`` before anything is
    simulated.
    """
    from fddflight.execution.preflight import check_scheduler
    from fddflight.scenario.loader import load_scenario

    scenario = load_scenario(scenario_path)
    stages = dict(stages or {})
    wanted = tuple(scenario.stages) if only is None else _stage_order(only, stages)
    lacking = [s for s in wanted if s != "simulate" and s not in stages]
    if lacking:
        raise ValueError(
            f"{scenario_path}: no runner for stage(s) {', '.join(lacking)}: run the "
            "campaign through fddflight.pipeline.run_pipeline (or pass stages=)"
        )
    root = location(out_dir) if out_dir is not None else Path("results") / scenario.name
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
        if "simulate" in wanted:
            # sizes and checksums: a damaged run is redone. Only the statuses are kept
            # (a record is about 8 KB parsed: 8 GB at 10^6 runs; docs/scale.md)
            finished: dict[str, str] = {}
            for rid, record, bad in store.checked(ids):
                if bad is not None:
                    summary.redone.append(bad.describe())
                elif record["status"] not in RETRY_STATUSES:
                    finished[rid] = record["status"]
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
                    batch_size=batch_size,
                    recover=FinishedRecord(store_dir),
                )
            except DiskFull as exc:
                # the executor killed the workers: a write one of them was making is a
                # temporary file of a dead writer, removed now rather than on the rerun
                with contextlib.suppress(OSError):
                    store.clean_temp()
                raise exc.needing(_space_needed(store, ids)) from None
            if summary.interrupted:
                summary.stages["simulate"] = "interrupted"
            elif summary.skipped == len(ids):
                summary.stages["simulate"] = (
                    f"skipped (up to date: all {len(ids)} runs already finished)"
                )
            else:
                summary.stages["simulate"] = (
                    f"done ({len(ids) - summary.skipped} runs flown, {summary.skipped} "
                    "already finished)"
                )
        else:
            summary.stages["simulate"] = (
                "skipped (not in the scenario's stages)"
                if only is None
                else "skipped (not requested)"
            )
        store.clean_temp()
        verified: dict[str, str] = {}  # traces the compaction just checked, under our lock
        if compaction_enabled(store.root) and not summary.interrupted:
            # per-run traces into a few parts (docs/store.md)
            verified = store.compact().verified
        store.consolidate(types=METRIC_TYPES)
        status = store.status(verified=verified)
        summary.totals = status.counts
        summary.missing = status.missing or 0
        summary.failures = _named_failures(root, status.failed_ids)
        ctx = StageContext(scenario, store, summary, jobs, scheduler, quiet, simulate)
        summary.stages.update(run_stages(ctx, wanted, stages, force=force, ahead=ahead))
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


__all__ = [
    "Ahead",
    "AheadFn",
    "StageFn",
    "CampaignSummary",
    "StageContext",
    "run_campaign",
    "run_stages",
]


def _space_needed(store: Store, ids: list[str]) -> int:
    """Bytes the runs not finished yet will take, from the mean of those finished."""
    from fddflight.store.records import record_files

    done = len(record_files(store.root))  # per-run files and compacted records
    return store.bytes_per_run() * max(1, len(ids) - done)
