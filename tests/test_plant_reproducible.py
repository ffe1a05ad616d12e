"""The same run gives the same bits on every CPU: nothing the plant computes goes to the BLAS.

numpy's dot products (``np.convolve``, ``np.dot``) call OpenBLAS, which picks a kernel
for the CPU, and each kernel sums in its own order. The altitude reference of a climb or
descent was a ``np.convolve``: on an AVX-512 machine it differed in its last bits from
the golden traces (``tests/test_plant_golden.py`` failed for the climb run only), and
with ``OPENBLAS_CORETYPE=Sandybridge`` it matched them again. These tests fly the same
computations under two OpenBLAS kernels, in fresh processes, and compare the bytes.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from fddflight.plant.maneuvers import _causal_mean, reference_profiles
from fddflight.scenario import load_scenario

PROBE = r"""
import hashlib, sys
from pathlib import Path
from fddflight.fdd.residual import LinearResidual
from fddflight.plant.maneuvers import reference_profiles
from fddflight.scenario import load_scenario
sc = load_scenario(Path(sys.argv[1]))
h = hashlib.sha256()
for m in sc.maneuvers:
    prof = reference_profiles(m, 7200, 1 / 120, 15000.0, 260.0, 0.0, 20.0)
    for name in ("bank_rad", "altitude_ft", "hdot_fps", "cas_kt"):
        h.update(bytes(memoryview(__import__("numpy").asarray(getattr(prof, name)))))
res = LinearResidual([0.3, 0.2, 0.1], [1.0, -0.7, 0.1], [0.0, 0.4, 0.05], [1.0, -0.9, 0.2], 0.01)
for c in res.common:
    h.update(c.tobytes())
print(h.hexdigest())
"""


def _digest(coretype: str) -> str:
    env = {**os.environ, "OPENBLAS_CORETYPE": coretype}
    scenario = os.path.join(os.path.dirname(__file__), "..", "scenarios", "turn.yaml")
    out = subprocess.run(
        [sys.executable, "-c", PROBE, scenario], env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_regression_the_climb_reference_depended_on_the_cpus_blas_kernel():
    # Sandybridge (AVX) and Haswell (AVX2 + FMA) kernels sum a dot product differently
    assert _digest("Sandybridge") == _digest("Haswell")


def test_the_causal_mean_is_the_exactly_rounded_window_mean():
    rng = np.random.default_rng(3)
    x = np.concatenate([np.zeros(50), np.cumsum(rng.uniform(0, 2, 3000))])
    for width in (1, 7, 932):
        got = _causal_mean(x, width)
        want = [math.fsum(x[max(0, n - width + 1) : n + 1]) / width for n in range(x.size)]
        # recursive summation: each running sum is off by at most n u sum|x| (u = 2^-53),
        # a difference of two by twice that (here 2e-6 / width, ft of a 3e6 ft sum)
        bound = 2 * x.size * 2.0**-53 * np.abs(x).sum() / width
        np.testing.assert_allclose(got, want, rtol=0, atol=bound)


@pytest.mark.parametrize("maneuver_id", ["climb_1000ft", "descend_1000ft"])
def test_the_altitude_reference_blends_at_the_stated_acceleration(maneuver_id):
    sc = load_scenario(os.path.join(os.path.dirname(__file__), "..", "scenarios", "turn.yaml"))
    m = sc.maneuver(maneuver_id)
    dt = 1 / 120
    prof = reference_profiles(m, 7200, dt, 15000.0, 260.0, 0.0, 20.0)
    alt = np.asarray(prof.altitude_ft)
    sign = math.copysign(1.0, m.delta_ft)
    # 1000 ft at 1500 ft/min, blended in and out at 0.1 g: the end value and the climb rate
    assert alt[0] == 15000.0 and alt[-1] == pytest.approx(15000.0 + m.delta_ft, abs=1e-6)
    hdot = np.asarray(prof.hdot_fps)
    assert np.all(sign * hdot >= -1e-9)  # one way only
    assert np.max(np.abs(hdot)) == pytest.approx(m.vertical_speed_fpm / 60, rel=1e-6)
    accel = np.diff(hdot) / dt
    assert np.max(np.abs(accel)) <= 0.1 * 32.174 * 1.01
