"""One onset rule: plant, evidence, run summary and report agree on the first faulty row.

Onsets written as ``k/120`` s with ``dt = 1/120`` s are on a sample: the first faulty
row is ``k``. The float product ``k * dt`` the plant logs as ``t_s`` is below ``k/120``
for 999 of k = 1..12000, so any rule comparing stored times (``t < onset``) counts row
``k`` as pre-fault there; the run summary did, before it took the row from
``fddflight.scenario.timing.onset_row``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_report_common import scenario_data

from fddflight.evidence import load_traces
from fddflight.evidence.summary import summarize
from fddflight.plant.actuator import HydraulicActuator, load_actuator_params
from fddflight.plant.faults import make_fault
from fddflight.plant.faults import onset_row as plant_onset_row
from fddflight.report.data import load_results
from fddflight.scenario import canonical_json, parse_scenario, scenario_hash
from fddflight.scenario.aircraft import aircraft_dir
from fddflight.scenario.timing import onset_row
from fddflight.store import Store, consolidate, write_record, write_trace

DT = 1.0 / 120.0
KS = np.arange(1, 12001)
#: the k whose logged time k*dt is below the onset k/120 (where ``t < onset`` is wrong)
BELOW = [int(k) for k in KS if k * DT < k / 120]


def test_the_float_times_fall_below_the_onset_for_about_one_in_twelve():
    assert len(BELOW) == 999


def test_plant_rule_is_the_scenario_rule_and_gives_row_k():
    assert plant_onset_row is onset_row
    assert all(onset_row(k / 120, DT) == k for k in KS.tolist())


def test_run_summary_counts_row_k_as_the_first_faulty_row():
    for k in KS.tolist():
        n = k + 3
        rows = np.arange(n)
        alarm = rows >= k
        cols = {"t_s": rows * DT, "theta": rows.astype(float), "alarm": alarm}
        m = summarize(cols, dt_s=DT, fault_onset_s=k / 120, t_d_s=0.0)
        assert m["max_theta_before_fault"] == k - 1, k
        assert m["max_theta_fault_window"] == k, k
        assert m["false_alarm"] is False, k
        assert m["detection_time_s"] == 0.0, k


#: plant checks fly the actuator to row k: every 97th k, the first ones and some of BELOW
PLANT_KS = sorted({1, 2, 3, 12000, *KS[::97].tolist(), *BELOW[:: len(BELOW) // 20]})


@pytest.mark.parametrize("k", PLANT_KS)
def test_actuator_fault_first_acts_at_row_k(k):
    act = HydraulicActuator(load_actuator_params(aircraft_dir("fdd737") / "actuator.yaml"))
    act.set_fault(make_fault("bias", k / 120, amplitude=1.0))
    act.reset(0.0)
    first = next(n for n in range(k + 2) if act.step(0.0, 0.0, DT) != 0.0)
    assert first == k


def _store(root, ks):
    data = scenario_data(sim={"duration_s": 101.0, "dt_s": DT})
    sc = parse_scenario(data)
    store = Store.open_for(
        root, name=sc.name, scenario=json.loads(canonical_json(sc)), scenario_hash=scenario_hash(sc)
    )
    ids = []
    for k in ks:
        rid = f"f-{k}"
        n = k + 50
        t = np.arange(n) * DT
        path, rows, nbytes, _ = write_trace(
            root, rid, {"t_s": t, "u_deg": np.zeros(n), "y_deg": np.zeros(n)}, {"run": rid}
        )
        write_record(
            root,
            {
                "run_id": rid,
                "status": "ok",
                "reason": "",
                "fault_id": "jam",
                "fault_kind": "jam",
                "fault_onset_s": k / 120,
                "sim_dt_s": DT,
                "trace_file": f"traces/{path.name}",
                "trace_rows": rows,
                "trace_bytes": nbytes,
            },
        )
        ids.append(rid)
    store.write_run_ids(ids)
    consolidate(root)
    return sc


def test_evidence_and_report_take_row_k(tmp_path):
    ks = sorted({*BELOW[:40], 1, 7, 1200, 6000, 11999})
    ks = [k for k in ks if k < 12000 and (k + 50) * DT < 101.0]
    sc = _store(tmp_path, ks)
    loaded = load_traces(tmp_path, sc)
    assert not loaded.excluded
    got = dict(zip(loaded.info["run_id"], loaded.info["onset_row"], strict=True))
    assert got == {f"f-{k}": k for k in ks}
    assert dict(zip(loaded.run_ids, loaded.trace_set.onset.tolist(), strict=True)) == got
    report = load_results(tmp_path).traces()
    assert dict(zip(report.info["run_id"], report.info["onset_row"], strict=True)) == got


def test_timing_docstring_examples():
    import doctest

    import fddflight.scenario.timing as timing

    result = doctest.testmod(timing)
    assert result.attempted > 0 and result.failed == 0
