"""Contract tests over every registered strategy, plus the paper's path rules."""

from __future__ import annotations

import numpy as np
import pytest

import strategies
from rover_sim.episode import grid_of, run_episode
from rover_sim.registry import make_strategy
from strategies.active import HORIZON_RADIUS_CELLS, ActiveLearner
from strategies.base import StrategyError
from strategies.science_blind import snake_path, spiral_path, stride_schedule
from tests.conftest import NearestNeighbourModel

STRATEGY_CASES = (
    [("snake", {}), ("spiral", {}), ("lawnmower", {}), ("lawnmower", {"max_samples": 30})]
    + [("active", {"horizon": h}) for h in HORIZON_RADIUS_CELLS]
    + [("variance_per_cost", {"horizon": h}) for h in ("global", "local", "nn")]
    + [("cost_aware", {}), ("cost_aware", {"horizon": "nn", "cost_weight": 2.0})]
    + [("cost_aware", {"risk_model": False}), ("cost_aware", {"neighbourhood": "sum"})]
    + [("info_per_joule", {}), ("info_per_joule", {"horizon": "global", "reserve_samples": 1})]
)


def _run(terrain, name, options, seed=0, samples=60):
    strategy = make_strategy(name, offered={"stride": terrain.science_blind_stride}, **options)
    return run_episode(terrain, NearestNeighbourModel(), strategy, seed=seed, samples=samples)


def test_every_registered_strategy_is_covered():
    assert {name for name, _ in STRATEGY_CASES} == set(strategies.BUILTINS)


@pytest.mark.parametrize(("name", "options"), STRATEGY_CASES)
def test_contract_waypoints_are_cells_never_repeated(small_parabola, name, options):
    result = _run(small_parabola, name, options)
    cells = [s.cell for s in result.samples]
    assert len(cells) == 60
    assert len(set(cells)) == len(cells), "a cell was sampled twice"
    for sample in result.samples:
        np.testing.assert_array_equal(sample.planned_xy_m, small_parabola.grid_xy_m[sample.cell])
        assert sample.rejected_waypoint is None


@pytest.mark.parametrize(("name", "options"), STRATEGY_CASES)
def test_contract_same_seed_same_path(small_parabola, name, options):
    first = [s.cell for s in _run(small_parabola, name, options, seed=3).samples]
    again = [s.cell for s in _run(small_parabola, name, options, seed=3).samples]
    assert first == again


@pytest.mark.parametrize("horizon", list(HORIZON_RADIUS_CELLS))
def test_active_learner_moves_one_cell_at_a_time(small_parabola, horizon):
    result = _run(small_parabola, "active", {"horizon": horizon}, samples=40)
    cells = small_parabola.grid_cells[[s.cell for s in result.samples]]
    steps = np.abs(np.diff(cells, axis=0)).max(axis=1)
    # Chebyshev step 1 is an 8-neighbour; a longer jump only when every neighbour was taken.
    assert np.mean(steps == 1) > 0.9


def test_active_learner_seeding_is_a_random_walk_that_depends_on_the_seed(small_parabola):
    walks = {
        tuple(s.cell for s in _run(small_parabola, "active", {}, seed=k, samples=10).samples)
        for k in range(5)
    }
    assert len(walks) == 5


def test_active_learner_heads_for_the_largest_variance(small_parabola):
    grid = grid_of(small_parabola)
    learner = ActiveLearner(horizon="global")
    here = grid.nearest(np.zeros(2))
    learner.reset(grid, grid.xy_m[here], np.random.default_rng(0))
    from strategies.base import Observation

    variance = np.zeros(grid.size)
    corner = int(np.argmax(grid.xy_m[:, 0] + grid.xy_m[:, 1]))  # north-east corner
    variance[corner] = 1.0
    observation = Observation(
        grid=grid,
        step=20,
        position_xy_m=grid.xy_m[here],
        sampled_xy_m=grid.xy_m[[here]],
        planned_xy_m=grid.xy_m[[here]],
        sampled_values=np.zeros(1),
        sampled_cells=np.array([here]),
        mean=np.zeros(grid.size),
        variance=variance,
    )
    x, y = learner.propose(observation)
    step = np.array([x, y]) - grid.xy_m[here]
    np.testing.assert_allclose(step, [grid.spacing_m, grid.spacing_m])


def test_unknown_horizon_is_rejected_with_the_valid_ones():
    with pytest.raises(StrategyError, match="nn, local, global"):
        ActiveLearner(horizon="far")


def test_snake_is_a_boustrophedon_from_the_south_west():
    path = snake_path(3, 3)
    assert path == [(0, 0), (0, 1), (0, 2), (1, 2), (1, 1), (1, 0), (2, 0), (2, 1), (2, 2)]


def test_spiral_runs_from_the_centre_outwards_through_every_cell():
    path = spiral_path(5, 5)
    assert path[0] == (2, 2)
    assert sorted(path) == [(r, c) for r in range(5) for c in range(5)]
    # Consecutive cells are lattice neighbours: the spiral never jumps.
    steps = np.abs(np.diff(np.array(path), axis=0)).sum(axis=1)
    assert np.all(steps == 1)


@pytest.mark.parametrize(("length", "stride"), [(441, 2), (441, 4), (10, 3), (7, 1)])
def test_stride_schedule_visits_every_position_once_first_pass_every_dth(length, stride):
    schedule = stride_schedule(length, stride)
    assert sorted(schedule) == list(range(length))
    first_pass = schedule[: len(range(0, length, stride))]
    assert first_pass == list(range(0, length, stride))


def test_science_blind_paths_take_the_terrain_stride(parabola):
    snake = make_strategy("snake", offered={"stride": parabola.science_blind_stride})
    assert snake.stride == 2
    result = run_episode(parabola, NearestNeighbourModel(), snake, seed=0, samples=15)
    steps = np.diff(np.array([s.xy_m for s in result.samples]), axis=0)
    assert np.allclose(np.linalg.norm(steps[:5], axis=1), 2 * parabola.grid_spacing_m)


def test_townsend_snake_with_stride_4_reaches_the_paper_sample_count():
    from terrains.analytic import townsend

    terrain = townsend(resolution_m=0.5)
    snake = make_strategy("snake", offered={"stride": terrain.science_blind_stride})
    result = run_episode(terrain, NearestNeighbourModel(), snake, seed=0, samples=terrain.default_samples)
    assert len({s.cell for s in result.samples}) == 220
