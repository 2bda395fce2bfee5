"""The episode loop and the run record, with a fast stand-in model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rover_sim.episode import run_episode
from rover_sim.registry import make_strategy
from rover_sim.runs.options import RunConfig
from rover_sim.runs.run import execute
from tests.conftest import NearestNeighbourModel

TIMING_KEYS = {"fit_seconds", "predict_seconds", "wall_seconds"}


def _without_timings(document: dict) -> dict:
    return {k: v for k, v in document.items() if k not in TIMING_KEYS}


def test_loop_fits_from_the_tenth_sample_and_scores_every_step(small_parabola):
    result = run_episode(small_parabola, NearestNeighbourModel(), make_strategy("active"), seed=1, samples=30)
    assert result.rms[:9] == [None] * 9
    assert all(e is not None and e >= 0 for e in result.rms[9:])
    assert result.fit_seconds[9] is not None
    assert len(result.grid_distance_m) == 30 and result.grid_distance_m[0] == 0
    assert np.all(np.diff(result.grid_distance_m) > 0)


def test_start_cell_and_noise_draws_depend_only_on_the_seed(small_parabola):
    runs = [
        run_episode(
            small_parabola,
            NearestNeighbourModel(),
            make_strategy(name, offered={"stride": 2}),
            seed=5,
            samples=12,
            noise_variance=0.02,
        )
        for name in ("active", "spiral")
    ]
    np.testing.assert_array_equal(runs[0].start_xy_m, runs[1].start_xy_m)
    noise = [[s.value - s.truth for s in r.samples] for r in runs]
    np.testing.assert_allclose(noise[0], noise[1], rtol=0, atol=1e-12)
    assert np.std(noise[0]) > 0.05


def test_noiseless_measurements_equal_the_truth_on_the_grid(small_parabola):
    result = run_episode(small_parabola, NearestNeighbourModel(), make_strategy("active"), seed=0, samples=15)
    for sample in result.samples:
        assert sample.value == pytest.approx(small_parabola.truth[sample.cell], abs=1e-12)


class _BadStrategy:
    """Proposes unusable waypoints: NaN, off the map, wrong shape, then a good one."""

    def reset(self, grid, start, rng):
        self.grid = grid

    def propose(self, observation):
        bad = [(np.nan, 0.0), (1e6, 0.0), (1.0, 2.0, 3.0), "here"]
        if observation.step < len(bad):
            return bad[observation.step]
        return tuple(self.grid.xy_m[np.flatnonzero(~observation.sampled_mask)[0]])


def test_unusable_waypoints_are_rejected_recorded_and_replaced(small_parabola):
    result = run_episode(small_parabola, NearestNeighbourModel(), _BadStrategy(), seed=0, samples=12)
    reasons = [s.rejected_waypoint for s in result.samples[:4]]
    assert all(reasons) and "not finite" in reasons[0] and "off the map" in reasons[1]
    assert "shape" in reasons[2]
    assert all(s.rejected_waypoint is None for s in result.samples[4:])
    x_min, x_max, y_min, y_max = small_parabola.bounds_m
    for s in result.samples:
        assert x_min <= s.xy_m[0] <= x_max and y_min <= s.xy_m[1] <= y_max


def test_metrics_json_same_seed_same_record_other_seed_different(tmp_path):
    config = RunConfig(
        terrain="parabola", model="gp", strategy="active", horizon="local", samples=14, mode="grid"
    )
    first = execute(config, tmp_path / "a")
    again = execute(config, tmp_path / "b")
    other = execute(RunConfig(**{**config.__dict__, "seed": 1}), tmp_path / "c")
    on_disk = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert _without_timings(on_disk) == _without_timings(
        json.loads((tmp_path / "b" / "metrics.json").read_text())
    )
    assert _without_timings(first) == _without_timings(again)
    assert other["samples"] != first["samples"]
    assert other["rms"] != first["rms"]


def test_metrics_json_holds_every_documented_key(tmp_path):
    document = execute(RunConfig(samples=12, model="gp", mode="grid"), tmp_path / "run")
    required = {
        "terrain", "model", "strategy", "seed", "mode", "samples", "rms", "mean_variance",
        "fit_seconds", "grid_distance_m", "convergence", "min_location_error_m",
    }  # fmt: skip
    assert required <= set(document)
    assert set(document["samples"][0]) >= {"index", "planned_xy", "xy", "value", "truth"}
    assert set(document["convergence"]) == {
        "converged",
        "index",
        "rms",
        "grid_distance_m",
        "grid_distance_3d_m",
    }
    assert all(
        d3 >= d2 - 1e-9
        for d2, d3 in zip(document["grid_distance_m"], document["grid_distance_3d_m"], strict=True)
    )
    with np.load(tmp_path / "run" / "prediction.npz") as prediction:
        assert prediction["mean"].shape == (441,)


def test_an_existing_run_is_not_overwritten_without_asking(tmp_path):
    from rover_sim.errors import UserError

    config = RunConfig(samples=10, mode="grid")
    execute(config, tmp_path / "run")
    before = (tmp_path / "run" / "metrics.json").read_bytes()
    with pytest.raises(UserError, match="already holds a run"):
        execute(config, tmp_path / "run")
    assert (tmp_path / "run" / "metrics.json").read_bytes() == before
    execute(config, tmp_path / "run", overwrite=True)


def test_a_bnn_run_is_deterministic_for_a_seed(tmp_path):
    config = RunConfig(
        terrain="parabola",
        model="bnn",
        strategy="active",
        samples=13,
        mode="grid",
        model_options={"iterations": 100, "mc_samples": 50},
    )
    first, again = execute(config, None), execute(config, None)
    assert _without_timings(first) == _without_timings(again)
    other = execute(RunConfig(**{**config.__dict__, "seed": 4}), None)
    assert other["rms"] != first["rms"]


def test_a_user_model_loads_from_a_file(tmp_path):
    import inspect

    from rover_sim.testing import NearestSampleModel

    (tmp_path / "nearest.py").write_text("import numpy as np\n\n\n" + inspect.getsource(NearestSampleModel))
    document = execute(
        RunConfig(model=f"{tmp_path / 'nearest.py'}:NearestSampleModel", samples=12, mode="grid"), None
    )
    assert document["model"].endswith("nearest.py:NearestSampleModel")
    assert document["rms"][-1] is not None
