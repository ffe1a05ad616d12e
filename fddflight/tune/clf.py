"""``C_LF``: the least detectable amplitude of a fault class, with an amplitude cache.

``C_LF(eta)`` (eq. 14-16) is the least amplitude ``A`` of the fault class
``tuning.clf_fault`` (e.g. a bias) with

    J_d(eta, A) >= (1 + eps) J_f(eta)                               (eq. 15)

where ``J_f`` is the false-alarm bound of the grid's fault-free runs and
``J_d(eta, A)`` the min, over the fault's runs (every grid point x the fault's
disturbances, flown with its maneuver) at amplitude ``A``, of ``max theta`` in the
window ``[t_f, t_f + t_d]``. It is found by bisection, assuming ``J_d`` does not
decrease with ``A``.

Why a cache works: the FDD system does not act on the aircraft, so the traces of a
fault of amplitude ``A`` do not depend on ``eta``. The bisection always starts from
the same bracket ``tuning.clf_bracket = [lo, hi]``, so every amplitude it ever
visits is a node of one dyadic tree, ``A = lo + (hi - lo) k / 2^j``. Each node is
simulated once, through the ``run_batch`` callable (the campaign executor) into
``results/<name>/clf/`` (``runs/<id>.json`` and ``traces/<id>.parquet`` like the
campaign's own runs), and every later ``eta`` reuses it: from disk in a new
process, from memory in this one. Run ids::

    clf-<fault>-<disturbance>-q<k>d<j>-<16 hex>

(``k/2^j`` the node in lowest terms, the hash over the run's inputs). All nodes of a
(point, disturbance) share one seed (derived from the scenario seed, the fault, the
disturbance and the point, not the amplitude): turbulence and sensor noise are the
same realisation at every amplitude, so ``J_d(A)`` is not made non-monotone by a new
noise draw at each ``A``.

Stopping rule (as :func:`fddflight.fdd.clf.least_detectable_fault`): the bracket
``[a_lo, a_hi]`` (not detected / detected) is halved until ``a_hi - a_lo <=
clf_rel_tol * a_hi``; ``C_LF = a_hi``. If ``lo`` is already detected the result is
``lo`` with status ``below_bracket`` (``C_LF <= lo``); if ``hi`` is not detected it is
``inf`` with status ``above_bracket``.

Many ``eta`` are searched in lockstep (:meth:`ClfSearch.search`): each bisection
level asks for the union of the population's new amplitudes in **one** batch, so the
simulations run in parallel.
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xxhash

from fddflight.evidence.threads import thread_map
from fddflight.evidence.traces import ExcludedRun, load_traces
from fddflight.fdd.criteria import Eta, window_samples
from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.iir import lfilter
from fddflight.fdd.residual import LinearResidual
from fddflight.progress import Progress
from fddflight.scenario import RunSpec
from fddflight.store import location
from fddflight.tune.errors import TuneError

__all__ = [
    "CLF_DIR",
    "ClfResult",
    "ClfSearch",
    "Node",
    "RunBatch",
    "clf_runs",
    "window_slice",
]

#: sub-folder of the store holding the amplitude cache
CLF_DIR = "clf"
#: theta filter states kept (one per eta and residual; each a float or two per run,
#: and a stack of them per set of runs): more than a generation of etas times the
#: residuals it tries
THETA_STATES = 1024

#: ``run_batch(runs, store_dir) -> records``: run RunSpecs into a store directory
#: (skipping finished ones) and return their records (``run_id``, ``status``, ...)
RunBatch = Callable[[list[RunSpec], Path], list[dict[str, Any]]]


@dataclass(frozen=True, order=True)
class Node:
    """A node ``k / 2^j`` (lowest terms) of the bracket's dyadic tree.

    Examples
    --------
    >>> Node.of(2, 2), Node.of(0, 5), Node.mid(Node.of(0, 0), Node.of(1, 0))
    (Node(k=1, j=1), Node(k=0, j=0), Node(k=1, j=1))
    >>> Node.of(3, 3).amplitude(0.0, 8.0), Node.of(3, 3).key
    (3.0, 'q3d3')
    """

    k: int
    j: int

    @classmethod
    def of(cls, k: int, j: int) -> Node:
        k, j = int(k), int(j)
        if k == 0:
            return cls(0, 0)
        while j > 0 and k % 2 == 0:
            k //= 2
            j -= 1
        return cls(k, j)

    @classmethod
    def mid(cls, a: Node, b: Node) -> Node:
        j = max(a.j, b.j) + 1
        return cls.of(a.k * 2 ** (j - 1 - a.j) + b.k * 2 ** (j - 1 - b.j), j)

    def amplitude(self, lo: float, hi: float) -> float:
        return float(lo) + (float(hi) - float(lo)) * (self.k / 2**self.j)

    @property
    def key(self) -> str:
        return f"q{self.k}d{self.j}"


LO, HI = Node(0, 0), Node(1, 0)


@dataclass(frozen=True)
class ClfResult:
    """``C_LF`` of one ``eta``.

    Attributes
    ----------
    C_LF : float
        Least detected amplitude found (``inf`` if ``hi`` is not detected).
    lower : float
        Largest amplitude found not detected (``nan`` when ``lo`` is detected).
    status : str
        ``converged``, ``below_bracket`` (``lo`` already detected: ``C_LF <= lo``) or
        ``above_bracket`` (not detected at ``hi``).
    J_th : float
        ``(1 + eps) J_f``.
    J_d : float
        ``J_d(eta, C_LF)`` (``J_d`` at ``hi`` for ``above_bracket``).
    evaluations : int
        Amplitudes evaluated (cached or simulated).
    """

    C_LF: float
    lower: float
    status: str
    J_th: float
    J_d: float
    evaluations: int

    def as_dict(self) -> dict[str, Any]:
        return {
            "C_LF": self.C_LF,
            "lower": self.lower,
            "status": self.status,
            "J_th": self.J_th,
            "J_d": self.J_d,
            "evaluations": self.evaluations,
        }


def _sha(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def clf_runs(scenario: Any, fault_id: str, amplitude: float, node_key: str) -> list[RunSpec]:
    """The runs of fault ``fault_id`` at ``amplitude``: every grid point x its disturbances."""
    fault = scenario.fault(fault_id).with_amplitude(amplitude)
    maneuver = scenario.maneuver(fault.maneuver)
    fault_inputs = fault.model_dump(mode="json", exclude={"maneuver", "disturbances"})
    runs = []
    for point in scenario.points():
        p = point.model_dump(mode="json")
        for dist in scenario.fault_disturbances(fault):
            seed_text = f"fddflight-clf-seed:{int(scenario.seed)}:{fault.id}:{dist.id}:{_sha(p)}"
            seed = int.from_bytes(hashlib.sha256(seed_text.encode()).digest()[:8], "big")
            seed &= 2**63 - 1
            inputs = {
                "aircraft": scenario.aircraft,
                "point": p,
                "maneuver": maneuver.model_dump(mode="json"),
                "disturbance": dist.model_dump(mode="json"),
                "fault": fault_inputs,
                "sim": scenario.sim.model_dump(mode="json"),
                "seed": seed,
            }
            run_id = f"clf-{fault.id}-{dist.id}-{node_key}-{_sha(inputs)[:16]}"
            runs.append(
                RunSpec(
                    run_id=run_id,
                    aircraft=scenario.aircraft,
                    point=point,
                    maneuver=maneuver,
                    disturbance=dist,
                    fault=fault,
                    sim=scenario.sim,
                    seed=seed,
                )
            )
    return runs


@dataclass
class _NodeTraces:
    amplitude: float
    run_ids: list[str]
    y: np.ndarray  # (runs, n_cut) prefix
    u: np.ndarray
    onset: np.ndarray
    lengths: np.ndarray
    window_flat: np.ndarray
    #: the rows before every run's onset (the smallest onset): the same samples at every
    #: amplitude (same seed, no fault yet), so theta's state there is shared across nodes
    prefix: int = 0
    #: per run, a digest of its first ``prefix`` samples of y and u: the sharing key
    prefix_keys: tuple[bytes, ...] = ()
    #: ``window_flat`` for theta from row ``prefix`` on
    window_tail_flat: np.ndarray | None = None
    abs_r: dict[Any, np.ndarray] = field(default_factory=dict)
    #: ``(lo, hi)`` when every run's window is columns ``lo:hi`` of that theta (one
    #: onset, no run shorter than its window: the paper's case): a slice, not a gather
    window_cols: tuple[int, int] | None = None


def window_slice(col: np.ndarray, start: int) -> tuple[int, int] | None:
    """``(lo, hi)`` when every row of ``col`` (each run's window columns, clipped to its
    last row) is the same run of consecutive columns, counted from ``start``; else None
    (runs of other onsets, or a run shorter than its window: a gather is needed).

    >>> window_slice(np.array([[5, 6, 7], [5, 6, 7]]), 5)
    (0, 3)
    >>> window_slice(np.array([[5, 6, 7], [5, 6, 6]]), 5) is None
    True
    """
    first = col[0]
    if not np.all(col == first) or not np.array_equal(first, np.arange(first[0], first[-1] + 1)):
        return None
    return int(first[0]) - start, int(first[-1]) + 1 - start


class ClfSearch:
    """Least detectable amplitude of one fault class for many ``eta``, cached per amplitude.

    Parameters
    ----------
    scenario : Scenario
        Gives the fault, its maneuver and disturbances, the grid points, ``sim``.
    store_dir : path
        The campaign store; the cache is ``store_dir/clf``.
    run_batch : callable
        ``run_batch(runs, store_dir) -> records`` (see :data:`RunBatch`).
    residual : LinearResidual
        Default residual generator (the grid's).
    k0 : float, optional
        Actuator gain, for ``eta.a`` (tuned pole).
    fault_id, bracket, rel_tol : optional
        Default ``scenario.tuning.clf_fault``, ``clf_bracket``, ``clf_rel_tol``.
    t_d, eps : float, optional
        Default ``scenario.requirements``.
    log : callable, optional
        Progress lines (``print``-like).
    """

    def __init__(
        self,
        scenario: Any,
        store_dir: Path | str,
        run_batch: RunBatch,
        *,
        residual: LinearResidual,
        k0: float | None = None,
        fault_id: str | None = None,
        bracket: tuple[float, float] | None = None,
        rel_tol: float | None = None,
        t_d: float | None = None,
        eps: float | None = None,
        log: Callable[[str], None] | None = None,
        quiet: bool = True,
    ) -> None:
        tuning = scenario.tuning
        self.quiet = quiet  # the bisection's progress (fddflight.progress)
        self.scenario = scenario
        self.fault_id = fault_id or (tuning.clf_fault if tuning else None)
        if self.fault_id is None:
            raise TuneError("C_LF needs tuning.clf_fault (an amplitude fault class)")
        fault = scenario.fault(self.fault_id)
        if fault.amplitude is None:
            raise TuneError(f"fault {self.fault_id!r} ({fault.kind}) has no amplitude")
        br = bracket or (tuning.clf_bracket if tuning else None)
        if br is None:
            raise TuneError("C_LF needs tuning.clf_bracket")
        self.lo, self.hi = float(br[0]), float(br[1])
        if not 0 < self.lo < self.hi:
            raise TuneError(f"clf_bracket must be 0 < lo < hi, got {br!r}")
        for end in (self.lo, self.hi):
            try:
                fault.with_amplitude(end)
            except ValueError as exc:
                first = str(exc).strip().splitlines()
                raise TuneError(
                    f"clf_bracket end {end:g} is no valid amplitude of fault {self.fault_id!r}: "
                    + (first[-1].strip() if first else "")
                ) from None
        self.rel_tol = float(rel_tol if rel_tol is not None else tuning.clf_rel_tol)
        self.t_d = float(t_d if t_d is not None else scenario.requirements.t_d_s)
        self.eps = float(eps if eps is not None else scenario.requirements.eps)
        self.dt = float(scenario.sim.dt_s)
        self.residual = residual
        self.k0 = k0
        self.unit = fault.amplitude_field or ""
        self.store_dir = location(store_dir)
        self.cache_dir = self.store_dir / CLF_DIR
        self.run_batch = run_batch
        self.log = log or (lambda _msg: None)
        self._nodes: dict[Node, _NodeTraces] = {}
        #: theta's filter state at the onset, per (residual, eta's theta filter, prefix):
        #: run content key -> state (see detectability); the newest THETA_STATES kept
        # per run content key (bytes) its state; per node's tuple of keys their stack
        self._theta_states: dict[tuple, dict[bytes | tuple, np.ndarray]] = {}
        self._cache_lock = threading.Lock()  # the two caches, under thread_map
        #: runs handed to ``run_batch`` (finished ones on disk are skipped by it)
        self.runs_requested = 0
        #: runs left out of some amplitude's J_d (not ok), with the amplitude
        self.excluded: list[tuple[float, ExcludedRun]] = []

    # ------------------------------------------------------------------ cache

    @property
    def nodes(self) -> list[tuple[float, str, int]]:
        """``(amplitude, node key, runs)`` of every amplitude loaded, by amplitude."""
        return sorted((t.amplitude, n.key, len(t.run_ids)) for n, t in self._nodes.items())

    def amplitude(self, node: Node) -> float:
        return node.amplitude(self.lo, self.hi)

    def ensure(self, nodes: Iterable[Node]) -> None:
        """Simulate (once, in one batch) and load every node not yet in memory."""
        todo = sorted({n for n in nodes if n not in self._nodes})
        if not todo:
            return
        runs: list[RunSpec] = []
        per_node: dict[Node, list[RunSpec]] = {}
        for node in todo:
            node_runs = clf_runs(self.scenario, self.fault_id, self.amplitude(node), node.key)
            per_node[node] = node_runs
            runs += node_runs
        amps = ", ".join(f"{self.amplitude(n):.6g}" for n in todo)
        self.log(f"C_LF: amplitude(s) {amps} ({len(runs)} runs, cached in {self.cache_dir})")
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        self.runs_requested += len(runs)
        records = self.run_batch(runs, self.cache_dir)
        by_id = {r.get("run_id"): r for r in records or []}
        for node in todo:
            self._load(node, per_node[node], by_id)

    def _load(self, node: Node, runs: list[RunSpec], records: dict[Any, dict[str, Any]]) -> None:
        amp = self.amplitude(node)
        loaded = load_traces(
            self.cache_dir,
            self.scenario,
            run_ids=[r.run_id for r in runs],
            records={k: v for k, v in records.items() if k is not None},
        )
        self.excluded += [(amp, e) for e in loaded.excluded]
        nw = window_samples(self.t_d, self.dt)
        ys, us, onsets, lengths, ids = [], [], [], [], []
        ts = loaded.trace_set
        for i in range(ts.n_free if ts is not None else 0, ts.n_runs if ts is not None else 0):
            onset, n = int(ts.onset[i]), int(ts.lengths[i])
            rec = loaded.records.get(ts.run_ids[i]) or {}
            if n < onset + nw and rec.get("stopped_at_s") is not None:
                raise TuneError(
                    f"C_LF: run {ts.run_ids[i]} was stopped at {rec['stopped_at_s']} s, before "
                    f"the end of its window (t_d {self.t_d:g} s): fly it with this t_d"
                )
            cut = min(n, onset + nw)
            ys.append(ts.y[i, :cut])
            us.append(ts.u[i, :cut])
            onsets.append(onset)
            lengths.append(cut)
            ids.append(ts.run_ids[i])
        if not ids:
            raise TuneError(
                f"C_LF: no usable run of fault {self.fault_id!r} at amplitude {amp:g} "
                f"({len(runs)} requested)"
            )
        n_cut = max(lengths)
        y = np.empty((len(ids), n_cut))
        u = np.empty((len(ids), n_cut))
        for i, (a, b) in enumerate(zip(ys, us, strict=True)):
            y[i, : a.size], u[i, : b.size] = a, b
            y[i, a.size :], u[i, b.size :] = a[-1], b[-1]
        onset_a = np.array(onsets, dtype=np.int64)
        len_a = np.array(lengths, dtype=np.int64)
        col = onset_a[:, None] + np.arange(nw)[None, :]
        np.minimum(col, (len_a - 1)[:, None], out=col)
        flat = col + (np.arange(len(ids)) * n_cut)[:, None]
        k = int(onset_a.min())
        keys = tuple(
            xxhash.xxh3_128_digest(y[i, :k].tobytes() + u[i, :k].tobytes()) for i in range(len(ids))
        )
        tail = (col - k) + (np.arange(len(ids)) * (n_cut - k))[:, None]
        self._nodes[node] = _NodeTraces(
            amp, ids, y, u, onset_a, len_a, flat, k, keys, tail, window_cols=window_slice(col, k)
        )

    # ------------------------------------------------------------------ criteria

    def _residual(self, eta: Eta) -> LinearResidual:
        if eta.a is None:
            return self.residual
        if self.k0 is None:
            raise TuneError("a tuned residual pole a needs the actuator_first_order residual")
        return LinearResidual.actuator_first_order(eta.a, self.k0, self.dt)

    def detectability(self, eta: Eta | Sequence[float], node: Node) -> float:
        """``J_d(eta, A)`` at a loaded node: min over its runs of the window max of theta."""
        eta = Eta.coerce(eta)
        tr = self._nodes[node]
        res = self._residual(eta)
        b, a = Narendra(eta.alpha, eta.beta, eta.gamma, self.dt).theta_coefficients()
        # theta before the onset is the same at every amplitude: its filter state at row
        # ``prefix`` is kept per run content (prefix_keys) and eta, and only the rows
        # from there on are filtered per node. lfilter continued from its own final
        # state gives the bits of one pass (tests/test_tune_clf.py).
        k = tr.prefix
        cache_key = (res, b.tobytes(), a.tobytes(), k)
        with self._cache_lock:  # search() asks for many etas at once, in threads
            abs_r = tr.abs_r.get(res)
            if abs_r is None:
                abs_r = np.abs(res.filter(tr.y, tr.u))
                if len(tr.abs_r) >= 4:
                    tr.abs_r.pop(next(iter(tr.abs_r)))
                tr.abs_r[res] = abs_r
            states = self._theta_states.pop(cache_key, None) or {}
            self._theta_states[cache_key] = states  # newest last
            while len(self._theta_states) > THETA_STATES:
                self._theta_states.pop(next(iter(self._theta_states)))
        # a state is a pure function of its key: two threads may both compute it (the
        # same bits), and setdefault keeps one. The node's stacked states are kept under
        # the tuple of its runs' keys (the nodes of one search share it).
        zi = states.get(tr.prefix_keys)
        if zi is None:
            if not all(key in states for key in tr.prefix_keys):
                order = max(len(a), len(b)) - 1
                zf = np.zeros((abs_r.shape[0], order))
                if k > 0:
                    _, zf = lfilter(b, a, abs_r[:, :k], axis=-1, zi=zf)
                for key, z in zip(tr.prefix_keys, zf, strict=True):
                    states.setdefault(key, z)
            stacked = np.stack([states[key] for key in tr.prefix_keys])
            zi = states.setdefault(tr.prefix_keys, stacked)
        theta, _ = lfilter(b, a, abs_r[:, k:], axis=-1, zi=zi)
        if tr.window_cols is not None:
            lo, hi = tr.window_cols
            return float(theta[:, lo:hi].max(axis=1).min())
        return float(theta.ravel()[tr.window_tail_flat].max(axis=1).min())

    def search(
        self,
        etas: Sequence[Eta | Sequence[float]],
        j_f: Sequence[float],
    ) -> list[ClfResult]:
        """``C_LF`` of every ``eta`` (given its grid ``J_f``), by lockstep bisection."""
        etas = [Eta.coerce(e) for e in etas]
        if len(etas) != len(j_f):
            raise ValueError("one J_f per eta")
        if not etas:
            return []
        th = [(1.0 + self.eps) * float(j) for j in j_f]
        self.ensure([LO, HI])
        lo_n = [LO] * len(etas)
        hi_n = [HI] * len(etas)
        hi_jd = [math.nan] * len(etas)
        evals = [2] * len(etas)
        done: dict[int, ClfResult] = {}
        ends = thread_map(
            lambda eta: (self.detectability(eta, LO), self.detectability(eta, HI)), etas
        )
        for i, (g_lo, g_hi) in enumerate(ends):
            if g_lo >= th[i]:
                done[i] = ClfResult(self.lo, math.nan, "below_bracket", th[i], g_lo, 2)
            elif not g_hi >= th[i]:
                done[i] = ClfResult(math.inf, self.hi, "above_bracket", th[i], g_hi, 2)
            elif self.hi - self.lo <= self.rel_tol * self.hi:
                done[i] = ClfResult(self.hi, self.lo, "converged", th[i], g_hi, 2)
            else:
                hi_jd[i] = g_hi
        active = [i for i in range(len(etas)) if i not in done]
        # the deepest level a bisection can need: (hi - lo) / 2^k <= rel_tol * lo
        width = (self.hi - self.lo) / max(self.rel_tol * max(self.lo, 1e-12), 1e-300)
        levels = max(1, math.ceil(math.log2(max(width, 2.0))))
        bar = Progress(
            levels if active else 0,
            f"C_LF bisection ({len(active)} eta)",
            unit="level",
            quiet=self.quiet or not active,
        )
        while active:
            bar.update(1, postfix=f"{len(active)} eta(s) bisecting")
            mids = {i: Node.mid(lo_n[i], hi_n[i]) for i in active}
            self.ensure(mids.values())
            still = []
            found = thread_map(lambda i, m=mids: self.detectability(etas[i], m[i]), active)
            for i, g in zip(active, found, strict=True):
                evals[i] += 1
                if g >= th[i]:
                    hi_n[i], hi_jd[i] = mids[i], g
                else:
                    lo_n[i] = mids[i]
                a_lo, a_hi = self.amplitude(lo_n[i]), self.amplitude(hi_n[i])
                if a_hi - a_lo <= self.rel_tol * a_hi:
                    done[i] = ClfResult(a_hi, a_lo, "converged", th[i], hi_jd[i], evals[i])
                else:
                    still.append(i)
            active = still
        bar.close()
        return [done[i] for i in range(len(etas))]

    def describe(self) -> dict[str, Any]:
        """JSON-able summary of the cache and the search settings."""
        return {
            "fault": self.fault_id,
            "amplitude_field": self.unit,
            "bracket": [self.lo, self.hi],
            "rel_tol": self.rel_tol,
            "cache_dir": str(self.cache_dir),
            "amplitudes": [{"amplitude": a, "node": k, "runs": n} for a, k, n in self.nodes],
            "runs_requested": self.runs_requested,
            "excluded": [{"amplitude": a, **e.as_dict()} for a, e in self.excluded],
        }
