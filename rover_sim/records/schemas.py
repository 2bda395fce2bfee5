"""What a run's MCAP log holds: frames, topics and the JSON Schema of every message.

The recorder (`rover_sim.records.recorder`) writes these and the report
(`rover_sim.records.report`) reads them back; both import this module, and neither needs
the other. Messages are JSON: the well-known Foxglove schemas for what Foxglove draws,
``rover_sim.*`` schemas for the rest.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

__all__ = [
    "CAMERA_NAME",
    "CAMERA_TOPIC_PREFIX",
    "FAULTS_TOPIC",
    "FLOAT64",
    "GRID_TOPIC",
    "IMAGE_FORMATS",
    "LINE_STRIP",
    "MEAN_TOPIC",
    "METRICS_TOPIC",
    "WHEELS_TOPIC",
    "SOIL_TOPIC_SCHEMAS",
    "POSE_TOPIC",
    "ROVER_FRAME",
    "SCENE_TOPIC",
    "SCHEMAS",
    "SUMMARY_RECORD",
    "TF_TOPIC",
    "TOPIC_SCHEMAS",
    "VARIANCE_TOPIC",
    "WORLD_FRAME",
]

WORLD_FRAME = "world"
ROVER_FRAME = "rover"

POSE_TOPIC = "/rover/pose"
TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
MEAN_TOPIC = "/model/mean"
VARIANCE_TOPIC = "/model/variance"
METRICS_TOPIC = "/metrics"
WHEELS_TOPIC = "/rover/wheels"
FAULTS_TOPIC = "/faults"
GRID_TOPIC = "/grid"
CAMERA_TOPIC_PREFIX = "/camera/"

#: Image formats Foxglove's CompressedImage accepts.
IMAGE_FORMATS = ("jpeg", "png", "webp", "avif")
#: Name of the metadata record written when the run ends.
SUMMARY_RECORD = "summary"

CAMERA_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")
#: Foxglove NumericType FLOAT64.
FLOAT64 = 8
#: LinePrimitive type LINE_STRIP.
LINE_STRIP = 0

# -- JSON Schemas ---------------------------------------------------------------------------
#
# The foxglove.* schemas follow Foxglove's published message definitions (field names,
# types, enums). Each also lists every field as ``required``: this writer always sends
# every field, and a reader may rely on that.


def _object(title: str, description: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": list(properties),
    }


def _number(description: str) -> dict[str, Any]:
    return {"type": "number", "description": description}


def _integer(description: str, minimum: int | None = 0) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "integer", "description": description}
    if minimum is not None:
        schema["minimum"] = minimum
    return schema


def _string(description: str) -> dict[str, Any]:
    return {"type": "string", "description": description}


def _boolean(description: str) -> dict[str, Any]:
    return {"type": "boolean", "description": description}


def _bytes(description: str) -> dict[str, Any]:
    return {"type": "string", "contentEncoding": "base64", "description": description}


def _array(description: str, items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "description": description, "items": items}


def _enum(description: str, names: dict[str, int]) -> dict[str, Any]:
    return {
        "type": "integer",
        "description": description,
        "oneOf": [{"title": name, "const": value} for name, value in names.items()],
    }


_TIME = _object(
    "time",
    "Timestamp",
    {
        "sec": _integer("Seconds"),
        "nsec": {**_integer("Nanoseconds"), "maximum": 999_999_999},
    },
)
_DURATION = _object(
    "duration",
    "Duration",
    {
        "sec": _integer("Seconds", minimum=None),
        "nsec": {**_integer("Nanoseconds"), "maximum": 999_999_999},
    },
)
_VECTOR2 = _object(
    "foxglove.Vector2", "A vector in 2D space", {"x": _number("x coordinate"), "y": _number("y coordinate")}
)
_VECTOR3 = _object(
    "foxglove.Vector3",
    "A vector in 3D space that represents a direction only",
    {
        "x": _number("x coordinate length"),
        "y": _number("y coordinate length"),
        "z": _number("z coordinate length"),
    },
)
_POINT3 = _object(
    "foxglove.Point3",
    "A point representing a position in 3D space",
    {
        "x": _number("x coordinate position"),
        "y": _number("y coordinate position"),
        "z": _number("z coordinate position"),
    },
)
_QUATERNION = _object(
    "foxglove.Quaternion",
    "A quaternion representing a rotation in 3D space",
    {"x": _number("x value"), "y": _number("y value"), "z": _number("z value"), "w": _number("w value")},
)
_POSE = _object(
    "foxglove.Pose",
    "A position and orientation for an object or reference frame in 3D space",
    {
        "position": {**_VECTOR3, "description": "Point denoting position in 3D space"},
        "orientation": {**_QUATERNION, "description": "Quaternion denoting orientation in 3D space"},
    },
)
_COLOR = _object(
    "foxglove.Color",
    "A color in RGBA format",
    {
        "r": _number("Red value between 0 and 1"),
        "g": _number("Green value between 0 and 1"),
        "b": _number("Blue value between 0 and 1"),
        "a": _number("Alpha value between 0 and 1"),
    },
)
_KEY_VALUE = _object(
    "foxglove.KeyValuePair",
    "A key with its associated value",
    {"key": _string("Key"), "value": _string("Value")},
)

_POSE_IN_FRAME = _object(
    "foxglove.PoseInFrame",
    "A timestamped pose for an object or reference frame in 3D space",
    {
        "timestamp": _TIME,
        "frame_id": _string("Frame of reference for pose position and orientation"),
        "pose": _POSE,
    },
)
_FRAME_TRANSFORM = _object(
    "foxglove.FrameTransform",
    "A transform between two reference frames in 3D space",
    {
        "timestamp": _TIME,
        "parent_frame_id": _string("Name of the parent frame"),
        "child_frame_id": _string("Name of the child frame"),
        "translation": _VECTOR3,
        "rotation": _QUATERNION,
    },
)
_FRAME_TRANSFORMS = _object(
    "foxglove.FrameTransforms",
    "An array of FrameTransform messages",
    {"transforms": _array("Array of transforms", _FRAME_TRANSFORM)},
)

_ARROW = _object(
    "foxglove.ArrowPrimitive",
    "A primitive representing an arrow",
    {
        "pose": _POSE,
        "shaft_length": _number("Length of the arrow shaft"),
        "shaft_diameter": _number("Diameter of the arrow shaft"),
        "head_length": _number("Length of the arrow head"),
        "head_diameter": _number("Diameter of the arrow head"),
        "color": _COLOR,
    },
)
_CUBE = _object(
    "foxglove.CubePrimitive",
    "A primitive representing a cube or rectangular prism",
    {"pose": _POSE, "size": _VECTOR3, "color": _COLOR},
)
_SPHERE = _object(
    "foxglove.SpherePrimitive",
    "A primitive representing a sphere or ellipsoid",
    {"pose": _POSE, "size": _VECTOR3, "color": _COLOR},
)
_CYLINDER = _object(
    "foxglove.CylinderPrimitive",
    "A primitive representing a cylinder, elliptic cylinder, or truncated cone",
    {
        "pose": _POSE,
        "size": _VECTOR3,
        "bottom_scale": _number("0-1, ratio of the diameter of the cylinder's bottom face"),
        "top_scale": _number("0-1, ratio of the diameter of the cylinder's top face"),
        "color": _COLOR,
    },
)
_LINE = _object(
    "foxglove.LinePrimitive",
    "A primitive representing a series of points connected by lines",
    {
        "type": _enum(
            "Drawing primitive to use for lines", {"LINE_STRIP": 0, "LINE_LOOP": 1, "LINE_LIST": 2}
        ),
        "pose": _POSE,
        "thickness": _number("Line thickness"),
        "scale_invariant": _boolean("Whether thickness is in pixels (true) or scene units (false)"),
        "points": _array("Points along the line", _POINT3),
        "color": _COLOR,
        "colors": _array("Per-point colors (optional; empty to use color)", _COLOR),
        "indices": _array("Indices into points (optional; empty to use all points)", _integer("Index")),
    },
)
_TRIANGLES = _object(
    "foxglove.TriangleListPrimitive",
    "A primitive representing a set of triangles or a surface tiled by triangles",
    {
        "pose": _POSE,
        "points": _array("Vertices to use for triangles, interpreted as a list of triples", _POINT3),
        "color": _COLOR,
        "colors": _array("Per-vertex colors (optional)", _COLOR),
        "indices": _array("Indices into points (optional)", _integer("Index")),
    },
)
_TEXT = _object(
    "foxglove.TextPrimitive",
    "A primitive representing a text label",
    {
        "pose": _POSE,
        "billboard": _boolean("Whether the text should respect pose.orientation (false) or face the camera"),
        "font_size": _number("Font size (height of one line of text)"),
        "scale_invariant": _boolean("Whether font_size is in pixels (true) or scene units (false)"),
        "color": _COLOR,
        "text": _string("Text"),
    },
)
_MODEL = _object(
    "foxglove.ModelPrimitive",
    "A primitive representing a 3D model file loaded from an external URL or embedded data",
    {
        "pose": _POSE,
        "scale": _VECTOR3,
        "color": _COLOR,
        "override_color": _boolean("Whether to use the color field to override all colors in the model"),
        "url": _string("URL pointing to model file"),
        "media_type": _string("Media type of embedded model (e.g. model/gltf-binary)"),
        "data": _bytes("Embedded model"),
    },
)
_ENTITY = _object(
    "foxglove.SceneEntity",
    "A visual element in a 3D scene. An entity may be composed of multiple primitives which all share the same frame of reference.",
    {
        "timestamp": _TIME,
        "frame_id": _string("Frame of reference"),
        "id": _string("Identifier for the entity; replaces an entity with the same id and frame_id"),
        "lifetime": {
            **_DURATION,
            "description": "Length of time (relative to timestamp) after which the entity is deleted; zero means never",
        },
        "frame_locked": _boolean("Whether the entity moves with its frame_id"),
        "metadata": _array("Additional user-provided metadata", _KEY_VALUE),
        "arrows": _array("Arrow primitives", _ARROW),
        "cubes": _array("Cube primitives", _CUBE),
        "spheres": _array("Sphere primitives", _SPHERE),
        "cylinders": _array("Cylinder primitives", _CYLINDER),
        "lines": _array("Line primitives", _LINE),
        "triangles": _array("Triangle list primitives", _TRIANGLES),
        "texts": _array("Text primitives", _TEXT),
        "models": _array("Model primitives", _MODEL),
    },
)
_DELETION = _object(
    "foxglove.SceneEntityDeletion",
    "Command to remove previously published entities",
    {
        "timestamp": _TIME,
        "type": _enum("Type of deletion action to perform", {"MATCHING_ID": 0, "ALL": 1}),
        "id": _string("Identifier which must match if type is MATCHING_ID"),
    },
)
_SCENE_UPDATE = _object(
    "foxglove.SceneUpdate",
    "An update to the entities displayed in a 3D scene",
    {
        "deletions": _array("Scene entities to delete", _DELETION),
        "entities": _array("Scene entities to add or replace", _ENTITY),
    },
)
_COMPRESSED_IMAGE = _object(
    "foxglove.CompressedImage",
    "A compressed image",
    {
        "timestamp": _TIME,
        "frame_id": _string("Frame of reference for the image"),
        "data": _bytes("Compressed image data"),
        "format": _string("Image format: jpeg, png, webp or avif"),
    },
)
_PACKED_FIELD = _object(
    "foxglove.PackedElementField",
    "A field present within each element in a byte array of packed elements",
    {
        "name": _string("Name of the field"),
        "offset": _integer("Byte offset from start of data buffer"),
        "type": _enum(
            "Type of data in the field. Integers are stored using little-endian byte order.",
            {
                "UNKNOWN": 0,
                "UINT8": 1,
                "INT8": 2,
                "UINT16": 3,
                "INT16": 4,
                "UINT32": 5,
                "INT32": 6,
                "FLOAT32": 7,
                "FLOAT64": 8,
            },
        ),
    },
)
_GRID = _object(
    "foxglove.Grid",
    "A 2D grid of data",
    {
        "timestamp": _TIME,
        "frame_id": _string("Frame of reference"),
        "pose": {
            **_POSE,
            "description": "Origin of grid's corner relative to frame of reference; grid is positioned in the x-y plane relative to this origin",
        },
        "column_count": _integer("Number of grid columns"),
        "cell_size": {
            **_VECTOR2,
            "description": "Size of single grid cell along x and y axes, relative to pose",
        },
        "row_stride": _integer("Number of bytes between rows in data"),
        "cell_stride": _integer("Number of bytes between cells within a row in data"),
        "fields": _array("Fields in data", _PACKED_FIELD),
        "data": _bytes("Grid cell data, interpreted using fields, in row-major (y-major) order"),
    },
)


def _nullable(schema: dict[str, Any]) -> dict[str, Any]:
    return {**schema, "type": [schema["type"], "null"]}


_XY = {
    "type": "array",
    "description": "(x, y) metres, east and north of the planning grid's centre",
    "items": {"type": "number"},
    "minItems": 2,
    "maxItems": 2,
}
_LEG = _object(
    "rover_sim.Leg",
    "What the physics mover recorded on the way to this sample",
    {
        "reached": _boolean("Whether the rover reached the waypoint without a fault"),
        "fault": {"type": ["string", "null"], "description": "stuck, timeout, tip_over, unstable, or null"},
        "distance_m": _number("3D path length of the chassis, m"),
        "wheel_distance_m": _number("Wheel odometry, m"),
        "drive_time_s": _number("Simulated time driving and coming to rest, s"),
        "energy_j": _number("Motor energy, J"),
        "max_tilt_deg": _number("Largest chassis tilt from vertical, degrees"),
        "miss_m": _number("Distance from the stop to the waypoint, m"),
        "steady_distance_m": _number("Wheel odometry over steady driving (straight, at speed), m"),
        "steady_advance_m": _number("Chassis advance along its heading over steady driving, m"),
        "steady_slip": _nullable(
            _number("Slip as a lab measures it, 1 - advance / odometry over steady driving (null: none)")
        ),
        "sinkage_mean_m": _number("Mean wheel sinkage while driving, m (0 on rigid ground)"),
        "sinkage_max_m": _number("Largest wheel sinkage while driving, m"),
        "drive_energy_j": _number("What the battery paid the drive motors on this leg (hotel load apart), J"),
        "stopped_by": {
            "type": ["string", "null"],
            "description": "The budget that stopped the leg where the rover was (energy, time, distance), or null",
        },
        "driving_distance_m": _number("Wheel odometry over steady driving in which the motors pushed, m"),
        "driving_advance_m": _number("Chassis advance along its heading over those periods, m"),
        "driving_slip": _nullable(
            _number("Driving slip, 1 - advance / odometry where the motors pushed (null: none)")
        ),
        "braking_distance_m": _number("Wheel odometry over steady driving in which the motors braked, m"),
        "braking_advance_m": _number("Chassis advance along its heading over those periods, m"),
        "skid": _nullable(
            _number("Skid, 1 - advance / odometry where the motors braked downhill, negative (null: none)")
        ),
    },
)
_COST = _object(
    "rover_sim.SampleCost",
    "What this sample cost the battery and the clock, by term",
    {
        **{name: _number(f"Battery energy: {name.removesuffix('_j')}, J")
           for name in ("drive_j", "hotel_j", "measurement_j", "compute_j", "recovery_j")},
        **{name: _number(f"Mission time: {name.removesuffix('_s')}, s")
           for name in ("drive_s", "measurement_s", "compute_s", "recovery_s")},
    },
)  # fmt: skip
_SAMPLE_METRICS = _object(
    "rover_sim.SampleMetrics",
    "One sample and the model's scores after the fit that followed it",
    {
        "index": _integer("0-based sample number"),
        "time_s": _number("Log time of the sample, s (simulated; the sample index in grid mode)"),
        "planned_xy": {**_XY, "description": "Waypoint the strategy proposed (after validation), m"},
        "xy": {**_XY, "description": "Where the rover measured, m"},
        "height_m": _nullable(_number("Driving-surface height at xy, m (null off the map)")),
        "cell": _integer("Planning cell nearest to xy"),
        "value": _number("Measured value (truth plus noise)"),
        "truth": _number("Noiseless value at xy"),
        "reached": _boolean("Whether the rover reached the waypoint"),
        "rejected_waypoint": {
            "type": ["string", "null"],
            "description": "The strategy's unusable proposal, if any",
        },
        "rms": _nullable(_number("RMS error of the mean over the grid (null before the first fit)")),
        "mean_variance": _nullable(
            _number("Mean predictive variance over the grid (null before the first fit)")
        ),
        "leg": {**_LEG, "type": ["object", "null"]},
        "cost": {**_COST, "type": ["object", "null"]},
        "compute_flop": _nullable(
            _number("The learner's work in the fit and prediction after this sample, FLOP")
        ),
        "battery_energy_j": _nullable(
            _number("Battery energy spent so far, this sample's included, J (null in grid mode)")
        ),
    },
)
_WHEEL_SOIL = _object(
    "rover_sim.WheelSoil",
    "Each wheel's soil state on deformable ground, at the pose rate (plot slip[0], sinkage_m[0], ...)",
    {
        "timestamp": _TIME,
        "wheels": _array("Wheel names, in the order of the arrays below", _string("name")),
        "slip": _array(
            "Slip 1 - v / (omega r) of each wheel over the last control period", {"type": "number"}
        ),
        "sinkage_m": _array("Sinkage of each wheel, m", {"type": "number"}),
        "load_n": _array("Normal load on each wheel (smoothed), N", {"type": "number"}),
        "thrust_n": _array("Soil thrust on each wheel, N", {"type": "number"}),
        "resistance_n": _array(
            "Soil resistance (compaction, bulldozing) on each wheel, N", {"type": "number"}
        ),
    },
)
_FAULT = _object(
    "rover_sim.Fault",
    "A leg that ended in a fault",
    {
        "index": _integer("Sample whose leg failed"),
        "time_s": _number("Log time, s"),
        "reason": _string("stuck, timeout, tip_over or unstable"),
        "position": {**_XY, "description": "Where the rover stopped (and measured), m"},
        "planned_xy": {**_XY, "description": "The waypoint it was driving to, m"},
    },
)
_PLANNING_GRID = _object(
    "rover_sim.PlanningGrid",
    "The terrain's planning grid and truth, once at the start of the run",
    {
        "terrain": _string("Terrain name or source"),
        "mode": _string("physics or grid"),
        "total_samples": _integer("Samples the run will take"),
        "shape": _array("(rows, cols) of the full lattice; row 0 is south", _integer("count")),
        "spacing_m": _number("Lattice spacing, m"),
        "origin_xy": {
            **_XY,
            "description": "Centre of lattice node (row 0, col 0), the south-west corner node, m",
        },
        "cells": _array(
            "(row, col) of each planning cell with data", _array("(row, col)", _integer("index"))
        ),
        "xy": _array("Position of each planning cell, m", _XY),
        "truth": _array("Noiseless value at each planning cell", {"type": "number"}),
        "true_min_xy": {**_XY, "description": "Planning cell with the smallest truth, m"},
        "start_xy": {**_XY, "description": "Start cell, m"},
        "metres_per_unit": _number("Metres per unit of the paper's coordinates"),
        "field_name": _string("What the science field is"),
        "field_units": _string("Units of the science field"),
    },
)

#: JSON Schema of every schema name used in the file.
SCHEMAS: Mapping[str, dict[str, Any]] = {
    schema["title"]: schema
    for schema in (
        _POSE_IN_FRAME,
        _FRAME_TRANSFORMS,
        _SCENE_UPDATE,
        _COMPRESSED_IMAGE,
        _GRID,
        _SAMPLE_METRICS,
        _WHEEL_SOIL,
        _FAULT,
        _PLANNING_GRID,
    )
}
#: Topics a run writes only on deformable ground (the channel is made with the first message).
SOIL_TOPIC_SCHEMAS: Mapping[str, str] = {WHEELS_TOPIC: "rover_sim.WheelSoil"}
#: Schema name of each fixed topic (cameras, ``/camera/<name>``, use foxglove.CompressedImage).
TOPIC_SCHEMAS: Mapping[str, str] = {
    POSE_TOPIC: "foxglove.PoseInFrame",
    TF_TOPIC: "foxglove.FrameTransforms",
    SCENE_TOPIC: "foxglove.SceneUpdate",
    MEAN_TOPIC: "foxglove.Grid",
    VARIANCE_TOPIC: "foxglove.Grid",
    METRICS_TOPIC: "rover_sim.SampleMetrics",
    FAULTS_TOPIC: "rover_sim.Fault",
    GRID_TOPIC: "rover_sim.PlanningGrid",
}
