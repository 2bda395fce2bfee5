"""A run's log as a ROS 2 bag: MCAP storage, CDR messages of standard types, ``metadata.yaml``.

`export_ros2` reads ``RUN_DIR/run.mcap`` (`rover_sim.records.report.read_messages`, so a
log cut short by a kill exports what it holds) and writes a bag in the form ``ros2 bag
record`` gives one, for ``ros2 bag info`` and ``play``, RViz, PlotJuggler and Foxglove: ROS 2
Jazzy's message definitions (`ROS_DISTRO`), serialised by ``rosbags``. What goes where, the frames and the choices are
in docs/ros2.md (tests/test_ros2.py holds its topic table to the bags).

Frames follow REP 105 (`FRAMES`): the log's ``world`` is ``map``; ``odom`` is ``map``
(the simulation localises perfectly), sent once as a static identity on ``/tf_static``;
the log's ``world -> rover`` transform is ``odom -> base_link`` on ``/tf``. Stamps and
receive times are the log's times: simulated, from 0 (MuJoCo's clock in physics mode, the
sample index in seconds in grid mode), so a player needs ``--clock`` and its listeners
``use_sim_time``.

``rosbags`` is an optional dependency (the ``ros2`` extra): nothing here imports it until
a bag is written, and `require_rosbags` says in one line how to install it.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rover_sim.errors import UserError
from rover_sim.records.report import decode_grid, read_messages, read_metadata
from rover_sim.records.schemas import (
    CAMERA_TOPIC_PREFIX,
    FAULTS_TOPIC,
    GRID_TOPIC,
    MEAN_TOPIC,
    METRICS_TOPIC,
    POSE_TOPIC,
    ROVER_FRAME,
    SCENE_TOPIC,
    SCHEMAS,
    SUMMARY_RECORD,
    TF_TOPIC,
    VARIANCE_TOPIC,
    WHEELS_TOPIC,
    WORLD_FRAME,
)

__all__ = [
    "FRAMES",
    "METRIC_FIELDS",
    "ROS_DISTRO",
    "Ros2Export",
    "check_bag_dir",
    "export_ros2",
    "is_bag",
    "require_rosbags",
]

#: The ROS 2 distribution whose message definitions (and type hashes) the bag embeds, and
#: whose ``ros2 bag`` its metadata is written for. Jazzy is the long-term release (to 2029).
ROS_DISTRO = "jazzy"
#: The rosbag2 metadata version Jazzy's ``ros2 bag record`` writes.
METADATA_VERSION = 9

MAP_FRAME = "map"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
#: The log's frames and their REP 105 names in the bag.
FRAMES: Mapping[str, str] = {WORLD_FRAME: MAP_FRAME, ROVER_FRAME: BASE_FRAME}

TF_STATIC_TOPIC = "/tf_static"
PATH_TOPIC = "/rover/path"
TRUTH_TOPIC = "/field/truth"
SAMPLES_TOPIC = "/samples"
PLAN_TOPIC = "/plan"
GRID_MARKERS_TOPIC = "/planning_grid"
#: Topics sent once and latched (transient local), as ``ros2 bag record`` stores ``/tf_static``.
LATCHED_TOPICS = (TF_STATIC_TOPIC, TRUTH_TOPIC, GRID_MARKERS_TOPIC)
METRICS_PREFIX = "/metrics/"
#: A camera ``/camera/<name>`` of the log is ``/camera/<name>/compressed`` in the bag: the
#: compressed transport of image_transport's base topic ``/camera/<name>``.
CAMERA_SUFFIX = "/compressed"
#: Image encoding of the model's mean and variance and of the truth (sensor_msgs image_encodings).
FLOAT_ENCODING = "32FC1"


def _number_fields(schema: Mapping[str, Any], prefix: str = "") -> Iterator[str]:
    """Dotted names of the number-valued properties of a JSON schema, nested objects included."""
    for name, item in schema["properties"].items():
        kinds = item["type"] if isinstance(item["type"], list) else [item["type"]]
        if "number" in kinds:
            yield prefix + name
        elif "object" in kinds:
            yield from _number_fields(item, f"{prefix}{name}.")


#: The ``/metrics`` fields that become a ``std_msgs/msg/Float64`` topic each,
#: ``/metrics/<field>`` (``.`` as ``/``), derived from the log's schema: every number of a
#: sample but its time (the stamp) and the integers (index, cell).
METRIC_FIELDS: tuple[str, ...] = tuple(
    name for name in _number_fields(SCHEMAS["rover_sim.SampleMetrics"]) if name != "time_s"
)


def require_rosbags() -> None:
    """Raise `UserError` (one line: what is missing, how to get it) unless ``rosbags`` imports."""
    if importlib.util.find_spec("rosbags") is None:
        raise UserError(
            "the ROS 2 bag export needs the rosbags package, which is not installed: "
            "pip install 'rover-sim[ros2]' (or pip install 'rosbags>=0.11')"
        )


@dataclass(frozen=True)
class Ros2Export:
    """What `export_ros2` wrote.

    Attributes:
        bag_dir: the bag folder (``metadata.yaml`` and one ``.mcap`` file).
        message_counts: messages per bag topic.
        complete: the log was complete (the run ran to its end, the file was finished).
        samples_read: samples the log held.
        total_samples: samples the run set out to take (None: the log stops before saying).
        note: why reading the log stopped early (a cut-off file), or None.
        skipped_topics: log topics this version does not export (a newer log's), sorted.
    """

    bag_dir: Path
    message_counts: dict[str, int]
    complete: bool
    samples_read: int
    total_samples: int | None
    note: str | None
    skipped_topics: tuple[str, ...] = ()


# -- message builders ------------------------------------------------------------------------


class _Messages:
    """Typed message constructors over one ``rosbags`` typestore."""

    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(Stores.ROS2_JAZZY)
        self._types = self.store.types

    def __getitem__(self, name: str) -> Any:
        return self._types[name]

    def serialize(self, message: Any) -> bytes:
        return bytes(self.store.serialize_cdr(message, message.__msgtype__))

    def header(self, time_ns: int, frame_id: str) -> Any:
        stamp = self["builtin_interfaces/msg/Time"](
            sec=time_ns // 1_000_000_000, nanosec=time_ns % 1_000_000_000
        )
        return self["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def pose(self, position: Mapping[str, float], orientation: Mapping[str, float]) -> Any:
        return self["geometry_msgs/msg/Pose"](
            position=self["geometry_msgs/msg/Point"](
                x=float(position["x"]), y=float(position["y"]), z=float(position["z"])
            ),
            orientation=self["geometry_msgs/msg/Quaternion"](
                x=float(orientation["x"]),
                y=float(orientation["y"]),
                z=float(orientation["z"]),
                w=float(orientation["w"]),
            ),
        )

    def transform(
        self,
        time_ns: int,
        parent: str,
        child: str,
        translation: Mapping[str, float],
        rotation: Mapping[str, float],
    ) -> Any:
        return self["geometry_msgs/msg/TransformStamped"](
            header=self.header(time_ns, parent),
            child_frame_id=child,
            transform=self["geometry_msgs/msg/Transform"](
                translation=self["geometry_msgs/msg/Vector3"](
                    x=float(translation["x"]), y=float(translation["y"]), z=float(translation["z"])
                ),
                rotation=self["geometry_msgs/msg/Quaternion"](
                    x=float(rotation["x"]),
                    y=float(rotation["y"]),
                    z=float(rotation["z"]),
                    w=float(rotation["w"]),
                ),
            ),
        )

    def float_image(self, time_ns: int, raster: np.ndarray) -> Any:
        """A (rows, cols) raster, row 0 south, as a 32FC1 image drawn north up (row 0 north)."""
        north_up = np.ascontiguousarray(np.asarray(raster, dtype="<f4")[::-1])
        rows, cols = north_up.shape
        return self["sensor_msgs/msg/Image"](
            header=self.header(time_ns, MAP_FRAME),
            height=rows,
            width=cols,
            encoding=FLOAT_ENCODING,
            is_bigendian=0,
            step=4 * cols,
            data=north_up.view(np.uint8).reshape(-1),
        )

    def marker(
        self,
        time_ns: int,
        namespace: str,
        index: int,
        kind: int,
        primitive: Mapping[str, Any],
        *,
        line_width_m: float | None = None,
    ) -> Any:
        """A marker from a foxglove.SceneEntity primitive (pose, colour, and a size or, for a
        line, its points, drawn ``line_width_m`` wide), in ``map``."""
        colour = primitive["color"]
        size = primitive["size"] if line_width_m is None else {"x": line_width_m, "y": 0.0, "z": 0.0}
        point = self["geometry_msgs/msg/Point"]
        points = [
            point(x=float(p["x"]), y=float(p["y"]), z=float(p["z"])) for p in primitive.get("points", [])
        ]
        return self["visualization_msgs/msg/Marker"](
            header=self.header(time_ns, MAP_FRAME),
            ns=namespace,
            id=index,
            type=kind,
            action=0,  # ADD (replaces the marker with the same ns and id)
            pose=self.pose(primitive["pose"]["position"], primitive["pose"]["orientation"]),
            scale=self["geometry_msgs/msg/Vector3"](
                x=float(size["x"]), y=float(size["y"]), z=float(size["z"])
            ),
            color=self["std_msgs/msg/ColorRGBA"](
                r=float(colour["r"]), g=float(colour["g"]), b=float(colour["b"]), a=float(colour["a"])
            ),
            lifetime=self["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),  # forever
            frame_locked=False,
            points=points,
            colors=[],
            texture_resource="",
            texture=self["sensor_msgs/msg/CompressedImage"](
                header=self.header(time_ns, ""), format="", data=np.zeros(0, dtype=np.uint8)
            ),
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=self["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, dtype=np.uint8)),
            mesh_use_embedded_materials=False,
        )

    def diagnostics(self, time_ns: int, statuses: list[tuple[int, str, str, dict[str, Any]]]) -> Any:
        """A DiagnosticArray of (level, name, message, key -> value) statuses."""
        status = self["diagnostic_msgs/msg/DiagnosticStatus"]
        pair = self["diagnostic_msgs/msg/KeyValue"]
        return self["diagnostic_msgs/msg/DiagnosticArray"](
            header=self.header(time_ns, ""),
            status=[
                status(
                    level=level,
                    name=name,
                    message=message,
                    hardware_id="rover",
                    values=[pair(key=key, value=_text(value)) for key, value in values.items()],
                )
                for level, name, message, values in statuses
            ],
        )


def _text(value: Any) -> str:
    """A value as a DiagnosticStatus value: numbers in full precision (PlotJuggler parses them)."""
    if isinstance(value, float):
        return repr(value)
    if value is None:
        return "nan"
    return value if isinstance(value, str) else json.dumps(value)


def _leaf(message: Mapping[str, Any], dotted: str) -> Any:
    value: Any = message
    for part in dotted.split("."):
        if not isinstance(value, Mapping):
            return None
        value = value.get(part)
    return value


# -- the conversion --------------------------------------------------------------------------


class _Converter:
    """Turns the log's messages, in file order, into the bag's (time ns, topic, message) in `out`."""

    def __init__(self, messages: _Messages) -> None:
        self.m = messages
        self.out: list[tuple[int, str, Any]] = []
        self.lattice: dict[str, Any] | None = None
        self._path: list[Any] = []
        self._latest_pose: Any = None
        self._grid_drawn = False
        #: Log topics this exporter does not know (a newer log): left out, and said so.
        self.skipped: set[str] = set()
        self._last_path_xyz: tuple[float, float, float] | None = None
        self._path_step_m = 0.0
        self._handlers: dict[str, Callable[[int, dict[str, Any]], None]] = {
            GRID_TOPIC: self._grid,
            POSE_TOPIC: self._pose,
            TF_TOPIC: self._tf,
            METRICS_TOPIC: self._metrics,
            SCENE_TOPIC: self._scene,
            MEAN_TOPIC: self._model_grid(MEAN_TOPIC),
            VARIANCE_TOPIC: self._model_grid(VARIANCE_TOPIC),
            FAULTS_TOPIC: self._fault,
            WHEELS_TOPIC: self._wheels,
        }

    def add(self, topic: str, time_ns: int, data: bytes) -> None:
        message = json.loads(data)
        if topic.startswith(CAMERA_TOPIC_PREFIX):
            self._camera(topic, time_ns, message)
        elif topic in self._handlers:
            self._handlers[topic](time_ns, message)
        else:  # a topic newer than this exporter: left out, and said so
            self.skipped.add(topic)

    def _emit(self, topic: str, time_ns: int, message: Any) -> None:
        self.out.append((time_ns, topic, message))

    def _grid(self, time_ns: int, grid: dict[str, Any]) -> None:
        rows, cols = (int(n) for n in grid["shape"])
        cells = np.asarray(grid["cells"], dtype=np.int64).reshape(-1, 2)
        raster = np.full((rows, cols), np.nan)
        raster[cells[:, 0], cells[:, 1]] = np.asarray(
            [np.nan if v is None else v for v in grid["truth"]], dtype=np.float64
        )
        self.lattice = {
            "rows": rows,
            "cols": cols,
            "spacing_m": float(grid["spacing_m"]),
            "origin_xy_m": [float(v) for v in grid["origin_xy"]],
            "image_row_0": "north",
            "field_name": grid.get("field_name", ""),
            "field_units": grid.get("field_units", ""),
            "mode": grid.get("mode", ""),
            "total_samples": int(grid["total_samples"]),
        }
        self._path_step_m = float(grid["spacing_m"]) / 10
        self._emit(TRUTH_TOPIC, time_ns, self.m.float_image(time_ns, raster))

    def _pose(self, time_ns: int, message: dict[str, Any]) -> None:
        pose = message["pose"]
        stamped = self.m["geometry_msgs/msg/PoseStamped"](
            header=self.m.header(time_ns, FRAMES[message["frame_id"]]),
            pose=self.m.pose(pose["position"], pose["orientation"]),
        )
        self._emit(POSE_TOPIC, time_ns, stamped)
        # The path keeps a pose every tenth of a grid spacing, as the log's drawn trajectory
        # does, and ends at the latest pose (`_metrics`).
        p = pose["position"]
        xyz = (float(p["x"]), float(p["y"]), float(p["z"]))
        self._latest_pose = stamped
        if self._last_path_xyz is None or math.dist(xyz, self._last_path_xyz) >= self._path_step_m:
            self._path.append(stamped)
            self._last_path_xyz = xyz

    def _tf(self, time_ns: int, message: dict[str, Any]) -> None:
        transforms = []
        for item in message["transforms"]:
            # world -> rover is odom -> base_link: map -> odom is the static identity.
            parent = FRAMES[item["parent_frame_id"]]
            parent = ODOM_FRAME if parent == MAP_FRAME else parent
            transforms.append(
                self.m.transform(
                    time_ns, parent, FRAMES[item["child_frame_id"]], item["translation"], item["rotation"]
                )
            )
        self._emit(TF_TOPIC, time_ns, self.m["tf2_msgs/msg/TFMessage"](transforms=transforms))

    def _metrics(self, time_ns: int, sample: dict[str, Any]) -> None:
        poses = list(self._path)
        if self._latest_pose is not None and (not poses or poses[-1] is not self._latest_pose):
            poses.append(self._latest_pose)  # where the rover stands at the sample
        for name in METRIC_FIELDS:
            value = _leaf(sample, name)
            if isinstance(value, (int, float)) and not isinstance(value, bool):  # null: no message
                topic = METRICS_PREFIX + name.replace(".", "/")
                self._emit(topic, time_ns, self.m["std_msgs/msg/Float64"](data=float(value)))
        self._emit(
            PATH_TOPIC,
            time_ns,
            self.m["nav_msgs/msg/Path"](header=self.m.header(time_ns, MAP_FRAME), poses=poses),
        )

    def _scene(self, time_ns: int, update: dict[str, Any]) -> None:
        marker = self.m["visualization_msgs/msg/Marker"]
        entities = {entity["id"]: entity for entity in update["entities"]}
        for topic, entity_id, kind, primitives in (
            (SAMPLES_TOPIC, "samples", marker.SPHERE, "spheres"),
            (PLAN_TOPIC, "waypoints", marker.CUBE, "cubes"),
        ):
            found = entities.get(entity_id, {}).get(primitives, [])
            markers = [self.m.marker(time_ns, entity_id, i, kind, item) for i, item in enumerate(found)]
            self._emit(topic, time_ns, self.m["visualization_msgs/msg/MarkerArray"](markers=markers))
        if not self._grid_drawn and "planning_grid" in entities:
            # The lattice draped over the ground, once (it never changes): the log's lines,
            # which it draws a pixel wide, a fiftieth of a grid spacing wide here.
            self._grid_drawn = True
            width = 0.02 * (self.lattice["spacing_m"] if self.lattice is not None else 1.0)
            lines = entities["planning_grid"]["lines"]
            markers = [
                self.m.marker(time_ns, "planning_grid", i, marker.LINE_STRIP, line, line_width_m=width)
                for i, line in enumerate(lines)
            ]
            self._emit(
                GRID_MARKERS_TOPIC, time_ns, self.m["visualization_msgs/msg/MarkerArray"](markers=markers)
            )

    def _model_grid(self, topic: str) -> Callable[[int, dict[str, Any]], None]:
        def convert(time_ns: int, grid: dict[str, Any]) -> None:
            self._emit(topic, time_ns, self.m.float_image(time_ns, decode_grid(grid)))

        return convert

    def _camera(self, topic: str, time_ns: int, image: dict[str, Any]) -> None:
        import base64

        self._emit(
            topic + CAMERA_SUFFIX,
            time_ns,
            self.m["sensor_msgs/msg/CompressedImage"](
                header=self.m.header(time_ns, str(image["frame_id"])),
                format=str(image["format"]),
                data=np.frombuffer(base64.b64decode(image["data"]), dtype=np.uint8),
            ),
        )

    def _fault(self, time_ns: int, fault: dict[str, Any]) -> None:
        error = self.m["diagnostic_msgs/msg/DiagnosticStatus"].ERROR
        values = {
            "index": fault["index"],
            "x_m": fault["position"][0],
            "y_m": fault["position"][1],
            "planned_x_m": fault["planned_xy"][0],
            "planned_y_m": fault["planned_xy"][1],
        }
        self._emit(
            FAULTS_TOPIC, time_ns, self.m.diagnostics(time_ns, [(error, "leg", fault["reason"], values)])
        )

    def _wheels(self, time_ns: int, wheels: dict[str, Any]) -> None:
        ok = self.m["diagnostic_msgs/msg/DiagnosticStatus"].OK
        quantities = ("slip", "sinkage_m", "load_n", "thrust_n", "resistance_n")
        statuses = [
            (ok, f"wheel {name}", "", {q: wheels[q][i] for q in quantities})
            for i, name in enumerate(wheels["wheels"])
        ]
        self._emit(WHEELS_TOPIC, time_ns, self.m.diagnostics(time_ns, statuses))


# -- writing the bag -------------------------------------------------------------------------


def _qos(*, latched: bool) -> Any:
    """The offered QoS profile ``ros2 bag record`` stores: reliable, and for a latched topic
    (`LATCHED_TOPICS`) transient local with depth 1, so that ``ros2 bag play``
    offers it to listeners that join late, as tf2 expects of ``/tf_static``."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    infinite = QosTime(sec=0, nsec=0)  # rmw's "default": no deadline, lifespan or lease
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=1 if latched else 10,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=infinite,
        lifespan=infinite,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=infinite,
        avoid_ros_namespace_conventions=False,
    )


def _write_bag(
    path: Path, messages: list[tuple[int, str, Any]], store: _Messages, custom: Mapping[str, str]
) -> dict[str, int]:
    """Write ``messages`` (time, topic, message) into a new bag at ``path``, in time order."""
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

    writer = Writer(path, version=METADATA_VERSION, storage_plugin=StoragePlugin.MCAP)
    # Chunks compressed inside the MCAP file, as ros2 bag's mcap "zstd" presets do; the
    # metadata then says no compression, and every MCAP reader opens the file as it is.
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    for key, value in custom.items():
        writer.set_custom_data(key, value)
    counts: dict[str, int] = {}
    writer.open()
    try:
        connections: dict[str, Any] = {}
        # Stable: messages of one time keep the log's order; per topic time never decreases.
        for time_ns, topic, message in sorted(messages, key=lambda item: item[0]):
            if topic not in connections:
                latched = topic in LATCHED_TOPICS
                connections[topic] = writer.add_connection(
                    topic,
                    message.__msgtype__,
                    typestore=store.store,
                    offered_qos_profiles=[_qos(latched=latched)],
                )
            writer.write(connections[topic], time_ns, store.serialize(message))
            counts[topic] = counts.get(topic, 0) + 1
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return counts


def is_bag(path: Path) -> bool:
    """Whether ``path`` is a bag folder (it has ``metadata.yaml``), which a rewrite may replace."""
    return path.is_dir() and (path / "metadata.yaml").is_file()


def check_bag_dir(bag_dir: Path, *, overwrite: bool) -> None:
    """Refuse a ``bag_dir`` that a new bag may not take: a file, an existing folder without
    ``overwrite``, or with it a folder that is neither a bag nor empty (never deleted).

    Raises:
        UserError: naming the folder and what would be accepted.
    """
    blocker = next((p for p in (bag_dir, *bag_dir.parents) if p.exists() and not p.is_dir()), None)
    if blocker is not None:
        raise UserError(f"{str(blocker)!r} is a file; the ROS 2 bag {str(bag_dir)!r} needs a folder there")
    if bag_dir.is_dir():
        if not overwrite:
            raise UserError(
                f"{str(bag_dir)!r} exists; pass --overwrite to replace it or choose another --out"
            )
        if any(bag_dir.iterdir()) and not is_bag(bag_dir):
            raise UserError(
                f"{str(bag_dir)!r} is not a ROS 2 bag (it has no metadata.yaml); "
                "--overwrite replaces only a bag or an empty folder"
            )


def export_ros2(
    run_dir: str | Path, bag_dir: str | Path | None = None, *, overwrite: bool = False
) -> Ros2Export:
    """Write ``RUN_DIR/run.mcap`` as a ROS 2 bag in ``bag_dir`` (default ``RUN_DIR/ros2``).

    The bag is written beside ``bag_dir`` under a temporary name and renamed into place
    when it is complete; with ``overwrite`` an earlier bag there is replaced only then,
    so a failure leaves the earlier bag (or nothing) and no half-written folder.

    Raises:
        UserError: no run folder or log, a log with nothing readable, ``bag_dir`` taken
            (without ``overwrite``, or by something that is not a bag), rosbags missing.
    """
    run_dir = Path(run_dir)
    log_path = run_dir / "run.mcap"
    if not run_dir.is_dir():
        raise UserError(
            f"{str(run_dir)!r} is not a run folder (no such folder); give a `rover-sim run` --out folder"
        )
    if not log_path.is_file():
        raise UserError(f"{str(run_dir)!r} has no run.mcap to export; give a `rover-sim run` --out folder")
    bag_dir = run_dir / "ros2" if bag_dir is None else Path(bag_dir)
    check_bag_dir(bag_dir, overwrite=overwrite)
    require_rosbags()
    try:
        messages, error = read_messages(log_path)
    except OSError as failure:
        raise UserError(f"cannot read {str(log_path)!r}: {failure.strerror or failure}") from None
    if not messages:
        why = f": {error}" if error else ""
        raise UserError(f"{str(log_path)!r} holds no message of a run log to export{why}")
    store = _Messages()
    converter = _Converter(store)
    samples = 0
    try:
        for topic, time_ns, data in messages:
            converter.add(topic, time_ns, data)
            samples += topic == METRICS_TOPIC
    except (ValueError, KeyError, TypeError) as failure:  # JSON that is not this log's
        raise UserError(
            f"{str(log_path)!r} is not a rover-sim run log this version can export: {type(failure).__name__}: {failure}"
        ) from None
    start_ns = min(time_ns for time_ns, _, _ in converter.out)
    identity = {"x": 0.0, "y": 0.0, "z": 0.0}
    static = store.transform(start_ns, MAP_FRAME, ODOM_FRAME, identity, {**identity, "w": 1.0})
    bag_messages = [(start_ns, TF_STATIC_TOPIC, store["tf2_msgs/msg/TFMessage"](transforms=[static]))]
    bag_messages += converter.out
    records, metadata_error = read_metadata(log_path)
    complete = error is None and metadata_error is None and SUMMARY_RECORD in records
    lattice = converter.lattice
    custom = {
        "rover_sim.source": "run.mcap",
        "rover_sim.log_complete": str(complete).lower(),
        "rover_sim.samples": str(samples),
        "rover_sim.time": "simulated seconds from 0: MuJoCo's clock (physics mode), the sample index (grid mode)",
    }
    if lattice is not None:
        custom["rover_sim.lattice"] = json.dumps(lattice, separators=(",", ":"))
    counts = _write_atomically(bag_dir, overwrite, lambda path: _write_bag(path, bag_messages, store, custom))
    return Ros2Export(
        bag_dir=bag_dir,
        message_counts=counts,
        complete=complete,
        samples_read=samples,
        total_samples=None if lattice is None else lattice["total_samples"],
        note=error,
        skipped_topics=tuple(sorted(converter.skipped)),
    )


def _write_atomically(
    bag_dir: Path, overwrite: bool, write: Callable[[Path], dict[str, int]]
) -> dict[str, int]:
    """``write`` the bag into a temporary folder beside ``bag_dir``, then rename it into place
    (replacing an earlier bag only then). The bag keeps its own name inside the temporary
    folder, so the storage file's name that metadata.yaml records stays right.

    A folder cannot be swapped for another in one rename: the earlier bag is moved aside,
    the new one in, and the earlier one back if that fails. Only a process killed between
    the two renames (microseconds) leaves the earlier bag in the hidden temporary folder."""
    bag_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=bag_dir.parent, prefix=f".{bag_dir.name}."))
    try:
        fresh = staging / bag_dir.name
        counts = write(fresh)
        for file in fresh.iterdir():
            with open(file, "rb") as stream:
                os.fsync(stream.fileno())
        os.chmod(fresh, 0o755)
        if bag_dir.exists():
            if not overwrite:  # appeared while we wrote
                raise UserError(
                    f"{str(bag_dir)!r} exists; pass --overwrite to replace it or choose another --out"
                )
            earlier = staging / "earlier"
            os.replace(bag_dir, earlier)
            try:
                os.replace(fresh, bag_dir)
            except BaseException:
                os.replace(earlier, bag_dir)  # the earlier bag back where it was
                raise
        else:
            os.replace(fresh, bag_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return counts
