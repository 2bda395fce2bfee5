"""A campaign's ``[[conditions]]``: every terrain repeated under each condition's run and
terrain options, compared within it."""

from __future__ import annotations

import pytest

from rover_sim.errors import UserError
from rover_sim.runs.campaign.spec import load_campaign, select

BASE = """
name = "conditions"
mode = "grid"
samples = 12
terrains = [{ name = "lunar-3km", group = "craters", options = { seed = 1, world_scale = 0.01 } }, "parabola"]
models = ["gp"]
seeds = [0, 1]

[[strategies]]
name = "snake"

[[strategies]]
name = "active"
horizon = "local"
"""

CONDITIONS = """
[[conditions]]
label = "exact"

[[conditions]]
label = "noisy-rocky"
options = { noise_variance = 0.01, budget_distance_m = 40.0 }
terrain_options = { rock_abundance = 0.1, hazard_seed = 3 }
"""


def _load(tmp_path, text):  # type: ignore[no-untyped-def]
    path = tmp_path / "campaign.toml"
    path.write_text(text)
    return load_campaign(path)


def test_each_condition_repeats_every_terrain_under_its_own_options(tmp_path):
    plain = _load(tmp_path, BASE)
    trials = _load(tmp_path, BASE + CONDITIONS)
    assert len(trials) == 2 * len(plain) == 16
    environments = {trial.environment for trial in trials}
    assert environments == {"lunar-3km-terrain-seed1@exact", "parabola@exact", "lunar-3km-terrain-seed1@noisy-rocky",
                            "parabola@noisy-rocky"}  # fmt: skip
    assert {trial.group for trial in trials} == {"craters@exact", "parabola@exact", "craters@noisy-rocky",
                                                 "parabola@noisy-rocky"}  # fmt: skip
    rocky = [trial for trial in trials if trial.environment.endswith("@noisy-rocky")]
    exact = [trial for trial in trials if trial.environment.endswith("@exact")]
    assert all(t.config.noise_variance == 0.01 and t.config.budget_distance_m == 40.0 for t in rocky)
    assert all(t.config.terrain_options["rock_abundance"] == 0.1 for t in rocky)
    crater = next(t for t in rocky if t.config.terrain == "lunar-3km")
    assert crater.config.terrain_options == {
        "seed": 1,
        "world_scale": 0.01,
        "rock_abundance": 0.1,
        "hazard_seed": 3,
    }
    assert all(
        t.config.noise_variance == 0.0 and "rock_abundance" not in t.config.terrain_options for t in exact
    )
    assert len({trial.id for trial in trials}) == len(trials)
    assert len(select(trials, ["terrains=craters@noisy-rocky"])) == 4


def test_a_primary_comparison_names_a_condition_group(tmp_path):
    primary = """
[[primary]]
a = "active-local"
b = "snake"
metric = "final_rms"
terrains = ["craters@noisy-rocky"]
"""
    trials = _load(tmp_path, BASE + CONDITIONS + primary)
    assert trials[0].primary[0].terrains == ("craters@noisy-rocky",)
    with pytest.raises(UserError, match="craters"):
        _load(tmp_path, BASE + CONDITIONS + primary.replace("craters@noisy-rocky", "craters"))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[[conditions]]\nlabel = "a"\ncolour = 1\n', "unknown condition key 'colour'"),
        ("[[conditions]]\noptions = { noise_variance = 0.1 }\n", "needs a label"),
        ('[[conditions]]\nlabel = "a b"\n', "needs a label"),
        ('[[conditions]]\nlabel = "a"\n[[conditions]]\nlabel = "a"\n', "both labelled 'a'"),
        ('[[conditions]]\nlabel = "a"\noptions = { terrain = "x" }\n', "'terrain' is not a run option"),
        ('[[conditions]]\nlabel = "a"\noptions = { noise_variance = -1 }\n', "noise_variance"),
        ('[[conditions]]\nlabel = "a"\nterrain_options = { rock_abundance = 2 }\n', "rock_abundance"),
        ('[[conditions]]\nlabel = "a"\noptions = 3\n', "'options' must be a table"),
    ],
)
def test_a_bad_condition_is_refused_with_what_is_accepted(tmp_path, text, message):
    with pytest.raises(UserError, match=message.replace("(", r"\(")):
        _load(tmp_path, BASE + text)
