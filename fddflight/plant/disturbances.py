"""Disturbances (the set D): JSBSim turbulence, a discrete gust, sensor noise.

Turbulence is JSBSim's own Milspec (``turb-type`` 3) or Tustin (4) model, seeded
once through ``atmosphere/randomseed`` so that a run is bit-identical across
processes. The gust is a one-minus-cosine profile on JSBSim's gust velocity
properties, in the local frame of the initial heading. Sensor noise on the measured
rod position comes from a numpy Generator seeded from the run seed.

Examples
--------
>>> import numpy as np
>>> from types import SimpleNamespace
>>> gust = SimpleNamespace(start_s=1.0, duration_s=2.0, amplitude_fps=10.0, axis="vertical")
>>> g = gust_profile(gust, n_steps=500, dt=0.01)
>>> float(np.max(g)), int(np.argmax(g))
(10.0, 200)
"""

from __future__ import annotations

import math

import numpy as np

KT_TO_FPS = 1.6878098571
TURBULENCE_TYPE = {"milspec": 3, "tustin": 4}

#: JSBSim gust velocity property for each axis, with the sign that makes a positive
#: amplitude an up-gust / gust from the left / head-on gust (initial heading north)
GUST_PROPERTY = {
    "vertical": ("atmosphere/gust-down-fps", -1.0),
    "lateral": ("atmosphere/gust-east-fps", 1.0),
    "longitudinal": ("atmosphere/gust-north-fps", -1.0),
}


def jsbsim_seed(seed: int) -> int:
    """Map a 64-bit run seed to the non-negative int range JSBSim's seed accepts."""
    return int(seed % (2**31 - 1))


def apply_turbulence(fdm, turbulence, seed: int) -> None:
    """Configure (or switch off) JSBSim turbulence, seeding it once."""
    fdm["atmosphere/randomseed"] = jsbsim_seed(seed)
    if turbulence is None or turbulence.severity == 0:
        fdm["atmosphere/turb-type"] = 0
        return
    fdm["atmosphere/turb-type"] = TURBULENCE_TYPE[turbulence.model]
    fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = (
        turbulence.windspeed_20ft_kt * KT_TO_FPS
    )
    fdm["atmosphere/turbulence/milspec/severity"] = turbulence.severity


def gust_profile(gust, n_steps: int, dt: float) -> np.ndarray:
    """One-minus-cosine gust velocity (ft/s) at each step: 0 outside the gust."""
    t = np.arange(n_steps) * dt
    tau = (t - gust.start_s) / gust.duration_s
    inside = (tau >= 0.0) & (tau <= 1.0)
    return np.where(inside, 0.5 * gust.amplitude_fps * (1.0 - np.cos(2.0 * math.pi * tau)), 0.0)


def sensor_noise(std_deg: float, n_steps: int, rng: np.random.Generator) -> np.ndarray:
    """White measurement noise (deg) on the rod position, one value per step."""
    if std_deg == 0.0:
        return np.zeros(n_steps)
    return std_deg * rng.standard_normal(n_steps)
