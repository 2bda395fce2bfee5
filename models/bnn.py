"""Monte Carlo dropout "Bayesian" neural network oracle, as in the paper (deepxde-style).

An MLP d -> 50 -> 50 -> 50 -> 1 with sigmoid activations, Glorot-uniform weights, zero
biases and dropout (rate 0.01) after every hidden activation, trained full-batch by Adam
on the objective

    MSE(y_hat, y) + l2 * (sum of squared weights)        (biases are not penalised,
                                                          the Keras/deepxde convention)

The predictive mean and variance are those of ``mc_samples`` forward passes with dropout
left on.

Choices made here, where the paper leaves them open:

* Warm start: the weights carry over from one `fit` call to the next (paper-faithful),
  but each `fit` starts a *fresh* Adam state (moments and step count), as deepxde does
  when a model is compiled again for new data. With ``warm_start=False`` every `fit`
  starts again from the seed's initial weights.
* Targets and inputs are used as given, not standardised (the paper's code did not, and
  the paper's surfaces have O(1) values that this schedule learns as they are).
* Arithmetic is float32 inside (speed; the data are O(1)); the boundary is float64.
* Randomness comes only from private `torch.Generator` objects derived from ``seed``:
  one for the initial weights and the training dropout masks, one (re-seeded at every
  `predict`) for the Monte Carlo masks. `predict` is therefore a pure function of the
  current weights and does not perturb later training. torch's global RNG is never used.

Speed. The paper spends 10,000 Adam steps per sample, so the training loop dominates a
campaign's cost. For a network this small, per-operation overhead rather than arithmetic
sets the pace, so the loop avoids autograd and `torch.optim`: the gradient of the
objective is written out by hand (back-propagation through four affine layers, checked
against autograd in the tests) and Adam is applied to one flat parameter vector with the
same update rule as `torch.optim.Adam`. Dropout masks are drawn as the gaps between
dropped units, which are geometric with parameter p: the same Bernoulli(p) process as
comparing uniforms with p, but about 1/p times fewer random numbers. Together these made
a step about 3-4x cheaper than the autograd + `torch.optim.Adam` equivalent (220 points,
CPU), and the Monte Carlo prediction about 7x cheaper than dense masks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from models.base import Model, ModelError, as_inputs, as_training_data, check_int, check_real

__all__ = ["BNNModel"]

_DTYPE = torch.float32

#: Adam's constants (torch / TF defaults).
_BETA1, _BETA2, _EPS = 0.9, 0.999, 1e-8

#: Monte Carlo passes are evaluated in chunks holding about this many hidden activations
#: per layer (16 MiB in float32), so 1000 passes over a large grid stay small in memory.
_CHUNK_ELEMENTS = 1 << 22


# -- validation --------------------------------------------------------------------------


def _check_hidden(hidden: object) -> tuple[int, ...]:
    """Hidden layer widths from a sequence of ints or a command-line string "50,50,50"."""
    message = f"hidden must be a non-empty sequence of layer widths >= 1 (e.g. (50, 50, 50)), got {hidden!r}"
    if isinstance(hidden, str):
        try:
            hidden = tuple(int(part) for part in hidden.split(","))
        except ValueError:
            raise ModelError(message) from None
    if not isinstance(hidden, Sequence) or isinstance(hidden, bytes) or len(hidden) == 0:
        raise ModelError(message)
    return tuple(check_int("hidden layer width", width, 1) for width in hidden)


# -- numerics ----------------------------------------------------------------------------


class _Layout:
    """Where each layer's weight (out, in) and bias (out,) live in one flat vector.

    All weights come first, so the L2 term touches exactly ``flat[:n_weights]``.
    """

    def __init__(self, sizes: tuple[int, ...]) -> None:
        self.sizes = sizes
        self.weight_shapes = [
            (fan_out, fan_in) for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True)
        ]
        self.n_weights = sum(fan_out * fan_in for fan_out, fan_in in self.weight_shapes)
        self.size = self.n_weights + sum(sizes[1:])

    def split(self, flat: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Views of `flat` (size,) as per-layer weights (out, in) and biases (out,)."""
        weights, biases, offset = [], [], 0
        for fan_out, fan_in in self.weight_shapes:
            weights.append(flat[offset : offset + fan_out * fan_in].view(fan_out, fan_in))
            offset += fan_out * fan_in
        for fan_out, _ in self.weight_shapes:
            biases.append(flat[offset : offset + fan_out])
            offset += fan_out
        return weights, biases


def _drop_positions(count: int, p: float, generator: torch.Generator) -> torch.Tensor:
    """Indices in [0, count) of units dropped independently with probability p (int64).

    The gaps between successive dropped units of a Bernoulli(p) sequence are i.i.d.
    Geometric(p) on {1, 2, ...}, so drawing the gaps is exact and needs about count * p
    random numbers instead of count.
    """
    expected = count * p
    # Enough gaps to cover `count` units except with negligible probability; the loop
    # below tops up in that case, so the result is exact either way.
    batch = int(expected + 8.0 * math.sqrt(expected) + 16)
    # float64 holds the integer running sums exactly (up to 2^53).
    ends = torch.empty(batch, dtype=torch.float64).geometric_(p, generator=generator).cumsum_(0)
    while ends[-1] <= count:
        more = torch.empty(batch, dtype=torch.float64).geometric_(p, generator=generator).cumsum_(0)
        ends = torch.cat([ends, more.add_(ends[-1])])
    # ends are 1-based positions of the dropped units.
    kept = int(torch.searchsorted(ends, float(count), right=True))
    return ends[:kept].to(torch.int64).sub_(1)


class _MaskStream:
    """Inverted-dropout masks for successive training steps (kept: 1/(1-p), dropped: 0).

    Masks are drawn for a block of steps at once, as one long Bernoulli(p) process over all
    the block's units (exact, by `_drop_positions`), so that a step costs a few views
    instead of a dozen small random-number kernels. `next` gives one (n, width) mask per
    hidden layer.
    """

    #: About this many mask entries per block (8 MiB of float32).
    BLOCK_ELEMENTS = 1 << 21

    def __init__(self, n: int, widths: tuple[int, ...], p: float, generator: torch.Generator) -> None:
        self.n, self.widths, self.p, self.generator = n, widths, p, generator
        self.per_step = n * sum(widths)
        self.block = max(1, self.BLOCK_ELEMENTS // self.per_step)
        self.offsets = np.cumsum([0, *(n * w for w in widths)]).tolist()
        self._layers: list[torch.Tensor] = []
        self._used = self.block

    def _refill(self) -> None:
        total = self.block * self.per_step
        keep = torch.full((total,), 1.0 / (1.0 - self.p), dtype=_DTYPE)
        keep.index_fill_(0, _drop_positions(total, self.p, self.generator), 0.0)
        rows = keep.view(self.block, self.per_step)
        self._layers = [
            rows[:, start:stop].view(self.block, self.n, width)
            for start, stop, width in zip(self.offsets[:-1], self.offsets[1:], self.widths, strict=True)
        ]
        self._used = 0

    def next(self) -> list[torch.Tensor]:
        if self._used == self.block:
            self._refill()
        step = self._used
        self._used += 1
        return [layer[step] for layer in self._layers]


def _remaining_layers(
    h: torch.Tensor,
    weights: list[torch.Tensor],
    biases: list[torch.Tensor],
    p: float,
    generator: torch.Generator | None,
) -> torch.Tensor:
    """Layers after the first, on hidden activations h (..., m, width); returns (..., m, 1).

    With p > 0, each layer's input units are zeroed independently with probability p (in
    place: h must be owned by the caller); the 1/(1-p) rescaling must be in `weights`.
    """
    last = len(weights) - 1
    for layer, (weight, bias) in enumerate(zip(weights, biases, strict=True)):
        if p > 0.0:
            assert generator is not None
            h.view(-1).index_fill_(0, _drop_positions(h.numel(), p, generator), 0.0)
        h = torch.matmul(h, weight.t()).add_(bias)
        if layer < last:
            h.sigmoid_()
    return h


def _objective_gradient(
    weights: list[torch.Tensor],
    biases: list[torch.Tensor],
    x: torch.Tensor,
    target: torch.Tensor,
    masks: list[torch.Tensor] | None,
    grad_weights: list[torch.Tensor],
    grad_biases: list[torch.Tensor],
) -> torch.Tensor:
    """Gradient of the MSE term for one full batch, written into the grad views.

    x is (n, d), target (n, 1); masks are per hidden layer (n, width) or None. Returns the
    (n, 1) residuals y_hat - y. The L2 term's gradient is added by the caller.
    """
    n = x.shape[0]
    layers = len(weights)
    inputs = [x]  # the input of each layer (after dropout)
    sigmoids = []  # each hidden layer's sigmoid output (before dropout)
    h = x
    for layer in range(layers - 1):
        s = torch.addmm(biases[layer], h, weights[layer].t()).sigmoid_()
        sigmoids.append(s)
        h = s * masks[layer] if masks is not None else s
        inputs.append(h)
    residual = torch.addmm(biases[-1], h, weights[-1].t()).sub_(target)
    # d MSE / d y_hat, then back through each layer: dW = delta^T h_in, db = sum(delta),
    # and for the layer below: delta = (delta W) * mask * s * (1 - s).
    delta = residual * (2.0 / n)
    for layer in range(layers - 1, -1, -1):
        torch.mm(delta.t(), inputs[layer], out=grad_weights[layer])
        torch.sum(delta, dim=0, out=grad_biases[layer])
        if layer == 0:
            break
        back = delta @ weights[layer]
        if masks is not None:
            back.mul_(masks[layer - 1])
        delta = torch.ops.aten.sigmoid_backward(back, sigmoids[layer - 1])  # back * s * (1 - s)
    return residual


#: torch's fused Adam kernel (the one behind ``torch.optim.Adam(fused=True)``), one kernel
#: per step instead of seven; absent from older torch builds, where the loop below is used.
_FUSED_ADAM = getattr(torch, "_fused_adam_", None)


class _Adam:
    """Adam on one flat parameter vector, the same update as `torch.optim.Adam`."""

    def __init__(self, params: torch.Tensor, learning_rate: float, *, fused: bool = True) -> None:
        self.params = params
        self.learning_rate = learning_rate
        self.exp_avg = torch.zeros_like(params)
        self.exp_avg_sq = torch.zeros_like(params)
        self.steps = 0
        self.fused = fused and _FUSED_ADAM is not None
        self._step_count = torch.zeros((), dtype=torch.float32)

    def step(self, grad: torch.Tensor) -> None:
        if self.fused:
            self.steps += 1
            self._step_count.add_(1.0)
            _FUSED_ADAM(
                [self.params], [grad], [self.exp_avg], [self.exp_avg_sq], [], [self._step_count],
                lr=self.learning_rate, beta1=_BETA1, beta2=_BETA2, weight_decay=0.0, eps=_EPS,
                amsgrad=False, maximize=False,
            )  # fmt: skip
            return
        self.steps += 1
        bias1 = 1.0 - _BETA1**self.steps
        bias2 = 1.0 - _BETA2**self.steps
        self.exp_avg.lerp_(grad, 1.0 - _BETA1)
        self.exp_avg_sq.mul_(_BETA2).addcmul_(grad, grad, value=1.0 - _BETA2)
        denom = self.exp_avg_sq.sqrt().div_(math.sqrt(bias2)).add_(_EPS)
        self.params.addcdiv_(self.exp_avg, denom, value=-self.learning_rate / bias1)


# -- the model ---------------------------------------------------------------------------


class BNNModel(Model):
    """MC-dropout MLP regression, trained ``iterations`` Adam steps per `fit` call.

    Inputs are (n, d) positions in the paper's units (roughly [-3, 3]); targets are raw
    (n,) field values. With ``warm_start`` each `fit` continues from the previous weights
    with a fresh Adam state (see the module docstring). After `fit`, ``last_loss`` is the objective at the last step: the
    training MSE under that step's dropout masks plus the L2 term at the final weights.
    """

    name = "bnn"

    def __init__(
        self,
        *,
        seed: int = 0,
        iterations: int = 10_000,
        learning_rate: float = 1e-3,
        hidden: Sequence[int] | str = (50, 50, 50),
        dropout: float = 0.01,
        l2: float = 1e-5,
        mc_samples: int = 1000,
        warm_start: bool = True,
    ) -> None:
        self.seed = check_int("seed", seed, 0)
        self.iterations = check_int("iterations", iterations, 1)
        self.learning_rate = check_real(
            "learning_rate", learning_rate, low=0, high=math.inf, low_open=True, high_open=True
        )
        self.hidden = _check_hidden(hidden)
        self.dropout = check_real("dropout", dropout, low=0, high=1, low_open=False, high_open=True)
        self.l2 = check_real("l2", l2, low=0, high=math.inf, low_open=False, high_open=True)
        # Two passes are the fewest that give a sample variance at all.
        self.mc_samples = check_int("mc_samples", mc_samples, 2)
        if not isinstance(warm_start, (bool, np.bool_)):
            raise ModelError(f"warm_start must be True or False, got {warm_start!r}")
        self.warm_start = bool(warm_start)

        # Independent, well-mixed streams for training and prediction from one seed.
        train_seed, predict_seed = np.random.SeedSequence(self.seed).generate_state(2, dtype=np.uint64)
        self._train_seed = int(train_seed)
        self._predict_seed = int(predict_seed)
        self._generator = torch.Generator().manual_seed(self._train_seed)
        self._layout: _Layout | None = None
        self._params: torch.Tensor | None = None  # flat float32, see _Layout
        self.last_loss: float = math.nan

    def options(self) -> dict[str, object]:
        return {
            "seed": self.seed,
            "iterations": self.iterations,
            "learning_rate": self.learning_rate,
            "hidden": self.hidden,
            "dropout": self.dropout,
            "l2": self.l2,
            "mc_samples": self.mc_samples,
            "warm_start": self.warm_start,
        }

    def _initialise(self, d: int) -> None:
        """Glorot-uniform weights and zero biases for d inputs, from the seed's stream start."""
        self._generator.manual_seed(self._train_seed)
        self._layout = _Layout((d, *self.hidden, 1))
        self._params = torch.zeros(self._layout.size, dtype=_DTYPE)
        weights, _ = self._layout.split(self._params)
        for weight in weights:  # (out, in): fan_in = in, fan_out = out
            torch.nn.init.xavier_uniform_(weight, generator=self._generator)

    def fit(self, X: np.ndarray, y: np.ndarray) -> None:
        """Train ``iterations`` full-batch Adam steps on (n, d) inputs and (n,) targets, n >= 1."""
        X, y = as_training_data(X, y)
        d = X.shape[1]
        if not self.warm_start or self._layout is None:
            self._initialise(d)
        elif d != self._layout.sizes[0]:
            raise ModelError(
                f"warm-started fit got d = {d} input columns, but the network was built for "
                f"d = {self._layout.sizes[0]}"
            )
        layout, params = self._layout, self._params
        assert layout is not None and params is not None
        x = torch.from_numpy(X).to(_DTYPE)
        target = torch.from_numpy(y).to(_DTYPE).unsqueeze(1)
        n = x.shape[0]

        weights, biases = layout.split(params)
        grad = torch.zeros_like(params)
        grad_weights, grad_biases = layout.split(grad)
        weight_params, weight_grad = params[: layout.n_weights], grad[: layout.n_weights]
        optimizer = _Adam(params, self.learning_rate)
        p, widths, generator = self.dropout, self.hidden, self._generator
        masks_stream = _MaskStream(n, widths, p, generator) if p > 0.0 else None
        residual = torch.zeros(())
        # Lean loop: every gradient entry is overwritten each step (no zeroing needed),
        # and nothing leaves torch until the loop ends.
        with torch.no_grad():
            for _ in range(self.iterations):
                masks = masks_stream.next() if masks_stream is not None else None
                residual = _objective_gradient(weights, biases, x, target, masks, grad_weights, grad_biases)
                weight_grad.add_(weight_params, alpha=2.0 * self.l2)  # d/dw of l2 * sum(w^2)
                optimizer.step(grad)
            loss = float(residual.square().mean()) + self.l2 * float(weight_params.square().sum())
        if not math.isfinite(loss) or not bool(torch.isfinite(params).all()):
            self._layout, self._params = None, None  # never predict from diverged weights
            raise ModelError(
                f"BNN training diverged (loss {loss}); try a learning_rate smaller than {self.learning_rate:g}"
            )
        self.last_loss = loss

    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """MC-dropout mean and variance at (m, d) inputs: two (m,) float64 arrays.

        The variance is the population variance (ddof 0) of the ``mc_samples`` outputs,
        i.e. of the latent function under dropout; no noise term is added. The same
        weights and inputs always give the same result (the MC stream restarts per call).
        """
        if self._layout is None or self._params is None:
            raise ModelError("predict called before fit")
        X = as_inputs(X, "prediction", self._layout.sizes[0])
        m = X.shape[0]
        if m == 0:
            return np.zeros(0), np.zeros(0)
        weights, biases = self._layout.split(self._params)
        x = torch.from_numpy(X).to(_DTYPE)
        p = self.dropout
        with torch.no_grad():
            # The first layer sees the same inputs in every pass: compute it once.
            first = torch.addmm(biases[0], x, weights[0].t()).sigmoid_()
            if p == 0.0:
                # Without dropout every pass is the same: one pass, zero variance.
                mean = _remaining_layers(first, weights[1:], biases[1:], 0.0, None).squeeze(1)
                return mean.numpy().astype(np.float64), np.zeros(m)
            # Dropping units by zeroing them and folding the 1/(1-p) rescaling into the
            # next layer's weights is inverted dropout without a dense mask multiply.
            scaled = [weight * (1.0 / (1.0 - p)) for weight in weights[1:]]
            generator = torch.Generator().manual_seed(self._predict_seed)
            outputs = torch.empty(self.mc_samples, m, dtype=_DTYPE)
            chunk = max(1, _CHUNK_ELEMENTS // (m * max(self.hidden)))
            for start in range(0, self.mc_samples, chunk):
                passes = min(chunk, self.mc_samples - start)
                h = first.expand(passes, m, -1).clone()  # (passes, m, width): masks differ per pass
                outputs[start : start + passes] = _remaining_layers(
                    h, scaled, biases[1:], p, generator
                ).squeeze(2)
        samples = outputs.numpy().astype(np.float64)
        return samples.mean(axis=0), samples.var(axis=0)
