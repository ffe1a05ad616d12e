"""One run flown with the scenario's online detector and written as one Parquet trace
(``fddflight sim run``)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from fddflight.evidence.detector import build_detector
from fddflight.execution.worker import trace_metadata_of
from fddflight.store import atomic_write_with
from fddflight.store.traces import trace_table

__all__ = ["fly_and_write", "run_line"]


def fly_and_write(run: Any, fdd_config: Any, out: str | os.PathLike[str]) -> Any:
    """Fly ``run`` with the detector of ``fdd_config``; write its trace to ``out``.

    The file is written atomically and only when the run has rows (a trim failure has
    none). Returns the plant's ``SimResult``.
    """
    import pyarrow.parquet as pq

    from fddflight.plant.sim import simulate

    result = simulate(run, monitor=build_detector(fdd_config, run.sim.dt_s))
    if result.n_rows:
        metadata = trace_metadata_of(
            run, result.status.value, result.reason or "", result.metadata, fdd_config
        )
        table = trace_table(run.run_id, result.columns, metadata)
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_with(out, lambda tmp: pq.write_table(table, tmp, compression="zstd"))
    return result


def run_line(run: Any, result: Any, out: str | os.PathLike[str]) -> str:
    """One line saying what a flown run did (status, rows, altitude change, max theta)."""
    c = result.columns
    text = f"{run.run_id}: {result.status.value}"
    if result.reason:
        text += f" ({result.reason})"
    if result.n_rows:
        text += (
            f", {result.n_rows} rows, altitude change "
            f"{c['altitude_ft'][-1] - c['altitude_ft'][0]:+.1f} ft, max theta "
            f"{c['theta'].max():.4g}, {result.wall_time_s:.2f} s wall -> {out}"
        )
    return text
