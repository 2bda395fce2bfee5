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
* Training and prediction run in the numerical mode of `models.numerics`: by default on
  one torch thread, with kernels that round alike on every x86-64 CPU, so that a seed gives
  the same bits on every machine (float32 rounding differences grow over 10,000 steps).

Speed. The paper spends 10,000 Adam steps per sample, so the training loop dominates a
campaign's cost. For a network this small, per-operation overhead rather than arithmetic
sets the pace, so the loop avoids autograd and `torch.optim` and keeps the number of
kernels per step small (about 23):

* the gradient is written out by hand (checked against autograd in the tests), in
  preallocated buffers, with activations unit-major (units, n): at these sizes an
  (out, in) x (in, n) product is faster than the (n, in) x (in, out) one;
* each layer's parameters are one [W | b] block and its input carries a constant row, so
  one product gives a layer's output and one its weight and bias gradients (no bias adds
  or sums), and the scalars of inverted dropout and of the MSE go into the products'
  alpha instead of onto arrays;
* dropped units are drawn as the gaps between them, which are geometric with parameter
  p (the same Bernoulli(p) process as comparing uniforms with p, with about 1/p times
  fewer random numbers), for many steps at once, and zeroed in place by index;
* Adam runs on one flat parameter vector in torch's fused kernel, with the same update
  rule as `torch.optim.Adam`.

A step is about 6-7x cheaper than the eager autograd + `torch.optim.Adam` + `nn.Dropout`
loop (220 points, one CPU thread). The Monte Carlo passes run side by side as columns of
the same unit-major products, with the first layer computed once.

Several networks side by side. `BNNModel.fit_together` trains S networks of one layout
and schedule, each on its own data of one size, in one loop of batched products (one
matrix per network in each), so the per-kernel overhead is paid once for all of them;
campaigns use it for their trials in lockstep (`rover_sim.episode.lockstep`). Each network's
numbers are exactly those of its own `fit` (see `_Backprop`); a lone `fit` is the same
loop with S = 1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from models import numerics
from models.base import Model, ModelError, as_inputs, as_training_data, check_int, check_real

__all__ = ["BNNModel"]

_DTYPE = torch.float32

#: Adam's constants (torch / TF defaults).
_BETA1, _BETA2, _EPS = 0.9, 0.999, 1e-8

#: Monte Carlo passes are evaluated in blocks holding about this many hidden activations
#: per layer (4 MiB in float32), so that 1000 passes over a large grid stay small in
#: memory while each product is still large.
_CHUNK_ELEMENTS = 1 << 20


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
    """Where each layer's parameters live in one flat vector.

    Layer l owns one contiguous (out, in + 1) block ``[W | b]``: its weight (out, in) and
    bias (out,) side by side, so that one matrix product gives a layer's output, and one
    its weight and bias gradients, when the layer's input carries a constant extra row.
    """

    def __init__(self, sizes: tuple[int, ...]) -> None:
        self.sizes = sizes
        self.block_shapes = [
            (fan_out, fan_in + 1) for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True)
        ]
        self.size = sum(rows * columns for rows, columns in self.block_shapes)

    def blocks(self, flat: torch.Tensor) -> list[torch.Tensor]:
        """Views of `flat` (size,) as each layer's (out, in + 1) block [W | b]."""
        return [block[0] for block in self.batched_blocks(flat.view(1, self.size))]

    def batched_blocks(self, stacked: torch.Tensor) -> list[torch.Tensor]:
        """Views of `stacked` (S, size), S networks' flat vectors, as (S, out, in + 1) blocks."""
        views, offset = [], 0
        for rows, columns in self.block_shapes:
            views.append(stacked[:, offset : offset + rows * columns].view(-1, rows, columns))
            offset += rows * columns
        return views

    def split(self, flat: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Views of `flat` as per-layer weights (out, in) and biases (out,)."""
        blocks = self.blocks(flat)
        return [block[:, :-1] for block in blocks], [block[:, -1] for block in blocks]

    def weight_indicator(self) -> torch.Tensor:
        """(size,) float: 1 where `flat` holds a weight, 0 where it holds a bias."""
        indicator = torch.ones(self.size, dtype=_DTYPE)
        for block in self.blocks(indicator):
            block[:, -1] = 0.0
        return indicator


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


class _DropStream:
    """Which hidden units each training step drops, for S networks trained side by side.

    Per step, one index tensor per hidden layer, holding flat indices into that layer's
    stored (S, width + 1, n) input buffer (`_Backprop`): network s's unit u of sample i is
    at s * (width + 1) * n + u * n + i. With S = 1 these are plain indices into the
    layer's (width, n) unit-major activations.

    Each network draws from its own generator, exactly as it would alone: one long
    Bernoulli(p) process over a block of steps' units at a time (`_drop_positions`), cut
    into per-step, per-layer pieces with a few whole-block operations, so that a step
    costs a tuple lookup instead of a dozen small random-number kernels. The networks'
    pieces of each (step, layer) are then joined, so a step zeroes each layer in one call.
    """

    #: About this many units per block (the index arrays hold about p times as many), and
    #: at most this many steps (each step's pieces are views made at the refill, so a tiny
    #: network must not make millions of them at once).
    BLOCK_ELEMENTS = 1 << 21
    BLOCK_STEPS = 256

    def __init__(
        self,
        n: int,
        widths: tuple[int, ...],
        p: float,
        generators: torch.Generator | Sequence[torch.Generator],
    ) -> None:
        self.widths, self.p = widths, p
        self.generators = [generators] if isinstance(generators, torch.Generator) else list(generators)
        self.per_step = n * sum(widths)
        self.block = max(1, min(self.BLOCK_ELEMENTS // self.per_step, self.BLOCK_STEPS))
        # Where each (step, layer) segment of the block's units starts, in order.
        within = torch.tensor(np.cumsum([0, *(n * w for w in widths[:-1])]), dtype=torch.int64)
        steps = torch.arange(self.block, dtype=torch.int64) * self.per_step
        self._starts = (steps[:, None] + within[None, :]).reshape(-1)
        self._bounds = torch.cat([self._starts, torch.tensor([self.block * self.per_step])])
        # Where network s's part of each segment's layer buffer starts.
        strides = torch.tensor([(w + 1) * n for w in widths], dtype=torch.int64).repeat(self.block)
        self._network_offsets = [strides * s for s in range(len(self.generators))]
        self._steps: list[tuple[torch.Tensor, ...]] = []
        self._used = 0

    def _refill(self) -> None:
        segments, indices, counts = [], [], []
        for generator, offsets in zip(self.generators, self._network_offsets, strict=True):
            positions = _drop_positions(self.block * self.per_step, self.p, generator)
            network_counts = torch.searchsorted(positions, self._bounds).diff()
            segment = torch.repeat_interleave(torch.arange(len(network_counts)), network_counts)
            indices.append(positions - self._starts[segment] + offsets[segment])
            segments.append(segment)
            counts.append(network_counts)
        if len(indices) == 1:
            joined, total = indices[0], counts[0]
        else:
            # Join the networks' pieces of each segment, network 0's first: network s's
            # element i of segment k moves by (where segment k starts in the joined array)
            # + (what networks before s put there) - (where segment k starts in its own).
            per_network = torch.stack(counts)  # (S, segments)
            total = per_network.sum(dim=0)
            shift = (
                (total.cumsum(0) - total)[None, :]
                + (per_network.cumsum(0) - per_network)
                - (per_network.cumsum(1) - per_network)
            )
            joined = torch.empty(int(total.sum()), dtype=torch.int64)
            for row, (segment, own) in enumerate(zip(segments, indices, strict=True)):
                joined[torch.arange(len(own)) + shift[row, segment]] = own
        pieces = torch.split(joined, total.tolist())
        layers = len(self.widths)
        self._steps = [tuple(pieces[s * layers : (s + 1) * layers]) for s in range(self.block)]
        self._used = 0

    def next(self) -> tuple[torch.Tensor, ...]:
        if self._used == len(self._steps):
            self._refill()
        step = self._steps[self._used]
        self._used += 1
        return step


def _with_bias_row(
    width: int, columns: int, value: float, units: torch.Tensor | None = None, *, networks: int | None = None
) -> torch.Tensor:
    """A (width + 1, columns) layer input whose last row is the constant `value`, or
    (networks, width + 1, columns), one such input per network.

    The first `width` rows hold a copy of `units` ((width, columns), or one per network)
    if given; otherwise they are left for the caller to write.
    """
    shape = (width + 1, columns) if networks is None else (networks, width + 1, columns)
    stored = torch.empty(shape, dtype=_DTYPE)
    if units is not None:
        stored[..., :-1, :] = units
    stored[..., -1, :] = value
    return stored


class _Backprop:
    """The MSE term's gradient for one full batch, by hand, in preallocated buffers, for
    S networks of one layout trained side by side (S >= 1) on S data sets of one size n.

    Activations are unit-major, (S, units, n): a layer is then one batch of
    (out, in + 1) x (in + 1, n) products, which is faster than (n, in) x (in, out) at these
    sizes. Each layer's input carries one extra constant row that multiplies the bias
    column of its block, so a single product also gives the weight and bias gradients.
    Every product writes into a contiguous (S, rows, columns) buffer, the layout that
    torch's batched kernel takes whole (it splits a strided output into one call per
    network); the layer's gradient stays in such a buffer, `grads`, for the optimiser.

    Side by side, each network's numbers are those it gets alone: every product is one
    matrix per network, and every elementwise kernel walks each network's slab as a row of
    its own (the slabs are not contiguous with each other, or are separate tensors), so
    no network's values pass through another's vector-loop tail. With one torch thread
    this makes a network's training bitwise independent of its companions (tested).

    Dropout. A hidden layer stores g = keep * sigmoid(z) with a 0/1 keep mask, made by
    zeroing the step's dropped units in place; the inverted dropout scale c = 1/(1-p) is
    applied as the alpha of the next product (the constant row is 1/c, so the bias is not
    scaled). Since keep * s * (1 - s) = g * (1 - g) for a 0/1 mask, the backward pass needs
    only g: delta_below = c * sigmoid_backward(W^T delta, g). The factors c and 2/n are
    carried as scalars into the products' alpha, not applied to arrays.
    """

    def __init__(
        self, layout: _Layout, params: torch.Tensor, x: torch.Tensor, target: torch.Tensor, p: float
    ) -> None:
        """`params` is (S, size) (or (size,) for S = 1), `x` is (S, n, d) (or (n, d)) and
        `target` (S, n) (or (n,))."""
        x = x.unsqueeze(0) if x.dim() == 2 else x
        count, n, d = x.shape
        self.n = n
        scale = 1.0 / (1.0 - p)
        self.blocks = layout.batched_blocks(params.view(count, layout.size))
        #: Each layer's gradient of the MSE term, (S, out, in + 1) like its block [W | b].
        self.grads = [
            torch.zeros(count, rows, columns, dtype=_DTYPE) for rows, columns in layout.block_shapes
        ]
        # The transposed weights W^T (in, out) of every layer after the first, as views.
        self.weights_t = [block[:, :, :-1].transpose(1, 2) for block in self.blocks[1:]]
        stored = [
            _with_bias_row(d, n, 1.0, x.transpose(1, 2), networks=count),
            *(_with_bias_row(width, n, 1.0 / scale, networks=count) for width in layout.sizes[1:-1]),
        ]
        self.inputs = stored  # each layer's stored input, (S, in + 1, n)
        # Transposed views for the weight gradients; the network's input never changes, so
        # its transpose is made contiguous once (a plain product is faster than a transposed one).
        self.inputs_t = [stored[0].transpose(1, 2).contiguous(), *(h.transpose(1, 2) for h in stored[1:])]
        self.units = [hidden[:, :-1] for hidden in stored[1:]]  # the g rows each hidden layer writes
        self.flat_inputs = [hidden.view(-1) for hidden in stored[1:]]  # what the drops index
        self.sums = [torch.empty(count, width, n, dtype=_DTYPE) for width in layout.sizes[1:-1]]  # z
        self.alphas = [1.0] + [scale] * (len(stored) - 1)  # true input = alpha * stored input
        self.target = target.reshape(count, 1, n)
        self.residual = torch.empty(count, 1, n, dtype=_DTYPE)

    def __call__(self, drops: Sequence[torch.Tensor] | None) -> torch.Tensor:
        """Write the MSE term's gradient into `grads`; returns the (S, 1, n) residuals y_hat - y.

        `drops` holds each hidden layer's dropped units (flat indices into its stored
        input, as from `_DropStream`), or is None for no dropout.
        """
        blocks, inputs, alphas = self.blocks, self.inputs, self.alphas
        for layer, units in enumerate(self.units):
            z = self.sums[layer]
            torch.baddbmm(z, blocks[layer], inputs[layer], beta=0.0, alpha=alphas[layer], out=z)
            torch.sigmoid(z, out=units)
            if drops is not None:
                self.flat_inputs[layer].index_fill_(0, drops[layer], 0.0)
        # residual = y_hat - y in one product: beta = -1 on the target.
        torch.baddbmm(self.target, blocks[-1], inputs[-1], beta=-1.0, alpha=alphas[-1], out=self.residual)
        delta, factor = self.residual, 2.0 / self.n  # true delta = factor * delta
        for layer in range(len(blocks) - 1, -1, -1):
            grad = self.grads[layer]
            torch.baddbmm(grad, delta, self.inputs_t[layer], beta=0.0, alpha=factor * alphas[layer], out=grad)
            if layer == 0:
                break
            back = torch.bmm(self.weights_t[layer - 1], delta)
            delta = torch.ops.aten.sigmoid_backward(back, self.units[layer - 1])
            factor *= alphas[layer]
        return self.residual

    def flat_gradient(self) -> torch.Tensor:
        """The gradient as (S, size) flat vectors, in `_Layout` order."""
        return torch.cat([grad.reshape(grad.shape[0], -1) for grad in self.grads], dim=1)


class _MonteCarlo:
    """Dropout forward passes through the layers after the first, `passes` at a time.

    The passes sit side by side as columns, unit-major as in training: one
    (out, in + 1) x (in + 1, passes * m) product per layer, in buffers allocated once per
    block size and reused for every block. Each hidden layer's units are zeroed independently
    with probability p; the 1/(1-p) scale goes into the next product's alpha, with a
    bias row of (1 - p) so that the bias is not scaled.
    """

    def __init__(self, first: torch.Tensor, blocks: list[torch.Tensor], passes: int, p: float) -> None:
        self.first, self.blocks, self.passes, self.p = first, blocks, passes, p
        self.scale = 1.0 / (1.0 - p)
        columns = passes * first.shape[1]
        widths = [first.shape[0]] + [block.shape[0] for block in blocks[:-1]]
        self.stored = [_with_bias_row(width, columns, 1.0 / self.scale) for width in widths]
        # The unit rows above each bias row: contiguous (the first rows of a row-major
        # buffer), so each can be flattened for the drops.
        self.units = [stored[:-1] for stored in self.stored]

    def __call__(self, generator: torch.Generator | None) -> torch.Tensor:
        """One block of passes: (passes, m) network outputs."""
        width, m = self.first.shape
        self.units[0].view(width, self.passes, m).copy_(self.first.unsqueeze(1))
        last = len(self.blocks) - 1
        for layer, block in enumerate(self.blocks):
            stored, units = self.stored[layer], self.units[layer].view(-1)
            if self.p > 0.0:
                assert generator is not None
                units.index_fill_(0, _drop_positions(units.numel(), self.p, generator), 0.0)
            if layer == last:
                return torch.mm(block, stored).mul_(self.scale).view(self.passes, m)
            following = self.units[layer + 1]
            torch.addmm(following, block, stored, beta=0.0, alpha=self.scale, out=following).sigmoid_()
        raise AssertionError("a network has at least one layer after the first")


#: torch's fused Adam kernel (the one behind ``torch.optim.Adam(fused=True)``), one kernel
#: per step instead of seven; absent from older torch builds, where the loop below is used.
_FUSED_ADAM = getattr(torch, "_fused_adam_", None)


class _Adam:
    """Adam on a list of parameter tensors, the same update as `torch.optim.Adam`.

    The fused kernel updates each tensor on its own, so a network's tensors (one per layer
    and network, in training) are updated exactly as they would be alone. (The unfused
    fallback, for torch builds without that kernel, loops over the tensors.)
    """

    def __init__(self, params: Sequence[torch.Tensor], learning_rate: float, *, fused: bool = True) -> None:
        self.params = list(params)
        self.learning_rate = learning_rate
        self.exp_avg = [torch.zeros_like(param) for param in self.params]
        self.exp_avg_sq = [torch.zeros_like(param) for param in self.params]
        self.steps = 0
        self.fused = fused and _FUSED_ADAM is not None
        self._step_count = torch.zeros((), dtype=torch.float32)
        self._step_counts = [self._step_count] * len(self.params)  # read, not written, by the kernel

    def step(self, grads: Sequence[torch.Tensor]) -> None:
        self.steps += 1
        if self.fused:
            self._step_count.add_(1.0)
            _FUSED_ADAM(
                self.params, grads, self.exp_avg, self.exp_avg_sq, [], self._step_counts,
                lr=self.learning_rate, beta1=_BETA1, beta2=_BETA2, weight_decay=0.0, eps=_EPS,
                amsgrad=False, maximize=False,
            )  # fmt: skip
            return
        bias1 = 1.0 - _BETA1**self.steps
        bias2 = 1.0 - _BETA2**self.steps
        for param, grad, exp_avg, exp_avg_sq in zip(
            self.params, grads, self.exp_avg, self.exp_avg_sq, strict=True
        ):
            exp_avg.lerp_(grad, 1.0 - _BETA1)
            exp_avg_sq.mul_(_BETA2).addcmul_(grad, grad, value=1.0 - _BETA2)
            denom = exp_avg_sq.sqrt().div_(math.sqrt(bias2)).add_(_EPS)
            param.addcdiv_(exp_avg, denom, value=-self.learning_rate / bias1)


# -- the model ---------------------------------------------------------------------------


class BNNModel(Model):
    """MC-dropout MLP regression, trained ``iterations`` Adam steps per `fit` call.

    Inputs are (n, d) positions in the paper's units (roughly [-3, 3]); targets are raw
    (n,) field values. With ``warm_start`` each `fit` continues from the previous weights
    with a fresh Adam state (see the module docstring). After `fit`, ``last_loss`` is the objective at the last step: the
    training MSE under that step's dropout masks plus the L2 term at the final weights.
    """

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

    def _prepare(self, X: np.ndarray, y: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Check a fit's data, (re)initialise the weights as `fit` would, and return the
        data as float32 tensors (n, d) and (n,)."""
        X, y = as_training_data(X, y)
        d = X.shape[1]
        if not self.warm_start or self._layout is None:
            self._initialise(d)
        elif d != self._layout.sizes[0]:
            raise ModelError(
                f"warm-started fit got d = {d} input columns, but the network was built for "
                f"d = {self._layout.sizes[0]}"
            )
        return torch.from_numpy(X).to(_DTYPE), torch.from_numpy(y).to(_DTYPE)

    def fit(self, X: np.ndarray, y: np.ndarray) -> None:
        """Train ``iterations`` full-batch Adam steps on (n, d) inputs and (n,) targets, n >= 1."""
        x, target = self._prepare(X, y)
        (error,) = _train_side_by_side([self], [x], [target])
        if error is not None:
            raise error

    def work_flop(self, n_train: int, n_predict: int) -> float | None:
        """FLOP of the latest fit and one prediction.

        A training step on n points through a network of P weights and biases costs about
        6 n P (the forward pass 2 n P, the backward pass twice that) plus about 12 P for
        Adam's update; a prediction at m points costs the first layer once (2 m P₁) and
        the other layers in each of the ``mc_samples`` passes (2 m (P - P₁) each). The
        activations' and dropout's element-wise work is left out (a few per cent).
        """
        if self._layout is None:
            return None
        total = float(self._layout.size)
        first_rows, first_columns = self._layout.block_shapes[0]
        first = float(first_rows * first_columns)
        n, m = float(n_train), float(n_predict)
        fit = self.iterations * (6 * n * total + 12 * total)
        predict = 2 * m * first + self.mc_samples * 2 * m * (total - first)
        return fit + predict

    def batch_key(self, X: np.ndarray) -> tuple[object, ...] | None:
        """Networks of one layout and schedule, fitted to data of one shape, train together."""
        shape = np.shape(X)
        if len(shape) != 2:
            return None  # `fit` reports the bad input
        return ("bnn", shape, self.hidden, self.iterations, self.learning_rate, self.dropout, self.l2)

    @classmethod
    def fit_together(
        cls, models: Sequence[Model], Xs: Sequence[np.ndarray], ys: Sequence[np.ndarray]
    ) -> list[Exception | None]:
        """Train several networks side by side, each on its own data, in one loop of batched
        products; each ends exactly as `fit` alone would leave it (see `_Backprop`).

        All of them must have the same `batch_key` for their data.
        """
        networks = [model for model in models if isinstance(model, BNNModel)]
        if len(networks) != len(models):
            raise TypeError("BNNModel.fit_together takes BNN models only")
        if len({id(network) for network in networks}) != len(networks):
            raise ValueError("fit_together takes each network once")
        # Checked before any network is touched (data of a bad shape has no key: its own
        # fit reports it below).
        keys = {network.batch_key(X) for network, X in zip(networks, Xs, strict=True)} - {None}
        if len(keys) > 1:
            raise ValueError("fit_together needs networks of one layout and schedule, with data of one shape")
        errors: list[Exception | None] = [None] * len(networks)
        ready, xs, targets = [], [], []
        for index, (network, X, y) in enumerate(zip(networks, Xs, ys, strict=True)):
            try:
                x, target = network._prepare(X, y)
            except ModelError as error:
                errors[index] = error
                continue
            ready.append(index)
            xs.append(x)
            targets.append(target)
        if ready:
            chosen = [networks[index] for index in ready]
            for index, error in zip(ready, _train_side_by_side(chosen, xs, targets), strict=True):
                errors[index] = error
        return errors

    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """MC-dropout mean and variance at (m, d) inputs: two (m,) float64 arrays.

        The variance is the population variance (ddof 0) of the ``mc_samples`` outputs,
        i.e. of the latent function under dropout; no noise term is added. The same
        weights and inputs always give the same result (the MC stream restarts per call).
        """
        samples = self._passes(X, warn_stacklevel=3)  # warns to the caller of predict
        if samples.shape[0] == 1:  # without dropout every pass is the same
            return samples[0], np.zeros(samples.shape[1])
        return samples.mean(axis=0), samples.var(axis=0)

    def predict_covariance(self, X: np.ndarray) -> np.ndarray:
        """The empirical (ddof 0) covariance of the ``mc_samples`` passes at (m, d) inputs:
        (m, m) float64, symmetric positive semi-definite, its diagonal the variance of
        `predict` bit for bit (the same passes: the MC stream restarts per call). Gal and
        Ghahramani 2016, "Dropout as a Bayesian Approximation" (ICML), take the passes'
        moments as the predictive moments; this is their second moment across inputs."""
        samples = self._passes(X, warn_stacklevel=3)
        m = samples.shape[1]
        if samples.shape[0] == 1:
            return np.zeros((m, m))
        centred = samples - samples.mean(axis=0)
        covariance = centred.T @ centred / samples.shape[0]
        covariance = 0.5 * (covariance + covariance.T)
        np.fill_diagonal(covariance, samples.var(axis=0))
        return covariance

    def _passes(self, X: np.ndarray, *, warn_stacklevel: int) -> np.ndarray:
        """The Monte Carlo outputs at (m, d) inputs: (mc_samples, m) float64, or (1, m) for
        the one pass of a network without dropout. A numerical mode not in force is
        reported ``warn_stacklevel`` frames up."""
        if self._layout is None or self._params is None:
            raise ModelError("predict called before fit")
        X = as_inputs(X, "prediction", self._layout.sizes[0])
        m = X.shape[0]
        if m == 0:
            return np.zeros((1 if self.dropout == 0.0 else self.mc_samples, 0))
        numerics.warn_if_not_in_force(stacklevel=warn_stacklevel)
        blocks = self._layout.blocks(self._params)
        inputs = _with_bias_row(X.shape[1], m, 1.0, torch.from_numpy(X).to(_DTYPE).t())
        p = self.dropout
        with torch.no_grad(), numerics.model_threads():
            # The first layer sees the same inputs in every pass: compute it once.
            first = torch.mm(blocks[0], inputs).sigmoid_()
            if p == 0.0:
                mean = _MonteCarlo(first, blocks[1:], 1, 0.0)(None)[0]
                return mean.numpy().astype(np.float64)[None, :]
            generator = torch.Generator().manual_seed(self._predict_seed)
            outputs = torch.empty(self.mc_samples, m, dtype=_DTYPE)
            chunk = min(self.mc_samples, max(1, _CHUNK_ELEMENTS // (m * max(self.hidden))))
            passes = _MonteCarlo(first, blocks[1:], chunk, p)
            for start in range(0, self.mc_samples, chunk):
                if self.mc_samples - start < chunk:  # the last, shorter block
                    passes = _MonteCarlo(first, blocks[1:], self.mc_samples - start, p)
                outputs[start : start + passes.passes] = passes(generator)
        return outputs.numpy().astype(np.float64)


def _train_side_by_side(
    networks: list[BNNModel], xs: list[torch.Tensor], targets: list[torch.Tensor]
) -> list[ModelError | None]:
    """``iterations`` Adam steps for each network (prepared, of one layout and schedule) on
    its data, all in one loop; per network, None or the error that its divergence raises."""
    numerics.warn_if_not_in_force(stacklevel=3)  # the caller of fit or fit_together
    with numerics.model_threads():
        return _train(networks, xs, targets)


def _train(
    networks: list[BNNModel], xs: list[torch.Tensor], targets: list[torch.Tensor]
) -> list[ModelError | None]:
    first = networks[0]
    layout = first._layout
    assert layout is not None
    params = torch.stack([network._params for network in networks])  # (S, size)
    p = first.dropout
    backprop = _Backprop(layout, params, torch.stack(xs), torch.stack(targets), p)
    blocks = layout.batched_blocks(params)
    # d/dw of l2 * sum(w^2), per layer block [W | b] and network: biases are not penalised.
    slopes = [torch.full_like(grad, 2.0 * first.l2) for grad in backprop.grads]
    for slope in slopes:
        slope[:, :, -1] = 0.0
    # One tensor per network and layer, for the optimiser: each updated as it is alone.
    optimizer = _Adam([block[s] for s in range(len(networks)) for block in blocks], first.learning_rate)
    grads = [grad[s] for s in range(len(networks)) for grad in backprop.grads]
    n = xs[0].shape[0]
    drops = _DropStream(n, first.hidden, p, [network._generator for network in networks]) if p > 0.0 else None
    residual = torch.zeros(len(networks), 1, n)
    # Lean loop: every gradient entry is overwritten each step (no zeroing needed), and
    # nothing leaves torch until the loop ends. grad += params * slope walks each
    # network's block as an inner loop of its own (the blocks are strided views), as for a
    # lone network.
    with torch.no_grad():
        for _ in range(first.iterations):
            residual = backprop(drops.next() if drops is not None else None)
            torch._foreach_addcmul_(backprop.grads, blocks, slopes)
            optimizer.step(grads)
        penalties = params.square().mul_(layout.weight_indicator()).sum(dim=1)
        mses = residual.square().mean(dim=(1, 2))
    errors: list[ModelError | None] = []
    for row, network in enumerate(networks):
        loss = float(mses[row]) + network.l2 * float(penalties[row])
        if not math.isfinite(loss) or not bool(torch.isfinite(params[row]).all()):
            network._layout, network._params = None, None  # never predict from diverged weights
            errors.append(
                ModelError(
                    f"BNN training diverged (loss {loss}); try a learning_rate smaller than "
                    f"{network.learning_rate:g}"
                )
            )
            continue
        assert network._params is not None
        network._params.copy_(params[row])
        network.last_loss = loss
        errors.append(None)
    return errors
