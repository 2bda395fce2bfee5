"""The baselines and ablations of the fair budget test: the lawnmower sized to the budget,
`cost_aware`'s border-fair neighbourhood and its risk model switched off, and the
branches of `cost_aware` that decide which legs it may drive, each on a tiny hand-made
observation whose answer can be worked out by hand."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rover_sim.episode import grid_of, run_episode
from rover_sim.episode.budget import Budget
from rover_sim.registry import make_strategy
from strategies.base import (
    BudgetLeft,
    FailureCost,
    Grid,
    Leg,
    LegCostPrior,
    Observation,
    StrategyError,
    TerrainView,
)
from strategies.cost_aware import CostAware, VariancePerCost
from strategies.costs import LegCostModel
from strategies.science_blind import Lawnmower, snake_path
from tests.conftest import NearestNeighbourModel

#: A prior whose energy per metre is the same at every grade (so a leg costs
#: 10 J + 100 J/m x its length, and a sample 50 J on top) and whose slip rises with the
#: grade: 0.66 at a grade of 0.4. The rover stops climbing at a grade of 0.25 (14.0 deg).
PRIOR = LegCostPrior(
    grade=np.array([-0.5, 0.0, 0.25, 0.5]),
    energy_per_m_j=np.full(4, 100.0),
    slip=np.array([0.0, 0.0, 0.3, 0.9]),
    time_per_m_s=np.full(4, 5.0),
    per_leg_j=10.0,
    per_sample_j=50.0,
    max_grade=0.25,
)


NO_BUDGET = BudgetLeft()


def _grid(rows: int = 5, cols: int = 5, *, spacing_m: float = 1.0, missing: tuple = ()) -> Grid:
    """A lattice with x along the columns and y along the rows (row 0 south), cells in
    row-major order, without the ``missing`` (row, col) points."""
    cells = np.array([(r, c) for r in range(rows) for c in range(cols) if (r, c) not in missing])
    return Grid(
        xy_m=cells[:, ::-1].astype(np.float64) * spacing_m,
        cells=cells,
        shape=(rows, cols),
        spacing_m=spacing_m,
    )


def _at(grid: Grid, row: int, col: int) -> int:
    return grid.index_of_cells()[(row, col)]


def _view(grid: Grid, *, elevation: dict | None = None, rough: dict | None = None) -> TerrainView:
    """A map that is level everywhere but at the given cells ((row, col) -> metres, degrees)."""
    flat = np.zeros(grid.size)
    height, roughness = flat.copy(), flat.copy()
    for cell, value in (elevation or {}).items():
        height[_at(grid, *cell)] = value
    for cell, value in (rough or {}).items():
        roughness[_at(grid, *cell)] = value
    return TerrainView(height, flat, flat, roughness)


def _observation(
    grid: Grid,
    variance: np.ndarray | None,
    *,
    here: int,
    sampled: tuple[int, ...] = (),
    view: TerrainView | None = None,
    prior: LegCostPrior | None = None,
    budget_left: BudgetLeft = NO_BUDGET,
    legs: tuple[Leg, ...] = (),
) -> Observation:
    cells = np.array([here, *sampled], dtype=np.int64)
    return Observation(
        grid=grid,
        step=len(cells),
        position_xy_m=grid.xy_m[here].copy(),
        sampled_xy_m=grid.xy_m[cells],
        planned_xy_m=grid.xy_m[cells],
        sampled_values=np.zeros(len(cells)),
        sampled_cells=cells,
        mean=None if variance is None else np.zeros(grid.size),
        variance=variance,
        terrain=view,
        legs=legs,
        budget_left=budget_left,
        cost_prior=prior,
    )


def _choose(strategy, observation: Observation, seed: int = 0) -> int:  # type: ignore[no-untyped-def]
    strategy.reset(observation.grid, observation.position_xy_m, np.random.default_rng(seed))
    return observation.grid.nearest(strategy.propose(observation))


# -- the lawnmower ----------------------------------------------------------------------------


def _plan(grid: Grid, *, here: int = 0, **observed):  # type: ignore[no-untyped-def]
    options = {k: observed.pop(k) for k in ("stride", "reserve_fraction", "max_samples") if k in observed}
    mower = Lawnmower(**options)
    observation = _observation(grid, None, here=here, **observed)
    mower.reset(grid, observation.position_xy_m, np.random.default_rng(0))
    return mower.plan_for(observation)


def _lattice_rows(grid: Grid, cells: tuple[int, ...]) -> set[int]:
    return {int(grid.cells[c][0]) for c in cells}


def test_lawnmower_fits_a_distance_budget_and_covers_the_first_and_last_rows():
    grid = _grid(9, 7, spacing_m=2.0)
    for budget_m in (60.0, 100.0, 150.0, 250.0):
        plan = _plan(grid, budget_left=BudgetLeft(distance_m=budget_m))
        assert plan.fits
        assert plan.distance_m <= 0.8 * budget_m  # the default reserve: a fifth held back
        # The straight legs from the start through the cells, measured here again.
        xy = grid.xy_m[[0, *plan.cells]]
        assert plan.distance_m == pytest.approx(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
        assert plan.rows[0] == 0 and plan.rows[-1] == 8
        assert _lattice_rows(grid, plan.cells) == set(plan.rows)
        # A distance budget alone: samples along a row cost no distance, so every cell of a row.
        assert plan.columns == tuple(range(7))
        assert len(set(plan.cells)) == len(plan.cells)


def test_a_bigger_budget_gives_a_denser_lawnmower():
    grid = _grid(9, 7, spacing_m=2.0)
    budgets = [60.0, 100.0, 150.0, 250.0]
    plans = [_plan(grid, budget_left=BudgetLeft(distance_m=b)) for b in budgets]
    rows = [len(p.rows) for p in plans]
    assert rows == sorted(rows) and rows[0] < rows[-1], rows
    assert rows[-1] == 9  # 250 m pays for all nine rows
    spacings = [p.row_spacing_m for p in plans]
    assert spacings == sorted(spacings, reverse=True) and spacings[0] > spacings[-1]


def test_lawnmower_prices_an_energy_budget_by_the_prior_and_fits_it():
    grid = _grid(6, 6)
    previous = 0
    for budget_j in (4_000.0, 6_000.0, 10_000.0, 20_000.0):
        plan = _plan(grid, prior=PRIOR, budget_left=BudgetLeft(energy_j=budget_j))
        assert plan.fits and plan.energy_j is not None
        # By hand: 10 J + 100 J/m a leg (level everywhere: no map), 50 J a sample.
        xy = grid.xy_m[[0, *plan.cells]]
        legs_m = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        assert plan.energy_j == pytest.approx(np.sum(10.0 + 100.0 * legs_m) + 50.0 * len(plan.cells))
        assert plan.energy_j <= 0.8 * budget_j
        assert plan.rows[0] == 0 and plan.rows[-1] == 5
        assert plan.columns[0] == 0 and plan.columns[-1] == 5
        assert len(plan.cells) >= previous
        previous = len(plan.cells)
    assert previous == 36  # 20 kJ pays for every cell
    sparse = _plan(grid, prior=PRIOR, budget_left=BudgetLeft(energy_j=4_000.0))
    assert len(sparse.cells) < 36


def test_lawnmower_energy_follows_the_orbital_grade():
    # A ridge of 0.5 m along row 2: a leg that climbs it costs more in the prior's table.
    grid = _grid(5, 5)
    steep = LegCostPrior(
        grade=np.array([-1.0, 0.0, 1.0]),
        energy_per_m_j=np.array([100.0, 100.0, 300.0]),
        slip=np.zeros(3),
        time_per_m_s=np.full(3, 5.0),
        per_leg_j=10.0,
        per_sample_j=50.0,
        max_grade=1.0,
    )
    level = _plan(grid, prior=steep, budget_left=BudgetLeft(energy_j=1e9))
    ridge = _view(grid, elevation={(2, c): 0.5 for c in range(5)})
    climbing = _plan(grid, prior=steep, view=ridge, budget_left=BudgetLeft(energy_j=1e9))
    assert level.cells == climbing.cells
    # The snake climbs onto the ridge once, 0.5 m over 1 m (grade 0.5: 200 J/m, not 100),
    # and comes down once (as cheap as level in this table): 100 J more.
    assert climbing.energy_j == pytest.approx(level.energy_j + 100.0)


def test_lawnmower_without_a_budget_walks_the_snake_at_its_stride():
    grid = _grid(5, 7)
    lookup = grid.index_of_cells()
    plan = _plan(grid, stride=1)
    assert plan.cells == tuple(lookup[cell] for cell in snake_path(5, 7))
    plan = _plan(grid, stride=2)
    assert plan.rows == (0, 2, 4) and plan.columns == (0, 2, 4, 6)
    assert plan.row_spacing_m == 2.0 and plan.sample_spacing_m == 2.0
    # Stride 3 over 7 columns: three columns evenly from the first to the last.
    assert _plan(grid, stride=3).columns == (0, 3, 6)


def test_lawnmower_starts_from_the_corner_nearest_the_rover():
    grid = _grid(5, 7)
    for corner in [(0, 0), (0, 6), (4, 0), (4, 6)]:
        plan = _plan(grid, here=_at(grid, *corner), budget_left=BudgetLeft(distance_m=60.0))
        assert tuple(grid.cells[plan.cells[0]]) == corner


def test_lawnmower_keeps_to_the_sample_count_and_skips_cells_without_data():
    grid = _grid(7, 7, missing=((0, 0), (3, 3), (6, 6)))
    plan = _plan(grid, max_samples=20)
    assert plan.fits and len(plan.cells) <= 20
    assert _lattice_rows(grid, plan.cells) >= {0, 6}
    assert len(set(plan.cells)) == len(plan.cells)


def test_lawnmower_takes_the_sparsest_pattern_when_nothing_fits():
    grid = _grid(5, 5, spacing_m=10.0)
    plan = _plan(grid, budget_left=BudgetLeft(distance_m=1.0))
    assert not plan.fits
    assert plan.rows == (0, 4) and plan.columns == (0, 4)


def test_lawnmower_run_stays_in_a_distance_budget_and_covers_the_grid(small_parabola):
    budget_m = 300.0
    mower = make_strategy("lawnmower", offered={"stride": small_parabola.science_blind_stride})
    result = run_episode(
        small_parabola,
        NearestNeighbourModel(),
        mower,
        seed=0,
        samples=small_parabola.num_cells,
        budget=Budget(distance_m=budget_m),
    )
    plan = mower.plan
    assert plan is not None and plan.fits
    sampled = [s.cell for s in result.samples]
    assert sampled[: len(plan.cells)] == list(plan.cells)  # the whole pattern, in order
    rows = small_parabola.grid_cells[sampled, 0]
    assert rows.min() == 0 and rows.max() == small_parabola.grid_shape[0] - 1
    assert result.ledger is not None and result.ledger.driven_m <= budget_m
    # The pattern itself took no more than it planned: the run's own books agree.
    assert result.ledger.distance_m[len(plan.cells) - 1] == pytest.approx(plan.distance_m)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"reserve_fraction": 1.0}, r"reserve_fraction must be a number in \[0, 1\), got 1.0"),
        ({"reserve_fraction": -0.1}, "reserve_fraction"),
        ({"reserve_fraction": math.nan}, "reserve_fraction"),
        ({"reserve_fraction": "some"}, "reserve_fraction"),
        ({"max_samples": 0}, "max_samples must be a whole number >= 1 or None, got 0"),
        ({"max_samples": 2.5}, "max_samples"),
        ({"max_samples": "many"}, "max_samples"),
        ({"max_samples": math.inf}, "max_samples"),
        ({"stride": 0}, "stride"),
    ],
)
def test_lawnmower_options_are_checked(options, match):
    with pytest.raises(StrategyError, match=match):
        Lawnmower(**options)


# -- cost_aware: the neighbourhood, fair at the border ----------------------------------------


def test_on_a_uniform_variance_field_every_cell_scores_the_same():
    # Edges, corners and a gap: the old sum scored these cells down to 4/9 of the others.
    grid = _grid(6, 7, missing=((2, 3), (2, 4), (5, 0)))
    observation = _observation(grid, np.full(grid.size, 0.7), here=0)
    fair = CostAware()
    fair.reset(grid, grid.xy_m[0], np.random.default_rng(0))
    np.testing.assert_allclose(fair.neighbourhood_variance(observation), 0.7, rtol=1e-12)
    old = CostAware(neighbourhood="sum")
    old.reset(grid, grid.xy_m[0], np.random.default_rng(0))
    summed = old.neighbourhood_variance(observation)
    assert summed.min() == pytest.approx(4 * 0.7) and summed.max() == pytest.approx(9 * 0.7)


def test_the_neighbourhood_is_the_mean_over_the_neighbours_with_data():
    grid = _grid(4, 5, missing=((1, 1),))
    variance = np.random.default_rng(4).uniform(0.1, 2.0, grid.size)
    lookup = grid.index_of_cells()
    expected = np.empty(grid.size)
    for i, (row, col) in enumerate(grid.cells):
        around = [
            lookup[(row + a, col + b)] for a in (-1, 0, 1) for b in (-1, 0, 1) if (row + a, col + b) in lookup
        ]
        expected[i] = np.mean(variance[around])
    strategy = CostAware()
    strategy.reset(grid, grid.xy_m[0], np.random.default_rng(0))
    np.testing.assert_allclose(
        strategy.neighbourhood_variance(_observation(grid, variance, here=0)), expected
    )


def test_cost_aware_no_longer_passes_over_a_border_cell():
    # The rover one row in from the south edge; the edge cell south of it has a little more
    # variance than anything else. Its neighbourhood holds 6 cells, the others' 9: the old
    # sum (6.05 against 9.05) took the cell to the west instead.
    grid = _grid(5, 5)
    here, edge = _at(grid, 1, 2), _at(grid, 0, 2)
    variance = np.ones(grid.size)
    variance[edge] = 1.05
    observation = _observation(grid, variance, here=here)
    assert _choose(CostAware(horizon="nn"), observation) == edge
    assert _choose(CostAware(horizon="nn", neighbourhood="sum"), observation) == _at(grid, 1, 1)


def test_neighbourhood_option_is_checked():
    with pytest.raises(StrategyError, match="unknown neighbourhood 'max'; expected one of mean, sum"):
        CostAware(neighbourhood="max")


# -- cost_aware: the branches that decide which legs it may drive -----------------------------


def test_cost_aware_drops_the_legs_the_battery_cannot_pay_for():
    # 5x5 cells 1 m apart, the rover in the middle; the south-west corner holds most of the
    # variance. Leg costs: 60 J + 100 J/m, plus 2.9 % of 60 J for a failure: 161.7 J at
    # 1 m, 203.2 J at 1.41 m, 344.6 J to the corner. Scores (mean neighbourhood variance
    # per joule): the corner 1.325 / 344.6 beats the diagonal neighbour 0.644 / 203.2.
    grid = _grid(5, 5)
    here, corner, diagonal = _at(grid, 2, 2), _at(grid, 0, 0), _at(grid, 1, 1)
    variance = np.full(grid.size, 0.1)
    variance[corner] = 5.0
    view = _view(grid)

    def choice(energy_j: float | None) -> int:
        budget = BudgetLeft(energy_j=energy_j)
        observation = _observation(grid, variance, here=here, view=view, prior=PRIOR, budget_left=budget)
        return _choose(CostAware(horizon="global"), observation)

    assert choice(None) == corner
    assert choice(250.0) == diagonal  # the corner costs more than is left
    # Where no leg can be paid for, the filter gives way: the best leg is taken.
    assert choice(100.0) == corner


def test_cost_aware_refuses_a_leg_of_too_much_slip():
    # The cell east of the rover is 0.4 m up (grade 0.4: slip 0.66 in the prior). It and
    # the cell beyond hold the variance; the map shows no roughness anywhere.
    grid = _grid(5, 5)
    here, east = _at(grid, 2, 2), _at(grid, 2, 3)
    variance = np.full(grid.size, 0.1)
    variance[[east, _at(grid, 2, 4)]] = 2.0
    view = _view(grid, elevation={(2, 3): 0.4})
    observation = _observation(grid, variance, here=here, view=view, prior=PRIOR)
    assert _choose(CostAware(horizon="nn", slip_limit=1.0), observation) == east
    # Refused at 0.5: the north-east diagonal (mean 0.522 over 203 J) beats the
    # neighbours at 1 m (0.311 over 162 J).
    assert _choose(CostAware(horizon="nn"), observation) == _at(grid, 1, 3)
    assert _choose(CostAware(horizon="nn", risk_model=False), observation) == east


class _GivenReduction(CostAware):
    """`CostAware` with the reduction of each cell given, to test the score alone."""

    def __init__(self, reduction: np.ndarray, **options) -> None:  # type: ignore[no-untyped-def]
        super().__init__(**options)
        self.reduction = reduction

    def neighbourhood_variance(self, observation: Observation) -> np.ndarray:
        return self.reduction


def test_cost_weight_is_the_exponent_of_the_cost():
    # Grid mode (a leg costs its length), the rover in the south-west corner. Three cells
    # east of it: 1, 2 and 4 m away, with reductions 1.0, 2.4 and 3.0 (the rest 0.01).
    grid = _grid(5, 5)
    here, near, middle, far = (_at(grid, 0, c) for c in (0, 1, 2, 4))
    reduction = np.full(grid.size, 0.01)
    reduction[[near, middle, far]] = 1.0, 2.4, 3.0
    observation = _observation(grid, np.ones(grid.size), here=here)

    def choice(weight: float) -> int:
        return _choose(_GivenReduction(reduction, horizon="global", cost_weight=weight), observation)

    assert choice(0.0) == far  # 3.0 > 2.4 > 1.0: the cost is ignored
    assert choice(1.0) == middle  # 1.0, 1.2, 0.75 per metre
    assert choice(2.0) == near  # 1.0, 0.6, 0.19 per square metre
    assert choice(0.5) == middle  # 1.0, 1.70, 1.5


def test_cost_weight_zero_is_the_plain_ranking_of_the_neighbourhood_score():
    # A map of no roughness: every leg has the same chance of failing, so with the cost
    # ignored the cells come in the order of their mean neighbourhood variance alone.
    grid = _grid(6, 6)
    here = _at(grid, 0, 0)
    view = _view(grid)
    lookup = grid.index_of_cells()
    for seed in range(3):
        variance = np.random.default_rng(seed).uniform(0.1, 1.0, grid.size)
        score = np.empty(grid.size)
        for i, (row, col) in enumerate(grid.cells):
            around = [
                lookup[p] for a in (-1, 0, 1) for b in (-1, 0, 1) if (p := (row + a, col + b)) in lookup
            ]
            score[i] = np.mean(variance[around])
        score[here] = -np.inf
        expected = list(np.argsort(-score, kind="stable")[:8])
        strategy = CostAware(horizon="global", cost_weight=0.0)
        strategy.reset(grid, grid.xy_m[here], np.random.default_rng(0))
        taken: list[int] = []
        for _ in range(8):
            observation = _observation(
                grid, variance, here=here, sampled=tuple(taken), view=view, prior=PRIOR
            )
            taken.append(grid.nearest(strategy.propose(observation)))
        assert taken == expected


def test_cost_aware_takes_the_least_risky_leg_when_every_leg_is_refused():
    # Every neighbour is rough beyond the limit (chance of failing > 0.9); the gentlest
    # (25 deg, south-east) has the least variance of them.
    grid = _grid(5, 5)
    here = _at(grid, 2, 2)
    rough = {(2 + a, 2 + b): 30.0 + 3 * a + b for a in (-1, 0, 1) for b in (-1, 0, 1) if (a, b) != (0, 0)}
    rough[(1, 3)] = 25.0
    variance = np.full(grid.size, 1.0)
    variance[_at(grid, 1, 3)] = 0.1
    observation = _observation(grid, variance, here=here, view=_view(grid, rough=rough), prior=PRIOR)
    assert _choose(CostAware(horizon="nn"), observation) == _at(grid, 1, 3)


def test_the_chance_of_failing_lowers_the_reduction_and_adds_the_failure_cost():
    # West is rough (11 deg: a chance of failing of 0.275, below the 0.3 limit), east is
    # not (0.029). A failure costs 6 per-leg overheads on top of the leg.
    grid = _grid(5, 5)
    here, west, east = _at(grid, 2, 2), _at(grid, 2, 1), _at(grid, 2, 3)
    view = _view(grid, rough={(2, 1): 11.0})
    reduction = np.full(grid.size, 0.01)

    def choice(prior: LegCostPrior, **options) -> int:  # type: ignore[no-untyped-def]
        observation = _observation(grid, np.ones(grid.size), here=here, view=view, prior=prior)
        return _choose(_GivenReduction(reduction, horizon="nn", **options), observation)

    # The cost ignored: 1.2 x 0.725 = 0.87 against 1.0 x 0.971: east, although west has
    # more to learn; without the factor (1 - chance) it would be west.
    reduction[west], reduction[east] = 1.2, 1.0
    assert choice(PRIOR, cost_weight=0.0) == east
    # A per-leg overhead of 1 kJ: a leg costs 1.15 kJ, and a failure 6 kJ more. West's
    # 1.5 x 0.725 = 1.09 over 1.15 + 0.275 x 6 = 2.80 kJ loses to east's 0.971 over
    # 1.32 kJ; without the failure's cost west would win (1.09 against 0.971 over 1.15 kJ).
    dear = dataclasses.replace(PRIOR, per_leg_j=1000.0)
    reduction[west] = 1.5
    assert choice(dear) == east
    assert choice(dear, risk_model=False) == west


def test_cost_aware_prices_the_extraction_a_failed_leg_costs():
    # As above: west 11 deg rough (chance of failing 0.275), east level (0.029); a leg of
    # 1 m costs 110 J and a failure 6 x 10 J more. West's 1.6 x 0.725 = 1.16 over
    # 110 + 0.275 x 60 = 126.5 J beats east's 0.971 over 111.7 J. An extraction of 1 kJ
    # (the hotel load over it) makes west 1.16 over 401.5 J against east's 0.971 over
    # 140.7 J: east. Without the risk model the extraction is not priced.
    grid = _grid(5, 5)
    here, west, east = _at(grid, 2, 2), _at(grid, 2, 1), _at(grid, 2, 3)
    reduction = np.full(grid.size, 0.01)
    reduction[west], reduction[east] = 1.6, 1.0
    view = _view(grid, rough={(2, 1): 11.0})
    free = _observation(grid, np.ones(grid.size), here=here, view=view, prior=PRIOR)
    dear = dataclasses.replace(free, failure_cost=FailureCost(extraction_s=10.0, extraction_j=1000.0))
    assert _choose(_GivenReduction(reduction, horizon="nn"), free) == west
    assert _choose(_GivenReduction(reduction, horizon="nn"), dear) == east
    assert _choose(_GivenReduction(reduction, horizon="nn", risk_model=False), dear) == west
    assert CostAware().failure_energy_j(dear, LegCostModel(PRIOR)) == pytest.approx(1060.0)


# -- cost_aware with the risk model off; variance_per_cost's horizons ---------------------------


def test_without_the_risk_model_cost_aware_drives_where_the_risk_model_refuses():
    grid = _grid(5, 5)
    here, east = _at(grid, 2, 2), _at(grid, 2, 3)
    variance = np.full(grid.size, 0.1)
    variance[east] = 3.0
    rough = _view(grid, rough={(2, 3): 35.0})
    observation = _observation(grid, variance, here=here, view=rough, prior=PRIOR)
    assert _choose(CostAware(horizon="nn"), observation) != east
    assert _choose(CostAware(horizon="nn", risk_model=False), observation) == east
    # Nor does it shun the place where a leg failed.
    failed = Leg(grid.xy_m[here], grid.xy_m[east], 1.0, 0.5, 500.0, 30.0, 0.7, 0.0, "stuck", False)
    flat = _observation(grid, variance, here=here, view=_view(grid), prior=PRIOR, legs=(failed,))
    assert _choose(CostAware(horizon="nn"), flat) != east
    assert _choose(CostAware(horizon="nn", risk_model=False), flat) == east


def test_without_the_risk_model_the_score_has_no_failure_term():
    # Roughness below the refusal limit but different: with the risk model the chance of
    # failing lowers the reduction and raises the cost; without it, only the variance per
    # joule counts. West (11 deg rough, variance 1.2) against east (0 deg, variance 1.0).
    grid = _grid(5, 5)
    here, west, east = _at(grid, 2, 2), _at(grid, 2, 1), _at(grid, 2, 3)
    reduction = np.full(grid.size, 0.01)
    reduction[west], reduction[east] = 1.2, 1.0
    view = _view(grid, rough={(2, 1): 11.0, (2, 0): 11.0})
    observation = _observation(grid, np.ones(grid.size), here=here, view=view, prior=PRIOR)
    with_risk = _GivenReduction(reduction, horizon="nn")
    with_risk.reset(grid, grid.xy_m[here], np.random.default_rng(0))
    costs = with_risk._model(observation)
    chance, _ = with_risk.risk(observation, np.array([west, east]), costs, np.zeros(2))
    assert 0.2 < chance[0] < 0.3 and chance[1] < 0.03  # west is allowed (limit 0.3), but risky
    assert _choose(with_risk, observation) == east
    assert _choose(_GivenReduction(reduction, horizon="nn", risk_model=False), observation) == west


def test_without_the_risk_model_the_seed_walk_may_step_onto_rough_ground():
    grid = _grid(3, 3)
    here = _at(grid, 1, 1)
    rough = {cell: 40.0 for cell in [(0, 0), (0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 2)]}
    view = _view(grid, rough=rough)  # only the cell north of the rover is safe
    observation = _observation(grid, None, here=here, view=view, prior=PRIOR)
    careful = {_choose(CostAware(), observation, seed) for seed in range(10)}
    careless = {_choose(CostAware(risk_model=False), observation, seed) for seed in range(10)}
    assert careful == {_at(grid, 2, 1)}
    assert len(careless) > 1


def test_risk_model_option_is_checked():
    with pytest.raises(StrategyError, match="risk_model must be true or false, got 'off'"):
        CostAware(risk_model="off")


@pytest.mark.parametrize("strategy", [VariancePerCost, CostAware])
def test_the_eight_neighbour_and_global_horizons(strategy):
    # Grid mode: the far corner has ten times the variance of anything else.
    grid = _grid(7, 7)
    here, far = _at(grid, 1, 1), _at(grid, 6, 6)
    variance = np.full(grid.size, 0.1)
    variance[far] = 30.0
    observation = _observation(grid, variance, here=here)
    step = _choose(strategy(horizon="nn"), observation)
    assert np.max(np.abs(grid.cells[step] - grid.cells[here])) == 1  # an 8-neighbour
    assert _choose(strategy(horizon="global"), observation) == far


def test_variance_per_cost_default_horizon_is_global_and_cost_aware_is_eight_neighbours():
    assert VariancePerCost().horizon == "global"
    assert CostAware().horizon == "nn"


def test_the_baselines_run_through_the_registry(small_parabola):
    grid = grid_of(small_parabola)
    assert isinstance(make_strategy("lawnmower", offered={"stride": 2}), Lawnmower)
    assert make_strategy("cost_aware", risk_model=False).options()["risk_model"] is False
    assert grid.size == small_parabola.num_cells
