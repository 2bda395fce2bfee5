"""The oracle interface: a model of the science field with predictive uncertainty."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

__all__ = ["Model", "ModelError"]


class ModelError(ValueError):
    """A model was given options or data it cannot accept (a user mistake)."""


class Model(ABC):
    """A regression model of y(x) with a predictive mean and variance.

    Implementations take their options as keyword arguments and a ``seed`` (int) that
    fixes every random choice they make (initialisation, dropout masks, ...). ``fit`` is
    called once per sample with *all* data so far; a model may keep state between calls
    (warm starts) as long as the same sequence of calls with the same seed gives the
    same predictions.
    """

    #: Registry name, for records.
    name: str = "model"

    @abstractmethod
    def fit(self, X: np.ndarray, y: np.ndarray) -> None:
        """Fit to (n, d) float64 inputs and (n,) float64 targets."""

    @abstractmethod
    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predict at (m, d) float64 inputs; return (m,) mean and (m,) variance, float64.

        The variance is that of the latent function (no measurement noise), >= 0.
        """

    def options(self) -> dict[str, object]:
        """The options that define this model, for run records."""
        return {}
