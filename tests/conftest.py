"""Shared fixtures: cheap terrains and a fast stand-in model for loop and strategy tests."""

from __future__ import annotations

import os

import pytest

from rover_sim.testing import NearestSampleModel

# Keep torch from oversubscribing the two cores when tests run in parallel processes.
os.environ.setdefault("OMP_NUM_THREADS", "1")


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
