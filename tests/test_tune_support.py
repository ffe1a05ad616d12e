"""Synthetic traces and stores for the tuning tests (no JSBSim), and checks of them.

A linear first-order actuator ``x_{n+1} = e x_n + (1 - e)(u_n + f_n)``, ``e =
exp(-k0 dt)`` (ZOH, exactly what the residual of eq. 26 inverts), optionally rate
limited (a model mismatch the residual sees), jammed or biased from an onset row,
with seeded sensor noise on ``y``. Imported by the other ``test_tune*`` modules.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

from fddflight.fdd.criteria import TraceSet
from fddflight.fdd.residual import LinearResidual
from fddflight.plant.faults import onset_row
from fddflight.scenario import parse_scenario, scenario_hash
from fddflight.store import Store, write_record, write_trace

K0 = 15.7
A_POLE = 10.0


def actuator(
    u: np.ndarray,
    dt: float,
    *,
    jam_at: int | None = None,
    bias: float = 0.0,
    bias_at: int | None = None,
    rate: float | None = None,
) -> np.ndarray:
    """Rod position of the linear ZOH actuator (row 0 in steady state ``x_0 = u_0``)."""
    e = math.exp(-K0 * dt)
    v = np.array(u, dtype=float)
    if bias_at is not None:
        v[bias_at:] += bias
    if rate is None and jam_at is None:
        x, _ = signal.lfilter([0.0, 1.0 - e], [1.0, -e], v, zi=[u[0]])
        return x
    x = np.empty_like(v)
    x[0] = u[0]
    for n in range(v.size - 1):
        if jam_at is not None and n >= jam_at:
            x[n + 1] = x[n]
            continue
        nxt = e * x[n] + (1.0 - e) * v[n]
        if rate is not None:
            nxt = x[n] + min(max(nxt - x[n], -rate * dt), rate * dt)
        x[n + 1] = nxt
    return x


def synthetic_runs(dt: float = 0.02, n: int = 1500, onset_s: float = 10.0, seed: int = 0):
    """(y, u, onset, run_ids) of 5 fault-free and 4 fault runs with a trade-off in C_RB.

    Fault-free: three noisy sine tracks (a noise floor that a long integral
    accumulates) and two large steps through the rate limit (short residual spikes
    that the instantaneous term sees). Faults: two jams before a ramp, two biases.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    ys, us, onsets, ids = [], [], [], []

    def add(u, x, noise, onset, rid):
        ys.append(x + noise * rng.standard_normal(n))
        us.append(u)
        onsets.append(onset)
        ids.append(rid)

    for i in range(3):
        u = np.sin(2 * np.pi * 0.1 * t + i)
        add(u, actuator(u, dt), 0.01, None, f"ff-noise-{i}")
    for i, amp in enumerate((6.0, 8.0)):
        u = np.where(t >= 5.0 + i, amp, 0.0)
        add(u, actuator(u, dt, rate=40.0), 0.002, None, f"ff-step-{i}")
    ko = onset_row(onset_s, dt)
    for i in range(2):
        u = np.where(t >= onset_s + 1.0, 0.3 * (t - onset_s - 1.0), 0.0)
        u = u + 0.2 * np.sin(2 * np.pi * 0.1 * t + i)
        add(u, actuator(u, dt, jam_at=ko), 0.01, ko, f"f-jam-{i}")
    for i in range(2):
        u = 0.5 * np.sin(2 * np.pi * 0.1 * t + i)
        add(u, actuator(u, dt, bias=0.3, bias_at=ko), 0.01, ko, f"f-bias-{i}")
    return ys, us, onsets, ids


def synthetic_trace_set(**kw: Any) -> TraceSet:
    dt = kw.get("dt", 0.02)
    ys, us, onsets, ids = synthetic_runs(**kw)
    res = LinearResidual.actuator_first_order(A_POLE, K0, dt)
    return TraceSet.from_runs(ys, us, dt, onsets, run_ids=ids, k0=K0, residual=res)


# --------------------------------------------------------------------------- stores

#: a small scenario matching :func:`synthetic_runs` (dt 0.02 s, 30 s, onset 10 s)
SCENARIO: dict[str, Any] = {
    "name": "syn",
    "seed": 11,
    "aircraft": "fdd737",
    "reference": {"altitude_ft": 17750, "cas_kt": 275, "mass_t": 62, "cg_mac": 25},
    "envelope": {
        "altitude_ft": [15000, 20500],
        "cas_kt": [260, 290],
        "mass_t": [42, 82],
        "cg_mac": [20, 30],
    },
    "sampling": {"plan": "lhs", "n": 2},
    "sim": {"duration_s": 30.0, "dt_s": 0.02},
    "maneuvers": [
        {"id": "level", "kind": "level"},
        {"id": "turn_left_30", "kind": "turn", "bank_deg": 30, "direction": "left", "start_s": 11},
    ],
    "disturbances": [{"id": "calm", "sensor_noise_deg": 0.01}],
    "faults": [
        {"id": "jam", "kind": "jam", "onset_s": 10.0, "maneuver": "turn_left_30"},
        {
            "id": "bias",
            "kind": "bias",
            "amplitude_deg": 0.3,
            "onset_s": 10.0,
            "maneuver": "turn_left_30",
        },
    ],
    "fdd": {
        "residual": {"kind": "actuator_first_order", "a_1ps": A_POLE, "k0_1ps": K0},
        "evaluation": {"alpha": 1.0, "beta": 0.0, "gamma_1ps": 0.1},
        "threshold": None,
    },
    "requirements": {"t_d_s": 3.0, "eps": 0.05, "detection_time_s": 3.0},
    "tuning": {
        "parameters": {"alpha": [0.001, 1.0], "beta": [0.0, 2.0], "gamma": [0.001, 1.0]},
        "problems": ["min_crb", "min_cdt"],
        "popsize": 8,
        "maxiter": 30,
        "tol": 1e-6,
        "clf_fault": "bias",
        "clf_bracket": [0.02, 5.0],
        "clf_rel_tol": 0.02,
    },
    "stages": ["simulate", "tune"],
}


def make_scenario(**overrides: Any):
    data = json.loads(json.dumps(SCENARIO))
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key].update(value)
        else:
            data[key] = value
    return parse_scenario(data)


def write_run(
    root: Path,
    run_id: str,
    y: np.ndarray | None,
    u: np.ndarray | None,
    dt: float,
    *,
    status: str = "ok",
    reason: str = "",
    fault_id: str | None = None,
    onset_s: float | None = None,
    maneuver_id: str = "level",
    disturbance_id: str = "calm",
    point: dict[str, float] | None = None,
    amplitude: float | None = None,
) -> dict[str, Any]:
    """A trace (when ``y`` is given) and then the record, as the campaign writes them."""
    trace = (None, 0, None, None)
    if y is not None:
        n = len(y)
        cols = {
            "t_s": np.arange(n) * dt,
            "u_deg": np.asarray(u),
            "x_deg": np.asarray(y),
            "y_deg": np.asarray(y),
        }
        path, rows, nbytes, checksum = write_trace(root, run_id, cols, {"run": {"run_id": run_id}})
        trace = (f"traces/{path.name}", rows, nbytes, checksum)
    point = point or {"altitude_ft": 17750.0, "cas_kt": 275.0, "mass_t": 62.0, "cg_mac": 25.0}
    record = {
        "run_id": run_id,
        "status": status,
        "reason": reason,
        **point,
        "maneuver_id": maneuver_id,
        "disturbance_id": disturbance_id,
        "fault_id": fault_id,
        "fault_kind": None if fault_id is None else fault_id.split("-")[0],
        "fault_onset_s": onset_s,
        "fault_amplitude": amplitude,
        "sim_dt_s": dt,
        "wall_time_s": 0.01,
        "trace_file": trace[0],
        "trace_rows": trace[1],
        "trace_bytes": trace[2],
        "trace_checksum": trace[3],
    }
    write_record(root, record)
    return record


def synthetic_store(
    root: Path, scenario=None, *, extra_bad: bool = False, dt: float = 0.02
) -> Store:
    """A finished store holding :func:`synthetic_runs` (and, with ``extra_bad``, a
    diverged fault-free run, an error run without trace and a trim failure)."""
    scenario = scenario or make_scenario()
    from fddflight.scenario import canonical_json

    store = Store.open_for(
        root,
        name=scenario.name,
        scenario=json.loads(canonical_json(scenario)),
        scenario_hash=scenario_hash(scenario),
    )
    ys, us, onsets, ids = synthetic_runs(dt=dt)
    for y, u, onset, rid in zip(ys, us, onsets, ids, strict=True):
        fid = None if onset is None else rid.split("-")[1]
        write_run(
            root,
            rid,
            y,
            u,
            dt,
            fault_id=fid,
            onset_s=None if onset is None else 10.0,
            maneuver_id="level" if onset is None else "turn_left_30",
        )
    all_ids = list(ids)
    if extra_bad:
        y, u = ys[0][:700], us[0][:700]
        # a diverged run whose huge residual would dominate J_f if it were used
        write_run(
            root,
            "ff-diverged-0",
            y * 50.0,
            u,
            dt,
            status="diverged",
            reason="load factor 3.1 g > 2.5 g",
        )
        write_run(
            root,
            "f-jam-error",
            None,
            None,
            dt,
            status="error",
            reason="RuntimeError: boom",
            fault_id="jam",
            onset_s=10.0,
        )
        write_run(root, "ff-trim-0", None, None, dt, status="trim_failed", reason="no trim")
        all_ids += ["ff-diverged-0", "f-jam-error", "ff-trim-0", "ff-missing-0"]
    store.write_run_ids(all_ids)
    return store


class LinearPlantBatch:
    """A ``run_batch(runs, store_dir)`` flying the linear actuator (no noise).

    Each run: ``u = 0.5 sin(0.2 pi t + phase(seed))`` and the run's bias from its
    onset; skips runs already finished in ``store_dir``. Counts what it simulates.
    """

    def __init__(self) -> None:
        self.simulated: list[str] = []
        self.calls = 0

    def __call__(self, runs, store_dir) -> list[dict[str, Any]]:
        from fddflight.store.records import parse_record, record_path

        self.calls += 1
        out = []
        for run in runs:
            rec = parse_record(record_path(store_dir, run.run_id))
            if rec is None:
                dt = run.sim.dt_s
                n = run.sim.n_steps
                t = np.arange(n) * dt
                phase = (run.seed % 1000) / 1000.0 * 2 * np.pi
                u = 0.5 * np.sin(2 * np.pi * 0.1 * t + phase)
                ko = onset_row(run.fault.onset_s, dt)
                x = actuator(u, dt, bias=float(run.fault.amplitude), bias_at=ko)
                rec = write_run(
                    Path(store_dir),
                    run.run_id,
                    x,
                    u,
                    dt,
                    fault_id=run.fault.id,
                    onset_s=run.fault.onset_s,
                    amplitude=run.fault.amplitude,
                )
                self.simulated.append(run.run_id)
            out.append(rec)
        return out


# --------------------------------------------------------------------------- checks


def test_linear_actuator_gives_zero_residual_and_the_step_response():
    dt = 0.02
    t = np.arange(600) * dt
    u = np.sin(2 * np.pi * 0.3 * t) + 0.5
    res = LinearResidual.actuator_first_order(A_POLE, K0, dt)
    r = res.filter(actuator(u, dt), u)
    assert np.max(np.abs(r)) < 1e-9
    ko, amp = 200, 0.4
    r = res.filter(actuator(u, dt, bias=amp, bias_at=ko), u)
    m = np.arange(600 - ko)
    np.testing.assert_allclose(r[ko:], amp * (1.0 - np.exp(-A_POLE * m * dt)), atol=1e-9)


def test_synthetic_store_reads_back(tmp_path):
    store = synthetic_store(tmp_path / "s")
    assert store.expected_run_ids() is not None
    assert len(list((tmp_path / "s" / "traces").glob("*.parquet"))) == 9
