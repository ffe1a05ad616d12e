"""Scenario models: sampling, hash, base merge, faults, RunSpec, JSON schema."""

from __future__ import annotations

import copy
import json
import pickle
from pathlib import Path
from typing import Any

import pytest
import yaml
from pydantic import ValidationError

from fddflight.scenario import (
    ENVELOPE_AXES,
    Bias,
    CornersSampling,
    Disturbance,
    Envelope,
    EnvelopePoint,
    FactorialSampling,
    Gust,
    Jam,
    LatinHypercubeSampling,
    Level,
    LossOfEffectiveness,
    RunSpec,
    Scenario,
    TuningOptions,
    Turbulence,
    Turn,
    export_json_schema,
    load_scenario,
    sample_points,
    scenario_hash,
)

REPO = Path(__file__).resolve().parents[1]
TURN = REPO / "scenarios" / "turn.yaml"

ENV = Envelope(altitude_ft=(15000, 20500), cas_kt=(260, 290), mass_t=(42, 82), cg_mac=(20, 30))


@pytest.fixture(scope="module")
def turn() -> Scenario:
    return load_scenario(TURN)


def _write(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


# --------------------------------------------------------------------------- turn.yaml


def test_turn_yaml_is_the_papers_case(turn: Scenario) -> None:
    assert turn.aircraft == "fdd737"
    assert turn.reference.as_dict() == {
        "altitude_ft": 17750.0,
        "cas_kt": 275.0,
        "mass_t": 62.0,
        "cg_mac": 25.0,
    }
    widths = {ax: hi - lo for ax, (lo, hi) in ((a, turn.envelope.range(a)) for a in ENVELOPE_AXES)}
    assert widths == {"altitude_ft": 5500, "cas_kt": 30, "mass_t": 40, "cg_mac": 10}
    assert len(turn.points()) == 16
    kinds = {m.kind for m in turn.maneuvers}
    assert kinds >= {"level", "turn", "pitch_doublet", "roll_doublet", "altitude_change"}
    assert {"heading_change", "speed_change"} <= kinds and len(turn.maneuvers) >= 6
    turns = [m for m in turn.maneuvers if m.kind == "turn"]
    assert {m.direction for m in turns} == {"left", "right"}
    jams = [f for f in turn.faults if f.kind == "jam"]
    assert {turn.maneuver(f.maneuver).direction for f in jams} == {"left", "right"}
    assert all(f.onset_s < turn.maneuver(f.maneuver).start_s for f in jams)  # jam before turn
    assert turn.fault(turn.tuning.clf_fault).amplitude == 0.5
    assert turn.fdd.evaluation.alpha == 1 and turn.fdd.evaluation.beta == 0
    assert turn.stages == ("simulate", "tune", "worstcase", "report")
    counts = turn.run_counts()
    assert counts["runs"] == 16 * 10 * 3 + 16 * 3 * 3


def test_models_are_frozen_and_hashable(turn: Scenario) -> None:
    with pytest.raises(ValidationError):
        turn.seed = 1  # type: ignore[misc]
    assert isinstance(turn.maneuvers, tuple) and isinstance(turn.envelope.cas_kt, tuple)
    assert hash(turn) == hash(load_scenario(TURN))
    assert pickle.loads(pickle.dumps(turn)) == turn


# --------------------------------------------------------------------------- sampling


def test_corners_give_16_distinct_points_at_the_range_ends() -> None:
    points = sample_points(ENV, CornersSampling(), seed=0)
    assert len(points) == 16 == len(set(points))
    for p in points:
        for ax in ENVELOPE_AXES:
            assert getattr(p, ax) in ENV.range(ax)
    # every axis takes both ends equally often
    for ax in ENVELOPE_AXES:
        lo, hi = ENV.range(ax)
        values = [getattr(p, ax) for p in points]
        assert values.count(lo) == values.count(hi) == 8
    assert sample_points(ENV, CornersSampling(), seed=99) == points  # seed unused


def test_corners_with_reference_and_degenerate_axis() -> None:
    ref = EnvelopePoint(altitude_ft=17750, cas_kt=275, mass_t=62, cg_mac=25)
    points = sample_points(ENV, CornersSampling(include_reference=True), 0, reference=ref)
    assert len(points) == 17 and points[-1] == ref
    fixed = ENV.model_copy(update={"cg_mac": (25.0, 25.0)})
    assert len(sample_points(fixed, CornersSampling(), 0)) == 8


def test_factorial_levels() -> None:
    points = sample_points(ENV, FactorialSampling(levels=3), 0)
    assert len(points) == 81
    assert sorted({p.cas_kt for p in points}) == [260, 275, 290]
    mixed = FactorialSampling(levels={"altitude_ft": 2, "cas_kt": 3, "mass_t": 2, "cg_mac": 4})
    assert len(sample_points(ENV, mixed, 0)) == 48
    with pytest.raises(ValidationError, match="levels missing"):
        FactorialSampling(levels={"altitude_ft": 2})


def test_lhs_is_reproducible_and_stratified() -> None:
    n = 20
    a = sample_points(ENV, LatinHypercubeSampling(n=n), seed=7)
    b = sample_points(ENV, LatinHypercubeSampling(n=n), seed=7)
    c = sample_points(ENV, LatinHypercubeSampling(n=n), seed=8)
    assert a == b and a != c and len(a) == n
    for ax in ENVELOPE_AXES:
        lo, hi = ENV.range(ax)
        strata = sorted(int((getattr(p, ax) - lo) / (hi - lo) * n) for p in a)
        assert strata == list(range(n))  # exactly one point per stratum on every axis
        assert all(lo <= getattr(p, ax) <= hi for p in a)


# --------------------------------------------------------------------------- hash, base


def test_hash_ignores_key_order_and_formatting(turn: Scenario, tmp_path: Path) -> None:
    data = yaml.safe_load(TURN.read_text())

    def reverse(node: Any) -> Any:
        if isinstance(node, dict):
            return {k: reverse(node[k]) for k in reversed(list(node))}
        if isinstance(node, list):
            return [reverse(v) for v in node]
        return node

    shuffled = _write(tmp_path / "shuffled.yaml", reverse(data))
    assert list(yaml.safe_load(shuffled.read_text()))[0] != "name"
    assert scenario_hash(load_scenario(shuffled)) == scenario_hash(turn)
    data["seed"] = float(data["seed"])  # 20240101.0 validates to the same int
    data["sim"].pop("health")  # the defaults, written out in turn.yaml
    assert scenario_hash(load_scenario(_write(tmp_path / "same.yaml", data))) == scenario_hash(turn)


def test_hash_changes_with_any_value(turn: Scenario, tmp_path: Path) -> None:
    base = yaml.safe_load(TURN.read_text())
    for path, value in [("seed", 1), ("maneuvers.1.bank_deg", 29.0), ("sim.duration_s", 59)]:
        data = copy.deepcopy(base)
        *head, last = [int(p) if p.isdigit() else p for p in path.split(".")]
        node: Any = data
        for part in head:
            node = node[part]
        node[last] = value
        changed = load_scenario(_write(tmp_path / "changed.yaml", data))
        assert scenario_hash(changed) != scenario_hash(turn), path
    assert len(scenario_hash(turn)) == 64


def test_base_merges_mappings_and_replaces_lists(turn: Scenario, tmp_path: Path) -> None:
    child = tmp_path / "ci.yaml"
    child.write_text(
        f"base: {TURN}\n"
        "name: turn_ci\n"
        "sim: {duration_s: 20}\n"  # merged: dt_s and health kept from the base
        "maneuvers:\n"  # replaced as a whole
        "  - {id: level, kind: level}\n"
        "  - {id: turn_left_30, kind: turn, bank_deg: 30, direction: left, start_s: 12}\n"
        "disturbances: [{id: calm, sensor_noise_deg: 0.02}]\n"
        "faults: [{id: jam_turn_left, kind: jam, onset_s: 10, maneuver: turn_left_30}]\n"
        "tuning: {problems: [min_crb, min_cdt], clf_fault: null, clf_bracket: null}\n"
    )
    ci = load_scenario(child)
    assert ci.name == "turn_ci" and ci.sim.duration_s == 20 and ci.sim.dt_s == turn.sim.dt_s
    assert [m.id for m in ci.maneuvers] == ["level", "turn_left_30"]
    assert ci.tuning.parameters == turn.tuning.parameters and ci.tuning.clf_fault is None
    assert ci.envelope == turn.envelope
    assert ci.run_counts()["runs"] == 16 * 2 + 16
    assert scenario_hash(ci) != scenario_hash(turn)


def test_base_override_with_another_kind_replaces(tmp_path: Path) -> None:
    # corners' include_reference must not leak into lhs, nor a_1ps into transfer_function
    child = tmp_path / "lhs.yaml"
    child.write_text(
        f"base: {TURN}\n"
        "sampling: {plan: lhs, n: 5}\n"
        "fdd:\n"
        "  residual: {kind: transfer_function, y_num: [10], y_den: [1, 10],"
        " u_num: [10], u_den: [1, 10]}\n"
    )
    s = load_scenario(child)
    assert s.sampling.plan == "lhs" and len(s.points()) == 5
    assert s.fdd.residual.kind == "transfer_function" and s.fdd.evaluation.alpha == 1


# --------------------------------------------------------------------------- faults, tuning


def test_fault_amplitude_and_with_amplitude() -> None:
    bias = Bias(id="b", onset_s=10, maneuver="t", amplitude_deg=-0.5)
    assert bias.amplitude == -0.5
    smaller = bias.with_amplitude(0.2)
    assert isinstance(smaller, Bias) and smaller.amplitude_deg == -0.2 and smaller.id == "b"
    assert bias.amplitude_deg == -0.5  # unchanged
    jam = Jam(id="j", onset_s=10, maneuver="t")
    assert jam.amplitude is None
    with pytest.raises(ValueError, match="no amplitude"):
        jam.with_amplitude(1.0)
    with pytest.raises(ValueError):
        bias.with_amplitude(0.0)
    loe = LossOfEffectiveness(id="l", onset_s=1, maneuver="t", fraction=0.5)
    with pytest.raises(ValidationError):
        loe.with_amplitude(1.5)


def test_tuning_options_validation() -> None:
    t = TuningOptions(parameters={"gamma": (0.001, 1), "alpha": 0.01})
    assert list(t.parameters) == ["alpha", "gamma"]
    with pytest.raises(ValidationError, match="no free parameter"):
        TuningOptions(parameters={"alpha": 0.5})
    with pytest.raises(ValidationError, match="clf_fault"):
        TuningOptions(parameters={"alpha": (0, 1)}, problems=("min_clf",))


# --------------------------------------------------------------------------- RunSpec


def test_runspec_round_trip_and_flat_dict() -> None:
    point = EnvelopePoint(altitude_ft=15000, cas_kt=260, mass_t=42, cg_mac=20)
    turn = Turn(id="turn_left_30", bank_deg=30, direction="left", start_s=12)
    dist = Disturbance(
        id="gusty",
        turbulence=Turbulence(severity=4, windspeed_20ft_kt=30),
        gust=Gust(start_s=20, duration_s=2, amplitude_fps=15),
        sensor_noise_deg=0.02,
    )
    fault = Bias(id="bias", onset_s=10, maneuver="turn_left_30", amplitude_deg=0.5)
    run = RunSpec(
        aircraft="fdd737",
        run_id="r1",
        point=point,
        maneuver=turn,
        disturbance=dist,
        fault=fault,
        seed=5,
    )
    assert RunSpec.model_validate_json(run.model_dump_json()) == run
    assert pickle.loads(pickle.dumps(run)) == run
    flat = run.to_dict()
    json.dumps(flat)
    assert all(not isinstance(v, dict | list | tuple) for v in flat.values())
    assert flat["maneuver_bank_deg"] == 30 and flat["disturbance_gust_amplitude_fps"] == 15
    assert flat["fault_kind"] == "bias" and flat["fault_amplitude"] == 0.5
    free = RunSpec(
        aircraft="fdd737",
        run_id="r0",
        point=point,
        maneuver=Level(id="level"),
        disturbance=dist,
        seed=1,
    )
    free_flat = free.to_dict()
    assert free_flat["fault_id"] is None and free_flat["fault_amplitude"] is None
    calm = free.model_copy(update={"disturbance": Disturbance(id="calm")}).to_dict()
    assert set(calm) == set(free_flat)  # absent turbulence/gust: same columns, None


# --------------------------------------------------------------------------- schema


def test_json_schema_export() -> None:
    schema = export_json_schema()
    text = json.dumps(schema)
    assert json.loads(text) == schema
    assert schema["$schema"].startswith("https://json-schema.org/")
    for name in ("Turn", "EnvelopePoint", "Jam", "Bias", "Disturbance", "FDDConfig"):
        assert name in schema["$defs"], name
    full, overlay = schema["$defs"]["Scenario"], schema["$defs"]["ScenarioOverlay"]
    assert "base" not in full["properties"] and full["additionalProperties"] is False
    assert "base" in overlay["properties"] and overlay["additionalProperties"] is False
    assert overlay["required"] == ["base"] and schema["if"] == {"required": ["base"]}
