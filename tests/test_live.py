"""The live stream and the replay, checked on the wire by an independent client
(`tests/foxglove_ws_client.py`, written from the Foxglove WebSocket protocol's published
spec) against the run's own ``run.mcap``."""

from __future__ import annotations

import asyncio
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rover_sim.errors import UserError
from rover_sim.records.film import RunFilm
from rover_sim.records.layout import foxglove_layout
from rover_sim.records.live import LiveAddress, LiveServer, replay
from rover_sim.records.report import read_log
from rover_sim.records.schemas import (
    CAMERA_TOPIC_PREFIX,
    METRICS_TOPIC,
    POSE_TOPIC,
    ROVER_FRAME,
    SOIL_TOPIC_SCHEMAS,
    TOPIC_SCHEMAS,
    WORLD_FRAME,
)
from tests import foxglove_ws_client as client
from tests.test_layout import _named
from tests.test_same_results import _without_timings

#: A physics run long enough (a few seconds) for clients to join while it goes.
PHYSICS_RUN = ["run", "--terrain", "parabola", "--mode", "physics", "--samples", "15", "--seed", "2",
               "--no-render", "--quiet"]  # fmt: skip
TOPICS = [POSE_TOPIC, METRICS_TOPIC]
_URL = re.compile(r"live on (ws://\S+)")


def _start(args: list[str]) -> tuple[subprocess.Popen, str]:
    """Start ``rover-sim ARGS`` and return it with the URL it serves on (read from stderr)."""
    child = subprocess.Popen(
        [sys.executable, "-m", "rover_sim", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    assert child.stderr is not None
    for line in child.stderr:
        if found := _URL.search(line):
            return child, found.group(1)
    child.wait()
    raise AssertionError(f"no live URL announced; exit {child.returncode}")


def _finish(child: subprocess.Popen) -> None:
    out, err = child.communicate(timeout=300)
    assert child.returncode == 0, (out, err)


def _file_messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    log = read_log(path)
    assert log.error is None
    found: dict[str, list[tuple[int, bytes]]] = {}
    for message in log.messages:
        found.setdefault(message.topic, []).append((message.log_time_ns, message.data))
    return found


def _metrics(folder: Path) -> dict:
    return _without_timings(json.loads((folder / "metrics.json").read_text()))


@pytest.fixture(scope="module")
def quiet_run(tmp_path_factory) -> Path:
    """The physics run with no live stream, for the runs with clients to equal."""
    from rover_sim.cli import main

    out = tmp_path_factory.mktemp("live") / "quiet"
    assert main([*PHYSICS_RUN, "--out", str(out)]) == 0
    return out


def test_a_client_receives_the_files_messages_while_the_run_goes(tmp_path, quiet_run):
    out = tmp_path / "watched"
    child, url = _start([*PHYSICS_RUN, "--out", str(out), "--live", "0"])
    assert url.startswith("ws://127.0.0.1:")  # nothing listens beyond the machine by default
    received = asyncio.run(client.read_until_closed(url, TOPICS))
    _finish(child)
    in_file = _file_messages(out / "run.mcap")
    # The channels are the log's (this unrendered run on rigid ground has no camera and no
    # wheel-soil topics), with their schemas.
    assert set(received.channels) == set(TOPIC_SCHEMAS) and set(in_file) <= set(received.channels)
    assert {t: c["schemaName"] for t, c in received.channels.items()} == TOPIC_SCHEMAS
    assert {c["encoding"] for c in received.channels.values()} == {"json"}
    for topic in TOPICS:
        got, logged = received.messages[topic], in_file[topic]
        # What the client got is the file's messages from its subscription on, byte for byte
        # and at the same log times, through to the run's last message.
        assert len(got) >= 5, (topic, len(got))
        assert got == logged[len(logged) - len(got) :], topic
        assert json.loads(got[-1][1]) == json.loads(logged[-1][1])
    # The server's clock is the simulated clock of the log, never going back.
    assert received.times_ns == sorted(received.times_ns) and received.times_ns[-1] == max(
        t for messages in in_file.values() for t, _ in messages
    )
    assert _metrics(out) == _metrics(quiet_run)


async def _faulty_clients(url: str) -> None:
    await asyncio.gather(
        client.subscribe_and_stall(url, [*TOPIC_SCHEMAS], hold_s=3.0),
        client.read_then_leave(url, TOPICS, count=3),
    )


def test_a_stalled_client_and_a_vanished_one_leave_the_run_unchanged(tmp_path, quiet_run):
    out = tmp_path / "faulty"
    child, url = _start([*PHYSICS_RUN, "--out", str(out), "--live", "127.0.0.1:0"])
    asyncio.run(_faulty_clients(url))
    _finish(child)
    assert _metrics(out) == _metrics(quiet_run)


def test_the_shipped_layout_reads_only_topics_the_stream_serves():
    """The stream advertises the log's channels (above), and the layout's topics are all
    log topics (tests/test_layout.py checks them against a rendered run's file), so the
    layout made for the file opens the live connection too."""
    drawn, plotted, frames = _named(foxglove_layout())
    served = {
        *TOPIC_SCHEMAS,
        *SOIL_TOPIC_SCHEMAS,
        *(f"{CAMERA_TOPIC_PREFIX}{camera}" for camera in RunFilm.CAMERAS),
    }
    assert drawn and plotted and (drawn | set(plotted)) <= served, (drawn | set(plotted)) - served
    assert frames <= {WORLD_FRAME, ROVER_FRAME}


def test_a_replay_streams_the_files_messages(tmp_path):
    from rover_sim.cli import main

    run = tmp_path / "grid"
    assert main(["run", "--terrain", "parabola", "--mode", "grid", "--samples", "14", "--quiet", "--no-render",
                 "--out", str(run)]) == 0  # fmt: skip
    child, url = _start(["replay", str(run), "--live", "0", "--speed", "0", "--wait", "60"])
    received = asyncio.run(client.read_until_closed(url, [*TOPIC_SCHEMAS]))
    _finish(child)
    in_file = _file_messages(run / "run.mcap")
    for topic in TOPIC_SCHEMAS:
        assert received.messages.get(topic, []) == in_file.get(topic, []), topic


def test_a_replay_copes_with_a_log_cut_short(tmp_path, capsys):
    from rover_sim.cli import main

    run = tmp_path / "grid"
    assert main(["run", "--terrain", "parabola", "--mode", "grid", "--samples", "14", "--quiet", "--no-render",
                 "--out", str(run)]) == 0  # fmt: skip
    whole = (run / "run.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: int(len(whole) * 0.6)])
    log = read_log(cut)
    assert log.error is not None and 0 < len(log.messages) < len(read_log(run / "run.mcap").messages)
    summary = replay(cut, LiveAddress.parse("0"), speed=0)
    assert summary["messages"] == len(log.messages) and summary["cut_short"] == log.error
    assert "cut short" in capsys.readouterr().err


def test_replay_paces_by_the_simulated_clock(tmp_path):
    from rover_sim.cli import main

    run = tmp_path / "grid"  # grid mode: one simulated second per sample
    assert main(["run", "--terrain", "parabola", "--mode", "grid", "--samples", "12", "--quiet", "--no-render",
                 "--out", str(run)]) == 0  # fmt: skip
    now = [0.0]
    waits: list[float] = []

    def sleep(seconds: float) -> None:
        waits.append(seconds)
        now[0] += seconds

    summary = replay(run, LiveAddress.parse("0"), speed=4.0, clock=lambda: now[0], sleep=sleep)
    # The log spans samples 0..11 at 1 s each: at 4x that is 11 / 4 s of waiting.
    assert summary["span_s"] == pytest.approx(11.0)
    assert sum(waits) == pytest.approx(11.0 / 4.0)


@pytest.mark.parametrize(
    ("text", "expected"),
    [("8765", LiveAddress("127.0.0.1", 8765)), ("0.0.0.0:9000", LiveAddress("0.0.0.0", 9000)),
     ("[::1]:0", LiveAddress("::1", 0)), ("localhost:1", LiveAddress("localhost", 1))],
)  # fmt: skip
def test_addresses_parse(text, expected):
    assert LiveAddress.parse(text) == expected


@pytest.mark.parametrize("text", ["", "port", "65536", "-1", "host:", "a b:80", "1.2.3.4:80:90x"])
def test_bad_addresses_are_one_clear_error(text):
    with pytest.raises(UserError, match=r"--live takes \[HOST:\]PORT"):
        LiveAddress.parse(text)


def test_a_port_in_use_is_a_clear_error_and_writes_nothing(tmp_path, capsys):
    from rover_sim.cli import main

    with LiveServer(LiveAddress.parse("0")) as taken:
        status = main(["run", "--terrain", "parabola", "--mode", "grid", "--samples", "12", "--quiet",
                       "--out", str(tmp_path / "r"), "--live", str(taken.address.port)])  # fmt: skip
    assert status == 2 and not (tmp_path / "r").exists()
    assert f"cannot serve a live stream on 127.0.0.1:{taken.address.port}" in capsys.readouterr().err


def test_campaigns_and_comparisons_refuse_live(tmp_path, capsys):
    from rover_sim.cli import main
    from rover_sim.runs.campaign import load_campaign

    path = tmp_path / "c.toml"
    path.write_text(
        "models = ['gp']\nseeds = [0]\nterrains = ['parabola']\nlive = '8765'\n[[strategies]]\nname = 'snake'\n"
    )
    with pytest.raises(UserError, match="live"):
        load_campaign(path)
    with pytest.raises(SystemExit):
        main(["compare", "--strategies", "snake", "--terrain", "parabola", "--out", str(tmp_path / "c"),
              "--live", "0"])  # fmt: skip
    assert "--live" in capsys.readouterr().err


def test_replay_of_no_log_is_a_clear_error(tmp_path, capsys):
    from rover_sim.cli import main

    assert main(["replay", str(tmp_path), "--live", "0", "--no-wait"]) == 2
    assert "no run log here" in capsys.readouterr().err
    (tmp_path / "run.mcap").write_bytes(b"not an mcap file")
    assert main(["replay", str(tmp_path), "--live", "0", "--no-wait"]) == 2
    assert "holds no messages" in capsys.readouterr().err
    assert main(["replay", str(tmp_path), "--live", "0", "--speed", "-1"]) == 2
    assert "--speed takes" in capsys.readouterr().err


async def _two_episodes(url: str) -> client.Received:
    return await client.read_until_closed(url, [METRICS_TOPIC], timeout_s=120)


def test_an_environment_serves_its_episodes_on_one_port(tmp_path):
    """One server for the environment's life; each episode's log goes out on it."""
    from rover_sim.envs.task import ExploreTask

    with pytest.raises(UserError, match="needs the log"):
        ExploreTask(terrain="parabola", mode="grid", samples=12, live="0")
    task = ExploreTask(terrain="parabola", mode="grid", samples=12, live="0", out=tmp_path / "rl")
    got: list[client.Received] = []
    reader = threading.Thread(target=lambda: got.append(asyncio.run(_two_episodes(task._live.url))))
    reader.start()
    waited = 0.0
    while not task._live.has_subscribers() and waited < 60:  # the topics are advertised from the start
        time.sleep(0.05)
        waited += 0.05
    assert task._live.has_subscribers()
    try:
        for seed in (0, 1):
            task.reset(seed)
            done = False
            while not done:
                _, _, done, _ = task.step(int(np.flatnonzero(task.action_mask())[0]))
    finally:
        task.close()  # stops the server: the client's read ends
    reader.join(timeout=60)
    logged = [m for folder in sorted((tmp_path / "rl").glob("episode-*"))
              for m in _file_messages(folder / "run.mcap")[METRICS_TOPIC]]  # fmt: skip
    assert len(logged) == 2 * 12 and got and got[0].messages[METRICS_TOPIC] == logged
