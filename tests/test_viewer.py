"""The live viewer (``rover-sim run --view``): it follows the rover and draws the run into
MuJoCo's viewer without changing the run, says in one line what is missing where it cannot
open a window, and survives its window being closed.

The window tests run the command under a virtual X server that they start themselves
(Xvfb; Debian: apt install xvfb) and take a screenshot of it; they skip, saying so, where
Xvfb is not installed. The logic tests hand the viewer a stand-in window and need no display.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from rover_sim.episode import run_episode
from rover_sim.errors import UserError
from rover_sim.records.viewer import LiveViewer
from rover_sim.registry import make_strategy
from rover_sim.sim.physics import PhysicsMover
from terrains.colours import science_colours
from tests.conftest import NearestNeighbourModel

ROOT = Path(__file__).resolve().parents[1]
#: A short physics run: four samples on a 20 m parabola, about 1 m between them.
RUN = ["run", "--terrain", "parabola", "--world-scale", "0.5", "--samples", "4", "--seed-samples", "2",
       "--no-render", "--quiet"]  # fmt: skip


# -- the viewer's logic, with a stand-in window ------------------------------------------------


class _Window:
    """What `mujoco.viewer.launch_passive` returns, as far as `LiveViewer` uses it."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, *, open_for: int | None) -> None:
        self.model, self.data = model, data
        self.cam = mujoco.MjvCamera()
        self.user_scn = mujoco.MjvScene(model, 10000)
        self.viewport = mujoco.MjrRect(0, 0, 640, 400)
        self.open_for = open_for  # syncs until the "user" closes it
        self.syncs, self.geoms, self.texts, self.closed = 0, [], None, False

    def lock(self) -> contextlib.AbstractContextManager:
        return contextlib.nullcontext()

    def is_running(self) -> bool:
        return not self.closed and (self.open_for is None or self.syncs < self.open_for)

    def sync(self) -> None:
        self.syncs += 1
        self.geoms.append(self.user_scn.ngeom)

    def set_texts(self, texts) -> None:  # type: ignore[no-untyped-def]
        self.texts = texts

    def close(self) -> None:
        self.closed = True


def _watched(terrain, *, open_for: int | None = None, **options):  # type: ignore[no-untyped-def]
    windows: list[_Window] = []

    def launch(model, data, **_):  # type: ignore[no-untyped-def]
        windows.append(_Window(model, data, open_for=open_for))
        return windows[-1]

    viewer = LiveViewer(launch=launch, **options)
    mover = PhysicsMover(observers=[viewer])
    result = run_episode(
        terrain, NearestNeighbourModel(), make_strategy("active"), seed=3, samples=4, seed_samples=2,
        mover=mover, callbacks=[viewer],
    )  # fmt: skip
    return viewer, windows, mover.scene, result


@pytest.fixture(scope="module")
def small_world():
    from terrains.analytic import parabola

    return parabola(world_scale=0.25)


def test_the_viewer_follows_the_rover_draws_the_run_and_closes_at_the_end(small_world):
    viewer, windows, scene, result = _watched(small_world)
    (window,) = windows
    chassis = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, "chassis")
    assert window.cam.type == mujoco.mjtCamera.mjCAMERA_TRACKING and window.cam.trackbodyid == chassis
    # It shows a copy of the simulation's state, never the state itself.
    assert window.model is scene.model and window.data is not scene.data
    np.testing.assert_array_equal(window.data.qpos, scene.data.qpos)  # the last redraw, at the end
    # The path, the waypoints and the samples are drawn; more of them as the run goes on.
    assert window.geoms[0] > 0 and window.geoms[-1] > window.geoms[0] + 3 * len(result.samples)
    assert "sample 4 of 4" in window.texts[3]
    assert window.closed and viewer.redraws == window.syncs and not viewer.closed_by_user


def test_watching_does_not_change_the_run(small_world):
    _, _, _, watched = _watched(small_world)
    alone = run_episode(
        small_world, NearestNeighbourModel(), make_strategy("active"), seed=3, samples=4, seed_samples=2,
        mover=PhysicsMover(),
    )  # fmt: skip
    np.testing.assert_array_equal([s.xy_m for s in watched.samples], [s.xy_m for s in alone.samples])


def test_redraws_are_paced_by_the_wall_clock_and_come_after_every_sample(small_world):
    # At one redraw in 1000 s only the fixed ones are left: the start, each sample, the end.
    viewer, (window,), _, result = _watched(small_world, rate_hz=1e-3)
    assert viewer.redraws == window.syncs == 2 + len(result.samples)


def test_a_window_closed_by_its_user_leaves_the_run_going(small_world, capsys):
    viewer, (window,), _, result = _watched(small_world, open_for=2)
    assert len(result.samples) == 4 and viewer.closed_by_user and window.syncs == 2
    said = capsys.readouterr().err.strip().splitlines()
    assert said == ["rover-sim: the viewer window was closed; the run goes on without it"]


def test_the_viewer_rejects_a_bad_rate():
    with pytest.raises(UserError, match="viewer rate must be a positive number"):
        LiveViewer(rate_hz=0)


def test_in_grid_mode_the_viewer_opens_nothing(small_parabola):
    viewer = LiveViewer(launch=lambda *args, **kwargs: pytest.fail("a window opened in grid mode"))
    run_episode(
        small_parabola, NearestNeighbourModel(), make_strategy("active"), seed=0, samples=4, seed_samples=2,
        callbacks=[viewer],
    )  # fmt: skip
    assert viewer.redraws == 0


# -- where there is no display ----------------------------------------------------------------


def _environment(**changes: str | None) -> dict[str, str]:
    environment = dict(os.environ)
    environment["PYTHONPATH"] = os.pathsep.join([str(ROOT), environment.get("PYTHONPATH", "")])
    for name, value in changes.items():
        if value is None:
            environment.pop(name, None)
        else:
            environment[name] = value
    return environment


def _rover_sim(args: list[str], environment: dict[str, str], **options) -> subprocess.Popen:  # type: ignore[no-untyped-def]
    return subprocess.Popen(
        [sys.executable, "-m", "rover_sim", *args], env=environment, cwd=ROOT,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **options,
    )  # fmt: skip


def _unused_display() -> str:
    """A display that no X server answers on."""
    x11 = _x11()
    for number in range(250, 400):
        connection = x11.XOpenDisplay(f":{number}".encode()) if x11 is not None else None
        if not connection:
            return f":{number}"
        x11.XCloseDisplay(connection)
    pytest.skip("every display from :250 to :399 is in use")


@pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="a display is an X or Wayland server on Linux"
)
@pytest.mark.parametrize(
    ("display", "said"),
    [
        (None, "there is no display (DISPLAY is not set)"),
        ("unused", "could not open a window on display"),
    ],
)
def test_without_a_display_the_run_says_what_is_missing_in_one_line_and_writes_nothing(
    tmp_path, display, said
):
    out = tmp_path / "run"
    environment = _environment(
        DISPLAY=_unused_display() if display == "unused" else None, WAYLAND_DISPLAY=None
    )
    child = _rover_sim([*RUN, "--view", "--out", str(out)], environment)
    stdout, stderr = child.communicate(timeout=120)
    assert child.returncode == 2, stderr
    (line,) = stderr.strip().splitlines()
    assert line.startswith("rover-sim: error: --view") and said in line and "xvfb-run -a" in line, line
    assert stdout == "" and not out.exists()


def test_the_view_is_for_physics_runs_only(tmp_path, capsys):
    from rover_sim.cli import main

    out = tmp_path / "grid"
    assert main([*RUN, "--mode", "grid", "--view", "--out", str(out)]) == 2
    assert "--view apply to --mode physics only" in capsys.readouterr().err
    assert not out.exists()


# -- a real window on a virtual X server ------------------------------------------------------


@pytest.fixture(scope="module")
def x_display(x_server):
    """The virtual X server (conftest's ``x_server``), where Pillow can take screenshots."""
    from PIL import features

    if not features.check("xcb"):
        pytest.skip("this Pillow has no XCB support, which the screenshot needs")
    return x_server


def _screen_environment(display: str) -> dict[str, str]:
    # One rendering thread for Mesa's CPU renderer: on Xvfb the window's redraws, unpaced by
    # any screen, would otherwise take every core from the run.
    return _environment(DISPLAY=display, WAYLAND_DISPLAY=None, LP_NUM_THREADS="1")


def _scene_shown(shot: np.ndarray) -> dict[str, float]:
    """What a screenshot (rows, cols, 3) shows: distinct colours, and the share of pixels in
    the terrain's science colours and in the driven path's orange."""
    red, green, blue = np.moveaxis(shot.astype(int), 2, 0)
    path = float(((red > 200) & (green > 80) & (green < 170) & (blue < 80)).mean())
    if path == 0.0:
        return {"colours": 0, "terrain": 0.0, "path": 0.0}  # no need to look further
    pixels = shot[::4, ::4].reshape(-1, 3).astype(float)  # a sixteenth of the pixels says as much
    palette = science_colours(np.linspace(0.0, 1.0, 32), value_range=(0.0, 1.0))
    # Chromaticity (colour without brightness): the terrain's shading changes only brightness.
    hue = pixels / np.maximum(pixels.sum(axis=1, keepdims=True), 1.0)
    distance = np.abs(hue[:, None, :] - (palette / palette.sum(axis=1, keepdims=True))[None]).sum(axis=2)
    lit = pixels.sum(axis=1) > 60
    return {
        "colours": len(np.unique(pixels, axis=0)),
        "terrain": float((lit & (distance.min(axis=1) < 0.05)).mean()),
        "path": path,
    }


def _shows_the_run(seen: dict[str, float]) -> bool:
    return seen["colours"] > 500 and seen["terrain"] > 0.15 and seen["path"] > 1e-4


def _screenshots_until_the_run_shows(display: str, child: subprocess.Popen, timeout_s: float = 120.0):  # type: ignore[no-untyped-def]
    """Screenshots of the display while ``child`` runs, until one shows the run: (image, what it shows)."""
    from PIL import ImageGrab

    best = None
    deadline = time.monotonic() + timeout_s
    while child.poll() is None and time.monotonic() < deadline:
        image = ImageGrab.grab(xdisplay=display)
        seen = _scene_shown(np.asarray(image.convert("RGB")))
        if best is None or seen["path"] > best[1]["path"]:
            best = (image, seen)
        if _shows_the_run(seen):
            return image, seen
        time.sleep(0.1)
    return best


def test_the_viewer_window_shows_the_terrain_the_rover_and_its_path(x_display, tmp_path):
    out = tmp_path / "run"
    tic = time.monotonic()
    child = _rover_sim([*RUN, "--view", "--out", str(out)], _screen_environment(x_display))
    shot = _screenshots_until_the_run_shows(x_display, child)
    stdout, stderr = child.communicate(timeout=300)
    elapsed = time.monotonic() - tic
    assert shot is not None, f"no screenshot while the run went (exit {child.returncode}): {stderr}"
    image, seen = shot
    image.save(tmp_path / "viewer.png")  # kept with the test's files, to look at
    assert _shows_the_run(seen), f"the screenshot {tmp_path / 'viewer.png'} does not show the run: {seen}"
    assert child.returncode == 0, stderr  # no crash as the window closes at the end
    assert "Traceback" not in stderr and "rover-sim:" not in stderr, stderr
    assert (out / "metrics.json").exists() and "results:" in stdout
    print(f"watched run: {elapsed:.1f} s; screenshot {tmp_path / 'viewer.png'}: {seen}")


class _ClientMessage(ctypes.Structure):
    """Xlib's XClientMessageEvent."""

    _fields_ = [("type", ctypes.c_int), ("serial", ctypes.c_ulong), ("send_event", ctypes.c_int),
                ("display", ctypes.c_void_p), ("window", ctypes.c_ulong), ("message_type", ctypes.c_ulong),
                ("format", ctypes.c_int), ("data", ctypes.c_long * 5)]  # fmt: skip


class _Event(ctypes.Union):
    """Xlib's XEvent, as far as a client message needs it."""

    _fields_ = [("xclient", _ClientMessage), ("pad", ctypes.c_long * 24)]


def _x11() -> ctypes.CDLL | None:
    """The X client library with the signatures used here, or None without one."""
    found = ctypes.util.find_library("X11")
    if found is None:
        return None
    x11 = ctypes.CDLL(found)
    windows = ctypes.POINTER(ctypes.c_ulong)
    for name, result, arguments in [
        ("XOpenDisplay", ctypes.c_void_p, [ctypes.c_char_p]),
        ("XDefaultRootWindow", ctypes.c_ulong, [ctypes.c_void_p]),
        ("XInternAtom", ctypes.c_ulong, [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int]),
        ("XQueryTree", ctypes.c_int, [ctypes.c_void_p, ctypes.c_ulong, windows, windows,
                                      ctypes.POINTER(windows), ctypes.POINTER(ctypes.c_uint)]),
        ("XFetchName", ctypes.c_int, [ctypes.c_void_p, ctypes.c_ulong, ctypes.POINTER(ctypes.c_char_p)]),
        ("XSendEvent", ctypes.c_int, [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_int, ctypes.c_long,
                                      ctypes.POINTER(_Event)]),
        ("XFlush", ctypes.c_int, [ctypes.c_void_p]),
        ("XCloseDisplay", ctypes.c_int, [ctypes.c_void_p]),
    ]:  # fmt: skip
        function = getattr(x11, name)
        function.restype, function.argtypes = result, arguments
    return x11


def _close_mujoco_windows(display: str) -> int:
    """Ask every MuJoCo viewer window on ``display`` to close, as its close button does
    (an X ``WM_DELETE_WINDOW`` message); returns how many were asked."""
    x11 = _x11()
    assert x11 is not None, "no X client library"
    connection = x11.XOpenDisplay(display.encode())
    assert connection, f"cannot connect to {display}"
    root, parent, count = ctypes.c_ulong(), ctypes.c_ulong(), ctypes.c_uint()
    children = ctypes.POINTER(ctypes.c_ulong)()
    x11.XQueryTree(connection, x11.XDefaultRootWindow(connection), root, parent, children, count)
    asked = 0
    for window in children[: count.value]:
        name = ctypes.c_char_p()
        if not (
            x11.XFetchName(connection, window, ctypes.byref(name))
            and (name.value or b"").startswith(b"MuJoCo")
        ):
            continue  # GLFW's hidden helper window, or another client's
        event = _Event()
        event.xclient.type, event.xclient.window, event.xclient.format = 33, window, 32  # ClientMessage
        event.xclient.message_type = x11.XInternAtom(connection, b"WM_PROTOCOLS", 0)
        event.xclient.data[0] = x11.XInternAtom(connection, b"WM_DELETE_WINDOW", 0)
        x11.XSendEvent(connection, window, 0, 0, ctypes.byref(event))
        asked += 1
    x11.XFlush(connection)
    x11.XCloseDisplay(connection)
    return asked


def test_closing_the_window_leaves_the_run_going(x_display, tmp_path):
    out = tmp_path / "run"
    # Twelve samples, not four: legs enough after the window closes for the viewer to see it
    # close before the run ends (on a fast machine four could end first).
    child = _rover_sim([*RUN, "--samples", "12", "--view", "--out", str(out)], _screen_environment(x_display))
    shot = _screenshots_until_the_run_shows(x_display, child)
    assert shot is not None and child.poll() is None, "the run ended before its window showed it"
    assert _close_mujoco_windows(x_display) == 1
    stdout, stderr = child.communicate(timeout=300)
    assert child.returncode == 0, stderr
    assert stderr.strip().splitlines() == [
        "rover-sim: the viewer window was closed; the run goes on without it"
    ]
    assert (out / "metrics.json").exists() and "results:" in stdout


@pytest.mark.slow
def test_the_video_made_beside_the_window_is_the_video_made_without_it(x_display, tmp_path):
    from rover_sim.records.render import gl_backend_available
    from rover_sim.records.video import read_video_frames

    available, reason = gl_backend_available()
    if not available:
        pytest.skip(f"no off-screen OpenGL for the video: {reason}")
    rendered = [word for word in RUN if word != "--no-render"]
    runs = {}
    for name, extra in (("watched", ["--view"]), ("alone", [])):
        out = tmp_path / name
        child = _rover_sim([*rendered, *extra, "--out", str(out)], _screen_environment(x_display))
        _, stderr = child.communicate(timeout=600)
        assert child.returncode == 0, stderr
        runs[name] = out
    watched, alone = (list(read_video_frames(runs[name] / "video.mp4")) for name in ("watched", "alone"))
    assert len(watched) == len(alone) > 0
    assert all(np.array_equal(a, b) for a, b in zip(watched, alone, strict=True))
    stops = [
        [s["xy"] for s in json.loads((runs[name] / "metrics.json").read_text())["samples"]] for name in runs
    ]
    assert stops[0] == stops[1]
