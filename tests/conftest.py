"""Shared fixtures: cheap terrains and a fast stand-in model for loop and strategy tests."""

from __future__ import annotations

import os

import numpy as np
import pytest

# Keep torch from oversubscribing the two cores when tests run in parallel processes.
os.environ.setdefault("OMP_NUM_THREADS", "1")


class NearestNeighbourModel:
    """Mean: value of the nearest sample; variance: squared distance to it. Instant.

    Exactly what the README asks of a model, fit and predict, and nothing more."""

    def fit(self, X: np.ndarray, y: np.ndarray) -> None:
        self.X, self.y = np.asarray(X), np.asarray(y)

    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d2 = np.sum((X[:, None, :] - self.X[None, :, :]) ** 2, axis=2)
        nearest = np.argmin(d2, axis=1)
        return self.y[nearest].astype(np.float64), d2[np.arange(len(X)), nearest].astype(np.float64)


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
