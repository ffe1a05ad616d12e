"""Aircraft folders as data: lookup, one-line errors, per-aircraft limits and fingerprint."""

import shutil
from pathlib import Path

import pytest

from fddflight.plant import model_fingerprint
from fddflight.plant.aircraft import AircraftDataError, create_fdm, load_patch
from fddflight.scenario import ScenarioError, parse_scenario
from fddflight.scenario.aircraft import (
    AircraftNotFoundError,
    aircraft_dir,
    known_aircraft,
    load_limits,
)

ROOT = Path(__file__).resolve().parents[1]


def _copy(tmp_path: Path, monkeypatch, name: str) -> Path:
    """A copy of the fdda320 folder named ``name`` on $FDDFLIGHT_AIRCRAFT_PATH."""
    folder = tmp_path / name
    shutil.copytree(ROOT / "aircraft" / "fdda320", folder)
    text = (folder / "patch.yaml").read_text().replace("name: fdda320", f"name: {name}")
    (folder / "patch.yaml").write_text(text)
    monkeypatch.setenv("FDDFLIGHT_AIRCRAFT_PATH", str(tmp_path))
    return folder


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))


def test_the_project_aircraft_are_found_and_an_unknown_one_is_named():
    assert {"fdd737", "fdda320"} <= set(known_aircraft())
    assert aircraft_dir("fdda320") == ROOT / "aircraft" / "fdda320"
    with pytest.raises(AircraftNotFoundError, match=r"unknown aircraft 'fddnone'.*known: .*fdd737"):
        aircraft_dir("fddnone")


def test_a_folder_on_the_search_path_flies_under_its_own_name(tmp_path, monkeypatch):
    _copy(tmp_path, monkeypatch, "fddcopy1")
    fdm = create_fdm("fddcopy1")
    assert fdm.get_model_name() == "fddcopy1"
    assert load_limits("fddcopy1").mass_t == load_limits("fdda320").mass_t


def test_unknown_patch_key_names_the_file_and_key(tmp_path, monkeypatch):
    folder = _copy(tmp_path, monkeypatch, "fddcopy2")
    _edit(folder / "patch.yaml", "strip: [input, output]", "strip: [input, output]\nwings: 2")
    with pytest.raises(AircraftDataError, match=r"fddcopy2/patch.yaml: wings: unknown key"):
        load_patch("fddcopy2")


def test_a_wrong_pitch_component_is_refused_naming_it(tmp_path, monkeypatch):
    folder = _copy(tmp_path, monkeypatch, "fddcopy3")
    _edit(folder / "patch.yaml", "component: Elevator Control", "component: Stabilizer")
    with pytest.raises(AircraftDataError, match=r"patch.yaml: elevator.component: .*'Stabilizer'"):
        create_fdm("fddcopy3", cache_dir=tmp_path / "cache")


def test_a_configuration_property_the_model_lacks_is_refused(tmp_path, monkeypatch):
    """JSBSim would silently create it, and the gear would never be checked."""
    folder = _copy(tmp_path, monkeypatch, "fddcopy4")
    _edit(folder / "patch.yaml", "position: gear/gear-pos-norm", "position: gear/gear-pos")
    with pytest.raises(AircraftDataError, match=r"property 'gear/gear-pos' does not exist"):
        create_fdm("fddcopy4", cache_dir=tmp_path / "cache")


def test_a_missing_control_gain_names_the_file_and_key(tmp_path, monkeypatch):
    from fddflight.plant.aircraft import load_aircraft
    from fddflight.plant.control import ControlDataError

    folder = _copy(tmp_path, monkeypatch, "fddcopy5")
    _edit(folder / "control.yaml", "heading_to_bank: 1.2\n", "")
    with pytest.raises(ControlDataError, match=r"fddcopy5/control.yaml: heading_to_bank: missing"):
        load_aircraft("fddcopy5")


def _scenario(aircraft: str, **envelope) -> dict:
    import yaml

    data = yaml.safe_load((ROOT / "scenarios" / "turn.yaml").read_text())
    data["aircraft"] = aircraft
    data["envelope"].update(envelope)
    return data


def test_scenario_limits_are_the_named_aircraft_s(tmp_path, monkeypatch):
    # 345 kt: inside the A320's VMO (350 kt), above the 737's (340 kt)
    with pytest.raises(
        ScenarioError, match=r"envelope.cas_kt\[1\]: 345 is above the fdd737's 340 kt"
    ):
        parse_scenario(_scenario("fdd737", cas_kt=[260, 345]))
    with pytest.raises(
        ScenarioError, match=r"envelope.mass_t\[0\]: 42 is below the fdda320's 54 t"
    ):
        parse_scenario(_scenario("fdda320", cas_kt=[260, 345]))
    folder = _copy(tmp_path, monkeypatch, "fddcopy6")
    _edit(folder / "limits.yaml", "cas_kt: [150, 350]", "cas_kt: [150]")
    with pytest.raises(ScenarioError, match=r"fddcopy6/limits.yaml: cas_kt"):
        parse_scenario(_scenario("fddcopy6", mass_t=[54, 78]))


def test_the_fingerprint_covers_only_the_scenario_s_aircraft(tmp_path, monkeypatch):
    folder = _copy(tmp_path, monkeypatch, "fddcopy7")
    fingerprint = model_fingerprint.__wrapped__
    own, other = fingerprint("fddcopy7"), fingerprint("fdd737")
    _edit(folder / "control.yaml", "heading_to_bank: 1.2", "heading_to_bank: 1.3")
    assert fingerprint("fddcopy7") != own  # its own data changed: a new plant
    assert fingerprint("fdd737") == other  # another aircraft's store stays valid
