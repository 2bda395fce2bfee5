"""The strategy contract: where should the rover sample next?

A strategy sees the world only through a `Grid` and an `Observation`: the planning grid,
where the rover is, what it has sampled, and the model's mean and variance on the grid. It
never sees the model, the terrain or the physics.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

__all__ = ["Grid", "Observation", "Strategy", "StrategyError", "NEIGHBOUR_RADIUS_CELLS"]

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


class Strategy(ABC):
    """Chooses waypoints. ``reset`` once per run, then ``propose`` once per sample.

    The first proposal is the first sample's location. Strategies take their options as
    keyword arguments; all randomness comes from the generator given to ``reset``.
    """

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
