"""Trim over the default envelope and the bumpless elevator hand-over."""

import itertools
import math
import xml.etree.ElementTree as ET

import pytest

from fddflight.plant.aircraft import KG_PER_T, LBS_PER_KG, build_aircraft, create_fdm, load_patch
from fddflight.plant.trim import TrimError, trim
from fddflight.scenario import EnvelopePoint

CORNERS = [
    EnvelopePoint(altitude_ft=a, cas_kt=v, mass_t=m, cg_mac=c)
    for a, v, m, c in itertools.product((15000, 20500), (260, 290), (42, 82), (20, 30))
]
CENTRE = EnvelopePoint(altitude_ft=17750, cas_kt=275, mass_t=62, cg_mac=25)


def _point_id(p):
    return f"{p.altitude_ft:g}-{p.cas_kt:g}-{p.mass_t:g}-{p.cg_mac:g}"


def _scenario_points(path: str) -> list[tuple[str, EnvelopePoint]]:
    from pathlib import Path

    from fddflight.scenario import load_scenario

    scenario = load_scenario(Path(__file__).resolve().parents[1] / path)
    corners = scenario.points()
    assert len(corners) == 16  # the scenario flies its 16 corners
    return [(scenario.aircraft, p) for p in (*corners, scenario.reference)]


POINTS = _scenario_points("scenarios/turn.yaml") + _scenario_points("scenarios/turn_a320.yaml")


@pytest.mark.parametrize(
    ("aircraft", "point"), POINTS, ids=[f"{a}-{_point_id(p)}" for a, p in POINTS]
)
def test_trim_converges_with_small_residuals(aircraft, point):
    """Both aircraft trim at all 16 corners of their scenario's envelope (and the
    reference), clean, with small residuals."""
    fdm = create_fdm(aircraft)
    result = trim(fdm, point)
    assert fdm["gear/gear-pos-norm"] == 0.0
    # The point is reached exactly: mass, CG, altitude and speed.
    assert result.weight_lbs == pytest.approx(point.mass_t * KG_PER_T * LBS_PER_KG, rel=1e-9)
    assert result.cg_mac == pytest.approx(point.cg_mac, abs=1e-6)
    assert result.altitude_ft == pytest.approx(point.altitude_ft, abs=1e-3)
    assert result.cas_kt == pytest.approx(point.cas_kt, abs=1e-3)
    # Trim residuals: accelerations of the trimmed state.
    assert abs(fdm["accelerations/udot-ft_sec2"]) < 1e-2
    assert abs(fdm["accelerations/wdot-ft_sec2"]) < 1e-2
    assert abs(fdm["accelerations/qdot-rad_sec2"]) < 1e-6
    lo, hi = load_patch(aircraft).elevator_limits_deg
    assert lo < math.degrees(result.elevator_rad) < hi


def test_payload_raises_pitch_inertia():
    light, heavy = create_fdm("fdd737"), create_fdm("fdd737")
    trim(light, CORNERS[0])  # 42 t
    trim(heavy, CORNERS[2])  # 82 t
    assert heavy["inertia/iyy-slugs_ft2"] > 1.5 * light["inertia/iyy-slugs_ft2"]


def test_unreachable_point_is_a_trim_error_naming_the_point():
    fdm = create_fdm("fdd737")
    point = EnvelopePoint.model_construct(
        altitude_ft=17750.0, cas_kt=275.0, mass_t=30.0, cg_mac=25.0
    )
    with pytest.raises(TrimError, match="mass_t=30"):
        trim(fdm, point)
    nan_point = EnvelopePoint.model_construct(
        altitude_ft=float("nan"), cas_kt=275.0, mass_t=62.0, cg_mac=25.0
    )
    with pytest.raises(TrimError, match="non-finite"):
        trim(create_fdm("fdd737"), nan_point)


def test_patched_model_has_no_sockets_and_a_fresh_cache(tmp_path):
    root = build_aircraft("fdd737", cache_dir=tmp_path)
    model = ET.parse(root / "aircraft" / "fdd737" / "fdd737.xml").getroot()
    assert model.findall("input") == [] and model.findall("output") == []
    assert "port=" not in ET.tostring(model, encoding="unicode")
    assert any(s.get("name") == "Elevator Source" for s in model.iter("switch"))
    assert build_aircraft("fdd737", cache_dir=tmp_path) == root  # cached, not rebuilt


def _fly_held(external: bool, seconds: float = 10.0):
    patch = load_patch("fdd737")
    fdm = create_fdm("fdd737")
    tr = trim(fdm, CENTRE)
    if external:
        fdm[patch.external_input] = fdm["fcs/elevator-pos-rad"]
        fdm[patch.select] = 1.0
    for _ in range(int(round(seconds * 120))):
        fdm.run()
    return fdm["position/h-sl-ft"], fdm["attitude/theta-rad"], tr


def test_handover_to_the_external_elevator_path_is_bumpless():
    h_fcs, pitch_fcs, _ = _fly_held(external=False)
    h_ext, pitch_ext, _ = _fly_held(external=True)
    assert abs(h_ext - h_fcs) < 0.01
    assert abs(pitch_ext - pitch_fcs) < 1e-6
