"""The worst-case stage: on a finished campaign folder, from the CLI or the campaign."""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, TextIO

from fddflight.evidence import EvidenceError, discover_etas, load_eta_file
from fddflight.execution.batch import (
    BatchStats,
    campaign_pool,
    finished_records,
)
from fddflight.execution.expand import EXPAND_VERSION, iter_runs
from fddflight.scenario import RunSpec, Scenario, WorstCaseOptions
from fddflight.store import Location, location
from fddflight.worstcase.algorithm import (
    DE_MUTATION,
    DE_RECOMBINATION,
    DE_TOL,
    REFINE_STEP0,
    REFINE_STEPS,
    SearchLog,
    WorstCaseResult,
    worst_case,
)
from fddflight.worstcase.archive import Archive
from fddflight.worstcase.backend import StoreBackend
from fddflight.worstcase.errors import WorstCaseError
from fddflight.worstcase.output import write_outputs
from fddflight.worstcase.space import DECIMALS, WORSTCASE_DIR, Space

if TYPE_CHECKING:
    from fddflight.store import Store

# --------------------------------------------------------------------------- entry points


def _stored_points(scenario: Scenario, backend: StoreBackend) -> Callable[[Archive], None]:
    """Add the points of earlier calls (records in the worst-case store) to the archive.

    Their ``found_by`` comes from the previous ``points.parquet`` (``earlier`` if unknown).
    """
    from fddflight.store import iter_records

    tags = _previous_tags(backend.wc_root / "points.parquet")

    def add(archive: Archive) -> None:
        spaces = {k: Space(scenario, k) for k in ("free", "fault")}
        todo: dict[tuple[str, str], list[RunSpec]] = {}
        for rec in iter_records(backend.wc_root):
            rid = rec["run_id"]
            if rid in archive.points or rec.get("status") == "error":
                continue
            run = _run_from_record(scenario, spaces, rec)
            if run is None or run.run_id != rid:
                continue  # not a point of this scenario's spaces
            kind = "fault" if run.fault is not None else "free"
            todo.setdefault((kind, tags.get(rid) or "earlier"), []).append(run)
        for (kind, tag), runs in sorted(todo.items()):
            for i in range(0, len(runs), 256):
                archive.evaluate_runs(spaces[kind], runs[i : i + 256], tag)

    return add


def _previous_tags(path: Location) -> dict[str, str]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq

        # through the store's reader: the same call on a folder and on an object store
        t = pq.read_table(
            pa.BufferReader(location(path).read_bytes()), columns=["run_id", "found_by"]
        )
    except Exception:  # noqa: BLE001 - no or unreadable earlier table: no tags
        return {}
    return {
        r: f
        for r, f in zip(
            t.column("run_id").to_pylist(), t.column("found_by").to_pylist(), strict=True
        )
        if f
    }


def _run_from_record(
    scenario: Scenario, spaces: Mapping[str, Space], rec: Mapping[str, Any]
) -> RunSpec | None:
    try:
        kind = "fault" if rec.get("fault_id") else "free"
        space = spaces[kind]
        if space.empty:
            return None
        x = space.encode(rec)
        run = space.run_for(x)
        fixed_ok = all(float(rec[ax]) == v for ax, v in space.fixed.items())
        return run if fixed_ok else None
    except (KeyError, ValueError, TypeError):
        return None


def scenario_of_store(root: str | os.PathLike[str] | Location) -> Scenario:
    """The scenario a campaign folder was run with; refused if made by another plant."""
    from fddflight.execution.expand import campaign_identity
    from fddflight.store import Store, StoreError

    root = location(root)
    try:
        store = Store.open(root)
        scenario = store.scenario()
    except StoreError as exc:
        raise WorstCaseError(str(exc)) from None
    if campaign_identity(scenario)[2] != store.scenario_hash:
        raise WorstCaseError(
            f"{root}: the results were made by another scenario or plant "
            "version: rerun the campaign (--restart)"
        )
    return scenario


def finished_grid(root: Location, scenario: Scenario) -> list[RunSpec]:
    """The campaign's finished grid runs (a damaged trace refused, named)."""
    from fddflight.store import Store

    grid = list(iter_runs(scenario))
    Store(root, {}).require_intact(r.run_id for r in grid)
    done = finished_records(root, (r.run_id for r in grid))
    if not done:
        raise WorstCaseError(f"{root}: no finished campaign runs: run the campaign first")
    return [r for r in grid if r.run_id in done]


def open_worstcase_store(root: Location, scenario: Scenario) -> Store:
    """The worst-case store below ``root`` (created, or checked to be this scenario's)."""
    from fddflight.execution.expand import campaign_identity
    from fddflight.store import Store

    name, data, digest = campaign_identity(scenario)
    return Store.open_for(
        root / WORSTCASE_DIR,
        name=name,
        scenario=data,
        scenario_hash=digest,
        extra={"expand_version": EXPAND_VERSION, "kind": "worstcase"},
    )


def held_backend(
    stack: contextlib.ExitStack,
    root: Location,
    wc_store: Store,
    scenario: Scenario,
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    simulate: Callable[..., Any] | None = None,
    stats: BatchStats | None = None,
    early_stop: bool = True,
) -> StoreBackend:
    """The backend every search of the campaign in ``root`` measures with: its
    worst-case store ``wc_store`` locked and cleaned, local workers (or a Dask cluster)
    kept, all for the life of ``stack``."""
    stack.enter_context(wc_store.locked())
    wc_store.clean_temp()
    pool = stack.enter_context(campaign_pool(jobs)) if scheduler is None else None
    if pool is not None:
        pool.prepare()  # the searches' threads use it: its forkserver starts from here
    address = _dask_address(stack, scheduler, jobs)
    return StoreBackend(
        scenario,
        root,
        root / WORSTCASE_DIR,
        jobs=jobs,
        scheduler=address,
        quiet=True,
        simulate=simulate,
        stats=stats,
        pool=pool,
        early_stop=early_stop,
    )


def run_worstcase(
    store_dir: str | os.PathLike[str] | Location,
    *,
    scenario: Scenario | None = None,
    etas: Sequence[str | os.PathLike[str]] | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    quiet: bool = False,
    simulate: Callable[..., Any] | None = None,
    options: WorstCaseOptions | None = None,
    lock_main: bool = True,
    stream: TextIO | None = None,
    early_stop: bool = True,
) -> WorstCaseResult:
    """The worst-case stage on a finished campaign in ``store_dir`` (``results/<name>``).

    Parameters
    ----------
    store_dir : path or URL
        The campaign's results folder (its grid runs must be there), local or on an
        object store (``s3://bucket/prefix``): the new runs and the tables go below it.
    scenario : Scenario, optional
        Default: the one in the folder's manifest.
    etas : sequence of str or path, optional
        Which etas to search: ``"nominal"`` or a tuning JSON file (``{"eta": ...}``).
        Default: the nominal and every ``tuning/*.json``. Table 2 always lists the
        nominal and every tuned eta, with values over every point known.
    jobs, scheduler : optional
        Parallel simulations (local processes, ``"local"`` Dask or a scheduler address).
    quiet : bool
        No progress.
    simulate : callable, optional
        Replaces the JSBSim plant (tests).
    options : WorstCaseOptions, optional
        Default ``scenario.worstcase_options``.
    lock_main : bool
        Hold the campaign folder's lock (False when called from inside the campaign,
        which holds it).
    stream : text stream, optional
        Where progress goes (default stderr).
    early_stop : bool
        End each new fault run at the last row its criteria read (the default; the
        results are those of full runs, see :mod:`fddflight.execution.stop`); False
        flies every run to its end.
    """
    from fddflight.execution.expand import campaign_identity
    from fddflight.store import Store

    root = location(store_dir)
    if scenario is None:
        scenario = scenario_of_store(root)
    options = options or scenario.worstcase_options
    out = stream or sys.stderr

    def log(msg: str) -> None:
        if not quiet:
            print(msg, file=out, flush=True)

    log.quiet = quiet  # type: ignore[attr-defined]  # the search's progress follows it

    all_etas = discover_etas(root, scenario)
    if etas is None:
        selected = [e.label for e in all_etas]
    else:
        selected = []
        for item in etas:
            if str(item) == "nominal":
                selected.append("nominal")
                continue
            try:
                spec = load_eta_file(item, scenario)
                match = [e for e in all_etas if e.label == spec.label]
                if match and match[0].key() != spec.key():
                    spec = load_eta_file(item, scenario, label=f"{spec.label}_file")
            except EvidenceError as exc:
                raise WorstCaseError(str(exc)) from None
            if not any(e.label == spec.label for e in all_etas):
                all_etas.append(spec)
            selected.append(spec.label)
    grid = finished_grid(root, scenario)
    wc_root = root / WORSTCASE_DIR
    name, _, digest = campaign_identity(scenario)
    wc_store = open_worstcase_store(root, scenario)
    main_store = Store.open(root)
    stats = BatchStats()
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    lock = main_store.locked() if lock_main else contextlib.nullcontext()
    with contextlib.ExitStack() as stack:
        stack.enter_context(lock)
        backend = held_backend(
            stack,
            root,
            wc_store,
            scenario,
            jobs=jobs,
            scheduler=scheduler,
            simulate=simulate,
            stats=stats,
            early_stop=early_stop,
        )
        log(
            f"worstcase {name}: etas {', '.join(e.label for e in all_etas)}; searching "
            f"{', '.join(selected)}; maxiter {options.maxiter}, popsize {options.popsize}, "
            f"refine {options.refine}"
        )
        result = worst_case(
            scenario,
            all_etas,
            backend,
            search=selected,
            options=options,
            grid_runs=grid,
            extra_points=_stored_points(scenario, backend),
            log=log,
            abort=backend.abort,
        )
        result.stats = stats
        result.seconds = time.perf_counter() - t0
        _merge_earlier_searches(result, wc_root)
        wall = result.seconds
        summary = {
            "scenario": name,
            "scenario_hash": digest,
            "etas": [e.as_dict() | {"label": e.label, "source": e.source} for e in all_etas],
            "searched": selected,
            "options": options.model_dump(),
            "design": {
                "de_tol": DE_TOL,
                "mutation": DE_MUTATION,
                "recombination": DE_RECOMBINATION,
                "refine_steps": REFINE_STEPS,
                "refine_step0": REFINE_STEP0,
                "decimals": DECIMALS,
            },
            "points": {
                "grid": sum(1 for p in result.archive.points.values() if p.source == "grid"),
                "search": sum(1 for p in result.archive.points.values() if p.source == "search"),
            },
            "evaluations": result.archive.requested,
            "simulated": stats.simulated,
            "reused_from_store": stats.reused,
            "simulation_statuses": stats.counts,
            "simulation_wall_time_s": round(stats.wall_time_s, 3),
            "wall_time_s": round(wall, 3),
            "parent_cpu_s": round(time.process_time() - cpu0, 3),
            "jobs": jobs or os.cpu_count(),
            "scheduler": scheduler,
            "searches": [s.as_dict() for s in result.searches],
        }
        result.paths = write_outputs(result, scenario, wc_root, summary)
        wc_store.update_manifest(
            last_worstcase={
                "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "simulated": stats.simulated,
                "wall_time_s": round(wall, 3),
                "searched": selected,
            }
        )
    log(
        f"worstcase: {stats.simulated} new simulations ({stats.reused} reused from the store), "
        f"{len(result.archive.points)} points, {wall:.1f} s; tables in {wc_root}"
    )
    return result


def _dask_address(stack: contextlib.ExitStack, scheduler: str | None, jobs: int | None) -> Any:
    """The scheduler to give each batch: ``"local"`` starts one LocalCluster for all."""
    if scheduler != "local":
        return scheduler
    import logging

    import dask
    from distributed import LocalCluster

    n = max(1, jobs or os.cpu_count() or 1)
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )
    stack.enter_context(cluster)
    return cluster.scheduler_address


def _merge_earlier_searches(result: WorstCaseResult, wc_root: Location) -> None:
    """Keep the search logs of etas not searched now from their earlier etas/<label>.json."""
    searched = {s.label for s in result.searches}
    for row in result.rows:
        if row["eta"] in searched:
            continue
        path = wc_root / "etas" / f"{row['eta']}.json"
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if [old.get(k) for k in ("alpha", "beta", "gamma", "a")] != [
            row[k] for k in ("alpha", "beta", "gamma", "a")
        ]:
            continue
        for s in old.get("searches") or []:
            try:
                result.searches.append(SearchLog(**s))
            except TypeError:
                continue
        row["searched"] = bool(old.get("searches"))


def run_stage(ctx: Any) -> str:
    """The ``worstcase`` stage of ``fddflight campaign run`` (``ctx``: a StageContext)."""
    root = ctx.store.root
    result = run_worstcase(
        root,
        scenario=ctx.scenario,
        jobs=ctx.jobs,
        scheduler=ctx.scheduler,
        quiet=ctx.quiet,
        simulate=getattr(ctx, "simulate", None),
        lock_main=False,
    )
    if not ctx.quiet:
        print(location(result.paths["table2_md"]).read_text(), end="", flush=True)
    stats = result.stats or BatchStats()
    return (
        f"{len(result.rows)} etas, {stats.simulated} new runs, "
        f"{result.seconds:.0f} s: {location(result.paths['table2_md']).relative_to(root)}"
    )
