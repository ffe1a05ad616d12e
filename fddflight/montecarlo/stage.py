"""The ``montecarlo`` stage: fly the draws, evaluate every eta on them, write estimates.

:func:`run_montecarlo` on a campaign's results folder ``results/<name>``:

1. expands the scenario's ``montecarlo`` section (:func:`~fddflight.montecarlo.expand.mc_draws`)
   and flies the draws not yet finished with :func:`fddflight.execution.batch.run_batch`
   into ``results/<name>/montecarlo/`` (a store like the campaign's: records, traces,
   ``runs.parquet``, resumable, local processes or Dask);
2. sets each eta's threshold as the grid does (``J_th = (1 + eps) J_f`` of the
   campaign's fault-free grid runs, :func:`~fddflight.montecarlo._evidence.grid_thresholds`):
   the question is how the *grid-tuned* threshold behaves on new draws;
3. evaluates the nominal and every tuned eta (``tuning/*.json``) on the stored draws
   (no new simulation for a new eta) and writes, atomically:
   ``estimates.json`` (everything, per eta and group), ``estimates.csv`` /
   ``estimates.parquet`` (the headline numbers, one row per eta and group),
   ``draws.parquet`` (per draw and eta: max theta, detection time) and
   ``summary.json`` (counts, timing, excluded draws).

Draws that do not finish ``ok`` (diverged, trim failure, error) are left out of the
estimates and listed in ``summary.json``: nothing is dropped silently.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

import pandas as pd

from fddflight.evidence.summary import METRIC_TYPES
from fddflight.execution.batch import BatchStats, run_batch
from fddflight.execution.expand import EXPAND_VERSION, campaign_identity
from fddflight.montecarlo import _evidence as ev
from fddflight.montecarlo.estimates import Settings, estimate, flat_rows
from fddflight.montecarlo.expand import MC_DIR, MC_VERSION, Draw, mc_draws, mc_points
from fddflight.scenario import Scenario
from fddflight.store import Location, Store, atomic_write_bytes, atomic_write_with, location

__all__ = ["MonteCarloError", "MonteCarloResult", "run_montecarlo", "run_stage"]

#: files of the estimates, in ``results/<name>/montecarlo/``
OUTPUTS = ("estimates.json", "estimates.csv", "estimates.parquet", "draws.parquet")


class MonteCarloError(ValueError):
    """The Monte Carlo stage cannot run (no section, no grid, bad folder); one line."""


@dataclass
class MonteCarloResult:
    """What :func:`run_montecarlo` did."""

    root: Location
    draws: int
    simulated: int
    reused: int
    excluded: dict[str, int]
    etas: list[str]
    estimates: list[dict[str, Any]]
    paths: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0
    simulation_seconds: float = 0.0

    def overall(self, label: str) -> dict[str, Any]:
        """The ``overall`` record of one eta."""
        return next(r for r in self.estimates if r["eta"] == label and r["group"] == "overall")


def _json(obj: Any) -> bytes:
    return (json.dumps(obj, indent=2, allow_nan=False) + "\n").encode()


def draws_table(
    draws: list[Draw],
    records: dict[str, dict[str, Any]],
    metrics: dict[str, Any],
    labels: list[str],
) -> pd.DataFrame:
    """The long table: one row per draw and eta (draws without metrics: one row, eta None)."""
    rows = []
    for d in draws:
        run = d.run
        rec = records.get(run.run_id, {})
        base: dict[str, Any] = {
            "run_id": run.run_id,
            "kind": "free" if run.fault is None else "fault",
            "point_index": d.point_index,
            "case": d.case,
            "draw": d.index,
            **run.point.as_dict(),
            "maneuver_id": run.maneuver.id,
            "disturbance_id": run.disturbance.id,
            "fault_id": None if run.fault is None else run.fault.id,
            "seed": run.seed,
            "gust_start_s": None if run.disturbance.gust is None else run.disturbance.gust.start_s,
            "gust_amplitude_fps": (
                None if run.disturbance.gust is None else run.disturbance.gust.amplitude_fps
            ),
            "status": str(rec.get("status", "missing")),
        }
        per = metrics.get(run.run_id)
        if not per:
            rows.append({**base, "eta": None, "max_theta": math.nan, "t_det": math.nan})
            continue
        for label in labels:
            m = per[label]
            rows.append(
                {
                    **base,
                    "eta": label,
                    "max_theta": m["max_theta"],
                    "t_det": m.get("t_det", math.nan),
                }
            )
    return pd.DataFrame(rows)


def run_montecarlo(
    store_dir: str | os.PathLike[str] | Location,
    *,
    scenario: Scenario | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    quiet: bool = False,
    simulate: Callable[..., Any] | None = None,
    lock_main: bool = True,
    stream: TextIO | None = None,
) -> MonteCarloResult:
    """The Monte Carlo stage on a campaign's results folder (see the module docstring).

    Parameters
    ----------
    store_dir : path or URL
        The campaign's results folder (its grid runs set ``J_th``), local or on an
        object store (``s3://bucket/prefix``): the draws and estimates go below it.
    scenario : Scenario, optional
        Default: the one in the folder's manifest. Must have a ``montecarlo`` section.
    jobs, scheduler : optional
        Parallel simulations (local processes, ``"local"`` Dask or a scheduler address).
    quiet : bool
        No progress.
    simulate : callable, optional
        Replaces the JSBSim plant (tests).
    lock_main : bool
        Hold the campaign folder's lock (False inside ``campaign run``, which holds it).
    stream : text stream, optional
        Progress (default stderr).

    Raises
    ------
    MonteCarloError
        No ``montecarlo`` section, not a results folder, no grid runs for ``J_th``, or
        a Monte Carlo store of another scenario or plant version.
    KeyboardInterrupt
        Ctrl-C: every draw finished so far is kept; rerun to resume.
    """
    from fddflight.store import StoreError

    t0 = time.perf_counter()
    root = location(store_dir)
    out = stream or sys.stderr

    def log(msg: str) -> None:
        if not quiet:
            print(msg, file=out, flush=True)

    try:
        given = scenario is not None
        if scenario is None:
            scenario = ev.scenario_of(root)
        main = Store.open(root)
    except (ev.EvidenceError, StoreError) as exc:
        raise MonteCarloError(str(exc)) from None
    mc = scenario.montecarlo
    if mc is None:
        raise MonteCarloError(
            f"{root}: scenario {scenario.name!r} has no montecarlo section (draws, points, ...)"
        )
    name, data, digest = campaign_identity(scenario)
    if main.scenario_hash != digest:
        raise MonteCarloError(
            f"{root}: the results were made by another scenario or plant version: "
            "rerun the campaign (--restart)"
        )
    if given and lock_main:  # a new montecarlo section: the folder's manifest records it
        # (open_for refuses a folder whose lock another process holds, and writes the
        # manifest atomically; it must not run under this process's own lock)
        try:
            Store.open_for(root, name=name, scenario=data, scenario_hash=digest)
        except StoreError as exc:
            raise MonteCarloError(str(exc)) from None
    mc_root = root / MC_DIR
    try:
        mc_store = Store.open_for(
            mc_root,
            name=name,
            scenario=data,
            scenario_hash=digest,
            extra={
                "expand_version": EXPAND_VERSION,
                "kind": "montecarlo",
                "mc_version": MC_VERSION,
            },
        )
    except StoreError as exc:
        raise MonteCarloError(str(exc)) from None
    draws = mc_draws(scenario)
    etas = ev.etas_of(scenario, root)
    labels = [e.label for e in etas]
    stats = BatchStats()
    lock = main.locked() if lock_main else contextlib.nullcontext()
    with lock, mc_store.locked():
        mc_store.clean_temp()
        try:
            jth, jth_how = ev.grid_thresholds(root, scenario, etas)
        except ev.EvidenceError as exc:
            raise MonteCarloError(str(exc)) from None
        n_points = len(mc_points(scenario))
        log(
            f"montecarlo {name}: {len(draws)} draws ({mc.draws} per point and case, "
            f"{n_points} points); etas {', '.join(labels)}"
        )
        ids = [d.run.run_id for d in draws]
        mc_store.write_run_ids(ids)
        recs = run_batch(
            [d.run for d in draws],
            scenario.fdd,
            mc_root,
            jobs,
            scheduler,
            quiet,
            t_d_s=float(scenario.requirements.t_d_s),
            simulate=simulate,
            desc="montecarlo",
            stats=stats,
        )
        records = {r["run_id"]: r for r in recs}
        mc_store.consolidate(types=METRIC_TYPES)
        try:
            metrics, left_out = ev.metrics_of_runs(mc_root, records, etas, jth, scenario)
        except ev.EvidenceError as exc:
            raise MonteCarloError(str(exc)) from None
        table = draws_table(draws, records, metrics, labels)
        settings = Settings(
            confidence=float(mc.confidence),
            run_hours=float(scenario.sim.duration_s) / 3600.0,
            t_d=float(scenario.requirements.t_d_s),
            detection_time_s=float(scenario.requirements.detection_time_s),
            bootstrap_resamples=int(mc.bootstrap_resamples),
            seed=int(scenario.seed),
        )
        ok = table[table["eta"].notna()]
        estimates = estimate(ok, {k: jth[k] for k in labels}, settings)
        excluded = dict(sorted(Counter(e.status for e in left_out).items()))
        payload = {
            "scenario": name,
            "scenario_hash": digest,
            "montecarlo": mc.model_dump(mode="json"),
            "requirements": scenario.requirements.model_dump(mode="json"),
            "etas": [
                {**e.as_dict(), "label": e.label, "source": e.source, "J_th": jth[e.label]}
                for e in etas
            ],
            "thresholds": jth_how,
            "settings": settings.__dict__,
            "draws": len(draws),
            "used": int(len(ok) // max(1, len(labels))),
            "excluded": excluded,
            "estimates": estimates,
        }
        paths = _write(mc_root, payload, estimates, table)
        elapsed = time.perf_counter() - t0
        summary = {
            "draws": len(draws),
            "simulated": stats.simulated,
            "reused": stats.reused,
            "simulation_statuses": stats.counts,
            "simulation_wall_time_s": round(stats.wall_time_s, 3),
            "wall_time_s": round(elapsed, 3),
            "jobs": jobs or os.cpu_count(),
            "scheduler": scheduler,
            "excluded": [e.as_dict() for e in left_out],
        }
        atomic_write_bytes(mc_root / "summary.json", _json(summary))
        paths["summary"] = str(mc_root / "summary.json")
        mc_store.update_manifest(
            last_montecarlo={
                "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "draws": len(draws),
                "simulated": stats.simulated,
                "wall_time_s": round(elapsed, 3),
            }
        )
    log(
        f"montecarlo: {len(draws)} draws ({stats.simulated} simulated now, {stats.reused} "
        f"reused), {elapsed:.1f} s; estimates in {mc_root}"
    )
    return MonteCarloResult(
        root=mc_root,
        draws=len(draws),
        simulated=stats.simulated,
        reused=stats.reused,
        excluded=excluded,
        etas=labels,
        estimates=estimates,
        paths=paths,
        seconds=elapsed,
        simulation_seconds=stats.wall_time_s,
    )


def _write(
    mc_root: Location, payload: dict[str, Any], estimates: list[dict[str, Any]], table: pd.DataFrame
) -> dict[str, str]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    flat = flat_rows(estimates)
    paths = {k.replace(".", "_"): mc_root / k for k in OUTPUTS}
    atomic_write_bytes(paths["estimates_json"], _json(payload))
    buf = io.StringIO()
    flat.to_csv(buf, index=False, float_format="%.6g")
    atomic_write_bytes(paths["estimates_csv"], buf.getvalue().encode())
    for key, df in (("estimates_parquet", flat), ("draws_parquet", table)):
        tab = pa.Table.from_pandas(df, preserve_index=False)
        atomic_write_with(paths[key], lambda tmp, t=tab: pq.write_table(t, tmp, compression="zstd"))
    return {k: str(v) for k, v in paths.items()}


def headline(result: MonteCarloResult) -> str:
    """A few lines per eta: the overall bounds (what ``campaign run`` prints)."""
    lines = []
    for label in result.etas:
        r = result.overall(label)
        parts = [f"{label}: J_th {float(r['J_th']):.4g}"]
        fa = r.get("false_alarm")
        if fa:
            parts.append(
                f"false alarms {fa['k']}/{fa['n']}, <= {float(fa['rate_per_hour_upper']):.3g}/h "
                f"({100 * fa['confidence']:g} %)"
            )
        pooled = (r.get("tail") or {}).get("exceedance")
        if pooled:
            fam = pooled["preferred"]
            parts.append(
                f"pooled {fam} tail at J_th {float(pooled[fam]['rate_per_hour']):.3g}/h "
                f"({float(pooled[fam]['expected']):.3g} alarms expected, "
                f"{r['tail']['observed']} seen)"
            )
        strat = r.get("tail_by_case") or {}
        if strat.get("preferred"):
            pref = strat["preferred"]
            parts.append(
                f"per-case tails {float(pref['rate_per_hour']):.3g}/h "
                f"({float(pref['expected_in_sample']):.3g} expected, {strat['observed']} seen; "
                f"worst {strat['worst']['case']})"
            )
        m = r.get("missed")
        if m:
            parts.append(f"missed {m['k']}/{m['n']}, P <= {float(m['upper_one_sided']):.3g}")
        q = r.get("detection_time")
        if q:
            parts.append("t_det " + " / ".join(f"{_s(x['estimate'])}" for x in q) + " (50/95/99 %)")
        lines.append("  " + "; ".join(parts))
    return "\n".join(lines)


def _s(v: Any) -> str:
    v = float(v)
    return "inf" if math.isinf(v) else f"{v:.2f} s"


def run_stage(ctx: Any) -> str:
    """The ``montecarlo`` stage of ``fddflight campaign run`` (``ctx``: a StageContext)."""
    result = run_montecarlo(
        ctx.store.root,
        scenario=ctx.scenario,
        jobs=ctx.jobs,
        scheduler=ctx.scheduler,
        quiet=ctx.quiet,
        simulate=getattr(ctx, "simulate", None),
        lock_main=False,
    )
    if not ctx.quiet:
        print(headline(result), flush=True)
    return f"{result.draws} draws, {result.simulated} new runs, {result.seconds:.0f} s"
