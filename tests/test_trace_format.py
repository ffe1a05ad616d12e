"""The trace file format: what is stored at which dtype, t_s derived, old files still read."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from fddflight.evidence.traces import SIGNALS
from fddflight.plant.sim import BOOL_COLUMNS, MONITOR_COLUMNS, PLANT_COLUMNS
from fddflight.store import atomic_write_bytes, read_trace, trace_path, write_trace
from fddflight.store.traces import (
    STORED_DTYPES,
    TRACE_KEY,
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
            # round to nearest float32: relative error at most 2**-24
            np.testing.assert_array_less(np.abs(got - want), np.abs(want) * 2.0**-24 + 1e-300)
            assert np.any(got != want)  # really stored at float32
        else:
            np.testing.assert_array_equal(got, want)  # t_s, FDD signals, flags: exact
            assert got.dtype == want.dtype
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


def test_a_trace_of_format_1_reads_as_it_was_written(tmp_path):
    cols = _plant_like(100)
    table = trace_table("old", cols, {"run": {"seed": 1}})  # no format marker, float64
    assert TRACE_KEY.encode() not in (table.schema.metadata or {})
    path = trace_path(tmp_path, "old")
    path.parent.mkdir(parents=True)
    atomic_write_bytes(path, trace_bytes(table).to_pybytes())
    back = read_trace(tmp_path, "old")
    assert back.column_names == ["run_id", *cols]
    for name, want in cols.items():
        np.testing.assert_array_equal(back.column(name).to_numpy(), want)
