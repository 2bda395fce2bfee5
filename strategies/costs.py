"""What a leg will cost, learned online from the legs the rover drives.

`LegCostModel` predicts a straight leg's battery energy and steady slip from the grade
along it (rise over run, from the orbital elevations of `strategies.base.TerrainView`),
starting from the physical prior that the run hands over (`strategies.base.LegCostPrior`,
the wheel-soil model's steady state for this rover and soil) and correcting it with every
leg driven: a Bayesian linear regression (a Gaussian process with a linear kernel) on

- energy: E = w0 + w1 * d * e_prior(g) + w2 * d * max(g, 0), where d is the leg's length
  and e_prior(g) the prior's energy per metre at grade g. The prior on the weights is
  w0 ~ N(per-leg prior, that squared), w1 ~ N(1, 0.5²), w2 ~ N(0, (e_prior(0) / 0.1)²):
  the prior's per-leg overhead and its energy per metre, with room for both to be wrong
  by half, and for climbing to cost up to twice what the prior says at a 10 % grade.
  Each leg's residual is scaled by its prior prediction (errors are relative).
- slip: s = s_prior(g) + v0 + v1 * max(g, 0), v ~ N(0, 0.2²) each, from the legs whose
  driving slip was measured (where the wheels pushed; a descent's skid, where they braked,
  is another quantity and never enters), with observation noise 0.1.

- failure: the chance that a leg fails (stuck, timed out, tipped over) against the
  steepest orbital roughness it crosses (`max_slope_along_deg`), per 2.5-degree band:
  a Beta posterior whose prior is a logistic step at the slope the physical prior says
  the rover stops climbing at (3 degrees wide, a floor of 2 %), worth
  `FAILURE_PRIOR_LEGS` legs, updated with every leg driven in that band
  (`FailureModel`). `MonotoneFailureModel` shares the evidence across roughness instead:
  one logistic curve of fail against roughness, rising with it, whose location and
  scale are learned from every leg (a grid posterior), with an upper confidence bound.

Without a prior (grid mode, where legs cost no energy) the cost of a leg is its length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from strategies.base import Grid, Leg, LegCostPrior, TerrainView

__all__ = ["FailureModel", "LegCostModel", "MonotoneFailureModel", "leg_grade", "max_slope_along_deg"]

#: Relative noise of a leg's energy about the model (turns, slowing near the waypoint).
ENERGY_NOISE_FRACTION = 0.15
#: Noise of one leg's measured steady slip about the model.
SLIP_NOISE = 0.1
#: Prior spread of each slip correction weight.
SLIP_PRIOR_SD = 0.2
#: Width of the roughness bands of the failure model, degrees.
FAILURE_BAND_DEG = 2.5
#: How many legs the failure prior is worth in each band.
FAILURE_PRIOR_LEGS = 3.0
#: Width of the prior's logistic step, degrees, and its floor.
FAILURE_PRIOR_WIDTH_DEG = 3.0
FAILURE_PRIOR_FLOOR = 0.02
#: Prior sd of the monotone failure curve's location (its 50 % slope), degrees: the
#: physical prior knows where the rover stops climbing to about its own step's width.
FAILURE_LOCATION_SD_DEG = 3.0
#: Prior sd of the log of the curve's scale (its width, `FAILURE_PRIOR_WIDTH_DEG` at the
#: prior's centre): a factor of about 1.6 either way at one sd.
FAILURE_LOG_SCALE_SD = 0.5
#: Where the curve's location is centred without a physical prior: the steepest slope
#: there is, so the prior is the floor on any ground a rover drives.
FAILURE_NO_LIMIT_DEG = 90.0


def leg_grade(view: TerrainView, grid: Grid, start_xy_m: np.ndarray, end_xy_m: np.ndarray) -> float:
    """Mean grade of a straight leg from the orbital elevations (+ uphill); 0 without data."""
    grade = view.grade_along(grid, start_xy_m, end_xy_m)
    return grade if np.isfinite(grade) else 0.0


def max_slope_along_deg(view: TerrainView, grid: Grid, start_xy_m: np.ndarray, end_xy_m: np.ndarray) -> float:
    """Steepest orbital slope of the cells a straight leg crosses, degrees: their
    `TerrainView.rough_slope_deg`, the steep tenth of each (inf where the map has no data:
    unknown ground is not known to be safe)."""
    start, end = np.asarray(start_xy_m, dtype=np.float64), np.asarray(end_xy_m, dtype=np.float64)
    points = max(2, int(np.ceil(np.linalg.norm(end - start) / (0.5 * grid.spacing_m))) + 1)
    along = start + np.linspace(0.0, 1.0, points)[:, None] * (end - start)
    gaps = np.sum((along[:, None, :] - grid.xy_m[None, :, :]) ** 2, axis=2)  # (points, m)
    slopes = view.rough_slope_deg[np.unique(np.argmin(gaps, axis=1))]
    return float(np.max(np.where(np.isfinite(slopes), slopes, np.inf)))


@dataclass
class _Posterior:
    """A Gaussian posterior over linear weights, updated by rows (x, y) of known noise."""

    mean: np.ndarray
    precision: np.ndarray

    @classmethod
    def prior(cls, mean: np.ndarray, sd: np.ndarray) -> _Posterior:
        return cls(np.asarray(mean, dtype=np.float64), np.diag(1.0 / np.asarray(sd, dtype=np.float64) ** 2))

    def updated(self, rows: np.ndarray, targets: np.ndarray, noise_sd: np.ndarray) -> _Posterior:
        weight = 1.0 / noise_sd**2
        precision = self.precision + (rows * weight[:, None]).T @ rows
        vector = self.precision @ self.mean + rows.T @ (weight * targets)
        return _Posterior(np.linalg.solve(precision, vector), precision)


class LegCostModel:
    """Predicted energy (J) and slip of straight legs; `update` with the legs driven."""

    def __init__(self, prior: LegCostPrior | None) -> None:
        self.prior = prior
        self.legs_seen = 0
        if prior is None:
            return
        flat = float(np.interp(0.0, prior.grade, prior.energy_per_m_j))
        per_leg = max(prior.per_leg_j, 1e-6)
        self._energy_prior = _Posterior.prior([per_leg, 1.0, 0.0], [per_leg, 0.5, flat / 0.1])
        self._slip_prior = _Posterior.prior([0.0, 0.0], [SLIP_PRIOR_SD, SLIP_PRIOR_SD])
        self._energy = self._energy_prior
        self._slip = self._slip_prior

    # -- features ---------------------------------------------------------------------

    def _energy_row(self, distance_m: float, grade: float) -> np.ndarray:
        prior = self.prior
        assert prior is not None
        per_m = float(np.interp(grade, prior.grade, prior.energy_per_m_j))
        return np.array([1.0, distance_m * per_m, distance_m * max(grade, 0.0)])

    def prior_slip(self, grade: float) -> float:
        assert self.prior is not None
        return float(np.interp(grade, self.prior.grade, self.prior.slip))

    # -- learning ---------------------------------------------------------------------

    def update(self, legs: tuple[Leg, ...], view: TerrainView | None, grid: Grid) -> None:
        """Learn from every leg so far (``legs``, in order); refits from the prior each time,
        so the result depends only on the legs, never on how often it was called."""
        self.legs_seen = len(legs)
        if self.prior is None or view is None:
            return
        energy_rows, energy_targets, slip_rows, slip_targets = [], [], [], []
        for leg in legs:
            if leg.energy_j is None or leg.distance_m <= 0.0:
                continue
            grade = leg_grade(view, grid, leg.start_xy_m, leg.end_xy_m)
            row = self._energy_row(leg.distance_m, grade)
            energy_rows.append(row)
            energy_targets.append(leg.energy_j)
            if leg.slip is not None:
                slip_rows.append([1.0, max(grade, 0.0)])
                slip_targets.append(leg.slip - self.prior_slip(grade))
        self._energy, self._slip = self._energy_prior, self._slip_prior
        if energy_rows:
            rows = np.array(energy_rows)
            expected = np.maximum(rows @ self._energy_prior.mean, 1e-6)
            self._energy = self._energy_prior.updated(
                rows, np.array(energy_targets), ENERGY_NOISE_FRACTION * expected
            )
        if slip_rows:
            self._slip = self._slip_prior.updated(
                np.array(slip_rows), np.array(slip_targets), np.full(len(slip_rows), SLIP_NOISE)
            )

    # -- prediction -------------------------------------------------------------------

    def energy_j(self, distance_m: float, grade: float) -> float:
        """Predicted battery energy of a straight leg of ``distance_m`` at ``grade``, J; its
        length in metres without a prior."""
        if self.prior is None:
            return float(distance_m)
        return max(float(self._energy_row(distance_m, grade) @ self._energy.mean), 0.0)

    def prior_energy_j(self, distance_m: float, grade: float) -> float:
        """The prior's prediction (before any leg), J."""
        if self.prior is None:
            return float(distance_m)
        return max(float(self._energy_row(distance_m, grade) @ self._energy_prior.mean), 0.0)

    def slip(self, grade: float) -> float:
        """Predicted steady slip at ``grade`` (0 without a prior)."""
        if self.prior is None:
            return 0.0
        correction = float(np.array([1.0, max(grade, 0.0)]) @ self._slip.mean)
        return float(np.clip(self.prior_slip(grade) + correction, 0.0, 1.0))

    @property
    def max_grade(self) -> float:
        """The steepest grade the prior says the rover climbs (inf without a prior)."""
        return float("inf") if self.prior is None else self.prior.max_grade


class FailureModel:
    """The chance that a leg fails against the roughest ground it crosses, learned online.

    ``limit_deg``: the slope where the prior puts the chance at one half (the slope the
    rover is predicted to stop climbing at); infinite: the prior is the floor everywhere.
    """

    def __init__(self, limit_deg: float) -> None:
        self.limit_deg = limit_deg
        self._failed: dict[int, int] = {}
        self._driven: dict[int, int] = {}

    def prior(self, slope_deg: float) -> float:
        if not np.isfinite(slope_deg):
            return 1.0 - FAILURE_PRIOR_FLOOR  # no data: assume the worst
        if not np.isfinite(self.limit_deg):
            return FAILURE_PRIOR_FLOOR
        step = 1.0 / (1.0 + np.exp(-(slope_deg - self.limit_deg) / FAILURE_PRIOR_WIDTH_DEG))
        return float(FAILURE_PRIOR_FLOOR + (1.0 - 2 * FAILURE_PRIOR_FLOOR) * step)

    def update(self, roughness_deg: list[float], failed: list[bool]) -> None:
        """Learn from every leg so far: the roughness each crossed and whether it failed
        (refits from the prior, so the result depends only on the legs)."""
        self._failed, self._driven = {}, {}
        for slope, fault in zip(roughness_deg, failed, strict=True):
            band = self._band(slope)
            self._driven[band] = self._driven.get(band, 0) + 1
            self._failed[band] = self._failed.get(band, 0) + int(fault)

    def probability(self, slope_deg: float) -> float:
        """Posterior mean chance that a leg crossing ``slope_deg`` of roughness fails."""
        band = self._band(slope_deg)
        if band not in self._driven:
            return self.prior(slope_deg)
        centre = (band + 0.5) * FAILURE_BAND_DEG
        prior = self.prior(centre)
        return float(
            (FAILURE_PRIOR_LEGS * prior + self._failed[band]) / (FAILURE_PRIOR_LEGS + self._driven[band])
        )

    def posterior(self, slope_deg: float) -> tuple[float, float]:
        """The Beta(a, b) posterior of the chance that a leg crossing ``slope_deg`` of
        roughness fails, whose mean is `probability`: the prior's `FAILURE_PRIOR_LEGS`
        pseudo-legs plus the legs driven in its band (a, failures; b, legs that did not fail)."""
        band = self._band(slope_deg)
        driven = self._driven.get(band, 0)
        prior = self.prior((band + 0.5) * FAILURE_BAND_DEG) if driven else self.prior(slope_deg)
        failed = self._failed.get(band, 0)
        return FAILURE_PRIOR_LEGS * prior + failed, FAILURE_PRIOR_LEGS * (1.0 - prior) + driven - failed

    @staticmethod
    def _band(slope_deg: float) -> int:
        return int(np.floor(slope_deg / FAILURE_BAND_DEG)) if np.isfinite(slope_deg) else -1


class MonotoneFailureModel:
    """The chance that a leg fails against the roughest ground it crosses, one curve for
    all roughness, learned online from every leg.

        P(fail | r) = floor + (1 - 2 floor) / (1 + exp(-(r - location) / scale))

    with the floor and the prior's centre of `FailureModel` (``location`` at
    ``limit_deg``, the slope the rover is predicted to stop climbing at, and ``scale`` at
    `FAILURE_PRIOR_WIDTH_DEG`), a Gaussian prior of sd `FAILURE_LOCATION_SD_DEG` on the
    location and `FAILURE_LOG_SCALE_SD` on log(scale), and the legs' Bernoulli outcomes as
    likelihood. The scale is positive, so the curve rises with roughness: the regularity
    that lets SafeOpt's bound on one point speak for its neighbours (Sui, Gotovos, Burdick
    and Krause 2015, "Safe Exploration for Optimization with Gaussian Processes", ICML;
    Berkenkamp, Krause and Schoellig 2016, "Bayesian Optimization with Safety
    Constraints"), here a monotone logistic regression (Bishop 2006, "Pattern
    Recognition and Machine Learning", sec. 4.3.2, 4.4 and 4.5, with the exact posterior
    on a grid of the two parameters in place of the Laplace approximation: two parameters
    allow it, and it keeps the bound monotone in roughness). A leg driven safely at r
    reweights the curves by their chance of not failing there, which always lowers the
    bound at r and, the curves rising together, lowers it below and near r too (what the
    tests check, for this prior); a failure at r raises it at r and above.

    ``limit_deg`` infinite (no physical prior): the location is centred at
    `FAILURE_NO_LIMIT_DEG`, so the prior is the floor on any drivable ground. Ground
    without data (infinite roughness) is assumed to fail (1 - floor) and teaches nothing.
    The grid spans 5 prior sd of the location and 3 of the log-scale.
    """

    _LOCATIONS = 121
    _SCALES = 25

    def __init__(self, limit_deg: float) -> None:
        self.limit_deg = limit_deg
        centre = float(limit_deg) if np.isfinite(limit_deg) else FAILURE_NO_LIMIT_DEG
        location = centre + FAILURE_LOCATION_SD_DEG * np.linspace(-5.0, 5.0, self._LOCATIONS)
        log_scale = np.log(FAILURE_PRIOR_WIDTH_DEG) + FAILURE_LOG_SCALE_SD * np.linspace(
            -3.0, 3.0, self._SCALES
        )
        self._location = np.repeat(location, self._SCALES)  # (L * S,)
        self._scale = np.tile(np.exp(log_scale), self._LOCATIONS)
        log_prior = (
            -0.5 * ((self._location - centre) / FAILURE_LOCATION_SD_DEG) ** 2
            - 0.5 * ((np.log(self._scale) - np.log(FAILURE_PRIOR_WIDTH_DEG)) / FAILURE_LOG_SCALE_SD) ** 2
        )
        self._log_prior = log_prior
        self._weights = self._normalised(log_prior)
        self._bounds: dict[tuple[float, float], float] = {}

    @staticmethod
    def _normalised(log_weight: np.ndarray) -> np.ndarray:
        weight = np.exp(log_weight - log_weight.max())
        return weight / weight.sum()

    def curves(self, slope_deg: float) -> np.ndarray:
        """(L * S,) the chance of failing at ``slope_deg`` under each curve of the grid."""
        step = 0.5 * (1.0 + np.tanh(0.5 * (slope_deg - self._location) / self._scale))
        return FAILURE_PRIOR_FLOOR + (1.0 - 2.0 * FAILURE_PRIOR_FLOOR) * step

    def update(self, roughness_deg: list[float], failed: list[bool]) -> None:
        """Learn from every leg so far: the roughness each crossed and whether it failed
        (refits from the prior, so the result depends only on the legs)."""
        log_posterior = self._log_prior.copy()
        for slope, fault in zip(roughness_deg, failed, strict=True):
            if np.isfinite(slope):
                chance = self.curves(float(slope))
                log_posterior += np.log(chance if fault else 1.0 - chance)
        self._weights = self._normalised(log_posterior)
        self._bounds = {}

    def probability(self, slope_deg: float) -> float:
        """Posterior mean chance that a leg crossing ``slope_deg`` of roughness fails."""
        if not np.isfinite(slope_deg):
            return 1.0 - FAILURE_PRIOR_FLOOR
        return float(self._weights @ self.curves(slope_deg))

    def upper_bound(self, slope_deg: float, confidence: float) -> float:
        """The one-sided upper quantile of the posterior chance of failing at ``slope_deg``,
        at level Phi(``confidence``) (the mean + ``confidence`` sd of a Gaussian): the least
        chance with at least that much posterior mass at or below it. 1 where the map has
        no data. Rises with roughness, as every curve does."""
        if not np.isfinite(slope_deg):
            return 1.0
        key = (float(slope_deg), float(confidence))
        if key not in self._bounds:
            level = 0.5 * (1.0 + math.erf(confidence / math.sqrt(2.0)))
            chance = self.curves(float(slope_deg))
            order = np.argsort(chance, kind="stable")
            mass = np.cumsum(self._weights[order])
            at = min(int(np.searchsorted(mass, level * mass[-1] - 1e-12)), len(order) - 1)
            self._bounds[key] = float(chance[order[at]])
        return self._bounds[key]
