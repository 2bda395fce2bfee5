"""A learner that prices risk in joules: expected information per expected joule, inside a
safe set that grows only from legs driven safely.

For each candidate cell j it weighs

- **information**: the expected reduction of the model's integrated variance (the sum of
  the variance over the grid's cells) from measuring at j and refitting. For a Gaussian
  posterior with joint covariance S on the grid and measurement noise variance s², one
  more measurement at j updates S by a rank-one term (Rasmussen and Williams 2006,
  "Gaussian Processes for Machine Learning", Eq. 2.24, for one new point), and the sum of
  the variance falls by

      I(j) = sum_i S[i, j]² / (S[j, j] + s²).

  The covariance is the model's (`Observation.covariance`: the GP's exact posterior, the
  BNN's Monte Carlo dropout passes); with a model that cannot give it, the learner makes
  do with a stated approximation (`approximate_covariance`). A leg that fails measures
  where it stopped, so its information is counted at its predicted stop (`stop_cell`, the
  cell before the roughest one it crosses), weighted by the chance it fails; with
  ``tip_over_ends_run`` the share of failures that are tip-overs brings nothing.
- **cost**: the leg's expected energy (`strategies.costs.LegCostModel`, the physical prior
  corrected by the legs driven) and the measurement (``cost_prior.per_sample_j``), plus the
  chance of failing times what a failure costs beyond the leg
  (`strategies.base.FailureCost`: the extraction, and with ``tip_over_ends_run`` the
  tip-over share of all the budget left, since the mission ends there). In grid mode,
  without a cost prior, the cost is the leg's length in metres.
- **safety**, in the way of SafeOpt (Sui, Gotovos, Burdick and Krause 2015, "Safe
  Exploration for Optimization with Gaussian Processes", ICML; Berkenkamp, Krause and
  Schoellig 2016, "Bayesian Optimization with Safety Constraints"): an upper confidence
  bound u, the Phi(``confidence``) quantile of the posterior chance of failing against
  the roughest ground the leg crosses (`strategies.costs.MonotoneFailureModel`: one
  logistic curve rising with roughness, centred on the physical prior, learned from every
  leg driven, so a leg driven safely at one roughness lowers the bound at it and below,
  as SafeOpt's regularity assumption lets one point's bound speak for its neighbours).
  The safe set starts from the cells the rover stood on after a leg that did not fail
  (and the start) and grows by one-cell legs into adjacent cells whose u is at most
  ``risk_threshold`` (`InfoPerJoule.safe_set`); cells within one grid spacing of where a
  leg failed never join it that way. A leg is admissible only when its own u is at most
  ``risk_threshold`` and every cell it crosses, but the rover's own, is in the safe set.
  The set grows only from legs known to be safe: it changes only when a leg is driven.
- **a receding horizon** of ``reserve_samples`` samples: a leg is taken only if, after
  its expected energy and measurement, what is left still pays for ``reserve_samples - 1``
  more samples, each at least the cheapest one-cell leg from the candidate and a
  measurement (a lower bound on any later sample's cost: a leg of one spacing on the
  cheapest grade around it).

Where every admissible leg breaks the reserve, the affordable ones are taken (the run is
ending); where no leg is admissible, the learner widens to every open cell, and where
still none is, it takes the leg of lowest u (the only way out of ground the map shows
as rough). Before the first fit it seeds the data as the paper's learner does, by a
random walk over admissible 8-neighbours.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from strategies.active import HORIZON_RADIUS_CELLS, lattice_distance, nearest_ring, open_neighbours
from strategies.base import Grid, Observation, Strategy, StrategyError, TerrainView, check_count, check_number
from strategies.costs import LegCostModel, MonotoneFailureModel, leg_grade, max_slope_along_deg

__all__ = [
    "InfoPerJoule",
    "NOISE_FLOOR",
    "approximate_covariance",
    "reference_covariance",
    "cells_along",
    "estimate_length_scale",
    "expected_information",
    "failure_upper_bound",
    "stop_cell",
    "variance_reduction",
]

#: The smallest noise variance the information term assumes: a noiseless run's model
#: still fits its data with some noise (GPyTorch's likelihood floor is this), and a
#: measurement where the variance is already zero must not divide by zero.
NOISE_FLOOR = 1e-4


def variance_reduction(covariance: np.ndarray, noise_variance: float) -> np.ndarray:
    """(m,) the fall of the integrated variance sum_i S[i, i] from one measurement with
    noise variance ``noise_variance`` at each cell j: sum_i S[i, j]² / (S[j, j] + s²), for
    an (m, m) joint covariance S (Gaussian conditioning on one point)."""
    covariance = np.asarray(covariance, dtype=np.float64)
    noise = max(float(noise_variance), NOISE_FLOOR)
    return np.sum(covariance**2, axis=0) / (np.clip(np.diag(covariance), 0.0, None) + noise)


def estimate_length_scale(xy_m: np.ndarray, values: np.ndarray, spacing_m: float) -> float:
    """A squared-exponential length scale, metres, fitted to the empirical semivariogram of
    the samples (``xy_m`` (n, 2), ``values`` (n,)): the l that best matches
    gamma(d) = var · (1 - exp(-d² / 2 l²)) over lags up to half the largest distance
    (Journel and Huijbregts 1978, "Mining Geostatistics", the usual half-extent rule),
    in bins of one grid spacing weighted by their pairs. Three grid spacings where the
    samples say nothing (fewer than 3, or all equal)."""
    default = 3.0 * spacing_m
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[0]
    variance = float(np.var(values)) if n else 0.0
    if n < 3 or variance <= 0.0:
        return default
    upper = np.triu_indices(n, k=1)
    lag = np.linalg.norm(xy_m[:, None, :] - xy_m[None, :, :], axis=2)[upper]
    semivariance = 0.5 * (values[:, None] - values[None, :])[upper] ** 2
    reach = 0.5 * float(lag.max())
    if reach < spacing_m:
        return default
    bins = np.floor(lag / spacing_m).astype(np.int64)
    keep = lag <= reach
    counts = np.bincount(bins[keep])
    sums = np.bincount(bins[keep], weights=semivariance[keep])
    filled = counts > 0
    centres = (np.flatnonzero(filled) + 0.5) * spacing_m
    observed, weights = sums[filled] / counts[filled], counts[filled]
    scales = spacing_m * np.geomspace(0.5, max(2.0 * reach / spacing_m, 1.0), 60)
    model = variance * (1.0 - np.exp(-(centres[None, :] ** 2) / (2.0 * scales[:, None] ** 2)))
    misfit = np.sum(weights * (model - observed) ** 2, axis=1)
    return float(scales[int(np.argmin(misfit))])


def approximate_covariance(xy_m: np.ndarray, variance: np.ndarray, length_scale_m: float) -> np.ndarray:
    """(m, m) a stand-in joint covariance for a model that gives only its variance:
    sqrt(v_i v_j) · exp(-d_ij² / 2 l²), a squared-exponential correlation at length scale
    ``length_scale_m`` between the cells ``xy_m`` (m, 2) of variance ``variance`` (m,).
    Symmetric positive semi-definite (a Schur product of two such matrices), with the
    variance on its diagonal."""
    sd = np.sqrt(np.clip(np.asarray(variance, dtype=np.float64), 0.0, None))
    gaps = np.sum((xy_m[:, None, :] - xy_m[None, :, :]) ** 2, axis=2)
    return sd[:, None] * sd[None, :] * np.exp(-gaps / (2.0 * length_scale_m**2))


def reference_covariance(
    xy_m: np.ndarray,
    sampled_xy_m: np.ndarray,
    values: np.ndarray,
    length_scale_m: float,
    noise_variance: float,
) -> np.ndarray:
    """(m, m) the posterior covariance at the cells ``xy_m`` (m, 2) of a reference GP: an
    isotropic squared-exponential kernel at ``length_scale_m``, its variance that of the
    samples ``values`` (n,) (1 where they are all equal), conditioned on measurements at
    ``sampled_xy_m`` (n, 2) with noise ``noise_variance`` (at least `NOISE_FLOOR`). It
    depends on where the samples lie, not on a fitted model's hyperparameters (Rasmussen
    and Williams 2006, Eq. 2.24)."""
    variance = float(np.var(values)) if len(values) > 1 else 0.0
    variance = variance if variance > 0.0 else 1.0

    def kernel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        gaps = np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=2)
        return variance * np.exp(-gaps / (2.0 * length_scale_m**2))

    prior = kernel(xy_m, xy_m)
    if len(sampled_xy_m) == 0:
        return prior
    cross = kernel(sampled_xy_m, xy_m)  # (n, m)
    gram = kernel(sampled_xy_m, sampled_xy_m) + max(float(noise_variance), NOISE_FLOOR) * np.eye(
        len(sampled_xy_m)
    )
    factor = np.linalg.cholesky(gram)
    half = np.linalg.solve(factor, cross)
    posterior = prior - half.T @ half
    return 0.5 * (posterior + posterior.T)


def failure_upper_bound(failures: MonotoneFailureModel, slope_deg: float, confidence: float) -> float:
    """The upper confidence bound on the chance that a leg crossing ``slope_deg`` of
    roughness fails: the posterior's Phi(``confidence``) quantile
    (`MonotoneFailureModel.upper_bound`)."""
    return failures.upper_bound(slope_deg, confidence)


def cells_along(grid: Grid, start_xy_m: np.ndarray, end_xy_m: np.ndarray) -> np.ndarray:
    """The cells a straight leg crosses, in the order it crosses them (int, (k,)): the
    nearest cell of points every half grid spacing along it, as
    `strategies.costs.max_slope_along_deg` samples the leg."""
    start, end = np.asarray(start_xy_m, dtype=np.float64), np.asarray(end_xy_m, dtype=np.float64)
    points = max(2, int(np.ceil(np.linalg.norm(end - start) / (0.5 * grid.spacing_m))) + 1)
    along = start + np.linspace(0.0, 1.0, points)[:, None] * (end - start)
    nearest = np.argmin(np.sum((along[:, None, :] - grid.xy_m[None, :, :]) ** 2, axis=2), axis=1)
    first = np.concatenate([[True], nearest[1:] != nearest[:-1]])
    ordered = nearest[first]
    _, where = np.unique(ordered, return_index=True)
    return ordered[np.sort(where)]


def stop_cell(view: TerrainView | None, crossed: np.ndarray) -> int:
    """Where a failing leg over the cells ``crossed`` (in order) is predicted to stop: the
    cell before the roughest one (the first, on ties), or the start if that is the first."""
    if view is None or len(crossed) == 1:
        return int(crossed[0])
    rough = view.rough_slope_deg[crossed]
    hazard = int(np.argmax(np.where(np.isfinite(rough), rough, np.inf)))
    return int(crossed[max(hazard - 1, 0)])


def expected_information(
    gain: np.ndarray, targets: np.ndarray, stops: np.ndarray, chance: np.ndarray, tip_over_share: float
) -> np.ndarray:
    """(k,) the information a leg to each of ``targets`` (k,) brings, expected over its
    outcome: ``gain`` (m,) at the target if it arrives, at its predicted stop ``stops``
    (k,) if it fails (with chance ``chance`` (k,)), and nothing for the ``tip_over_share``
    of failures that end the mission."""
    return (1.0 - chance) * gain[targets] + chance * (1.0 - tip_over_share) * gain[stops]


class InfoPerJoule(Strategy):
    """Expected information (the fall of the integrated variance) per expected joule, in a
    safe set that grows from legs driven safely, with energy kept for a few more samples.

    See the module docstring for each term.

    Options:
        horizon: how far the next cell may lie: ``"local"`` (default, within 3 r_NN),
            ``"nn"`` (the 8-neighbours) or ``"global"``; widened to every open cell where
            no admissible leg lies within it.
        risk_threshold: the largest upper confidence bound on the chance of failing that a
            leg, or a cell's entry into the safe set, may have; in (0, 1], default 0.3.
        confidence: the bound is the posterior's Phi(confidence) quantile, as many standard
            deviations above the mean as this for a Gaussian (SafeOpt's beta^(1/2)); in
            [0, inf), default 2 (the 97.7 % quantile).
        reserve_samples: the receding horizon H: after a leg, the budget left must pay for
            H - 1 more samples; a whole number >= 1, default 3 (1: no reserve).
        max_slope_deg: the roughness (`TerrainView.rough_slope_deg`) where the failure
            prior puts the chance of failing at one half, degrees, in (0, inf]; default
            (None) the slope the cost prior says the rover stops climbing at, or inf (the
            prior's floor of 2 % on any drivable ground) without one.
        hedge: the weight, in [0, 1], of a reference GP's information beside the model's
            (`information`); default 0.5, 0: the model's alone.
    """

    wants_covariance: ClassVar[bool] = True

    def __init__(
        self,
        *,
        horizon: str = "local",
        risk_threshold: float = 0.3,
        confidence: float = 2.0,
        reserve_samples: int = 3,
        max_slope_deg: float | None = None,
        hedge: float = 0.5,
    ) -> None:
        if horizon not in HORIZON_RADIUS_CELLS:
            raise StrategyError(
                f"unknown horizon {horizon!r}; expected one of {', '.join(HORIZON_RADIUS_CELLS)}"
            )
        self.horizon = horizon
        self.risk_threshold = check_number(
            "risk_threshold", risk_threshold, low=0.0, high=1.0, low_open=True, high_open=False
        )
        self.confidence = check_number(
            "confidence", confidence, low=0.0, high=math.inf, low_open=False, high_open=True
        )
        self.reserve_samples = check_count("reserve_samples", reserve_samples, low=1)
        if max_slope_deg is not None:
            max_slope_deg = check_number(
                "max_slope_deg", max_slope_deg, low=0.0, high=math.inf, low_open=True, high_open=False
            )
        self.max_slope_deg = max_slope_deg
        self.hedge = check_number("hedge", hedge, low=0.0, high=1.0, low_open=False, high_open=False)

    def options(self) -> dict[str, object]:
        return {
            "horizon": self.horizon,
            "risk_threshold": self.risk_threshold,
            "confidence": self.confidence,
            "reserve_samples": self.reserve_samples,
            "max_slope_deg": self.max_slope_deg,
            "hedge": self.hedge,
        }

    def reset(self, grid: Grid, start_xy_m: np.ndarray, rng: np.random.Generator) -> None:
        super().reset(grid, start_xy_m, rng)
        self.costs: LegCostModel | None = None
        #: The roughest ground each leg so far crossed toward its waypoint (legs do not change).
        self._leg_roughness: list[float] = []
        #: Roughness of the one-cell legs between 8-neighbours, (cell, neighbour) -> degrees.
        self._pair_roughness: dict[tuple[int, int], float] = {}
        self._neighbours: list[np.ndarray] | None = None
        #: How the latest choice was made (for tests and records): "covariance" or
        #: "approximate" information; "safe", "widened" or "least risky" candidate.
        self.last_information = ""
        self.last_choice = ""

    # -- the learned models ------------------------------------------------------------

    def _cost_model(self, observation: Observation) -> LegCostModel:
        if self.costs is None:
            self.costs = LegCostModel(observation.cost_prior)
        self.costs.update(observation.legs, observation.terrain, observation.grid)
        return self.costs

    def _failure_model(self, observation: Observation, costs: LegCostModel) -> MonotoneFailureModel:
        if self.max_slope_deg is not None:
            limit = self.max_slope_deg
        elif costs.prior is not None:
            limit = float(np.degrees(np.arctan(costs.max_grade)))
        else:
            limit = math.inf
        model = MonotoneFailureModel(limit)
        legs = observation.legs
        for i in range(len(self._leg_roughness), len(legs)):
            self._leg_roughness.append(
                self._roughness(observation, legs[i].start_xy_m, observation.planned_xy_m[i])
            )
        model.update(self._leg_roughness[: len(legs)], [leg.fault is not None for leg in legs])
        return model

    @staticmethod
    def _roughness(observation: Observation, start_xy_m: np.ndarray, end_xy_m: np.ndarray) -> float:
        """The roughest orbital ground a straight leg crosses, degrees (0 without a map)."""
        if observation.terrain is None:
            return 0.0
        return max_slope_along_deg(observation.terrain, observation.grid, start_xy_m, end_xy_m)

    # -- the safe set ------------------------------------------------------------------

    def _neighbours_of(self, grid: Grid) -> list[np.ndarray]:
        """Per cell, the indices of its 8-neighbours."""
        if self._neighbours is None:
            lookup = grid.index_of_cells()
            self._neighbours = [
                np.array(
                    [
                        j
                        for dr in (-1, 0, 1)
                        for dc in (-1, 0, 1)
                        if (dr or dc) and (j := lookup.get((int(row) + dr, int(col) + dc))) is not None
                    ],
                    dtype=np.int64,
                )
                for row, col in grid.cells
            ]
        return self._neighbours

    def known_safe(self, observation: Observation) -> np.ndarray:
        """(m,) bool: the start cell and the cells the rover stood on after a leg that did
        not fail: the ground known to be safe."""
        grid = observation.grid
        known = np.zeros(grid.size, dtype=bool)
        known[grid.nearest(self.start_xy_m)] = True
        for leg in observation.legs:
            if leg.fault is None:
                known[grid.nearest(leg.end_xy_m)] = True
        return known

    def safe_set(self, observation: Observation, failures: MonotoneFailureModel) -> np.ndarray:
        """(m,) bool: the known-safe cells, and the cells reachable from them by one-cell
        legs, each from a cell already in the set, whose upper confidence bound on the
        chance of failing is at most ``risk_threshold``; cells within one grid spacing of
        where a leg failed are not entered (the ground there is worse than the map shows).

        SafeOpt grows its set by one step of its bound at a time; here that step is the
        one-cell leg, taken until nothing more can be added (the reachable safe states of
        Turchetta, Berkenkamp and Krause 2016, "Safe Exploration in Finite Markov
        Decision Processes with Gaussian Processes", NeurIPS). So the set changes only
        when a leg is driven: one that arrives adds its cell to the known-safe ground and
        lowers the failure bound at its roughness and below; one that fails adds
        nothing, raises the bound at its roughness and above and closes the ground
        around its stop.
        """
        grid = observation.grid
        known = self.known_safe(observation)
        failed_at = np.array([leg.end_xy_m for leg in observation.legs if leg.fault is not None])
        near_failure = np.zeros(grid.size, dtype=bool)
        if len(failed_at):
            gaps = np.linalg.norm(grid.xy_m[:, None, :] - failed_at.reshape(-1, 2)[None, :, :], axis=2)
            near_failure = np.any(gaps <= grid.spacing_m + 1e-9, axis=1)
        safe = known.copy()
        neighbours = self._neighbours_of(grid)
        frontier = [int(cell) for cell in np.flatnonzero(known)]
        while frontier:
            cell = frontier.pop()
            for other in neighbours[cell]:
                if safe[other] or near_failure[other]:
                    continue
                key = (cell, int(other))
                if key not in self._pair_roughness:
                    self._pair_roughness[key] = self._roughness(
                        observation, grid.xy_m[cell], grid.xy_m[other]
                    )
                if (
                    failure_upper_bound(failures, self._pair_roughness[key], self.confidence)
                    <= self.risk_threshold
                ):
                    safe[other] = True
                    frontier.append(int(other))
        return safe

    def _legs(
        self, observation: Observation, cells: np.ndarray, failures: MonotoneFailureModel, safe: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For the straight legs from the rover to ``cells`` (k,): (k,) their upper bound on
        the chance of failing, (k,) its posterior mean, (k,) int the predicted stop of a
        failing leg, (k,) bool admissible (bound within the threshold, and every cell
        crossed but the rover's own in the safe set)."""
        grid, here_xy = observation.grid, observation.position_xy_m
        here = grid.nearest(here_xy)
        bound, chance = np.zeros(len(cells)), np.zeros(len(cells))
        stop = np.zeros(len(cells), dtype=np.int64)
        admissible = np.zeros(len(cells), dtype=bool)
        for k, cell in enumerate(cells):
            crossed = cells_along(grid, here_xy, grid.xy_m[cell])
            roughness = self._roughness(observation, here_xy, grid.xy_m[cell])
            bound[k] = failure_upper_bound(failures, roughness, self.confidence)
            chance[k] = failures.probability(roughness)
            stop[k] = stop_cell(observation.terrain, crossed)
            away = crossed[crossed != here]
            admissible[k] = bound[k] <= self.risk_threshold and bool(np.all(safe[away]))
        return bound, chance, stop, admissible

    # -- information and cost ----------------------------------------------------------

    def information(self, observation: Observation) -> np.ndarray:
        """(m,) the expected fall of the integrated variance from a measurement at each cell
        (`variance_reduction`): from the model's covariance, or from
        `approximate_covariance` where the model gives none (``last_information`` says
        which), averaged with weight ``hedge`` with the fall under `reference_covariance`.

        The hedge is there because a model fitted to few samples can be sure of what it
        has not seen: an ARD GP fitted to samples along one line takes an infinite length
        scale across it, and its covariance then says that a sample anywhere on a row
        teaches as much as one beside the data. Averaging the information over that model
        and a reference with a length scale from the samples is a two-point version of
        averaging over hyperparameters (Krause and Guestrin 2007, "Nonmyopic Active
        Learning of Gaussian Processes: An Exploration-Exploitation Approach", ICML, on
        the variance criterion's trust in its hyperparameters).
        """
        assert observation.variance is not None
        grid = observation.grid
        noise = 0.0 if observation.noise_variance is None else observation.noise_variance
        covariance = observation.covariance
        scale = estimate_length_scale(observation.sampled_xy_m, observation.sampled_values, grid.spacing_m)
        if covariance is None:
            covariance = approximate_covariance(grid.xy_m, observation.variance, scale)
            self.last_information = "approximate"
        else:
            self.last_information = "covariance"
        gain = variance_reduction(covariance, noise)
        if self.hedge == 0.0:
            return gain
        reference = reference_covariance(
            grid.xy_m, observation.sampled_xy_m, observation.sampled_values, scale, noise
        )
        return (1.0 - self.hedge) * gain + self.hedge * variance_reduction(reference, noise)

    def _leg_energy(
        self, observation: Observation, costs: LegCostModel, start: np.ndarray, end: np.ndarray
    ) -> float:
        """A leg's expected energy and its measurement, J (metres in grid mode)."""
        distance = float(np.linalg.norm(np.asarray(end) - np.asarray(start)))
        grade = (
            0.0
            if observation.terrain is None
            else leg_grade(observation.terrain, observation.grid, start, end)
        )
        per_sample = 0.0 if costs.prior is None else costs.prior.per_sample_j
        return costs.energy_j(distance, grade) + per_sample

    def _budget_left(self, observation: Observation, costs: LegCostModel) -> float | None:
        """What is left of the budget the costs are counted in: energy (J), or the distance
        (metres) in grid mode; None without such a budget."""
        left = observation.budget_left
        return left.energy_j if costs.prior is not None else left.distance_m

    def cheapest_sample(self, observation: Observation, costs: LegCostModel, cell: int) -> float:
        """The cheapest expected sample after one at ``cell``: a one-cell leg to any of its
        8-neighbours and a measurement, J (metres in grid mode)."""
        grid = observation.grid
        neighbours = self._neighbours_of(grid)[cell]
        if len(neighbours) == 0:
            return 0.0
        return min(
            self._leg_energy(observation, costs, grid.xy_m[cell], grid.xy_m[other]) for other in neighbours
        )

    def _tip_over_share(self, observation: Observation) -> float:
        """The expected share of failures that are tip-overs: Laplace's rule over the
        failures so far (1/2 before any)."""
        faults = [leg.fault for leg in observation.legs if leg.fault is not None]
        return (sum(fault == "tip_over" for fault in faults) + 1.0) / (len(faults) + 2.0)

    # -- the choice --------------------------------------------------------------------

    def propose(self, observation: Observation) -> tuple[float, float]:
        grid = observation.grid
        free = observation.candidate_mask()
        costs = self._cost_model(observation)
        failures = self._failure_model(observation, costs)
        safe = self.safe_set(observation, failures)
        here = grid.nearest(observation.position_xy_m)
        cell_distance = lattice_distance(grid, here)
        if observation.variance is None:
            return self._xy(self._seed_step(observation, free, failures, safe, here, cell_distance))

        pool = np.flatnonzero(free & (cell_distance <= HORIZON_RADIUS_CELLS[self.horizon] + 1e-9))
        bound, chance, stop, admissible = self._legs(observation, pool, failures, safe)
        self.last_choice = "safe"
        if not admissible.any():
            pool = np.flatnonzero(free)
            bound, chance, stop, admissible = self._legs(observation, pool, failures, safe)
            self.last_choice = "widened"
        if not admissible.any():
            self.last_choice = "least risky"
            return self._xy(int(pool[int(np.argmin(bound))]))

        gain = self.information(observation)
        failure = observation.failure_cost
        tipping = self._tip_over_share(observation) if failure.tip_over_ends_run else 0.0
        left = self._budget_left(observation, costs)
        extraction = failure.extraction_j if costs.prior is not None else 0.0
        # A tip-over that ends the mission costs all that is left of the budget.
        failure_j = extraction + tipping * (0.0 if left is None else max(left, 0.0))
        here_xy = observation.position_xy_m
        leg_j = np.array([self._leg_energy(observation, costs, here_xy, grid.xy_m[cell]) for cell in pool])
        expected_j = leg_j + chance * failure_j
        information = expected_information(gain, pool, stop, chance, tipping)
        usable = admissible.copy()
        if left is not None:
            reserve = np.array(
                [
                    (self.reserve_samples - 1) * self.cheapest_sample(observation, costs, int(cell))
                    for cell in pool
                ]
            )
            keeps_reserve = usable & (leg_j + reserve <= left)
            affordable = usable & (leg_j <= left)
            if keeps_reserve.any():
                usable = keeps_reserve
            elif affordable.any():
                usable = affordable
        score = np.where(usable, information / np.maximum(expected_j, 1e-12), -np.inf)
        return self._xy(int(pool[int(np.argmax(score))]))

    def _seed_step(
        self,
        observation: Observation,
        free: np.ndarray,
        failures: MonotoneFailureModel,
        safe: np.ndarray,
        here: int,
        cell_distance: np.ndarray,
    ) -> int:
        """Before the first fit: a random open 8-neighbour with an admissible leg (any open
        8-neighbour where none is; the nearest open cells where no neighbour is open)."""
        if observation.step == 0 and free[here]:
            return here
        neighbours = open_neighbours(free, cell_distance)
        if neighbours.any():
            cells = np.flatnonzero(neighbours)
            admissible = self._legs(observation, cells, failures, safe)[3]
            if admissible.any():
                neighbours = np.zeros_like(neighbours)
                neighbours[cells[admissible]] = True
        else:
            neighbours = nearest_ring(observation, free, cell_distance)
        return int(self.rng.choice(np.flatnonzero(neighbours)))

    def _xy(self, cell: int) -> tuple[float, float]:
        x, y = self.grid.xy_m[cell]
        return float(x), float(y)
