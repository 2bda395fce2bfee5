"""Campaigns: trials from TOML, worker processes, nothing lost and nothing redone."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rover_sim.campaign import load_campaign, run_campaign
from rover_sim.errors import UserError

CAMPAIGN = """
mode = "grid"
samples = 12
render = false
terrains = ["parabola"]
models = ["gp"]
seeds = [0, 1]

[[strategies]]
name = "snake"

[[strategies]]
name = "{plugin}"
label = "broken"
"""

BROKEN = """
class Broken:
    def reset(self, grid, start, rng):
        pass

    def propose(self, observation):
        raise RuntimeError("this strategy always fails")
"""


@pytest.fixture()
def campaign(tmp_path: Path) -> Path:
    (tmp_path / "broken.py").write_text(BROKEN)
    path = tmp_path / "campaign.toml"
    path.write_text(CAMPAIGN.format(plugin=f"{tmp_path / 'broken.py'}:Broken"))
    return path


def test_a_failing_trial_is_recorded_the_rest_finish_and_a_rerun_redoes_nothing(tmp_path, campaign):
    trials = load_campaign(campaign)
    assert [t.id for t in trials] == [
        "parabola-gp-snake-seed0", "parabola-gp-snake-seed1", "parabola-gp-broken-seed0", "parabola-gp-broken-seed1",
    ]  # fmt: skip
    out = tmp_path / "out"
    # A trial killed mid-way leaves a partial folder; it must be redone, not trusted.
    (out / "trials" / "parabola-gp-snake-seed1.partial").mkdir(parents=True)
    first = run_campaign(trials, out, workers=2, progress=False)
    assert sorted(first["finished"]) == ["parabola-gp-snake-seed0", "parabola-gp-snake-seed1"]
    assert sorted(first["failed"]) == ["parabola-gp-broken-seed0", "parabola-gp-broken-seed1"]
    failure = json.loads((out / "trials" / "parabola-gp-broken-seed0.failed.json").read_text())
    assert "this strategy always fails" in failure["error"]
    assert not list((out / "trials").glob("*.partial"))
    finished = out / "trials" / "parabola-gp-snake-seed0" / "metrics.json"
    stamp = finished.stat().st_mtime_ns
    again = run_campaign(trials, out, workers=2, progress=False)
    assert sorted(again["skipped"]) == sorted(first["finished"]) and not again["finished"]
    assert sorted(again["earlier_failed"]) == sorted(first["failed"])
    assert finished.stat().st_mtime_ns == stamp, "a finished trial was run again"


def test_campaign_results_equal_single_runs(tmp_path, campaign):
    from rover_sim.run import execute

    trial = load_campaign(campaign)[0]
    run_campaign([trial], tmp_path / "out", workers=1, progress=False)
    in_worker = json.loads((tmp_path / "out" / "trials" / trial.id / "metrics.json").read_text())
    in_process = execute(trial.config, None)
    for key in ("samples", "rms", "grid_distance_m", "convergence", "min_location_error_m"):
        assert in_worker[key] == in_process[key], key


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (
            "terrains = ['parabola']\nmodels = ['gp']\nseeds = [0]\ncolour = 'red'\n[[strategies]]\nname='snake'",
            "colour",
        ),
        ("terrains = []\nmodels = ['gp']\nseeds = [0]\n[[strategies]]\nname='snake'", "terrains"),
        ("terrains = ['parabola']\nmodels = ['gp']\nseeds = [-1]\n[[strategies]]\nname='snake'", "seeds"),
        (
            "terrains = ['parabola']\nmodels = ['gp']\nseeds = [0]\nmode = 'fly'\n[[strategies]]\nname='snake'",
            "fly",
        ),
        ("terrains = ['parabola'\n", "not valid TOML"),
        (
            "terrains = ['parabola']\nmodels = ['gp']\nseeds = [0]\nsamples = 'many'\n[[strategies]]\nname='snake'",
            "samples",
        ),
    ],
)
def test_bad_campaign_files_are_clear_errors(tmp_path, text, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(UserError, match=fragment):
        load_campaign(path)


def test_a_missing_campaign_file_is_a_clear_error(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        load_campaign(tmp_path / "nothing.toml")


def test_the_shipped_smoke_campaign_loads():
    trials = load_campaign(Path(__file__).resolve().parents[1] / "scripts" / "campaigns" / "smoke.toml")
    assert len(trials) == 16 and all(t.config.mode == "grid" for t in trials)
