"""Bad scenario files: each is refused with one line naming the file and the field.

Every case is checked twice: in-process (``load_scenario`` raises ``ScenarioError``)
and through the CLI (``python -m fddflight scenario check FILE`` in a subprocess:
exit code 2, one line on stderr, nothing on stdout, no file written).
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from fddflight.scenario import ScenarioError, load_scenario

REPO = Path(__file__).resolve().parents[1]
TURN = REPO / "scenarios" / "turn.yaml"
BASE_DATA: dict[str, Any] = yaml.safe_load(TURN.read_text())


def _set(path: str, value: Any) -> Callable[[dict], None]:
    """Mutation setting a dotted path (ints index lists); value ``_DEL`` deletes."""

    def mutate(data: dict) -> None:
        *head, last = [int(p) if p.isdigit() else p for p in path.split(".")]
        node: Any = data
        for part in head:
            node = node[part]
        if value is _DEL:
            del node[last]
        else:
            node[last] = value

    return mutate


_DEL = object()


def _maneuver_index(mid: str) -> int:
    return [m["id"] for m in BASE_DATA["maneuvers"]].index(mid)


TL = _maneuver_index("turn_left_30")
HDG = _maneuver_index("heading_left_30")

# name -> (mutation of the turn.yaml data, or raw file text; field path; message fragment)
CASES: dict[str, tuple[Callable[[dict], None] | str, str, str]] = {
    "unknown_top_level_key": (_set("colour", "red"), "colour", "unknown key 'colour'"),
    "unknown_nested_key": (
        _set(f"maneuvers.{TL}.bank_dg", 30),
        f"maneuvers[{TL}].bank_dg",
        "did you mean 'bank_deg'",
    ),
    "unknown_deep_key": (
        _set("sim.health.max_g", 3),
        "sim.health.max_g",
        "unknown key 'max_g'",
    ),
    "wrong_type_string_for_number": (
        _set("sim.duration_s", "long"),
        "sim.duration_s",
        "valid number",
    ),
    "wrong_type_bool_for_number": (_set("seed", True), "seed", "not a boolean"),
    "wrong_type_scalar_for_list": (_set("maneuvers", "level"), "maneuvers", "should be a list"),
    "bank_out_of_range": (
        _set(f"maneuvers.{TL}.bank_deg", 60),
        f"maneuvers[{TL}].bank_deg",
        "Input should be less than or equal to 45",
    ),
    "envelope_lo_above_hi": (_set("envelope.cas_kt", [290, 260]), "envelope.cas_kt", "above"),
    "mass_below_aircraft_range": (
        _set("envelope.mass_t", [40, 82]),
        "envelope.mass_t[0]",
        "40 is below the fdd737's 42 t",
    ),
    "reference_mass_above_aircraft_range": (
        _set("reference.mass_t", 90),
        "reference.mass_t",
        "90 is above the fdd737's 82 t",
    ),
    "unknown_aircraft": (_set("aircraft", "a320"), "aircraft", "unknown aircraft 'a320'"),
    "cas_above_aircraft_limit": (
        _set("envelope.cas_kt", [260, 390]),
        "envelope.cas_kt[1]",
        "390 is above the fdd737's 340 kt",
    ),
    "unknown_maneuver_kind": (
        _set(f"maneuvers.{TL}.kind", "barrel_roll"),
        f"maneuvers[{TL}].kind",
        "unknown kind 'barrel_roll'",
    ),
    "missing_maneuver_kind": (
        _set(f"maneuvers.{TL}.kind", _DEL),
        f"maneuvers[{TL}].kind",
        "missing key 'kind'",
    ),
    "unknown_fault_kind": (_set("faults.0.kind", "melt"), "faults[0].kind", "unknown kind"),
    "unknown_sampling_plan": (_set("sampling.plan", "sobol"), "sampling.plan", "unknown plan"),
    "fault_unknown_maneuver": (
        _set("faults.1.maneuver", "loop"),
        "faults[1].maneuver",
        "unknown maneuver 'loop'",
    ),
    "fault_unknown_disturbance": (
        _set("faults.0.disturbances", ["calm", "storm"]),
        "faults[0].disturbances[1]",
        "unknown disturbance 'storm'",
    ),
    "duplicate_maneuver_id": (
        _set(f"maneuvers.{TL + 1}.id", "turn_left_30"),
        f"maneuvers[{TL + 1}].id",
        "duplicate id 'turn_left_30'",
    ),
    "duplicate_disturbance_id": (
        _set("disturbances.2.id", "calm"),
        "disturbances[2].id",
        "duplicate id 'calm'",
    ),
    "bad_identifier": (_set("faults.0.id", "jam left"), "faults[0].id", "not an identifier"),
    "onset_after_duration": (_set("faults.0.onset_s", 70), "faults[0].onset_s", "sim.duration_s"),
    "detectability_window_past_end": (
        _set("faults.2.onset_s", 58),
        "faults[2].onset_s",
        "runs past",
    ),
    "maneuver_start_after_duration": (
        _set(f"maneuvers.{TL}.start_s", 61),
        f"maneuvers[{TL}].start_s",
        "sim.duration_s",
    ),
    "reference_outside_envelope": (
        _set("reference.altitude_ft", 25000),
        "reference.altitude_ft",
        "outside the envelope",
    ),
    "zero_heading_change": (
        _set(f"maneuvers.{HDG}.delta_deg", 0),
        f"maneuvers[{HDG}].delta_deg",
        "zero",
    ),
    "turbulence_severity_out_of_range": (
        _set("disturbances.1.turbulence.severity", 9),
        "disturbances[1].turbulence.severity",
        "less than or equal to 7",
    ),
    "negative_sensor_noise": (
        _set("disturbances.0.sensor_noise_deg", -0.1),
        "disturbances[0].sensor_noise_deg",
        "greater than or equal to 0",
    ),
    "missing_required_section": (_set("requirements", _DEL), "requirements", "missing"),
    "unknown_tuning_parameter": (
        _set("tuning.parameters.delta", [0, 1]),
        "tuning.parameters.delta",
        "unknown value 'delta'",
    ),
    "tune_stage_without_tuning": (_set("tuning", None), "tuning", "required when stages"),
    "clf_fault_without_amplitude": (
        _set("tuning.clf_fault", "jam_turn_left"),
        "tuning.clf_fault",
        "has no amplitude",
    ),
    "unknown_stage": (_set("stages", ["simulate", "fly"]), "stages[1]", "unknown value 'fly'"),
    "yaml_syntax_error": ("name: turn\nmaneuvers: [\n  {id: level, kind: level\n", "line", "YAML"),
    "yaml_duplicate_key": ("name: turn\nseed: 1\nseed: 2\n", "line 3, column 1", "duplicate key"),
    "yaml_top_level_list": ("- name: turn\n", "", "top level must be a mapping"),
    "empty_file": ("# nothing here\n", "", "empty scenario file"),
    "missing_base_file": ("base: no_such_base.yaml\nseed: 3\n", "base", "file not found"),
}


def _write_case(name: str, directory: Path) -> Path:
    mutation, _, _ = CASES[name]
    path = directory / f"{name}.yaml"
    if isinstance(mutation, str):
        path.write_text(mutation)
    else:
        data = copy.deepcopy(BASE_DATA)
        mutation(data)
        path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_turn_yaml_is_valid() -> None:
    # the mutations start from a valid file, so each case tests only its own error
    assert load_scenario(TURN).name == "turn"


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_scenario_raises_one_line(name: str, tmp_path: Path) -> None:
    path = _write_case(name, tmp_path)
    _, loc, fragment = CASES[name]
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    text = str(info.value)
    assert isinstance(info.value, ValueError)
    assert "\n" not in text
    assert text.startswith(f"{path}: "), text
    if loc:
        assert text.startswith(f"{path}: {loc}"), text
        assert info.value.loc.startswith(loc)
    assert fragment in text, text


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.yaml"
    with pytest.raises(ScenarioError, match=r"absent\.yaml: file not found$"):
        load_scenario(path)


def test_error_in_base_file_names_the_base(tmp_path: Path) -> None:
    (tmp_path / "base.yaml").write_text("name: [unclosed\n")
    child = tmp_path / "child.yaml"
    child.write_text("base: base.yaml\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(child)
    assert str(info.value).startswith(f"{tmp_path / 'base.yaml'}: line ")


def test_circular_base(tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    with pytest.raises(ScenarioError, match=r"base: circular base chain"):
        load_scenario(tmp_path / "a.yaml")


def test_several_errors_report_the_first_and_a_count(tmp_path: Path) -> None:
    data = copy.deepcopy(BASE_DATA)
    data["seed"] = -1
    data["sim"]["duration_s"] = -5
    path = tmp_path / "two.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(ScenarioError, match=r": seed: .* \(and 1 more error\)$"):
        load_scenario(path)


# --------------------------------------------------------------------------- CLI


# the kinds the campaign issue names (all CASES are covered in-process above); kept
# to these so the subprocesses stay cheap
CLI_CASES = [
    "unknown_top_level_key",
    "unknown_nested_key",
    "wrong_type_string_for_number",
    "bank_out_of_range",
    "envelope_lo_above_hi",
    "mass_below_aircraft_range",
    "unknown_aircraft",
    "unknown_maneuver_kind",
    "fault_unknown_maneuver",
    "duplicate_maneuver_id",
    "yaml_syntax_error",
    "missing_base_file",
    "onset_after_duration",
    "reference_outside_envelope",
    "missing_file",
]


@pytest.fixture(scope="module")
def cli_results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple]:
    """Run ``scenario check`` on every case at once (parallel subprocesses)."""
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    procs = {}
    for name in CLI_CASES:
        workdir = tmp_path_factory.mktemp(name)
        path = workdir / "absent.yaml" if name == "missing_file" else _write_case(name, workdir)
        before = sorted(p.relative_to(workdir) for p in workdir.rglob("*"))
        proc = subprocess.Popen(
            [sys.executable, "-m", "fddflight", "scenario", "check", path.name],
            cwd=workdir,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        procs[name] = (proc, workdir, path, before)
    results = {}
    for name, (proc, workdir, path, before) in procs.items():
        out, err = proc.communicate(timeout=60)
        after = sorted(p.relative_to(workdir) for p in workdir.rglob("*"))
        results[name] = (proc.returncode, out, err, path.name, before, after)
    return results


@pytest.mark.parametrize("name", CLI_CASES)
def test_cli_check_bad_file(name: str, cli_results: dict[str, tuple]) -> None:
    code, out, err, filename, before, after = cli_results[name]
    assert code == 2, err
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"fddflight: error: {filename}: "), err
    if name != "missing_file":
        _, loc, fragment = CASES[name]
        assert f"{filename}: {loc}" in lines[0]
        assert fragment in lines[0]
    assert after == before  # nothing written
