"""The ROS 2 bag export (`rover_sim.records.ros2`): `rover-sim export ros2` and `run --ros2`.

The bags are read back with readers independent of the writer (rosbags): the MCAP file
with the ``mcap`` reader and Foxglove's CDR decoder (``mcap_ros2``), which decodes each
message from the definition the bag embeds, and ``metadata.yaml`` with PyYAML. What they
read is compared with the run's own log, read as JSON without the exporter's code.
"""

from __future__ import annotations

import base64
import json
import math
import os
import re
import shutil
from collections import Counter, defaultdict
from pathlib import Path

# MuJoCo binds its GL backend when it is first imported (the physics run's cameras):
# headless EGL unless the environment says otherwise.
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from rover_sim.cli import main  # noqa: E402
from rover_sim.records import ros2  # noqa: E402
from rover_sim.records.report import read_run  # noqa: E402

GRID_ARGS = ["--mode", "grid", "--terrain", "parabola", "--samples", "12", "--no-render", "--quiet"]
#: A short physics run on a deformable soil (so it logs the wheels), with its cameras
#: where this machine can render.
PHYSICS_ARGS = [
    "--mode",
    "physics",
    "--terrain",
    "parabola",
    "--samples",
    "3",
    "--seed-samples",
    "2",
    "--quiet",
]
SOIL_ARGS = ["--soil", "lunar-regolith"]


def _can_render() -> bool:
    from rover_sim.records.render import gl_backend_available

    return gl_backend_available()[0]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A grid run and a physics run, each written with --ros2."""
    root = tmp_path_factory.mktemp("ros2")
    grid, physics = root / "grid", root / "physics"
    assert main(["run", *GRID_ARGS, "--ros2", "--out", str(grid)]) == 0
    render = [] if _can_render() else ["--no-render"]
    assert main(["run", *PHYSICS_ARGS, *SOIL_ARGS, *render, "--ros2", "--out", str(physics)]) == 0
    return {"grid": grid, "physics": physics}


# -- independent readers -------------------------------------------------------------------


def log_messages(run_dir: Path) -> dict[str, list[tuple[int, dict]]]:
    """The run log's messages by topic: (log time ns, JSON), read with the plain mcap reader."""
    found: dict[str, list[tuple[int, dict]]] = defaultdict(list)
    with open(run_dir / "run.mcap", "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            found[channel.topic].append((message.log_time, json.loads(message.data)))
    return found


def bag_messages(bag_dir: Path) -> dict[str, list[tuple[int, int, str, object]]]:
    """The bag's messages by topic: (log time, publish time, schema name, decoded message),
    decoded by Foxglove's CDR decoder from the definitions embedded in the file."""
    (storage,) = bag_dir.glob("*.mcap")
    found: dict[str, list] = defaultdict(list)
    with open(storage, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            found[channel.topic].append((message.log_time, message.publish_time, schema.name, decoded))
    return found


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def bag(run_dir: Path) -> dict[str, list]:
    return bag_messages(run_dir / "ros2")


def image_array(image) -> np.ndarray:
    assert image.encoding == "32FC1" and image.is_bigendian == 0 and image.step == 4 * image.width
    return np.frombuffer(bytes(image.data), dtype="<f4").reshape(image.height, image.width)


def log_grid(message: dict) -> np.ndarray:
    """A foxglove.Grid of float64 cells, rows from the south, as the log holds it."""
    cols = message["column_count"]
    return np.frombuffer(base64.b64decode(message["data"]), dtype="<f8").reshape(-1, cols)


# -- what --ros2 writes ----------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_run_with_ros2_writes_the_bag_beside_the_log(runs, mode):
    bag_dir = runs[mode] / "ros2"
    assert (bag_dir / "metadata.yaml").is_file()
    assert [p.name for p in bag_dir.iterdir() if p.suffix == ".mcap"] == ["ros2.mcap"]
    assert (runs[mode] / "run.mcap").is_file() and (runs[mode] / "metrics.json").is_file()


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_every_topic_has_its_standard_type_and_the_logs_count(runs, mode):
    log, found = log_messages(runs[mode]), bag(runs[mode])
    types = {topic: {item[2] for item in items} for topic, items in found.items()}
    assert all(len(names) == 1 for names in types.values())
    types = {topic: names.pop() for topic, names in types.items()}
    samples = [m for _, m in log["/metrics"]]
    expected = {
        "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
        "/tf": ("tf2_msgs/msg/TFMessage", len(log["/tf"])),
        "/rover/pose": ("geometry_msgs/msg/PoseStamped", len(log["/rover/pose"])),
        "/rover/path": ("nav_msgs/msg/Path", len(samples)),
        "/model/mean": ("sensor_msgs/msg/Image", len(log["/model/mean"])),
        "/model/variance": ("sensor_msgs/msg/Image", len(log["/model/variance"])),
        "/field/truth": ("sensor_msgs/msg/Image", 1),
        "/samples": ("visualization_msgs/msg/MarkerArray", len(log["/scene"])),
        "/plan": ("visualization_msgs/msg/MarkerArray", len(log["/scene"])),
        "/planning_grid": ("visualization_msgs/msg/MarkerArray", 1),
        "/metrics/value": ("std_msgs/msg/Float64", len(samples)),
        "/metrics/rms": ("std_msgs/msg/Float64", sum(s["rms"] is not None for s in samples)),
    }
    for camera in (t for t in log if t.startswith("/camera/")):
        expected[camera + "/compressed"] = ("sensor_msgs/msg/CompressedImage", len(log[camera]))
    if "/rover/wheels" in log:
        expected["/rover/wheels"] = ("diagnostic_msgs/msg/DiagnosticArray", len(log["/rover/wheels"]))
    if "/faults" in log:
        expected["/faults"] = ("diagnostic_msgs/msg/DiagnosticArray", len(log["/faults"]))
    for topic, (kind, count) in expected.items():
        assert types.get(topic) == kind, topic
        assert len(found[topic]) == count, topic
    # Nothing else but the metric topics, each a Float64.
    others = set(found) - set(expected)
    assert all(t.startswith("/metrics/") and types[t] == "std_msgs/msg/Float64" for t in others), others
    assert len(log["/rover/pose"]) > len(samples) if mode == "physics" else True


def test_the_physics_run_logs_wheels_and_cameras(runs):
    # The fixture's physics run must exercise what a grid run cannot.
    log = log_messages(runs["physics"])
    assert "/rover/wheels" in log
    if _can_render():
        assert {"/camera/chase", "/camera/overhead"} <= set(log)


# -- frames and stamps ---------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_frames_follow_rep_105(runs, mode):
    found = bag(runs[mode])
    ((time, _, _, static),) = found["/tf_static"]
    (identity,) = static.transforms
    assert (identity.header.frame_id, identity.child_frame_id) == ("map", "odom")
    t, r = identity.transform.translation, identity.transform.rotation
    assert (t.x, t.y, t.z, r.x, r.y, r.z, r.w) == (0, 0, 0, 0, 0, 0, 1)
    assert time == min(item[0] for items in found.values() for item in items)
    for _, _, _, message in found["/tf"]:
        assert [(x.header.frame_id, x.child_frame_id) for x in message.transforms] == [("odom", "base_link")]
    for topic in ("/rover/pose", "/rover/path", "/model/mean", "/model/variance", "/field/truth"):
        assert {m.header.frame_id for _, _, _, m in found[topic]} == {"map"}, topic
    for topic in ("/samples", "/plan", "/planning_grid"):
        assert {k.header.frame_id for _, _, _, m in found[topic] for k in m.markers} == {"map"}
    for _, _, _, path in found["/rover/path"]:
        assert {pose.header.frame_id for pose in path.poses} == {"map"}


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_stamps_and_receive_times_are_the_logs_times(runs, mode):
    log, found = log_messages(runs[mode]), bag(runs[mode])
    sources = {
        "/tf": "/tf",
        "/rover/pose": "/rover/pose",
        "/model/mean": "/model/mean",
        "/model/variance": "/model/variance",
        "/samples": "/scene",
        "/plan": "/scene",
        "/rover/path": "/metrics",
        "/metrics/value": "/metrics",
        "/field/truth": "/grid",
        "/planning_grid": None,  # the first /scene's time
        **{t + "/compressed": t for t in log if t.startswith("/camera/")},
    }
    for topic, source in sources.items():
        times = [item[0] for item in found[topic]]
        assert times == ([t for t, _ in log[source]] if source else [log["/scene"][0][0]]), topic
        assert times == sorted(times), topic
        assert [item[1] for item in found[topic]] == times, topic  # publish time too
        for time, _, _, message in found[topic]:
            headers = [message.header] if hasattr(message, "header") else []
            headers += [x.header for x in getattr(message, "transforms", [])]
            headers += [x.header for x in getattr(message, "markers", [])]
            assert headers or topic.startswith("/metrics/")
            assert all(stamp_ns(h) == time for h in headers), topic
    if mode == "physics":  # MuJoCo's clock: not whole seconds, as the grid's sample index is
        assert any(t % 1_000_000_000 for t, _ in log["/rover/pose"])
    else:
        assert [t for t, _ in log["/metrics"]] == [i * 1_000_000_000 for i in range(len(log["/metrics"]))]


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_poses_and_transforms_are_the_logs(runs, mode):
    log, found = log_messages(runs[mode]), bag(runs[mode])
    for (_, logged), (_, _, _, stamped) in zip(log["/rover/pose"], found["/rover/pose"], strict=True):
        p, q = logged["pose"]["position"], logged["pose"]["orientation"]
        got = stamped.pose
        assert (got.position.x, got.position.y, got.position.z) == (p["x"], p["y"], p["z"])
        assert (got.orientation.x, got.orientation.y, got.orientation.z, got.orientation.w) == (
            q["x"], q["y"], q["z"], q["w"],
        )  # fmt: skip
    for (_, logged), (_, _, _, message) in zip(log["/tf"], found["/tf"], strict=True):
        (want,), (got,) = logged["transforms"], message.transforms
        t, r = got.transform.translation, got.transform.rotation
        assert (t.x, t.y, t.z) == tuple(want["translation"][k] for k in "xyz")
        assert (r.x, r.y, r.z, r.w) == tuple(want["rotation"][k] for k in "xyzw")


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_rosbags_own_reader_reads_every_message_with_the_counts_and_poses(runs, mode):
    """The reader ROS users script with (rosbags' AnyReader, which reads the bag folder
    through metadata.yaml) deserialises every message; its counts per topic are the
    MCAP file's and its poses the log's to 1e-9."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    found = bag(runs[mode])
    counts: Counter = Counter()
    poses = []
    with AnyReader([runs[mode] / "ros2"], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] += 1
            if connection.topic == "/rover/pose":
                poses.append(message.pose.position)
    assert counts == Counter({topic: len(items) for topic, items in found.items()})
    logged = [m["pose"]["position"] for _, m in log_messages(runs[mode])["/rover/pose"]]
    assert len(poses) == len(logged)
    for got, want in zip(poses, logged, strict=True):
        assert max(abs(got.x - want["x"]), abs(got.y - want["y"]), abs(got.z - want["z"])) <= 1e-9


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_the_path_is_the_driven_track_so_far(runs, mode):
    log, found = log_messages(runs[mode]), bag(runs[mode])
    poses = {t: m["pose"]["position"] for t, m in log["/rover/pose"]}
    previous = 0
    for (time, _, _, path), (_, sample) in zip(found["/rover/path"], log["/metrics"], strict=True):
        stamps = [stamp_ns(p.header) for p in path.poses]
        assert stamps == sorted(stamps) and stamps[-1] <= time and len(stamps) >= previous
        previous = len(stamps)
        for pose, stamp in zip(path.poses, stamps, strict=True):
            assert pose.pose.position.x == poses[stamp]["x"] and pose.pose.position.y == poses[stamp]["y"]
        # It ends where the rover measured.
        end = path.poses[-1].pose.position
        assert math.hypot(end.x - sample["xy"][0], end.y - sample["xy"][1]) < 0.05


# -- the model's grids ---------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_mean_and_variance_images_are_the_logs_grids_north_up(runs, mode):
    log, found = log_messages(runs[mode]), bag(runs[mode])
    for topic in ("/model/mean", "/model/variance"):
        assert found[topic], topic
        for (_, grid), (_, _, _, image) in zip(log[topic], found[topic], strict=True):
            south_up = log_grid(grid)
            np.testing.assert_array_equal(image_array(image), south_up[::-1].astype(np.float32))


def test_the_truth_image_pins_the_documented_pixel_mapping(runs):
    log, found = log_messages(runs["grid"]), bag(runs["grid"])
    ((_, grid),) = log["/grid"]
    ((_, _, _, image),) = found["/field/truth"]
    truth = image_array(image)
    rows, cols = grid["shape"]
    assert truth.shape == (rows, cols)
    lattice = json.loads(_metadata(runs["grid"] / "ros2")["custom_data"]["rover_sim.lattice"])
    assert lattice["image_row_0"] == "north" and lattice["spacing_m"] == grid["spacing_m"]
    # docs/ros2.md: pixel (r, c) is at x = x0 + c * spacing, y = y0 + (rows - 1 - r) * spacing.
    x0, y0 = lattice["origin_xy_m"]
    x, y = grid["true_min_xy"]
    c = round((x - x0) / lattice["spacing_m"])
    r = rows - 1 - round((y - y0) / lattice["spacing_m"])
    assert truth[r, c] == np.float32(min(grid["truth"]))
    assert np.nanmin(truth) == truth[r, c]


# -- markers and metrics -------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_sample_and_plan_markers_are_one_per_sample_so_far(runs, mode):
    log, found = log_messages(runs[mode]), bag(runs[mode])
    samples = [m for _, m in log["/metrics"]]
    scenes = [m for _, m in log["/scene"]]
    for k, ((_, _, _, spheres), (_, _, _, cubes)) in enumerate(
        zip(found["/samples"], found["/plan"], strict=True)
    ):
        assert len(spheres.markers) == len(cubes.markers) == k + 1
        assert [m.id for m in spheres.markers] == list(range(k + 1))
        assert {(m.type, m.ns) for m in spheres.markers} == {(2, "samples")}  # SPHERE
        assert {(m.type, m.ns) for m in cubes.markers} == {(1, "waypoints")}  # CUBE
        for i, (sphere, cube) in enumerate(zip(spheres.markers, cubes.markers, strict=True)):
            assert (
                math.hypot(
                    sphere.pose.position.x - samples[i]["xy"][0], sphere.pose.position.y - samples[i]["xy"][1]
                )
                < 2e-3
            )
            assert (
                math.hypot(
                    cube.pose.position.x - samples[i]["planned_xy"][0],
                    cube.pose.position.y - samples[i]["planned_xy"][1],
                )
                < 2e-3
            )
        # The colours are the log's (the value's on the terrain's scale).
        logged = next(e for e in scenes[k]["entities"] if e["id"] == "samples")["spheres"]
        for marker, sphere in zip(spheres.markers, logged, strict=True):
            assert marker.color.r == pytest.approx(sphere["color"]["r"], abs=1e-6)
            assert marker.color.b == pytest.approx(sphere["color"]["b"], abs=1e-6)
            assert marker.scale.x == sphere["size"]["x"]


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_each_scalar_metric_is_a_float64_topic_without_its_nulls(runs, mode):
    log, found = log_messages(runs[mode]), bag(runs[mode])
    samples = [(t, m) for t, m in log["/metrics"]]
    assert [m.data for _, _, _, m in found["/metrics/value"]] == [s["value"] for _, s in samples]
    assert [m.data for _, _, _, m in found["/metrics/truth"]] == [s["truth"] for _, s in samples]
    fitted = [(t, s["rms"]) for t, s in samples if s["rms"] is not None]
    assert [(t, m.data) for t, _, _, m in found["/metrics/rms"]] == fitted
    if mode == "physics":
        assert [m.data for _, _, _, m in found["/metrics/leg/energy_j"]] == [
            s["leg"]["energy_j"] for _, s in samples
        ]
        assert [m.data for _, _, _, m in found["/metrics/battery_energy_j"]] == [
            s["battery_energy_j"] for _, s in samples
        ]
    else:  # a grid leg has no physics
        assert not any(topic.startswith("/metrics/leg/") for topic in found)


def test_wheels_are_one_status_per_wheel_with_numbers(runs):
    log, found = log_messages(runs["physics"]), bag(runs["physics"])
    for (_, logged), (_, _, _, message) in zip(log["/rover/wheels"], found["/rover/wheels"], strict=True):
        assert [s.name for s in message.status] == [f"wheel {name}" for name in logged["wheels"]]
        first = {pair.key: pair.value for pair in message.status[0].values}
        assert float(first["sinkage_m"]) == logged["sinkage_m"][0]
        assert float(first["slip"]) == logged["slip"][0] or logged["slip"][0] is None


def test_camera_images_round_trip(runs):
    if not _can_render():
        pytest.skip("this machine cannot render off-screen, so the physics run has no cameras")
    from PIL import Image

    log, found = log_messages(runs["physics"]), bag(runs["physics"])
    for camera in ("/camera/chase", "/camera/overhead"):
        pairs = list(zip(log[camera], found[camera + "/compressed"], strict=True))
        assert pairs
        for (_, logged), (_, _, _, image) in pairs:
            assert bytes(image.data) == base64.b64decode(logged["data"])
            assert image.format == logged["format"] == "jpeg"
            assert image.header.frame_id == logged["frame_id"]
        import io

        assert Image.open(io.BytesIO(bytes(pairs[0][1][3].data))).size[0] > 0


# -- metadata.yaml -------------------------------------------------------------------------


def _metadata(bag_dir: Path) -> dict:
    return yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_metadata_yaml_has_what_ros2_bag_info_reads_and_agrees_with_the_file(runs, mode):
    bag_dir = runs[mode] / "ros2"
    info = _metadata(bag_dir)
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["ros2.mcap"] and (bag_dir / "ros2.mcap").is_file()
    found = bag_messages(bag_dir)
    times = [item[0] for items in found.values() for item in items]
    total = sum(len(items) for items in found.values())
    assert info["message_count"] == total
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(times)
    assert info["duration"]["nanoseconds"] == max(times) - min(times)
    (file,) = info["files"]
    assert file["path"] == "ros2.mcap" and file["message_count"] == total
    topics = {}
    for entry in info["topics_with_message_count"]:
        meta = entry["topic_metadata"]
        assert meta["serialization_format"] == "cdr"
        assert meta["type_description_hash"].startswith("RIHS01_")
        (qos,) = meta["offered_qos_profiles"]
        assert qos["reliability"] == "reliable"
        topics[meta["name"]] = (meta["type"], entry["message_count"], qos["durability"])
    assert {name: count for name, (_, count, _) in topics.items()} == {t: len(v) for t, v in found.items()}
    assert {name: kind for name, (kind, _, _) in topics.items()} == {t: v[0][2] for t, v in found.items()}
    # As ros2 bag records /tf_static: transient local, so that a late listener still gets it.
    assert topics["/tf_static"][2] == "transient_local" and topics["/tf"][2] == "volatile"
    assert topics["/planning_grid"][2] == topics["/field/truth"][2] == "transient_local"
    # The summary section of the MCAP file counts the same.
    with open(bag_dir / "ros2.mcap", "rb") as stream:
        summary = make_reader(stream).get_summary()
    names = {c.id: c.topic for c in summary.channels.values()}
    counted = {names[i]: n for i, n in summary.statistics.channel_message_counts.items()}
    assert counted == {name: count for name, (_, count, _) in topics.items()}
    assert info["custom_data"]["rover_sim.log_complete"] == "true"


# -- the command, its bad inputs and a cut-off log -----------------------------------------


def _export(capsys, *args: str) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main(["export", "ros2", *args])
    out, err = capsys.readouterr()
    return code, out, err


def _refused(code: int, err: str, *words: str) -> None:
    assert code == 2
    assert err.startswith("rover-sim: error: ") and err.count("\n") == 1 and "Traceback" not in err
    for word in words:
        assert word in err


def test_export_writes_a_bag_equal_to_the_runs_own(runs, tmp_path, capsys):
    code, out, _ = _export(capsys, str(runs["grid"]), "--out", str(tmp_path / "bag"))
    assert code == 0 and f"wrote {tmp_path / 'bag'}" in out and "ros2 bag info" in out
    assert (tmp_path / "bag" / "bag.mcap").is_file()
    ours, theirs = bag_messages(tmp_path / "bag"), bag(runs["grid"])
    assert {t: len(v) for t, v in ours.items()} == {t: len(v) for t, v in theirs.items()}


def test_a_cut_off_log_exports_what_it_holds_with_a_note(runs, tmp_path, capsys):
    cut = tmp_path / "cut"
    cut.mkdir()
    data = (runs["physics"] / "run.mcap").read_bytes()
    (cut / "run.mcap").write_bytes(data[: int(len(data) * 0.6)])
    held = read_run(cut / "run.mcap")
    assert not held.complete and held.samples_read < 3  # (0 where images fill the first 60 %)
    code, _, err = _export(capsys, str(cut))
    assert code == 0 and "incomplete" in err and f"{held.samples_read} of 3 samples" in err
    found = bag_messages(cut / "ros2")
    assert len(found["/metrics/value"]) == held.samples_read
    assert len(found["/rover/pose"]) == held.message_counts["/rover/pose"] == len(held.pose)
    assert _metadata(cut / "ros2")["custom_data"]["rover_sim.log_complete"] == "false"


def test_bad_inputs_are_one_line_and_exit_2(runs, tmp_path, capsys):
    _refused(*_export(capsys, str(tmp_path / "nowhere"))[::2], "not a run folder")
    (tmp_path / "empty").mkdir()
    _refused(*_export(capsys, str(tmp_path / "empty"))[::2], "has no run.mcap")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "run.mcap").write_bytes(b"this is not an MCAP file at all" * 10)
    _refused(*_export(capsys, str(tmp_path / "junk"))[::2], "holds no message")
    assert not (tmp_path / "junk" / "ros2").exists()
    (tmp_path / "file").write_text("x")
    _refused(
        *_export(capsys, str(runs["grid"]), "--out", str(tmp_path / "file"), "--overwrite")[::2], "is a file"
    )
    _refused(*_export(capsys, str(runs["grid"]), "--out", str(tmp_path / "file" / "bag"))[::2], "is a file")
    other = tmp_path / "precious"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    _refused(*_export(capsys, str(runs["grid"]), "--out", str(other), "--overwrite")[::2], "not a ROS 2 bag")
    assert (other / "notes.txt").read_text() == "keep me"
    assert not list(tmp_path.glob(".*"))  # no staging folder left behind


def test_an_existing_bag_is_refused_and_overwrite_replaces_it_whole(runs, tmp_path, capsys, monkeypatch):
    out = tmp_path / "bag"
    assert _export(capsys, str(runs["grid"]), "--out", str(out))[0] == 0
    before = (out / "bag.mcap").read_bytes()
    _refused(*_export(capsys, str(runs["grid"]), "--out", str(out))[::2], "exists", "--overwrite")
    assert (out / "bag.mcap").read_bytes() == before
    # A failure while writing leaves the earlier bag as it was, and no staging folder.
    real = ros2._write_bag

    def failing(path, messages, store, custom):
        real(path, messages[: len(messages) // 2], store, custom)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ros2, "_write_bag", failing)
    with pytest.raises(OSError):
        ros2.export_ros2(runs["physics"], out, overwrite=True)
    assert (out / "bag.mcap").read_bytes() == before and sorted(p.name for p in out.iterdir()) == [
        "bag.mcap", "metadata.yaml",
    ]  # fmt: skip
    assert [p.name for p in tmp_path.iterdir()] == ["bag"]
    monkeypatch.setattr(ros2, "_write_bag", real)
    assert _export(capsys, str(runs["physics"]), "--out", str(out), "--overwrite")[0] == 0
    assert "/rover/wheels" in bag_messages(out)  # the physics run's bag now
    assert [p.name for p in tmp_path.iterdir()] == ["bag"]


def test_without_rosbags_export_and_run_say_how_to_install_it(runs, tmp_path, capsys, monkeypatch):
    real = ros2.importlib.util.find_spec
    monkeypatch.setattr(
        ros2.importlib.util, "find_spec", lambda name, *a: None if name == "rosbags" else real(name, *a)
    )
    _refused(*_export(capsys, str(runs["grid"]), "--out", str(tmp_path / "bag"))[::2], "rover-sim[ros2]")
    assert not (tmp_path / "bag").exists()
    capsys.readouterr()
    code = main(["run", *GRID_ARGS, "--ros2", "--out", str(tmp_path / "run")])
    _refused(code, capsys.readouterr().err, "rosbags", "rover-sim[ros2]")
    assert not (tmp_path / "run" / "run.mcap").exists()  # refused before the run, not after


def test_run_overwrite_replaces_an_earlier_bag(runs, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(runs["grid"], out)
    stale = out / "ros2" / "stale.txt"
    stale.write_text("from before")
    capsys.readouterr()
    assert main(["run", *GRID_ARGS, "--out", str(out)]) == 2  # an earlier run (its bag too) is refused
    assert main(["run", *GRID_ARGS, "--overwrite", "--out", str(out)]) == 0
    assert not (out / "ros2").exists()  # without --ros2 the earlier bag goes with the earlier run


def test_the_metric_topics_come_from_the_logs_schema():
    assert {"value", "truth", "rms", "mean_variance", "leg.energy_j", "cost.drive_j"} <= set(
        ros2.METRIC_FIELDS
    )
    assert not {"index", "cell", "time_s", "reached"} & set(ros2.METRIC_FIELDS)
    assert Counter(ros2.METRIC_FIELDS).most_common(1)[0][1] == 1


def test_faults_are_diagnostics_with_the_logs_reason_and_place(tmp_path):
    from rover_sim.episode import run_episode
    from rover_sim.records.recorder import McapRecorder
    from rover_sim.registry import make_model, make_strategy, make_terrain
    from rover_sim.sim.physics import PhysicsMover, PhysicsOptions

    # Legs given 4 s to drive 2 m at 0.2 m/s time out: every leg after the first is a fault.
    terrain = make_terrain("parabola")
    recorder = McapRecorder(tmp_path / "run.mcap", metadata={})
    mover = PhysicsMover(
        options=PhysicsOptions(leg_time_base_s=4.0, leg_time_per_m_s=0.0), observers=[recorder]
    )
    run_episode(
        terrain,
        make_model("gp", seed=0, iterations=5),
        make_strategy("snake", offered={"stride": terrain.science_blind_stride}),
        seed=0,
        samples=3,
        seed_samples=2,
        mover=mover,
        callbacks=[recorder],
    )
    ros2.export_ros2(tmp_path)
    log, found = log_messages(tmp_path), bag_messages(tmp_path / "ros2")
    assert log["/faults"]
    for (time, fault), (got_time, _, _, message) in zip(log["/faults"], found["/faults"], strict=True):
        (status,) = message.status
        values = {pair.key: pair.value for pair in status.values}
        assert got_time == time == stamp_ns(message.header)
        assert (status.level, status.name, status.message) == (2, "leg", fault["reason"])  # 2: ERROR
        assert int(values["index"]) == fault["index"]
        assert (float(values["x_m"]), float(values["y_m"])) == tuple(fault["position"])


CAMPAIGN = """
mode = "grid"
samples = 12
ros2 = true
terrains = ["parabola"]
models = ["gp"]
seeds = [0]

[[strategies]]
name = "snake"
"""


def test_a_campaign_key_gives_every_trial_its_bag_or_is_refused_up_front(tmp_path, monkeypatch):
    from rover_sim.errors import UserError
    from rover_sim.runs.campaign import load_campaign

    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    (trial,) = load_campaign(path)
    assert trial.config.ros2 is True
    real = ros2.importlib.util.find_spec
    monkeypatch.setattr(
        ros2.importlib.util, "find_spec", lambda name, *a: None if name == "rosbags" else real(name, *a)
    )
    with pytest.raises(UserError, match=r"c\.toml: trial .*rover-sim\[ros2\]"):
        load_campaign(path)  # the preflight, not each trial hours later


def test_a_topic_the_export_does_not_know_is_left_out_and_named(runs, tmp_path, capsys):
    from mcap.writer import Writer

    run = tmp_path / "newer"
    run.mkdir()
    with open(runs["grid"] / "run.mcap", "rb") as source, open(run / "run.mcap", "wb") as stream:
        writer = Writer(stream)
        writer.start("", "test")
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channels = {}
        for _, channel, message in make_reader(source).iter_messages(log_time_order=False):
            if channel.topic not in channels:
                channels[channel.topic] = writer.register_channel(channel.topic, "json", schema)
            writer.add_message(channels[channel.topic], message.log_time, message.data, message.publish_time)
        extra = writer.register_channel("/rover/battery", "json", schema)
        writer.add_message(extra, 0, b'{"soc": 1.0}', 0)
        writer.add_metadata("summary", {"status": "complete"})
        writer.finish()
    code, out, err = _export(capsys, str(run))
    assert code == 0 and "left out the log's /rover/battery" in err
    assert "/rover/battery" not in bag_messages(run / "ros2") and "/rover/pose" in bag_messages(run / "ros2")


def _documented_topics() -> dict[str, str]:
    """docs/ros2.md's topic table: each topic (``<...>`` as a pattern) -> its type."""
    page = (Path(__file__).resolve().parents[1] / "docs" / "ros2.md").read_text()
    section = page.split("\n## Topics\n", 1)[1].split("\n### ", 1)[0]
    documented = {}
    for line in (line for line in section.splitlines() if line.startswith("| `/")):
        topics, kinds = line.strip("|").split("|")[:2]
        (kind,) = re.findall(r"`(\w+/msg/\w+)`", kinds)
        documented.update({topic: kind for topic in re.findall(r"`(/[^`]+)`", topics)})
    return documented


def test_the_docs_topic_table_is_the_bags(runs):
    documented = _documented_topics()
    patterns = {re.escape(t).replace(re.escape("<field>"), r"[\w/]+"): k for t, k in documented.items()}
    seen = set()
    for mode in ("grid", "physics"):
        for topic, items in bag(runs[mode]).items():
            matches = [p for p in patterns if re.fullmatch(p, topic)]
            assert len(matches) == 1, f"{topic} is not in docs/ros2.md's table (or twice)"
            assert items[0][2] == patterns[matches[0]], topic
            seen.add(matches[0])
    unseen = set(patterns) - seen - {re.escape("/faults")}  # test_faults_... covers the faults
    if not _can_render():
        unseen -= {p for p in patterns if "camera" in p}
    assert not unseen, f"documented but in neither bag: {sorted(unseen)}"


def test_a_ros2_folder_that_is_no_bag_is_never_deleted(tmp_path, capsys):
    out = tmp_path / "run"
    workspace = out / "ros2" / "src"  # a ROS 2 workspace, say, where a run goes
    workspace.mkdir(parents=True)
    (workspace / "package.xml").write_text("<package/>")
    capsys.readouterr()
    code = main(["run", *GRID_ARGS, "--ros2", "--overwrite", "--out", str(out)])
    _refused(code, capsys.readouterr().err, "not a ROS 2 bag")
    assert not (out / "run.mcap").exists()  # refused before the run
    assert main(["run", *GRID_ARGS, "--overwrite", "--out", str(out)]) == 0  # no bag asked: left alone
    assert (workspace / "package.xml").read_text() == "<package/>"


def test_the_planning_grid_is_the_logs_wireframe_once(runs):
    log, found = log_messages(runs["grid"]), bag(runs["grid"])
    ((_, _, _, drawn),) = found["/planning_grid"]
    logged = next(e for e in log["/scene"][0][1]["entities"] if e["id"] == "planning_grid")["lines"]
    assert len(drawn.markers) == len(logged) > 0
    assert [m.id for m in drawn.markers] == list(range(len(logged)))
    for marker, line in zip(drawn.markers, logged, strict=True):
        assert marker.type == 4 and marker.ns == "planning_grid"  # LINE_STRIP
        assert [(p.x, p.y, p.z) for p in marker.points] == [(p["x"], p["y"], p["z"]) for p in line["points"]]
        assert marker.scale.x == pytest.approx(0.02 * log["/grid"][0][1]["spacing_m"])


#: The RIHS01 type hashes ROS 2 Jazzy itself gives these types (as ``ros2 topic info -v``
#: reports them), written down here from outside rosbags: a bag whose hashes differ would
#: not match a Jazzy publisher's or subscriber's type.
JAZZY_TYPE_HASHES = {
    "tf2_msgs/msg/TFMessage": "e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    "geometry_msgs/msg/PoseStamped": "10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "nav_msgs/msg/Path": "1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b",
    "sensor_msgs/msg/Image": "d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
    "sensor_msgs/msg/CompressedImage": "15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
    "visualization_msgs/msg/MarkerArray": "86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf",
    "std_msgs/msg/Float64": "705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a",
    "diagnostic_msgs/msg/DiagnosticArray": "5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
}


def test_type_hashes_are_jazzys(runs):
    found = {}
    for entry in _metadata(runs["physics"] / "ros2")["topics_with_message_count"]:
        meta = entry["topic_metadata"]
        found[meta["type"]] = meta["type_description_hash"]
    assert set(found) <= set(JAZZY_TYPE_HASHES)
    for kind, digest in found.items():
        assert digest == "RIHS01_" + JAZZY_TYPE_HASHES[kind], kind
