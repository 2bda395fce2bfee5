"""One run from a configuration to a run folder with ``metrics.json``."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import sys
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from rover_sim.episode import (
    DEFAULT_SEED_SAMPLES,
    EpisodeCallback,
    EpisodeResult,
    Fitter,
    Sample,
    run_episode,
)
from rover_sim.errors import UserError
from rover_sim.registry import build, make_model, make_strategy, make_terrain
from terrains.atomic import atomic_path
from terrains.base import Terrain

__all__ = ["RunConfig", "load_terrain", "execute", "metrics_document", "write_json_atomic", "MODES"]

MODES = ("physics", "grid")


@dataclass(frozen=True)
class RunConfig:
    """What to run. Terrain: a registry name, or ``dem`` (and ``science``) GeoTIFF paths."""

    terrain: str = "parabola"
    model: str = "gp"
    strategy: str = "active"
    seed: int = 0
    mode: str = "physics"
    samples: int | None = None
    noise_variance: float = 0.0
    horizon: str | None = None
    stride: int | None = None
    seed_samples: int = DEFAULT_SEED_SAMPLES
    terrain_options: dict[str, Any] = field(default_factory=dict)
    model_options: dict[str, Any] = field(default_factory=dict)
    strategy_options: dict[str, Any] = field(default_factory=dict)
    dem: str | None = None
    science: str | None = None
    speed_limit_m_s: float | None = None
    gravity_m_s2: float | None = None
    timestep_s: float | None = None
    world_scale: float | None = None
    render: bool = True
    frame_rate_hz: float = 0.5

    def validate(self) -> None:
        if self.mode not in MODES:
            raise UserError(f"unknown mode {self.mode!r}; expected one of {', '.join(MODES)}")
        if not (isinstance(self.noise_variance, (int, float)) and math.isfinite(self.noise_variance)):
            raise UserError(f"noise variance must be a finite number >= 0, got {self.noise_variance!r}")
        if self.noise_variance < 0:
            raise UserError(f"noise variance must be >= 0, got {self.noise_variance!r}")
        if self.seed < 0:
            raise UserError(f"seed must be >= 0, got {self.seed}")
        if self.seed_samples < 1:
            raise UserError(f"seed samples must be >= 1, got {self.seed_samples}")
        if self.samples is not None and self.samples < self.seed_samples:
            raise UserError(
                f"samples must be at least the {self.seed_samples} seed samples "
                f"(the count includes them), got {self.samples}"
            )
        if self.science and not self.dem:
            raise UserError("--science needs --dem")
        for name, value in (("speed limit", self.speed_limit_m_s), ("gravity", self.gravity_m_s2)):
            if value is not None and not (math.isfinite(value) and value > 0):
                raise UserError(f"{name} must be a positive number, got {value!r}")
        if self.timestep_s is not None:
            self._check_timestep()
        if self.world_scale is not None and not (
            math.isfinite(self.world_scale) and 0 < self.world_scale <= 1
        ):
            raise UserError(f"world scale must be in (0, 1], got {self.world_scale!r}")
        if self.mode != "physics" and (self.speed_limit_m_s or self.gravity_m_s2 or self.timestep_s):
            raise UserError("--speed-limit, --gravity and --timestep apply to --mode physics only")

    def _check_timestep(self) -> None:
        from rover_sim.scene import DEFAULT_TIMESTEP_S, MAX_TIMESTEP_S

        value = self.timestep_s
        if isinstance(value, bool) or not (
            isinstance(value, (int, float)) and math.isfinite(value) and 0 < value <= MAX_TIMESTEP_S
        ):
            raise UserError(
                f"physics timestep must be in (0, {MAX_TIMESTEP_S:g}] s (default {DEFAULT_TIMESTEP_S:g}), "
                f"got {value!r}"
            )


def load_terrain(config: RunConfig) -> Terrain:
    """The configured terrain: from GeoTIFFs when ``dem`` is set, else from the registry."""
    if config.dem:
        from terrains.geotiff import terrain_from_geotiff

        factory = functools.partial(terrain_from_geotiff, config.dem, config.science)
        return build(factory, config.terrain_options, "GeoTIFF terrain", config.dem)
    options = dict(config.terrain_options)
    if config.world_scale is not None:
        options["world_scale"] = config.world_scale
    return make_terrain(config.terrain, **options)


def _version() -> str:
    try:
        return metadata.version("rover-sim")
    except metadata.PackageNotFoundError:
        return "unknown"


def _xy(a: np.ndarray) -> list[float]:
    return [float(a[0]), float(a[1])]


def _sample_dict(sample: Sample) -> dict[str, Any]:
    entry: dict[str, Any] = {
        "index": sample.index,
        "planned_xy": _xy(sample.planned_xy_m),
        "xy": _xy(sample.xy_m),
        "cell": sample.cell,
        "value": sample.value,
        "truth": sample.truth,
        "reached": sample.reached,
    }
    if sample.rejected_waypoint is not None:
        entry["rejected_waypoint"] = sample.rejected_waypoint
    if sample.leg is not None:
        entry["leg"] = sample.leg
    return entry


def metrics_document(
    config: RunConfig,
    terrain: Terrain,
    result: EpisodeResult,
    *,
    model_options: dict[str, Any],
    strategy_options: dict[str, Any],
) -> dict[str, Any]:
    """The ``metrics.json`` content (every key is documented in the README)."""
    convergence = result.convergence
    index = result.convergence_sample_index
    document = {
        "schema_version": 1,
        "rover_sim_version": _version(),
        "terrain": terrain.name,
        "terrain_options": config.terrain_options,
        "model": config.model,
        "model_options": model_options,
        "strategy": config.strategy,
        "strategy_options": strategy_options,
        "seed": config.seed,
        "mode": config.mode,
        "noise_variance": config.noise_variance,
        "seed_samples": config.seed_samples,
        "metres_per_unit": terrain.metres_per_unit,
        "grid_spacing_m": terrain.grid_spacing_m,
        "grid_shape": list(terrain.grid_shape),
        "grid_cells": terrain.num_cells,
        "start_xy": _xy(result.start_xy_m),
        "true_min_xy": _xy(terrain.true_min_xy_m),
        "samples": [_sample_dict(s) for s in result.samples],
        "rms": result.rms,
        "mean_variance": result.mean_variance,
        "fit_seconds": result.fit_seconds,
        "predict_seconds": result.predict_seconds,
        "grid_distance_m": result.grid_distance_m,
        "grid_distance_3d_m": result.grid_distance_3d_m,
        "convergence": {
            "converged": convergence.converged,
            "index": index,
            "rms": convergence.rms,
            "grid_distance_m": None if index is None else result.grid_distance_m[index],
            "grid_distance_3d_m": None if index is None else result.grid_distance_3d_m[index],
        },
        "min_location_error_m": result.min_location_error_m,
        "rejected_waypoints": sum(s.rejected_waypoint is not None for s in result.samples),
        "wall_seconds": result.wall_seconds,
    }
    if config.mode == "physics":
        from rover_sim.physics import physical_metrics

        physical = physical_metrics([s.leg for s in result.samples], index)
        document["convergence"]["physical_distance_m"] = physical.pop("physical_distance_m_at_convergence")
        document.update(physical)
        document["gravity_m_s2"] = mover_gravity(config, terrain)
        document["timestep_s"] = mover_timestep(config)
    return document


def mover_gravity(config: RunConfig, terrain: Terrain) -> float:
    """Gravity the physics ran with, m/s^2."""
    return terrain.gravity_m_s2 if config.gravity_m_s2 is None else float(config.gravity_m_s2)


def mover_timestep(config: RunConfig) -> float:
    """Physics step the run used, s."""
    from rover_sim.scene import DEFAULT_TIMESTEP_S

    return DEFAULT_TIMESTEP_S if config.timestep_s is None else float(config.timestep_s)


def write_json_atomic(path: Path, document: dict[str, Any]) -> None:
    """Write JSON so that a crash leaves either the old file or the new one, never half."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as temporary:
        temporary.write_text(json.dumps(document, indent=1, allow_nan=False) + "\n")


def write_npz_atomic(path: Path, **arrays: np.ndarray) -> None:
    """Write a compressed ``.npz`` through a temporary file and a rename."""
    with atomic_path(path, suffix=".npz") as temporary:
        np.savez_compressed(temporary, **arrays)


#: Everything a run writes into its folder (``rover-sim report`` adds report.json).
RUN_FILES = ("metrics.json", "run.mcap", "prediction.npz", "video.mp4", "maps.png", "curves.png",
             "trajectory.png", "report.json")  # fmt: skip


def prepare_out_dir(out: Path, *, overwrite: bool, check_only: bool = False) -> None:
    """Make sure ``out`` can take a run: refuse to replace an earlier run silently.

    ``check_only``: only refuse (an existing run, a file in the way); create nothing.
    """
    if out.exists() and not out.is_dir():
        raise UserError(f"output path {str(out)!r} exists and is not a folder")
    earlier = [name for name in RUN_FILES if (out / name).exists()]
    if earlier and not overwrite:
        what = "a run" if "metrics.json" in earlier else "an unfinished run"
        raise UserError(
            f"{str(out)!r} already holds {what} ({', '.join(earlier)}); pass --overwrite or choose another --out"
        )
    if check_only:
        return
    try:
        out.mkdir(parents=True, exist_ok=True)
        # --overwrite: nothing of the earlier run may survive to be mistaken for this one's.
        for name in earlier:
            (out / name).unlink()
        probe = out / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise UserError(f"cannot write to output folder {str(out)!r}: {error.strerror or error}") from error


class ProgressBar(EpisodeCallback):
    """A progress bar on stderr with the latest RMS error."""

    def __init__(self, label: str) -> None:
        self.label = label

    def on_start(self, terrain, grid, start_xy_m, total) -> None:  # type: ignore[no-untyped-def]
        from tqdm import tqdm

        self.bar = tqdm(
            total=total, desc=self.label, unit="sample", file=sys.stderr, mininterval=0.5, leave=False
        )

    def on_sample(self, sample, rms, mean_variance) -> None:  # type: ignore[no-untyped-def]
        if rms is not None:
            self.bar.set_postfix_str(f"rms {rms:.4f}", refresh=False)
        self.bar.update(1)

    def on_end(self, result) -> None:  # type: ignore[no-untyped-def]
        self.bar.close()


class RunFilm:
    """Turns the renderer's frames into the run's video and the log's camera images.

    Each frame time gives one video frame with the chase view (left) beside the overhead
    view (right), and one JPEG per camera in ``run.mcap``.
    """

    CAMERAS = ("chase", "overhead")
    JPEG_QUALITY = 85
    #: Shadows and anti-aliasing double the cost of a frame on a CPU renderer; a run's film
    #: does without them so that rendering keeps up with the physics.
    RENDER_OPTIONS = {"shadows": False, "multisamples": 0}

    def __init__(self, path: Path, recorder: Any) -> None:
        self.path = path
        self.recorder = recorder
        self._pending: dict[str, np.ndarray] = {}
        self._video: Any = None

    def add(self, camera: str, time_s: float, rgb: np.ndarray) -> None:
        """Take one rendered (h, w, 3) uint8 frame of ``camera`` at simulated ``time_s``."""
        import io

        from PIL import Image

        buffer = io.BytesIO()
        Image.fromarray(rgb).save(buffer, format="JPEG", quality=self.JPEG_QUALITY)
        self.recorder.add_image(camera, time_s, buffer.getvalue(), "jpeg")
        self._pending[camera] = rgb
        if len(self._pending) == len(self.CAMERAS):
            frame = np.hstack([self._pending[name] for name in self.CAMERAS])
            self._pending.clear()
            if self._video is None:
                from rover_sim.video import VideoWriter

                self._video = VideoWriter(self.path, frame.shape[1], frame.shape[0])
            self._video.append(frame)

    def close(self) -> None:
        if self._video is not None:
            self._video.close()


def run_metadata(
    config: RunConfig, *, model_options: dict[str, Any], strategy_options: dict[str, Any]
) -> dict[str, dict[str, str]]:
    """The run's configuration and software versions, as string records for the MCAP log."""
    import platform

    versions = {"rover-sim": _version(), "python": platform.python_version()}
    for package in ("numpy", "torch", "gpytorch", "mujoco", "dm-control", "mcap"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = "not installed"
    settings = {key: json.dumps(value) for key, value in dataclasses.asdict(config).items()}
    settings["resolved_model_options"] = json.dumps(model_options)
    settings["resolved_strategy_options"] = json.dumps(strategy_options)
    return {"config": settings, "versions": versions}


def build_parts(config: RunConfig, terrain: Terrain) -> tuple[int, Any, Any]:
    """The sample count, strategy and model of ``config`` on ``terrain``, checked.

    Raises:
        UserError (or another user-error type): a bad count, name or option.
    """
    samples = config.samples if config.samples is not None else terrain.default_samples
    if samples > terrain.num_cells:
        raise UserError(
            f"samples={samples} is more than the {terrain.num_cells} planning cells of {terrain.name!r}"
        )
    # --horizon and --stride are strategy options; a strategy that lacks one rejects it.
    strategy_options = dict(config.strategy_options)
    for key, value in (("horizon", config.horizon), ("stride", config.stride)):
        if value is not None:
            strategy_options[key] = value
    strategy = make_strategy(
        config.strategy, offered={"stride": terrain.science_blind_stride}, **strategy_options
    )
    model = make_model(config.model, seed=config.seed, **config.model_options)
    return samples, strategy, model


def execute(
    config: RunConfig,
    out: Path | None,
    *,
    overwrite: bool = False,
    callbacks: list[EpisodeCallback] | None = None,
    terrain: Terrain | None = None,
    record: bool = True,
    fitter: Fitter | None = None,
) -> dict[str, Any]:
    """Run ``config``; returns the metrics document.

    With ``out`` set, the run folder gets ``run.mcap`` (written while the run goes),
    ``metrics.json`` and ``prediction.npz``, and unless ``config.render`` is off, the
    figures and (physics mode) ``video.mp4``. ``record=False`` writes only the last two.
    ``fitter`` does the model's fits instead of the model (`run_episode`).
    """
    config.validate()
    if out is not None and not overwrite:
        prepare_out_dir(out, overwrite=False, check_only=True)  # refuse early, before the work below
    terrain = terrain if terrain is not None else load_terrain(config)
    samples, strategy, model = build_parts(config, terrain)
    if out is not None:  # only once the inputs are known to be good: bad input writes nothing
        prepare_out_dir(out, overwrite=overwrite)
    callbacks = list(callbacks or [])
    observers: list[Any] = []
    recorder = frames = film = None
    if out is not None and record:
        from rover_sim.telemetry import McapRecorder

        metadata = run_metadata(
            config,
            model_options=dict(model.options()),
            strategy_options=dict(strategy.options()) if hasattr(strategy, "options") else {},
        )
        recorder = McapRecorder(out / "run.mcap", metadata=metadata)
        callbacks.append(recorder)
        observers.append(recorder)
        if config.render and config.mode == "physics":
            from rover_sim.render import FrameRecorder

            film = RunFilm(out / "video.mp4", recorder)
            frames = FrameRecorder(
                cameras=RunFilm.CAMERAS, fps=config.frame_rate_hz, on_frame=film.add, **RunFilm.RENDER_OPTIONS
            )
            callbacks.append(frames)
            observers.append(frames)
    mover = None
    if config.mode == "physics":
        from rover_sim.controller import ControllerParams
        from rover_sim.physics import PhysicsMover, PhysicsOptions

        controller = ControllerParams(
            **({} if config.speed_limit_m_s is None else {"speed_limit_m_s": config.speed_limit_m_s})
        )
        options = PhysicsOptions(
            controller=controller,
            gravity_m_s2=config.gravity_m_s2,
            timestep_s=mover_timestep(config),
        )
        mover = PhysicsMover(options=options, observers=observers)
    try:
        result = run_episode(
            terrain,
            model,
            strategy,
            seed=config.seed,
            samples=samples,
            noise_variance=float(config.noise_variance),
            seed_samples=config.seed_samples,
            mover=mover,
            callbacks=callbacks,
            fitter=fitter,
        )
    finally:
        # The video and the log are closed whatever happened, so what was written stays readable.
        for closing in (frames, film, recorder):
            if closing is not None:
                closing.close()
    document = metrics_document(
        config,
        terrain,
        result,
        model_options=dict(model.options()),
        strategy_options=dict(strategy.options()) if hasattr(strategy, "options") else {},
    )
    if out is not None:
        prediction = _prediction_arrays(terrain, result)
        write_npz_atomic(out / "prediction.npz", **prediction)
        if config.render and record:
            from rover_sim.figures import run_figures

            track = None if recorder is None else recorder.track_xy
            run_figures(
                document,
                prediction,
                out,
                terrain_elevation=terrain.elevation,
                track_xy=track,
                field_label=_field_label(terrain),
            )
        write_json_atomic(out / "metrics.json", document)
    return document


def _field_label(terrain: Terrain) -> str:
    return f"{terrain.field_name} ({terrain.field_units})" if terrain.field_units else terrain.field_name


def _prediction_arrays(terrain: Terrain, result: EpisodeResult) -> dict[str, np.ndarray]:
    nothing = np.full(terrain.num_cells, np.nan)
    return {
        "grid_xy_m": terrain.grid_xy_m,
        "grid_cells": terrain.grid_cells,
        "truth": terrain.truth,
        "mean": nothing if result.final_mean is None else result.final_mean,
        "variance": nothing if result.final_variance is None else result.final_variance,
    }
