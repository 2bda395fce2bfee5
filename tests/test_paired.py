"""Statistics you would publish (issue 26): primary comparisons named in the campaign file,
Holm's correction over them alone, pairs by terrain realisation and start seed, and slices
too small to reach p < 0.05 labelled descriptive."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rover_sim.errors import UserError
from rover_sim.records.campaign_report import _paired_table, write_campaign_report
from rover_sim.records.paired import (
    PrimaryComparison,
    holm_adjusted,
    sign_flip_p,
    smallest_sign_flip_p,
)
from rover_sim.runs.campaign import load_campaign, run_campaign, select
from rover_sim.runs.campaign.runner import write_manifest

# -- the tests themselves ------------------------------------------------------------------


def test_holm_on_a_hand_computed_example():
    # Sorted: 0.005 x 4 = 0.02; 0.01 x 3 = 0.03; 0.03 x 2 = 0.06; 0.04 x 1 = 0.04, raised
    # to 0.06 (step-down: an adjusted p never falls below an earlier one).
    assert holm_adjusted([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm_adjusted([0.5, 0.6]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert holm_adjusted([0.02, float("nan")]) == pytest.approx(
        [0.04, 1.0]
    )  # untested: p = 1, kept in the family
    assert holm_adjusted([]) == []


def test_the_smallest_attainable_p_of_the_sign_flip_test():
    assert smallest_sign_flip_p([0.1, 0.2, 0.3]) == 0.25 == sign_flip_p([0.1, 0.2, 0.3])
    assert smallest_sign_flip_p([1.0] * 5) == 0.0625 == sign_flip_p([1.0] * 5)
    assert smallest_sign_flip_p([1.0] * 6) == 0.03125 == sign_flip_p([1.0] * 6)
    # A tie (a zero difference) flips to itself: 6 pairs with one tie test like 5.
    assert smallest_sign_flip_p([1.0, 2.0, 3.0, 4.0, 5.0, 0.0]) == 0.0625 == sign_flip_p([1, 2, 3, 4, 5, 0.0])
    assert smallest_sign_flip_p([0.0, 0.0]) == 1.0
    assert smallest_sign_flip_p([1.0] * 25) == 0.0


def test_a_primary_comparison_is_kept_only_on_its_side_within_its_ratio_and_below_alpha():
    less = PrimaryComparison("a", "b", "final_rms", direction="less", target_ratio=0.85)
    assert less.verdict(0.8, 1.0, 0.01) == "kept"
    assert less.verdict(0.9, 1.0, 0.01) == "missed"  # better, but not by the target
    assert less.verdict(0.8, 1.0, 0.06) == "missed"  # not significant after Holm
    assert less.verdict(1.2, 1.0, 0.01) == "missed"  # the wrong side
    assert PrimaryComparison("a", "b", "final_rms", direction="greater").verdict(2.0, 1.0, 0.01) == "kept"
    assert PrimaryComparison("a", "b", "final_rms").verdict(0.1, 1.0, 0.001) == "no target"
    assert PrimaryComparison.from_dict(less.as_dict()) == less


# -- paired.md -----------------------------------------------------------------------------


def _trial(strategy: str, realisation: str, seed: int, final: float, over_budget: float) -> dict:
    return {
        "_trial": f"{realisation}-{strategy}-{seed}", "strategy": strategy, "strategy_options": {},
        "model": "gp", "terrain": "lunar-3km", "seed": seed, "rms": [None, 1.0, final],
        "rms_over_budget": {"mean_rms": over_budget},
    }  # fmt: skip


def _crater_trials() -> list[dict]:
    # Two realisations x three starts. Per realisation and start, snake's final RMS is 0.1
    # above active's; the realisations differ by 0.4, so pairing by seed alone would mix them.
    trials = []
    for realisation, offset in (("crater-1", 0.0), ("crater-2", 0.4)):
        for seed in (0, 1, 2):
            spread = [0.05, -0.02, 0.03][seed]  # mixed signs on the second metric
            trials.append(_trial("active", realisation, seed, 0.2 + offset, 0.5))
            trials.append(
                _trial("snake", realisation, seed, 0.3 + offset, 0.5 + spread * (1 if offset else -1))
            )
    return trials


def _table(trials: list[dict], primaries: list[PrimaryComparison]) -> str:
    environment = {d["_trial"]: d["_trial"].split("-active")[0].split("-snake")[0] for d in trials}
    labels = {"active": "active-local", "snake": "snake"}
    return _paired_table(
        trials, lambda d: environment[d["_trial"]], ["craters"], group=lambda d: "craters",
        primaries=primaries, label=lambda d: labels[d["strategy"]],
    )  # fmt: skip


def test_paired_md_holm_corrects_the_primary_comparisons_and_marks_the_rest_exploratory():
    primaries = [
        PrimaryComparison("active-local", "snake", "final_rms", direction="less", target_ratio=0.85),
        PrimaryComparison("active-local", "snake", "mean_rms_over_budget"),
    ]
    text = _table(_crater_trials(), primaries)
    rows = {
        line.split(" | ")[0].strip("| "): line.split(" | ") for line in text.splitlines() if " vs " in line
    }
    first = rows["active-local vs snake: final_rms"]
    # Six pairs (two realisations x three starts), all -0.1: raw p = 2/64; Holm over the
    # family of two: min(1, 2 x 0.03125) = 0.0625, so the target is missed.
    assert first[3] == "6 (2)"
    assert first[7] == "-0.1" and first[8] == "0.0312" and first[9] == "0.0625"
    assert first[11].strip(" |") == "missed"
    second = rows["active-local vs snake: mean_rms_over_budget"]
    assert float(second[9]) == pytest.approx(holm_adjusted([2 / 64, float(second[8])])[1])
    assert "## Exploratory comparisons (no correction)" in text
    assert "The inference covers starts and terrains: craters holds 2 realisations" in text
    assert "Holm 1979" in text


def test_a_slice_too_small_to_reach_significance_is_descriptive():
    trials = [d for d in _crater_trials() if d["_trial"].startswith("crater-1")]  # 3 pairs
    text = _table(trials, [PrimaryComparison("active-local", "snake", "final_rms", direction="less")])
    assert "descriptive (3 pairs: smallest attainable p = 0.25)" in text
    primary = next(line for line in text.splitlines() if line.startswith("| active-local vs snake"))
    assert primary.rstrip(" |").endswith("descriptive")
    assert "0.25 |" not in primary.replace("= 0.25)", "")  # no p shown as if it could be significant
    assert "covers starts (seeds), not terrains" in text


# -- the campaign file ---------------------------------------------------------------------

CAMPAIGN = """
mode = "grid"
samples = 14
seed_samples = 4
budget_distance_m = 30
models = ["gp"]
seeds = [0, 1]
terrains = [
    { name = "lunar-3km", group = "craters", options = { seed = 1, world_scale = 0.01 } },
    { name = "lunar-3km", group = "craters", options = { seed = 2, world_scale = 0.01 } },
]

[[strategies]]
name = "snake"

[[strategies]]
name = "active"
horizon = "local"
"""

PRIMARY = """
[[primary]]
a = "active-local"
b = "snake"
metric = "final_rms"
direction = "less"
target_ratio = 0.85
terrains = ["craters"]
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


def test_realisations_are_labelled_apart_and_grouped(tmp_path):
    trials = load_campaign(_write(tmp_path, CAMPAIGN + PRIMARY))
    environments = sorted({t.environment for t in trials})
    assert environments == ["lunar-3km-terrain-seed1", "lunar-3km-terrain-seed2"]
    assert {t.group for t in trials} == {"craters"}
    assert {t.config.terrain_options["seed"] for t in trials} == {1, 2}
    assert len({t.id for t in trials}) == len(trials) == 8
    assert all(t.primary == trials[0].primary for t in trials) and trials[0].primary[0].target_ratio == 0.85
    assert len(select(trials, ["terrains=craters"])) == 8  # --only takes a group too
    assert len(select(trials, ["terrains=lunar-3km-terrain-seed2"])) == 4
    write_manifest(select(trials, ["seeds=0"]), tmp_path)
    manifest = json.loads((tmp_path / "campaign.json").read_text())
    assert manifest["primary"] == [trials[0].primary[0].as_dict()]
    assert {e["group"] for e in manifest["trials"]} == {"craters"}


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        ('a = "cost_aware"\nb = "snake"\nmetric = "final_rms"', "'cost_aware' is not a strategy label of this "
         "campaign; valid: active-local, snake"),
        ('a = "snake"\nb = "active-local"\nmetric = "rmse"', "unknown metric 'rmse'; valid: final_rms, "
         "mean_rms_over_budget, battery_kj, failed_legs"),
        ('a = "snake"\nb = "active-local"\nmetric = "final_rms"\nterrains = ["townsend"]',
         "'townsend' is not a terrain group of this campaign; valid: craters"),
        ('a = "snake"\nb = "active-local"\nmetric = "final_rms"\nmodels = ["bnn"]',
         "'bnn' is not a model of this campaign; valid: gp"),
        ('a = "snake"\nb = "active-local"\nmetric = "final_rms"\ndirection = "down"', "direction must be"),
        ('a = "snake"\nb = "active-local"\nmetric = "final_rms"\ntarget_ratio = 0.8', "needs a direction"),
        ('a = "snake"\nb = "snake"\nmetric = "final_rms"', "with itself"),
        ('a = "snake"\nb = "active-local"\nmetric = "final_rms"\nside = 1', "unknown key 'side'"),
    ],
)  # fmt: skip
def test_a_bad_primary_comparison_is_a_clear_error(tmp_path, entry, message):
    with pytest.raises(UserError, match="primary comparison 1: ") as error:
        load_campaign(_write(tmp_path, CAMPAIGN + "\n[[primary]]\n" + entry + "\n"))
    assert message in str(error.value)


@pytest.mark.slow  # a minute on 2 cores: eight runs on two crater realisations
def test_a_campaign_report_pairs_ragged_runs_by_realisation_and_seed(tmp_path):
    # Grid runs that a distance budget stops at different sample counts, on two craters.
    second = '\n[[primary]]\na = "active-local"\nb = "snake"\nmetric = "mean_rms_over_budget"\n'
    trials = load_campaign(_write(tmp_path, CAMPAIGN + PRIMARY + second))
    out = tmp_path / "out"
    outcome = run_campaign(trials, out, workers=1, progress=False)
    assert len(outcome["finished"]) == 8, outcome
    documents = [json.loads(p.read_text()) for p in (out / "trials").glob("*/metrics.json")]
    assert len({len(d["rms"]) for d in documents}) > 1  # ragged: the runs stopped at different counts
    assert all(d["rms_over_budget"]["spent"] == "distance_m" for d in documents)
    written = write_campaign_report(out, figures=True)
    paired_md = written["paired_md"].read_text()
    # A run that never fitted has no final RMS, but its error over the budget is known (the
    # prior error held), so every pair counts there: 2 realisations x 2 starts.
    primary = next(line for line in paired_md.splitlines() if "snake: mean_rms_over_budget" in line)
    assert "| craters | GP | 4 (2) |" in primary
    assert "descriptive (4 pairs" in primary  # 4 pairs cannot reach p < 0.05
    assert "Their 2 tests (each comparison" in paired_md
    summary = written["summary_md"].read_text()
    assert "mean RMS over the budget (field units)" in summary and "RMS rough > 15°" in summary
    header = written["summary_csv"].read_text().splitlines()[0]
    assert "mean_rms_over_budget_mean" in header and "rms_energy_area" not in header
    assert "nan" not in written["summary_csv"].read_text().lower()
    assert all(path.stat().st_size > 0 for path in written["figures"])
