"""Exact Gaussian-process oracle: the paper's model, with a fast fit by default.

Constant mean, a scaled RBF kernel with one length scale per input dimension (ARD) and a
Gaussian likelihood, in GPyTorch's parametrisation (softplus-positive hyperparameters, a
noise floor of 1e-4). Two ways to fit the hyperparameters to the exact marginal
likelihood are offered:

- ``optimizer="lbfgs"`` (default): a direct float64 Cholesky with the analytic gradient of
  the marginal likelihood, minimised by L-BFGS with a strong-Wolfe line search, warm-started
  from the previous fit's optimum when the data grew by a sample or two since then. Every
  ``restart_every``-th fit, after any larger change of the data, and whenever GPyTorch's
  initial point scores better than the warm start, a cold start from that initial point
  runs too and the better optimum wins, so a warm start cannot trap the model for long.
  If a factorisation fails, that fit falls back to the reference below. With
  ``refit_every=K`` the optimisation runs at every K-th sample only; in between, a new
  sample extends the posterior's Cholesky factor by one row at fixed hyperparameters.
- ``optimizer="adam"``: the paper's schedule, kept for replication. GPyTorch, Adam (lr 0.1,
  100 iterations), the model rebuilt from scratch at every `fit` call, so a prediction
  depends only on the data of the latest fit.

Both minimise the same objective (GPyTorch's negative marginal log likelihood divided by
n, reported as ``last_loss``); ``scripts/bench.py`` compares their speed and quality.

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

import numpy as np
import torch

with warnings.catch_warnings():
    # gpytorch calls torch.jit.script when imported, which torch deprecates: not ours to
    # fix, and it would clutter every checker run that records warnings.
    warnings.filterwarnings(
        "ignore", message=r"`torch\.jit\.script` is deprecated", category=DeprecationWarning
    )
    import gpytorch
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


#: The noise floor of GPyTorch's GaussianLikelihood (its GreaterThan(1e-4) constraint).
_NOISE_FLOOR = 1e-4
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
OPTIMIZERS = ("lbfgs", "adam")


def _softplus(x: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, x)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


class _Objective:
    """GPyTorch's exact negative marginal log likelihood / n and its analytic gradient.

    The parameter vector is ``[mean, raw outputscale, raw length scales (d), raw noise]``
    in GPyTorch's raw (pre-softplus) space, so ``zeros`` is GPyTorch's initial point.
    """

    def __init__(self, X: np.ndarray, y: np.ndarray) -> None:
        self.n, self.d = X.shape
        self.y = torch.from_numpy(y).unsqueeze(1)
        x = torch.from_numpy(X).T  # (d, n)
        self.squared_gaps = (x.unsqueeze(2) - x.unsqueeze(1)).pow(2)  # (d, n, n), fixed per fit
        self.evaluations = 0
        #: The lowest finite loss evaluated so far and its parameters.
        self.best: tuple[float, np.ndarray] = (math.inf, np.zeros(0))

    @staticmethod
    def unpack(theta: np.ndarray, d: int) -> tuple[float, float, np.ndarray, float]:
        return (
            float(theta[0]),
            float(_softplus(theta[1])),
            _softplus(theta[2 : 2 + d]),
            float(_softplus(theta[2 + d]) + _NOISE_FLOOR),
        )

    def factor(self, theta: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
        """(RBF part E, Cholesky factor L, K⁻¹(y - c)), or None if K is not positive definite."""
        _, outputscale, lengthscales, noise = self.unpack(theta, self.d)
        if not (
            np.all(lengthscales > 0) and math.isfinite(outputscale) and np.all(np.isfinite(lengthscales))
        ):
            return None  # a length scale underflowed to 0 or overflowed: no usable kernel
        weights = torch.from_numpy(-0.5 / lengthscales**2)
        rbf = torch.exp(torch.tensordot(weights, self.squared_gaps, 1))
        covariance = outputscale * rbf
        covariance.diagonal().add_(noise)
        factor, info = torch.linalg.cholesky_ex(covariance)
        if int(info) != 0:
            return None
        alpha = torch.cholesky_solve(self.y - float(theta[0]), factor)
        return rbf, factor, alpha

    def __call__(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        """Loss and gradient; raises NotPSDError where either is not finite (a length scale
        or the noise underflowed, or K lost definiteness), which ends that optimisation."""
        with np.errstate(all="ignore"):
            loss, grad = self._evaluate(theta)
        if not (math.isfinite(loss) and np.all(np.isfinite(grad))):
            raise NotPSDError(f"the marginal likelihood is not finite at {theta.tolist()}")
        if loss < self.best[0]:
            self.best = (loss, theta.copy())
        return loss, grad

    def loss_or_inf(self, theta: np.ndarray) -> float:
        try:
            return self(theta)[0]
        except NotPSDError:
            return math.inf

    def _evaluate(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        self.evaluations += 1
        n, d = self.n, self.d
        factored = self.factor(theta)
        if factored is None:
            raise NotPSDError("the kernel matrix is not positive definite at this point")
        rbf, factor, alpha = factored
        residual = self.y - float(theta[0])
        loss = (
            0.5 * float((residual * alpha).sum()) + float(factor.diagonal().log().sum())
        ) / n + _HALF_LOG_2PI
        # d(loss)/dK = (K⁻¹ - α αᵀ) / 2n; each hyperparameter's dK is cheap in closed form.
        inner = torch.cholesky_inverse(factor)
        inner -= alpha @ alpha.T
        _, outputscale, lengthscales, _ = self.unpack(theta, d)
        weighted = inner * rbf
        grad = np.empty(3 + d)
        grad[0] = -float(alpha.sum()) / n
        grad[1] = 0.5 * float(weighted.sum()) / n * _sigmoid(theta[1])
        for k in range(d):
            dk = float((weighted * self.squared_gaps[k]).sum()) * outputscale / lengthscales[k] ** 3
            grad[2 + k] = 0.5 * dk / n * _sigmoid(theta[2 + k])
        grad[2 + d] = 0.5 * float(inner.diagonal().sum()) / n * _sigmoid(theta[2 + d])
        return loss, grad


def _lbfgs(objective: _Objective, start: np.ndarray, max_iterations: int) -> tuple[np.ndarray, float, float]:
    """Minimise ``objective`` from ``start`` with torch's L-BFGS (strong Wolfe line search).

    Returns the best point evaluated, its loss, and the loss at the start: if a line search
    steps where the loss is not finite, the optimisation stops there and keeps what it
    had. Raises NotPSDError only when the start itself cannot be evaluated.
    """
    objective.best = (math.inf, np.zeros(0))
    theta = torch.tensor(start, dtype=torch.float64, requires_grad=True)
    optimizer = torch.optim.LBFGS(
        [theta], lr=1.0, max_iter=max_iterations, tolerance_grad=1e-5, tolerance_change=1e-9,
        history_size=10, line_search_fn="strong_wolfe",
    )  # fmt: skip

    losses: list[float] = []

    def closure() -> torch.Tensor:
        loss, grad = objective(theta.detach().numpy())
        losses.append(loss)
        theta.grad = torch.from_numpy(grad)
        return torch.tensor(loss, dtype=torch.float64)

    with contextlib.suppress(NotPSDError):
        optimizer.step(closure)  # its first evaluation is the start
    loss, best = objective.best
    if not losses or not math.isfinite(loss):
        raise NotPSDError(f"the marginal likelihood cannot be evaluated at the start {list(start)}")
    return best, loss, losses[0]


class _Posterior:
    """Prediction from a direct fit: the factor and weights at the optimum."""

    def __init__(self, X: np.ndarray, theta: np.ndarray, objective: _Objective) -> None:
        factored = objective.factor(theta)
        if factored is None:
            raise NotPSDError("the kernel matrix is not positive definite at the optimum")
        _, self.factor, self.alpha = factored
        self.mean, self.outputscale, lengthscales, self.noise = objective.unpack(theta, objective.d)
        self.scale = torch.from_numpy(1.0 / lengthscales)
        self.train = torch.from_numpy(X) * self.scale
        self.residual = objective.y - self.mean  # (n, 1) the targets less the constant mean

    def extended(self, x: np.ndarray, y: float) -> _Posterior | None:
        """This posterior with one more sample (``x`` (d,), ``y``) at the same
        hyperparameters: the Cholesky factor grows by one row, L' = [[L, 0], [l^T, c]]
        with l = L⁻¹ k(train, x) and c² = k(x, x) + noise - l^T l (an O(n²) update,
        against the O(n³) of factoring afresh), and the weights are solved anew on it.
        None if c² is not positive (the new point makes K numerically singular)."""
        point = torch.from_numpy(np.asarray(x, dtype=np.float64)).unsqueeze(0) * self.scale  # (1, d)
        cross = self.outputscale * torch.exp(-0.5 * torch.cdist(self.train, point).pow(2))  # (n, 1)
        row = torch.linalg.solve_triangular(self.factor, cross, upper=False)  # (n, 1)
        corner = self.outputscale + self.noise - float(row.pow(2).sum())
        if not corner > 0:
            return None
        n = self.factor.shape[0]
        factor = torch.zeros((n + 1, n + 1), dtype=self.factor.dtype)
        factor[:n, :n] = self.factor
        factor[n, :n] = row.squeeze(1)
        factor[n, n] = math.sqrt(corner)
        grown = object.__new__(_Posterior)
        grown.factor, grown.mean, grown.outputscale, grown.noise = (
            factor,
            self.mean,
            self.outputscale,
            self.noise,
        )
        grown.scale = self.scale
        grown.train = torch.cat([self.train, point])
        grown.residual = torch.cat(
            [self.residual, torch.tensor([[float(y) - self.mean]], dtype=torch.float64)]
        )
        grown.alpha = torch.cholesky_solve(grown.residual, factor)
        return grown

    def __call__(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean, variance, _, _ = self._parts(X)
        return mean.numpy().copy(), variance.numpy().copy()

    def _parts(self, X: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(m,) mean, (m,) variance, the scaled test inputs (m, d) and L⁻¹ K(train, test) (n, m)."""
        test = torch.from_numpy(X) * self.scale
        cross = self.outputscale * torch.exp(-0.5 * torch.cdist(test, self.train).pow(2))  # (m, n)
        mean = self.mean + (cross @ self.alpha).squeeze(1)
        half = torch.linalg.solve_triangular(self.factor, cross.T, upper=False)
        variance = (self.outputscale - half.pow(2).sum(0)).clamp_min(0.0)
        return mean, variance, test, half

    def covariance(self, X: np.ndarray) -> np.ndarray:
        """(m, m) posterior covariance K(X, X) - K(X, train) K⁻¹ K(train, X) (Rasmussen and
        Williams 2006, "Gaussian Processes for Machine Learning", Eq. 2.24), its diagonal
        the variance of `__call__` bit for bit."""
        _, variance, test, half = self._parts(X)
        prior = self.outputscale * torch.exp(-0.5 * torch.cdist(test, test).pow(2))
        return _symmetric_with_diagonal(prior - half.T @ half, variance)


def _symmetric_with_diagonal(covariance: torch.Tensor, variance: torch.Tensor) -> np.ndarray:
    """(m, m) float64: ``covariance`` made exactly symmetric, with ``variance`` (m,) on its
    diagonal (round-off leaves the two products a few ulp apart)."""
    symmetric = 0.5 * (covariance + covariance.T)
    symmetric.diagonal().copy_(variance)
    return symmetric.numpy().astype(np.float64, copy=True)


class GPModel(Model):
    """Exact GP with ARD RBF kernel; see the module docstring for the two optimisers.

    Inputs are (n, d) positions in the paper's units (roughly [-3, 3]); targets are raw
    field values (not standardised, as in the paper). After `fit`, ``last_loss`` holds the
    training loss at the end of the fit: GPyTorch's negative exact marginal log likelihood
    *divided by n*. ``last_jitter`` is the fallback Cholesky jitter that the reference path
    needed (None when GPyTorch's defaults sufficed); ``last_path`` says which path fit
    ("warm", "cold", "adam", or "update": see ``refit_every``).

    ``refit_every`` K (default 1: the hyperparameters are optimised at every fit, as the
    paper does): with K > 1, a fit whose data is the previous fit's plus one sample keeps
    the hyperparameters and grows the Cholesky factor by one row (`_Posterior.extended`,
    O(n²)) for K - 1 fits in a row; the K-th optimises them again (warm-started). Any other
    change of the data optimises at once. ``last_loss`` is the latest optimisation's.
    """

    def __init__(
        self,
        *,
        seed: int = 0,
        optimizer: str = "lbfgs",
        iterations: int = 100,
        learning_rate: float = 0.1,
        max_iterations: int = 100,
        restart_every: int = 10,
        refit_every: int = 1,
    ) -> None:
        self.seed = check_int("seed", seed, 0)
        if optimizer not in OPTIMIZERS:
            raise ModelError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {optimizer!r}")
        self.optimizer = optimizer
        self.iterations = check_int("iterations", iterations, 1)
        self.learning_rate = check_real(
            "learning_rate", learning_rate, low=0.0, high=math.inf, low_open=True, high_open=True
        )
        self.max_iterations = check_int("max_iterations", max_iterations, 1)
        self.restart_every = check_int("restart_every", restart_every, 1)
        self.refit_every = check_int("refit_every", refit_every, 1)
        if self.refit_every > 1 and optimizer != "lbfgs":
            raise ModelError(f"refit_every={refit_every} needs optimizer='lbfgs' (the direct fit it updates)")
        #: Fits since the hyperparameters were last optimised (`refit_every`).
        self._updates = 0
        self._X: np.ndarray | None = None
        self.last_loss: float = math.nan
        self.last_jitter: float | None = None
        self.last_path: str | None = None
        self._model: _ExactGP | _Posterior | None = None
        self._d: int | None = None
        self._theta: np.ndarray | None = None
        self._fits = 0
        self._fitted_n = -10
        #: Marginal-likelihood evaluations (loss and gradient) of the latest fit.
        self.last_evaluations = 0

    def options(self) -> dict[str, object]:
        if self.optimizer == "adam":
            return {"seed": self.seed, "optimizer": "adam", "iterations": self.iterations,
                    "learning_rate": self.learning_rate}  # fmt: skip
        options: dict[str, object] = {"seed": self.seed, "optimizer": "lbfgs", "max_iterations": self.max_iterations,
                                      "restart_every": self.restart_every}  # fmt: skip
        if self.refit_every != 1:  # recorded only where it is not today's fit at every sample
            options["refit_every"] = self.refit_every
        return options

    def fit(self, X: np.ndarray, y: np.ndarray) -> None:
        """Fit to (n, d) float64 inputs (paper units) and (n,) float64 raw targets, n >= 1."""
        X, y = as_training_data(X, y)
        if self._update(X, y):
            return
        self._fits += 1
        self._updates = 0
        self._X = X.copy() if self.refit_every > 1 else None
        if self.optimizer == "lbfgs":
            try:
                self._fit_direct(X, y)
                return
            except NotPSDError:
                self._theta = None  # the reference path below takes this step; restart cold next time
        self._fit_reference(X, y)

    def _update(self, X: np.ndarray, y: np.ndarray) -> bool:
        """With ``refit_every`` K > 1: where the data is the last fit's plus one sample and
        fewer than K - 1 fits have passed since the hyperparameters were optimised, keep
        them and grow the posterior by that sample (`_Posterior.extended`); True if done."""
        previous = self._X
        if (
            self.refit_every == 1
            or self._updates + 1 >= self.refit_every
            or not isinstance(self._model, _Posterior)
            or previous is None
            or X.shape != (previous.shape[0] + 1, previous.shape[1])
            or not np.array_equal(X[:-1], previous)
        ):
            return False
        grown = self._model.extended(X[-1], float(y[-1]))
        if grown is None:
            return False
        self._model, self._X = grown, X.copy()
        self._updates += 1
        self._fitted_n = X.shape[0]
        self.last_evaluations, self.last_path, self.last_jitter = 0, "update", None
        return True

    def condition(self, X: np.ndarray, y: np.ndarray) -> bool:
        """Add (k, d) inputs and (k,) targets to the posterior at the fitted
        hyperparameters (see `Model.condition`): exact, the Cholesky factor grown by one row
        per point (`_Posterior.extended`). The variance it gives does not depend on ``y``;
        with ``y`` the model's own mean there, the mean stays as it was.

        False (the model unchanged) for the paper's Adam schedule, which rebuilds the GP
        at every fit, and where a point would make the kernel matrix singular.
        """
        if not isinstance(self._model, _Posterior) or self._d is None:
            return False
        X = as_inputs(X, "conditioning", self._d)
        y = np.asarray(y, dtype=np.float64)
        if y.shape != (X.shape[0],) or not np.all(np.isfinite(y)):
            raise ModelError(f"conditioning targets must be {X.shape[0]} finite numbers, got shape {y.shape}")
        grown: _Posterior | None = self._model
        for point, target in zip(X, y, strict=True):
            grown = grown.extended(point, float(target))
            if grown is None:
                return False
        self._model = grown
        # The data is no longer one the optimiser fitted: the next `fit` optimises anew.
        self._X = None
        self.last_path = "update"
        self.last_evaluations = 0
        return True

    def _fit_direct(self, X: np.ndarray, y: np.ndarray) -> None:
        objective = _Objective(X, y)
        cold = np.zeros(3 + X.shape[1])
        incremental = 0 <= X.shape[0] - self._fitted_n <= 2  # a run adds one sample per fit
        warm = (
            self._theta
            if incremental and self._theta is not None and self._theta.shape == cold.shape
            else None
        )
        candidates: list[tuple[float, str, np.ndarray]] = []

        def attempt(start: np.ndarray, path: str) -> float:
            """Optimise from ``start``; returns the loss at the start (inf if unusable)."""
            try:
                theta, loss, at_start = _lbfgs(objective, start, self.max_iterations)
            except NotPSDError:
                return math.inf
            candidates.append((loss, path, theta))
            return at_start

        warm_start_loss = attempt(warm, "warm") if warm is not None else math.inf
        restart = (
            not candidates
            or self._fits % self.restart_every == 0
            or objective.loss_or_inf(cold) < warm_start_loss  # the data moved away from the warm start
        )
        if restart:
            attempt(cold, "cold")
        if not candidates:
            raise NotPSDError("no start gave a finite marginal likelihood")
        loss, path, theta = min(candidates, key=lambda c: c[0])
        self._model, self._d = _Posterior(X, theta, objective), X.shape[1]
        self._theta, self._fitted_n = theta, X.shape[0]
        self.last_evaluations = objective.evaluations
        self.last_loss, self.last_jitter, self.last_path = loss, None, path

    def hyperparameters(self) -> dict[str, object]:
        """The fitted mean, outputscale, length scales and noise variance (after `fit`)."""
        if self._model is None or self._d is None:
            raise ModelError("hyperparameters asked for before fit")
        if isinstance(self._model, _Posterior):
            mean, outputscale, lengthscales, noise = _Objective.unpack(self._theta, self._d)
            return {
                "mean": mean,
                "outputscale": outputscale,
                "lengthscales": lengthscales.tolist(),
                "noise": noise,
            }
        model = self._model
        return {
            "mean": float(model.mean_module.constant.detach()),
            "outputscale": float(model.covar_module.outputscale.detach()),
            "lengthscales": model.covar_module.base_kernel.lengthscale.detach().numpy().ravel().tolist(),
            "noise": float(model.likelihood.noise.detach()),
        }

    def prior_variance(self) -> float | None:
        """The fitted outputscale: the squared-exponential kernel's variance at zero
        distance, which bounds `predict`'s variance (None before `fit`)."""
        if self._model is None:
            return None
        return float(self.hyperparameters()["outputscale"])  # type: ignore[arg-type]

    def _fit_reference(self, X: np.ndarray, y: np.ndarray) -> None:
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
            self.last_loss, self.last_jitter, self.last_path = loss, jitter, "adam"
            self.last_evaluations = self.iterations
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

    def work_flop(self, n_train: int, n_predict: int) -> float | None:
        """FLOP of the latest fit and one prediction, by the usual dense-algebra counts.

        Per evaluation of the marginal likelihood and its gradient on n points in d
        dimensions: the kernel (about (2 d + 20) n² with the exponential), its Cholesky
        factor (n³ / 3), the inverse the gradient needs (2 n³ / 3) and the gradient's
        element-wise products ((2 d + 6) n²). The posterior factors once more (n³ / 3).
        A prediction at m points: the cross-kernel ((2 d + 20) m n), the mean (2 m n)
        and the triangular solve for the variance (m n²). Golub and Van Loan, "Matrix
        Computations" (4th ed., 2013), for the factorisation and solve counts.
        """
        if self._d is None:
            return None
        n, m, d = float(n_train), float(n_predict), float(self._d)
        evaluation = n**3 + (4 * d + 26) * n**2
        fit = self.last_evaluations * evaluation + n**3 / 3
        if self.last_path == "update":  # one kernel row, its triangular solve, the weights' two
            fit = (2 * d + 20) * n + 3 * n**2
        predict = (2 * d + 22) * m * n + m * n**2
        return fit + predict

    def predict_covariance(self, X: np.ndarray) -> np.ndarray:
        """The exact joint posterior covariance of the latent function at (m, d) inputs:
        (m, m) float64, symmetric, its diagonal the variance of `predict` (see
        `Model.predict_covariance`)."""
        if self._model is None or self._d is None:
            raise ModelError("predict_covariance called before fit")
        X = as_inputs(X, "prediction", self._d)
        if X.shape[0] == 0:
            return np.zeros((0, 0))
        if isinstance(self._model, _Posterior):
            return self._model.covariance(X)
        with torch.no_grad(), _numerics(self.last_jitter):
            posterior = self._model(torch.from_numpy(X))
            covariance = posterior.covariance_matrix.to(torch.float64)
            variance = posterior.variance.clamp_min(0.0).to(torch.float64)
        return _symmetric_with_diagonal(covariance, variance)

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
        if isinstance(self._model, _Posterior):
            return self._model(X)
        test_x = torch.from_numpy(X)
        with torch.no_grad(), _numerics(self.last_jitter):
            posterior = self._model(test_x)  # latent f, not likelihood(f): no noise
            mean = posterior.mean.numpy().astype(np.float64, copy=True)
            variance = posterior.variance.clamp_min(0.0).numpy().astype(np.float64, copy=True)
        return mean, variance
