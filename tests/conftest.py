"""Shared fixtures: cheap terrains and a fast stand-in model for loop and strategy tests."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from rover_sim.testing import NearestSampleModel

# Keep torch from oversubscribing the two cores when tests run in parallel processes.
os.environ.setdefault("OMP_NUM_THREADS", "1")


def pytest_report_header(config):  # type: ignore[no-untyped-def]
    """Where the tests run and in which numerical mode, so that a failure can be read at once."""
    from models.numerics import describe_machine

    d = describe_machine()
    return (
        f"rover-sim numerics: {d['cpu']} ({d['architecture']}; {' '.join(d['vector_extensions'])}), "
        f"torch {d['torch']}, {d['blas']} branch {d['mkl_branch']}, kernels {d['cpu_capability']}, "
        f"mode {d['mode']} ({'in force' if d['in_force'] else 'NOT in force: ' + str(d['why_not'])})"
    )


#: A model with exactly what the README asks of one (fit and predict), instant.
NearestNeighbourModel = NearestSampleModel


@pytest.fixture(scope="session")
def parabola():
    from terrains.analytic import parabola

    return parabola()


@pytest.fixture(scope="session")
def small_parabola():
    """A coarse 11x11 parabola, for fast loops."""
    from terrains.analytic import parabola

    return parabola(grid_size=11, resolution_m=0.5)


@pytest.fixture()
def nearest_model():
    return NearestNeighbourModel()


@pytest.fixture(scope="module")
def x_server():
    """A virtual X server of this module's own, as ``:N`` (Xvfb picks a free N), for the
    tests that open a window (the live viewer)."""
    if shutil.which("Xvfb") is None:
        assert not os.environ.get("CI"), "CI installs xvfb (.ci/run); the viewer must be tested there"
        pytest.skip("Xvfb is not installed (Debian/Ubuntu: apt install xvfb); the window tests need it")
    read, write = os.pipe()
    server = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", "960x600x24", "-nolisten", "tcp"],
        pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    os.close(write)
    with os.fdopen(read) as announced:
        number = announced.readline().strip()  # Xvfb writes its display number once it is ready
    if not number:
        server.kill()
        pytest.skip("Xvfb did not start")
    yield f":{number}"
    server.terminate()
    server.wait(timeout=30)
