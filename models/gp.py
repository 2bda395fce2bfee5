"""Exact Gaussian-process oracle (GPyTorch), as in the paper.

Constant mean, a scaled RBF kernel with one length scale per input dimension (ARD) and a
Gaussian likelihood. The hyperparameters are fit by Adam (lr 0.1, 100 iterations) on the
exact marginal log likelihood, and the model is rebuilt from scratch at every `fit` call,
so a prediction depends only on the data of the latest fit.

Everything runs in float64 on the CPU with Cholesky solves (never the iterative CG/Lanczos
paths, which draw random probe vectors from torch's global RNG and are approximate), so
the model touches no random state at all: the same data gives bitwise-identical
predictions. ``seed`` is accepted for the common `Model` interface and recorded, but
nothing here is random.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Iterator

import gpytorch
import numpy as np
import torch
from gpytorch.utils.warnings import GPInputWarning
from linear_operator.utils.errors import NanError, NotPSDError

from models.base import Model, ModelError, as_inputs, as_training_data, check_int, check_real

__all__ = ["GPModel"]

#: Extra diagonal jitter (float64) tried in turn when a Cholesky factorisation fails.
#: GPyTorch's own retry already adds 1e-8 x 10^k for a few k; these are the fallback
#: levels beyond that. The likelihood's noise floor (1e-4) makes failures rare in float64.
_JITTER_LADDER: tuple[float | None, ...] = (None, 1e-6, 1e-4)

#: Above GPyTorch's default of 800 training points it would switch to CG and Lanczos,
#: which are stochastic and approximate; force Cholesky for any size we will see.
_MAX_CHOLESKY_SIZE = 100_000


class _ExactGP(gpytorch.models.ExactGP):
    """Constant mean + ScaleKernel(ARD RBF) exact GP on (n, d) inputs."""

    def __init__(
        self, train_x: torch.Tensor, train_y: torch.Tensor, likelihood: gpytorch.likelihoods.Likelihood
    ) -> None:
        super().__init__(train_x, train_y, likelihood)
        self.mean_module = gpytorch.means.ConstantMean()
        self.covar_module = gpytorch.kernels.ScaleKernel(
            gpytorch.kernels.RBFKernel(ard_num_dims=train_x.shape[-1])
        )

    def forward(self, x: torch.Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


@contextlib.contextmanager
def _numerics(jitter: float | None) -> Iterator[None]:
    """GPyTorch settings for exact, deterministic linear algebra (and optional extra jitter)."""
    with (
        gpytorch.settings.max_cholesky_size(_MAX_CHOLESKY_SIZE),
        gpytorch.settings.fast_pred_var(False),
        warnings.catch_warnings(),
    ):
        # Predicting at the training inputs themselves is legitimate here (a grid that
        # coincides with the samples); GPyTorch warns in case model.train() was meant.
        warnings.simplefilter("ignore", GPInputWarning)
        if jitter is None:
            yield
        else:
            with gpytorch.settings.cholesky_jitter(float_value=jitter, double_value=jitter):
                yield


class GPModel(Model):
    """Exact GP with ARD RBF kernel, hyperparameters refit from scratch at every `fit`.

    Inputs are (n, d) positions in the paper's units (roughly [-3, 3]); targets are raw
    field values (not standardised, as in the paper). After `fit`, ``last_loss`` holds the
    training loss at the last Adam iteration: GPyTorch's negative exact marginal log
    likelihood *divided by n*. ``last_jitter`` is the fallback Cholesky jitter that was
    needed (None when GPyTorch's defaults sufficed).
    """

    name = "gp"

    def __init__(self, *, seed: int = 0, iterations: int = 100, learning_rate: float = 0.1) -> None:
        self.seed = check_int("seed", seed, 0)
        self.iterations = check_int("iterations", iterations, 1)
        self.learning_rate = check_real(
            "learning_rate", learning_rate, low=0.0, high=math.inf, low_open=True, high_open=True
        )
        self.last_loss: float = math.nan
        self.last_jitter: float | None = None
        self._model: _ExactGP | None = None
        self._d: int | None = None

    def options(self) -> dict[str, object]:
        return {"seed": self.seed, "iterations": self.iterations, "learning_rate": self.learning_rate}

    def fit(self, X: np.ndarray, y: np.ndarray) -> None:
        """Fit to (n, d) float64 inputs (paper units) and (n,) float64 raw targets, n >= 1."""
        X, y = as_training_data(X, y)
        train_x = torch.from_numpy(X)
        train_y = torch.from_numpy(y)
        failure: Exception | None = None
        for jitter in _JITTER_LADDER:
            try:
                model, loss = self._train(train_x, train_y, jitter)
            except (NotPSDError, NanError) as error:
                failure = error
                continue
            self._model, self._d = model, X.shape[1]
            self.last_loss, self.last_jitter = loss, jitter
            return
        # The previous fit (if any) is dropped: predicting from stale data would mislead.
        self._model, self._d = None, None
        raise ModelError(
            f"GP fit failed: the kernel matrix stayed numerically singular with diagonal jitter up to "
            f"{_JITTER_LADDER[-1]:g} (n = {X.shape[0]}); last error: {failure}"
        )

    def _train(
        self, train_x: torch.Tensor, train_y: torch.Tensor, jitter: float | None
    ) -> tuple[_ExactGP, float]:
        # A new likelihood and model every call: refit from scratch, GPyTorch's
        # deterministic default initialisation, nothing carried over from earlier fits.
        likelihood = gpytorch.likelihoods.GaussianLikelihood().double()
        model = _ExactGP(train_x, train_y, likelihood).double()
        model.train()
        likelihood.train()
        # model.parameters() includes the likelihood noise (a registered submodule).
        optimizer = torch.optim.Adam(model.parameters(), lr=self.learning_rate)
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(likelihood, model)
        with _numerics(jitter):
            for _ in range(self.iterations):
                optimizer.zero_grad(set_to_none=True)
                loss = -mll(model(train_x), train_y)
                loss.backward()
                optimizer.step()
            model.eval()
            likelihood.eval()
            # Run the prediction path once now, under the same jitter, so a factorisation
            # failure is caught by the fallback in `fit` rather than surfacing in `predict`.
            with torch.no_grad():
                _ = model(train_x[:1]).variance
        final = float(loss.detach())
        if not math.isfinite(final):
            raise NanError(f"training loss became {final}")
        return model, final

    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and latent variance (no noise term) at (m, d) inputs.

        Returns two (m,) float64 arrays; the variance is clamped at 0 against round-off.
        Exact (Cholesky-based) predictive variances, no fast_pred_var approximation.
        """
        if self._model is None or self._d is None:
            raise ModelError("predict called before fit")
        X = as_inputs(X, "prediction", self._d)
        if X.shape[0] == 0:
            return np.zeros(0), np.zeros(0)
        test_x = torch.from_numpy(X)
        with torch.no_grad(), _numerics(self.last_jitter):
            posterior = self._model(test_x)  # latent f, not likelihood(f): no noise
            mean = posterior.mean.numpy().astype(np.float64, copy=True)
            variance = posterior.variance.clamp_min(0.0).numpy().astype(np.float64, copy=True)
        return mean, variance
