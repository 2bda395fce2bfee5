"""Science-blind paths: snake (boustrophedon) and spiral, sampling every d-th cell, and a
lawnmower sized to the budget.

Snake and spiral walk a fixed path through every lattice cell and sample every
``stride``-th cell along it (the paper's d_sample: 2 cells on the parabola and lunar
swaths, 4 on Townsend). A stride-4 path through 21x21 cells holds only 111 samples, fewer
than the paper's 220, so when a pass ends the path is walked again, reversed, through the
cells it skipped (offsets 0, 2, 1, 3 for stride 4), never sampling a cell twice.

The lawnmower walks the snake over a sub-lattice of rows and columns spaced evenly from
the first to the last, with the spacing chosen at its first proposal so that the whole
pattern, its legs and its measurements, fits what the budget can pay for.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from strategies.base import Grid, Observation, Strategy, StrategyError, check_number
from strategies.costs import LegCostModel, leg_grade

__all__ = [
    "LAWNMOWER_RESERVE_FRACTION",
    "Lawnmower",
    "LawnmowerPlan",
    "Snake",
    "Spiral",
    "evenly_spaced",
    "snake_path",
    "spiral_path",
    "stride_schedule",
]

#: The share of each budget the lawnmower plans to leave unspent: what its plan does not
#: price (the learner's computing and the hotel load meanwhile, 6-9 % of a 1 MJ battery
#: with the BNN; turns, slip and detours that lengthen a leg; the run's own reserve of one
#: measurement and braking), so that the pattern reaches its last row.
LAWNMOWER_RESERVE_FRACTION = 0.2


def snake_path(rows: int, cols: int) -> list[tuple[int, int]]:
    """Boustrophedon over the lattice from the south-west corner: east, north, west, ..."""
    path = []
    for r in range(rows):
        columns = range(cols) if r % 2 == 0 else range(cols - 1, -1, -1)
        path.extend((r, c) for c in columns)
    return path


def spiral_path(rows: int, cols: int) -> list[tuple[int, int]]:
    """Spiral from the centre outwards: the rings walked outside-in, then reversed."""
    path: list[tuple[int, int]] = []
    top, bottom, left, right = 0, rows - 1, 0, cols - 1
    while top <= bottom and left <= right:
        path.extend((top, c) for c in range(left, right + 1))
        path.extend((r, right) for r in range(top + 1, bottom + 1))
        if top < bottom:
            path.extend((bottom, c) for c in range(right - 1, left - 1, -1))
        if left < right:
            path.extend((r, left) for r in range(bottom - 1, top, -1))
        top, bottom, left, right = top + 1, bottom - 1, left + 1, right - 1
    return path[::-1]


def _van_der_corput(k: int) -> float:
    value, denominator = 0.0, 1.0
    while k:
        denominator *= 2
        k, bit = divmod(k, 2)
        value += bit / denominator
    return value


def stride_schedule(length: int, stride: int) -> list[int]:
    """Positions along a path of ``length`` cells: every ``stride``-th, pass after pass.

    Pass k starts at the k-th offset in van der Corput order (0, 2, 1, 3 for stride 4),
    so each new pass fills the widest remaining gaps, and alternates direction so that the
    rover does not jump back to the path's start. Every position appears exactly once.
    """
    offsets = sorted(range(stride), key=_van_der_corput)
    schedule: list[int] = []
    for k, offset in enumerate(offsets):
        positions = list(range(offset, length, stride))
        schedule.extend(positions if k % 2 == 0 else positions[::-1])
    return schedule


class _PathStrategy(Strategy):
    """Follows a precomputed order of cells; falls back to the nearest unsampled cell."""

    def __init__(self, *, stride: int = 2) -> None:
        if isinstance(stride, bool) or int(stride) != stride or stride < 1:
            raise StrategyError(f"stride must be a whole number of cells >= 1, got {stride!r}")
        self.stride = int(stride)

    def _path(self, rows: int, cols: int) -> list[tuple[int, int]]:
        raise NotImplementedError

    def reset(self, grid: Grid, start_xy_m: np.ndarray, rng: np.random.Generator) -> None:
        super().reset(grid, start_xy_m, rng)
        self._order: list[int] | None = None
        self._next = 0

    def _cell_order(self, observation: Observation) -> list[int]:
        """The planning cells to sample, in order; built at the first proposal, from what
        the first observation says (a path that is sized to the budget needs it)."""
        lookup = self.grid.index_of_cells()
        path = [lookup[cell] for cell in self._path(*self.grid.shape) if cell in lookup]
        return [path[p] for p in stride_schedule(len(path), self.stride)]

    def propose(self, observation: Observation) -> tuple[float, float]:
        if self._order is None:
            self._order = self._cell_order(observation)
        # Each path cell is proposed once: one the rover could not reach is not retried.
        open_cells = observation.open_mask
        while self._next < len(self._order) and not open_cells[self._order[self._next]]:
            self._next += 1
        if self._next < len(self._order):
            cell = self._order[self._next]
            self._next += 1
        else:
            cell = nearest_unsampled(observation)
        x, y = self.grid.xy_m[cell]
        return float(x), float(y)

    def options(self) -> dict[str, object]:
        return {"stride": self.stride}


class Snake(_PathStrategy):
    """Boustrophedon rows from the south-west corner, sampling every ``stride``-th cell."""

    def _path(self, rows: int, cols: int) -> list[tuple[int, int]]:
        return snake_path(rows, cols)


class Spiral(_PathStrategy):
    """Spiral from the centre outwards, sampling every ``stride``-th cell."""

    def _path(self, rows: int, cols: int) -> list[tuple[int, int]]:
        return spiral_path(rows, cols)


def evenly_spaced(first: int, last: int, count: int) -> tuple[int, ...]:
    """``count`` whole lattice indices from ``first`` to ``last``, both included (one:
    ``first``), as evenly spaced as whole cells allow."""
    if count <= 1 or first == last:
        return (first,)
    return tuple(int(v) for v in np.unique(np.round(np.linspace(first, last, count))))


@dataclass(frozen=True)
class LawnmowerPlan:
    """The pattern a `Lawnmower` chose at its first proposal.

    Attributes:
        rows: the lattice rows it drives along, south to north, first and last included.
        columns: the lattice columns it samples at along each row, west to east.
        row_spacing_m: mean spacing of its rows, metres (0 with one row).
        sample_spacing_m: mean spacing of its samples along a row, metres (0 with one column).
        cells: (n,) the planning cells it samples, in order (lattice points without data
            are left out).
        distance_m: the straight legs from the rover's start through every cell, metres.
        energy_j: the cost prior's energy of those legs (at the orbital grade along each;
            level where there is no map) and of the measurements, J; None without a prior.
        fits: whether the pattern fits every budget less the reserve (and the sample
            count); False: none does, and this is the sparsest, which still covers the
            first and last rows and goes as far as the budget lets it.
    """

    rows: tuple[int, ...]
    columns: tuple[int, ...]
    row_spacing_m: float
    sample_spacing_m: float
    cells: tuple[int, ...]
    distance_m: float
    energy_j: float | None
    fits: bool


class Lawnmower(_PathStrategy):
    """Boustrophedon rows, their spacing and the samples' spacing along them chosen so that
    the whole pattern and its measurements fit what the budget can pay for.

    At the first proposal it plans (`plan_for`): over every pattern of ``n`` rows and
    ``k`` columns, each spaced evenly from the grid's first to its last, walked as the
    snake walks the lattice (from whichever corner is cheapest to reach), it takes the
    densest (the smallest diagonal of its rectangle of samples) whose predicted cost fits
    every budget left after holding back ``reserve_fraction`` of it:

    - an energy budget (physics mode): each leg priced by the cost prior
      (`strategies.base.LegCostPrior`: its per-leg energy and its energy per metre at the
      leg's grade on the orbital map, level without one) and each sample by its
      measurement;
    - a distance budget: the straight legs' length (samples along a row cost no distance,
      so a distance budget alone samples every cell of the rows it drives);
    - ``max_samples``: the pattern holds no more cells than that.

    A time budget is not planned for. With none of these it samples every ``stride``-th
    row and column (the terrain's science-blind stride, which the run offers; 1 without).
    Once the pattern is done it takes the nearest unsampled cell, as the snake does.

    Options:
        stride: spacing in cells when nothing limits the pattern (whole number >= 1).
        reserve_fraction: the share of each budget left out of the plan (default
            `LAWNMOWER_RESERVE_FRACTION`, 0.2), in [0, 1).
        max_samples: the most samples the run takes, or None (not known).
    """

    def __init__(
        self,
        *,
        stride: int = 1,
        reserve_fraction: float = LAWNMOWER_RESERVE_FRACTION,
        max_samples: int | None = None,
    ) -> None:
        super().__init__(stride=stride)
        fraction = check_number("reserve_fraction", reserve_fraction, low=0.0, high=1.0, high_open=True)
        if max_samples is not None and (
            not isinstance(max_samples, (int, float, np.integer, np.floating))
            or isinstance(max_samples, bool)
            or not float(max_samples).is_integer()
            or max_samples < 1
        ):
            raise StrategyError(f"max_samples must be a whole number >= 1 or None, got {max_samples!r}")
        self.reserve_fraction = fraction
        self.max_samples = None if max_samples is None else int(max_samples)
        self.plan: LawnmowerPlan | None = None

    def options(self) -> dict[str, object]:
        return {
            "stride": self.stride,
            "reserve_fraction": self.reserve_fraction,
            "max_samples": self.max_samples,
        }

    def reset(self, grid: Grid, start_xy_m: np.ndarray, rng: np.random.Generator) -> None:
        super().reset(grid, start_xy_m, rng)
        self.plan = None

    def _cell_order(self, observation: Observation) -> list[int]:
        self.plan = self.plan_for(observation)
        return list(self.plan.cells)

    def plan_for(self, observation: Observation) -> LawnmowerPlan:
        """The pattern for a run that starts from ``observation`` (its grid, the rover's
        position, the budget left, the cost prior and the orbital map)."""
        grid = observation.grid
        first_row, first_col = (int(v) for v in grid.cells.min(axis=0))
        last_row, last_col = (int(v) for v in grid.cells.max(axis=0))
        row_count, col_count = last_row - first_row + 1, last_col - first_col + 1
        budget, prior = observation.budget_left, observation.cost_prior
        keep = 1.0 - self.reserve_fraction
        energy_cap = None if budget.energy_j is None or prior is None else keep * budget.energy_j
        distance_cap = None if budget.distance_m is None else keep * budget.distance_m
        pricing = _PatternPricing(observation)

        def pattern(rows: int, cols: int, *, exact: bool = False) -> LawnmowerPlan:
            row_set = evenly_spaced(first_row, last_row, rows)
            col_set = evenly_spaced(first_col, last_col, cols)
            cells, distance_m, energy_j = pricing.cheapest_walk(
                row_set, col_set, by_energy=energy_cap is not None, cap_j=None if exact else energy_cap
            )
            fits = (
                (energy_cap is None or (energy_j is not None and energy_j <= energy_cap))
                and (distance_cap is None or distance_m <= distance_cap)
                and (self.max_samples is None or len(cells) <= self.max_samples)
            )
            return LawnmowerPlan(
                rows=row_set,
                columns=col_set,
                row_spacing_m=_mean_spacing(row_set) * grid.spacing_m,
                sample_spacing_m=_mean_spacing(col_set) * grid.spacing_m,
                cells=cells,
                distance_m=distance_m,
                energy_j=energy_j,
                fits=fits,
            )

        if energy_cap is None and distance_cap is None and self.max_samples is None:
            return pattern(
                math.ceil((row_count - 1) / self.stride) + 1, math.ceil((col_count - 1) / self.stride) + 1
            )
        # Densest first: the diagonal of the rectangle between neighbouring samples, cells.
        fewest_rows, fewest_cols = min(2, row_count), min(2, col_count)
        counts = [
            (rows, cols)
            for rows in range(fewest_rows, row_count + 1)
            for cols in range(fewest_cols, col_count + 1)
        ]

        def diagonal(count: tuple[int, int]) -> float:
            rows, cols = count
            row_gap = (row_count - 1) / (rows - 1) if rows > 1 else 0.0
            col_gap = (col_count - 1) / (cols - 1) if cols > 1 else 0.0
            return round(math.hypot(row_gap, col_gap), 9)

        counts.sort(key=diagonal)
        for _, group in itertools.groupby(counts, key=diagonal):
            fitting = [plan for plan in (pattern(*count) for count in group) if plan.fits]
            if fitting:
                return min(fitting, key=lambda plan: (plan.energy_j or 0.0, plan.distance_m, len(plan.cells)))
        return pattern(fewest_rows, fewest_cols, exact=True)


def _mean_spacing(indices: tuple[int, ...]) -> float:
    return (indices[-1] - indices[0]) / (len(indices) - 1) if len(indices) > 1 else 0.0


class _PatternPricing:
    """Prices walks over sub-lattices of one observation's grid from its rover's position:
    straight legs' length, and their energy by the cost prior (legs memoised by their ends)."""

    def __init__(self, observation: Observation) -> None:
        self.grid = observation.grid
        self.lookup = self.grid.index_of_cells()
        self.start_xy_m = np.asarray(observation.position_xy_m, dtype=np.float64)
        self.view = observation.terrain
        prior = observation.cost_prior
        self.costs = None if prior is None else LegCostModel(prior)
        self.per_sample_j = 0.0 if prior is None else prior.per_sample_j
        # No leg costs less than its overhead and its length at the table's cheapest grade.
        self._least_leg_j = 0.0 if prior is None else prior.per_leg_j
        self._least_per_m_j = 0.0 if prior is None else float(np.min(prior.energy_per_m_j))
        self._leg_j: dict[tuple[int, int], float] = {}

    def _xy(self, cell: int) -> np.ndarray:
        return self.start_xy_m if cell < 0 else self.grid.xy_m[cell]

    def _leg_energy_j(self, start: int, end: int) -> float:
        """The prior's energy of the straight leg between two cells (-1: the start), J."""
        key = (start, end)
        if key not in self._leg_j:
            assert self.costs is not None
            a, b = self._xy(start), self._xy(end)
            grade = 0.0 if self.view is None else leg_grade(self.view, self.grid, a, b)
            self._leg_j[key] = self.costs.prior_energy_j(float(np.linalg.norm(b - a)), grade)
        return self._leg_j[key]

    def price(self, cells: list[int], *, cap_j: float | None = None) -> tuple[float, float | None]:
        """The distance (m) and energy (J; None without a prior) of sampling ``cells`` in
        order from the start. ``cap_j``: where even the least the legs could cost exceeds
        it, that bound is given instead of the energy (saves pricing every leg of
        patterns that cannot fit)."""
        if not cells:
            return 0.0, 0.0 if self.costs is not None else None
        xy = np.vstack([self.start_xy_m, self.grid.xy_m[cells]])
        distance_m = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
        if self.costs is None:
            return distance_m, None
        least_j = (self._least_leg_j + self.per_sample_j) * len(cells) + self._least_per_m_j * distance_m
        if cap_j is not None and least_j > cap_j:
            return distance_m, least_j
        ends = [-1, *cells]
        energy_j = sum(self._leg_energy_j(a, b) for a, b in itertools.pairwise(ends))
        return distance_m, energy_j + self.per_sample_j * len(cells)

    def cheapest_walk(
        self, rows: tuple[int, ...], cols: tuple[int, ...], *, by_energy: bool, cap_j: float | None = None
    ) -> tuple[tuple[int, ...], float, float | None]:
        """The snake over the sub-lattice ``rows`` x ``cols`` (lattice indices), started
        from whichever of its four corners makes it cheapest (by energy, else distance):
        its cells with data, in order, and their distance (m) and energy (J or None; with
        ``cap_j``, a lower bound above it where the walk cannot fit it: see `price`)."""
        walk = snake_path(len(rows), len(cols))
        best: tuple[tuple[int, ...], float, float | None] | None = None
        for mirrored, reverse in itertools.product((False, True), repeat=2):
            order = walk[::-1] if reverse else walk
            lattice = [(rows[i], cols[len(cols) - 1 - j] if mirrored else cols[j]) for i, j in order]
            cells = [self.lookup[point] for point in lattice if point in self.lookup]
            distance_m, energy_j = self.price(cells, cap_j=cap_j)
            if best is None or (energy_j if by_energy else distance_m) < (best[2] if by_energy else best[1]):
                best = (tuple(cells), distance_m, energy_j)
        assert best is not None
        return best


def nearest_unsampled(observation: Observation) -> int:
    """The open cell (unsampled, not found unreachable) nearest to the rover.

    Falls back to unsampled cells if every open cell is gone; lowest index on ties.

    Raises:
        StrategyError: every cell has been sampled.
    """
    grid = observation.grid
    free = np.flatnonzero(observation.open_mask)
    if free.size == 0:
        free = np.flatnonzero(~observation.sampled_mask)
    if free.size == 0:
        raise StrategyError("every planning cell has been sampled; ask for fewer samples")
    distance = np.sum((grid.xy_m[free] - observation.position_xy_m) ** 2, axis=1)
    return int(free[np.argmin(distance)])
