"""The learner that prices risk in joules (`strategies.info_per_joule`), and the joint
covariance that the models give it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.bnn import BNNModel
from models.gp import GPModel
from rover_sim.episode import Episode, grid_of, run_episode
from rover_sim.sim.costs import leg_cost_prior
from rover_sim.sim.rover import MGRU3
from rover_sim.sim.soil import LUNAR_REGOLITH
from strategies import costs
from strategies.active import ActiveLearner
from strategies.base import BudgetLeft, Leg, Observation, StrategyError, TerrainView
from strategies.costs import MonotoneFailureModel, max_slope_along_deg
from strategies.info_per_joule import (
    InfoPerJoule,
    cells_along,
    expected_information,
    failure_upper_bound,
    stop_cell,
    variance_reduction,
)
from tests.conftest import NearestNeighbourModel

NO_BUDGET = BudgetLeft()

# -- the information term ------------------------------------------------------------------


def _se(a: np.ndarray, b: np.ndarray, length: float = 0.4) -> np.ndarray:
    return np.exp(-np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=2) / (2 * length**2))


def _posterior(grid: np.ndarray, train: np.ndarray, noise: float) -> np.ndarray:
    """The GP posterior covariance on ``grid`` after noisy measurements at ``train``, by a
    direct solve (nothing shared with the code under test)."""
    gram = _se(train, train) + noise * np.eye(len(train))
    cross = _se(grid, train)
    return _se(grid, grid) - cross @ np.linalg.solve(gram, cross.T)


def test_information_is_the_fall_of_the_integrated_variance_after_a_refit() -> None:
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 5), np.linspace(-1, 1, 4)), axis=-1).reshape(-1, 2)
    train = rng.uniform(-1, 1, size=(6, 2))
    noise = 0.02
    before = _posterior(grid, train, noise)
    reduction = variance_reduction(before, noise)
    for j in range(len(grid)):
        after = _posterior(grid, np.vstack([train, grid[j]]), noise)
        np.testing.assert_allclose(reduction[j], np.trace(before) - np.trace(after), rtol=1e-8, atol=1e-12)


def test_a_failing_leg_brings_its_information_at_its_stop() -> None:
    gain = np.array([0.1, 0.2, 5.0, 0.4])
    targets, stops = np.array([2, 3]), np.array([1, 3])
    sure_to_fail = expected_information(gain, targets, stops, np.array([1.0, 1.0]), 0.0)
    np.testing.assert_allclose(sure_to_fail, [0.2, 0.4])  # not the target's 5.0
    half = expected_information(gain, targets, stops, np.array([0.5, 0.0]), 0.0)
    np.testing.assert_allclose(half, [0.5 * 5.0 + 0.5 * 0.2, 0.4])
    # A tip-over that ends the mission brings nothing.
    np.testing.assert_allclose(
        expected_information(gain, targets, stops, np.array([1.0, 0.0]), 1.0), [0.0, 0.4]
    )


def test_a_failing_leg_stops_in_the_cell_before_the_roughest_it_crosses(small_parabola) -> None:
    grid = grid_of(small_parabola)
    lookup = grid.index_of_cells()
    rough = np.zeros(grid.size)
    rough[lookup[(4, 6)]] = 40.0
    view = TerrainView(np.zeros(grid.size), np.zeros(grid.size), np.zeros(grid.size), rough)
    crossed = cells_along(grid, grid.xy_m[lookup[(4, 3)]], grid.xy_m[lookup[(4, 8)]])
    assert [tuple(grid.cells[c]) for c in crossed] == [(4, c) for c in range(3, 9)]
    assert stop_cell(view, crossed) == lookup[(4, 5)]
    # A hazard where the leg starts stops it there.
    rough[lookup[(4, 3)]] = 50.0
    assert stop_cell(view, crossed) == lookup[(4, 3)]


def test_the_learner_counts_a_failing_legs_information_at_its_stop(small_parabola) -> None:
    """Two one-cell legs: east onto a hazard where the most variance is, which stops the
    rover in its own cell; west toward less. Counted at the stop, east is worth little."""
    grid = grid_of(small_parabola)
    lookup = grid.index_of_cells()
    here = lookup[(4, 4)]
    east, west = lookup[(4, 5)], lookup[(4, 3)]
    rough = np.zeros(grid.size)
    rough[east] = 60.0
    view = TerrainView(np.zeros(grid.size), np.zeros(grid.size), np.zeros(grid.size), rough)
    variance = np.full(grid.size, 1e-6)
    variance[east], variance[west] = 1.0, 0.3
    covariance = np.diag(variance)
    observation = _observation(grid, variance, view, here=here, covariance=covariance)
    strategy = InfoPerJoule(horizon="local", risk_threshold=1.0, hedge=0.0, max_slope_deg=20.0)
    strategy.reset(grid, grid.xy_m[here], np.random.default_rng(0))
    assert grid.nearest(strategy.propose(observation)) == west


# -- the safe set --------------------------------------------------------------------------


def _observation(grid, variance, view, *, here, legs=(), planned=None, prior=None, left=NO_BUDGET,
                 covariance=None):  # type: ignore[no-untyped-def]  # fmt: skip
    sampled = [here] if not legs else [grid.nearest(leg.end_xy_m) for leg in legs]
    planned_xy = grid.xy_m[sampled] if planned is None else planned
    return Observation(
        grid=grid,
        step=max(len(legs), 1),
        position_xy_m=grid.xy_m[here],
        sampled_xy_m=grid.xy_m[sampled],
        planned_xy_m=planned_xy,
        sampled_values=np.linspace(0.0, 1.0, len(sampled)),
        sampled_cells=np.array(sampled),
        mean=np.zeros(grid.size),
        variance=variance,
        terrain=view,
        legs=tuple(legs),
        budget_left=left,
        cost_prior=prior,
        covariance=covariance,
        noise_variance=0.0,
    )


def _leg(grid, start: int, end: int, fault: str | None = None) -> Leg:  # type: ignore[no-untyped-def]
    distance = float(np.linalg.norm(grid.xy_m[end] - grid.xy_m[start]))
    return Leg(
        grid.xy_m[start], grid.xy_m[end], distance, distance, None, None, None, None, fault, fault is None
    )


def test_the_safe_set_admits_no_leg_above_the_threshold_and_grows_only_from_safe_legs(small_parabola) -> None:
    grid = grid_of(small_parabola)
    lookup = grid.index_of_cells()
    rough = np.random.default_rng(1).uniform(0.0, 30.0, grid.size)
    view = TerrainView(np.zeros(grid.size), np.zeros(grid.size), np.zeros(grid.size), rough)
    start = lookup[(4, 4)]
    strategy = InfoPerJoule(risk_threshold=0.3, max_slope_deg=20.0)
    strategy.reset(grid, grid.xy_m[start], np.random.default_rng(0))
    path = [start, lookup[(4, 5)], lookup[(5, 5)], lookup[(5, 6)]]
    legs = [_leg(grid, a, b) for a, b in zip(path[:-1], path[1:], strict=True)]
    observation = _observation(grid, np.ones(grid.size), view, here=path[-1], legs=legs)
    failures = strategy._failure_model(observation, strategy._cost_model(observation))
    known = strategy.known_safe(observation)
    assert set(np.flatnonzero(known)) == set(path)
    safe = strategy.safe_set(observation, failures)
    # The set, computed again by plain iteration: known ground, then one-cell legs of a
    # low enough bound from cells in the set, until nothing changes.
    expected = known.copy()
    neighbours = strategy._neighbours_of(grid)
    changed = True
    while changed:
        changed = False
        for cell in np.flatnonzero(~expected):
            if any(
                expected[k]
                and failure_upper_bound(
                    failures,
                    max_slope_along_deg(view, grid, grid.xy_m[k], grid.xy_m[cell]),
                    strategy.confidence,
                )
                <= 0.3
                for k in neighbours[cell]
            ):
                expected[cell] = changed = True
    np.testing.assert_array_equal(safe, expected)
    assert safe.sum() > known.sum() and (~safe).any()
    # Every admissible leg from here has its bound within the threshold and crosses safe cells.
    cells = np.arange(grid.size)
    bound, _, _, admissible = strategy._legs(observation, cells, failures, safe)
    assert admissible.any() and (~admissible).any()
    assert np.all(bound[admissible] <= 0.3)
    here = grid.nearest(observation.position_xy_m)
    for cell in cells[admissible]:
        crossed = cells_along(grid, observation.position_xy_m, grid.xy_m[cell])
        assert safe[crossed[crossed != here]].all()
    # A failed leg adds nothing to the known-safe ground and keeps its surroundings out.
    failed = [*legs, _leg(grid, path[-1], lookup[(6, 7)], fault="stuck")]
    after = _observation(grid, np.ones(grid.size), view, here=path[-1], legs=failed)
    assert np.array_equal(strategy.known_safe(after), known)
    failures_after = strategy._failure_model(after, strategy._cost_model(after))
    safe_after = strategy.safe_set(after, failures_after)
    near = np.linalg.norm(grid.xy_m - grid.xy_m[lookup[(6, 7)]], axis=1) <= grid.spacing_m + 1e-9
    assert not np.any(safe_after & near & ~known)
    assert not np.any(safe_after & ~safe), "a failed leg grew the safe set"


def test_the_learner_never_leaves_the_safe_set_while_it_holds_an_open_cell(small_parabola) -> None:
    grid = grid_of(small_parabola)
    rough = np.random.default_rng(2).uniform(0.0, 30.0, grid.size)
    view = TerrainView(np.zeros(grid.size), np.zeros(grid.size), np.zeros(grid.size), rough)
    here = grid.index_of_cells()[(4, 4)]
    rough[here] = 0.0
    strategy = InfoPerJoule(horizon="global", risk_threshold=0.3, max_slope_deg=20.0)
    strategy.reset(grid, grid.xy_m[here], np.random.default_rng(0))
    observation = _observation(grid, np.ones(grid.size), view, here=here)
    failures = strategy._failure_model(observation, strategy._cost_model(observation))
    safe = strategy.safe_set(observation, failures)
    choice = grid.nearest(strategy.propose(observation))
    assert safe[choice] and strategy.last_choice == "safe"
    assert failure_upper_bound(failures, max(rough[here], rough[choice]), 2.0) <= 0.3


# -- the failure model behind the safe set ------------------------------------------------

ROUGHNESS_DEG = np.linspace(0.0, 40.0, 161)


def _bounds(model: MonotoneFailureModel, confidence: float = 2.0) -> np.ndarray:
    return np.array([failure_upper_bound(model, r, confidence) for r in ROUGHNESS_DEG])


def test_with_no_legs_the_bound_is_the_priors_quantile() -> None:
    """Drawn independently from the stated prior: location ~ N(limit, 3²) degrees,
    log(scale) ~ N(log 3, 0.5²), the chance floor + (1 - 2 floor) · logistic."""
    rng = np.random.default_rng(0)
    location = 20.0 + costs.FAILURE_LOCATION_SD_DEG * rng.standard_normal(400_000)
    scale = costs.FAILURE_PRIOR_WIDTH_DEG * np.exp(costs.FAILURE_LOG_SCALE_SD * rng.standard_normal(400_000))
    floor = costs.FAILURE_PRIOR_FLOOR
    model = MonotoneFailureModel(20.0)
    for roughness in (0.0, 8.0, 12.0, 20.0, 26.0):
        drawn = floor + (1 - 2 * floor) / (1 + np.exp(-(roughness - location) / scale))
        for confidence in (0.0, 1.0, 2.0):
            level = 0.5 * (1 + math.erf(confidence / math.sqrt(2)))
            assert failure_upper_bound(model, roughness, confidence) == pytest.approx(
                np.quantile(drawn, level), abs=0.01
            )
        assert model.probability(roughness) == pytest.approx(drawn.mean(), abs=0.01)
    # The prior is centred on the physical prior's step.
    assert model.probability(20.0) == pytest.approx(0.5, abs=0.01)
    assert failure_upper_bound(model, math.inf, 2.0) == 1.0
    # Without a physical prior the bound is the floor's on any drivable ground.
    assert failure_upper_bound(MonotoneFailureModel(math.inf), 40.0, 2.0) == pytest.approx(floor, abs=0.005)


def test_the_bound_rises_with_roughness_whatever_the_legs() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        model = MonotoneFailureModel(20.0)
        roughness = rng.uniform(0.0, 35.0, 30)
        model.update(list(roughness), list(rng.uniform(size=30) < 0.3))
        for confidence in (0.0, 2.0):
            assert np.all(np.diff(_bounds(model, confidence)) >= 0.0)
        assert np.all(np.diff([model.probability(r) for r in ROUGHNESS_DEG]) >= 0.0)


def test_safe_legs_at_a_roughness_lower_the_bound_there_below_and_near() -> None:
    model = MonotoneFailureModel(20.0)
    before = _bounds(model)
    model.update([12.0] * 6, [False] * 6)
    after = _bounds(model)
    below = ROUGHNESS_DEG <= 12.0 + 1e-9
    near = (ROUGHNESS_DEG > 12.0) & (ROUGHNESS_DEG <= 15.0)
    assert np.all(after[below] < before[below])
    assert np.all(after[near] < before[near])
    assert (
        failure_upper_bound(model, 12.0, 2.0)
        < failure_upper_bound(MonotoneFailureModel(20.0), 12.0, 2.0) - 0.1
    )
    # More safe legs there lower it further; the mean falls too, and stays below the bound.
    more = MonotoneFailureModel(20.0)
    more.update([12.0] * 20, [False] * 20)
    assert failure_upper_bound(more, 12.0, 2.0) < failure_upper_bound(model, 12.0, 2.0)
    assert more.probability(12.0) < failure_upper_bound(more, 12.0, 2.0)


def test_a_failure_at_a_roughness_raises_the_bound_there_and_above() -> None:
    safe = MonotoneFailureModel(20.0)
    safe.update([8.0, 10.0, 12.0], [False] * 3)
    failed = MonotoneFailureModel(20.0)
    failed.update([8.0, 10.0, 12.0, 12.0], [False, False, False, True])
    before, after = _bounds(safe), _bounds(failed)
    above = ROUGHNESS_DEG >= 12.0 - 1e-9
    # Raised wherever the bound is not already at the curves' ceiling (1 - floor), and
    # nowhere above lowered by more than the grid's rounding at that ceiling.
    rising = above & (before < 0.95)
    assert rising.sum() > 30 and np.all(after[rising] > before[rising])
    assert np.all(after[above] >= before[above] - 1e-3)
    assert failed.probability(12.0) > safe.probability(12.0)


def test_the_safe_set_grows_past_the_priors_threshold_after_safe_legs_near_it(small_parabola) -> None:
    """Roughness rises by 1.5 degrees a column. Under the prior the safe set stops at the
    column whose one-cell legs' bound passes the threshold; legs driven safely up to it
    carry the set beyond, over ground no leg has crossed."""
    grid = grid_of(small_parabola)
    lookup = grid.index_of_cells()
    rough = 1.5 * grid.cells[:, 1].astype(np.float64)
    view = TerrainView(np.zeros(grid.size), np.zeros(grid.size), np.zeros(grid.size), rough)
    strategy = InfoPerJoule(risk_threshold=0.3, max_slope_deg=20.0)
    start = lookup[(5, 0)]
    strategy.reset(grid, grid.xy_m[start], np.random.default_rng(0))
    prior = MonotoneFailureModel(20.0)
    threshold_deg = max(r for r in ROUGHNESS_DEG if failure_upper_bound(prior, r, 2.0) <= 0.3)
    # Drive east along the row, up to the last column the prior lets in, and back and forth there.
    last = int(threshold_deg // 1.5)
    path = [lookup[(5, c)] for c in range(last + 1)] + [lookup[(5, last - 1)], lookup[(5, last)]] * 3
    legs = [_leg(grid, a, b) for a, b in zip(path[:-1], path[1:], strict=True)]
    observation = _observation(grid, np.ones(grid.size), view, here=path[-1], legs=legs)
    known = strategy.known_safe(observation)
    assert rough[known].max() <= threshold_deg
    under_prior = strategy.safe_set(observation, prior)
    assert rough[under_prior].max() <= threshold_deg
    learned = strategy._failure_model(observation, strategy._cost_model(observation))
    grown = strategy.safe_set(observation, learned)
    assert np.all(grown >= under_prior)
    assert rough[grown].max() > threshold_deg + 1.0, "safe legs near the threshold did not widen the set"
    assert not grown.all()


# -- the receding horizon ------------------------------------------------------------------


def test_the_reserve_refuses_a_leg_that_would_leave_too_little(small_parabola) -> None:
    grid = grid_of(small_parabola)
    lookup = grid.index_of_cells()
    here, far, near = lookup[(4, 4)], lookup[(5, 5)], lookup[(3, 4)]  # a diagonal leg costs more
    flat = np.zeros(grid.size)
    view = TerrainView(flat, flat, flat, flat)
    prior = leg_cost_prior(MGRU3, LUNAR_REGOLITH, gravity_m_s2=1.62, speed_m_s=0.2)
    variance = np.full(grid.size, 1e-6)
    variance[far], variance[near] = 10.0, 1.0
    covariance = np.diag(variance)

    def choose(reserve_samples: int, left_j: float) -> int:
        strategy = InfoPerJoule(horizon="local", reserve_samples=reserve_samples, hedge=0.0)
        strategy.reset(grid, grid.xy_m[here], np.random.default_rng(0))
        observation = _observation(
            grid,
            variance,
            view,
            here=here,
            prior=prior,
            left=BudgetLeft(energy_j=left_j),
            covariance=covariance,
        )
        return grid.nearest(strategy.propose(observation))

    probe = InfoPerJoule(horizon="local")
    probe.reset(grid, grid.xy_m[here], np.random.default_rng(0))
    observation = _observation(grid, variance, view, here=here, prior=prior, covariance=covariance)
    costs = probe._cost_model(observation)
    far_j = probe._leg_energy(observation, costs, grid.xy_m[here], grid.xy_m[far])
    reserve_j = 2 * probe.cheapest_sample(observation, costs, far)
    near_j = probe._leg_energy(observation, costs, grid.xy_m[here], grid.xy_m[near])
    near_total = near_j + 2 * probe.cheapest_sample(observation, costs, near)
    left = 0.5 * (near_total + far_j + reserve_j)
    # Enough for the far leg, not for two more samples after it; enough for both after the near one.
    assert far_j < left < far_j + reserve_j and near_total < left
    assert choose(1, left) == far  # without a reserve the far cell's information wins
    assert choose(3, left) == near
    assert choose(3, 10 * (far_j + reserve_j)) == far  # plenty left: the reserve is no constraint


# -- options -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("option", "value", "accepted"),
    [
        ("risk_threshold", 0.0, "(0, 1]"),
        ("risk_threshold", 1.5, "(0, 1]"),
        ("confidence", -1.0, "a finite number >= 0"),
        ("confidence", math.inf, "a finite number >= 0"),
        ("reserve_samples", 0, ">= 1"),
        ("reserve_samples", 2.5, ">= 1"),
        ("max_slope_deg", 0.0, "a number > 0"),
        ("hedge", 2.0, "[0, 1]"),
        ("hedge", "much", "[0, 1]"),
        ("horizon", "far", "nn, local, global"),
    ],
)
def test_bad_options_are_refused_naming_value_and_range(option: str, value: object, accepted: str) -> None:
    with pytest.raises(StrategyError) as error:
        InfoPerJoule(**{option: value})  # type: ignore[arg-type]
    assert option in str(error.value) or "horizon" in str(error.value)
    assert repr(value) in str(error.value)
    assert accepted in str(error.value)


# -- the covariance through the episode, and the models' covariance --------------------------


def test_the_episode_gives_the_covariance_only_to_a_strategy_that_asks(small_parabola) -> None:
    seen: dict[str, list[object]] = {}

    class Watching:
        def __init__(self, strategy, name):  # type: ignore[no-untyped-def]
            self.strategy, self.name = strategy, name
            self.wants_covariance = strategy.wants_covariance

        def reset(self, grid, start, rng):  # type: ignore[no-untyped-def]
            self.strategy.reset(grid, start, rng)

        def propose(self, observation):  # type: ignore[no-untyped-def]
            seen.setdefault(self.name, []).append(observation.covariance)
            return self.strategy.propose(observation)

    flop = {}
    m = small_parabola.num_cells
    for name, strategy in (("info", InfoPerJoule()), ("active", ActiveLearner())):
        model = GPModel()
        episode = Episode(small_parabola, model, seed=0, samples=14, noise_variance=0.01)
        episode.play(Watching(strategy, name))  # type: ignore[arg-type]
        one_prediction = model.work_flop(14, m) - model.work_flop(14, 0)
        flop[name] = (episode.samples[-1].compute_flop, model.work_flop(14, m), one_prediction)
    assert all(c is None for c in seen["active"])
    fitted = [c for c in seen["info"] if c is not None]
    assert len(fitted) == 4 and fitted[0].shape == (m, m)
    # The covariance is charged as one more prediction on the grid.
    charged, fit_and_predict, one_prediction = flop["info"]
    assert charged == pytest.approx(fit_and_predict + one_prediction)
    assert flop["active"][0] == pytest.approx(flop["active"][1])


def test_without_a_models_covariance_the_learner_says_it_approximates(small_parabola) -> None:
    strategy = InfoPerJoule()
    result = run_episode(small_parabola, NearestNeighbourModel(), strategy, seed=0, samples=20)
    assert len({s.cell for s in result.samples}) == 20
    assert strategy.last_information == "approximate"


@pytest.mark.parametrize(
    "model",
    [
        lambda: GPModel(),
        lambda: GPModel(optimizer="adam", iterations=30),
        lambda: BNNModel(iterations=200, mc_samples=100),
    ],
    ids=["gp", "gp-adam", "bnn"],
)
def test_the_models_covariance_is_symmetric_psd_with_the_variance_on_its_diagonal(model) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(15, 2))
    fitted = model()
    fitted.fit(X, np.sum(X**2, axis=1) + 0.05 * rng.standard_normal(15))
    test = np.stack(np.meshgrid(np.linspace(-1.2, 1.2, 6), np.linspace(-1, 1, 5)), axis=-1).reshape(-1, 2)
    covariance = fitted.predict_covariance(test)
    _, variance = fitted.predict(test)
    assert covariance.shape == (30, 30) and covariance.dtype == np.float64
    np.testing.assert_array_equal(covariance, covariance.T)
    np.testing.assert_array_equal(np.diag(covariance), variance)
    assert np.linalg.eigvalsh(covariance).min() >= -1e-9 * max(1.0, float(variance.max()))
    assert np.abs(covariance - np.diag(variance)).max() > 0  # a joint covariance, not a diagonal
    assert fitted.predict_covariance(test[:0]).shape == (0, 0)


@pytest.mark.parametrize("name", ["gp", "bnn"])
def test_the_learner_runs_with_each_model_in_grid_mode(small_parabola, name: str) -> None:
    model = GPModel() if name == "gp" else BNNModel(iterations=200, mc_samples=100)
    strategy = InfoPerJoule()
    result = run_episode(small_parabola, model, strategy, seed=2, samples=16, noise_variance=0.01)
    assert len({s.cell for s in result.samples}) == 16
    assert strategy.last_information == "covariance"
    assert result.rms[-1] is not None and np.isfinite(result.rms[-1])
