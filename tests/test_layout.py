"""The Foxglove layout (`rover-sim foxglove-layout`): the file the command writes, and that
every topic, frame and field the layout names is in a real run's log.

The log comes from one short rendered physics run (five samples on a 10 m ramp, about
10 s, legs both up and down it), so the camera topics exist; without off-screen OpenGL those tests skip, saying why.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from rover_sim.cli import main
from rover_sim.records.film import RunFilm
from rover_sim.records.layout import MEAN_FIELD, PLOTS, foxglove_layout
from rover_sim.records.schemas import MEAN_TOPIC, METRICS_TOPIC, TF_TOPIC

EXPECTED_PANELS = {
    "3D!scene",
    "3D!mean",
    *(f"Image!{camera}" for camera in RunFilm.CAMERAS),
    *(f"Plot!{name}" for name in ("rms", "variance", "slip", "energy")),
}
#: The layout's top-level keys, as Foxglove exports a layout.
LAYOUT_KEYS = {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}


def _write(tmp_path: Path, *extra: str) -> tuple[int, Path]:
    path = tmp_path / "layout.json"
    return main(["foxglove-layout", "--out", str(path), *extra]), path


def _one_line_error(capsys: pytest.CaptureFixture[str], *fragments: str) -> None:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def _leaves(node: Any) -> list[str]:
    """Panel ids of a mosaic tree, left to right."""
    if isinstance(node, str):
        return [node]
    assert set(node) == {"first", "second", "direction", "splitPercentage"}, node
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100, node
    return _leaves(node["first"]) + _leaves(node["second"])


def _named(layout: dict[str, Any]) -> tuple[set[str], dict[str, list[str]], set[str]]:
    """What the layout names, read from its JSON alone: (topics of 3D and Image panels,
    plot topic -> field paths, frames the 3D panels follow)."""
    drawn: set[str] = set()
    fields: dict[str, list[str]] = defaultdict(list)
    frames: set[str] = set()
    for panel_id, config in layout["configById"].items():
        kind = panel_id.split("!", 1)[0]
        if kind == "3D":
            drawn |= {topic for topic, settings in config["topics"].items() if settings["visible"]}
            frames.add(config["followTf"])
        elif kind == "Image":
            drawn.add(config["imageMode"]["imageTopic"])
        elif kind == "Plot":
            for series in config["paths"]:
                topic, field = series["value"].split(".", 1)
                fields[topic].append(field)
    return drawn, dict(fields), frames


def _at(message: Any, field: str) -> Any:
    """The value at a dotted path; KeyError if a key is missing (None passes through)."""
    for key in field.split("."):
        if message is None:
            return None
        message = message[key]
    return message


# -- the command ---------------------------------------------------------------------------


def test_the_command_writes_a_foxglove_layout_with_the_panels(tmp_path, capsys):
    status, path = _write(tmp_path)
    assert status == 0
    assert str(path) in capsys.readouterr().out
    layout = json.loads(path.read_text())
    assert layout == foxglove_layout()
    assert set(layout) == LAYOUT_KEYS
    assert set(layout["configById"]) == EXPECTED_PANELS
    leaves = _leaves(layout["layout"])
    assert sorted(leaves) == sorted(EXPECTED_PANELS), "every panel is placed exactly once"
    assert layout["configById"]["3D!scene"]["followTf"] == "rover"
    for camera in RunFilm.CAMERAS:
        assert layout["configById"][f"Image!{camera}"]["imageMode"]["imageTopic"] == f"/camera/{camera}"
    plot = layout["configById"]["Plot!rms"]
    assert plot["xAxisVal"] == "timestamp"
    assert [series["value"] for series in plot["paths"]] == ["/metrics.rms"]
    assert [p.name for p in tmp_path.iterdir()] == ["layout.json"], "no temporary file left"


def test_an_existing_file_is_replaced_only_with_overwrite(tmp_path, capsys):
    (tmp_path / "layout.json").write_text("mine")
    status, path = _write(tmp_path)
    assert status == 2
    _one_line_error(capsys, "exists", "--overwrite")
    assert path.read_text() == "mine"
    status, path = _write(tmp_path, "--overwrite")
    assert status == 0 and json.loads(path.read_text()) == foxglove_layout()


@pytest.mark.parametrize(
    ("out", "fragments"),
    [
        ("a_file/layout.json", ["a_file", "is a file, not a folder"]),
        (".", ["is a folder", "--out"]),
        ("x" * 300 + ".json", ["cannot write", "too long"]),
    ],
)
def test_a_bad_path_is_one_line_and_exit_status_2(tmp_path, capsys, monkeypatch, out, fragments):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("")
    assert main(["foxglove-layout", "--out", out]) == 2
    _one_line_error(capsys, *fragments)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"], "nothing written"


def test_camera_names_are_checked():
    with pytest.raises(ValueError, match="letters, digits"):
        foxglove_layout(cameras=["chase", "no/slash"])
    with pytest.raises(ValueError, match="differ"):
        foxglove_layout(cameras=["chase", "chase"])
    assert set(foxglove_layout(cameras=["front"])["configById"]) >= {"Image!front", "3D!scene"}


# -- against a run's log -------------------------------------------------------------------


@pytest.fixture(scope="module")
def run_log(tmp_path_factory) -> dict[str, Any]:
    """Topic -> (schema name, decoded messages) of a short rendered physics run; camera
    messages are counted, not decoded (they are big and their fields are not plotted)."""
    from rover_sim.records.render import gl_backend_available
    from rover_sim.runs.options import RunConfig
    from rover_sim.runs.run import execute

    available, reason = gl_backend_available()
    if not available:
        assert not os.environ.get("CI"), (
            f"CI installs Mesa (.ci/run); the layout must be tested there: {reason}"
        )
        pytest.skip(f"no off-screen OpenGL, so no camera images in the log: {reason}")
    out = tmp_path_factory.mktemp("layout") / "run"
    # A ramp, so that legs climb (driving slip) and descend (skid): the slip plot draws both.
    config = RunConfig(
        terrain="ramp",
        terrain_options={"length_m": 10.0},
        samples=5,
        seed_samples=2,
        frame_rate_hz=2.0,
        seed=2,
        model_options={"iterations": 20},
    )
    execute(config, out)
    topics: dict[str, Any] = {}
    with open(out / "run.mcap", "rb") as stream:
        reader = make_reader(stream)
        for channel in reader.get_summary().channels.values():
            schema = reader.get_summary().schemas[channel.schema_id]
            topics[channel.topic] = (schema.name, [])
        for _, channel, message in reader.iter_messages():
            decoded = None if channel.topic.startswith("/camera/") else json.loads(message.data)
            topics[channel.topic][1].append(decoded)
    topics["metrics.json"] = ("", [json.loads((out / "metrics.json").read_text())])
    return topics


def test_the_logged_battery_energy_is_the_runs(run_log):
    """The energy plot's series, the battery energy spent so far, ends at metrics.json's."""
    spent = [message["battery_energy_j"] for message in run_log[METRICS_TOPIC][1]]
    assert all(b >= a for a, b in zip(spent, spent[1:], strict=False)) and spent[0] > 0
    assert spent[-1] == pytest.approx(run_log["metrics.json"][1][0]["battery_energy_j"], rel=1e-12)


def test_every_topic_the_layout_draws_has_messages_in_the_log(run_log):
    drawn, plotted, _ = _named(foxglove_layout())
    assert {f"/camera/{camera}" for camera in RunFilm.CAMERAS} <= drawn
    for topic in sorted(drawn | set(plotted)):
        assert topic in run_log, f"{topic} is not a channel of the log"
        schema, messages = run_log[topic]
        assert messages, f"{topic} has no messages"
        if topic in drawn:
            assert schema.startswith("foxglove."), f"{topic} ({schema}) is not a schema Foxglove draws"


def test_every_plotted_field_is_in_the_first_message_and_numeric(run_log):
    _, plotted, _ = _named(foxglove_layout())
    assert sum(len(fields) for fields in plotted.values()) == sum(len(p.series) for p in PLOTS)
    for topic, fields in plotted.items():
        messages = run_log[topic][1]
        for field in fields:
            _at(messages[0], field)  # raises KeyError if the path is not in the message
            values = [_at(message, field) for message in messages]
            numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
            assert all(v is None for v in values if v not in numbers), f"{topic}.{field}: {values}"
            assert numbers, f"{topic}.{field} is never a number in the run: {values}"


def test_the_followed_frames_are_in_the_transforms_and_the_grid_has_the_coloured_field(run_log):
    _, _, frames = _named(foxglove_layout())
    transforms = [t for message in run_log[TF_TOPIC][1] for t in message["transforms"]]
    known = {t["parent_frame_id"] for t in transforms} | {t["child_frame_id"] for t in transforms}
    assert frames <= known, f"{frames - known} not in {TF_TOPIC}"
    colour_field = foxglove_layout()["configById"]["3D!mean"]["topics"][MEAN_TOPIC]["colorField"]
    assert colour_field == MEAN_FIELD
    for grid in run_log[MEAN_TOPIC][1]:
        assert [field["name"] for field in grid["fields"]] == [MEAN_FIELD]


def test_a_layout_made_for_a_run_fits_its_grid(tmp_path, capsys):
    """--run: the top-down view looks at the run's planning grid and zooms to its size."""
    import numpy as np

    run = tmp_path / "run"
    run.mkdir()
    xs, ys = np.meshgrid(np.linspace(500.0, 3500.0, 13), np.linspace(-1000.0, 2000.0, 13))
    np.savez(run / "prediction.npz", grid_xy_m=np.column_stack([xs.ravel(), ys.ravel()]))
    status, path = _write(tmp_path, "--run", str(run))
    assert status == 0
    camera = json.loads(path.read_text())["configById"]["3D!mean"]["cameraState"]
    assert camera["target"] == [2000.0, 500.0, 0]
    default = foxglove_layout()["configById"]["3D!mean"]["cameraState"]
    assert camera["distance"] == pytest.approx(default["distance"] * 3000.0 / 40.0)
    assert camera["near"] < camera["distance"] < camera["far"]
    assert main(["foxglove-layout", "--out", str(tmp_path / "x.json"), "--run", str(tmp_path / "none")]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
