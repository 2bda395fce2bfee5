"""The error on a common footing (issue 26): over the whole budget with the prior error
before the first fit and the final error held to the budget's end, at fixed shares of the
budget, and on rough and smooth ground apart."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rover_sim.episode.metrics import (
    ROUGH_SLOPE_DEG,
    area_under,
    common_error_metrics,
    prior_errors,
    rms_by_roughness,
    rms_over_budget,
    spent_against_budget,
)
from rover_sim.runs.options import RunConfig
from rover_sim.runs.run import execute, load_terrain

RAMP = {"terrain": "ramp", "terrain_options": {"slope_deg": 5.0, "grid_size": 5}, "render": False}


# -- over the budget -----------------------------------------------------------------------


def test_the_error_over_the_budget_is_a_step_function_from_zero_to_the_budget():
    # By hand: the prior 1.0 until the first fit at 20, then 0.5 until 40, then the final
    # 0.3 held from the run's end at 40 to the budget's at 100.
    out = rms_over_budget([10.0, 20.0, 40.0], [None, 0.5, 0.3], budget=100.0, prior=1.0)
    assert out["mean_rms"] == pytest.approx((1.0 * 20 + 0.5 * 20 + 0.3 * 60) / 100)
    assert out["rms_at_25_percent"] == 0.5  # the error in force at 25
    assert out["rms_at_50_percent"] == out["rms_at_75_percent"] == out["rms_at_100_percent"] == 0.3


def test_a_run_that_stops_early_is_charged_its_final_error_to_the_budgets_end():
    # Two runs with the same errors at the same spend; one stops at 40, the other goes on to
    # 100 with its error unchanged. Over [0, budget] they score the same; the old area from
    # the first fit to the run's end gave the one that stopped 8 against 26.
    stopped = rms_over_budget([20.0, 40.0], [0.5, 0.3], budget=100.0, prior=1.0)
    went_on = rms_over_budget([20.0, 40.0, 70.0, 100.0], [0.5, 0.3, 0.3, 0.3], budget=100.0, prior=1.0)
    assert stopped["mean_rms"] == pytest.approx(went_on["mean_rms"]) == pytest.approx(0.48)
    assert area_under([20.0, 40.0], [0.5, 0.3]) == pytest.approx(8.0)
    assert area_under([20.0, 40.0, 70.0, 100.0], [0.5, 0.3, 0.3, 0.3]) == pytest.approx(26.0)
    # Stopping early at a worse error is charged that error to the end.
    worse = rms_over_budget([20.0, 40.0], [0.5, 0.45], budget=100.0, prior=1.0)
    assert worse["mean_rms"] > went_on["mean_rms"]


def test_the_prior_error_counts_until_the_first_fit_and_spend_past_the_budget_does_not():
    never_fitted = rms_over_budget([30.0, 60.0], [None, None], budget=100.0, prior=0.8)
    assert never_fitted["mean_rms"] == pytest.approx(0.8)
    assert set(never_fitted.values()) == {0.8}
    overshoot = rms_over_budget([50.0, 150.0], [0.4, 0.2], budget=100.0, prior=1.0)
    assert overshoot["mean_rms"] == pytest.approx((1.0 * 50 + 0.4 * 50) / 100)
    assert overshoot["rms_at_100_percent"] == 0.4  # the error in force when the budget ran out
    # A sample without a new fit keeps the error in force.
    kept = rms_over_budget([20.0, 40.0, 60.0], [0.5, None, 0.1], budget=80.0, prior=1.0)
    assert kept["mean_rms"] == pytest.approx((20 * 1.0 + 40 * 0.5 + 20 * 0.1) / 80)
    with pytest.raises(ValueError, match="finite number > 0"):
        rms_over_budget([1.0], [0.1], budget=math.nan, prior=1.0)


def test_the_prior_error_is_a_constant_at_the_mean_of_the_values_measured_so_far():
    # By hand, the field 0 and 2 on two cells: a constant c is off by sqrt(((0-c)^2 + (2-c)^2) / 2).
    truth = np.array([0.0, 2.0, np.nan])  # the unknown cell is left out
    before, after = prior_errors([4.0, 0.0, 2.0], truth)
    assert before == pytest.approx(math.sqrt(10))  # the first sample's value, 4
    assert after == pytest.approx([math.sqrt(10), math.sqrt(2), math.sqrt(2)])  # means 4, 2, 2
    before, after = prior_errors([None, 1.0], truth)  # before any value: the first one known
    assert before == after[0] == after[1] == pytest.approx(1.0)
    assert "measured no value" in prior_errors([None], truth)
    assert "no known value" in prior_errors([1.0], np.array([np.nan]))
    # Until the first fit the prior after each sample counts: 1.0 to 10, 0.9 to 20, 0.7 to 40,
    # then the fit's 0.3 held to the budget at 50.
    out = rms_over_budget([10.0, 20.0, 40.0], [None, None, 0.3], budget=50.0, prior=[0.9, 0.7, 0.5],
                          prior_before=1.0)  # fmt: skip
    assert out["mean_rms"] == pytest.approx((10 * 1.0 + 10 * 0.9 + 20 * 0.7 + 10 * 0.3) / 50)
    assert out["rms_at_25_percent"] == 0.9 and out["rms_at_75_percent"] == 0.7


def test_the_budget_that_applies_is_energy_then_time_then_distance_then_samples():
    books = {"total_j": [10.0, 20.0], "total_s": [1.0, 2.0], "driven_m": [3.0, 6.0], "samples": 2}
    both = {"energy_j": 100.0, "time_s": 10.0, "distance_m": None}
    assert spent_against_budget(budget=both, sample_budget=5, **books) == ("energy_j", 100.0, [10.0, 20.0])
    time_only = {"energy_j": None, "time_s": 10.0, "distance_m": None}
    assert spent_against_budget(budget=time_only, sample_budget=5, **books)[0] == "time_s"
    distance = {"energy_j": None, "time_s": None, "distance_m": 9.0}
    grid = {**books, "total_j": None, "total_s": None}  # grid mode: no battery books
    assert spent_against_budget(budget=distance, sample_budget=5, **grid) == ("distance_m", 9.0, [3.0, 6.0])
    none = dict.fromkeys(("energy_j", "time_s", "distance_m"))
    assert spent_against_budget(budget=none, sample_budget=5, **grid) == ("samples", 5.0, [1.0, 2.0])
    reason = spent_against_budget(budget=both, sample_budget=5, **grid)
    assert isinstance(reason, str) and "no battery books" in reason


def test_what_cannot_be_computed_is_null_with_its_reason_never_nan():
    common = {"values": [0.0, 1.0], "total_j": None, "total_s": None, "driven_m": [1.0, 2.0]}
    record, reasons = common_error_metrics(
        rms=[None, 0.2], truth=np.array([0.0, 1.0]), budget={"energy_j": 50.0}, sample_budget=2, **common
    )
    assert record["mean_rms"] is None and record["rms_at_50_percent"] is None
    assert "battery books" in reasons["rms_over_budget.mean_rms"]
    record, reasons = common_error_metrics(
        rms=[None, 0.2], truth=np.array([np.nan, np.nan]), budget={}, sample_budget=4, **common
    )
    assert record["prior_rms"] is None and "no known value" in reasons["rms_over_budget.prior_rms"]
    assert record["mean_rms"] is None and "no prior error" in reasons["rms_over_budget.mean_rms"]
    json.dumps(record, allow_nan=False)
    record, reasons = common_error_metrics(
        rms=[None, 0.2], truth=np.array([0.0, 1.0]), budget={}, sample_budget=4, **common
    )
    # Over samples: the constant 0 (the first value, then the mean of the first) is off by
    # sqrt(1/2) until the fit after sample 2, whose 0.2 is held to the 4th.
    assert record["spent"] == "samples" and record["budget"] == 4.0 and not reasons
    assert record["prior_rms"] == pytest.approx(math.sqrt(0.5))
    assert record["mean_rms"] == pytest.approx((2 * math.sqrt(0.5) + 2 * 0.2) / 4)
    assert record["rms_at_25_percent"] == pytest.approx(math.sqrt(0.5)) and record["rms_at_50_percent"] == 0.2


# -- rough and smooth ----------------------------------------------------------------------


def test_the_error_is_split_by_the_true_grounds_roughness():
    truth = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    prediction = np.array([1.0, 1.0, 0.5, 0.5, 9.0])
    slopes = np.array([30.0, 20.0, 5.0, ROUGH_SLOPE_DEG, np.nan])  # the last: no data, in neither
    record, reasons = rms_by_roughness(prediction, truth, slopes)
    assert record == {"threshold_deg": 15.0, "rough_cells": 2, "smooth_cells": 2, "rough_rms": 1.0,
                      "smooth_rms": 0.5}  # fmt: skip
    assert reasons == {}
    record, reasons = rms_by_roughness(prediction, truth, np.full(5, 2.0))
    assert record["rough_rms"] is None and record["rough_cells"] == 0
    assert "steeper than 15 deg" in reasons["rough_rms"] and "smooth_rms" not in reasons
    record, reasons = rms_by_roughness(None, truth, slopes)
    assert record["rough_rms"] is record["smooth_rms"] is None
    assert set(reasons) == {"rough_rms", "smooth_rms"}


def test_a_run_writes_its_error_over_the_budget_and_by_roughness():
    config = RunConfig(**{**RAMP, "samples": 14, "seed_samples": 4, "budget_energy_j": 3000.0, "seed": 1})
    document = execute(config, None)
    over = document["rms_over_budget"]
    assert over["spent"] == "energy_j" and over["budget"] == 3000.0
    # Recomputed from the file's own series: the step function over [0, budget], the prior
    # (a constant at the running mean of the measured values) until the first fit.
    truth = load_terrain(config).truth
    spent, rms = document["energy_terms_j"]["total_j"], document["rms"]
    values = [s["value"] for s in document["samples"]]
    first = next(i for i, e in enumerate(rms) if e is not None)
    priors = [float(np.sqrt(np.mean((truth - np.mean(values[: i + 1])) ** 2))) for i in range(first)]
    points = [0.0, *spent[:first], *(x for x, e in zip(spent, rms, strict=True) if e is not None)]
    errors = [float(np.sqrt(np.mean((truth - values[0]) ** 2))), *priors, *(e for e in rms if e is not None)]
    ends = [*points[1:], 3000.0]
    area = sum(e * (min(b, 3000.0) - min(a, 3000.0)) for a, b, e in zip(points, ends, errors, strict=True))
    assert over["mean_rms"] == pytest.approx(area / 3000.0)
    assert over["prior_rms"] == pytest.approx(priors[-1])
    final = [e for e in rms if e is not None][-1]
    if spent[-1] <= 3000.0:
        assert over["rms_at_100_percent"] == final
    rough = document["rms_by_roughness"]
    assert rough["rough_cells"] + rough["smooth_cells"] == 25  # the 5 x 5 planning grid
    # The ramp is 5 degrees everywhere: no rough cell, and the reason says so.
    assert rough["rough_cells"] == 0 and rough["rough_rms"] is None
    assert "rms_by_roughness.rough_rms" in document["null_reasons"]
    json.dumps(document, allow_nan=False)


def test_the_report_rebuilds_the_error_over_the_budget_from_the_log(tmp_path):
    from rover_sim.records.report import write_report

    config = RunConfig(**{**RAMP, "samples": 14, "seed_samples": 4, "budget_energy_j": 3000.0, "seed": 1})
    document = execute(config, tmp_path / "run")
    _, _, rebuilt = write_report(tmp_path / "run")
    assert rebuilt["rms_over_budget"] == document["rms_over_budget"]


def test_the_campaign_report_takes_budgeted_physics_runs_of_different_lengths(tmp_path):
    from rover_sim.records.campaign_report import write_campaign_report

    lengths, runs = set(), {}
    for strategy in ("active", "cost_aware"):
        for seed in (0, 1):
            config = RunConfig(**{**RAMP, "samples": 14, "seed_samples": 4, "strategy": strategy, "seed": seed,
                                  "budget_energy_j": 4500.0 + 1500.0 * seed})  # fmt: skip
            runs[strategy, seed] = execute(config, tmp_path / f"{strategy}-{seed}")
            lengths.add(len(runs[strategy, seed]["rms"]))
    assert len(lengths) > 1  # ragged: the batteries ran out at different sample counts
    written = write_campaign_report(tmp_path)
    names = {path.name for path in written["figures"]}
    assert {"fig14_rms_vs_energy.png", "fig15_final_rms_vs_energy.png", "fig16_by_strategy.png"} <= names
    # fig16 draws each trial's own final error and failed legs, in seed order.
    expected = {
        (label, "gp"): {
            "final_rms": [[e for e in runs[strategy, seed]["rms"] if e is not None][-1] for seed in (0, 1)],
            "failed_legs": [float(sum(runs[strategy, seed]["failed_legs"].values())) for seed in (0, 1)],
        }
        for strategy, label in (("active", "AL-local"), ("cost_aware", "cost-aware"))
    }
    assert written["by_strategy"] == {"ramp": expected}
    assert all(path.stat().st_size > 0 for path in written["figures"])
    rows = written["rows"]
    assert all(len(row["rms_budget_mean"]) == 2 and None not in row["rms_budget_mean"] for row in rows)
    paired_md = written["paired_md"].read_text()
    assert "| ramp | GP | AL-local | cost-aware | 2 |" in paired_md and "descriptive (2 pairs" in paired_md
    for name in ("summary.csv", "trials.csv", "summary.md", "paired.md"):
        assert "nan" not in (tmp_path / "report" / name).read_text().lower(), name
