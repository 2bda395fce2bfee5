"""The episode loop: fit, predict, score, propose, move, measure, record.

How the rover gets to a waypoint is a `Mover`: `GridMover` teleports to the planning cell
(the paper's abstraction); a physics mover drives there and reports where it stopped.
Everything else is one loop. Logging, progress and rendering hang on it as callbacks and
never change what it computes.

A run ends after its sample count, or earlier when a budget (`rover_sim.episode.budget`)
is spent: a leg that runs out stops where the rover is, which takes its last sample there,
and a run with too little left for another leg and measurement ends before it;
``EpisodeResult.ended_by`` says which. A failed leg costs what the mission's rules say
(`strategies.base.FailureCost`): the recovery's time and its hotel load, or, for a
tip-over where it ends the mission, the run itself (``ended_by`` "tip_over"; the sample
is still taken where the rover came to rest).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from models.base import Model
from rover_sim.episode.budget import Budget, EnergyLedger, LegLimits, PowerModel
from rover_sim.episode.leg import LegReport, StoppedBy
from rover_sim.episode.metrics import (
    Convergence,
    cumulative_path_length,
    distance_3d,
    min_location_error,
    rms_error,
    settling_convergence,
)
from rover_sim.episode.orbital import terrain_view
from strategies.base import (
    BudgetLeft,
    FailureCost,
    Grid,
    Leg,
    LegCostPrior,
    Observation,
    Strategy,
    TerrainView,
)
from terrains.base import Terrain

__all__ = [
    "DEFAULT_SEED_SAMPLES",
    "Episode",
    "EpisodeCallback",
    "EpisodeResult",
    "Fitter",
    "GridMover",
    "Move",
    "Mover",
    "Sample",
    "grid_of",
    "run_episode",
    "terrain_view",
]

#: How a fit is done when not by ``model.fit(X, y)`` itself: called with (model, X, y), it
#: fits the model and returns the seconds to charge to that fit (`rover_sim.episode.lockstep`).
Fitter = Callable[[Model, np.ndarray, np.ndarray], float]

#: Samples taken before the first model fit (the paper's seeding).
DEFAULT_SEED_SAMPLES = 10


@dataclass(frozen=True)
class Move:
    """Where a leg ended. ``xy_m`` (2,) is the measured stop; ``reached`` if within
    tolerance; ``leg``, what a mover that measures the drive measured (physics), else None;
    ``stopped_by``, the budget that stopped the leg where the rover was, or None."""

    xy_m: np.ndarray
    reached: bool = True
    leg: LegReport | None = None
    stopped_by: StoppedBy | None = None

    def __post_init__(self) -> None:
        if self.leg is not None and self.leg.stopped_by != self.stopped_by:
            raise ValueError(
                f"the move's stopped_by {self.stopped_by!r} is not its leg's {self.leg.stopped_by!r}"
            )


class Mover(Protocol):
    """How the rover travels between samples."""

    mode: str

    def reset(self, terrain: Terrain, start_xy_m: np.ndarray) -> None: ...

    def move(self, target_xy_m: np.ndarray, limits: LegLimits | None = None) -> Move:
        """Travel toward ``target_xy_m`` (2,); stop where ``limits`` run out, if given, and
        say so in the move's ``stopped_by``."""
        ...


class GridMover:
    """The paper's rover: it arrives exactly at the planning cell nearest the waypoint.

    With a distance limit shorter than the step, it stops on the straight line to that
    cell, where the limit runs out (``stopped_by`` "distance").
    """

    mode = "grid"

    def reset(self, terrain: Terrain, start_xy_m: np.ndarray) -> None:
        self._xy = terrain.grid_xy_m
        self._here = np.asarray(start_xy_m, dtype=np.float64).copy()

    def move(self, target_xy_m: np.ndarray, limits: LegLimits | None = None) -> Move:
        cell = int(np.argmin(np.sum((self._xy - target_xy_m) ** 2, axis=1)))
        arrival = self._xy[cell].copy()
        step_m = float(np.linalg.norm(arrival - self._here))
        if limits is not None and limits.distance_m is not None and step_m > limits.distance_m:
            stop = self._here + (arrival - self._here) * max(limits.distance_m, 0.0) / step_m
            self._here = stop
            return Move(stop.copy(), reached=False, stopped_by="distance")
        self._here = arrival
        return Move(arrival.copy())


@dataclass(frozen=True)
class Sample:
    """One measurement.

    Attributes:
        index: 0-based sample number.
        planned_xy_m: (2,) waypoint the strategy proposed (after validation).
        xy_m: (2,) where the rover measured.
        cell: planning cell nearest to ``xy_m``.
        value: measured value (truth plus noise).
        truth: noiseless value at ``xy_m``.
        reached: whether the rover reached the waypoint.
        rejected_waypoint: the strategy's raw proposal if it was unusable, else None.
        leg: what the mover measured on the way (physics: distance, time, energy, fault).
        stopped_by: the budget that stopped the leg before the waypoint, or None.
        cost: what this sample cost the battery and the clock, by term
            (`rover_sim.episode.budget.ENERGY_TERMS` in J, `TIME_TERMS` in s; physics
            mode), else None.
        compute_flop: the learner's work in the fit and prediction after this sample
            (None before the first fit or where the model does not say).
    """

    index: int
    planned_xy_m: np.ndarray
    xy_m: np.ndarray
    cell: int
    value: float
    truth: float
    reached: bool = True
    rejected_waypoint: str | None = None
    leg: LegReport | None = None
    cost: dict[str, float] | None = None
    compute_flop: float | None = None
    stopped_by: StoppedBy | None = None

    def leg_record(self) -> dict[str, Any] | None:
        """The leg as metrics.json and the log write it: the measured leg, or, for a grid
        leg that a budget stopped, only ``stopped_by``; None for any other grid leg."""
        if self.leg is not None:
            return self.leg.as_dict()
        return None if self.stopped_by is None else {"stopped_by": self.stopped_by}


@dataclass
class EpisodeResult:
    """Everything one run measured. Per-sample lists are aligned with ``samples``;
    entries before the first fit are None."""

    samples: list[Sample]
    rms: list[float | None]
    mean_variance: list[float | None]
    fit_seconds: list[float | None]
    predict_seconds: list[float | None]
    grid_distance_m: list[float]
    grid_distance_3d_m: list[float | None]
    convergence: Convergence
    convergence_sample_index: int | None
    min_location_error_m: float | None
    start_xy_m: np.ndarray
    final_mean: np.ndarray | None
    final_variance: np.ndarray | None
    wall_seconds: float
    #: Why a metric is None although the run got that far: {metric: reason}.
    null_reasons: dict[str, str] = field(default_factory=dict)
    #: What ended the run: "samples" (its count), a budget ("energy", "time", "distance"), or
    #: "tip_over" (a tip-over where it ends the mission).
    ended_by: str = "samples"
    #: The books (`EnergyLedger`): what was left, and the distance driven per sample.
    ledger: EnergyLedger | None = None


class EpisodeCallback:
    """Optional hooks on the loop; override what you need. They must not change state."""

    def on_start(self, terrain: Terrain, grid: Grid, start_xy_m: np.ndarray, total: int) -> None:
        """Before the first sample."""

    def on_prediction(self, index: int, mean: np.ndarray, variance: np.ndarray) -> None:
        """After the fit that follows sample ``index``: (m,) mean and variance on the grid."""

    def on_sample(self, sample: Sample, rms: float | None, mean_variance: float | None) -> None:
        """After each sample (and the fit that follows it, if any)."""

    def on_end(self, result: EpisodeResult) -> None:
        """After the last sample."""


def grid_of(terrain: Terrain) -> Grid:
    """The strategies' view of a terrain's planning grid."""
    return Grid(
        xy_m=terrain.grid_xy_m,
        cells=terrain.grid_cells,
        shape=terrain.grid_shape,
        spacing_m=terrain.grid_spacing_m,
    )


def _driven_m(leg: LegReport | None, start_xy_m: np.ndarray, stop_xy_m: np.ndarray) -> float:
    """Distance a leg drove: the physics mover's path, else the straight step (grid)."""
    if leg is not None:
        return float(leg.distance_m)
    return float(np.linalg.norm(stop_xy_m - start_xy_m))


def _leg_of(sample_xy_m: np.ndarray, start_xy_m: np.ndarray, planned_xy_m: np.ndarray,
            move: Move, reached: bool, own: dict[str, float], power: PowerModel | None) -> Leg:  # fmt: skip
    """The strategies' record of one leg (`strategies.base.Leg`)."""
    leg = move.leg
    return Leg(
        start_xy_m=start_xy_m.copy(),
        end_xy_m=sample_xy_m.copy(),
        planned_distance_m=float(np.linalg.norm(planned_xy_m - start_xy_m)),
        distance_m=_driven_m(leg, start_xy_m, sample_xy_m),
        energy_j=own["drive_j"] + power.hotel_w * own["drive_s"]
        if leg is not None and power is not None
        else None,
        time_s=float(leg.drive_time_s) if leg is not None else None,
        # The driving slip, which the cost prior predicts: a descent's skid is not slip.
        slip=None if leg is None else leg.driving_slip,
        sinkage_m=None if leg is None else leg.sinkage_mean_m,
        fault=None if leg is None else leg.fault,
        reached=reached,
    )


def _covariance_of(model: Model, X: np.ndarray) -> np.ndarray | None:
    """The model's (m, m) joint covariance at (m, d) inputs, or None where it cannot say (a
    plugin model need only fit and predict)."""
    method = getattr(model, "predict_covariance", None)
    covariance = method(X) if callable(method) else None
    return None if covariance is None else np.asarray(covariance, dtype=np.float64)


def _validated_waypoint(raw: object, terrain: Terrain) -> tuple[np.ndarray | None, str | None]:
    """The waypoint as a (2,) array, or None and the reason it cannot be used."""
    try:
        waypoint = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError):
        return None, f"not a pair of numbers: {raw!r}"
    if waypoint.shape != (2,):
        return None, f"shape {waypoint.shape}, expected (2,): {raw!r}"
    if not np.all(np.isfinite(waypoint)):
        return None, f"not finite: {waypoint.tolist()}"
    x_min, x_max, y_min, y_max = terrain.bounds_m
    slack = terrain.grid_spacing_m / 2
    if not (x_min - slack <= waypoint[0] <= x_max + slack and y_min - slack <= waypoint[1] <= y_max + slack):
        return None, f"off the map: {waypoint.tolist()}"
    return waypoint, None


class Episode:
    """One exploration episode, stepped from outside: the loop `run_episode` drives with a
    strategy, and an environment (`rover_sim.envs`) drives with an agent's actions.

    Construction places the rover at the seed's start cell and calls the callbacks'
    ``on_start``. Then, while `observation` is not None, `step` takes the next waypoint
    (what a strategy's ``propose`` returns), moves, measures, fits and books it; after the
    last, `finish` computes the summary and calls ``on_end``. A measurement taken outside
    the episode (a rover in the field, a recorded run's) is booked with `record` instead of
    `step`, and a drive without measuring with `relocate` (``rover-sim suggest``).

    Args:
        terrain: the world.
        model: the oracle; it sees positions in the paper's units (metres / metres_per_unit).
        seed: fixes the start cell, the strategy's generator and the noise draws. The start
            and the noise depend on the seed alone, so every strategy and model run with
            the same seed on the same terrain starts in the same cell and sees the same
            noise on its i-th sample.
        samples: total samples, seeding included.
        noise_variance: variance of the zero-mean Gaussian noise added to each measurement.
        seed_samples: samples before the first fit.
        mover: how the rover travels; default `GridMover`.
        callbacks: hooks for progress, logging and rendering.
        fitter: does the fits instead of ``model.fit`` (see `Fitter`), and says what each
            cost; the run's ``fit_seconds`` are then its figures.
        budget: what the run may spend (`Budget`); in grid mode (a mover without power)
            only distance is counted.
        power: the rover's power system (physics mode), which prices every sample's
            leg, measurement and computing (`EnergyLedger`).
        cost_prior: what legs are expected to cost (`strategies.base.LegCostPrior`),
            handed to the strategy in every observation.
        recovery_s: mission time a failed leg costs (a stuck rover's extraction, a tipped
            one's righting), s, with the hotel load over it (physics mode); 0: none.
        tip_over_ends_run: a tip-over ends the mission.
        view: the terrain as the strategy knows it, from the orbital map
            (`rover_sim.episode.orbital`); default the exact map, ``terrain_view(terrain)``.
        start_xy_m: (2,) where the rover starts, metres; default the cell the seed draws.
            The seed's other streams (the strategy's generator, the noise) are the same
            either way.

    Attributes:
        grid: the planning grid (`strategies.base.Grid`).
        start_xy_m: (2,) where the rover starts.
        strategy_rng: the seed's generator for whatever chooses the waypoints.
        total: the sample count (the ``samples`` argument).
        samples: the `Sample` records so far; ``rms``, ``mean_variance``, ``fit_seconds``,
            ``predict_seconds`` and ``legs`` are aligned with them.
        observation: what the next waypoint is chosen from, or None once the run is over.
        ended_by: what ended the run ("samples" or a budget; see `EpisodeResult`).
        wants_covariance: whether the model's joint covariance on the grid is computed
            after each fit and handed over in `Observation.covariance`: set by
            `reset_strategy` for a strategy that asks (``wants_covariance``), else False.
    """

    def __init__(
        self,
        terrain: Terrain,
        model: Model,
        *,
        seed: int,
        samples: int,
        noise_variance: float = 0.0,
        seed_samples: int = DEFAULT_SEED_SAMPLES,
        mover: Mover | None = None,
        callbacks: Sequence[EpisodeCallback] = (),
        fitter: Fitter | None = None,
        budget: Budget | None = None,
        power: PowerModel | None = None,
        cost_prior: LegCostPrior | None = None,
        recovery_s: float = 0.0,
        tip_over_ends_run: bool = False,
        view: TerrainView | None = None,
        start_xy_m: np.ndarray | None = None,
    ) -> None:
        if not (math.isfinite(recovery_s) and recovery_s >= 0):
            raise ValueError(f"recovery_s must be a finite number >= 0, got {recovery_s!r}")
        if samples > terrain.num_cells:
            raise ValueError(f"samples={samples} exceeds the {terrain.num_cells} planning cells")
        self._started = time.perf_counter()
        self.terrain, self.model, self.total = terrain, model, samples
        self.seed_samples, self.fitter, self.callbacks = seed_samples, fitter, tuple(callbacks)
        self.mover = mover = mover or GridMover()
        self.budget = budget = budget or Budget()
        if mover.mode == "grid" and (budget.energy_j is not None or budget.time_s is not None):
            raise ValueError(
                "in grid mode only a distance budget applies: the grid rover spends no energy or time"
            )
        self.power = power if mover.mode != "grid" else None
        self.cost_prior = cost_prior
        self.failure_cost = FailureCost(
            extraction_s=float(recovery_s),
            extraction_j=0.0 if self.power is None else self.power.hotel_w * float(recovery_s),
            tip_over_ends_run=bool(tip_over_ends_run),
        )
        self.ledger = EnergyLedger(
            budget, self.power, brake_reserve_s=float(getattr(mover, "brake_reserve_s", 0.0))
        )
        if view is not None and any(
            np.shape(getattr(view, name)) != (terrain.num_cells,)
            for name in ("elevation_m", "slope_deg", "aspect_deg", "rough_slope_deg")
        ):
            raise ValueError(f"the terrain view is not of this terrain's {terrain.num_cells} planning cells")
        self.view = terrain_view(terrain) if view is None else view
        self.legs: list[Leg] = []
        self.ended_by = "samples"
        self._flop_unreported = False
        start_rng, self.strategy_rng, self._noise_rng = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)
        )
        self._noise_sd = math.sqrt(noise_variance)
        self.grid = grid_of(terrain)
        drawn_start = terrain.grid_xy_m[int(start_rng.integers(terrain.num_cells))]
        self.start_xy_m = np.array(drawn_start if start_xy_m is None else start_xy_m, dtype=np.float64)
        if self.start_xy_m.shape != (2,) or not np.all(np.isfinite(self.start_xy_m)):
            raise ValueError(f"start_xy_m must be a finite (2,) position, got {start_xy_m!r}")
        self.samples: list[Sample] = []
        self.rms: list[float | None] = []
        self.mean_variance: list[float | None] = []
        self.fit_seconds: list[float | None] = []
        self.predict_seconds: list[float | None] = []
        self._unreached: list[int] = []
        self.position = self.start_xy_m.copy()
        self.mean: np.ndarray | None = None
        self.variance: np.ndarray | None = None
        self._model_grid = terrain.grid_xy_m / terrain.metres_per_unit
        self._noise_variance = float(noise_variance)
        # The latest joint covariance (None: not asked for, or the model cannot give it);
        # not timed with the prediction, but charged as one more (see `step`).
        self.wants_covariance = False
        self.covariance: np.ndarray | None = None
        self._stopped = False
        self._result: EpisodeResult | None = None
        mover.reset(terrain, self.start_xy_m.copy())
        for callback in self.callbacks:
            callback.on_start(terrain, self.grid, self.start_xy_m, samples)
        self.observation: Observation | None = self._observe()

    def _observe(self) -> Observation | None:
        """The next observation, or None (and ``ended_by`` set) when the run is over."""
        index = len(self.samples)
        if self._stopped or index >= self.total:
            return None
        spent = self.ledger.spent() if index > 0 else None  # the first sample is where the rover stands
        if spent is not None:
            self.ended_by = spent
            return None
        records = self.samples
        return Observation(
            grid=self.grid,
            step=index,
            position_xy_m=self.position.copy(),
            sampled_xy_m=np.array([s.xy_m for s in records]).reshape(-1, 2),
            planned_xy_m=np.array([s.planned_xy_m for s in records]).reshape(-1, 2),
            sampled_values=np.array([s.value for s in records]),
            sampled_cells=np.array([s.cell for s in records], dtype=np.int64),
            mean=None if self.mean is None else self.mean.copy(),
            variance=None if self.variance is None else self.variance.copy(),
            unreached=tuple(self._unreached),
            terrain=self.view,
            legs=tuple(self.legs),
            budget_left=BudgetLeft(**self.ledger.left()),
            cost_prior=self.cost_prior,
            failure_cost=self.failure_cost,
            covariance=None if self.covariance is None else self.covariance.copy(),
            noise_variance=self._noise_variance,
        )

    def step(self, proposal: object, *, unusable: str | None = None) -> Sample:
        """Go toward ``proposal`` (a waypoint, metres; an unusable one is replaced by the
        nearest unsampled cell and recorded), measure there, and fit; returns the sample.
        ``unusable``: why the caller already knows the proposal cannot be used (an
        environment's move into a cell the map has no data for); it is replaced the same way.

        Raises:
            RuntimeError: the run is over (`observation` is None).
        """
        self._ongoing()
        terrain, grid, index = self.terrain, self.grid, len(self.samples)
        waypoint, rejection = self.waypoint(proposal, unusable=unusable)
        mover = self.mover
        move = (
            mover.move(waypoint, limits=self.ledger.leg_limits()) if self.budget.any else mover.move(waypoint)
        )
        leg_start = self.position
        position = self.position = np.asarray(move.xy_m, dtype=np.float64)
        truth = float(terrain.science_at(position))
        if not math.isfinite(truth):
            # Stopped in a data gap: measure at the nearest cell that has data.
            truth = float(terrain.truth[grid.nearest(position)])
        value = truth + self._noise_sd * float(self._noise_rng.standard_normal())
        sample = Sample(
            index=index,
            planned_xy_m=np.asarray(waypoint, dtype=np.float64).copy(),
            xy_m=position.copy(),
            cell=grid.nearest(position),
            value=value,
            truth=truth,
            reached=move.reached,
            rejected_waypoint=rejection,
            leg=move.leg,
            stopped_by=move.stopped_by,
        )
        return self._book(sample, move, leg_start, self.fitter)

    def waypoint(self, proposal: object, *, unusable: str | None = None) -> tuple[np.ndarray, str | None]:
        """The (2,) waypoint, metres, that `step` goes toward for ``proposal``, and why the
        proposal itself could not be used (then the waypoint is the unsampled cell nearest
        the rover), else None. ``unusable``: as for `step`.

        Raises:
            RuntimeError: the run is over (`observation` is None).
        """
        observation = self._ongoing()
        terrain = self.terrain
        if unusable is None:
            waypoint, rejection = _validated_waypoint(proposal, terrain)
        else:
            waypoint, rejection = None, f"{unusable}: {np.asarray(proposal, dtype=np.float64).tolist()}"
        if waypoint is None:
            # An unusable proposal never reaches the rover: take the nearest unsampled cell.
            free = np.flatnonzero(~observation.sampled_mask)
            waypoint = terrain.grid_xy_m[
                free[np.argmin(np.sum((terrain.grid_xy_m[free] - self.position) ** 2, 1))]
            ]
        return waypoint, rejection

    def record(
        self,
        xy_m: np.ndarray,
        value: float,
        *,
        planned_xy_m: np.ndarray | None = None,
        fitter: Fitter | None = None,
    ) -> Sample:
        """Book a measurement taken outside this episode (a rover in the field, a recorded
        run's sample): the rover stands at ``xy_m`` (2,), metres, and measured ``value``
        there. Nothing moves and no noise is added; the leg is the straight line from where
        the rover was, as a grid leg, and is booked against the budgets as `step` books
        one. Then the fit and the next observation, as after `step`'s own measurement.

        Args:
            xy_m: (2,) where the measurement was taken, metres.
            value: what was measured there (noise included); its ``truth`` is unknown (NaN).
            planned_xy_m: (2,) the waypoint the rover had been sent to (default ``xy_m``).
            fitter: does this sample's fit instead of the episode's (a `Fitter`).

        Raises:
            RuntimeError: the run is over (`observation` is None).
        """
        self._ongoing()
        position = np.array(xy_m, dtype=np.float64)
        planned = position if planned_xy_m is None else np.asarray(planned_xy_m, dtype=np.float64)
        leg_start = self.position
        self.position = position
        sample = Sample(
            index=len(self.samples),
            planned_xy_m=planned.copy(),
            xy_m=position.copy(),
            cell=self.grid.nearest(position),
            value=float(value),
            truth=math.nan,
        )
        return self._book(sample, Move(position.copy()), leg_start, self.fitter if fitter is None else fitter)

    def relocate(self, xy_m: np.ndarray) -> None:
        """The rover was moved to ``xy_m`` (2,), metres, without measuring (driven outside
        this episode): the next observation, and the next leg, start there. The drive
        itself is not booked against the budgets.

        Raises:
            RuntimeError: the run is over (`observation` is None).
        """
        observation = self._ongoing()
        self.position = np.array(xy_m, dtype=np.float64)
        self.observation = dataclasses.replace(observation, position_xy_m=self.position.copy())

    def _ongoing(self) -> Observation:
        """The current observation; RuntimeError once the run is over."""
        if self.observation is None:
            raise RuntimeError(f"the episode is over (ended by {self.ended_by}); start another")
        return self.observation

    def _book(self, sample: Sample, move: Move, leg_start: np.ndarray, fitter: Fitter | None) -> Sample:
        """Append ``sample`` (reached by ``move`` from ``leg_start``), fit, score and book
        it, call the callbacks and observe anew; returns the sample as booked."""
        terrain, index, position = self.terrain, sample.index, self.position
        records = self.samples
        records.append(sample)
        if not move.reached:
            self._unreached.append(index)

        error = spread = None
        if index + 1 >= self.seed_samples:
            model = self.model
            X = np.array([s.xy_m for s in records]) / terrain.metres_per_unit
            y = np.array([s.value for s in records])
            tic = time.perf_counter()
            if fitter is None:
                model.fit(X, y)
                seconds = time.perf_counter() - tic
            else:
                seconds = fitter(model, X, y)
            toc = time.perf_counter()
            self.mean, self.variance = model.predict(self._model_grid)
            self.fit_seconds.append(seconds)
            self.predict_seconds.append(time.perf_counter() - toc)
            # A plugin model need only fit and predict; one without work_flop is not charged.
            work = getattr(model, "work_flop", None)
            flop = work(len(y), len(self._model_grid)) if callable(work) else None
            if self.wants_covariance:
                self.covariance = _covariance_of(model, self._model_grid)
                if self.covariance is not None and flop is not None:
                    # Charged as one more prediction on the grid: the GP's covariance costs
                    # about what its variance does (m n² against m² n), the BNN's repeats
                    # its passes.
                    flop += work(len(y), len(self._model_grid)) - work(len(y), 0)
            self._flop_unreported = self._flop_unreported or flop is None
            sample_flop = None if flop is None else float(flop)
            error = rms_error(self.mean, terrain.truth)
            spread = float(np.mean(self.variance))
            for callback in self.callbacks:
                if hasattr(callback, "on_prediction"):
                    callback.on_prediction(index, self.mean, self.variance)
        else:
            self.fit_seconds.append(None)
            self.predict_seconds.append(None)
            sample_flop = None
        leg = move.leg
        fault = None if leg is None else leg.fault
        ends_run = fault == "tip_over" and self.failure_cost.tip_over_ends_run
        own = self.ledger.add_sample(
            distance_m=_driven_m(leg, leg_start, position),
            drive_j=0.0 if leg is None else float(leg.drive_energy_j),
            drive_s=0.0 if leg is None else float(leg.drive_time_s),
            fit_flop=sample_flop or 0.0,
            recovery_s=self.failure_cost.extraction_s if fault is not None and not ends_run else 0.0,
        )
        sample = dataclasses.replace(
            sample, cost=own if self.power is not None else None, compute_flop=sample_flop
        )
        records[-1] = sample
        self.legs.append(
            _leg_of(position, leg_start, sample.planned_xy_m, move, sample.reached, own, self.power)
        )
        self.rms.append(error)
        self.mean_variance.append(spread)
        for callback in self.callbacks:
            callback.on_sample(sample, error, spread)
        if move.stopped_by is not None:
            self.ended_by = str(move.stopped_by)
            self._stopped = True
        elif ends_run:
            self.ended_by = "tip_over"
            self._stopped = True
        self.observation = self._observe()
        return sample

    def reset_strategy(self, strategy: Strategy) -> None:
        """Reset ``strategy`` for this episode: its grid, start and the seed's generator."""
        self.wants_covariance = self.wants_covariance or bool(getattr(strategy, "wants_covariance", False))
        strategy.reset(self.grid, self.start_xy_m.copy(), self.strategy_rng)

    def play(self, strategy: Strategy) -> None:
        """Reset ``strategy`` (`reset_strategy`) and step with its proposals until the run
        is over."""
        self.reset_strategy(strategy)
        while self.observation is not None:
            self.step(strategy.propose(self.observation))

    def finish(self) -> EpisodeResult:
        """The run's summary (`EpisodeResult`); calls the callbacks' ``on_end`` once.

        It may be called before the run is over (an environment reset early): the summary
        is then of the samples taken so far.
        """
        if self._result is not None:
            return self._result
        terrain, records, rms, mean = self.terrain, self.samples, self.rms, self.mean
        fitted = [e for e in rms if e is not None]
        convergence = settling_convergence(fitted)
        visited = np.array([s.xy_m for s in records]).reshape(-1, 2)
        first_fit = len(rms) - len(fitted)
        distance_3d_m, unknown_height = distance_3d(visited, terrain.height_at(visited))
        result = EpisodeResult(
            samples=records,
            rms=rms,
            mean_variance=self.mean_variance,
            fit_seconds=self.fit_seconds,
            predict_seconds=self.predict_seconds,
            grid_distance_m=cumulative_path_length(visited).tolist(),
            grid_distance_3d_m=distance_3d_m,
            convergence=convergence,
            convergence_sample_index=None if convergence.index is None else first_fit + convergence.index,
            min_location_error_m=None
            if mean is None
            else min_location_error(terrain.grid_xy_m, mean, terrain.true_min_xy_m),
            start_xy_m=self.start_xy_m,
            final_mean=mean,
            final_variance=self.variance,
            wall_seconds=time.perf_counter() - self._started,
            null_reasons={} if unknown_height is None else {"grid_distance_3d_m": unknown_height},
            ended_by=self.ended_by,
            ledger=self.ledger,
        )
        if self._flop_unreported and self.power is not None:
            result.null_reasons["compute_flop"] = (
                f"the model {type(self.model).__name__} does not report its work (Model.work_flop), "
                "so its computing is not charged to the battery"
            )
        self._result = result
        for callback in self.callbacks:
            callback.on_end(result)
        return result


def run_episode(terrain: Terrain, model: Model, strategy: Strategy, **options: Any) -> EpisodeResult:
    """Run one exploration episode: an `Episode` (``options`` are its keywords: ``seed``
    and ``samples``, and the optional ones) stepped with ``strategy``'s proposals."""
    episode = Episode(terrain, model, **options)
    episode.play(strategy)
    return episode.finish()
