"""``fddflight sim run``: one run from the command line to a Parquet trace."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[1]
TURN = REPO / "scenarios" / "turn.yaml"


def documented_trace_metadata_keys() -> list[str]:
    """The ``fddflight.*`` keys of the trace metadata table in docs/store.md."""
    text = (REPO / "docs" / "store.md").read_text()
    section = text.split("Key-value metadata", 1)[1].split("\n## ", 1)[0]
    rows = [ln.split("|")[1] for ln in section.splitlines() if ln.startswith("| `")]
    keys = [k for row in rows for k in re.findall(r"`(fddflight\.[a-z_]+)`", row)]
    assert keys, "docs/store.md has no trace metadata table"
    return keys


def _cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "fddflight", "sim", "run", *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_sim_run_writes_a_trace_with_inputs_as_metadata(tmp_path):
    out = tmp_path / "trace.parquet"
    proc = _cli(
        TURN,
        "--point",
        "altitude_ft=16000,cas_kt=280,mass_t=70,cg_mac=22",
        "--fault",
        "jam_turn_left",
        "--disturbance",
        "light_turbulence",
        "--out",
        out,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert "ok" in proc.stdout and str(out) in proc.stdout
    table = pq.read_table(out)
    assert table.num_rows == 60 * 120
    for name in (
        "t_s",
        "u_deg",
        "x_deg",
        "y_deg",
        "pos_limited",
        "rate_limited",
        "altitude_ft",
        "cas_kt",
        "mach",
        "qbar_psf",
        "alpha_deg",
        "bank_deg",
        "beta_deg",
        "load_factor",
        "hinge_load_N",
        "actuator_gain_1ps",
        "r_deg",
        "theta",
        "alarm",
    ):
        assert name in table.column_names, name
    meta = {k.decode(): v.decode() for k, v in table.schema.metadata.items()}
    assert '"mass_t":70.0' in meta["fddflight.run"].replace(" ", "")
    assert '"fault_kind":"jam"' in meta["fddflight.run"].replace(" ", "")
    # the keys docs/store.md documents, exactly (a campaign's traces: test_store_docs)
    # fddflight.stop: search runs only (tests/test_early_stop.py)
    assert set(meta) == set(documented_trace_metadata_keys()) - {"fddflight.stop"}
    assert json.loads(meta["fddflight.status"]) == "ok"
    assert json.loads(meta["fddflight.fdd"])["residual"]["kind"] == "actuator_first_order"
    assert "trim" in json.loads(meta["fddflight.plant"])
    x = table.column("x_deg").to_numpy()
    t = table.column("t_s").to_numpy()
    assert np.all(x[t >= 10.0] == x[np.searchsorted(t, 10.0 - 1e-9)])  # jammed
    assert not list(tmp_path.glob("*.tmp*"))  # nothing half-written


def test_sim_run_rejects_a_bad_point_with_one_line_and_exit_2(tmp_path):
    out = tmp_path / "trace.parquet"
    proc = _cli(TURN, "--point", "mass_t=200", "--out", out, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--point" in lines[0] and "mass_t" in lines[0]
    assert not out.exists()
    proc = _cli(TURN, "--maneuver", "loop_the_loop", "--out", out, cwd=tmp_path)
    assert proc.returncode == 2 and "--maneuver" in proc.stderr and not out.exists()


def test_sim_run_flies_the_campaigns_run_for_the_same_inputs(tmp_path):
    from fddflight.execution.expand import expand
    from fddflight.scenario import load_scenario

    corner = next(
        r
        for r in expand(load_scenario(TURN))
        if r.fault is None and r.maneuver.id == "level" and r.disturbance.id == "calm"
    )
    p = corner.point
    out = tmp_path / "t.parquet"
    proc = _cli(
        TURN,
        "--point",
        f"altitude_ft={p.altitude_ft},cas_kt={p.cas_kt},mass_t={p.mass_t},cg_mac={p.cg_mac}",
        "--maneuver",
        "level",
        "--disturbance",
        "calm",
        "--out",
        out,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"{corner.run_id}: ok")
    meta = pq.read_table(out).schema.metadata[b"fddflight.run"].decode()
    assert f'"seed":{corner.seed}' in meta.replace(" ", "")
