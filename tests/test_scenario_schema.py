"""The exported JSON Schema as an editor uses it: validated with ``jsonschema``.

Every file of scenarios/ and campaigns/ validates; an out-of-range value, an
unknown key or a missing required key fails both the schema and the loader (so the
schema says what ``scenario check`` says); overlay files (``base:``) are checked
without "required" errors; only standard keywords are used.
"""

from __future__ import annotations

import copy
import json
import os
import re
import stat
from pathlib import Path

import jsonschema
import pytest
import yaml

from fddflight.cli import main
from fddflight.scenario import (
    PHYSICAL_BOUNDS,
    ScenarioError,
    export_json_schema,
    load_scenario,
)
from fddflight.scenario.loader import apply_axis_limits

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted([*ROOT.glob("scenarios/*.yaml"), *ROOT.glob("campaigns/*.yaml")])


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft202012Validator:
    schema = export_json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)  # a valid 2020-12 schema
    return jsonschema.Draft202012Validator(schema)


def _errors(validator, data) -> list[str]:
    """Every error, with those inside ``anyOf``/``oneOf`` branches (what an editor lists)."""
    out: list[str] = []

    def walk(errors) -> None:
        for e in errors:
            out.append(f"{'/'.join(map(str, e.absolute_path))}: {e.message}")
            walk(e.context or ())

    walk(validator.iter_errors(data))
    return out


def test_only_standard_keywords() -> None:
    text = json.dumps(export_json_schema())
    for key in ("ge", "le", "gt", "lt", "discriminator"):
        assert f'"{key}":' not in text, key
    # cas_kt's upper bound, standard: the widest of the bundled aircraft (A320's VMO)
    assert re.search(r'"maximum": 350\.0', text)
    text_737 = json.dumps(export_json_schema(aircraft="fdd737"))
    assert re.search(r'"maximum": 340\.0', text_737)  # the 737's VMO


@pytest.mark.parametrize("path", FILES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_project_file_validates(validator, path: Path) -> None:
    data = yaml.safe_load(path.read_text())
    assert _errors(validator, data) == []


def test_there_are_overlays_and_full_files() -> None:
    kinds = {"base" in yaml.safe_load(p.read_text()) for p in FILES}
    assert kinds == {True, False}


def _turn() -> dict:
    return yaml.safe_load((ROOT / "scenarios" / "turn.yaml").read_text())


def _ci() -> dict:
    return yaml.safe_load((ROOT / "campaigns" / "ci.yaml").read_text())


# (where, value, the schema's message): each also fails the loader
BAD = [
    (("envelope", "cas_kt"), [260, 390], "390 is greater than the maximum of 350.0"),
    (("reference", "mass_t"), 30, "30 is less than the minimum of 42.0"),
    (("requirements", "eps"), 1.0, "1.0 is greater than or equal to the maximum of 1.0"),
    (("fdd", "threshold"), 0, "0 is less than or equal to the minimum of 0.0"),
    (("sim", "duration_s"), "long", "'long' is not of type 'number'"),
    (("tuning", "popsiz"), 8, "Additional properties are not allowed ('popsiz' was unexpected)"),
]


def _set(data: dict, where: tuple[str, ...], value) -> dict:
    data = copy.deepcopy(data)
    node = data
    for key in where[:-1]:
        node = node.setdefault(key, {})
    node[where[-1]] = value
    return data


@pytest.mark.parametrize(("where", "value", "message"), BAD, ids=lambda x: str(x)[:30])
@pytest.mark.parametrize("which", ["full", "overlay"])
def test_bad_values_fail_schema_and_loader(
    validator, tmp_path: Path, which: str, where, value, message: str
) -> None:
    data = _set(_turn() if which == "full" else _ci(), where, value)
    errors = _errors(validator, data)
    assert any(message in e for e in errors), errors
    if which == "overlay":
        data["base"] = str(ROOT / "scenarios" / "turn.yaml")
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=re.escape(".".join(where))):
        load_scenario(path)


def test_overlay_checks_list_items_in_full(validator) -> None:
    """Lists replace the base's, so an overlay's maneuver must be complete."""
    data = _ci()
    del data["maneuvers"][1]["bank_deg"]
    assert any("'bank_deg' is a required property" in e for e in _errors(validator, data))


def test_a_file_without_base_must_be_complete(validator) -> None:
    data = _ci()
    del data["base"]
    errors = _errors(validator, data)
    assert any("'seed' is a required property" in e for e in errors), errors
    # and a complete file passes also with nothing left to a base
    assert _errors(validator, _turn()) == []


def test_aircraft_limits_hook(validator) -> None:
    """apply_axis_limits replaces the envelope bounds (the hook for aircraft/<name>/ data)."""
    limits = {**PHYSICAL_BOUNDS, "cas_kt": (150.0, 380.0)}
    wider = jsonschema.Draft202012Validator(export_json_schema(limits=limits))
    data = _set(_turn(), ("envelope", "cas_kt"), [260, 370])
    assert _errors(wider, data) == [] and _errors(validator, data)
    narrow = apply_axis_limits(export_json_schema(), {"altitude_ft": (0.0, 10000.0)})
    errors = _errors(jsonschema.Draft202012Validator(narrow), _turn())
    assert any("20500 is greater than the maximum of 10000.0" in e for e in errors), errors


def test_schema_file_mode_follows_the_umask(tmp_path: Path) -> None:
    out = tmp_path / "scenario.schema.json"
    old = os.umask(0o022)
    try:
        assert main(["scenario", "schema", "--out", str(out)]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o644
    assert json.loads(out.read_text()) == export_json_schema()
