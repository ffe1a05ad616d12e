"""The archive: every evaluated point, by run id, and its DE energy."""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fddflight.evidence import LabelledEta
from fddflight.scenario import RunSpec
from fddflight.worstcase.backend import Backend
from fddflight.worstcase.space import CRITERIA, PENALTY, Space, _run_labels

# --------------------------------------------------------------------------- archive


@dataclass
class Point:
    """One evaluated point: its run, where it comes from and its metrics per eta."""

    run_id: str
    kind: str  # "free" | "fault"
    x: np.ndarray  # variables of its Space
    labels: dict[str, Any]  # axes, maneuver_id, disturbance_id, fault_id
    source: str  # "grid" | "search"
    found_by: str | None
    status: str
    reason: str
    mach: float | None
    metrics: dict[str, dict[str, float]]

    def value(self, label: str, metric: str) -> float:
        return self.metrics.get(label, {}).get(metric, math.nan)


def energy(point: Point, label: str, criterion: str, miss_value: float) -> float:
    """DE energy (minimised) of a point for one eta and criterion."""
    _, metric, sense = CRITERIA[criterion]
    v = point.value(label, metric)
    if criterion == "C_DT" and v == math.inf:
        v = miss_value
    if not math.isfinite(v):
        return PENALTY
    return -v if sense == "max" else v


class Archive:
    """Every point known, by run id, and the order they were asked for (per run set).

    The searches of the two run sets (fault-free and fault) may evaluate at once, each
    in its own thread: a run set's points, history and counts are its own, and only the
    shared maps are written under a lock.
    """

    def __init__(self, backend: Backend, etas: Sequence[LabelledEta], grid_ids: set[str]) -> None:
        self.backend = backend
        self.etas = list(etas)
        self.grid_ids = grid_ids
        self.points: dict[str, Point] = {}
        self.history: dict[str, list[str]] = {"free": [], "fault": []}
        self._seen: dict[str, set[str]] = {"free": set(), "fault": set()}
        self.jth: dict[str, float] = {}
        self._kinds: dict[str, dict[str, Point]] = {"free": {}, "fault": {}}
        self._requested: dict[str, int] = {"free": 0, "fault": 0}
        self._lock = threading.Lock()
        #: grid runs by their rounded variables: a DE point equal to a grid point (up to
        #: the scaling round-off) is that grid run, even when the grid is not round
        self._grid_x: dict[tuple[str, tuple[float, ...]], list[tuple[np.ndarray, RunSpec]]] = {}

    def _lookup(self, space: Space, x: np.ndarray) -> RunSpec | None:
        x = np.asarray(x, dtype=float)
        for xg, run in self._grid_x.get((space.kind, tuple(space.round(x).tolist())), ()):
            span = np.maximum(space.upper - space.lower, 1.0)
            if np.all(np.abs(x - xg) <= 1e-9 * span):
                return run
        return None

    def evaluate(self, space: Space, xs: Iterable[np.ndarray], tag: str | None) -> list[Point]:
        runs = [self._lookup(space, x) or space.run_for(x) for x in xs]
        return self.evaluate_runs(space, runs, tag)

    @property
    def requested(self) -> int:
        """Points asked for (with repeats), both run sets."""
        return sum(self._requested.values())

    def requested_of(self, kind: str) -> int:
        return self._requested[kind]

    def count(self, kind: str) -> int:
        """Points known of one run set."""
        return len(self._kinds[kind])

    def evaluate_runs(self, space: Space, runs: Sequence[RunSpec], tag: str | None) -> list[Point]:
        self._requested[space.kind] += len(runs)
        new: dict[str, RunSpec] = {}
        for r in runs:
            if r.run_id not in self.points and r.run_id not in new:
                new[r.run_id] = r
        if new:
            todo = list(new.values())
            measured = self.backend.measure(todo, self.etas, self.jth)
            for run, m in zip(todo, measured, strict=True):
                labels = _run_labels(run)
                source = "grid" if run.run_id in self.grid_ids else "search"
                point = Point(
                    run.run_id,
                    space.kind,
                    space.encode(labels),
                    labels,
                    source,
                    tag if source == "search" else None,
                    m.status,
                    m.reason,
                    m.mach,
                    m.metrics,
                )
                with self._lock:
                    if source == "grid":
                        key = (space.kind, tuple(space.round(point.x).tolist()))
                        self._grid_x.setdefault(key, []).append((point.x, run))
                    self.points[run.run_id] = point
                    self._kinds[space.kind][run.run_id] = point
        hist, seen = self.history[space.kind], self._seen[space.kind]
        for r in runs:
            if r.run_id not in seen:
                seen.add(r.run_id)
                hist.append(r.run_id)
        return [self.points[r.run_id] for r in runs]

    def of_kind(self, kind: str, ids: Iterable[str] | None = None) -> list[Point]:
        if ids is None:
            with self._lock:
                return list(self._kinds[kind].values())
        return [self._kinds[kind][i] for i in ids]
