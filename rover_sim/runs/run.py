"""One run from a configuration to a run folder with ``metrics.json``."""

from __future__ import annotations

import dataclasses
import functools
import json
import shutil
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from models import numerics
from rover_sim.episode import Episode, EpisodeCallback, EpisodeResult, Fitter, Sample
from rover_sim.episode.metrics import (
    SLIP_KEYS,
    budget_metrics,
    common_error_metrics,
    null_non_finite,
    physical_metrics,
    rms_by_roughness,
    slip_null_reasons,
)
from rover_sim.episode.orbital import map_seed, orbital_map, rough_slope_deg, terrain_view
from rover_sim.errors import UserError
from rover_sim.files import write_json_atomic, write_npz_atomic
from rover_sim.records.metrics_file import (
    SCHEMA_VERSION,
    BudgetErrorRecord,
    BudgetRecord,
    BudgetStop,
    ConvergenceRecord,
    EnergyTerms,
    MetricsDocument,
    OrbitalMapRecord,
    PhysicsConvergence,
    PhysicsMetrics,
    ProjectionRecord,
    RoughnessErrorRecord,
    SampleCost,
    SampleRecord,
    SpentConvergence,
    SpentMetrics,
    TimeTerms,
    as_json,
)
from rover_sim.registry import build_terrain, make_model, make_strategy, make_terrain, options_of
from rover_sim.runs.options import RunConfig
from rover_sim.sim.rover import make_rover
from rover_sim.sim.soil import make_soil
from rover_sim.sim.timing import DEFAULT_TIMESTEP_S
from terrains.base import GRAVITY_M_S2, Terrain

__all__ = [
    "Run",
    "RunSetup",
    "execute",
    "load_terrain",
    "metrics_document",
    "metrics_record",
    "rover_sim_version",
    "start_run",
]


def load_terrain(config: RunConfig) -> Terrain:
    """The configured terrain: from GeoTIFFs when ``dem`` is set, else from the registry."""
    if config.dem:
        from terrains.geotiff import terrain_from_geotiff

        factory = functools.partial(terrain_from_geotiff, config.dem, config.science)
        return build_terrain(factory, config.resolved_terrain_options, "GeoTIFF terrain", config.dem)
    options = dict(config.terrain_options)
    if config.world_scale is not None:
        options["world_scale"] = config.world_scale
    return make_terrain(config.terrain, **options)


def rover_sim_version() -> str:
    """The installed rover-sim's version ("unknown" from a source tree that is not installed)."""
    try:
        return metadata.version("rover-sim")
    except metadata.PackageNotFoundError:
        return "unknown"


def _xy(a: np.ndarray) -> tuple[float, float]:
    return (float(a[0]), float(a[1]))


def sample_record(sample: Sample) -> SampleRecord:
    """One sample as metrics.json writes it."""
    leg = sample.leg if sample.leg is not None else None
    if leg is None and sample.stopped_by is not None:
        leg = BudgetStop(stopped_by=sample.stopped_by)  # a grid leg that a budget stopped
    return SampleRecord(
        index=sample.index,
        planned_xy=_xy(sample.planned_xy_m),
        xy=_xy(sample.xy_m),
        cell=sample.cell,
        value=sample.value,
        truth=sample.truth,
        reached=sample.reached,
        rejected_waypoint=sample.rejected_waypoint,
        leg=leg,
        cost=None if sample.cost is None else SampleCost(**sample.cost),
    )


def sample_dict(sample: Sample) -> dict[str, Any]:
    """One sample as metrics.json writes it, as JSON."""
    return as_json(sample_record(sample))


def metrics_record(
    config: RunConfig,
    terrain: Terrain,
    result: EpisodeResult,
    *,
    model_options: dict[str, Any],
    strategy_options: dict[str, Any],
) -> MetricsDocument:
    """The run's typed ``metrics.json`` (`rover_sim.records.metrics_file`), before NaNs
    become nulls (`metrics_document` writes it)."""
    convergence = result.convergence
    index = result.convergence_sample_index
    physics = config.mode == "physics"
    legs = [s.leg for s in result.samples]
    physical = physical_metrics(legs, index) if physics else None
    costs = [s.cost for s in result.samples]
    spent, reasons = budget_metrics(
        rms=result.rms,
        # An episode run without the rover's power model (a test's) has no battery to price.
        costs=costs if physics and all(cost is not None for cost in costs) else None,
        driven_m=[] if result.ledger is None else result.ledger.distance_m,
        failed_legs=sum(physical["failed_legs"].values()) if physical is not None else None,
        convergence_index=index,
    )
    spent_convergence = spent.pop("convergence", None)
    # The error on one footing for every run: over the whole budget, and on rough and smooth
    # ground apart (rough judged on the true ground: a measure, never a strategy's input).
    over_budget, over_budget_reasons = common_error_metrics(
        rms=result.rms,
        values=[s.value for s in result.samples],
        truth=terrain.truth,
        budget=config.budget.as_dict(),
        sample_budget=config.samples if config.samples is not None else terrain.default_samples,
        total_j=spent.get("energy_terms_j", {}).get("total_j"),
        total_s=spent.get("time_terms_s", {}).get("total_s"),
        driven_m=spent["driven_distance_m"],
    )
    by_roughness, roughness_reasons = rms_by_roughness(
        result.final_mean, terrain.truth, rough_slope_deg(terrain, terrain.elevation)
    )
    reasons.update(over_budget_reasons)
    reasons.update({f"rms_by_roughness.{key}": why for key, why in roughness_reasons.items()})
    physics_metrics = None
    if physical is not None:
        power = None if result.ledger is None else result.ledger.power
        physical_at_convergence = physical.pop("physical_distance_m_at_convergence")
        physics_metrics = PhysicsMetrics(
            **physical,
            body=config.body,
            rover=config.rover,
            soil=mover_soil(config, terrain),
            soil_draw=physics_ground(config, terrain)[2],
            stuck_cost_s=float(config.stuck_cost_s),
            tip_over_ends_run=config.tip_over_ends_run,
            gravity_m_s2=mover_gravity(config, terrain),
            timestep_s=mover_timestep(config),
            power_model=power,  # the power model the run's books were kept with
        )
    driven = spent.pop("driven_distance_m")
    if physical is not None:
        reasons.update(
            slip_null_reasons(
                {key: getattr(physics_metrics, key) for key in SLIP_KEYS}, [s.leg for s in result.samples]
            )
        )
    return MetricsDocument(
        schema_version=SCHEMA_VERSION,
        rover_sim_version=rover_sim_version(),
        terrain=terrain.name,
        terrain_options=config.resolved_terrain_options,
        model=config.model,
        model_options=model_options,
        strategy=config.strategy,
        strategy_options=strategy_options,
        seed=config.seed,
        mode=config.mode,
        noise_variance=config.noise_variance,
        seed_samples=config.seed_samples,
        metres_per_unit=terrain.metres_per_unit,
        grid_spacing_m=terrain.grid_spacing_m,
        grid_shape=tuple(terrain.grid_shape),
        grid_cells=terrain.num_cells,
        start_xy=_xy(result.start_xy_m),
        true_min_xy=_xy(terrain.true_min_xy_m),
        samples=tuple(sample_record(s) for s in result.samples),
        rms=tuple(result.rms),
        mean_variance=tuple(result.mean_variance),
        fit_seconds=tuple(result.fit_seconds),
        predict_seconds=tuple(result.predict_seconds),
        grid_distance_m=tuple(result.grid_distance_m),
        grid_distance_3d_m=tuple(result.grid_distance_3d_m),
        convergence=ConvergenceRecord(
            converged=convergence.converged,
            index=index,
            rms=convergence.rms,
            grid_distance_m=None if index is None else result.grid_distance_m[index],
            grid_distance_3d_m=None if index is None else result.grid_distance_3d_m[index],
            physics=None
            if physical is None
            else PhysicsConvergence(physical_distance_m=physical_at_convergence),
            spent=None if spent_convergence is None else SpentConvergence(**spent_convergence),
        ),
        min_location_error_m=result.min_location_error_m,
        rms_over_budget=BudgetErrorRecord(**over_budget),
        rms_by_roughness=RoughnessErrorRecord(**by_roughness),
        rejected_waypoints=sum(s.rejected_waypoint is not None for s in result.samples),
        wall_seconds=result.wall_seconds,
        ended_by=result.ended_by,
        budget=BudgetRecord(**config.budget.as_dict()),
        compute_flop=tuple(s.compute_flop for s in result.samples),
        # The terrain's map projection (a GeoTIFF's, the lunar swath's); None: no map.
        projection=None if terrain.projection is None else ProjectionRecord(**terrain.projection.as_dict()),
        orbital_map=OrbitalMapRecord(product=config.map_product, **config.resolved_map.as_dict()),
        # The numerical mode the models computed in: whether this run's numbers are the ones
        # every x86-64 machine gets for its seed.
        numerics=numerics.current(),
        physics=physics_metrics,
        driven_distance_m=tuple(driven),
        spent=None
        if not spent
        else SpentMetrics(
            energy_terms_j=EnergyTerms(**spent["energy_terms_j"]),
            time_terms_s=TimeTerms(**spent["time_terms_s"]),
            battery_energy_j=spent["battery_energy_j"],
            mission_time_s=spent["mission_time_s"],
            rms_energy_auc=spent["rms_energy_auc"],
            failed_legs_per_km=spent["failed_legs_per_km"],
        ),
        null_reasons={**result.null_reasons, **reasons},
    )


def metrics_document(record: MetricsDocument) -> dict[str, Any]:
    """The ``metrics.json`` content of a run's record (`metrics_record`; every key is
    documented in docs/metrics.md), no number NaN: nulls with their reasons."""
    document = record.to_json()
    return null_non_finite(document, document.pop("null_reasons", {}))


def mover_gravity(config: RunConfig, terrain: Terrain) -> float:
    """Gravity the physics runs with, m/s^2: ``--gravity``, else ``--body``'s, else the terrain's."""
    if config.gravity_m_s2 is not None:
        return float(config.gravity_m_s2)
    return GRAVITY_M_S2[config.body] if config.body is not None else terrain.gravity_m_s2


def mover_soil(config: RunConfig, terrain: Terrain) -> str:
    """The soil the physics runs on: ``--soil``, else the terrain's default."""
    return config.soil if config.soil is not None else terrain.default_soil


#: The spawn key of the soil draw's random stream (`physics_ground`), apart from the
#: episode's own (the start, the strategy and the noise: `rover_sim.episode.Episode`).
SOIL_DRAW_STREAM = 26


def physics_ground(config: RunConfig, terrain: Terrain) -> tuple[Any, Any, Any]:
    """The soil the strategies' cost prior knows (the nominal one, `mover_soil`), the one
    the wheels drive on, and the draw (`rover_sim.sim.soil.SoilDraw`) that made it, or None:
    with ``--soil-variation`` a soil drawn from the nominal one's published ranges, from the
    run's seed; else the nominal soil itself.

    Raises:
        UserError: a bad soil name, or a variation asked of a soil without published ranges.
    """
    from rover_sim.sim.soil import ReeceSoil, drawn_soil

    name = mover_soil(config, terrain)
    nominal = make_soil(name)
    if not config.soil_variation:
        return nominal, nominal, None
    if not isinstance(nominal, ReeceSoil):
        raise UserError(
            f"--soil-variation draws a Wong-Reece soil from its published ranges; the soil {name!r} is "
            f"{type(nominal).__name__}: give a Wong-Reece soil (see `rover-sim list`)"
        )
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(SOIL_DRAW_STREAM,)))
    driven, draw = drawn_soil(nominal, rng)
    return nominal, driven, draw


def mover_timestep(config: RunConfig) -> float:
    """Physics step the run used, s."""
    return DEFAULT_TIMESTEP_S if config.timestep_s is None else float(config.timestep_s)


#: Everything a run writes into its folder (``rover-sim report`` adds report.json; ``--ros2``
#: the bag folder, `ROS2_BAG`).
ROS2_BAG = "ros2"
RUN_FILES = ("metrics.json", "run.mcap", "prediction.npz", "video.mp4", "maps.png", "curves.png", "legs.png",
             "energy.png", "trajectory.png", "report.json", ROS2_BAG)  # fmt: skip


def prepare_out_dir(out: Path, *, overwrite: bool, check_only: bool = False) -> None:
    """Make sure ``out`` can take a run: refuse to replace an earlier run silently.

    ``check_only``: only refuse (an existing run, a file in the way); create nothing.
    """
    if out.exists() and not out.is_dir():
        raise UserError(f"output path {str(out)!r} exists and is not a folder")
    from rover_sim.records.ros2 import is_bag

    # A folder named like the bag that is no bag (a ROS workspace, say) is not the run's.
    earlier = [
        name for name in RUN_FILES if (out / name).exists() and (name != ROS2_BAG or is_bag(out / name))
    ]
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
            if (out / name).is_dir():
                shutil.rmtree(out / name)  # the bag folder
            else:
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


def run_metadata(
    config: RunConfig,
    *,
    model_options: dict[str, Any],
    strategy_options: dict[str, Any],
    soil: str | None = None,
    soil_draw: Any = None,
) -> dict[str, dict[str, str]]:
    """The run's configuration and software versions, as string records for the MCAP log."""
    import platform

    versions = {"rover-sim": rover_sim_version(), "python": platform.python_version()}
    for package in ("numpy", "torch", "gpytorch", "mujoco", "dm-control", "mcap"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = "not installed"
    settings = {key: json.dumps(value) for key, value in dataclasses.asdict(config).items()}
    settings["resolved_model_options"] = json.dumps(model_options)
    settings["resolved_strategy_options"] = json.dumps(strategy_options)
    settings["resolved_map"] = json.dumps({"product": config.map_product, **config.resolved_map.as_dict()})
    if soil is not None:
        settings["resolved_soil"] = json.dumps(soil)
    if soil_draw is not None:
        settings["soil_draw"] = json.dumps(soil_draw.as_dict())
    return {"config": settings, "versions": versions}


def build_parts(
    config: RunConfig, terrain: Terrain, *, with_strategy: bool = True
) -> tuple[int, Any, Any, Any, Any]:
    """The sample count, strategy, model, rover and soil (physics mode; else None) of
    ``config`` on ``terrain``, checked. ``with_strategy=False``: no strategy (None), for a
    run whose waypoints come from elsewhere (an environment's agent).

    Raises:
        UserError (or another user-error type): a bad count, name or option.
    """
    samples = config.samples if config.samples is not None else terrain.default_samples
    if samples > terrain.num_cells:
        raise UserError(
            f"samples={samples} is more than the {terrain.num_cells} planning cells of {terrain.name!r}"
        )
    strategy = (
        make_strategy(
            config.strategy,
            offered={"stride": terrain.science_blind_stride, "max_samples": samples},
            **config.resolved_strategy_options,
        )
        if with_strategy
        else None
    )
    if config.ros2:
        from rover_sim.records.ros2 import require_rosbags

        require_rosbags()  # before the run, not when it ends
    model = make_model(config.model, seed=config.seed, **config.model_options)
    rover = make_rover(config.rover) if config.mode == "physics" else None
    soil = physics_ground(config, terrain)[1] if config.mode == "physics" else None
    if rover is not None:
        _check_budget_pays_a_measurement(config, rover.power, config.rover)
    return samples, strategy, model, rover, soil


def _check_budget_pays_a_measurement(config: RunConfig, power: Any, rover_name: str) -> None:
    """Refuse an energy or time budget that cannot pay for one measurement: such a run
    could take no sample at all (the first is taken where the rover stands)."""
    for flag, limit, needed, unit in (
        ("--budget-energy", config.budget_energy_j, power.measurement_j, "J"),
        ("--budget-time", config.budget_time_s, power.measurement_time_s, "s"),
    ):
        if limit is not None and limit < needed:
            raise UserError(
                f"{flag} {limit:g} {unit} cannot pay for one measurement ({needed:g} {unit} on {rover_name}"
                f"{', the hotel load included' if unit == 'J' else ''}), so the run could take no sample; "
                f"give at least {needed:g} {unit}"
            )


class Run:
    """One run assembled from its configuration: the episode (`rover_sim.episode.Episode`)
    with its mover, log, video and callbacks, ready to be stepped; `finish` writes the run
    folder. `start_run` builds it; `execute` drives it with the configured strategy, and
    an environment (`rover_sim.envs`) with an agent's actions, so both write the same files.

    Attributes:
        config, terrain, samples: what runs, where, and how many samples.
        strategy: the configured strategy, or None (``with_strategy=False``).
        model: the learner. episode: the `Episode` being stepped.
        map_view: what the strategy knows of the terrain (`strategies.base.TerrainView`):
            the view of the configured orbital map (`rover_sim.episode.orbital`).
        strategy_options: the options recorded for what chose the waypoints.
    """

    def __init__(self, config: RunConfig, terrain: Terrain, out: Path | None, setup: RunSetup) -> None:
        record, fitter, overwrite = setup.record, setup.fitter, setup.overwrite
        self.config, self.terrain, self.out, self.record = config, terrain, out, record
        self.samples, self.strategy, self.model, rover, soil = build_parts(
            config, terrain, with_strategy=setup.with_strategy
        )
        self.strategy_options = (
            options_of(self.strategy) if setup.strategy_options is None else setup.strategy_options
        )
        # What the strategy knows of the terrain: the orbital map, never the ground it drives on.
        self.map_view = terrain_view(
            terrain, orbital_map(terrain, config.resolved_map, seed=map_seed(config.seed))
        )
        if record and out is not None and config.render and config.mode == "physics":
            from rover_sim.records.render import require_rendering

            require_rendering()  # no GL: one line now, and nothing written
        if config.view:
            from rover_sim.records.viewer import require_viewer

            require_viewer()  # no display: one line now, and nothing written
        if out is not None and config.ros2 and record:
            from rover_sim.records.ros2 import check_bag_dir

            check_bag_dir(out / ROS2_BAG, overwrite=True)  # a folder in the bag's way: refused now
        self.recorder = self._frames = self._film = None
        self._viewer = None
        self._closed = False
        self.live, self._owns_live = self._live_server(config, setup, out)
        callbacks = list(setup.callbacks)
        observers: list[Any] = []
        try:  # anything that fails from here closes what was opened (the live server too)
            if out is not None:  # only once the inputs are known to be good: bad input writes nothing
                prepare_out_dir(out, overwrite=overwrite)
            if out is not None and record:
                from rover_sim.records.recorder import McapRecorder

                metadata = run_metadata(
                    config,
                    model_options=options_of(self.model),
                    strategy_options=self.strategy_options,
                    soil=mover_soil(config, terrain) if config.mode == "physics" else None,
                    soil_draw=physics_ground(config, terrain)[2] if config.mode == "physics" else None,
                )
                self.recorder = McapRecorder(out / "run.mcap", metadata=metadata, live=self.live)
                callbacks.append(self.recorder)
                observers.append(self.recorder)
                if config.render and config.mode == "physics":
                    from rover_sim.records.film import RunFilm
                    from rover_sim.records.render import FrameRecorder

                    self._film = RunFilm(
                        out / "video.mp4", self.recorder, budget_energy_j=config.budget_energy_j
                    )
                    callbacks.append(self._film)  # the video's labels follow the samples
                    self._frames = FrameRecorder(
                        cameras=RunFilm.CAMERAS,
                        fps=config.frame_rate_hz,
                        on_frame=self._film.add,
                        **RunFilm.RENDER_OPTIONS,
                    )
                    callbacks.append(self._frames)
                    observers.append(self._frames)
            if config.view:
                from rover_sim.records.viewer import LiveViewer

                self._viewer = LiveViewer()
                callbacks.append(self._viewer)
                observers.append(self._viewer)
            mover = None
            cost_prior = None
            if config.mode == "physics":
                from rover_sim.sim.controller import ControllerParams
                from rover_sim.sim.costs import leg_cost_prior
                from rover_sim.sim.physics import PhysicsMover, PhysicsOptions

                controller = ControllerParams(
                    **({} if config.speed_limit_m_s is None else {"speed_limit_m_s": config.speed_limit_m_s})
                )
                options = PhysicsOptions(
                    controller=controller,
                    gravity_m_s2=mover_gravity(config, terrain),
                    timestep_s=mover_timestep(config),
                )
                mover = PhysicsMover(options=options, observers=observers, rover=rover, soil=soil)
                known_soil = physics_ground(config, terrain)[0]  # the nominal soil, whatever was drawn
                cost_prior = leg_cost_prior(
                    rover, known_soil, gravity_m_s2=options.gravity_m_s2, speed_m_s=controller.speed_limit_m_s
                )
            self.episode = Episode(
                terrain,
                self.model,
                seed=config.seed,
                samples=self.samples,
                noise_variance=float(config.noise_variance),
                seed_samples=config.seed_samples,
                mover=mover,
                callbacks=callbacks,
                fitter=fitter,
                budget=config.budget,
                power=None if rover is None else rover.power,
                cost_prior=cost_prior,
                recovery_s=float(config.stuck_cost_s),
                tip_over_ends_run=config.tip_over_ends_run,
                view=self.map_view,
                start_xy_m=setup.start_xy_m,
            )
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _live_server(config: RunConfig, setup: RunSetup, out: Path | None) -> tuple[Any, bool]:
        """The live server the log goes to as well (the caller's, or one started for
        ``config.live``), and whether this run owns it; (None, False) without one."""
        if config.live is None and setup.live is None:
            return None, False
        if out is None or not setup.record:
            raise UserError(
                "--live serves the run's log as it is written, so it needs the log: give the run an output "
                "folder (out) and keep recording on"
            )
        if setup.live is not None:
            return setup.live, False
        from rover_sim.records.live import LiveAddress, LiveServer

        server = LiveServer(LiveAddress.parse(config.live))
        print(
            f"rover-sim: serving the run live on {server.url} (Foxglove: Open connection > Foxglove WebSocket)",
            file=sys.stderr,
        )
        return server, True

    def close(self) -> None:
        """Close the video and the log, so what was written stays readable, and stop the
        live server this run started (idempotent)."""
        if self._closed:
            return
        self._closed = True
        owned_live = self.live if self._owns_live else None
        for closing in (self._frames, self._film, self.recorder, self._viewer, owned_live):
            if closing is not None:
                closing.close()

    def finish(self) -> dict[str, Any]:
        """End the episode, close the log, and write the run folder; returns the metrics document."""
        try:
            result = self.episode.finish()
        finally:
            self.close()
        config, terrain, out = self.config, self.terrain, self.out
        document = metrics_document(
            metrics_record(
                config,
                terrain,
                result,
                model_options=options_of(self.model),
                strategy_options=self.strategy_options,
            )
        )
        if out is not None:
            prediction = _prediction_arrays(terrain, result)
            write_npz_atomic(out / "prediction.npz", **prediction)
            if config.render and self.record:
                from rover_sim.records.figures import run_figures

                track = None if self.recorder is None else self.recorder.track_xy
                run_figures(
                    document,
                    prediction,
                    out,
                    terrain_elevation=terrain.elevation,
                    track_xy=track,
                    field_label=_field_label(terrain),
                )
            if config.ros2 and self.record:
                from rover_sim.records.ros2 import export_ros2

                # Before metrics.json, which marks a finished run (a campaign's trial).
                export_ros2(out, out / ROS2_BAG, overwrite=True)
            write_json_atomic(out / "metrics.json", document)
        return document


@dataclass(frozen=True, kw_only=True)
class RunSetup:
    """How a run is assembled, beyond its configuration: the keywords of `start_run` and
    `execute`, defined once.

    Attributes:
        overwrite: replace an earlier run in the output folder.
        callbacks: more episode callbacks (the log, video and viewer come from the config).
        terrain: the terrain, when the caller has loaded it (else from the config).
        record: write the log and the figures (False: metrics.json and prediction.npz only).
        fitter: does the model's fits instead of the model (`rover_sim.episode.Fitter`).
        with_strategy: build the configured strategy (False: the waypoints come from
            elsewhere, an environment's agent; `start_run` only).
        strategy_options: what to record as the options of what chooses the waypoints
            (default: the configured strategy's; `start_run` only).
        live: a live server (`rover_sim.records.live.LiveServer`) the caller keeps across
            runs, instead of one started for ``config.live`` (an environment's episodes).
        start_xy_m: (2,) where the rover starts, metres in the terrain's frame (default:
            the cell the seed draws; ``rover-sim suggest`` starts at the first measurement).
    """

    overwrite: bool = False
    callbacks: Sequence[EpisodeCallback] = ()
    terrain: Terrain | None = None
    record: bool = True
    fitter: Fitter | None = None
    with_strategy: bool = True
    strategy_options: dict[str, Any] | None = None
    live: Any = None
    start_xy_m: np.ndarray | None = None


def start_run(config: RunConfig, out: Path | None, **setup: Any) -> Run:
    """Check ``config`` and assemble its `Run` (``setup``: the fields of `RunSetup`); bad
    input raises before anything is written."""
    assembly = RunSetup(**setup)
    config.validate()
    if out is not None and not assembly.overwrite:
        prepare_out_dir(out, overwrite=False, check_only=True)  # refuse early, before the work below
    terrain = assembly.terrain if assembly.terrain is not None else load_terrain(config)
    return Run(config, terrain, out, assembly)


def execute(config: RunConfig, out: Path | None, **setup: Any) -> dict[str, Any]:
    """Run ``config`` with its strategy; returns the metrics document. ``setup``: the fields
    of `RunSetup` (but ``with_strategy`` and ``strategy_options``, which the strategy sets).

    With ``out`` set, the run folder gets ``run.mcap`` (written while the run goes),
    ``metrics.json`` and ``prediction.npz``, and unless ``config.render`` is off, the
    figures and (physics mode) ``video.mp4``. ``record=False`` writes only the last two.
    """
    taken = sorted(set(setup) & {"with_strategy", "strategy_options"})
    if taken:
        raise TypeError(f"execute() plays the configured strategy; it takes no {', '.join(taken)}")
    run = start_run(config, out, **setup)
    try:
        run.episode.play(run.strategy)
    except BaseException:
        run.close()  # the video and the log are closed whatever happened, so they stay readable
        raise
    return run.finish()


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
