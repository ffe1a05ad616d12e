"""A fake plant for tests and benchmarks of the campaign machinery (no JSBSim).

:class:`FakePlant` has the signature of ``fddflight.plant.sim.simulate`` and returns
a result with the same attributes (``status``, ``reason``, ``columns``, ``metadata``):
a first-order actuator following a sine command, a jam freezing the rod at fault
onset, seeded sensor noise, a little altitude loss once jammed; the monitor (the
online detector) is stepped every row like the real plant does. Everything derives
from ``run.seed`` so the trace is bit-identical wherever it runs. Options make chosen
runs slow, raise, diverge or kill their worker process, to exercise the executor.

It is picklable (a frozen dataclass of plain values) so it travels to workers as the
``simulate`` hook of :func:`fddflight.campaign.runner.run_campaign`. The CLI uses it
when the environment variable ``FDDFLIGHT_FAKE_PLANT`` holds its options as JSON
(a testing hook; see :func:`from_env`).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ENV_VAR = "FDDFLIGHT_FAKE_PLANT"

#: how long a crashing fake run lives before it kills its worker (see its use)
CRASH_AFTER_S = 0.5


@dataclass(frozen=True)
class FakeResult:
    status: str
    reason: str
    columns: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)


def _matches(run_id: str, patterns: tuple[str, ...]) -> bool:
    return any(p in run_id for p in patterns)


@dataclass(frozen=True)
class FakePlant:
    """A deterministic stand-in for ``simulate(run, monitor=None)``.

    Parameters
    ----------
    delay_s : float
        Sleep this long per run (a slow plant).
    raise_for, crash_for, diverge_for, trim_fail_for : tuple of str
        Run ids containing one of these substrings raise ``RuntimeError``, kill
        their worker with ``os._exit(13)``, end ``diverged`` half way, or end
        ``trim_failed`` without rows.
    crash_once_dir : str, optional
        With it, a ``crash_for`` run kills its worker only the first time (a marker
        file per run id is left in this directory).
    max_rows : int, optional
        Cap the number of rows (short runs for benchmarks).
    flights_dir : str, optional
        With it, every flight leaves an empty file ``<run_id>.<pid>.<ns>`` there (tests
        count how often each run was flown).
    """

    delay_s: float = 0.0
    raise_for: tuple[str, ...] = ()
    crash_for: tuple[str, ...] = ()
    diverge_for: tuple[str, ...] = ()
    trim_fail_for: tuple[str, ...] = ()
    crash_once_dir: str | None = None
    max_rows: int | None = None
    flights_dir: str | None = None

    def __call__(self, run: Any, monitor: Any = None, stop: Any = None) -> FakeResult:
        rid = run.run_id
        if self.flights_dir is not None:
            (Path(self.flights_dir) / f"{rid}.{os.getpid()}.{time.time_ns()}").touch()
        if self.delay_s:
            time.sleep(self.delay_s)
        if _matches(rid, self.crash_for):
            marker = Path(self.crash_once_dir) / rid if self.crash_once_dir else None
            if marker is None or not marker.exists():
                if marker is not None:
                    marker.parent.mkdir(parents=True, exist_ok=True)
                    marker.touch()
                # a Dask nanny whose worker dies while it is still starting it never
                # restarts it (distributed's Nanny._on_worker_exit): a crashing run
                # lets a just restarted worker finish starting first
                time.sleep(CRASH_AFTER_S)
                os._exit(13)
        if _matches(rid, self.raise_for):
            raise RuntimeError(f"fake plant failure for {rid}")
        meta = {"inputs": run.to_dict(), "dt_s": run.sim.dt_s, "plant": "fake"}
        if _matches(rid, self.trim_fail_for):
            return FakeResult("trim_failed", f"fake trim failure at {rid}", {}, meta)
        return self._fly(run, monitor, meta, stop)

    def _fly(self, run: Any, monitor: Any, meta: dict[str, Any], stop: Any = None) -> FakeResult:
        dt = float(run.sim.dt_s)
        n = int(round(run.sim.duration_s / dt))
        if self.max_rows is not None:
            n = min(n, self.max_rows)
        n_steps = n
        status, reason = "ok", ""
        if _matches(run.run_id, self.diverge_for):
            n = max(1, n // 2)
            status, reason = "diverged", "fake divergence: load factor out of bounds"
        rng = np.random.default_rng(run.seed)
        t = np.arange(n) * dt
        u = 1.0 + 0.5 * np.sin(2 * math.pi * 0.2 * t) + 0.05 * rng.standard_normal(n)
        k = 15.7
        e = math.exp(-k * dt)
        x = np.empty(n)
        x[0] = u[0]
        onset = None if run.fault is None else float(run.fault.onset_s)
        for i in range(1, n):
            if onset is not None and t[i] > onset:
                x[i] = x[i - 1]
            else:
                x[i] = e * x[i - 1] + (1 - e) * u[i - 1]
        noise = float(run.disturbance.sensor_noise_deg)
        y = x + noise * rng.standard_normal(n)
        jammed = np.zeros(n) if onset is None else np.clip(t - onset, 0.0, None)
        columns: dict[str, np.ndarray] = {
            "t_s": t,
            "u_deg": u,
            "x_deg": x,
            "y_deg": y,
            "pos_limited": np.zeros(n, dtype=bool),
            "rate_limited": np.abs(np.diff(x, prepend=x[0])) > 40.0 * dt,
            "actuator_gain_1ps": np.full(n, k),
            "hinge_load_N": 1000.0 * x,
            "altitude_ft": run.point.altitude_ft - 20.0 * jammed**2 + rng.standard_normal(n),
            "cas_kt": run.point.cas_kt + 0.1 * rng.standard_normal(n),
            "mach": np.full(n, 0.6),
            "qbar_psf": np.full(n, 300.0),
            "alpha_deg": 2.0 + 0.1 * x,
            "pitch_deg": 2.0 + 0.1 * x,
            "bank_deg": 30.0 * np.sin(0.1 * t),
            "beta_deg": 0.01 * rng.standard_normal(n),
            "nz_g": 1.0 + 0.02 * rng.standard_normal(n),
            "q_dps": 0.1 * rng.standard_normal(n),
        }
        if monitor is not None:
            r = np.empty(n)
            theta = np.empty(n)
            alarm = np.zeros(n, dtype=bool)
            monitor.reset(float(y[0]), float(u[0]))
            yl, ul = y.tolist(), u.tolist()
        flown = n
        if stop is not None:
            stop.watch(y, u)
        stop_at = n if stop is None else stop.next_row  # as the real plant's loop
        for i in range(n if monitor is not None or stop is not None else 0):
            if monitor is not None:
                r[i], theta[i], alarm[i] = monitor.step(yl[i], ul[i])
            if i >= stop_at:
                if stop.keep_row(i) >= 0:
                    flown = i + 1
                    break
                stop_at = stop.next_row
        if monitor is not None:
            columns.update(r_deg=r, theta=theta, alarm=alarm)
        if stop is not None and flown and status in ("ok", "diverged"):
            keep = stop.keep_row(flown - 1)  # as fddflight.plant.sim._stopped
            if 0 <= keep < n_steps - 1:
                columns = {k: v[: keep + 1] for k, v in columns.items()}
                status, reason = "ok", ""
                meta.update(stopped_at_s=keep * dt, stop_reason=stop.reason)
        meta.update(status=status, reason=reason)
        return FakeResult(status, reason, columns, meta)


def from_env(environ: Any = None) -> FakePlant | None:
    """The FakePlant configured by ``$FDDFLIGHT_FAKE_PLANT`` (JSON options), or None."""
    environ = os.environ if environ is None else environ
    raw = environ.get(ENV_VAR)
    if not raw:
        return None
    opts = json.loads(raw) if raw.strip() not in ("1", "true") else {}
    if not isinstance(opts, dict):
        raise ValueError(f"expected 1, true or a JSON object of options, got {raw.strip()!r}")
    for key, value in list(opts.items()):
        if isinstance(value, list):
            opts[key] = tuple(value)
    return FakePlant(**opts)
