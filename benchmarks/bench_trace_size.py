"""Bytes per simulated minute of the trace format, and the options it was chosen among.

Reads the per-run traces of a store written before the float32 format (format 1:
every column float64, ``t_s`` stored; e.g. a CI batch run by an older fddflight), so
each variant starts from the plant's exact values, and prints per variant the bytes
per simulated minute (file bytes, and column chunks per column group):

- ``format 1``: the files as they are;
- ``format 3``: the worker's columns (the online detector's
  :data:`~fddflight.execution.worker.DETECTOR_COLUMNS` left out) through
  :func:`fddflight.store.traces.stored_columns` + ``trace_bytes`` (what a store writes
  now), and the same at other zstd levels, with dictionary encoding on every column,
  without BYTE_STREAM_SPLIT, and with the detector's columns stored;
- ``part``: the format-3 tables as compacted parts, one row group per run (what
  ``store.compact`` writes) against one row group per part.

    python benchmarks/bench_trace_size.py STORE [--every 1]

Sizes only; the CPU time of each variant's encoding is printed beside it as a rough
guide (noisy on a shared machine).
"""

from __future__ import annotations

import argparse
import glob
import time
from collections import Counter
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from fddflight.execution.worker import DETECTOR_COLUMNS
from fddflight.store.rowgroups import empty_file_of, layout_of, source_of, write_part
from fddflight.store.traces import STORED_DTYPES, stored_columns, trace_bytes, trace_table

EXACT = {c for c, d in STORED_DTYPES.items() if d == "float64"}


def _group(name: str) -> str:
    if name == "t_s":
        return "t_s"
    d = STORED_DTYPES.get(name)
    return {"float64": "FDD signals", "float32": "logged only", "bool": "flags"}.get(
        d or "", "other"
    )


def _encode(table: pa.Table, level: int = 3, bss: bool = True, dictionary: bool = False) -> bytes:
    floats = [f.name for f in table.schema if pa.types.is_floating(f.type)]
    sink = pa.BufferOutputStream()
    pq.write_table(
        table,
        sink,
        compression="zstd",
        compression_level=level,
        use_dictionary=True if dictionary else ["run_id"],
        use_byte_stream_split=(floats or False) if bss else False,
        write_page_checksum=True,
    )
    return sink.getvalue().to_pybytes()


def _groups(data: bytes) -> Counter[str]:
    md = pq.read_metadata(pa.BufferReader(data))
    out: Counter[str] = Counter()
    for i in range(md.num_row_groups):
        rg = md.row_group(i)
        for c in range(rg.num_columns):
            col = rg.column(c)
            out[_group(col.path_in_schema)] += col.total_compressed_size
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store", type=Path)
    ap.add_argument("--every", type=int, default=1, help="use every k-th trace")
    args = ap.parse_args(argv)
    files = sorted(glob.glob(str(args.store / "traces" / "*.parquet")))[:: args.every]
    if not files:
        raise SystemExit(f"{args.store}: no per-run traces")
    sizes: Counter[str] = Counter()
    groups: dict[str, Counter[str]] = {}
    cpu: Counter[str] = Counter()
    rows = 0
    new_tables = []
    for f in files:
        old = pq.read_table(f)
        if b"fddflight.trace" in (old.schema.metadata or {}):
            raise SystemExit(f"{f}: already format 2 or 3; give a store of format 1")
        rows += old.num_rows
        raw = Path(f).read_bytes()
        sizes["format 1 (files as written)"] += len(raw)
        groups.setdefault("format 1 (files as written)", Counter()).update(_groups(raw))
        rid = str(old.column("run_id")[0])
        every = {n: old.column(n).to_numpy() for n in old.column_names if n != "run_id"}
        kept = {n: v for n, v in every.items() if n not in DETECTOR_COLUMNS}
        new = trace_table(rid, stored_columns(kept)[0], keys={})
        with_detector = trace_table(rid, stored_columns(every)[0], keys={})
        new_tables.append(new)
        for label, table, kw in (
            ("format 3, zstd 3 (written)", new, {}),
            ("format 3, zstd 1", new, {"level": 1}),
            ("format 3, zstd 6", new, {"level": 6}),
            ("format 3, zstd 9", new, {"level": 9}),
            ("format 3, zstd 3, dictionary on all", new, {"dictionary": True}),
            ("format 3, zstd 3, no BYTE_STREAM_SPLIT", new, {"bss": False}),
            ("format 3, detector's columns stored", with_detector, {}),
        ):
            t0 = time.process_time()
            data = _encode(table, **kw)
            cpu[label] += time.process_time() - t0
            sizes[label] += len(data)
            groups.setdefault(label, Counter()).update(_groups(data))
    # a compacted part: the per-run files' row groups copied (store.rowgroups)
    layout = layout_of(empty_file_of(new_tables[0].schema, trace_bytes))
    sink = pa.BufferOutputStream()
    write_part(sink, layout, (source_of(trace_bytes(t).to_pybytes(), layout) for t in new_tables))
    part = sink.getvalue().size
    one = pa.concat_tables(new_tables, promote_options="default").unify_dictionaries()
    whole = trace_bytes(one.combine_chunks()).size
    minutes = rows * float(pq.read_table(files[0], columns=["t_s"]).column(0)[1].as_py()) / 60
    print(f"{len(files)} traces, {rows} rows, {minutes:.1f} simulated minutes")
    for label, b in sizes.items():
        per = ", ".join(f"{g} {v / minutes / 1e3:.1f}" for g, v in sorted(groups[label].items()))
        t = f"; encode {cpu[label] / len(files) * 1e3:.1f} ms/trace" if label in cpu else ""
        print(f"{label:42s} {b / minutes / 1e6:.3f} MB/min  (kB/min: {per}){t}")
    print(f"{'part, one row group per run (compact)':42s} {part / minutes / 1e6:.3f} MB/min")
    print(f"{'part, one row group for all runs':42s} {whole / minutes / 1e6:.3f} MB/min")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
