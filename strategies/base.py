"""The strategy contract: where should the rover sample next?

A strategy sees the world only through a `Grid` and an `Observation`: the planning grid,
where the rover is, what it has sampled, the model's mean and variance on the grid, the
terrain as an orbiter maps it (elevation, slope and aspect on the grid; never the science),
what every leg so far cost, the budget left, and a physical prior of what legs cost on
this rover and soil. It never sees the model, the true science, or the physics itself.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = [
    "BudgetLeft",
    "FailureCost",
    "Grid",
    "Leg",
    "LegCostPrior",
    "NEIGHBOUR_RADIUS_CELLS",
    "Observation",
    "Strategy",
    "StrategyError",
    "TerrainView",
    "check_count",
    "check_number",
]

#: The paper's nearest-neighbour radius r_NN = sqrt(3) * Δr: the 8-connected neighbours
#: (at 1 and sqrt(2) cells) lie inside it, cells two steps away do not.
NEIGHBOUR_RADIUS_CELLS = float(np.sqrt(3.0))


class StrategyError(ValueError):
    """A strategy was given options it cannot accept (a user mistake)."""


@dataclass(frozen=True)
class Grid:
    """The planning grid.

    Attributes:
        xy_m: (m, 2) cell positions, metres. Cells without data are absent.
        cells: (m, 2) int (row, col) lattice index of each cell; row 0 is the south edge.
        shape: (rows, cols) of the full lattice.
        spacing_m: lattice spacing Δr, metres.
    """

    xy_m: np.ndarray
    cells: np.ndarray
    shape: tuple[int, int]
    spacing_m: float

    @property
    def size(self) -> int:
        return int(self.xy_m.shape[0])

    def nearest(self, xy: np.ndarray) -> int:
        """Index of the cell nearest to a (2,) position (lowest index on ties)."""
        return int(np.argmin(np.sum((self.xy_m - np.asarray(xy, dtype=np.float64)) ** 2, axis=1)))

    def index_of_cells(self) -> dict[tuple[int, int], int]:
        """Map (row, col) -> cell index, for lattice walks."""
        return {(int(r), int(c)): i for i, (r, c) in enumerate(self.cells)}


@dataclass(frozen=True)
class TerrainView:
    """The terrain as known from orbit, on the planning grid (no science).

    Attributes:
        elevation_m: (m,) ground height at each cell, metres; NaN where the map has no data.
        slope_deg: (m,) slope at each cell over one grid spacing, degrees (0 = level); NaN
            where the map has no data.
        aspect_deg: (m,) the compass direction the slope faces (downhill), degrees
            clockwise from north (+y): 0 north, 90 east; 0 on level cells; NaN without data.
        rough_slope_deg: (m,) how steep the steepest tenth of each cell is: the 90th
            percentile of the map's own slopes (at its pixel spacing) within the cell's
            square, degrees. Small craters and scarps that the cell-scale slope averages
            away show here; NaN without data.
    """

    elevation_m: np.ndarray
    slope_deg: np.ndarray
    aspect_deg: np.ndarray
    rough_slope_deg: np.ndarray

    def height_at(self, grid: Grid, xy_m: np.ndarray) -> float:
        """Height at a (2,) point, metres: the nearest cell's, carried to the point along
        that cell's slope (exact on a plane); NaN where the map has no data."""
        cell = grid.nearest(xy_m)
        steepness = np.tan(np.radians(self.slope_deg[cell]))
        aspect = np.radians(self.aspect_deg[cell])
        uphill = -steepness * np.array([np.sin(aspect), np.cos(aspect)])  # d z / d (x, y)
        return float(self.elevation_m[cell] + uphill @ (np.asarray(xy_m, dtype=np.float64) - grid.xy_m[cell]))

    def grade_along(self, grid: Grid, start_xy_m: np.ndarray, end_xy_m: np.ndarray) -> float:
        """Mean grade (rise over run, + uphill) of the straight line between two points
        (`height_at` at both ends); 0 for a leg of no length, NaN where the map has no data."""
        run_m = float(np.hypot(*(np.asarray(end_xy_m) - np.asarray(start_xy_m))))
        if run_m < 1e-9:
            return 0.0
        return (self.height_at(grid, end_xy_m) - self.height_at(grid, start_xy_m)) / run_m


@dataclass(frozen=True)
class Leg:
    """What the leg to one sample cost (the record of every sample so far).

    Attributes:
        start_xy_m, end_xy_m: (2,) where the leg began and where the rover stopped, metres.
        planned_distance_m: straight line from the start to the proposed waypoint, metres.
        distance_m: distance driven (physics: the chassis's path; grid: the straight line).
        energy_j: what the battery paid for the leg (drive and hotel load while driving,
            J); None in grid mode.
        time_s: driving time of the leg, s; None in grid mode.
        slip: the lab's driving slip over the leg's steady driving in which the wheels
            pushed (fraction; a descent's braking skid is not in it); None without any.
        sinkage_m: mean wheel sinkage while driving, metres; None in grid mode.
        fault: None, or how the leg failed (``stuck``, ``timeout``, ``tip_over``,
            ``unstable``).
        reached: whether the rover reached the waypoint.
    """

    start_xy_m: np.ndarray
    end_xy_m: np.ndarray
    planned_distance_m: float
    distance_m: float
    energy_j: float | None
    time_s: float | None
    slip: float | None
    sinkage_m: float | None
    fault: str | None
    reached: bool


@dataclass(frozen=True)
class BudgetLeft:
    """What is left of the run's budgets; None where there is no budget of that kind.

    Attributes:
        energy_j: battery energy, J.
        time_s: mission time (driving, measuring and computing), s.
        distance_m: distance to drive, metres.
    """

    energy_j: float | None = None
    time_s: float | None = None
    distance_m: float | None = None


@dataclass(frozen=True)
class FailureCost:
    """What a failed leg costs the mission beyond the leg itself: the mission's rules,
    which the planner knows before it drives.

    Attributes:
        extraction_s: mission time lost to a failed leg (a stuck rover's extraction, a
            tipped one's recovery), s; 0: a failure costs only what the leg spent.
        extraction_j: the battery energy of that time (the hotel load over it), J; 0 in
            grid mode.
        tip_over_ends_run: a tip-over ends the mission.
    """

    extraction_s: float = 0.0
    extraction_j: float = 0.0
    tip_over_ends_run: bool = False


@dataclass(frozen=True)
class LegCostPrior:
    """What a leg is expected to cost on this rover and soil before any leg is driven:
    tabulated against the grade along the leg (physics mode; grid mode has none).

    Attributes:
        grade: (k,) increasing grades (rise over run; negative downhill) of the table.
        energy_per_m_j: (k,) battery energy per metre driven at each grade, J/m (drive
            through the motors' efficiency, and the hotel load over the time it takes).
        slip: (k,) steady slip at each grade (fraction; 1 where the rover cannot climb).
        time_per_m_s: (k,) driving time per metre at each grade, s/m.
        per_leg_j: energy every leg costs however short (turning and coming to rest), J.
        per_sample_j: energy every sample costs besides its leg (measuring; the learner's
            computing is the model's and comes on top), J.
        max_grade: the steepest grade the rover is predicted to climb.
    """

    grade: np.ndarray
    energy_per_m_j: np.ndarray
    slip: np.ndarray
    time_per_m_s: np.ndarray
    per_leg_j: float
    per_sample_j: float
    max_grade: float


@dataclass(frozen=True)
class Observation:
    """What a strategy sees before choosing sample number ``step`` (0-based).

    Attributes:
        grid: the planning grid.
        step: how many samples have been taken so far.
        position_xy_m: (2,) where the rover is now, metres.
        sampled_xy_m: (n, 2) where each sample so far was measured, metres.
        planned_xy_m: (n, 2) the waypoint proposed for each sample so far, metres.
        sampled_values: (n,) measured values (with noise).
        sampled_cells: (n,) int planning cell of each sample.
        mean: (m,) model mean on the grid, or None before the first fit (seeding).
        variance: (m,) model variance on the grid, or None before the first fit.
        unreached: indices (into the samples) of proposed waypoints that the rover did not
            reach; always empty when the rover moves on the grid.
        terrain: the terrain as known from orbit on the grid (`TerrainView`), or None
            where the run gives none.
        legs: one `Leg` per sample so far, in order.
        budget_left: what is left of the run's budgets (`BudgetLeft`; all None without
            budgets).
        cost_prior: what legs are expected to cost on this rover and soil
            (`LegCostPrior`), or None (grid mode).
        failure_cost: what a failed leg costs beyond itself (`FailureCost`).
        covariance: (m, m) the model's joint predictive covariance on the grid (diagonal:
            ``variance``), only for a strategy that asks for it (its class attribute
            ``wants_covariance``) and a model that can give it; else None.
        noise_variance: the variance of the measurement noise (a run setting, the
            instrument's stated noise), in the science's units squared; None where the run
            does not say.
    """

    grid: Grid
    step: int
    position_xy_m: np.ndarray
    sampled_xy_m: np.ndarray
    planned_xy_m: np.ndarray
    sampled_values: np.ndarray
    sampled_cells: np.ndarray
    mean: np.ndarray | None
    variance: np.ndarray | None
    unreached: tuple[int, ...] = ()
    terrain: TerrainView | None = None
    legs: tuple[Leg, ...] = ()
    budget_left: BudgetLeft = BudgetLeft()
    cost_prior: LegCostPrior | None = None
    failure_cost: FailureCost = FailureCost()
    covariance: np.ndarray | None = None
    noise_variance: float | None = None

    @property
    def sampled_mask(self) -> np.ndarray:
        """(m,) bool: True for cells already sampled."""
        mask = np.zeros(self.grid.size, dtype=bool)
        mask[self.sampled_cells] = True
        return mask

    @property
    def blocked_mask(self) -> np.ndarray:
        """(m,) bool: True for cells proposed earlier that the rover could not reach."""
        mask = np.zeros(self.grid.size, dtype=bool)
        for index in self.unreached:
            mask[self.grid.nearest(self.planned_xy_m[index])] = True
        return mask & ~self.sampled_mask

    @property
    def open_mask(self) -> np.ndarray:
        """(m,) bool: cells neither sampled nor found unreachable."""
        return ~self.sampled_mask & ~self.blocked_mask

    def candidate_mask(self) -> np.ndarray:
        """(m,) bool: the cells a strategy may propose: the open ones (`open_mask`), or,
        once none is left, every unsampled cell (an unreachable one may be tried again).

        Raises:
            StrategyError: every planning cell has been sampled.
        """
        free = self.open_mask
        if not free.any():
            free = ~self.sampled_mask
        if not free.any():
            raise StrategyError("every planning cell has been sampled; ask for fewer samples")
        return free


class Strategy(ABC):
    """Chooses waypoints. ``reset`` once per run, then ``propose`` once per sample.

    The first proposal is the first sample's location. Strategies take their options as
    keyword arguments; all randomness comes from the generator given to ``reset``.

    A strategy whose class sets ``wants_covariance = True`` gets the model's joint
    covariance on the grid in `Observation.covariance` (where the model can give it); the
    others do not pay for it.
    """

    #: Whether `Observation.covariance` should be computed for this strategy.
    wants_covariance: ClassVar[bool] = False

    def reset(self, grid: Grid, start_xy_m: np.ndarray, rng: np.random.Generator) -> None:
        """Start a run on ``grid`` with the rover at ``start_xy_m`` (2,)."""
        self.grid = grid
        self.start_xy_m = np.asarray(start_xy_m, dtype=np.float64)
        self.rng = rng

    @abstractmethod
    def propose(self, observation: Observation) -> tuple[float, float]:
        """The next waypoint (x, y) in metres."""

    def options(self) -> dict[str, object]:
        """The options that define this strategy, for run records."""
        return {}


def check_number(
    name: str,
    value: object,
    *,
    low: float,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``value`` as a float within [low, high] (``low_open``/``high_open`` exclude a bound;
    an unbounded ``high`` admits infinity unless it is open), else a `StrategyError` that
    names the option, the accepted range and the value."""
    if math.isinf(high):
        accepted = f"{'a finite number' if high_open else 'a number'} {'>' if low_open else '>='} {low:g}"
    else:
        accepted = f"a number in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    wrong = StrategyError(f"{name} must be {accepted}, got {value!r}")
    if isinstance(value, bool):
        raise wrong
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise wrong from None
    below = number <= low if low_open else number < low
    above = number >= high if high_open else number > high
    if math.isnan(number) or below or above:
        raise wrong
    return number


def check_count(name: str, value: object, *, low: int) -> int:
    """``value`` as a whole number >= ``low``, else a `StrategyError` naming it."""
    wrong = StrategyError(f"{name} must be a whole number >= {low}, got {value!r}")
    if isinstance(value, bool):
        raise wrong
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise wrong from None
    if not math.isfinite(number) or number != int(number) or number < low:
        raise wrong
    return int(number)
