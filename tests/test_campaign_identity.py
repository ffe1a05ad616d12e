"""What a results store is keyed by: the simulated part of the scenario and the plant."""

from pathlib import Path

import yaml

from fddflight.execution import expand
from fddflight.plant import model_fingerprint
from fddflight.scenario import load_scenario

TURN = Path(__file__).resolve().parents[1] / "scenarios" / "turn.yaml"


def _variant(tmp_path, name, **overrides):
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"base": str(TURN), **overrides}))
    return load_scenario(path)


def test_post_simulation_sections_keep_the_store_and_simulated_ones_change_it(tmp_path):
    base = expand.campaign_identity(load_scenario(TURN))[2]
    retuned = _variant(
        tmp_path,
        "retuned",
        tuning={"popsize": 7},
        worstcase={"maxiter": 3},
        stages=["simulate"],
        description="x",
    )
    assert expand.campaign_identity(retuned)[2] == base
    longer = _variant(tmp_path, "longer", sim={"duration_s": 61.0})
    other_seed = _variant(tmp_path, "seed", seed=1)
    assert expand.campaign_identity(longer)[2] != base
    assert expand.campaign_identity(other_seed)[2] != base


def test_a_changed_plant_changes_the_store_key(monkeypatch):
    scenario = load_scenario(TURN)
    base = expand.campaign_identity(scenario)[2]
    monkeypatch.setattr("fddflight.plant.model_fingerprint", lambda aircraft: "another plant")
    assert expand.campaign_identity(scenario)[2] != base
    assert len(model_fingerprint("fdd737")) == 64
