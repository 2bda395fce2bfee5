"""Learners that pay for what they drive.

- `VariancePerCost`: the baseline of the paper's follow-up (Akins, Mertens and Zhu 2024,
  "Cost-Aware Query Policies in Active Learning for Efficient Autonomous Robotic
  Exploration", arXiv:2411.00137, its Eq. 5): the next sample is the unsampled cell of
  largest variance divided by the cost of getting there. There the cost was the distance
  from the rover; here it is the predicted battery energy of the leg and its measurement
  (`strategies.costs.LegCostModel`, the physical prior corrected by the legs driven), or
  the distance in grid mode. No risk model.
- `CostAware`: the expected reduction of uncertainty per unit of expected cost, and it
  refuses legs whose predicted risk is too high: a chance of failing (learned from the
  legs so far against the roughest ground each crossed, from a prior at the slope the
  rover stops climbing at) above ``risk_limit``, a predicted slip above ``slip_limit``,
  the place where a leg failed before, or a leg the budget left cannot pay for. With
  ``risk_model=False`` only the last refusal stays (the ablation of its risk model).

Both leg straight to the chosen cell, within their ``horizon`` (`VariancePerCost` anywhere,
as the follow-up; `CostAware` among the 8-neighbours, as the paper's constrained learner,
by default); before the first model
fit they seed the data set as the paper's learner does (a random walk over unsampled
8-neighbours), `CostAware` over safe neighbours only.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from strategies.active import HORIZON_RADIUS_CELLS, lattice_distance, nearest_ring, open_neighbours
from strategies.base import Observation, Strategy, StrategyError, check_number
from strategies.costs import FailureModel, LegCostModel, leg_grade, max_slope_along_deg

__all__ = ["NEIGHBOURHOODS", "CostAware", "VariancePerCost"]

#: How `CostAware` turns the variance of a cell and its 8-neighbours into the reduction a
#: sample there brings: ``"mean"`` over those of them with data (every cell on a level
#: footing, at the grid's edge and beside a gap as inside), or ``"sum"`` over them, the
#: old score, which counts a cell with fewer neighbours with data as worth less (4/9 of
#: the same variance inside at a corner, 2/9 beside the crater's gaps), kept to reproduce
#: the runs made with it.
NEIGHBOURHOODS = ("mean", "sum")


class VariancePerCost(Strategy):
    """Variance at a cell over the predicted cost of sampling it (the follow-up's baseline).

    Options:
        horizon: ``"global"`` (default, as the follow-up), ``"local"`` or ``"nn"``: how
            far the next cell may lie (the active learner's horizons).
    """

    def __init__(self, *, horizon: str = "global") -> None:
        if horizon not in HORIZON_RADIUS_CELLS:
            raise StrategyError(
                f"unknown horizon {horizon!r}; expected one of {', '.join(HORIZON_RADIUS_CELLS)}"
            )
        self.horizon = horizon

    def reset(self, grid, start_xy_m, rng) -> None:  # type: ignore[no-untyped-def]
        super().reset(grid, start_xy_m, rng)
        self.costs: LegCostModel | None = None
        self._neighbours: np.ndarray | None = None

    def options(self) -> dict[str, object]:
        return {"horizon": self.horizon}

    # -- shared with CostAware ---------------------------------------------------------

    def _free(self, observation: Observation) -> np.ndarray:
        return observation.candidate_mask()

    def _model(self, observation: Observation) -> LegCostModel:
        if self.costs is None:
            self.costs = LegCostModel(observation.cost_prior)
        self.costs.update(observation.legs, observation.terrain, observation.grid)
        return self.costs

    def _grades(self, observation: Observation, cells: np.ndarray) -> np.ndarray:
        """(k,) mean grade of the straight legs from the rover to ``cells`` (0 without a map)."""
        view, grid, here = observation.terrain, observation.grid, observation.position_xy_m
        if view is None:
            return np.zeros(len(cells))
        return np.array([leg_grade(view, grid, here, grid.xy_m[cell]) for cell in cells])

    def _leg_costs(
        self, observation: Observation, cells: np.ndarray, costs: LegCostModel, grades: np.ndarray
    ) -> np.ndarray:
        """(k,) predicted cost of driving to and sampling each of ``cells`` (legs of
        ``grades``): J, or metres in grid mode (where a sample costs nothing but its leg)."""
        grid, here = observation.grid, observation.position_xy_m
        per_sample = 0.0 if costs.prior is None else costs.prior.per_sample_j
        return np.array(
            [
                costs.energy_j(float(np.linalg.norm(grid.xy_m[cell] - here)), float(grade)) + per_sample
                for cell, grade in zip(cells, grades, strict=True)
            ]
        )

    def _in_horizon(self, observation: Observation, free: np.ndarray) -> np.ndarray:
        """Indices of the cells the next leg may go to."""
        grid = observation.grid
        cell_distance = lattice_distance(grid, grid.nearest(observation.position_xy_m))
        pool = free & (cell_distance > 0) & (cell_distance <= HORIZON_RADIUS_CELLS[self.horizon] + 1e-9)
        if not pool.any():
            # Nothing open within reach: the nearest unsampled cells, as the paper's learner.
            pool = nearest_ring(observation, free, cell_distance)
        if not pool.any():
            pool = free
        return np.flatnonzero(pool)

    def _seed_step(
        self,
        observation: Observation,
        free: np.ndarray,
        allowed: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> int:
        """Before the first fit: a random unsampled 8-neighbour (of those ``allowed``, a
        function of the neighbours' indices, where it allows any)."""
        grid = observation.grid
        here = grid.nearest(observation.position_xy_m)
        if observation.step == 0 and free[here]:
            return here
        cell_distance = lattice_distance(grid, here)
        neighbours = open_neighbours(free, cell_distance)
        if allowed is not None and neighbours.any():
            cells = np.flatnonzero(neighbours)
            safe = allowed(cells)
            if safe.any():
                neighbours = np.zeros_like(neighbours)
                neighbours[cells[safe]] = True
        if not neighbours.any():
            neighbours = nearest_ring(observation, free, cell_distance)
        return int(self.rng.choice(np.flatnonzero(neighbours)))

    def _xy(self, cell: int) -> tuple[float, float]:
        x, y = self.grid.xy_m[cell]
        return float(x), float(y)

    # -- the choice --------------------------------------------------------------------

    def propose(self, observation: Observation) -> tuple[float, float]:
        free = self._free(observation)
        costs = self._model(observation)
        if observation.variance is None:
            return self._xy(self._seed_step(observation, free))
        pool = self._in_horizon(observation, free)
        cost = self._leg_costs(observation, pool, costs, self._grades(observation, pool))
        score = observation.variance[pool] / np.maximum(cost, 1e-12)
        return self._xy(int(pool[int(np.argmax(score))]))


class CostAware(VariancePerCost):
    """Expected reduction of uncertainty per unit of expected cost, risky legs refused.

    The reduction a sample at a cell brings is the model variance over the cell and its
    8-neighbours (a sample informs its surroundings; a kernel-free stand-in for the
    reduction of the integrated variance that needs only the variance map; by default
    their mean, so a cell at the edge or beside a gap is not worth less for having fewer
    neighbours: `neighbourhood_variance`), expected over the leg's outcome: a leg that
    fails (`strategies.costs.FailureModel`, learned from the legs so far) brings nothing
    new and costs the time a failure takes, and the extraction the mission's rules charge
    (`failure_energy_j`). The score is that expected reduction over the expected cost
    (energy in J; metres in grid mode) raised to ``cost_weight``.

    A leg is refused when its predicted chance of failing exceeds ``risk_limit``, its
    predicted steady slip (`strategies.costs.LegCostModel`) exceeds ``slip_limit``, it ends
    within one grid spacing of where a leg failed before, or (with an energy budget) the
    energy left cannot pay for it. When every candidate is refused, the least risky one
    (the smallest sum of predicted chance of failing and slip) is taken.

    With ``risk_model=False`` none of the risk model is used: no leg is refused for its
    chance of failing, its slip or a failure there before, and the reduction and the cost
    carry no failure term (the legs the energy left cannot pay for are still refused).

    Options:
        horizon: how far the next cell may lie: ``"nn"`` (default: the 8-neighbours, the
            paper's movement constraint; the nearest unsampled cells where none is open),
            ``"local"`` or ``"global"``.
        cost_weight: the exponent of the cost (0: cost is ignored; 1, the default:
            reduction per joule; larger: cheaper legs are preferred more strongly).
        risk_limit: the largest predicted chance of failure a leg may have (default 0.3;
            1 switches the refusal off).
        slip_limit: the largest predicted steady slip (fraction) a leg may have (default
            0.5, below the mover's 0.6 slip check).
        max_slope_deg: the roughness (`TerrainView.rough_slope_deg`) at which the failure
            prior puts the chance of failing at one half, degrees (default: the slope the
            cost prior says the rover stops climbing at; inf: a flat prior of 2 %).
        risk_model: whether to use the risk model (default True; False: its ablation).
        neighbourhood: ``"mean"`` (default) or ``"sum"``, the old, border-biased score
            (`NEIGHBOURHOODS`).
    """

    #: What a failed leg costs beyond the leg itself, in the prior's per-leg overheads
    #: (the stuck check's 20 s and coming to rest, against 5 s).
    FAILURE_OVERHEADS = 6.0

    def __init__(
        self,
        *,
        horizon: str = "nn",
        cost_weight: float = 1.0,
        risk_limit: float = 0.3,
        slip_limit: float = 0.5,
        max_slope_deg: float | None = None,
        risk_model: bool = True,
        neighbourhood: str = "mean",
    ) -> None:
        super().__init__(horizon=horizon)
        if not isinstance(risk_model, (bool, np.bool_)):
            raise StrategyError(f"risk_model must be true or false, got {risk_model!r}")
        if neighbourhood not in NEIGHBOURHOODS:
            raise StrategyError(
                f"unknown neighbourhood {neighbourhood!r}; expected one of {', '.join(NEIGHBOURHOODS)}"
            )
        self.risk_model = bool(risk_model)
        self.neighbourhood = neighbourhood
        self.cost_weight = check_number("cost_weight", cost_weight, low=0.0)
        self.risk_limit = check_number("risk_limit", risk_limit, low=0.0, low_open=True)
        self.slip_limit = check_number("slip_limit", slip_limit, low=0.0, low_open=True)
        self.max_slope_deg = None if max_slope_deg is None else check_number(
            "max_slope_deg", max_slope_deg, low=0.0, low_open=True
        )  # fmt: skip

    def options(self) -> dict[str, object]:
        return {
            "horizon": self.horizon,
            "cost_weight": self.cost_weight,
            "risk_limit": self.risk_limit,
            "slip_limit": self.slip_limit,
            "max_slope_deg": self.max_slope_deg,
            "risk_model": self.risk_model,
            "neighbourhood": self.neighbourhood,
        }

    def reset(self, grid, start_xy_m, rng) -> None:  # type: ignore[no-untyped-def]
        super().reset(grid, start_xy_m, rng)
        #: The roughest ground each leg so far crossed toward its waypoint (legs do not change).
        self._leg_roughness: list[float] = []

    def _failures(self, observation: Observation, costs: LegCostModel) -> FailureModel:
        if self.max_slope_deg is not None:
            limit = self.max_slope_deg
        elif costs.prior is not None:
            limit = float(np.degrees(np.arctan(costs.max_grade)))
        else:
            limit = float("inf")
        model = FailureModel(limit)
        view = observation.terrain
        if view is not None:
            legs = observation.legs
            for i in range(len(self._leg_roughness), len(legs)):
                self._leg_roughness.append(
                    max_slope_along_deg(
                        view, observation.grid, legs[i].start_xy_m, observation.planned_xy_m[i]
                    )
                )
            model.update(self._leg_roughness[: len(legs)], [leg.fault is not None for leg in legs])
        return model

    def risk(
        self, observation: Observation, cells: np.ndarray, costs: LegCostModel, grades: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(k,) predicted chance of failing and (k,) predicted steady slip of the legs to
        ``cells`` (of ``grades``)."""
        grid, view = observation.grid, observation.terrain
        here = observation.position_xy_m
        failures = self._failures(observation, costs)
        failed_at = [leg.end_xy_m for leg in observation.legs if leg.fault is not None]
        chance, slip = np.zeros(len(cells)), np.zeros(len(cells))
        for k, cell in enumerate(cells):
            target = grid.xy_m[cell]
            if view is not None:
                chance[k] = failures.probability(max_slope_along_deg(view, grid, here, target))
                slip[k] = costs.slip(float(grades[k]))
            # Where a leg failed, the ground is worse than the map shows.
            if any(np.linalg.norm(target - np.asarray(stop)) <= grid.spacing_m for stop in failed_at):
                chance[k] = 1.0
        return chance, slip

    def safe_mask(self, observation: Observation, cells: np.ndarray, costs: LegCostModel) -> np.ndarray:
        """(k,) bool: which legs to ``cells`` the risk model allows."""
        chance, slip = self.risk(observation, cells, costs, self._grades(observation, cells))
        return (chance <= self.risk_limit) & (slip <= self.slip_limit)

    def propose(self, observation: Observation) -> tuple[float, float]:
        free = self._free(observation)
        costs = self._model(observation)
        if observation.variance is None:
            allowed = (lambda cells: self.safe_mask(observation, cells, costs)) if self.risk_model else None
            return self._xy(self._seed_step(observation, free, allowed))
        pool = self._in_horizon(observation, free)
        grades = self._grades(observation, pool)
        cost = self._leg_costs(observation, pool, costs, grades)
        if self.risk_model:
            chance, slip = self.risk(observation, pool, costs, grades)
            safe = (chance <= self.risk_limit) & (slip <= self.slip_limit)
            cost = cost + chance * self.failure_energy_j(observation, costs)
        else:
            chance = slip = np.zeros(len(pool))
            safe = np.ones(len(pool), dtype=bool)
        energy_left = observation.budget_left.energy_j
        if energy_left is not None and costs.prior is not None:
            affordable = cost <= energy_left
            if (safe & affordable).any():
                safe &= affordable
        if not safe.any():
            return self._xy(int(pool[int(np.argmin(chance + slip))]))
        reduction = self.neighbourhood_variance(observation)[pool] * (1.0 - chance)
        score = np.where(safe, reduction / np.maximum(cost, 1e-12) ** self.cost_weight, -np.inf)
        return self._xy(int(pool[int(np.argmax(score))]))

    def failure_energy_j(self, observation: Observation, costs: LegCostModel) -> float:
        """What a failed leg costs beyond the leg itself, J (0 in grid mode, where a leg
        costs metres): ``FAILURE_OVERHEADS`` of the prior's per-leg energy (the stuck
        check and coming to rest), plus the mission's extraction (`FailureCost`: the
        hotel load over the extraction time). A tip-over that ends the mission is priced
        like any failure: this score has no model of what the rest of a mission is worth
        (`info_per_joule` has)."""
        if costs.prior is None:
            return 0.0
        return self.FAILURE_OVERHEADS * costs.prior.per_leg_j + observation.failure_cost.extraction_j

    def neighbourhood_variance(self, observation: Observation) -> np.ndarray:
        """(m,) the reduction a sample at each cell is scored by (before its chance of
        failing): the model variance (the field's units squared) over the cell and its
        8-neighbours that have data, their mean (``neighbourhood="mean"``) or their sum."""
        if self._neighbours is None:
            grid = observation.grid
            lookup = grid.index_of_cells()
            pairs = [
                (i, j)
                for i, (row, col) in enumerate(grid.cells)
                for row_step in (-1, 0, 1)
                for col_step in (-1, 0, 1)
                if (j := lookup.get((int(row) + row_step, int(col) + col_step))) is not None
            ]
            self._neighbours = np.array(pairs, dtype=np.int64).T  # (2, k): cell, neighbour (itself too)
        assert observation.variance is not None
        cell, neighbour = self._neighbours
        size = observation.grid.size
        total = np.bincount(cell, weights=observation.variance[neighbour], minlength=size)
        if self.neighbourhood == "sum":
            return total
        return total / np.bincount(cell, minlength=size)  # every cell counts itself: never 0
