"""``fddflight export``: the tuned detector as JSON and as C99, compiled and run.

A small campaign flown by the fake plant (a first-order actuator with a jam, sensor
noise; its online detector is stepped in the loop like the real plant's) and tuned
by the real tuning stage gives a results folder. The exported C, compiled by the
system compiler into a shared library, is fed each stored trace's ``u_deg`` and
``y_deg``. Tolerances: r and theta within 1e-12 relative to the trace's largest
|r| / theta (in practice they are bit-identical, which is asserted for the online
detector: same constants, same order of operations, no FMA contraction under
``-std=c99``); the alarm identical on every row.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from _campaign_common import write_scenario

from fddflight.cli import main
from fddflight.execution.fake import FakePlant
from fddflight.fdd import LinearResidual, Narendra, OnlineDetector
from fddflight.fdd.export import c_sources, detector_document, detector_from_document
from fddflight.pipeline import run_pipeline as run_campaign

#: these tests read, damage or glob per-run trace files: compaction off (conftest)
PER_RUN_TRACE_FILES = True

CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")

HARNESS = r"""
#include "PREFIX.h"
void run(long n, const double *y, const double *u, double *r, double *theta, int *alarm)
{
    PREFIX_state s;
    long i;
    PREFIX_init(&s, y[0], u[0]);
    for (i = 0; i < n; ++i) {
        PREFIX_output o = PREFIX_step(&s, y[i], u[i]);
        r[i] = o.r;
        theta[i] = o.theta;
        alarm[i] = o.alarm;
    }
}
"""


def _cli(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def _compile(src_dir: Path, prefix: str, build: Path):
    """The exported C plus the harness as a shared library; its ``run`` function."""
    build.mkdir(parents=True, exist_ok=True)
    harness = build / "harness.c"
    harness.write_text(HARNESS.replace("PREFIX", prefix))
    lib = build / f"lib{prefix}.so"
    cmd = [CC, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-shared", "-fPIC"]
    cmd += ["-I", str(src_dir), str(harness), str(src_dir / f"{prefix}.c"), "-o", str(lib)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    fn = ctypes.CDLL(str(lib)).run
    dptr = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    iptr = np.ctypeslib.ndpointer(dtype=np.intc, flags="C_CONTIGUOUS")
    fn.argtypes = [ctypes.c_long, dptr, dptr, dptr, dptr, iptr]
    fn.restype = None

    def run(y: np.ndarray, u: np.ndarray):
        y = np.ascontiguousarray(y, dtype=np.float64)
        u = np.ascontiguousarray(u, dtype=np.float64)
        r, theta = np.empty_like(y), np.empty_like(y)
        alarm = np.empty(y.size, dtype=np.intc)
        fn(y.size, y, u, r, theta, alarm)
        return r, theta, alarm.astype(bool)

    return run


def _online(det: OnlineDetector, y: np.ndarray, u: np.ndarray):
    det.reset(float(y[0]), float(u[0]))
    rows = [det.step(a, b) for a, b in zip(y.tolist(), u.tolist(), strict=True)]
    r, theta, alarm = (np.array(c) for c in zip(*rows, strict=True))
    return r, theta, alarm.astype(bool)


def _close(a: np.ndarray, b: np.ndarray, rtol: float = 1e-12) -> bool:
    scale = max(float(np.max(np.abs(b))), 1e-300)
    return bool(np.max(np.abs(a - b)) <= rtol * scale)


@pytest.fixture(scope="module")
def tuned(tmp_path_factory) -> Path:
    """A fake-plant campaign (10 runs) tuned by the real tuning stage (min_crb, min_cdt)."""
    d = tmp_path_factory.mktemp("export")
    path = write_scenario(
        d,
        tuning={
            "parameters": {"alpha": [0.001, 1], "beta": [0, 2], "gamma": [0.01, 5]},
            "problems": ["min_crb", "min_cdt"],
            "popsize": 5,
            "maxiter": 6,
        },
        stages=["simulate", "tune"],
    )
    summary = run_campaign(path, d / "res", jobs=1, quiet=True, simulate=FakePlant())
    assert summary.exit_code() == 0
    assert (d / "res" / "tuning" / "min_cdt.json").is_file()
    return d / "res"


def _traces(root: Path):
    for p in sorted((root / "traces").glob("*.parquet")):
        t = pq.read_table(p).to_pandas()
        yield p.stem, t


@needs_cc
def test_exported_c_reproduces_the_tuned_detector(tuned: Path, tmp_path: Path) -> None:
    out = tmp_path / "exp"
    code, stdout, stderr = _cli("export", str(tuned), "--eta", "min_cdt", "--out", str(out))
    assert code == 0, stderr
    assert "min_cdt" in stdout
    assert {p.name for p in out.iterdir()} == {"detector.json", "fdd_detector.h", "fdd_detector.c"}
    doc = json.loads((out / "detector.json").read_text())
    tuning = json.loads((tuned / "tuning" / "min_cdt.json").read_text())
    # eta and J_th are the tuning stage's: J_th = (1 + eps) J_f of the grid
    assert doc["threshold"]["J_th"] == tuning["criteria"]["J_th"]
    crit = tuning["criteria"]
    assert doc["threshold"]["J_th"] == pytest.approx((1 + crit["eps"]) * crit["J_f"], rel=1e-12)
    eta = tuning["eta"]
    assert doc["evaluation"]["alpha"] == eta["alpha"] and doc["evaluation"]["beta"] == eta["beta"]
    assert doc["evaluation"]["gamma_1ps"] == eta["gamma"]
    assert doc["source"]["eta_source"].endswith("tuning/min_cdt.json")

    # an independent Python detector from the tuning file and the scenario (a = 10, k0 = 15.7)
    dt = 0.05
    residual = LinearResidual.actuator_first_order(10.0, 15.7, dt)
    narendra = Narendra(eta["alpha"], eta["beta"], eta["gamma"], dt)
    det = OnlineDetector(residual, narendra, crit["J_th"])
    rebuilt = detector_from_document(doc)
    assert rebuilt.residual == residual and rebuilt.narendra == narendra

    run_c = _compile(out, "fdd_detector", tmp_path / "build")
    n_alarm = 0
    for run_id, t in _traces(tuned):
        y, u = t["y_deg"].to_numpy(), t["u_deg"].to_numpy()
        r_c, th_c, al_c = run_c(y, u)
        r_on, th_on, al_on = _online(det, y, u)
        r_off, th_off, al_off = det.offline(y, u)
        # online: the same arithmetic in the same order, so the same bits
        assert np.array_equal(r_c, r_on) and np.array_equal(th_c, th_on), run_id
        assert np.array_equal(al_c, al_on), run_id
        # offline (scipy lfilter): the same to rounding
        assert _close(r_c, r_off) and _close(th_c, th_off), run_id
        assert np.array_equal(al_c, al_off), run_id
        n_alarm += int(al_c.any())
    assert n_alarm > 0  # the tuned threshold raises alarms on the jam runs: alarms are compared


@needs_cc
def test_exported_c_reproduces_what_the_detector_gave_in_flight(
    tuned: Path, tmp_path: Path
) -> None:
    """The scenario's own eta and fixed threshold 0.05, run in C over a stored trace's
    u and y, give the flying detector's max theta and first alarm (the run's record)
    bit for bit: the trace stores no theta, so this is what makes it derivable."""
    out = tmp_path / "nominal"
    code, _, stderr = _cli(
        "export", str(tuned), "--eta", "nominal", "--threshold", "0.05", "--out", str(out),
        "--prefix", "jam_monitor",
    )  # fmt: skip
    assert code == 0, stderr
    assert (out / "jam_monitor.h").is_file()
    run_c = _compile(out, "jam_monitor", tmp_path / "build")
    records = pq.read_table(tuned / "runs.parquet").to_pandas().set_index("run_id")
    alarms = 0
    for run_id, t in _traces(tuned):
        assert not {"r_deg", "theta", "alarm"} & set(t.columns)  # derived, not stored
        r_c, th_c, al_c = run_c(t["y_deg"].to_numpy(), t["u_deg"].to_numpy())
        rec = records.loc[run_id]
        assert th_c.max() == rec["max_theta"], run_id
        assert np.abs(r_c).max() == rec["max_abs_r_deg"], run_id
        hits = np.flatnonzero(al_c)  # t_s is row * dt (docs/store.md)
        assert bool(hits.size) == np.isfinite(rec["first_alarm_s"]), run_id
        if hits.size:
            assert hits[0] * rec["sim_dt_s"] == rec["first_alarm_s"], run_id
        alarms += int(al_c.sum())
    assert alarms > 0


@needs_cc
def test_second_order_residual_in_c(tmp_path: Path) -> None:
    """The general (order > 1) path: a second-order transfer-function residual."""
    dt = 0.01
    res = LinearResidual.from_continuous(
        [1.0, 30.0], [1.0, 12.0, 40.0], [-30.0], [1.0, 12.0, 40.0], dt
    )
    assert res.order == 2
    det = OnlineDetector(res, Narendra(0.3, 2.0, 0.5, dt), threshold=0.4)
    doc = detector_document(res, det.narendra, det.threshold, source={"test": "order 2"})
    header, source = c_sources(doc, "second")
    (tmp_path / "second.h").write_text(header)
    (tmp_path / "second.c").write_text(source)
    run_c = _compile(tmp_path, "second", tmp_path / "build")
    rng = np.random.default_rng(3)
    n = 3000
    u = 2.0 + np.cumsum(0.05 * rng.standard_normal(n))
    y = u + 0.3 * (np.arange(n) > 1500) + 0.01 * rng.standard_normal(n)
    y[0] = u[0] = 2.0
    r_c, th_c, al_c = run_c(y, u)
    r_on, th_on, al_on = _online(det, y, u)
    assert np.array_equal(r_c, r_on) and np.array_equal(th_c, th_on)
    assert np.array_equal(al_c, al_on) and al_c.any() and not al_c.all()
    r_off, th_off, al_off = det.offline(y, u)
    assert _close(r_c, r_off) and _close(th_c, th_off) and np.array_equal(al_c, al_off)


def test_bad_input_exit_2_nothing_written(tuned: Path, tmp_path: Path) -> None:
    out = tmp_path / "never"
    code, _, err = _cli("export", str(tuned), "--eta", "min_clf", "--out", str(out))
    assert (
        code == 2
        and "no tuning result 'min_clf'" in err
        and "have: nominal, min_crb, min_cdt" in err
    )
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"eta": {"alpha": 1.0, "beta": "x", "gamma": 0.1}}))
    code, _, err = _cli("export", str(tuned), "--eta", str(bad), "--out", str(out))
    assert code == 2 and f"{bad}: eta.beta: expected a number" in err
    no_jth = tmp_path / "no_jth.json"
    no_jth.write_text(json.dumps({"eta": {"alpha": 1.0, "beta": 0.5, "gamma": 0.1}}))
    code, _, err = _cli("export", str(tuned), "--eta", str(no_jth), "--out", str(out))
    assert code == 2 and "no J_th" in err
    code, _, err = _cli(
        "export", str(tuned), "--eta", "min_cdt", "--prefix", "9bad", "--out", str(out)
    )
    assert code == 2 and "not a C identifier" in err
    code, _, err = _cli("export", str(tmp_path), "--eta", "min_cdt")
    assert code == 2
    assert not out.exists()


def test_untuned_nominal_uses_the_fixed_threshold_and_a_tuned_pole(tmp_path: Path) -> None:
    """No tuning yet: 'nominal' is fdd.evaluation with fdd.threshold; an eta file's
    residual pole a replaces the scenario's (eq. 26 rebuilt with it)."""
    path = write_scenario(tmp_path, stages=["simulate"])
    summary = run_campaign(path, tmp_path / "res", jobs=1, quiet=True, simulate=FakePlant())
    assert summary.exit_code() == 0 and not (tmp_path / "res" / "tuning").exists()
    code, _, err = _cli("export", str(tmp_path / "res"), "--eta", "nominal")
    assert code == 0, err
    doc = json.loads((tmp_path / "res" / "export" / "nominal" / "detector.json").read_text())
    assert doc["threshold"]["J_th"] == 0.05
    assert doc["source"]["eta_source"] == "fdd.evaluation of the scenario"
    assert doc["source"]["threshold_source"] == "fdd.threshold of the scenario"
    assert (doc["evaluation"]["alpha"], doc["evaluation"]["beta"]) == (1.0, 0.5)
    eta = tmp_path / "pole.json"
    eta.write_text(json.dumps({"eta": {"alpha": 1, "beta": 0, "gamma": 0, "a": 4.0}, "J_th": 0.2}))
    code, _, err = _cli("export", str(tmp_path / "res"), "--eta", str(eta))
    assert code == 0, err
    doc = json.loads((tmp_path / "res" / "export" / "pole" / "detector.json").read_text())
    assert doc["residual"]["design"] == {
        "kind": "actuator_first_order",
        "a_1ps": 4.0,
        "k0_1ps": 15.7,
    }
    assert doc["threshold"]["J_th"] == 0.2
    assert detector_from_document(doc).residual == LinearResidual.actuator_first_order(
        4.0, 15.7, 0.05
    )
