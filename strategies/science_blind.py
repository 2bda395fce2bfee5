"""Science-blind paths: snake (boustrophedon) and spiral, sampling every d-th cell.

Both walk a fixed path through every lattice cell and sample every ``stride``-th cell
along it (the paper's d_sample: 2 cells on the parabola and lunar swaths, 4 on Townsend).
A stride-4 path through 21x21 cells holds only 111 samples, fewer than the paper's 220,
so when a pass ends the path is walked again, reversed, through the cells it skipped
(offsets 0, 2, 1, 3 for stride 4), never sampling a cell twice.
"""

from __future__ import annotations

import numpy as np

from strategies.base import Grid, Observation, Strategy, StrategyError

__all__ = ["Snake", "Spiral", "snake_path", "spiral_path", "stride_schedule"]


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
        lookup = grid.index_of_cells()
        path = [lookup[cell] for cell in self._path(*grid.shape) if cell in lookup]
        self._order = [path[p] for p in stride_schedule(len(path), self.stride)]
        self._next = 0

    def propose(self, observation: Observation) -> tuple[float, float]:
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
