"""The trace file format: what is stored at which dtype, t_s derived, old files still read."""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from fddflight.evidence.traces import SIGNALS
from fddflight.plant.sim import BOOL_COLUMNS, MONITOR_COLUMNS, PLANT_COLUMNS
from fddflight.store import atomic_write_bytes, read_trace, trace_path, write_trace
from fddflight.store.traces import (
    RESOLUTION,
    STORED_DTYPES,
    TRACE_KEY,
    at_resolution,
    read_columns,
    trace_bytes,
    trace_table,
)

DT = 1 / 120


def _plant_like(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    cols: dict[str, np.ndarray] = {"t_s": np.arange(n) * DT}  # what plant.sim writes
    for name, _ in PLANT_COLUMNS:
        cols[name] = (
            rng.random(n) > 0.5 if name in BOOL_COLUMNS else rng.standard_normal(n) * 1e3 + 4e4
        )
    cols.update(r_deg=rng.standard_normal(n), theta=rng.random(n), alarm=np.zeros(n, bool))
    cols["load_factor"] = rng.random(n) + 1.0
    return cols


def test_every_plant_column_has_one_stored_dtype_and_fdd_signals_stay_float64():
    plant = {n for n, _ in PLANT_COLUMNS} | set(MONITOR_COLUMNS) | {"load_factor"}
    assert plant <= set(STORED_DTYPES), sorted(plant - set(STORED_DTYPES))
    exact = {*SIGNALS, "x_deg", "r_deg", "theta", "mach"}  # mach: the report's maps read it
    assert {c: STORED_DTYPES[c] for c in exact} == dict.fromkeys(exact, "float64")
    assert {STORED_DTYPES[c] for c in BOOL_COLUMNS} == {"bool"}
    logged = plant - exact - set(BOOL_COLUMNS)
    assert {STORED_DTYPES[c] for c in logged} == {"float32"}
    # every float32 column has a stated resolution, a power of two (exact in float32)
    assert set(RESOLUTION) == {c for c, d in STORED_DTYPES.items() if d == "float32"}
    assert all(math.frexp(step)[0] == 0.5 for step in RESOLUTION.values())


def test_at_resolution_rounds_half_to_even_within_half_a_step():
    step = 2.0**-6
    v = np.array([0.0, step / 2, 3 * step / 2, -step / 2, 1e4 + step / 3, np.nan, np.inf])
    got = at_resolution(v, step)
    assert got.dtype == np.float32
    # ties go to the even multiple: 0.5 -> 0, 1.5 -> 2, -0.5 -> -0
    np.testing.assert_array_equal(got[:4], [0.0, 0.0, 2 * step, -0.0])
    assert got[4] == 1e4  # 1e4 + step/3 rounds down to 1e4 exactly
    assert np.isnan(got[5]) and got[6] == np.inf
    x = np.random.default_rng(3).uniform(-4e4, 4e4, 100_000)
    err = np.abs(at_resolution(x, step).astype(np.float64) - x)
    assert err.max() <= step / 2  # 4e4 / step < 2**24: every multiple is a float32
    assert err.max() > step / 2 * 0.99  # and the rounding really is to the step


def test_round_trip_gives_the_plant_columns_back_at_the_stated_precision(tmp_path):
    cols = _plant_like(7200)
    write_trace(tmp_path, "r1", cols, {"run": {"seed": 1}})
    stored = pq.read_schema(trace_path(tmp_path, "r1"))
    assert "t_s" not in stored.names
    assert stored.field("altitude_ft").type == pa.float32()
    assert stored.field("y_deg").type == pa.float64()
    table = read_trace(tmp_path, "r1")
    assert table.column_names == ["run_id", *cols]
    for name, want in cols.items():
        got = table.column(name).to_numpy()
        if STORED_DTYPES.get(name) == "float32":
            assert got.dtype == np.float64
            # the stated precision: half a step, or float32's own rounding above 2**24 steps
            step = RESOLUTION[name]
            bound = np.maximum(step / 2, np.abs(want) * 2.0**-24)
            assert np.all(np.abs(got - want) <= bound), name
            assert np.any(got != want)  # really stored at its resolution
        else:
            np.testing.assert_array_equal(got, want)  # t_s, FDD signals, flags: exact
            assert got.dtype == want.dtype
    marker = json.loads(stored.metadata[TRACE_KEY.encode()])
    assert marker["format"] == 3
    assert marker["resolution"] == {c: RESOLUTION[c] for c in cols if c in RESOLUTION}
    (only,) = read_columns(tmp_path, ["r1"], ["t_s", "theta"])
    assert isinstance(only, dict)
    np.testing.assert_array_equal(only["t_s"], cols["t_s"])
    assert only["t_s"][7199] == 7199 * DT


def test_a_t_s_that_is_not_n_dt_is_kept_as_given(tmp_path):
    t = np.arange(50) / 120.0  # differs from arange * (1/120) in a few rows
    assert not np.array_equal(t, np.arange(50) * DT)
    write_trace(tmp_path, "r", {"t_s": t, "u_deg": np.ones(50)})
    assert pq.read_schema(trace_path(tmp_path, "r")).field("t_s").type == pa.float64()
    np.testing.assert_array_equal(read_trace(tmp_path, "r").column("t_s").to_numpy(), t)


def _write_as_is(root, run_id, table):
    """``table`` as a per-run file, bypassing write_trace's format (an older writer's)."""
    path = trace_path(root, run_id)
    path.parent.mkdir(parents=True)
    atomic_write_bytes(path, trace_bytes(table).to_pybytes())


def test_a_trace_of_format_1_reads_as_it_was_written(tmp_path):
    cols = _plant_like(100)
    table = trace_table("old", cols, {"run": {"seed": 1}})  # no format marker, float64
    assert TRACE_KEY.encode() not in (table.schema.metadata or {})
    _write_as_is(tmp_path, "old", table)
    back = read_trace(tmp_path, "old")
    assert back.column_names == ["run_id", *cols]
    for name, want in cols.items():
        np.testing.assert_array_equal(back.column(name).to_numpy(), want)


def test_a_trace_of_format_2_float32_to_nearest_reads_as_it_was_written(tmp_path):
    cols = _plant_like(100)
    stored = {k: v.astype(STORED_DTYPES.get(k, v.dtype)) for k, v in cols.items() if k != "t_s"}
    table = trace_table("f2", stored, {"run": {"seed": 1}})
    marker = {"format": 2, "derived": ["t_s"], "dt_s": DT}
    table = table.replace_schema_metadata(
        {**table.schema.metadata, TRACE_KEY.encode(): json.dumps(marker).encode()}
    )
    _write_as_is(tmp_path, "f2", table)
    back = read_trace(tmp_path, "f2")
    assert back.column_names == ["run_id", *cols]
    for name, want in stored.items():
        np.testing.assert_array_equal(back.column(name).to_numpy(), want.astype(float))
    np.testing.assert_array_equal(back.column("t_s").to_numpy(), cols["t_s"])
