"""The montecarlo section, its draws, the stage (fake plant), the check gate and the figures."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _campaign_common import SCENARIO

from fddflight.cli import main
from fddflight.execution.expand import campaign_identity
from fddflight.execution.fake import FakePlant
from fddflight.montecarlo.estimates import Settings, estimate, flat_rows
from fddflight.montecarlo.expand import mc_draws, mc_points
from fddflight.montecarlo.stage import MonteCarloError, run_montecarlo
from fddflight.pipeline import run_pipeline as run_campaign
from fddflight.report.montecarlo_plots import detection_time_data, max_theta_data
from fddflight.scenario import ScenarioError, load_scenario, parse_scenario

GUST_DIST = {
    "id": "gusty",
    "gust": {"start_s": 0.5, "duration_s": 0.5, "amplitude_fps": 10.0},
    "sensor_noise_deg": 0.05,
}
MC = {"draws": 6, "gust": {"start_s": [0.2, 1.2], "amplitude_fps": [5.0, 20.0]}}


def scenario_data(**over):
    data = json.loads(json.dumps(SCENARIO))
    data["fdd"]["threshold"] = None  # J_th = (1 + eps) J_f of the grid
    data["disturbances"].append(GUST_DIST)
    data["montecarlo"] = json.loads(json.dumps(MC))
    data.update(over)
    return data


def write_scenario(directory: Path, filename: str, **data) -> Path:
    path = Path(directory) / filename
    path.write_text(json.dumps(data, indent=1))  # JSON is YAML
    return path


def parse(data):
    return parse_scenario(data, source="mc.yaml")


# --------------------------------------------------------------------------- scenario section


def test_section_parses_with_defaults_and_requirements():
    data = scenario_data()
    data["requirements"] = dict(
        data["requirements"], max_false_alarm_per_hour=1e-3, max_missed_probability=0.01
    )
    sc = parse(data)
    assert sc.montecarlo.draws == 6 and sc.montecarlo.confidence == 0.95
    assert sc.montecarlo.points.plan == "grid"
    assert sc.requirements.max_false_alarm_per_hour == 1e-3


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d["montecarlo"].update(drawz=3), "montecarlo.drawz"),
        (lambda d: d["montecarlo"].update(draws=0), "montecarlo.draws"),
        (lambda d: d["montecarlo"].update(maneuvers=["loop"]), "montecarlo.maneuvers[0]"),
        (lambda d: d["montecarlo"].update(faults=["jam", "jam"]), "montecarlo.faults"),
        (lambda d: d["montecarlo"]["gust"].update(start_s=[1.0, 0.5]), "montecarlo.gust.start_s"),
        (lambda d: d["montecarlo"]["gust"].update(start_s=[0.5, 9.0]), "montecarlo.gust.start_s"),
        (lambda d: d["montecarlo"].update(points={"plan": "lhs"}), "montecarlo.points"),
        (lambda d: d["montecarlo"].update(confidence=1.0), "montecarlo.confidence"),
        (lambda d: d.pop("montecarlo") and d.update(stages=["montecarlo"]), "montecarlo"),
        (lambda d: d["requirements"].update(max_missed_probability=1.5), "requirements."),
    ],
)
def test_bad_section_is_one_line_naming_the_field(change, field):
    data = scenario_data()
    change(data)
    with pytest.raises(ScenarioError) as err:
        parse(data)
    text = str(err.value)
    assert "\n" not in text and text.startswith("mc.yaml: ") and field in text


def test_store_identity_ignores_the_montecarlo_section_and_its_requirements():
    base = scenario_data()
    base.pop("montecarlo")
    with_mc = scenario_data()
    with_mc["requirements"] = dict(with_mc["requirements"], max_false_alarm_per_hour=0.1)
    assert campaign_identity(parse(base))[2] == campaign_identity(parse(with_mc))[2]


# --------------------------------------------------------------------------- draws


def test_draws_are_stable_independent_and_nested():
    sc = parse(scenario_data())
    draws = mc_draws(sc)
    # 2 grid points x (2 maneuvers x 3 disturbances + jam x calm) x 6 draws
    assert len(draws) == 2 * (6 + 1) * 6
    assert [d.run.run_id for d in draws] == [d.run.run_id for d in mc_draws(sc)]
    assert len({d.run.seed for d in draws}) == len(draws)  # every draw its own signal
    assert all(d.run.run_id.startswith("mc-") for d in draws)
    more = parse(scenario_data(montecarlo=dict(MC, draws=9)))
    ids_more = {d.run.run_id: d.run.seed for d in mc_draws(more)}
    assert all(ids_more[d.run.run_id] == d.run.seed for d in draws)  # earlier draws kept
    assert len(ids_more) == 2 * 7 * 9


def test_gusts_are_drawn_within_the_ranges_and_other_disturbances_kept():
    sc = parse(scenario_data())
    gusty = [d.run.disturbance.gust for d in mc_draws(sc) if d.run.disturbance.id == "gusty"]
    starts = np.array([g.start_s for g in gusty])
    amps = np.array([g.amplitude_fps for g in gusty])
    assert starts.min() >= 0.2 and starts.max() <= 1.2 and np.unique(starts).size == starts.size
    assert amps.min() >= 5.0 and amps.max() <= 20.0
    assert {g.duration_s for g in gusty} == {0.5}  # no range: the disturbance's own value
    calm = {d.run.disturbance for d in mc_draws(sc) if d.run.disturbance.id == "calm"}
    assert calm == {sc.disturbance("calm")}


def test_lhs_points_are_their_own():
    sc = parse(scenario_data(montecarlo=dict(MC, points={"plan": "lhs", "n": 5})))
    pts = mc_points(sc)
    assert len(pts) == 5 and not set(pts) & set(sc.points())
    assert all(sc.envelope.contains(p) for p in pts)
    assert mc_points(sc) == pts


# --------------------------------------------------------------------------- estimates (pure)


def _table(rows):
    base = {"altitude_ft": 1.0, "cas_kt": 2.0, "mass_t": 3.0, "cg_mac": 4.0}
    return pd.DataFrame([{**base, **r} for r in rows])


def test_estimates_count_alarms_misses_and_groups():
    rows = []
    for i in range(40):  # fault-free: point 0 has 3 of 20 draws at/above J_th = 1
        p = i % 2
        mt = 0.5 + 0.01 * i if not (p == 0 and i < 6) else 1.0 + i
        rows.append(
            dict(eta="e", kind="free", point_index=p, disturbance_id="d", max_theta=mt, t_det=0)
            | {"maneuver_id": "m", "case": "ff-m-d" if i < 30 else "ff-m2-d"}
        )
    for i in range(30):  # fault: 2 never detected, 1 late (t_d 3 s), rest 0.5 s
        t = math.inf if i < 2 else (4.0 if i == 2 else 0.5)
        rows.append(
            dict(eta="e", kind="fault", point_index=i % 2, disturbance_id="d", max_theta=9, t_det=t)
            | {"maneuver_id": "m", "case": "f-j-d"}
        )
    s = Settings(0.95, 1 / 60, 3.0, 1.0, 500, 7)
    recs = estimate(_table(rows), {"e": 1.0}, s)
    assert [(r["group"], r["key"]) for r in recs] == [
        ("overall", "all"),
        ("point", "0"),
        ("point", "1"),
        ("disturbance", "d"),
        ("maneuver", "m"),
        ("case", "f-j-d"),
        ("case", "ff-m-d"),
        ("case", "ff-m2-d"),
    ]
    o = recs[0]
    assert (o["false_alarm"]["k"], o["false_alarm"]["n"]) == (3, 40)
    assert (recs[1]["false_alarm"]["k"], recs[2]["false_alarm"]["k"]) == (3, 0)
    assert (o["missed"]["k"], o["missed"]["never"], o["late"]["k"]) == (3, 2, 3)
    assert o["detection_time"][0]["estimate"] == 0.5
    assert o["detection_time"][2]["estimate"] == "inf"  # 10 % missed: the 99 % is a miss
    # the stratified tail: the two fault-free cases' fits, weighted 30 : 10
    strat = o["tail_by_case"]
    assert (strat["cases"], strat["fitted"]) == (2, 2)
    p_cases = [r["tail"]["exceedance"]["gumbel"]["p_block"] for r in recs[-2:]]
    assert strat["gumbel"]["p_run"] == pytest.approx(0.75 * p_cases[0] + 0.25 * p_cases[1])
    assert strat["worst"]["case"] in ("ff-m-d", "ff-m2-d")
    assert strat["observed"] == 3
    assert strat["gumbel"]["expected_in_sample"] == pytest.approx(30 * p_cases[0] + 10 * p_cases[1])
    flat = flat_rows(recs)
    assert flat.loc[0, "t99_s"] == math.inf and flat.loc[0, "false_alarm_runs"] == 3
    assert flat.loc[0, "tail_worst_case"] == strat["worst"]["case"]
    assert estimate(_table(rows), {"e": 1.0}, s) == recs  # seeded: identical again


# --------------------------------------------------------------------------- the stage


def _campaign(tmp_path: Path, name: str, jobs: int, **over) -> Path:
    path = write_scenario(tmp_path, f"{name}.yaml", **scenario_data(**over))
    out = tmp_path / name
    s = run_campaign(path, out, jobs=jobs, quiet=True, simulate=FakePlant())
    assert s.all_ok
    return out


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """A campaign and its Monte Carlo stage on 2 workers (read-only for the tests)."""
    tmp = tmp_path_factory.mktemp("flown")
    root = _campaign(tmp, "two", 2)
    return root, run_montecarlo(root, jobs=2, quiet=True, simulate=FakePlant())


def test_stage_same_estimates_with_1_and_2_workers_and_resumes(tmp_path, flown):
    one = _campaign(tmp_path, "one", 1)
    two, r2 = flown
    r1 = run_montecarlo(one, jobs=1, quiet=True, simulate=FakePlant())
    assert r1.draws == r2.draws == 84 and r1.simulated == 84
    e1 = json.loads((one / "montecarlo" / "estimates.json").read_text())
    e2 = json.loads((two / "montecarlo" / "estimates.json").read_text())
    assert e1 == e2
    d1 = pd.read_parquet(one / "montecarlo" / "draws.parquet")
    pd.testing.assert_frame_equal(d1, pd.read_parquet(two / "montecarlo" / "draws.parquet"))
    o = r1.overall("nominal")
    assert o["fault_free_draws"] == 72 and o["fault_draws"] == 12
    # J_th is the grid's (1 + eps) J_f
    assert e1["etas"][0]["J_th"] == pytest.approx(1.05 * e1["thresholds"]["nominal"]["J_f_grid"])
    # rerun: nothing simulated, same estimates
    again = run_montecarlo(one, jobs=1, quiet=True, simulate=FakePlant())
    assert again.simulated == 0 and again.reused == 84 and again.estimates == r1.estimates


def test_new_eta_is_evaluated_on_stored_draws_without_new_runs(tmp_path, flown):
    root = tmp_path / "eta"
    shutil.copytree(flown[0], root)
    (root / "tuning").mkdir(exist_ok=True)
    (root / "tuning" / "min_crb.json").write_text(
        json.dumps({"eta": {"alpha": 0.2, "beta": 1.0, "gamma": 2.0}})
    )
    r = run_montecarlo(root, jobs=2, quiet=True, simulate=FakePlant())
    assert r.simulated == 0 and r.etas == ["nominal", "min_crb"]
    assert r.overall("min_crb")["J_th"] != r.overall("nominal")["J_th"]
    flat = pd.read_csv(root / "montecarlo" / "estimates.csv")
    assert set(flat["eta"]) == {"nominal", "min_crb"}
    assert set(flat["group"]) == {"overall", "point", "disturbance", "maneuver", "case"}


def test_failed_draws_are_excluded_and_reported(tmp_path):
    root = _campaign(tmp_path, "bad", 2)
    plant = FakePlant(diverge_for=("mc-ff-level-gusty",))
    r = run_montecarlo(root, jobs=2, quiet=True, simulate=plant)
    assert r.excluded == {"diverged": 12}
    assert r.overall("nominal")["fault_free_draws"] == 72 - 12
    summary = json.loads((root / "montecarlo" / "summary.json").read_text())
    assert len(summary["excluded"]) == 12


def test_stage_refuses_a_scenario_without_section(tmp_path):
    data = scenario_data()
    data.pop("montecarlo")
    path = write_scenario(tmp_path, "plain.yaml", **data)
    run_campaign(path, tmp_path / "plain", jobs=1, quiet=True, simulate=FakePlant())
    with pytest.raises(MonteCarloError, match="no montecarlo section"):
        run_montecarlo(tmp_path / "plain", quiet=True, simulate=FakePlant())


def test_campaign_stage_and_check_gate(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "{}")
    data = scenario_data(stages=["simulate", "montecarlo"])
    data["requirements"] = dict(data["requirements"], max_missed_probability=0.5)
    path = write_scenario(tmp_path, "gate.yaml", **data)
    root = tmp_path / "gate"
    s = run_campaign(path, root, jobs=2, quiet=True, simulate=FakePlant())
    assert s.stages["montecarlo"].startswith("done")
    est = json.loads((root / "montecarlo" / "estimates.json").read_text())
    upper = next(r for r in est["estimates"] if r["group"] == "overall")["missed"]
    assert upper["k"] == 0 and upper["upper_one_sided"] == pytest.approx(1 - 0.05 ** (1 / 12))
    code = main(["check", str(root)])
    out = capsys.readouterr().out
    assert code == 0 and "PASS  P(missed within t_d) <= 0.5" in out
    # a tighter false-alarm requirement than the bound can show: the gate fails, naming it
    data["requirements"]["max_false_alarm_per_hour"] = 1e-6
    write_scenario(tmp_path, "gate.yaml", **data)
    run_campaign(path, root, jobs=2, quiet=True, simulate=FakePlant())
    assert main(["check", str(root)]) == 1
    out = capsys.readouterr().out
    assert "FAIL  false alarms <= 1e-06 per flight hour" in out and "mc_false_alarm" in out


def test_check_fails_without_estimates_and_cli_runs_them(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("FDDFLIGHT_FAKE_PLANT", "{}")
    data = scenario_data()
    data["requirements"] = dict(data["requirements"], max_missed_probability=0.5)
    path = write_scenario(tmp_path, "cli.yaml", **data)
    root = tmp_path / "cli"
    run_campaign(path, root, jobs=1, quiet=True, simulate=FakePlant())
    assert main(["check", str(root)]) == 1
    assert "no Monte Carlo estimates" in capsys.readouterr().out
    assert main(["montecarlo", str(root), "--jobs", "2", "--quiet"]) == 0
    assert main(["check", str(root)]) == 0
    # a changed montecarlo section makes the estimates stale for the gate
    data["montecarlo"] = dict(MC, draws=7)
    write_scenario(tmp_path, "cli.yaml", **data)
    capsys.readouterr()
    assert main(["montecarlo", str(tmp_path / "nowhere")]) == 2
    run_campaign(path, root, jobs=1, quiet=True, simulate=FakePlant())
    assert main(["check", str(root)]) == 1
    assert "another montecarlo section" in capsys.readouterr().out
    # one more draw per point and case: only those are flown, and the gate passes again
    assert main(["montecarlo", str(root), "--scenario", str(path), "--quiet"]) == 0
    summary = json.loads((root / "montecarlo" / "summary.json").read_text())
    assert (summary["simulated"], summary["reused"]) == (2 * 7, 2 * 7 * 6)
    assert main(["check", str(root)]) == 0


# --------------------------------------------------------------------------- figures (data)


def test_figure_data_match_the_estimates(flown):
    root, r = flown
    draws = pd.read_parquet(root / "montecarlo" / "draws.parquet")
    sub = draws[draws["eta"] == "nominal"]
    o = r.overall("nominal")
    d = max_theta_data(sub, o)
    assert d["above"] == o["false_alarm"]["k"]
    assert d["x"].size == o["fault_free_draws"] and np.all(np.diff(d["x"]) >= 0)
    assert d["p_emp"][0] == pytest.approx(72 / 73) and d["p_emp"][-1] == pytest.approx(1 / 73)
    ex = o["tail"]["exceedance"]
    assert d["p_at_jth"]["gumbel"] == pytest.approx(float(ex["gumbel"]["p_block"]), rel=1e-12)
    t = detection_time_data(sub, o, t_d=1.0, required_s=1.0)
    assert t["n"] == o["fault_draws"] and t["never"] == o["missed"]["never"]
    assert t["cdf"][-1] == pytest.approx((t["n"] - t["never"]) / t["n"])
    assert [q[0] for q in t["quantiles"]] == [0.5, 0.95, 0.99]


def test_report_has_the_section(tmp_path, flown):
    from fddflight.report.html import build_report
    from fddflight.report.montecarlo import montecarlo_section

    root = tmp_path / "rep"
    shutil.copytree(flown[0], root)
    text, files, notes = montecarlo_section(tmp_path, None, tmp_path / "figs")
    assert "Monte Carlo: not run" in text and not files and not notes
    out = build_report(root)
    text = out.html.read_text()
    assert "Monte Carlo: probabilities with confidence bounds" in text
    assert any(p.name == "montecarlo_nominal.png" for p in out.figures)
    assert not out.notes


def test_scenario_file_section_loads(tmp_path):
    path = write_scenario(tmp_path, "file.yaml", **scenario_data())
    assert load_scenario(path).montecarlo.gust.amplitude_fps == (5.0, 20.0)


def test_metrics_in_chunks_equal_one_pass(flown):
    from fddflight.montecarlo import _evidence as ev
    from fddflight.store import iter_records

    root, r = flown
    sc = ev.scenario_of(root)
    etas = ev.etas_of(sc, root)
    jth = {
        e["label"]: e["J_th"]
        for e in json.loads((root / "montecarlo/estimates.json").read_text())["etas"]
    }
    records = {rec["run_id"]: rec for rec in iter_records(root / "montecarlo")}
    whole, ex1 = ev.metrics_of_runs(root / "montecarlo", records, etas, jth, sc)
    parts, ex2 = ev.metrics_of_runs(root / "montecarlo", records, etas, jth, sc, chunk=7)
    assert whole == parts and ex1 == ex2 == [] and len(whole) == r.draws


def test_dask_gives_the_same_estimates(tmp_path, flown):
    pytest.importorskip("distributed")
    root = tmp_path / "dask"
    shutil.copytree(flown[0], root, ignore=shutil.ignore_patterns("montecarlo"))
    r = run_montecarlo(root, scheduler="local", jobs=2, quiet=True, simulate=FakePlant())
    assert r.simulated == flown[1].draws
    a = json.loads((root / "montecarlo" / "estimates.json").read_text())
    b = json.loads((flown[0] / "montecarlo" / "estimates.json").read_text())
    assert a == b


def test_turn_montecarlo_campaign_keeps_the_turn_store():
    repo = Path(__file__).resolve().parents[1]
    mc = load_scenario(repo / "campaigns" / "turn_montecarlo.yaml")
    turn = load_scenario(repo / "scenarios" / "turn.yaml")
    assert campaign_identity(mc)[2] == campaign_identity(turn)[2]
    assert mc.name == turn.name and turn.montecarlo is None
    assert len(mc_draws(mc)) == 16 * (10 * 3 + 2 * 3) * 5
    assert mc.requirements.max_missed_probability == 0.01
