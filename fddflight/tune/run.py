"""Tune a finished campaign: :func:`run_tuning` (the ``tune`` stage and ``fddflight tune``).

Loads the store's traces once, evaluates the nominal ``eta``, solves each requested
problem by differential evolution (:func:`fddflight.tune.optimize.solve`), computes
``C_LF`` where configured, takes the Pareto front from every evaluated point, and
writes ``results/<name>/tuning/`` (:mod:`fddflight.tune.output`, ``docs/tuning.md``).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fddflight.evidence.etas import LabelledEta, eta_label, tuning_dir
from fddflight.evidence.metrics import RunMetrics, evaluate_eta
from fddflight.evidence.table import results_rows, write_results_table
from fddflight.evidence.traces import Traces, load_traces, scenario_of_results
from fddflight.fdd.criteria import Criteria, Eta
from fddflight.scenario.naming import run_label
from fddflight.store import Store, location
from fddflight.store.lock import shared
from fddflight.tune.clf import CLF_DIR, ClfResult, ClfSearch, RunBatch
from fddflight.tune.errors import TuneError
from fddflight.tune.fast import GridEvaluator
from fddflight.tune.optimize import Archive, EvalPool, Solution, solve
from fddflight.tune.output import (
    _label,
    criteria_document,
    format_table1,
    publish_dir,
    staging_dir,
    table_row,
    write_json,
    write_pareto,
    write_table1,
)
from fddflight.tune.problems import PROBLEMS, ParameterSpace, non_dominated

__all__ = ["TuningReport", "run_tuning", "pareto_rows"]


@dataclass
class TuningReport:
    """What :func:`run_tuning` did and wrote."""

    store_dir: Path
    out_dir: Path
    scenario: str
    name: str | None
    loaded: Traces
    nominal: dict[str, Any]
    solutions: dict[str, Solution]
    documents: dict[str, dict[str, Any]]
    table: list[dict[str, Any]]
    pareto: list[dict[str, Any]]
    files: list[Path]
    wall_time_s: float
    setup_time_s: float
    evaluations: int
    clf: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """One line for the campaign summary."""
        parts = []
        for problem, doc in self.documents.items():
            c = doc["criteria"]
            text = f"{eta_label(problem, self.name)} C_RB {c['C_RB']:.3g}"
            if c["C_DT"] is not None and math.isfinite(c["C_DT"]):
                text += f", C_DT {c['C_DT']:.3g} s"
            if c.get("C_LF") is not None:
                text += f", C_LF {c['C_LF']:.3g}"
            if not doc["feasible"]:
                text += " (infeasible)"
            parts.append(text)
        return (
            "; ".join(parts)
            + f"; {self.evaluations} evaluations in {self.wall_time_s:.1f} s -> {self.out_dir}"
        )

    def format(self) -> str:
        """Table 1 and its notes, as printed at the end."""
        unit = (self.clf or {}).get("amplitude_field", "")
        which = "" if self.name is None else f", tuning {self.name!r}"
        lines = [
            f"Table 1 ({self.scenario}{which}, grid: {self.loaded.describe()})",
            "",
            format_table1(self.table, unit=unit),
            "",
        ]
        lines += [f"- {n}" for n in self.notes]
        lines.append(f"files: {self.out_dir}")
        return "\n".join(lines)


def _criteria_rows_equal(a: float, b: float) -> bool:
    return a == b or (math.isinf(a) and math.isinf(b)) or abs(a - b) <= 1e-12 * max(abs(a), abs(b))


def pareto_rows(archive: Archive, crb_max: float = 1.0) -> list[dict[str, Any]]:
    """Non-dominated archive points: ``(C_RB, C_DT)`` front, and ``(C_RB, C_DT, C_LF)``
    among the points with a ``C_LF`` (deduplicated by ``eta``, sorted by ``C_RB``)."""
    if not len(archive):
        return []
    cols = {c: archive.column(c) for c in Archive.COLUMNS}
    keys = np.stack(
        [cols["alpha"], cols["beta"], cols["gamma"], np.nan_to_num(cols["a"], nan=-1.0)], 1
    )
    _, first = np.unique(keys, axis=0, return_index=True)
    first = np.sort(first)
    out: list[dict[str, Any]] = []
    fronts = [("C_RB-C_DT", np.stack([cols["C_RB"], cols["C_DT"]], 1))]
    if np.any(np.isfinite(cols["C_LF"])):
        fronts.append(("C_RB-C_DT-C_LF", np.stack([cols["C_RB"], cols["C_DT"], cols["C_LF"]], 1)))
    for name, pts in fronts:
        mask = np.zeros(len(archive), dtype=bool)
        mask[first] = non_dominated(pts[first])
        idx = np.flatnonzero(mask)
        idx = idx[np.lexsort((cols["C_DT"][idx], cols["C_RB"][idx]))]
        for i in idx.tolist():
            a = cols["a"][i]
            alpha, beta = float(cols["alpha"][i]), float(cols["beta"][i])
            out.append(
                {
                    "front": name,
                    "source": str(cols["source"][i]),
                    "alpha": alpha,
                    "beta": beta,
                    "gamma": float(cols["gamma"][i]),
                    "a": None if math.isnan(a) else float(a),
                    "beta_over_alpha": beta / alpha if alpha > 0 else None,
                    "C_RB": float(cols["C_RB"][i]),
                    "C_DT_s": float(cols["C_DT"][i]),
                    "C_LF": None if math.isnan(cols["C_LF"][i]) else float(cols["C_LF"][i]),
                    "missed": int(cols["missed"][i]),
                    "feasible": bool(cols["C_RB"][i] <= crb_max),
                }
            )
    return out


def run_tuning(
    store: Store | Path | str,
    *,
    scenario: Any = None,
    problems: Sequence[str] | None = None,
    workers: int | Callable[..., Any] | None = None,
    seed: int | np.random.Generator | None = None,
    maxiter: int | None = None,
    popsize: int | None = None,
    tol: float | None = None,
    polish: bool | None = None,
    run_batch: RunBatch | None = None,
    clf: bool | str = "auto",
    clf_bracket: tuple[float, float] | None = None,
    pareto_levels: int = 0,
    crb_max: float = 1.0,
    log_scale: str | bool = "auto",
    out_dir: Path | str | None = None,
    log: Callable[[str], None] | None = None,
    name: str | None = None,
) -> TuningReport:
    """Solve the tuning problems on a finished store and write ``tuning/``.

    Parameters
    ----------
    store : Store or path
        The campaign's results folder.
    scenario : Scenario, optional
        Default: the one in the store's manifest.
    problems : sequence of str, optional
        Default ``scenario.tuning.problems``.
    workers : int or map-like, optional
        Processes for the objective evaluations (default ``tuning.workers``; -1 all
        cores). The answers do not depend on it.
    seed : int or Generator, optional
        DE seed of every problem (default the scenario's ``seed``).
    maxiter, popsize, tol, polish : optional
        Override ``scenario.tuning``'s (the store is untouched).
    run_batch : callable, optional
        ``run_batch(runs, store_dir) -> records``; needed when ``C_LF`` is computed.
    clf : "auto", True or False
        ``C_LF``: "auto" when a problem needs it (then also for every Table 1 row);
        True also without such a problem (needs ``tuning.clf_fault``).
    clf_bracket : (float, float), optional
        Overrides ``tuning.clf_bracket`` (another bracket is another amplitude tree:
        its amplitudes are cached beside the first one's).
    pareto_levels : int
        Besides the archive's front, solve ``min C_DT s.t. C_RB <= c`` for this many
        ``c`` between the least ``C_RB`` found and ``crb_max`` (epsilon constraint).
    crb_max : float
        The constraint ``C_RB <= crb_max`` (1 in the paper).
    log_scale : "auto", True or False
        See :class:`ParameterSpace`.
    out_dir : path, optional
        Default ``<store>/tuning`` (``<store>/tunings/<name>`` with ``name``). The folder
        is replaced whole when the tuning is done (:func:`publish_dir`): no file of an
        earlier tuning of that name survives; other tunings are untouched.
    log : callable, optional
        Progress lines (default: none).
    name : str, optional
        A named tuning (``fddflight tune DIR --name NAME``): its etas are labelled
        ``<name>/<problem>`` everywhere (:func:`fddflight.evidence.eta_label`).

    Returns
    -------
    TuningReport
    """
    t_start = time.perf_counter()
    tuning_name = name  # ``name`` is a loop variable below
    quiet = log is None  # progress bars and lines go with the log
    log = log or (lambda _m: None)
    root = store.root if isinstance(store, Store) else location(store)
    if scenario is None:
        scenario = scenario_of_results(root)
    tuning = scenario.tuning
    if tuning is None:
        raise TuneError(f"scenario {scenario.name!r} has no tuning section")
    probs = list(problems) if problems else list(tuning.problems)
    for p in probs:
        if p not in PROBLEMS:
            raise TuneError(f"unknown problem {p!r}; known: {', '.join(PROBLEMS)}")
    if len(set(probs)) != len(probs):
        raise TuneError("a problem is named twice")
    needs_clf = any(PROBLEMS[p].needs_clf for p in probs)
    if clf is False and needs_clf:
        raise TuneError("problems min_clf and weighted need C_LF")
    want_clf = needs_clf or clf is True
    if want_clf and tuning.clf_fault is None:
        raise TuneError("C_LF needs tuning.clf_fault and tuning.clf_bracket in the scenario")
    if want_clf and run_batch is None:
        raise TuneError("C_LF simulates new fault amplitudes: a run_batch callable is needed")
    req = scenario.requirements
    t_d, eps = float(req.t_d_s), float(req.eps)
    try:
        final = location(out_dir) if out_dir is not None else tuning_dir(root, tuning_name)
    except ValueError as exc:
        raise TuneError(str(exc)) from None

    # every tuning that runs C_LF holds clf/ shared: any number share its runs, and no
    # compaction moves them while one reads them (taken once the inputs are checked)
    with shared(root / CLF_DIR) if want_clf else nullcontext():
        loaded = load_traces(root, scenario)
        if not loaded.has_both:
            raise TuneError(
                f"{root}: need usable fault-free and fault runs, got {loaded.n_free} and "
                f"{loaded.n_fault} ({len(loaded.excluded)} excluded)"
            )
        ts = loaded.trace_set
        assert ts is not None
        log(f"tune {scenario.name}: {loaded.describe()}")
        try:
            space = ParameterSpace.from_scenario(scenario, log_scale)
        except ValueError as exc:
            raise TuneError(f"tuning.parameters: {exc}") from None
        a_fixed = space.fixed.get("a")
        grid = GridEvaluator(
            ts, t_d, eps, gamma_range=space.gamma_range(), a=a_fixed, tune_a=space.tunes_a
        )
        setup = time.perf_counter() - t_start
        clf_search = None
        if want_clf:
            clf_search = ClfSearch(
                scenario,
                root,
                run_batch,
                residual=ts.residual,
                k0=ts.k0,
                bracket=clf_bracket,
                log=log,
                quiet=quiet,
            )
        seed = scenario.seed if seed is None else seed
        opts = {
            "popsize": int(popsize if popsize is not None else tuning.popsize),
            "maxiter": int(maxiter if maxiter is not None else tuning.maxiter),
            "tol": float(tol if tol is not None else tuning.tol),
            "polish": bool(polish if polish is not None else tuning.polish),
        }
        workers = tuning.workers if workers is None else workers
        archive = Archive()
        solutions: dict[str, Solution] = {}
        sweep: list[Solution] = []
        with EvalPool(grid, workers) as pool:
            for p in probs:
                log(f"  {p}: {PROBLEMS[p].title} (eq. {PROBLEMS[p].equation}), seed {seed!r}")
                sol = solve(
                    p,
                    space,
                    pool,
                    seed=seed,
                    clf=clf_search,
                    weights=tuple(tuning.weights),
                    crb_max=crb_max,
                    archive=archive,
                    log=log,
                    quiet=quiet,
                    **opts,
                )
                solutions[p] = sol
                log(
                    f"  {p}: eta {sol.eta}, C_RB {sol.metrics.C_RB:.4g}, "
                    f"C_DT {sol.metrics.C_DT:.4g} s, {sol.optimizer['nfev']} evaluations, "
                    f"{sol.optimizer['wall_time_s']:.1f} s"
                )
            if pareto_levels > 0:
                crb_seen = archive.column("C_RB")
                lo = float(np.nanmin(crb_seen)) if len(archive) else crb_max
                if lo < crb_max:
                    for c in np.geomspace(lo * 1.0001, crb_max, int(pareto_levels)):
                        sweep.append(
                            solve(
                                "min_cdt",
                                space,
                                pool,
                                seed=seed,
                                crb_max=float(c),
                                archive=archive,
                                archive_source=f"min_cdt|C_RB<={c:.4g}",
                                log=log,
                                **opts,
                            )
                        )
                else:
                    log(f"  pareto sweep skipped: least C_RB found {lo:.4g} >= {crb_max:g}")

        # -------------------------------------------------------------- the answers' criteria
        ev = scenario.fdd.evaluation
        nominal_eta = Eta(float(ev.alpha), float(ev.beta), float(ev.gamma_1ps), None)
        entries: list[tuple[str, str, Eta, Solution | None]] = [("-", "nominal", nominal_eta, None)]
        entries += [(str(i + 1), p, s.eta, s) for i, (p, s) in enumerate(solutions.items())]
        full: dict[str, Criteria] = {}
        per_run: dict[str, RunMetrics] = {}
        for _, name, eta, sol in entries:
            crit, per_run[name] = evaluate_eta(ts, eta, t_d, eps)
            full[name] = crit
            if sol is not None and not _criteria_rows_equal(crit.C_RB, sol.metrics.C_RB):
                raise TuneError(  # pragma: no cover - the fast path is exact by construction
                    f"{name}: fast C_RB {sol.metrics.C_RB!r} != evaluate {crit.C_RB!r}"
                )
        clf_results: dict[str, ClfResult | None] = {name: None for _, name, _, _ in entries}
        if clf_search is not None:
            for _, name, _, sol in entries:
                if sol is not None and sol.clf is not None:
                    clf_results[name] = sol.clf
            todo = [(name, eta) for _, name, eta, _ in entries if clf_results[name] is None]
            if todo:
                log(f"  C_LF of {', '.join(n for n, _ in todo)}")
                found = clf_search.search([e for _, e in todo], [full[n].J_f for n, _ in todo])
                for (name, _), res in zip(todo, found, strict=True):
                    clf_results[name] = res

        traces_info = {
            "store": str(root),
            "n_free": ts.n_free,
            "n_fault": ts.n_fault,
            "dt_s": ts.dt,
            "excluded": [e.as_dict() for e in loaded.excluded],
            "excluded_counts": loaded.excluded_counts(),
            "ignored_extra_records": loaded.ignored_extra,
        }
        scen = {"name": scenario.name, "hash": Store.open(root).scenario_hash}
        clf_info = None
        if clf_search is not None:
            clf_info = {
                "fault": clf_search.fault_id,
                "amplitude_field": clf_search.unit,
                "bracket": [clf_search.lo, clf_search.hi],
                "rel_tol": clf_search.rel_tol,
            }
        out = staging_dir(final)
        try:
            files, table, documents, nominal_doc = _write_folder(
                out,
                entries,
                full,
                per_run,
                clf_results,
                loaded,
                space,
                clf_info,
                traces_info,
                scen,
                crb_max,
                tuning_name,
            )
            pareto = pareto_rows(archive, crb_max)
            files.append(write_pareto(out, pareto))
            notes = _notes(loaded, solutions, full, crb_max, archive, sweep, space)
            unit = "" if clf_search is None else clf_search.unit
            files += list(write_table1(out, table, notes=notes, unit=unit))
            publish_dir(out, final)
        except BaseException:
            import shutil

            shutil.rmtree(out, ignore_errors=True)
            raise
        files = [final / p.name for p in files]
        wall = time.perf_counter() - t_start
        report = TuningReport(
            store_dir=root,
            out_dir=final,
            scenario=scenario.name,
            name=tuning_name,
            loaded=loaded,
            nominal=nominal_doc,
            solutions=solutions,
            documents=documents,
            table=table,
            pareto=pareto,
            files=files,
            wall_time_s=wall,
            setup_time_s=setup,
            evaluations=len(archive),
            clf=None if clf_search is None else clf_search.describe(),
            notes=notes,
        )
        return report


def _write_folder(
    out: Path,
    entries: list[tuple[str, str, Eta, Solution | None]],
    full: dict[str, Criteria],
    per_run: dict[str, RunMetrics],
    clf_results: dict[str, ClfResult | None],
    loaded: Traces,
    space: ParameterSpace,
    clf_info: dict[str, Any] | None,
    traces_info: dict[str, Any],
    scen: dict[str, Any],
    crb_max: float,
    tuning_name: str | None,
) -> tuple[list[Path], list[dict[str, Any]], dict[str, dict[str, Any]], dict[str, Any]]:
    """The per-eta JSON files and the per-run table of one tuning, into ``out``."""
    ts = loaded.trace_set
    documents: dict[str, dict[str, Any]] = {}
    files: list[Path] = []
    table: list[dict[str, Any]] = []
    nominal_doc: dict[str, Any] = {}
    for opt, name, eta, sol in entries:
        spec = PROBLEMS.get(name)
        doc = criteria_document(
            name,
            eta,
            full[name],
            ts,
            equation=None if spec is None else spec.equation,
            title="nominal eta of the scenario's fdd section" if spec is None else spec.title,
            criteria_used=() if spec is None else spec.criteria,
            feasible=None if sol is None else sol.feasible,
            crb_max=crb_max,
            clf=clf_results[name],
            clf_info=clf_info,
            parameters=None if sol is None else space.describe(),
            at_bounds=None if sol is None else space.at_bounds(eta),
            optimizer=None if sol is None else sol.optimizer,
            traces=traces_info,
            scenario=scen,
        )
        doc["tuning_name"] = tuning_name
        doc["label"] = name if sol is None else eta_label(name, tuning_name)
        files.append(write_json(out / f"{name}.json", doc))
        if sol is not None:
            documents[name] = doc
        else:
            nominal_doc = doc
        table.append(table_row(opt, doc))
    # per-run table labels are the discovery labels (nominal, <problem>, <name>/<problem>)
    labels = {n: (n if s is None else eta_label(n, tuning_name)) for _, n, _, s in entries}
    labelled = [LabelledEta(labels[n], e, f"{n}.json") for _, n, e, _ in entries]
    runs = {labels[n]: m for n, m in per_run.items()}
    files += list(write_results_table(results_rows(loaded.info, labelled, runs, "grid"), out))
    return files, table, documents, nominal_doc


def _notes(
    loaded: Traces,
    solutions: dict[str, Solution],
    full: dict[str, Criteria],
    crb_max: float,
    archive: Archive,
    sweep: list[Solution],
    space: ParameterSpace,
) -> list[str]:
    ts = loaded.trace_set

    def who(row: int) -> str:
        return run_label(_label(ts, row))

    notes = [f"grid traces: {loaded.describe()}"]
    nom = full["nominal"]
    notes.append(
        f"nominal: J_f {nom.J_f:.4g} from {who(nom.worst_free)}, J_d {nom.J_d:.4g} from "
        f"{who(nom.worst_fault)}"
    )
    for name, sol in solutions.items():
        c = full[name]
        text = (
            f"{name}: J_f {c.J_f:.4g} from {who(c.worst_free)}, J_d {c.J_d:.4g} from "
            f"{who(c.worst_fault)}; {sol.optimizer['nfev']} evaluations, "
            f"{sol.optimizer['nit']} generations, {sol.optimizer['wall_time_s']:.1f} s"
        )
        if not sol.feasible and PROBLEMS[name].constrained:
            text += f"; NO feasible point (C_RB <= {crb_max:g}) found: the answer is the least C_RB"
        elif not sol.feasible:
            text += (
                f"; C_RB > {crb_max:g} even at the optimum: no threshold avoids both false "
                "alarms and missed detections on this grid"
            )
        bounds = space.at_bounds(sol.eta)
        if bounds:
            text += (
                "; on a bound of the searched range (the optimum may lie outside): "
                + ", ".join(f"{k} = {getattr(sol.eta, k):.4g} ({v})" for k, v in bounds.items())
            )
        notes.append(text)
    notes.append(
        "C_RB, C_DT and C_LF depend on beta/alpha and gamma only (theta is linear in alpha, beta)"
    )
    notes.append(
        f"pareto.csv: non-dominated points among the {len(archive)} evaluated"
        + (f" (with {len(sweep)} epsilon-constraint solves)" if sweep else "")
    )
    return notes


def default_log(quiet: bool) -> Callable[[str], None] | None:
    if quiet:
        return None
    return lambda msg: print(msg, file=sys.stderr, flush=True)
