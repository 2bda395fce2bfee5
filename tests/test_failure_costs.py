"""What a failed leg costs (``--stuck-cost-s``, ``--tip-over-ends-run``) and a soil the
rover does not know (``--soil-variation``): booked by hand, seen by the strategies,
recorded in metrics.json and the log."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rover_sim.episode import Episode, Move
from rover_sim.episode.budget import Budget
from rover_sim.episode.leg import LegReport
from rover_sim.errors import UserError
from rover_sim.registry import make_terrain
from rover_sim.runs.options import RunConfig
from rover_sim.runs.run import execute, physics_ground, start_run
from rover_sim.sim.costs import leg_cost_prior
from rover_sim.sim.soil import LUNAR_REGOLITH, drawn_soil, make_soil
from strategies.base import Observation, Strategy
from tests.test_budget import POWER

RAMP = {"terrain": "ramp", "terrain_options": {"slope_deg": 5.0, "grid_size": 5}, "render": False}


class _ScriptedMover:
    """A physics-like mover whose legs end as scripted: each leg drives 2 m in 20 s for
    50 J of drive energy and ends with the next fault of ``faults`` (None: arrived)."""

    mode = "physics"

    def __init__(self, faults: list[str | None]) -> None:
        self.faults = list(faults)

    def reset(self, terrain, start_xy_m) -> None:  # type: ignore[no-untyped-def]
        self.here = np.asarray(start_xy_m, dtype=np.float64)

    def move(self, target_xy_m, limits=None) -> Move:  # type: ignore[no-untyped-def]
        fault = self.faults.pop(0) if self.faults else None
        stop = np.asarray(target_xy_m, dtype=np.float64) if fault is None else self.here.copy()
        self.here = stop
        leg = LegReport(
            reached=fault is None, fault=fault, distance_m=2.0, wheel_distance_m=2.0, drive_time_s=20.0,
            energy_j=20.0, drive_energy_j=50.0,
        )  # fmt: skip
        return Move(stop.copy(), reached=fault is None, leg=leg)


class _Walker(Strategy):
    """Next cell in index order; keeps every observation."""

    def reset(self, grid, start_xy_m, rng) -> None:  # type: ignore[no-untyped-def]
        super().reset(grid, start_xy_m, rng)
        self.seen: list[Observation] = []

    def propose(self, observation: Observation) -> tuple[float, float]:
        self.seen.append(observation)
        free = np.flatnonzero(~observation.sampled_mask)
        return tuple(observation.grid.xy_m[free[0]])  # type: ignore[return-value]


def _episode(faults, samples=6, **options):  # type: ignore[no-untyped-def]
    terrain = make_terrain("parabola")
    from models.gp import GPModel

    walker = _Walker()
    episode = Episode(
        terrain, GPModel(), seed=0, samples=samples, seed_samples=samples + 1, mover=_ScriptedMover(faults),
        power=POWER, **options,
    )  # fmt: skip
    episode.play(walker)
    return episode, episode.finish(), walker


def test_a_failed_leg_pays_its_recovery_in_mission_time_and_hotel_load():
    episode, result, _ = _episode([None, "stuck", None, "timeout"], samples=5, recovery_s=900.0)
    recovery = [sample.cost["recovery_s"] for sample in result.samples]
    assert recovery == [0.0, 900.0, 0.0, 900.0, 0.0]
    assert [sample.cost["recovery_j"] for sample in result.samples] == [0.0, 9000.0, 0.0, 9000.0, 0.0]
    # By hand: each sample's leg (50 J drive, hotel over 20 s) and measurement (hotel over 30 s, 60 J).
    plain = 50.0 + 10.0 * (20.0 + 30.0) + 60.0
    assert episode.ledger.energy_j == pytest.approx(5 * plain + 2 * 9000.0)
    assert episode.ledger.time_s == pytest.approx(5 * 50.0 + 2 * 900.0)


def test_without_a_recovery_cost_a_failure_costs_only_its_leg():
    episode, result, _ = _episode([None, "stuck"], samples=3)
    assert all(sample.cost["recovery_s"] == 0.0 for sample in result.samples)
    assert episode.ledger.time_s == pytest.approx(3 * 50.0)


def test_the_strategy_knows_what_a_failure_costs():
    _, _, walker = _episode([], samples=3, recovery_s=600.0, tip_over_ends_run=True)
    cost = walker.seen[0].failure_cost
    assert (cost.extraction_s, cost.extraction_j, cost.tip_over_ends_run) == (600.0, 6000.0, True)


def test_a_tip_over_ends_the_mission_when_told_to_and_costs_a_recovery_when_not():
    _, ended, _ = _episode([None, "tip_over", None], samples=5, recovery_s=900.0, tip_over_ends_run=True)
    assert ended.ended_by == "tip_over" and len(ended.samples) == 2
    assert ended.samples[-1].cost["recovery_s"] == 0.0  # the mission is over: nothing to recover
    _, went_on, _ = _episode([None, "tip_over", None], samples=5, recovery_s=900.0)
    assert went_on.ended_by == "samples" and len(went_on.samples) == 5
    assert went_on.samples[1].cost["recovery_s"] == 900.0


def test_a_recovery_that_drains_the_battery_ends_the_run():
    budget = 3 * (50.0 + 10.0 * 50.0 + 60.0) + 5000.0
    _, result, _ = _episode([None, "stuck"], samples=6, recovery_s=900.0, budget=Budget(energy_j=budget))
    assert result.ended_by == "energy" and len(result.samples) == 2


def test_a_recovery_time_must_be_finite_and_not_negative():
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="recovery_s"):
            _episode([], samples=3, recovery_s=bad)


@pytest.mark.parametrize("flags", [["--stuck-cost-s", "60"], ["--tip-over-ends-run"], ["--soil-variation"]])
def test_failure_costs_and_soil_draws_are_physics_options(flags, tmp_path, capsys):
    from rover_sim.cli import main

    code = main(["run", "--mode", "grid", "--samples", "12", "--out", str(tmp_path / "run"), *flags])
    assert code == 2
    assert "physics only" in capsys.readouterr().err.replace("--mode physics only", "physics only")
    assert not (tmp_path / "run").exists()


def test_a_negative_stuck_cost_is_refused_with_its_range(tmp_path, capsys):
    from rover_sim.cli import main

    assert main(["run", "--stuck-cost-s", "-5", "--out", str(tmp_path / "run")]) == 2
    error = capsys.readouterr().err
    assert "--stuck-cost-s" in error and ">= 0" in error and "Traceback" not in error


# -- a soil the rover does not know --------------------------------------------------------


def test_a_drawn_soil_stays_inside_every_published_range_and_holds_what_was_fitted():
    grc3 = make_soil("grc-3")
    for seed in range(20):
        soil, draw = drawn_soil(grc3, np.random.default_rng(seed))
        assert soil.out_of_range() == []
        assert soil.k_phi == grc3.k_phi and soil.shear_modulus_m == grc3.shear_modulus_m  # fitted: held
        assert "k_phi" in draw.held and "k_phi" not in draw.parameters
        assert draw.parameters["density_kg_m3"] == soil.density_kg_m3
    again, _ = drawn_soil(grc3, np.random.default_rng(3))
    assert again == drawn_soil(grc3, np.random.default_rng(3))[0]
    assert again != drawn_soil(grc3, np.random.default_rng(4))[0]


def test_one_relative_density_makes_a_soil_loose_and_weak_or_dense_and_strong():
    draws = [drawn_soil(LUNAR_REGOLITH, np.random.default_rng(seed)) for seed in range(30)]
    draws.sort(key=lambda pair: pair[1].relative_density)
    (loose, _), (dense, _) = draws[0], draws[-1]
    assert loose.friction_angle_deg < dense.friction_angle_deg
    assert loose.cohesion_pa < dense.cohesion_pa and loose.density_kg_m3 < dense.density_kg_m3
    assert loose.shear_modulus_m > dense.shear_modulus_m  # dense soil reaches its strength sooner
    assert loose.shape.max_stress_c1 < dense.shape.max_stress_c1
    frictions = [soil.friction_angle_deg for soil, _ in draws]
    assert frictions == sorted(frictions)
    # The cohesion's range spans a decade: drawn evenly in its logarithm, so its median is the geometric mean.
    low, high = (
        dict(LUNAR_REGOLITH.published)["cohesion_pa"].low,
        dict(LUNAR_REGOLITH.published)["cohesion_pa"].high,
    )
    middle = min(draws, key=lambda pair: abs(pair[1].relative_density - 0.5))
    assert middle[0].cohesion_pa == pytest.approx(
        np.sqrt(low * high) * (high / low) ** (middle[1].relative_density - 0.5)
    )


def test_the_cost_prior_keeps_the_nominal_soil_while_the_wheels_drive_on_the_drawn_one():
    config = RunConfig(**RAMP, soil="lunar-regolith", soil_variation=True, samples=11, seed=5)
    terrain = make_terrain("ramp", **RAMP["terrain_options"])
    nominal, driven, draw = physics_ground(config, terrain)
    assert nominal == LUNAR_REGOLITH and driven != nominal and draw is not None
    run = start_run(config, None)
    try:
        assert run.episode.mover.soil == driven
        expected = leg_cost_prior(run.episode.mover.rover, nominal, gravity_m_s2=9.81, speed_m_s=0.2)
        assert np.array_equal(run.episode.cost_prior.slip, expected.slip)
        assert not np.array_equal(
            run.episode.cost_prior.slip, leg_cost_prior(run.episode.mover.rover, driven, gravity_m_s2=9.81,
                                                        speed_m_s=0.2).slip
        )  # fmt: skip
    finally:
        run.close()
    # Another seed, another soil; the same seed, the same soil.
    assert physics_ground(config, terrain)[1] == driven
    other = RunConfig(**RAMP, soil="lunar-regolith", soil_variation=True, samples=11, seed=6)
    assert physics_ground(other, terrain)[1] != driven


def test_the_drawn_soil_is_recorded_in_metrics_and_the_log(tmp_path):
    from mcap.reader import make_reader

    config = RunConfig(**RAMP, soil="lunar-regolith", soil_variation=True, samples=11, seed=5)
    document = execute(config, tmp_path / "run")
    draw = document["soil_draw"]
    _, driven, expected = physics_ground(config, make_terrain("ramp", **RAMP["terrain_options"]))
    assert draw["relative_density"] == expected.relative_density
    assert draw["parameters"]["friction_angle_deg"] == driven.friction_angle_deg
    assert draw["held"] == {"sinkage_exponent": "its published range is one value"}
    with open(tmp_path / "run" / "run.mcap", "rb") as stream:
        config_record = next(m.metadata for m in make_reader(stream).iter_metadata() if m.name == "config")
    assert json.loads(config_record["soil_draw"]) == draw
    plain = execute(RunConfig(**RAMP, soil="lunar-regolith", samples=11, seed=5), tmp_path / "plain")
    assert "soil_draw" not in plain


def test_a_soil_without_published_ranges_cannot_be_varied():
    config = RunConfig(**RAMP, soil_variation=True, samples=11)
    with pytest.raises(UserError, match="rigid.*Wong-Reece"):
        physics_ground(config, make_terrain("ramp", **RAMP["terrain_options"]))
