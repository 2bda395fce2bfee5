"""The recorder: a run written as an MCAP file that Foxglove opens without set-up.

`McapRecorder` is an episode callback and a physics observer. It writes ``run.mcap`` while
the run goes: the rover's pose and the world -> rover transform, a 3D scene per sample
(driven trajectory, planned waypoints, samples coloured by value, the planning grid), the
model's mean and variance on the planning grid after each fit, per-sample metrics, faults,
and camera images handed to it by a renderer. Topics and schemas are in
`rover_sim.records.schemas`. `rover_sim.records.report.read_run` reads the file back, also when the run was killed.

Log times are simulated time in nanoseconds: MuJoCo's clock in physics mode, the sample
index in seconds in grid mode (which has no clock). They never decrease on any channel.

Durability: after every sample the writer closes its chunk and flushes the file to the
operating system, so a run killed at any moment (even by SIGKILL) leaves a file that reads
up to its last completed sample. The file is not fsynced: that guards against a crash of
the machine, not of the process, and costs a disk round trip per sample.
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from mcap.exceptions import UnsupportedCompressionError
from mcap.writer import CompressionType, Writer

from rover_sim.episode import EpisodeCallback, EpisodeResult, Sample
from rover_sim.episode.budget import ENERGY_TERMS
from strategies.base import Grid
from terrains.base import Terrain
from terrains.colours import science_colours, science_range

if TYPE_CHECKING:  # the scene module imports MuJoCo, which grid-mode recording does not need
    from rover_sim.records.live import LiveServer
    from rover_sim.sim.scene import Scene

from rover_sim.records.schemas import (
    CAMERA_NAME,
    CAMERA_TOPIC_PREFIX,
    FAULTS_TOPIC,
    FLOAT64,
    GRID_TOPIC,
    IMAGE_FORMATS,
    LINE_STRIP,
    MEAN_TOPIC,
    METRICS_TOPIC,
    POSE_TOPIC,
    ROVER_FRAME,
    SCENE_TOPIC,
    SCHEMAS,
    SOIL_TOPIC_SCHEMAS,
    SUMMARY_RECORD,
    TF_TOPIC,
    TOPIC_SCHEMAS,
    VARIANCE_TOPIC,
    WHEELS_TOPIC,
    WORLD_FRAME,
)

__all__ = ["Lattice", "McapRecorder", "advertise_log_topics", "ns_from_s", "schema_bytes"]

# -- small value helpers ---------------------------------------------------------------------


def ns_from_s(seconds: float) -> int:
    """Seconds as integer nanoseconds (MCAP log time)."""
    return int(round(seconds * 1e9))


def schema_bytes(schema_name: str) -> bytes:
    """The JSON Schema of ``schema_name`` as the log (and a live stream) carries it."""
    return json.dumps(SCHEMAS[schema_name], separators=(",", ":")).encode()


def advertise_log_topics(live: LiveServer) -> None:
    """Advertise on ``live`` the topics every run's log has (`TOPIC_SCHEMAS`), before any
    run starts, so that a client can subscribe to them ahead of the first message."""
    for topic, schema_name in TOPIC_SCHEMAS.items():
        live.channel(topic, schema_name, "jsonschema", schema_bytes(schema_name))


def _stamp(time_ns: int) -> dict[str, int]:
    return {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000}


def _jsonable(value: Any) -> Any:
    """Plain JSON types; non-finite floats become None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _encode(message: Any) -> str:
    """A message as the log's strict JSON: compact, and a non-finite number as null."""
    return json.dumps(_jsonable(message), separators=(",", ":"), allow_nan=False)


# -- the messages of every pose period, encoded directly -------------------------------------
# The pose, its transform and the wheels go out at the pose rate, tens of thousands a run:
# built as dicts and encoded through `_jsonable` and json.dumps they cost about as much as
# the physics steps between them. These write the same text directly, byte for byte what
# `_encode` writes for the same message (tests/test_telemetry.py holds them to it).

_WORLD_FRAME_JSON = json.dumps(WORLD_FRAME)
_ROVER_FRAME_JSON = json.dumps(ROVER_FRAME)


def _number_json(value: Any) -> str:
    """A number as `_encode` writes it; a plain float (the usual case) without the detour."""
    if type(value) is float:
        return repr(value) if math.isfinite(value) else "null"
    return _encode(value)


def _numbers_json(values: Sequence[Any]) -> str:
    return "[" + ",".join([_number_json(v) for v in values]) + "]"


def _stamp_json(time_ns: int) -> str:
    return f'{{"sec":{time_ns // 1_000_000_000},"nsec":{time_ns % 1_000_000_000}}}'


def _pose_json(
    position: Sequence[float], quaternion_wxyz: tuple[float, float, float, float]
) -> tuple[str, str]:
    """The position and orientation objects of `_pose` for the same arguments."""
    x, y, z = position
    w, qx, qy, qz = quaternion_wxyz
    return (
        f'{{"x":{_number_json(float(x))},"y":{_number_json(float(y))},"z":{_number_json(float(z))}}}',
        f'{{"x":{_number_json(float(qx))},"y":{_number_json(float(qy))},'
        f'"z":{_number_json(float(qz))},"w":{_number_json(float(w))}}}',
    )


def _xy(a: np.ndarray) -> list[float]:
    return [float(a[0]), float(a[1])]


#: How far `_point`'s rounding can move a point, m: half a millimetre on each axis (0.87 mm
#: in all), with room to spare for floating-point error.
_POINT_ROUNDING_M = 0.001


def _point(x: float, y: float, z: float) -> dict[str, float]:
    # Millimetres are plenty for drawing and keep the scene messages small.
    return {"x": round(float(x), 3), "y": round(float(y), 3), "z": round(float(z), 3)}


def _pose(
    x: float, y: float, z: float, quaternion_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
) -> dict[str, Any]:
    w, qx, qy, qz = (float(q) for q in quaternion_wxyz)
    return {
        "position": {"x": float(x), "y": float(y), "z": float(z)},
        "orientation": {"x": qx, "y": qy, "z": qz, "w": w},
    }


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": round(float(r), 4), "g": round(float(g), 4), "b": round(float(b), 4), "a": float(a)}


def _entity(time_ns: int, entity_id: str, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    """A foxglove.SceneEntity in the world frame that lives until replaced."""
    entity: dict[str, Any] = {
        "timestamp": _stamp(time_ns),
        "frame_id": WORLD_FRAME,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        entity[kind] = primitives.pop(kind, [])
    if primitives:
        raise TypeError(f"unknown primitive kinds {sorted(primitives)}")
    return entity


def _line(
    kind: int, points: list[dict[str, float]], color: dict[str, float], pixels: float
) -> dict[str, Any]:
    return {
        "type": kind,
        "pose": _pose(0.0, 0.0, 0.0),
        "thickness": pixels,
        "scale_invariant": True,  # thickness in pixels reads the same at every terrain scale
        "points": points,
        "color": color,
        "colors": [],
        "indices": [],
    }


@dataclass(frozen=True)
class Lattice:
    """Where the planning cells sit in their full (rows, cols) lattice.

    Attributes:
        shape: (rows, cols); row 0 is south, column 0 west.
        spacing_m: node spacing, metres.
        origin_xy_m: (2,) centre of node (row 0, col 0), metres.
        cells: (m, 2) int (row, col) of each planning cell.
    """

    shape: tuple[int, int]
    spacing_m: float
    origin_xy_m: np.ndarray
    cells: np.ndarray

    @classmethod
    def of(cls, grid: Grid) -> Lattice:
        cells = np.asarray(grid.cells, dtype=np.int64)
        # Any cell fixes the origin: positions are exact multiples of the spacing from it.
        origin = np.asarray(grid.xy_m[0], dtype=np.float64) - cells[0, ::-1] * grid.spacing_m
        rows, cols = grid.shape
        return cls((int(rows), int(cols)), float(grid.spacing_m), origin, cells)

    def to_raster(self, values: np.ndarray) -> np.ndarray:
        """(m,) cell values as (rows, cols) float64, NaN where the lattice has no cell."""
        raster = np.full(self.shape, np.nan)
        raster[self.cells[:, 0], self.cells[:, 1]] = np.asarray(values, dtype=np.float64)
        return raster

    def from_raster(self, raster: np.ndarray) -> np.ndarray:
        """(rows, cols) raster back to (m,) cell values."""
        return np.asarray(raster, dtype=np.float64)[self.cells[:, 0], self.cells[:, 1]]


def _open_writer(stream: IO[bytes]) -> tuple[Writer, str]:
    """A chunked writer with the best compression this mcap install supports.

    mcap >= 1.6 has ``Writer.flush()``, which closes the open chunk and flushes the stream:
    what a killed run needs. Older releases have no public way to close a chunk early, so
    there the file is written unchunked (every record goes straight to the stream), which
    is just as durable and merely larger.
    """
    chunked = callable(getattr(Writer, "flush", None))
    for compression, name in ((CompressionType.ZSTD, "zstd"), (CompressionType.LZ4, "lz4")):
        try:
            return Writer(stream, compression=compression, use_chunking=chunked), name if chunked else ""
        except UnsupportedCompressionError:
            continue
    return Writer(stream, compression=CompressionType.NONE, use_chunking=chunked), ""


class McapRecorder(EpisodeCallback):
    """Records one run to an MCAP file as it goes; an episode callback and a physics observer.

    Pass it to `rover_sim.episode.run_episode` as a callback and, in physics mode, to
    `rover_sim.sim.physics.PhysicsMover` as an observer too (without that it records the run
    as grid mode: no poses between samples, log time = sample index). The loop may also
    call `on_prediction` after each fit; without it the file has no model grids. The
    recorder only reads what it is given and never changes the run.

    Args:
        path: the ``.mcap`` file to create (replaced if it exists).
        metadata: MCAP metadata records to write first, name -> {key: value} (e.g.
            ``"config"``, ``"versions"``); keys and values must be strings. ``"summary"``
            is written by the recorder when the run ends.
        pose_rate_hz: rate of ``/rover/pose`` and ``/tf`` in simulated time (physics mode;
            at most the physics observer's rate, 20 Hz by default).
        live: a live server (`rover_sim.records.live.LiveServer`) to send every message to
            as well, on the same topic with the same schema and bytes; the recorder does
            not close it.

    Attributes:
        path: the file.
        compression: chunk compression used ("zstd", "lz4" or "" for none).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        metadata: Mapping[str, Mapping[str, str]],
        pose_rate_hz: float = 10.0,
        live: LiveServer | None = None,
    ) -> None:
        if not (isinstance(pose_rate_hz, (int, float)) and math.isfinite(pose_rate_hz) and pose_rate_hz > 0):
            raise ValueError(f"pose_rate_hz must be a positive number, got {pose_rate_hz!r}")
        records: dict[str, dict[str, str]] = {}
        for name, record in metadata.items():
            if name == SUMMARY_RECORD:
                raise ValueError(f"metadata record {SUMMARY_RECORD!r} is written by the recorder")
            if not all(isinstance(k, str) and isinstance(v, str) for k, v in record.items()):
                raise TypeError(f"metadata record {name!r} must map strings to strings")
            records[str(name)] = dict(record)
        self.path = Path(path)
        self._period_s = 1.0 / float(pose_rate_hz)
        self._live = live
        # The recorder owns the stream (the mcap Writer never closes a stream it was given).
        self._stream: IO[bytes] = open(self.path, "wb")
        self._writer, self.compression = _open_writer(self._stream)
        self._writer.start()
        for name, record in records.items():
            self._writer.add_metadata(name, record)
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._last_ns: dict[str, int] = {}
        for topic, schema in TOPIC_SCHEMAS.items():
            self._channel(topic, schema)
        self._flush()

        self._closed = False
        self._started = False
        self._physics = False
        self._now_ns = 0
        self._next_pose_s = 0.0
        self._last_prediction: int | None = None
        self._trajectory: list[dict[str, float]] = []
        self._trajectory_step_m = 0.0
        self._last_xy: np.ndarray | None = None
        self._yaw = 0.0
        self._waypoints: list[dict[str, Any]] = []
        self._spheres: list[dict[str, Any]] = []
        self._faults = 0
        self._battery_energy_j = 0.0
        self._names_json: dict[tuple[str, ...], str] = {}  # each wheel list's JSON, made once
        # Set in on_start.
        self._terrain: Terrain
        self._lattice: Lattice
        self._lift_m: float
        self._grid_top_m: float
        self._value_range: tuple[float, float]
        self._grid_entity: dict[str, Any]

    # -- properties for collaborators ------------------------------------------------------

    @property
    def now_s(self) -> float:
        """Current log time, seconds: the renderer stamps its images with it."""
        return self._now_ns / 1e9

    @property
    def track_xy(self) -> np.ndarray | None:
        """(n, 2) driven track so far (decimated as in ``/scene``), metres; None before any."""
        if not self._trajectory:
            return None
        return np.array([[p["x"], p["y"]] for p in self._trajectory], dtype=np.float64)

    @property
    def last_prediction_index(self) -> int | None:
        """Sample index of the last `on_prediction`, or None before the first."""
        return self._last_prediction

    # -- physics observer ------------------------------------------------------------------

    def on_physics_reset(self, scene: Scene) -> None:
        """The rover is placed at the start: from here on, log time is MuJoCo's clock."""
        if self._started:
            raise RuntimeError("a McapRecorder records one run; make a new one for the next")
        self._physics = True
        self._trajectory_step_m = scene.terrain.grid_spacing_m / 10
        self._physics_tick(scene, force_pose=True)

    def on_physics_step(self, scene: Scene, target_xy_m: np.ndarray) -> None:
        """Every control period: extend the trajectory, and publish the pose at the pose rate."""
        self._physics_tick(scene, force_pose=False)

    def _physics_tick(self, scene: Scene, *, force_pose: bool) -> None:
        data = scene.data
        t = float(data.time)
        self._now_ns = max(self._now_ns, ns_from_s(t))
        # Plain floats: read once, and what the direct encoders take without conversion.
        px, py, pz, w, x, y, z = data.qpos[0:7].tolist()
        position = (px, py, pz)
        if not (
            math.isfinite(px) and math.isfinite(py) and math.isfinite(pz) and math.isfinite(w + x + y + z)
        ):
            return  # a blown-up state (the mover calls it unstable and recovers): nothing to draw
        self._extend_trajectory(position)
        # A small tolerance: MuJoCo's clock accumulates the step, so 0.1 s reads 0.0999...
        if force_pose or t >= self._next_pose_s - 1e-6 * self._period_s:
            self._publish_pose(self._now_ns, position, (w, x, y, z))
            if scene.wheels is not None:
                self._publish_wheels(self._now_ns, scene.wheels)
            # One period after this pose, not the next multiple of the period: poses are never
            # closer than a period, even after a stretch without observer calls.
            self._next_pose_s = t + self._period_s

    def _extend_trajectory(self, position: Sequence[float], *, always: bool = False) -> None:
        if self._trajectory and not always:
            last = self._trajectory[-1]
            last_xyz = (last["x"], last["y"], last["z"])
            # Most periods move the rover far less than a step: a position that much short of
            # the step is short of it once rounded too, so it is dropped without rounding it.
            if math.dist(last_xyz, position) < self._trajectory_step_m - _POINT_ROUNDING_M:
                return
            point = _point(*position)
            if math.dist(last_xyz, (point["x"], point["y"], point["z"])) < self._trajectory_step_m:
                return
        else:
            point = _point(*position)
        self._trajectory.append(point)

    def _publish_wheels(self, time_ns: int, wheels: Any) -> None:
        """Each wheel's slip, sinkage, load and soil forces (`rover_sim.sim.wheels`)."""
        self._channel(WHEELS_TOPIC, SOIL_TOPIC_SCHEMAS[WHEELS_TOPIC])
        names = tuple(wheels.names)
        if names not in self._names_json:
            self._names_json[names] = _encode(list(names))
        self._write_json(
            WHEELS_TOPIC,
            time_ns,
            f'{{"timestamp":{_stamp_json(time_ns)},"wheels":{self._names_json[names]},'
            f'"slip":{_numbers_json(wheels.slip)},"sinkage_m":{_numbers_json(wheels.sinkage_m)},'
            f'"load_n":{_numbers_json(wheels.load_n)},"thrust_n":{_numbers_json(wheels.thrust_n)},'
            f'"resistance_n":{_numbers_json(wheels.resistance_n)}}}',
        )

    def _publish_pose(
        self, time_ns: int, position: Sequence[float], quaternion_wxyz: tuple[float, float, float, float]
    ) -> None:
        """The rover's pose (``/rover/pose``) and the world -> rover transform (``/tf``)."""
        stamp = _stamp_json(time_ns)
        position_json, orientation_json = _pose_json(position, quaternion_wxyz)
        self._write_json(
            POSE_TOPIC,
            time_ns,
            f'{{"timestamp":{stamp},"frame_id":{_WORLD_FRAME_JSON},'
            f'"pose":{{"position":{position_json},"orientation":{orientation_json}}}}}',
        )
        self._write_json(
            TF_TOPIC,
            time_ns,
            f'{{"transforms":[{{"timestamp":{stamp},"parent_frame_id":{_WORLD_FRAME_JSON},'
            f'"child_frame_id":{_ROVER_FRAME_JSON},'
            f'"translation":{position_json},"rotation":{orientation_json}}}]}}',
        )

    # -- episode callback ------------------------------------------------------------------

    def on_start(self, terrain: Terrain, grid: Grid, start_xy_m: np.ndarray, total: int) -> None:
        """Write the planning grid and truth (``/grid``), which the report needs to rebuild metrics."""
        if self._started:
            raise RuntimeError("a McapRecorder records one run; make a new one for the next")
        self._started = True
        self._terrain = terrain
        self._lattice = Lattice.of(grid)
        spacing = float(grid.spacing_m)
        # Markers float a little above the ground so the heightfield does not hide them.
        self._lift_m = 0.05 * spacing
        if not self._physics:
            self._trajectory_step_m = spacing / 10
        self._value_range = science_range(terrain)
        heights = terrain.height_at(np.asarray(grid.xy_m, dtype=np.float64))
        self._grid_top_m = float(np.nanmax(heights)) if np.isfinite(heights).any() else 0.0
        self._write(
            GRID_TOPIC,
            self._now_ns,
            {
                "terrain": str(terrain.name),
                "mode": "physics" if self._physics else "grid",
                "total_samples": int(total),
                "shape": list(self._lattice.shape),
                "spacing_m": spacing,
                "origin_xy": _xy(self._lattice.origin_xy_m),
                "cells": self._lattice.cells.tolist(),
                "xy": np.asarray(grid.xy_m, dtype=np.float64).tolist(),
                "truth": np.asarray(terrain.truth, dtype=np.float64).tolist(),
                "true_min_xy": _xy(terrain.true_min_xy_m),
                "start_xy": _xy(start_xy_m),
                "metres_per_unit": float(terrain.metres_per_unit),
                "field_name": str(terrain.field_name),
                "field_units": str(terrain.field_units),
            },
        )
        self._grid_entity = self._planning_grid_entity(terrain, grid)
        if not self._physics:
            self._last_xy = np.asarray(start_xy_m, dtype=np.float64).copy()
            start_ground = self._ground(self._last_xy)
            base = 0.0 if start_ground is None else start_ground
            self._extend_trajectory(np.append(self._last_xy, base + self._lift_m), always=True)
        self._flush()

    def on_prediction(self, index: int, mean: np.ndarray, variance: np.ndarray) -> None:
        """After the fit that follows sample ``index``: mean and variance (m,) on the grid."""
        time_ns = self._sample_time_ns(index)
        for topic, name, values in ((MEAN_TOPIC, "mean", mean), (VARIANCE_TOPIC, "variance", variance)):
            self._write(topic, time_ns, self._grid_message(time_ns, name, values))
        self._last_prediction = int(index)

    def on_sample(self, sample: Sample, rms: float | None, mean_variance: float | None) -> None:
        """Log the sample, its fault if any, the pose (grid mode) and the scene; then flush."""
        time_ns = self._sample_time_ns(sample.index)
        xy = np.asarray(sample.xy_m, dtype=np.float64)
        planned = np.asarray(sample.planned_xy_m, dtype=np.float64)
        ground = self._ground(xy)
        base = 0.0 if ground is None else ground  # for drawing only
        if not self._physics:
            # No chassis to read: stand on the ground, facing the way the rover came.
            travel = xy - self._last_xy
            if np.hypot(*travel) > 0:
                self._yaw = math.atan2(travel[1], travel[0])
            self._last_xy = xy.copy()
            half = self._yaw / 2
            self._publish_pose(time_ns, np.append(xy, base), (math.cos(half), 0.0, 0.0, math.sin(half)))
            self._extend_trajectory(np.append(xy, base + self._lift_m), always=True)
        else:
            # End the drawn path exactly where the rover stopped.
            self._extend_trajectory(np.append(xy, self._trajectory[-1]["z"]), always=True)
        leg = sample.leg_record()
        if sample.cost is not None:
            self._battery_energy_j += float(sum(sample.cost[term] for term in ENERGY_TERMS))
        self._write(
            METRICS_TOPIC,
            time_ns,
            {
                "index": int(sample.index),
                "time_s": time_ns / 1e9,
                "planned_xy": _xy(planned),
                "xy": _xy(xy),
                "height_m": self._measured_height(xy),
                "cell": int(sample.cell),
                "value": float(sample.value),
                "truth": float(sample.truth),
                "reached": bool(sample.reached),
                "rejected_waypoint": sample.rejected_waypoint,
                "rms": rms,
                "mean_variance": mean_variance,
                "leg": leg,
                "cost": None if sample.cost is None else {k: float(v) for k, v in sample.cost.items()},
                "compute_flop": sample.compute_flop,
                "battery_energy_j": None if sample.cost is None else self._battery_energy_j,
            },
        )
        if leg is not None and leg.get("fault"):
            self._faults += 1
            self._write(
                FAULTS_TOPIC,
                time_ns,
                {
                    "index": int(sample.index),
                    "time_s": time_ns / 1e9,
                    "reason": str(leg["fault"]),
                    "position": _xy(xy),
                    "planned_xy": _xy(planned),
                },
            )
        self._add_markers(sample, xy, planned, base)
        self._write(SCENE_TOPIC, time_ns, self._scene_update(time_ns))
        self._flush()

    def on_end(self, result: EpisodeResult) -> None:
        """Write the ``summary`` metadata record and finish the file (summary section, footer)."""
        if self._closed:
            raise RuntimeError(f"{self.path} is already finished")
        convergence = result.convergence
        final_rms = next((e for e in reversed(result.rms) if e is not None), None)
        summary = {
            "status": "complete",
            "mode": "physics" if self._physics else "grid",
            "samples": str(len(result.samples)),
            "faults": str(self._faults),
            "final_rms": "" if final_rms is None else repr(float(final_rms)),
            "converged": str(bool(convergence.converged)).lower(),
            "convergence_index": ""
            if result.convergence_sample_index is None
            else str(result.convergence_sample_index),
            "min_location_error_m": ""
            if result.min_location_error_m is None
            else repr(float(result.min_location_error_m)),
            "log_end_s": repr(self.now_s),
            "wall_seconds": f"{result.wall_seconds:.3f}",
            "ended_by": result.ended_by,
        }
        self._writer.add_metadata(SUMMARY_RECORD, summary)
        self.close()

    # -- other producers -------------------------------------------------------------------

    def add_image(self, camera: str, time_s: float, data: bytes, format: str) -> None:
        """Log a compressed image on ``/camera/<camera>``.

        Args:
            camera: camera name (letters, digits, ``_`` and ``-``); also the image's frame_id.
            time_s: log time, simulated seconds (see `now_s`); must not go backwards per camera.
            data: the encoded image.
            format: one of `IMAGE_FORMATS`.
        """
        if not CAMERA_NAME.match(camera):
            raise ValueError(f"camera name must be letters, digits, '_' or '-', got {camera!r}")
        if format not in IMAGE_FORMATS:
            raise ValueError(f"image format must be one of {', '.join(IMAGE_FORMATS)}, got {format!r}")
        if not (math.isfinite(time_s) and time_s >= 0):
            raise ValueError(f"time_s must be a finite number >= 0, got {time_s!r}")
        topic = CAMERA_TOPIC_PREFIX + camera
        self._channel(topic, "foxglove.CompressedImage")
        time_ns = ns_from_s(time_s)
        self._write(
            topic,
            time_ns,
            {
                "timestamp": _stamp(time_ns),
                "frame_id": camera,
                "data": base64.b64encode(bytes(data)).decode("ascii"),
                "format": format,
            },
        )

    def close(self) -> None:
        """Finish the file and close it; idempotent. Without `on_end` there is no summary record."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------

    def _channel(self, topic: str, schema_name: str) -> int:
        if topic in self._channel_ids:
            return self._channel_ids[topic]
        text = schema_bytes(schema_name)
        if schema_name not in self._schema_ids:
            self._schema_ids[schema_name] = self._writer.register_schema(schema_name, "jsonschema", text)
        self._channel_ids[topic] = self._writer.register_channel(topic, "json", self._schema_ids[schema_name])
        if self._live is not None:
            self._live.channel(topic, schema_name, "jsonschema", text)
        return self._channel_ids[topic]

    def _write(self, topic: str, time_ns: int, message: dict[str, Any]) -> None:
        # Strict JSON (no NaN) for every reader; a non-finite number is written as null.
        self._write_json(topic, time_ns, _encode(message))

    def _write_json(self, topic: str, time_ns: int, text: str) -> None:
        if self._closed:
            raise RuntimeError(f"{self.path} is already finished")
        if time_ns < self._last_ns.get(topic, 0):
            raise ValueError(
                f"log time on {topic} went backwards: {time_ns} ns after {self._last_ns[topic]} ns"
            )
        self._last_ns[topic] = time_ns
        data = text.encode()
        self._writer.add_message(self._channel_ids[topic], log_time=time_ns, data=data, publish_time=time_ns)
        if self._live is not None:
            self._live.publish(topic, time_ns, data)

    def _flush(self) -> None:
        """Close the open chunk and push everything to the OS, so a killed run reads back to here."""
        if callable(getattr(self._writer, "flush", None)):
            self._writer.flush()
        self._stream.flush()

    def _sample_time_ns(self, index: int) -> int:
        """Physics: the clock now (the leg just ended). Grid: one second per sample."""
        if not self._physics:
            self._now_ns = max(self._now_ns, ns_from_s(float(index)))
        return self._now_ns

    def _ground(self, xy: np.ndarray) -> float | None:
        """Height of the ground driven on (holes filled), for drawing; None off the map."""
        height = float(self._terrain.ground_at(np.asarray(xy, dtype=np.float64)))
        return height if math.isfinite(height) else None

    def _measured_height(self, xy: np.ndarray) -> float | None:
        """The DEM's elevation (None in a hole or off the map), as the metrics use it."""
        height = float(self._terrain.height_at(np.asarray(xy, dtype=np.float64)))
        return height if math.isfinite(height) else None

    def _colours(self, values: np.ndarray) -> np.ndarray:
        """(n, 3) RGB of values on the terrain texture's colour scale (`terrains.colours`)."""
        return science_colours(values, value_range=self._value_range)

    def _planning_grid_entity(self, terrain: Terrain, grid: Grid) -> dict[str, Any]:
        """The lattice as a wireframe draped over the ground: one line strip per run of
        neighbouring cells along each row and each column (gaps where cells have no data)."""
        lattice = self._lattice
        heights = terrain.height_at(np.asarray(grid.xy_m, dtype=np.float64))
        points = [
            _point(x, y, (0.0 if not math.isfinite(h) else h) + self._lift_m)
            for (x, y), h in zip(np.asarray(grid.xy_m), heights, strict=True)
        ]
        which = np.full(lattice.shape, -1)
        which[lattice.cells[:, 0], lattice.cells[:, 1]] = np.arange(len(lattice.cells))
        colour = _color(0.8, 0.8, 0.8, 0.5)
        lines = []
        for line in [*which, *which.T]:
            # Split the row (or column) where a cell is missing.
            for run in np.split(line, np.flatnonzero(line < 0)):
                run = run[run >= 0]
                if len(run) >= 2:
                    lines.append(_line(LINE_STRIP, [points[i] for i in run], colour, 1.0))
        return _entity(self._now_ns, "planning_grid", lines=lines)

    def _add_markers(self, sample: Sample, xy: np.ndarray, planned: np.ndarray, base: float) -> None:
        spacing = self._lattice.spacing_m
        planned_ground = self._ground(planned)
        planned_base = base if planned_ground is None else planned_ground
        waypoint_colour = _color(0.9, 0.9, 0.9) if sample.reached else _color(0.9, 0.15, 0.1)
        size = 0.15 * spacing
        self._waypoints.append(
            {
                "pose": _pose(planned[0], planned[1], planned_base + self._lift_m),
                "size": {"x": size, "y": size, "z": size},
                "color": waypoint_colour,
            }
        )
        rgb = self._colours(np.array([sample.value]))[0]
        diameter = 0.3 * spacing
        self._spheres.append(
            {
                "pose": _pose(xy[0], xy[1], base + self._lift_m + diameter / 2),
                "size": {"x": diameter, "y": diameter, "z": diameter},
                "color": _color(*rgb),
            }
        )

    def _scene_update(self, time_ns: int) -> dict[str, Any]:
        """Every entity in full each time, so a viewer that seeks sees the whole scene."""
        grid = dict(self._grid_entity, timestamp=_stamp(time_ns))
        return {
            "deletions": [],
            "entities": [
                grid,
                _entity(
                    time_ns,
                    "trajectory",
                    lines=[_line(LINE_STRIP, list(self._trajectory), _color(1.0, 0.55, 0.0), 3.0)],
                ),
                _entity(time_ns, "waypoints", cubes=list(self._waypoints)),
                _entity(time_ns, "samples", spheres=list(self._spheres)),
            ],
        }

    def _grid_message(self, time_ns: int, name: str, values: np.ndarray) -> dict[str, Any]:
        """A foxglove.Grid: float64 cells, row-major from the south-west, NaN where there is no cell."""
        lattice = self._lattice
        raster = lattice.to_raster(np.asarray(values, dtype=np.float64).reshape(-1))
        cols = lattice.shape[1]
        spacing = lattice.spacing_m
        # The pose is the grid's corner: half a cell south-west of the south-west node.
        corner = lattice.origin_xy_m - spacing / 2
        return {
            "timestamp": _stamp(time_ns),
            "frame_id": WORLD_FRAME,
            # Above the highest cell, so the terrain does not hide it.
            "pose": _pose(corner[0], corner[1], self._grid_top_m + spacing / 2),
            "column_count": cols,
            "cell_size": {"x": spacing, "y": spacing},
            "row_stride": 8 * cols,
            "cell_stride": 8,
            "fields": [{"name": name, "offset": 0, "type": FLOAT64}],
            "data": base64.b64encode(raster.astype("<f8").tobytes()).decode("ascii"),
        }
