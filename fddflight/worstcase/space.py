"""The search space of one run set: envelope axes and discrete choices as DE variables."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from fddflight.execution.expand import make_run
from fddflight.scenario import ENVELOPE_AXES, EnvelopePoint, RunSpec, Scenario

#: folder of the worst-case outputs inside a results folder
WORSTCASE_DIR = "worstcase"
#: criteria searched, with (run set, per-point metric, sense)
CRITERIA: dict[str, tuple[str, str, str]] = {
    "J_f": ("free", "max_theta", "max"),
    "J_d": ("fault", "window_max", "min"),
    "C_DT": ("fault", "t_det", "max"),
}
#: decimals a search point is rounded to before it becomes a run (ft, kt, t, % MAC):
#: keeps run ids readable and lets near-identical points coincide
DECIMALS: dict[str, int] = {"altitude_ft": 0, "cas_kt": 2, "mass_t": 3, "cg_mac": 2}
#: DE energy of a point without a usable trace (trim failure, error): never the worst
PENALTY = 1e30

# --------------------------------------------------------------------------- the search space


class Space:
    """The DE variables of one run set (``free``: fault-free runs, ``fault``: fault runs).

    Variables: the varying envelope axes (continuous, in their units) then the
    integer choices with more than one option: ``maneuver`` and ``disturbance`` for
    fault-free runs, ``fault`` and ``disturbance`` for fault runs (the disturbance
    index picks from the fault's own disturbances, modulo their number; each fault
    flies its own maneuver, as in the campaign).
    """

    def __init__(self, scenario: Scenario, kind: str) -> None:
        if kind not in ("free", "fault"):
            raise ValueError(kind)
        self.scenario = scenario
        self.kind = kind
        env = scenario.envelope
        self.axes = [ax for ax in ENVELOPE_AXES if env.range(ax)[0] < env.range(ax)[1]]
        self.fixed = {ax: env.range(ax)[0] for ax in ENVELOPE_AXES if ax not in self.axes}
        if kind == "free":
            first = ("maneuver", [m.id for m in scenario.maneuvers])
            n_dist = len(scenario.disturbances)
        else:
            first = ("fault", [f.id for f in scenario.faults])
            n_dist = max((len(scenario.fault_disturbances(f)) for f in scenario.faults), default=1)
        self.choices = [first, ("disturbance", list(range(n_dist)))]
        self.int_vars = [i for i, (_, opts) in enumerate(self.choices) if len(opts) > 1]
        lo = [env.range(ax)[0] for ax in self.axes] + [0.0] * len(self.int_vars)
        hi = [env.range(ax)[1] for ax in self.axes] + [
            float(len(self.choices[i][1]) - 1) for i in self.int_vars
        ]
        self.lower = np.array(lo, dtype=float)
        self.upper = np.array(hi, dtype=float)
        self.integrality = np.array([False] * len(self.axes) + [True] * len(self.int_vars))

    @property
    def n_vars(self) -> int:
        return len(self.lower)

    @property
    def empty(self) -> bool:
        return not (self.scenario.faults if self.kind == "fault" else self.scenario.maneuvers)

    @property
    def bounds(self) -> list[tuple[float, float]]:
        return list(zip(self.lower.tolist(), self.upper.tolist(), strict=True))

    def round(self, x: np.ndarray) -> np.ndarray:
        """``x`` as simulated: axes rounded to :data:`DECIMALS` and clipped, choices integral."""
        y = np.array(x, dtype=float)
        for i, ax in enumerate(self.axes):
            y[i] = min(max(round(float(y[i]), DECIMALS[ax]), self.lower[i]), self.upper[i])
        k = len(self.axes)
        y[k:] = np.clip(np.round(y[k:]), self.lower[k:], self.upper[k:])
        return y

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Points (rows) from unit-cube samples: axes uniform, choices uniform integers."""
        u = np.atleast_2d(u)
        x = self.lower + u * (self.upper - self.lower)
        k = len(self.axes)
        n_opts = self.upper[k:] - self.lower[k:] + 1
        x[:, k:] = np.minimum(np.floor(u[:, k:] * n_opts), n_opts - 1)
        return x

    def run_for(self, x: np.ndarray) -> RunSpec:
        """The run of point ``x`` (id and seed as the campaign derives them)."""
        x = self.round(x)
        values = dict(self.fixed)
        values.update({ax: float(x[i]) for i, ax in enumerate(self.axes)})
        point = EnvelopePoint(**{ax: values[ax] for ax in ENVELOPE_AXES})
        idx = [0, 0]
        for j, i in enumerate(self.int_vars):
            idx[i] = int(x[len(self.axes) + j])
        sc = self.scenario
        if self.kind == "free":
            maneuver = sc.maneuvers[idx[0]]
            disturbance = sc.disturbances[idx[1]]
            return make_run(sc, point, maneuver, disturbance)
        fault = sc.faults[idx[0]]
        dists = sc.fault_disturbances(fault)
        disturbance = dists[idx[1] % len(dists)]
        return make_run(sc, point, sc.maneuver(fault.maneuver), disturbance, fault)

    def encode(self, values: Mapping[str, Any]) -> np.ndarray:
        """The variables of a run given its flat inputs (``altitude_ft``, ..., ids)."""
        x = [float(values[ax]) for ax in self.axes]
        sc = self.scenario
        if self.kind == "free":
            idx = [
                [m.id for m in sc.maneuvers].index(values["maneuver_id"]),
                [d.id for d in sc.disturbances].index(values["disturbance_id"]),
            ]
        else:
            fault = sc.fault(values["fault_id"])
            dists = [d.id for d in sc.fault_disturbances(fault)]
            idx = [[f.id for f in sc.faults].index(fault.id), dists.index(values["disturbance_id"])]
        x += [float(idx[i]) for i in self.int_vars]
        return np.array(x, dtype=float)


def _run_labels(run: RunSpec) -> dict[str, Any]:
    out: dict[str, Any] = run.point.as_dict()
    out.update(
        maneuver_id=run.maneuver.id,
        disturbance_id=run.disturbance.id,
        fault_id=None if run.fault is None else run.fault.id,
    )
    return out
