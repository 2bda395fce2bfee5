"""The episode loop: fit, predict, score, propose, move, measure, record.

How the rover gets to a waypoint is a `Mover`: `GridMover` teleports to the planning cell
(the paper's abstraction); a physics mover drives there and reports where it stopped.
Everything else is one loop. Logging, progress and rendering hang on it as callbacks and
never change what it computes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from models.base import Model
from rover_sim.episode.metrics import (
    Convergence,
    cumulative_path_length,
    distance_3d,
    min_location_error,
    rms_error,
    settling_convergence,
)
from strategies.base import Grid, Observation, Strategy
from terrains.base import Terrain

__all__ = [
    "DEFAULT_SEED_SAMPLES",
    "EpisodeCallback",
    "EpisodeResult",
    "Fitter",
    "GridMover",
    "Move",
    "Mover",
    "Sample",
    "grid_of",
    "run_episode",
]

#: How a fit is done when not by ``model.fit(X, y)`` itself: called with (model, X, y), it
#: fits the model and returns the seconds to charge to that fit (`rover_sim.episode.lockstep`).
Fitter = Callable[[Model, np.ndarray, np.ndarray], float]

#: Samples taken before the first model fit (the paper's seeding).
DEFAULT_SEED_SAMPLES = 10


@dataclass(frozen=True)
class Move:
    """Where a leg ended. ``xy_m`` (2,) is the measured stop; ``reached`` if within tolerance."""

    xy_m: np.ndarray
    reached: bool = True
    info: dict[str, Any] = field(default_factory=dict)


class Mover(Protocol):
    """How the rover travels between samples."""

    mode: str

    def reset(self, terrain: Terrain, start_xy_m: np.ndarray) -> None: ...

    def move(self, target_xy_m: np.ndarray) -> Move: ...


class GridMover:
    """The paper's rover: it arrives exactly at the planning cell nearest the waypoint."""

    mode = "grid"

    def reset(self, terrain: Terrain, start_xy_m: np.ndarray) -> None:
        self._xy = terrain.grid_xy_m

    def move(self, target_xy_m: np.ndarray) -> Move:
        cell = int(np.argmin(np.sum((self._xy - target_xy_m) ** 2, axis=1)))
        return Move(self._xy[cell].copy())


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
        leg: what the mover recorded on the way (physics: distance, time, energy, fault).
    """

    index: int
    planned_xy_m: np.ndarray
    xy_m: np.ndarray
    cell: int
    value: float
    truth: float
    reached: bool = True
    rejected_waypoint: str | None = None
    leg: dict[str, Any] | None = None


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


def run_episode(
    terrain: Terrain,
    model: Model,
    strategy: Strategy,
    *,
    seed: int,
    samples: int,
    noise_variance: float = 0.0,
    seed_samples: int = DEFAULT_SEED_SAMPLES,
    mover: Mover | None = None,
    callbacks: Sequence[EpisodeCallback] = (),
    fitter: Fitter | None = None,
) -> EpisodeResult:
    """Run one exploration episode.

    Args:
        terrain: the world.
        model: the oracle; it sees positions in the paper's units (metres / metres_per_unit).
        strategy: chooses waypoints.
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
    """
    if samples > terrain.num_cells:
        raise ValueError(f"samples={samples} exceeds the {terrain.num_cells} planning cells")
    started = time.perf_counter()
    mover = mover or GridMover()
    start_rng, strategy_rng, noise_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)
    )
    noise_sd = math.sqrt(noise_variance)
    grid = grid_of(terrain)
    start_xy = terrain.grid_xy_m[int(start_rng.integers(terrain.num_cells))].copy()
    strategy.reset(grid, start_xy.copy(), strategy_rng)
    mover.reset(terrain, start_xy.copy())
    for callback in callbacks:
        callback.on_start(terrain, grid, start_xy, samples)

    records: list[Sample] = []
    rms: list[float | None] = []
    mean_variance: list[float | None] = []
    fit_seconds: list[float | None] = []
    predict_seconds: list[float | None] = []
    unreached: list[int] = []
    position = start_xy.copy()
    mean = variance = None
    model_grid = terrain.grid_xy_m / terrain.metres_per_unit

    for index in range(samples):
        sampled_xy = np.array([s.xy_m for s in records]).reshape(-1, 2)
        observation = Observation(
            grid=grid,
            step=index,
            position_xy_m=position.copy(),
            sampled_xy_m=sampled_xy,
            planned_xy_m=np.array([s.planned_xy_m for s in records]).reshape(-1, 2),
            sampled_values=np.array([s.value for s in records]),
            sampled_cells=np.array([s.cell for s in records], dtype=np.int64),
            mean=None if mean is None else mean.copy(),
            variance=None if variance is None else variance.copy(),
            unreached=tuple(unreached),
        )
        waypoint, rejection = _validated_waypoint(strategy.propose(observation), terrain)
        if waypoint is None:
            # An unusable proposal never reaches the rover: take the nearest unsampled cell.
            free = np.flatnonzero(~observation.sampled_mask)
            waypoint = terrain.grid_xy_m[
                free[np.argmin(np.sum((terrain.grid_xy_m[free] - position) ** 2, 1))]
            ]
        move = mover.move(waypoint)
        position = np.asarray(move.xy_m, dtype=np.float64)
        truth = float(terrain.science_at(position))
        if not math.isfinite(truth):
            # Stopped in a data gap: measure at the nearest cell that has data.
            truth = float(terrain.truth[grid.nearest(position)])
        value = truth + noise_sd * float(noise_rng.standard_normal())
        sample = Sample(
            index=index,
            planned_xy_m=np.asarray(waypoint, dtype=np.float64).copy(),
            xy_m=position.copy(),
            cell=grid.nearest(position),
            value=value,
            truth=truth,
            reached=move.reached,
            rejected_waypoint=rejection,
            leg=dict(move.info) if move.info else None,
        )
        records.append(sample)
        if not move.reached:
            unreached.append(index)

        error = spread = None
        if index + 1 >= seed_samples:
            X = np.array([s.xy_m for s in records]) / terrain.metres_per_unit
            y = np.array([s.value for s in records])
            tic = time.perf_counter()
            if fitter is None:
                model.fit(X, y)
                seconds = time.perf_counter() - tic
            else:
                seconds = fitter(model, X, y)
            toc = time.perf_counter()
            mean, variance = model.predict(model_grid)
            fit_seconds.append(seconds)
            predict_seconds.append(time.perf_counter() - toc)
            error = rms_error(mean, terrain.truth)
            spread = float(np.mean(variance))
            for callback in callbacks:
                if hasattr(callback, "on_prediction"):
                    callback.on_prediction(index, mean, variance)
        else:
            fit_seconds.append(None)
            predict_seconds.append(None)
        rms.append(error)
        mean_variance.append(spread)
        for callback in callbacks:
            callback.on_sample(sample, error, spread)

    fitted = [e for e in rms if e is not None]
    convergence = settling_convergence(fitted)
    visited = np.array([s.xy_m for s in records]).reshape(-1, 2)
    first_fit = len(rms) - len(fitted)
    distance_3d_m, unknown_height = distance_3d(visited, terrain.height_at(visited))
    result = EpisodeResult(
        samples=records,
        rms=rms,
        mean_variance=mean_variance,
        fit_seconds=fit_seconds,
        predict_seconds=predict_seconds,
        grid_distance_m=cumulative_path_length(visited).tolist(),
        grid_distance_3d_m=distance_3d_m,
        convergence=convergence,
        convergence_sample_index=None if convergence.index is None else first_fit + convergence.index,
        min_location_error_m=None
        if mean is None
        else min_location_error(terrain.grid_xy_m, mean, terrain.true_min_xy_m),
        start_xy_m=start_xy,
        final_mean=mean,
        final_variance=variance,
        wall_seconds=time.perf_counter() - started,
        null_reasons={} if unknown_height is None else {"grid_distance_3d_m": unknown_height},
    )
    for callback in callbacks:
        callback.on_end(result)
    return result
