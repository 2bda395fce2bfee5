"""Telemetry: the MCAP recorder, read back through the mcap reader and `rover_sim.records.report`.

Short runs on the parabola in grid mode (through `execute`) and physics mode (the loop
built here, since the recorder must also watch the physics); a run killed with SIGKILL;
files cut off mid-chunk.
"""

from __future__ import annotations

import base64
import json
import math
import os
import signal
import subprocess
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from rover_sim.episode import EpisodeCallback, run_episode
from rover_sim.records.recorder import McapRecorder
from rover_sim.records.report import metrics_from_log, read_run, rebuildable_reasons
from rover_sim.records.schemas import IMAGE_FORMATS, SCHEMAS, TOPIC_SCHEMAS
from rover_sim.registry import make_model, make_strategy, make_terrain
from rover_sim.runs.options import RunConfig
from rover_sim.runs.run import execute, metrics_document, metrics_record
from rover_sim.sim.physics import PhysicsMover, PhysicsOptions

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = 12
SEED_SAMPLES = 10
FITS = SAMPLES - SEED_SAMPLES + 1
GP_OPTIONS = {"iterations": 20}  # a cheap fit: the model's quality is not under test here
#: Legs longer than this time out, so the physics run has faults to log.
LEG_BUDGET_S = 8.0
METADATA = {"config": {"terrain": "parabola", "seed": "3"}, "versions": {"rover-sim": "test"}}
PNG = b"\x89PNG\r\n\x1a\n not really an image"
#: Keys of metrics.json that are wall-clock timings, which the log does not hold.
TIMINGS = {"fit_seconds", "predict_seconds", "wall_seconds"}


class ImageFeed(EpisodeCallback):
    """Stands in for the renderer: one image per sample, stamped with the recorder's clock."""

    def __init__(self, recorder: McapRecorder) -> None:
        self.recorder = recorder

    def on_sample(self, sample, rms, mean_variance) -> None:  # type: ignore[no-untyped-def]
        self.recorder.add_image("overhead", self.recorder.now_s, PNG, "png")


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory) -> tuple[Path, dict[str, Any]]:
    path = tmp_path_factory.mktemp("grid") / "run.mcap"
    recorder = McapRecorder(path, metadata=METADATA)
    config = RunConfig(mode="grid", samples=SAMPLES, seed=3, model_options=GP_OPTIONS)
    document = execute(config, None, callbacks=[recorder, ImageFeed(recorder)])
    return path, document


def _physics_run(path: Path, seed: int, extra: Sequence[Any] = ()) -> dict[str, Any]:
    """A short physics run recorded to ``path``; ``extra`` watch it after the recorder, as
    callbacks and physics observers. Returns its metrics.json document."""
    terrain = make_terrain("parabola")
    model = make_model("gp", seed=seed, **GP_OPTIONS)
    strategy = make_strategy("active", offered={"stride": terrain.science_blind_stride})
    recorder = McapRecorder(path, metadata=METADATA)
    mover = PhysicsMover(
        options=PhysicsOptions(leg_time_base_s=LEG_BUDGET_S, leg_time_per_m_s=0.0),
        observers=[recorder, *extra],
    )
    result = run_episode(
        terrain, model, strategy, seed=seed, samples=SAMPLES, mover=mover, callbacks=[recorder, *extra]
    )
    config = RunConfig(mode="physics", samples=SAMPLES, seed=seed, model_options=GP_OPTIONS)
    return metrics_document(
        metrics_record(
            config,
            terrain,
            result,
            model_options=dict(model.options()),
            strategy_options=dict(strategy.options()),
        )
    )


@pytest.fixture(scope="module")
def physics_run(tmp_path_factory) -> tuple[Path, dict[str, Any]]:
    path = tmp_path_factory.mktemp("physics") / "run.mcap"
    return path, _physics_run(path, seed=4)


def _messages(path: Path) -> list[tuple[str, str, bytes, int, dict[str, Any]]]:
    """(topic, schema name, schema text, log time, decoded message) in file order."""
    with open(path, "rb") as stream:
        return [
            (channel.topic, schema.name, schema.data, message.log_time, json.loads(message.data))
            for schema, channel, message in make_reader(stream).iter_messages(log_time_order=False)
        ]


_TYPES = {
    "object": dict,
    "array": list,
    "string": str,
    "boolean": bool,
    "integer": int,
    "number": (int, float),
    "null": type(None),
}


def _check(instance: Any, schema: dict[str, Any], where: str = "$") -> None:
    """Assert that ``instance`` has the schema's types and required keys, recursively."""
    if "type" in schema:
        types = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        ok = any(
            isinstance(instance, _TYPES[t])
            and not (isinstance(instance, bool) and t in ("integer", "number"))
            for t in types
        )
        assert ok, f"{where}: {instance!r:.80} is not {types}"
    if isinstance(instance, dict):
        missing = set(schema.get("required", ())) - set(instance)
        assert not missing, f"{where}: missing {sorted(missing)}"
        for key, value in instance.items():
            if key in schema.get("properties", {}):
                _check(value, schema["properties"][key], f"{where}.{key}")
    if isinstance(instance, list) and "items" in schema:
        for i, item in enumerate(instance):
            _check(item, schema["items"], f"{where}[{i}]")


def _check_file(path: Path) -> Counter[str]:
    """Schemas, encodings, JSON validity and per-channel monotonic log times; message counts."""
    last: dict[str, int] = {}
    counts: Counter[str] = Counter()
    for topic, schema_name, schema_text, log_time, message in _messages(path):
        expected = TOPIC_SCHEMAS.get(topic, "foxglove.CompressedImage")
        assert schema_name == expected
        schema = json.loads(schema_text)
        assert schema == SCHEMAS[schema_name]
        _check(message, schema, topic)
        assert log_time >= last.get(topic, 0), f"{topic} went back in time"
        last[topic] = log_time
        if "timestamp" in message:
            assert message["timestamp"]["sec"] * 10**9 + message["timestamp"]["nsec"] == log_time
        counts[topic] += 1
    return counts


def _against_foxglove(schema: dict, descriptor, where: str) -> list[str]:  # type: ignore[no-untyped-def]
    """Where the JSON Schema ``schema`` differs from Foxglove's published message definition
    ``descriptor`` (the protobuf one, from Foxglove's own package): field names, array or
    not, scalar types, enum names and numbers, recursively."""
    from google.protobuf.descriptor import FieldDescriptor as F

    scalar = {F.TYPE_DOUBLE: "number", F.TYPE_FLOAT: "number", F.TYPE_FIXED32: "integer",
              F.TYPE_UINT32: "integer", F.TYPE_INT32: "integer", F.TYPE_UINT64: "integer",
              F.TYPE_INT64: "integer", F.TYPE_FIXED64: "integer", F.TYPE_STRING: "string",
              F.TYPE_BOOL: "boolean", F.TYPE_BYTES: "string", F.TYPE_ENUM: "integer"}  # fmt: skip
    ours = schema.get("properties", {})
    theirs = {field.name: field for field in descriptor.fields}
    found = [f"{where}: lacks {name}" for name in sorted(set(theirs) - set(ours))]
    found += [f"{where}: {name} is not a Foxglove field" for name in sorted(set(ours) - set(theirs))]
    for name in sorted(set(ours) & set(theirs)):
        field, mine = theirs[name], ours[name]
        repeated = field.is_repeated if hasattr(field, "is_repeated") else field.label == F.LABEL_REPEATED
        if repeated:
            if mine.get("type") != "array":
                found.append(f"{where}.{name}: should be an array")
                continue
            mine = mine["items"]
        if field.type == F.TYPE_MESSAGE:
            if field.message_type.full_name in ("google.protobuf.Timestamp", "google.protobuf.Duration"):
                if set(mine.get("properties", {})) != {"sec", "nsec"}:
                    found.append(f"{where}.{name}: a time is {{sec, nsec}} in Foxglove's JSON")
                continue
            found += _against_foxglove(mine, field.message_type, f"{where}.{name}")
            continue
        if mine.get("type") != scalar[field.type]:
            found.append(f"{where}.{name}: {mine.get('type')} where Foxglove has {scalar[field.type]}")
        if field.type == F.TYPE_BYTES and mine.get("contentEncoding") != "base64":
            found.append(f"{where}.{name}: bytes travel as base64 in JSON")
        if field.type == F.TYPE_ENUM:
            values = {value.name: value.number for value in field.enum_type.values}
            if {o["title"]: o["const"] for o in mine.get("oneOf", [])} != values:
                found.append(f"{where}.{name}: enum differs from {values}")
    return found


def _foxglove_descriptor(title: str):  # type: ignore[no-untyped-def]
    import importlib

    short = title.split(".", 1)[1]
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{short}_pb2"), short).DESCRIPTOR


@pytest.mark.parametrize("title", sorted(t for t in SCHEMAS if t.startswith("foxglove.")))
def test_foxglove_schemas_match_foxgloves_published_definitions(title):
    assert _against_foxglove(SCHEMAS[title], _foxglove_descriptor(title), title) == []


def test_the_schema_comparison_sees_a_wrong_field():
    import copy

    grid = copy.deepcopy(SCHEMAS["foxglove.Grid"])
    grid["properties"]["column_count"]["type"] = "number"
    del grid["properties"]["row_stride"]
    grid["properties"]["data"].pop("contentEncoding")
    problems = _against_foxglove(grid, _foxglove_descriptor("foxglove.Grid"), "foxglove.Grid")
    assert "foxglove.Grid: lacks row_stride" in problems
    assert "foxglove.Grid.data: bytes travel as base64 in JSON" in problems
    assert "foxglove.Grid.column_count: number where Foxglove has integer" in problems


def test_our_own_schemas_are_named_objects():
    for name in ("rover_sim.SampleMetrics", "rover_sim.Fault", "rover_sim.PlanningGrid"):
        assert SCHEMAS[name]["title"] == name and SCHEMAS[name]["type"] == "object"


def test_grid_run_round_trips_with_a_message_per_sample(grid_run):
    path, document = grid_run
    counts = _check_file(path)
    assert counts == {
        "/grid": 1,
        "/rover/pose": SAMPLES,
        "/tf": SAMPLES,
        "/scene": SAMPLES,
        "/metrics": SAMPLES,
        "/model/mean": FITS,
        "/model/variance": FITS,
        "/camera/overhead": SAMPLES,
    }
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        metadata = {record.name: record.metadata for record in reader.iter_metadata()}
        summary = reader.get_summary()
    assert metadata["config"] == METADATA["config"] and metadata["versions"] == METADATA["versions"]
    assert metadata["summary"]["status"] == "complete" and metadata["summary"]["samples"] == str(SAMPLES)
    # A chunk at the start and one per sample: what a killed run can be read back to. The
    # image fed after the last sample's flush goes out in one more, when the file is finished.
    assert summary.statistics.chunk_count == 1 + SAMPLES + 1
    assert summary.chunk_indexes[0].compression in ("zstd", "lz4", "")
    times = [t for topic, _, _, t, _ in _messages(path) if topic == "/metrics"]
    assert times == [i * 10**9 for i in range(SAMPLES)]  # grid mode: one second per sample


def test_grid_messages_carry_the_run(grid_run):
    path, document = grid_run
    messages = _messages(path)
    mean = [m for topic, _, _, _, m in messages if topic == "/model/mean"][-1]
    rows, cols = document["grid_shape"]
    assert mean["column_count"] == cols and mean["cell_size"] == {"x": 2.0, "y": 2.0}
    values = np.frombuffer(base64.b64decode(mean["data"]), dtype="<f8").reshape(rows, cols)
    assert np.all(np.isfinite(values))  # the parabola has data everywhere
    # The pose is the south-west corner of the south-west cell.
    assert mean["pose"]["position"]["x"] == pytest.approx(-20.0 - 1.0)
    assert mean["pose"]["position"]["y"] == pytest.approx(-20.0 - 1.0)
    image = [m for topic, _, _, _, m in messages if topic == "/camera/overhead"][0]
    assert base64.b64decode(image["data"]) == PNG and image["format"] == "png"
    scene = [m for topic, _, _, _, m in messages if topic == "/scene"][-1]
    entities = {e["id"]: e for e in scene["entities"]}
    assert set(entities) == {"planning_grid", "trajectory", "waypoints", "samples"}
    assert len(entities["samples"]["spheres"]) == len(entities["waypoints"]["cubes"]) == SAMPLES
    assert len(entities["trajectory"]["lines"][0]["points"]) == SAMPLES + 1  # the start, then each sample
    metrics = [m for topic, _, _, _, m in messages if topic == "/metrics"]
    assert [m["rms"] for m in metrics] == document["rms"]


def test_metrics_from_a_grid_log_equal_metrics_json(grid_run):
    path, document = grid_run
    log = read_run(path)
    assert log.complete and log.finished and log.error is None
    assert log.samples_read == SAMPLES and log.prediction_index == SAMPLES - 1
    assert log.metadata["config"] == METADATA["config"]
    assert log.pose.shape == (SAMPLES, 4)
    rebuilt = metrics_from_log(log)
    assert set(rebuilt) >= {
        "samples",
        "rms",
        "mean_variance",
        "grid_distance_m",
        "grid_distance_3d_m",
        "convergence",
        "min_location_error_m",
    }
    assert not set(rebuilt) & TIMINGS
    for key, value in rebuilt.items():
        assert value == document[key], key


def test_physics_run_round_trips_with_faults_and_poses(physics_run):
    path, document = physics_run
    counts = _check_file(path)
    faults = sum(s["leg"]["fault"] is not None for s in document["samples"])
    assert faults >= 1  # the short leg budget makes sure
    assert counts["/faults"] == faults
    for topic in ("/scene", "/metrics"):
        assert counts[topic] == SAMPLES
    assert counts["/grid"] == 1 and counts["/model/mean"] == counts["/model/variance"] == FITS
    assert counts["/rover/pose"] == counts["/tf"] >= 1
    log = read_run(path)
    assert [f["reason"] for f in log.faults] == [
        s["leg"]["fault"] for s in document["samples"] if s["leg"]["fault"] is not None
    ]
    # Sample messages carry the simulated time at the sample: the drive times add up.
    times = np.array([s["time_s"] for s in log.samples])
    np.testing.assert_allclose(np.diff(times), np.diff(document["drive_time_s"]), atol=1e-6)
    # Poses at most at the pose rate (10 Hz) of simulated time.
    assert np.all(np.diff(log.pose[:, 0]) >= 0.1 - 1e-6)


def test_physics_poses_cover_the_drives_at_the_pose_rate(physics_run):
    path, _ = physics_run
    pose = read_run(path).pose
    assert np.max(np.diff(pose[:, 0])) <= 0.1 + 0.05 + 1e-6


def test_metrics_from_a_physics_log_equal_metrics_json(physics_run):
    path, document = physics_run
    log = read_run(path)
    assert log.complete and log.samples_read == SAMPLES
    rebuilt = metrics_from_log(log)
    assert set(rebuilt) >= {
        "physical_distance_m",
        "wheel_distance_m",
        "drive_time_s",
        "energy_j",
        "failed_legs",
    }
    assert "physical_distance_m" in rebuilt["convergence"]
    # The error by roughness needs the terrain's raster, which the log does not hold.
    for key, value in rebuilt.items():
        expected = rebuildable_reasons(document[key]) if key == "null_reasons" else document[key]
        assert value == expected, key


def _fake_scene(time_s: float) -> SimpleNamespace:
    qpos = np.array([1.0, 2.0, 0.3, 1.0, 0.0, 0.0, 0.0])
    return SimpleNamespace(
        data=SimpleNamespace(time=time_s, qpos=qpos),
        terrain=SimpleNamespace(grid_spacing_m=2.0),
        wheels=None,  # rigid ground: no soil state
    )


@pytest.mark.parametrize("rate_hz", [10.0, 4.0])
def test_poses_follow_the_pose_rate_of_simulated_time(tmp_path, rate_hz):
    recorder = McapRecorder(tmp_path / "run.mcap", metadata={}, pose_rate_hz=rate_hz)
    recorder.on_physics_reset(_fake_scene(0.35))
    # MuJoCo's clock adds up 5 ms steps, so control periods land a hair off round numbers.
    time_s = 0.35
    for _ in range(100):
        for _ in range(10):
            time_s += 0.005
        recorder.on_physics_step(_fake_scene(time_s), np.zeros(2))
    recorder.close()
    log = read_run(tmp_path / "run.mcap")
    assert log.finished and not log.complete  # finished without on_end: no summary
    expected = 0.35 + np.arange(int(5.0 * rate_hz + 1e-6) + 1) / rate_hz  # from the reset to 5.35 s
    np.testing.assert_allclose(log.pose[:, 0], expected, atol=1e-6)
    assert log.message_counts["/tf"] == len(expected)


#: Numbers that JSON writes in every way it can: shortest repr, signed zero, extremes,
#: non-finite (null), numpy scalars (their value), integers and a bool (as themselves).
AWKWARD_NUMBERS = [0.1, -0.0, 1e-300, -1.5e300, 2.0 / 3.0, math.nan, math.inf, -math.inf]
AWKWARD_NUMBERS += [np.float64(0.3), np.float32(0.1), np.float64(np.nan), 2, True]


def test_the_pose_periods_messages_are_the_generic_encoding_byte_for_byte(tmp_path):
    """The pose, transform and wheel messages are written without the generic encoder (for
    speed): their bytes must be what it writes for the same message."""
    from rover_sim.records.recorder import _encode

    values = AWKWARD_NUMBERS
    wheels = SimpleNamespace(
        names=("front_left", "rear_right"),
        slip=values[:4],
        sinkage_m=values[4:8],
        load_n=values[8:12],
        thrust_n=values[12:] + values[:2],
        resistance_n=[np.float64(1.25), 1e308, 0.0],
    )
    scene = _fake_scene(0.35)
    scene.wheels = wheels
    poses = [((1.0, 2.0, 0.3), (1.0, 0.0, 0.0, 0.0))]
    poses += [(tuple(values[i : i + 3]), tuple(values[i + 3 : i + 7])) for i in range(0, 6)]
    path = tmp_path / "run.mcap"
    recorder = McapRecorder(path, metadata={})
    recorder.on_physics_reset(scene)  # the physics tick: qpos read as floats
    for k, (position, quaternion) in enumerate(poses, start=1):
        recorder._publish_pose(k * 10**9 + 7, position, quaternion)  # type: ignore[arg-type]
    recorder.close()

    def pose(time_ns, position, quaternion):  # type: ignore[no-untyped-def]
        # The messages as `rover_sim.records.schemas` describes them, plain dicts.
        stamp = {"sec": time_ns // 10**9, "nsec": time_ns % 10**9}
        w, qx, qy, qz = (float(q) for q in quaternion)
        body = {
            "position": {"x": float(position[0]), "y": float(position[1]), "z": float(position[2])},
            "orientation": {"x": qx, "y": qy, "z": qz, "w": w},
        }
        transform = {
            "timestamp": stamp,
            "parent_frame_id": "world",
            "child_frame_id": "rover",
            "translation": body["position"],
            "rotation": body["orientation"],
        }
        return [
            ("/rover/pose", {"timestamp": stamp, "frame_id": "world", "pose": body}),
            ("/tf", {"transforms": [transform]}),
        ]

    reset_ns = 350_000_000
    expected = pose(reset_ns, *poses[0])
    keys = ("slip", "sinkage_m", "load_n", "thrust_n", "resistance_n")
    wheel_message = {"timestamp": {"sec": 0, "nsec": reset_ns}, "wheels": list(wheels.names)}
    expected.append(("/rover/wheels", wheel_message | {k: list(getattr(wheels, k)) for k in keys}))
    for k, (position, quaternion) in enumerate(poses, start=1):
        expected += pose(k * 10**9 + 7, position, quaternion)
    with open(path, "rb") as stream:
        written = [
            (channel.topic, bytes(message.data))
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False)
        ]
    assert written == [(topic, _encode(message).encode()) for topic, message in expected]


def test_the_drawn_trajectory_keeps_a_point_a_step_from_the_last_one_rounded(tmp_path):
    """The trajectory skips rounding the positions well short of a step (for speed): it must
    keep exactly the points that rounding every position first would keep."""
    rng = np.random.default_rng(7)
    step_m = 2.0 / 10  # the fake terrain's grid spacing / 10
    # A walk whose moves fall on both sides of the step, many within a millimetre of it.
    moves = rng.choice([0.05, step_m - 0.0012, step_m - 0.0004, step_m, step_m + 0.0004, 0.3], 3000)
    headings = rng.uniform(0, 2 * np.pi, (3000, 2))
    offsets = moves[:, None] * np.stack(
        [np.cos(headings[:, 0]) * np.cos(headings[:, 1]), np.sin(headings[:, 0]) * np.cos(headings[:, 1]),
         np.sin(headings[:, 1])], axis=1,
    )  # fmt: skip
    positions = np.array([1.0, 2.0, 0.3]) + np.cumsum(offsets, axis=0)
    recorder = McapRecorder(tmp_path / "run.mcap", metadata={})
    scene = _fake_scene(0.0)
    recorder.on_physics_reset(scene)
    for k, position in enumerate(positions, start=1):
        scene.data.time, scene.data.qpos = 0.05 * k, np.append(position, [1.0, 0.0, 0.0, 0.0])
        recorder.on_physics_step(scene, np.zeros(2))
    recorder.close()
    kept: list[tuple[float, float, float]] = []
    for x, y, z in [(1.0, 2.0, 0.3), *positions.tolist()]:
        point = (round(x, 3), round(y, 3), round(z, 3))
        if not kept or math.dist(kept[-1], point) >= step_m:
            kept.append(point)
    assert len(kept) > 1000
    assert [(p["x"], p["y"], p["z"]) for p in recorder._trajectory] == kept


def test_image_times_must_not_go_back_and_formats_are_foxglove_ones(tmp_path):
    with McapRecorder(tmp_path / "run.mcap", metadata={}) as recorder:
        recorder.add_image("chase", 2.0, PNG, "png")
        with pytest.raises(ValueError, match="backwards"):
            recorder.add_image("chase", 1.0, PNG, "png")
        recorder.add_image("overhead", 1.0, PNG, IMAGE_FORMATS[0])  # cameras keep their own clocks
        with pytest.raises(ValueError, match="format"):
            recorder.add_image("chase", 3.0, PNG, "bmp")
        with pytest.raises(ValueError, match="camera name"):
            recorder.add_image("a/b", 3.0, PNG, "png")
    assert read_run(tmp_path / "run.mcap").message_counts == {"/camera/chase": 1, "/camera/overhead": 1}


def test_metadata_must_be_strings_and_summary_is_ours(tmp_path):
    with pytest.raises(TypeError, match="metadata record 'config' must map strings to strings"):
        McapRecorder(tmp_path / "a.mcap", metadata={"config": {"seed": 3}})  # type: ignore[dict-item]
    with pytest.raises(ValueError, match="summary"):
        McapRecorder(tmp_path / "b.mcap", metadata={"summary": {}})


def test_a_file_cut_anywhere_reads_up_to_its_last_complete_chunk(grid_run, tmp_path):
    path, document = grid_run
    data = path.read_bytes()
    with open(path, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    # Cut inside every chunk and just after it; the samples in the chunks before the cut survive.
    ends = [c.chunk_start_offset + c.chunk_length for c in chunks]
    cuts = [(c.chunk_start_offset + c.chunk_length // 2, i) for i, c in enumerate(chunks)]
    cuts += [(end, i + 1) for i, end in enumerate(ends)]
    cut_file = tmp_path / "cut.mcap"
    for cut, whole_chunks in sorted(cuts):
        cut_file.write_bytes(data[:cut])
        log = read_run(cut_file)
        assert not log.complete and not log.finished and log.error
        # Chunk 0 holds the grid; chunk k (1 <= k <= SAMPLES) holds sample k - 1; the last an image.
        assert log.samples_read == min(max(whole_chunks - 1, 0), SAMPLES)
        assert (log.grid is not None) == (whole_chunks >= 1)
        rebuilt = metrics_from_log(log)
        assert rebuilt["rms"] == document["rms"][: log.samples_read]
        assert rebuilt["grid_distance_m"] == document["grid_distance_m"][: log.samples_read]
    for cut in (0, 5, 8, 20):  # nothing, half the magic, the magic alone, into the header
        cut_file.write_bytes(data[:cut])
        log = read_run(cut_file)
        assert log.samples_read == 0 and log.metadata == {} and log.error


#: The killed run is the physics fixture's run, killed while driving after this sample.
KILL_AFTER = 10


class Killer(EpisodeCallback):
    """Sends SIGKILL to its own process two control periods into the leg after sample ``after``."""

    def __init__(self, after: int) -> None:
        self.after = after
        self.steps = -1

    def on_sample(self, sample, rms, mean_variance) -> None:  # type: ignore[no-untyped-def]
        if sample.index == self.after:
            self.steps = 0

    def on_physics_reset(self, scene) -> None:  # type: ignore[no-untyped-def]
        pass

    def on_physics_step(self, scene, target_xy_m) -> None:  # type: ignore[no-untyped-def]
        if self.steps >= 0:
            self.steps += 1
            if self.steps == 2:
                os.kill(os.getpid(), signal.SIGKILL)


KILLED_RUN = """
import sys
from pathlib import Path

from tests.test_telemetry import KILL_AFTER, Killer, _physics_run

_physics_run(Path(sys.argv[1]), seed=4, extra=[Killer(KILL_AFTER)])
"""


def test_a_run_killed_with_sigkill_reads_back_to_its_last_sample(tmp_path, physics_run):
    # The killer comes after the recorder, as a callback and as a physics observer, so the
    # process dies mid-leg with the recorder's next chunk still open in memory.
    path = tmp_path / "run.mcap"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", KILLED_RUN, str(path)], cwd=ROOT, env=env, timeout=300, capture_output=True
    )
    assert done.returncode == -signal.SIGKILL, done.stderr.decode()[-2000:]
    log = read_run(path)
    assert not log.complete and not log.finished and "summary" not in log.metadata
    # The recorder flushed after sample KILL_AFTER, before the killer saw it.
    assert log.samples_read == KILL_AFTER + 1
    assert log.metadata["config"] == METADATA["config"]
    assert log.prediction_index == KILL_AFTER and log.mean is not None
    # The same seed gave the same run up to the kill.
    _, document = physics_run
    rebuilt = metrics_from_log(log)
    for key in ("rms", "grid_distance_m", "physical_distance_m", "energy_j"):
        assert rebuilt[key] == document[key][: KILL_AFTER + 1], key
    assert _without_wall_time(rebuilt["samples"]) == _without_wall_time(document["samples"][: KILL_AFTER + 1])


def _without_wall_time(samples: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Samples without their legs' wall-clock time, the one thing two equal runs differ in."""
    return [{**s, "leg": {k: v for k, v in s["leg"].items() if k != "wall_s"}} for s in samples]


def test_sample_colours_in_the_log_follow_the_terrain_textures_scale(grid_run):
    # One colour rule (terrains.colours): the log's sample spheres use the texture's range,
    # the science values on the elevation nodes, not the planning cells' truth range
    # (on the parabola the driving surface reaches a spacing past the cells, so the two differ).
    from terrains.colours import science_colours, science_range

    path, document = grid_run
    terrain = make_terrain("parabola")
    low, high = science_range(terrain)
    assert high > max(terrain.truth) + 0.1, "the test needs a texture range wider than the truth's"
    scenes = [m for topic, _, _, _, m in _messages(path) if topic == "/scene"]
    spheres = next(e for e in scenes[-1]["entities"] if e["id"] == "samples")["spheres"]
    values = [s["value"] for s in document["samples"]]
    expected = science_colours(np.array(values), value_range=(low, high))
    got = np.array([[s["color"]["r"], s["color"]["g"], s["color"]["b"]] for s in spheres])
    np.testing.assert_allclose(got, expected, atol=5e-5)  # the log rounds colours to 4 decimals
