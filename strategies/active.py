"""The paper's constrained active learner (Eqs. 5-7).

Inside the prediction horizon, find the cell of largest model variance r_Vmax; then step
to the unsampled 8-neighbour closest to it. Before the first model fit the data set is
seeded by a random walk over unsampled 8-neighbours.
"""

from __future__ import annotations

import numpy as np

from strategies.base import NEIGHBOUR_RADIUS_CELLS, Grid, Observation, Strategy, StrategyError
from strategies.science_blind import nearest_unsampled

__all__ = ["ActiveLearner", "HORIZON_RADIUS_CELLS", "lattice_distance", "nearest_ring", "open_neighbours"]

#: Prediction horizon radius in cells: nearest neighbour r_NN, local 3 r_NN, global.
HORIZON_RADIUS_CELLS: dict[str, float] = {
    "nn": NEIGHBOUR_RADIUS_CELLS,
    "local": 3 * NEIGHBOUR_RADIUS_CELLS,
    "global": float("inf"),
}


def lattice_distance(grid: Grid, here: int) -> np.ndarray:
    """(m,) distance of every cell from cell ``here``, in lattice cells."""
    return np.hypot(*(grid.cells - grid.cells[here]).T.astype(np.float64))


def open_neighbours(free: np.ndarray, cell_distance: np.ndarray) -> np.ndarray:
    """(m,) bool: the ``free`` 8-neighbours (within r_NN) of the cell ``cell_distance`` is from."""
    return free & (cell_distance > 0) & (cell_distance <= NEIGHBOUR_RADIUS_CELLS + 1e-9)


def nearest_ring(observation: Observation, free: np.ndarray, cell_distance: np.ndarray) -> np.ndarray:
    """(m,) bool: the ``free`` cells as near as the nearest unsampled one, where no
    neighbour is open."""
    return free & np.isclose(cell_distance, cell_distance[nearest_unsampled(observation)])


class ActiveLearner(Strategy):
    """Variance-seeking steps of one cell (movement horizon 1 Δr).

    Options:
        horizon: ``"nn"``, ``"local"`` or ``"global"`` prediction horizon.

    Where no unsampled cell lies inside the horizon, the horizon widens to the whole grid;
    where every 8-neighbour has been sampled, the candidates are the nearest unsampled
    cells instead. Distances are counted in lattice cells from the cell the rover is in,
    so a rover that stopped off-centre plans from where it really is.
    """

    def __init__(self, *, horizon: str = "local") -> None:
        if horizon not in HORIZON_RADIUS_CELLS:
            raise StrategyError(
                f"unknown horizon {horizon!r}; expected one of {', '.join(HORIZON_RADIUS_CELLS)}"
            )
        self.horizon = horizon

    def propose(self, observation: Observation) -> tuple[float, float]:
        grid = observation.grid
        # Cells the rover failed to reach are avoided, unless nothing else is left.
        free = observation.candidate_mask()
        here = grid.nearest(observation.position_xy_m)
        if observation.step == 0 and free[here]:
            return self._xy(here)
        cell_distance = lattice_distance(grid, here)
        neighbours = open_neighbours(free, cell_distance)
        if not neighbours.any():
            neighbours = nearest_ring(observation, free, cell_distance)
        candidates = np.flatnonzero(neighbours)
        if observation.variance is None:
            return self._xy(int(self.rng.choice(candidates)))
        in_horizon = free & (cell_distance <= HORIZON_RADIUS_CELLS[self.horizon] + 1e-9)
        if not in_horizon.any():
            in_horizon = free
        pool = np.flatnonzero(in_horizon)
        target = pool[int(np.argmax(observation.variance[pool]))]
        gap = np.hypot(*(grid.cells[candidates] - grid.cells[target]).T.astype(np.float64))
        return self._xy(int(candidates[int(np.argmin(gap))]))

    def _xy(self, cell: int) -> tuple[float, float]:
        x, y = self.grid.xy_m[cell]
        return float(x), float(y)

    def options(self) -> dict[str, object]:
        return {"horizon": self.horizon}
