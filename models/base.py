"""The oracle interface: a model of the science field with predictive uncertainty."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Hashable, Sequence

import numpy as np

__all__ = ["Model", "ModelError", "as_inputs", "as_training_data", "check_int", "check_real"]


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

    @abstractmethod
    def fit(self, X: np.ndarray, y: np.ndarray) -> None:
        """Fit to (n, d) float64 inputs and (n,) float64 targets."""

    @abstractmethod
    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predict at (m, d) float64 inputs; return (m,) mean and (m,) variance, float64.

        The variance is that of the latent function (no measurement noise), >= 0.
        """

    def predict_covariance(self, X: np.ndarray) -> np.ndarray | None:
        """The joint predictive covariance of the latent function at (m, d) float64 inputs:
        an (m, m) float64 symmetric positive semi-definite matrix whose diagonal is the
        variance `predict` gives at the same inputs (no measurement noise).

        Optional: None (the default) means this model cannot say, and whoever asked makes
        do with the variance alone. The episode asks only for a strategy that wants it
        (``wants_covariance``), so a model that gives it costs nothing otherwise.
        """
        return None

    def condition(self, X: np.ndarray, y: np.ndarray) -> bool:
        """Add k observations, (k, d) float64 inputs and (k,) float64 targets, to the
        fitted model at its current hyperparameters, without optimising them again: the
        posterior the same prior gives with those samples too (BoTorch's
        ``condition_on_observations``). Used to plan several waypoints ahead of their
        measurements (``rover-sim suggest --next``).

        Optional: False (the default) means this model cannot, and is left unchanged; the
        caller fits instead. True: done, in place.
        """
        return False

    def prior_variance(self) -> float | None:
        """The latent function's prior variance at one point under the model's current
        hyperparameters (what `predict` gives far from every sample), or None (the
        default) if the model has no such number. An environment's reward counts the
        variance left as a fraction of it (`rover_sim.envs.task`)."""
        return None

    def options(self) -> dict[str, object]:
        """The options that define this model, for run records."""
        return {}

    def work_flop(self, n_train: int, n_predict: int) -> float | None:
        """Floating-point operations of the latest `fit` (on ``n_train`` points) and of one
        `predict` at ``n_predict`` points, counted from the work done (iterations, matrix
        sizes), not timed, so that it is the same on every machine. A rover's battery pays
        for them (`rover_sim.episode.budget`). None (the default): the model does not say,
        and its computing is not charged.
        """
        return None

    # -- fitting several models at once (campaigns' lockstep trials) -----------------------

    def batch_key(self, X: np.ndarray) -> Hashable | None:
        """Models whose fits to their own data have equal keys can be fitted in one
        `fit_together` call; None (the default) means this model fits alone."""
        return None

    @classmethod
    def fit_together(
        cls, models: Sequence[Model], Xs: Sequence[np.ndarray], ys: Sequence[np.ndarray]
    ) -> list[Exception | None]:
        """Fit ``models[i]`` to ``(Xs[i], ys[i])`` for every i, each ending as its own `fit`
        would leave it; returns, per model, None or the exception its fit raised.

        The default calls each `fit` in turn; a model class that overrides this does the
        work of all of them at once (and gives its fits a `batch_key`).
        """
        errors: list[Exception | None] = []
        for model, X, y in zip(models, Xs, ys, strict=True):
            try:
                model.fit(X, y)
            except Exception as error:  # noqa: BLE001 - handed back to that model's caller
                errors.append(error)
            else:
                errors.append(None)
        return errors


# -- validation shared by the models ----------------------------------------------------


def check_int(name: str, value: object, minimum: int) -> int:
    # Integral floats (10000.0, "1e4" from a command line) are accepted; bool is an int
    # subclass, but True as "iterations" is surely a mistake.
    if isinstance(value, (float, np.floating)) and math.isfinite(value) and value == int(value):
        value = int(value)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ModelError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_real(
    name: str, value: object, *, low: float, high: float, low_open: bool, high_open: bool
) -> float:
    interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    message = f"{name} must be a finite number in {interval}, got {value!r}"
    if isinstance(value, bool):
        raise ModelError(message)
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ModelError(message) from None
    below = number <= low if low_open else number < low
    above = number >= high if high_open else number > high
    if not math.isfinite(number) or below or above:
        raise ModelError(message)
    return number


def as_inputs(X: object, what: str, d: int | None = None) -> np.ndarray:
    """`X` as a finite (n, d) float64 array, or ModelError."""
    try:
        X = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelError(f"{what} inputs must be a numeric (n, d) array") from None
    if X.ndim != 2 or X.shape[1] < 1:
        raise ModelError(f"{what} inputs must have shape (n, d) with d >= 1, got shape {X.shape}")
    if d is not None and X.shape[1] != d:
        raise ModelError(f"{what} inputs have d = {X.shape[1]} columns but the model was fit with d = {d}")
    if not np.all(np.isfinite(X)):
        raise ModelError(f"{what} inputs contain NaN or infinite values")
    return X


def as_training_data(X: object, y: object) -> tuple[np.ndarray, np.ndarray]:
    X = as_inputs(X, "training")
    if X.shape[0] < 1:
        raise ModelError("fit needs at least one training point, got n = 0")
    try:
        y = np.asarray(y, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelError("training targets must be a numeric (n,) array") from None
    if y.shape != (X.shape[0],):
        raise ModelError(f"training targets must have shape ({X.shape[0]},) to match X, got shape {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ModelError("training targets contain NaN or infinite values")
    return X, y
