"""Tests of the oracle models: the `Model` contract for every registered model, then checks
specific to the GP and the MC-dropout network, and learning checks on the parabola."""

from __future__ import annotations

import importlib
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import models
from models.base import Model, ModelError

ROOT = Path(__file__).resolve().parents[1]

#: Options that keep each model fast in contract tests (the BNN's defaults take seconds).
FAST: dict[str, dict[str, object]] = {
    "gp": {},
    "bnn": {"iterations": 200, "mc_samples": 100},
}

#: Options for checks that need a model that has actually learned something.
TRAINED: dict[str, dict[str, object]] = {
    "gp": {},
    "bnn": {"iterations": 3000, "mc_samples": 200},
}


def model_class(name: str) -> type[Model]:
    module_name, attribute = models.BUILTINS[name][0].split(":")
    return getattr(importlib.import_module(module_name), attribute)


def make(name: str, **options: object) -> Model:
    return model_class(name)(**{**FAST[name], **options})


def parabola_data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n uniform points of [-1, 1]^2 and y = x1^2 + x2^2."""
    X = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 2))
    return X, (X**2).sum(axis=1)


def grid(half: float = 1.0, size: int = 21) -> np.ndarray:
    """(size^2, 2) grid of [-half, half]^2."""
    axis = np.linspace(-half, half, size)
    return np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)


FAR = np.array(
    [[3.0, 3.0], [-3.0, 3.0], [3.0, -3.0], [-3.0, -3.0], [3.0, 0.0], [0.0, 3.0], [-3.0, 0.0], [0.0, -3.0]]
)

NAMES = sorted(models.BUILTINS)


# -- registry -----------------------------------------------------------------------------


def test_registry_describes_every_model() -> None:
    assert all(entry[1] for entry in models.BUILTINS.values())


@pytest.mark.parametrize("name", NAMES)
def test_entry_point_is_a_model(name: str) -> None:
    assert issubclass(model_class(name), Model)


def test_importing_models_imports_no_torch() -> None:
    code = "import sys, models; assert 'torch' not in sys.modules and 'gpytorch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)


# -- the Model contract, for every registered model -----------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_predict_shapes_dtype_and_range(name: str) -> None:
    X, y = parabola_data(20)
    model = make(name)
    model.fit(X, y)
    mean, variance = model.predict(grid(size=7))
    for array in (mean, variance):
        assert array.shape == (49,)
        assert array.dtype == np.float64
        assert np.all(np.isfinite(array))
    assert np.all(variance >= 0)


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_data_same_predictions(name: str) -> None:
    X, y = parabola_data(20)
    runs = []
    for _ in range(2):
        model = make(name, seed=3)
        model.fit(X[:10], y[:10])  # two fits: warm starts must replay identically too
        model.fit(X, y)
        runs.append(model.predict(grid(size=7)))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


@pytest.mark.parametrize("name", NAMES)
def test_global_random_state_is_untouched(name: str) -> None:
    X, y = parabola_data(15)
    torch_state, numpy_state = torch.random.get_rng_state(), np.random.get_state()  # noqa: NPY002
    model = make(name)
    model.fit(X, y)
    model.predict(grid(size=5))
    assert torch.equal(torch.random.get_rng_state(), torch_state)
    after = np.random.get_state()  # noqa: NPY002 - the legacy global state is the point
    assert (
        after[0] == numpy_state[0]
        and np.array_equal(after[1], numpy_state[1])
        and after[2:] == numpy_state[2:]
    )


@pytest.mark.parametrize("name", NAMES)
def test_variance_is_lower_at_training_points_than_far_away(name: str) -> None:
    X, y = parabola_data(30)
    model = make(name, **TRAINED[name])
    model.fit(X, y)
    _, at_data = model.predict(X)
    _, far = model.predict(FAR)
    if name == "gp":
        assert at_data.max() < far.min()
    else:
        # MC dropout's spread grows only mildly away from the data; on average it does.
        assert at_data.mean() < far.mean()


@pytest.mark.parametrize("name", NAMES)
def test_fit_on_one_point(name: str) -> None:
    model = make(name)
    model.fit(np.array([[0.2, -0.4]]), np.array([0.2]))
    mean, variance = model.predict(grid(size=3))
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(variance)) and np.all(variance >= 0)


@pytest.mark.parametrize("name", NAMES)
def test_predict_on_no_points(name: str) -> None:
    model = make(name)
    model.fit(*parabola_data(5))
    mean, variance = model.predict(np.zeros((0, 2)))
    assert mean.shape == variance.shape == (0,)


@pytest.mark.parametrize("name", NAMES)
def test_options_round_trip(name: str) -> None:
    model = make(name, seed=7)
    options = model.options()
    assert options["seed"] == 7
    rebuilt = model_class(name)(**options)
    assert rebuilt.options() == options


COMMON_BAD_OPTIONS = [
    ("seed", -1),
    ("seed", 1.5),
    ("iterations", 0),
    ("iterations", 2.5),
    ("iterations", True),
    ("iterations", "many"),
    ("learning_rate", 0.0),
    ("learning_rate", -0.1),
    ("learning_rate", math.nan),
    ("learning_rate", math.inf),
    ("learning_rate", "fast"),
]


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(("option", "value"), COMMON_BAD_OPTIONS)
def test_bad_options_raise_model_error_naming_them(name: str, option: str, value: object) -> None:
    with pytest.raises(ModelError, match=option):
        model_class(name)(**{option: value})


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("dropout", 1.0),
        ("dropout", -0.01),
        ("l2", -1e-5),
        ("l2", math.nan),
        ("mc_samples", 1),
        ("hidden", ()),
        ("hidden", (50, 0)),
        ("hidden", "50,x"),
        ("hidden", 50),
        ("warm_start", "yes"),
    ],
)
def test_bad_bnn_options_raise_model_error_naming_them(option: str, value: object) -> None:
    with pytest.raises(ModelError, match=option.split("_")[0]):
        model_class("bnn")(**{option: value})


def test_integral_floats_and_comma_strings_are_accepted_as_options() -> None:
    # A command line gives "1e4" as a float and "50,50" as a string.
    model = model_class("bnn")(iterations=1e4, hidden="50,50")
    assert model.options()["iterations"] == 10_000 and model.options()["hidden"] == (50, 50)


@pytest.mark.parametrize("name", NAMES)
def test_bad_training_data_raise_model_error(name: str) -> None:
    X, y = parabola_data(10)
    model = make(name)
    bad = [
        (X[:, 0], y, r"shape \(n, d\) with d >= 1, got shape \(10,\)"),  # 1-D inputs
        (X[None], y, r"got shape \(1, 10, 2\)"),  # 3-D inputs
        (X, y[:-1], r"targets must have shape \(10,\) to match X, got shape \(9,\)"),  # length mismatch
        (X, y[:, None], r"got shape \(10, 1\)"),  # 2-D targets
        (np.zeros((0, 2)), np.zeros(0), "at least one training point, got n = 0"),  # no data
        (np.where(np.eye(10, 2, dtype=bool), np.nan, X), y, "inputs contain NaN or infinite"),  # NaN input
        (X, np.where(np.arange(10) == 3, np.inf, y), "targets contain NaN or infinite"),  # infinite target
        (np.full((10, 2), "a"), y, r"training inputs must be a numeric \(n, d\) array"),  # not numbers
    ]
    for inputs, targets, message in bad:
        with pytest.raises(ModelError, match=message):
            model.fit(inputs, targets)


@pytest.mark.parametrize("name", NAMES)
def test_bad_prediction_inputs_raise_model_error(name: str) -> None:
    model = make(name)
    with pytest.raises(ModelError, match="before fit"):
        model.predict(grid(size=3))
    model.fit(*parabola_data(10))
    for inputs in (np.zeros(3), np.zeros((4, 3)), np.array([[0.0, np.nan]])):
        with pytest.raises(ModelError):
            model.predict(inputs)


# -- GP specifics ---------------------------------------------------------------------------


def test_reference_gp_reports_a_finite_loss_and_refits_from_scratch() -> None:
    X, y = parabola_data(25)
    fresh = make("gp", optimizer="adam")
    fresh.fit(X, y)
    reused = make("gp", optimizer="adam")
    reused.fit(X[:8] + 0.5, y[:8] * 3)  # an unrelated earlier fit must leave no trace
    reused.fit(X, y)
    assert math.isfinite(fresh.last_loss)
    np.testing.assert_array_equal(fresh.predict(FAR)[1], reused.predict(FAR)[1])
    assert fresh.last_loss == reused.last_loss


def test_gp_survives_repeated_inputs() -> None:
    model = make("gp")
    model.fit(np.zeros((40, 2)), np.ones(40))
    mean, variance = model.predict(grid(size=3))
    assert np.all(np.isfinite(mean)) and np.all(variance >= 0)


def test_gp_falls_back_to_more_jitter_when_cholesky_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    from linear_operator.utils.errors import NotPSDError

    import models.gp as gp

    real_train = gp.GPModel._train
    tried: list[float | None] = []

    def failing_without_jitter(self: gp.GPModel, x: torch.Tensor, y: torch.Tensor, jitter: float | None):
        tried.append(jitter)
        if jitter is None:
            raise NotPSDError("simulated failure")
        return real_train(self, x, y, jitter)

    monkeypatch.setattr(gp.GPModel, "_train", failing_without_jitter)
    model = gp.GPModel(optimizer="adam")
    model.fit(*parabola_data(10))
    assert tried == [None, 1e-6] and model.last_jitter == 1e-6
    assert np.all(np.isfinite(model.predict(grid(size=3))[0]))


def test_gp_gives_a_clear_error_when_every_jitter_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    from linear_operator.utils.errors import NotPSDError

    import models.gp as gp

    def always_failing(self: gp.GPModel, x: torch.Tensor, y: torch.Tensor, jitter: float | None):
        raise NotPSDError("simulated failure")

    monkeypatch.setattr(gp.GPModel, "_train", always_failing)
    model = gp.GPModel(optimizer="adam")
    with pytest.raises(ModelError, match="jitter"):
        model.fit(*parabola_data(10))
    with pytest.raises(ModelError, match="before fit"):
        model.predict(grid(size=3))


# -- BNN specifics --------------------------------------------------------------------------


def test_gp_direct_gradient_matches_finite_differences() -> None:
    from models.gp import _Objective

    X, y = parabola_data(30, seed=3)
    objective = _Objective(X, y + 0.1 * np.sin(5 * X[:, 0]))
    for theta in (np.zeros(5), np.array([0.3, -0.5, 0.8, -1.2, -3.0])):
        _, grad = objective(theta)
        numeric = np.array(
            [(objective(theta + 1e-6 * e)[0] - objective(theta - 1e-6 * e)[0]) / 2e-6 for e in np.eye(5)]
        )
        np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-8)


def test_gp_direct_loss_is_gpytorchs_loss() -> None:
    """The fast path minimises the very objective the reference reports."""
    from models.gp import _Objective

    X, y = parabola_data(40, seed=4)
    reference = make("gp", optimizer="adam", iterations=30)
    reference.fit(X, y)
    h = reference.hyperparameters()
    raw = lambda v: math.log(math.expm1(v))  # noqa: E731 - softplus inverse
    theta = np.array([h["mean"], raw(h["outputscale"]), *map(raw, h["lengthscales"]), raw(h["noise"] - 1e-4)])
    # Adam's last step moves the parameters after the loss it reports, so compare by
    # evaluating the reference's final parameters with a fresh GPyTorch MLL as well.
    import gpytorch

    model = reference._model
    model.train()
    model.likelihood.train()
    with torch.no_grad():
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
        expected = -float(mll(model(torch.from_numpy(X)), torch.from_numpy(y)))
    assert _Objective(X, y)(theta)[0] == pytest.approx(expected, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_gp_is_at_least_as_good_as_the_reference_on_a_small_case(seed: int) -> None:
    """The quality conditions under which L-BFGS is the default: over a growing data set,
    as in a run, equal or better loss and grid RMS than the paper's Adam schedule."""
    X, y = parabola_data(60, seed=seed)
    fast, reference = make("gp"), make("gp", optimizer="adam")
    cells = grid()
    truth = (cells**2).sum(axis=1)
    for n in range(40, 61, 5):
        fast.fit(X[:n], y[:n])
        reference.fit(X[:n], y[:n])
        assert fast.last_loss <= reference.last_loss + 1e-9, n
        rms = [float(np.sqrt(np.mean((m.predict(cells)[0] - truth) ** 2))) for m in (fast, reference)]
        assert rms[0] <= 1.05 * rms[1] + 1e-6, (n, rms)
    assert fast.last_path in ("warm", "cold")


def test_fast_gp_warm_start_is_deterministic_and_escapes_unrelated_history() -> None:
    X, y = parabola_data(50, seed=5)
    runs = []
    for _ in range(2):
        model = make("gp")
        for n in range(10, 51):
            model.fit(X[:n], y[:n])
        assert model.last_path == "warm"
        runs.append(model.predict(FAR))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    fresh = make("gp")
    fresh.fit(X, y)
    misled = make("gp")
    misled.fit(X[:8] + 0.5, 100 * y[:8] - 40)  # a wildly different earlier problem
    misled.fit(X, y)
    assert misled.last_loss <= fresh.last_loss + 1e-6


def test_fast_gp_falls_back_to_the_reference_when_its_factorisation_fails(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import models.gp as gp

    monkeypatch.setattr(gp._Objective, "factor", lambda self, theta: None)
    model = gp.GPModel()
    model.fit(*parabola_data(10))
    assert model.last_path == "adam"
    assert np.all(np.isfinite(model.predict(grid(size=3))[0]))


def test_unknown_gp_optimizer_is_a_model_error() -> None:
    with pytest.raises(ModelError, match="optimizer.*newton"):
        make("gp", optimizer="newton")


def test_bnn_other_seed_other_predictions() -> None:
    X, y = parabola_data(20)
    predictions = []
    for seed in (0, 1):
        model = make("bnn", seed=seed)
        model.fit(X, y)
        predictions.append(model.predict(grid(size=7)))
    assert not np.array_equal(predictions[0][0], predictions[1][0])
    assert not np.array_equal(predictions[0][1], predictions[1][1])


def test_bnn_predict_is_repeatable() -> None:
    model = make("bnn")
    model.fit(*parabola_data(20))
    first, second = model.predict(grid(size=7)), model.predict(grid(size=7))
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])


def test_bnn_warm_start_continues_and_cold_start_does_not() -> None:
    X, y = parabola_data(20)
    cold, once = make("bnn", warm_start=False), make("bnn", warm_start=False)
    # Without dropout the loss at the last step is not noisy, so "further down" is sharp.
    warm, warm_once = make("bnn", dropout=0.0), make("bnn", dropout=0.0)
    for model in (warm, cold):
        model.fit(X, y)
    first_warm_loss = warm.last_loss
    for model in (warm, cold, once, warm_once):
        model.fit(X, y)
    # Cold starts forget history (dropout stream included): two fits equal one.
    np.testing.assert_array_equal(cold.predict(FAR)[0], once.predict(FAR)[0])
    # Warm starts keep training: different from one fit, and further down the loss.
    assert not np.array_equal(warm.predict(FAR)[0], warm_once.predict(FAR)[0])
    assert warm.last_loss < first_warm_loss


def test_bnn_warm_start_rejects_a_change_of_input_dimension() -> None:
    model = make("bnn")
    model.fit(*parabola_data(10))
    with pytest.raises(ModelError, match="d = 3"):
        model.fit(np.zeros((5, 3)), np.zeros(5))


def test_bnn_without_dropout_has_zero_variance() -> None:
    model = make("bnn", dropout=0.0)
    model.fit(*parabola_data(10))
    mean, variance = model.predict(grid(size=5))
    assert np.all(np.isfinite(mean)) and np.all(variance == 0)


def test_bnn_drop_positions_are_a_bernoulli_process() -> None:
    from models.bnn import _drop_positions

    generator = torch.Generator().manual_seed(0)
    for p, count in ((0.01, 200_000), (0.3, 50_000), (0.9, 20_000)):
        positions = _drop_positions(count, p, generator)
        assert positions.dtype == torch.int64
        assert torch.all(positions[1:] > positions[:-1]) and positions[0] >= 0 and positions[-1] < count
        # Binomial(count, p): the rate is within 5 standard deviations of p.
        assert abs(len(positions) - count * p) < 5 * math.sqrt(count * p * (1 - p))
    # Tiny counts (top-up path and empty results) stay in range.
    for count in (1, 2, 5):
        positions = _drop_positions(count, 0.5, generator)
        assert len(positions) <= count and (len(positions) == 0 or positions[-1] < count)


def _autograd_objective(layout, params, x, target, drops, hidden, p, l2):
    """The BNN objective by autograd with dense masks: (residual, gradient) for one network.
    `drops` are flat indices into each hidden layer's unit-major (width, n) activations."""
    n = x.shape[0]
    reference = params.clone().requires_grad_()
    ref_w, ref_b = layout.split(reference)
    h = x
    for layer in range(len(ref_w)):
        h = torch.nn.functional.linear(h, ref_w[layer], ref_b[layer])
        if layer < len(ref_w) - 1:
            keep = torch.ones(hidden[layer] * n)
            keep[drops[layer]] = 0.0
            h = torch.sigmoid(h) * keep.view(-1, n).t() / (1 - p)  # drops are unit-major
    objective = torch.mean((h.squeeze(1) - target) ** 2) + l2 * sum((w**2).sum() for w in ref_w)
    objective.backward()
    return (h.squeeze(1) - target).detach(), reference.grad


def test_bnn_hand_written_gradient_matches_autograd() -> None:
    from models.bnn import _Backprop, _DropStream

    model = make("bnn", iterations=50)
    X, y = parabola_data(30)
    model.fit(X, y)  # move away from the initial weights
    layout, params = model._layout, model._params.clone()
    x = torch.from_numpy(X).float()
    target = torch.from_numpy(y).float()
    p, l2 = 0.2, 1e-3  # large enough that a mistake in the dropout or L2 terms would show
    drops = _DropStream(30, model.hidden, p, torch.Generator().manual_seed(1)).next()
    assert all(len(d) > 0 for d in drops)

    backprop = _Backprop(layout, params, x, target, p)
    residual = backprop(drops)
    grad = backprop.flat_gradient()[0] + 2 * l2 * params * layout.weight_indicator()
    reference_residual, reference_grad = _autograd_objective(
        layout, params, x, target, drops, model.hidden, p, l2
    )
    torch.testing.assert_close(residual.reshape(-1), reference_residual, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(grad, reference_grad, rtol=1e-4, atol=1e-7)


def test_bnn_side_by_side_gradients_are_each_networks_own() -> None:
    # Three networks with their own weights, data and drop streams in one batched pass:
    # row s of the gradient is network s's gradient on its own data with its own drops.
    from models.bnn import _Backprop, _DropStream

    hidden, n, p, l2 = (6, 5), 12, 0.3, 1e-3
    models = [make("bnn", seed=seed, hidden=hidden, iterations=20) for seed in range(3)]
    data = [parabola_data(n, seed=seed) for seed in range(3)]
    for model, (X, y) in zip(models, data, strict=True):
        model.fit(X, y)
    layout = models[0]._layout
    params = torch.stack([model._params for model in models])
    xs = torch.stack([torch.from_numpy(X).float() for X, _ in data])
    targets = torch.stack([torch.from_numpy(y).float() for _, y in data])
    generators = [torch.Generator().manual_seed(10 + s) for s in range(3)]
    joined = _DropStream(n, hidden, p, generators).next()
    alone = [_DropStream(n, hidden, p, torch.Generator().manual_seed(10 + s)).next() for s in range(3)]

    backprop = _Backprop(layout, params, xs, targets, p)
    residual = backprop(joined)
    grad = backprop.flat_gradient() + 2 * l2 * params * layout.weight_indicator()
    for s in range(3):
        # The joined drops are network s's own drops, moved into its slab of each layer.
        for layer, width in enumerate(hidden):
            slab = s * (width + 1) * n
            mine = joined[layer][(joined[layer] >= slab) & (joined[layer] < slab + width * n)] - slab
            assert torch.equal(torch.sort(mine).values, alone[s][layer])
        want_residual, want_grad = _autograd_objective(
            layout, params[s], xs[s], targets[s], alone[s], hidden, p, l2
        )
        torch.testing.assert_close(residual[s, 0], want_residual, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(grad[s], want_grad, rtol=1e-4, atol=1e-7)


def test_bnn_networks_fitted_together_end_bitwise_as_alone() -> None:
    # The lockstep path of campaigns: each network's weights, loss and predictions after
    # fit_together are exactly those of its own fit, whatever its companions (one thread).
    from models.bnn import BNNModel

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        options = dict(iterations=150, dropout=0.05, mc_samples=20)
        data = [parabola_data(17, seed=seed) for seed in range(4)]
        alone = [make("bnn", seed=seed, **options) for seed in range(4)]
        together = [make("bnn", seed=seed, **options) for seed in range(4)]
        for _ in range(2):  # the second round is warm-started
            for model, (X, y) in zip(alone, data, strict=True):
                model.fit(X, y)
            errors = BNNModel.fit_together(together, [X for X, _ in data], [y for _, y in data])
            assert errors == [None] * 4
            for lone, joint in zip(alone, together, strict=True):
                assert torch.equal(lone._params, joint._params)
                assert lone.last_loss == joint.last_loss
        points = grid(size=5)
        for lone, joint in zip(alone, together, strict=True):
            np.testing.assert_array_equal(lone.predict(points)[0], joint.predict(points)[0])
        # A subset fits as it does alone too (a campaign resumed with fewer companions).
        X, y = parabola_data(17, seed=9)
        pair = [make("bnn", seed=5, **options), make("bnn", seed=6, **options)]
        lone = make("bnn", seed=6, **options)
        lone.fit(X, y)
        assert BNNModel.fit_together(pair, [X, X], [y, y]) == [None, None]
        assert torch.equal(pair[1]._params, lone._params)
    finally:
        torch.set_num_threads(threads)


def test_bnn_fit_together_reports_each_networks_own_errors() -> None:
    from models.bnn import BNNModel

    good, bad = make("bnn", iterations=5), make("bnn", iterations=5)
    X, y = parabola_data(8)
    errors = BNNModel.fit_together([good, bad], [X, X], [y, np.full(8, np.nan)])
    assert errors[0] is None and isinstance(errors[1], ModelError)
    assert np.all(np.isfinite(good.predict(grid(size=3))[0]))
    other = make("bnn", iterations=6, warm_start=False)
    before = good._params.clone()
    with pytest.raises(ValueError, match="one layout and schedule"):
        BNNModel.fit_together([good, other], [X, X], [y, y])
    assert torch.equal(good._params, before) and other._params is None, "a refused batch touched a network"
    with pytest.raises(ValueError, match="each network once"):
        BNNModel.fit_together([good, good], [X, X], [y, y])


@pytest.mark.parametrize("fused", [True, False])
def test_bnn_adam_matches_torch_adam(fused: bool) -> None:
    from models.bnn import _Adam

    generator = torch.Generator().manual_seed(0)
    start = torch.randn(40, generator=generator)
    ours = start.clone()
    theirs = start.clone().requires_grad_()
    adam = _Adam([ours], 1e-2, fused=fused)
    reference = torch.optim.Adam([theirs], lr=1e-2)
    for _ in range(30):
        gradient = torch.randn(40, generator=generator)
        adam.step([gradient])
        theirs.grad = gradient.clone()
        reference.step()
    torch.testing.assert_close(ours, theirs.detach(), rtol=1e-5, atol=1e-7)


def test_bnn_training_drops_are_a_dropout_process_with_rate_p_across_blocks() -> None:
    from models.bnn import _DropStream

    n, widths, p = 40, (50, 30), 0.1
    stream = _DropStream(n, widths, p, torch.Generator().manual_seed(2))
    steps = [stream.next() for _ in range(3 * stream.block + 5)]  # crosses block refills
    dropped = 0
    for step in steps:
        assert len(step) == 2
        for drops, width in zip(step, widths, strict=True):
            assert drops.dtype == torch.int64
            if len(drops):
                assert drops[0] >= 0 and drops[-1] < width * n and torch.all(drops[1:] > drops[:-1])
            dropped += len(drops)
    count = len(steps) * n * sum(widths)
    assert abs(dropped - p * count) < 5 * math.sqrt(count * p * (1 - p))
    assert not torch.equal(steps[0][0], steps[1][0]), "each step needs fresh drops"
    # Both layers of a step are drawn: neither is systematically empty.
    assert all(sum(len(step[layer]) for step in steps) > 0 for layer in range(2))
    # A tiny network draws a bounded block of steps at a time, not millions of views.
    tiny = _DropStream(1, (1,), p, torch.Generator().manual_seed(3))
    assert tiny.block == _DropStream.BLOCK_STEPS and len(tiny.next()) == 1


def test_bnn_mc_moments_match_a_dense_mask_reference() -> None:
    # predict() zeroes dropped units in place and folds 1/(1-p) into the next weights; a
    # plain dense-mask Monte Carlo over the same weights must agree statistically.
    model = make("bnn", iterations=300, dropout=0.2, mc_samples=4000)
    model.fit(*parabola_data(20))
    points = grid(size=4)
    mean, variance = model.predict(points)

    weights, biases = model._layout.split(model._params)
    generator = torch.Generator().manual_seed(123)
    h = torch.from_numpy(points).float().expand(4000, -1, -1)
    with torch.no_grad():
        for layer in range(len(weights)):
            h = torch.nn.functional.linear(h, weights[layer], biases[layer])
            if layer < len(weights) - 1:
                keep = torch.rand(h.shape, generator=generator) >= 0.2
                h = torch.sigmoid(h) * keep / 0.8
    samples = h.squeeze(-1).double().numpy()
    reference_mean, reference_variance = samples.mean(axis=0), samples.var(axis=0)
    # Standard errors with 4000 passes each: mean ~ sd / 63, variance ~ 2-5 %.
    np.testing.assert_allclose(mean, reference_mean, atol=5 * np.sqrt(2 * reference_variance.max() / 4000))
    np.testing.assert_allclose(variance, reference_variance, rtol=0.2)


# -- learning -------------------------------------------------------------------------------


def rms_on_parabola_grid(model: Model) -> float:
    points = grid()
    mean, _ = model.predict(points)
    return float(np.sqrt(np.mean((mean - (points**2).sum(axis=1)) ** 2)))


def test_gp_learns_the_parabola() -> None:
    model = make("gp", seed=0)
    model.fit(*parabola_data(60))
    # Measured 0.0069 (data seed 0); 0.0125-0.0162 on data seeds 1-2.
    assert rms_on_parabola_grid(model) < 0.05


def test_bnn_learns_the_parabola() -> None:
    model = make("bnn", seed=0, iterations=3000, mc_samples=200)
    model.fit(*parabola_data(60))
    # A constant predictor scores 0.46. Measured 0.061 (model seeds 1-4: 0.052-0.096) on
    # this data set. Other data sets can sit on sigmoid's early plateau (0.29-0.36) after
    # 3000 steps; 10,000 steps bring them all under 0.09.
    assert rms_on_parabola_grid(model) < 0.15


def test_fast_gp_keeps_its_best_point_when_a_line_search_leaves_the_finite_region() -> None:
    from models.gp import _lbfgs, _Objective

    X, y = parabola_data(30, seed=6)
    objective = _Objective(X, y)
    real = objective._evaluate
    calls = []

    def cliff(theta: np.ndarray) -> tuple[float, np.ndarray]:
        calls.append(1)
        if len(calls) > 6:  # past a few steps, pretend a length scale underflowed
            return math.nan, np.full_like(theta, math.nan)
        return real(theta)

    objective._evaluate = cliff  # type: ignore[method-assign]
    theta, loss, _ = _lbfgs(objective, np.zeros(5), 100)
    assert math.isfinite(loss) and loss < _Objective(X, y)(np.zeros(5))[0]
    assert loss == pytest.approx(_Objective(X, y)(theta)[0])


def test_bnn_learns_as_well_as_the_papers_eager_loop_on_a_small_case() -> None:
    """The condition under which our fast loop is the default: over 3 seeds its grid RMS
    cannot be told apart from an eager autograd + torch.optim.Adam + nn.Dropout loop's."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench", ROOT / "scripts" / "bench.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    cells = grid()
    truth = (cells**2).sum(axis=1)
    ours, reference = [], []
    for seed in range(3):
        X, y = parabola_data(60, seed=seed)
        model = make("bnn", seed=seed, iterations=3000, mc_samples=200)
        model.fit(X, y)
        ours.append(float(np.sqrt(np.mean((model.predict(cells)[0] - truth) ** 2))))
        mean, _ = bench.reference_bnn_step(X, y, cells, 3000, 200, seed)
        reference.append(float(np.sqrt(np.mean((mean - truth) ** 2))))
    pooled = math.sqrt((np.var(ours) + np.var(reference)) / 2)
    assert abs(np.mean(ours) - np.mean(reference)) < 2 * pooled + 0.01, (ours, reference)


# -- the GP against the closed-form posterior ----------------------------------------------


@pytest.mark.parametrize("optimizer", ["lbfgs", "adam"])
def test_gp_predictions_are_the_closed_form_posterior_at_its_hyperparameters(optimizer: str) -> None:
    """Mean c + k*ᵀ K⁻¹ (y − c) and latent variance s − k*ᵀ K⁻¹ k*, with K the scaled ARD RBF
    kernel plus noise on the diagonal (Rasmussen & Williams, Eqs. 2.25-2.26), in numpy,
    at the hyperparameters the fit chose: an answer independent of GPyTorch and of our
    Cholesky path."""
    from models.gp import GPModel

    rng = np.random.default_rng(4)
    X = rng.uniform(-1, 1, size=(25, 2))
    y = np.sin(3 * X[:, 0]) + X[:, 1] ** 2 + 0.05 * rng.standard_normal(25)
    test = rng.uniform(-1.2, 1.2, size=(40, 2))
    model = GPModel(optimizer=optimizer)
    model.fit(X, y)
    mean, variance = model.predict(test)
    h = model.hyperparameters()
    scale = 1.0 / np.asarray(h["lengthscales"])

    def kernel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        gaps = (a[:, None, :] - b[None, :, :]) * scale
        return h["outputscale"] * np.exp(-0.5 * np.sum(gaps**2, axis=2))

    K = kernel(X, X) + h["noise"] * np.eye(len(X))
    cross = kernel(test, X)
    expected_mean = h["mean"] + cross @ np.linalg.solve(K, y - h["mean"])
    expected_variance = h["outputscale"] - np.einsum("ij,ji->i", cross, np.linalg.solve(K, cross.T))
    np.testing.assert_allclose(mean, expected_mean, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(variance, expected_variance, rtol=1e-5, atol=1e-8)


# -- the fast GP step: refit_every ------------------------------------------------------------

import models.gp as gp  # noqa: E402


def _parabola_samples(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, 2))
    return X, (X**2).sum(1) + 0.01 * rng.standard_normal(n)


def test_a_grown_cholesky_factor_is_the_full_posterior_at_the_same_hyperparameters() -> None:
    """One row added to the factor gives what factoring afresh at the same hyperparameters
    gives: predictions to 1e-10, the factor to round-off."""
    X, y = _parabola_samples(31)
    model = gp.GPModel()
    model.fit(X[:30], y[:30])
    posterior = model._model
    grown = posterior.extended(X[30], float(y[30]))
    assert grown is not None
    objective = gp._Objective(X, y)
    fresh = gp._Posterior(X, model._theta, objective)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 15), np.linspace(-1, 1, 15)), -1).reshape(-1, 2)
    for a, b in zip(grown(grid), fresh(grid), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
    np.testing.assert_allclose(grown.factor.numpy(), fresh.factor.numpy(), rtol=0, atol=1e-10)
    np.testing.assert_allclose(grown.covariance(grid[:20]), fresh.covariance(grid[:20]), rtol=0, atol=1e-10)


def test_refit_every_k_optimises_every_kth_sample_and_updates_in_between() -> None:
    X, y = _parabola_samples(22)
    model = gp.GPModel(refit_every=5)
    paths, thetas, flops = [], [], []
    for n in range(10, 23):
        model.fit(X[:n], y[:n])
        paths.append(model.last_path)
        thetas.append(model._theta.copy())
        flops.append(model.work_flop(n, 0))
    updates = [p == "update" for p in paths]
    assert updates == [False, True, True, True, True, False, True, True, True, True, False, True, True]
    for k, updated in enumerate(updates):
        if updated:  # the hyperparameters held
            np.testing.assert_array_equal(thetas[k], thetas[k - 1])
    # An update is charged its O(n^2) work, far below an optimisation's.
    assert max(f for f, u in zip(flops, updates, strict=True) if u) < 0.05 * min(
        f for f, u in zip(flops, updates, strict=True) if not u
    )
    # Any other change of the data optimises at once.
    model.fit(X[:20], y[:20])
    assert model.last_path != "update"
    assert gp.GPModel(refit_every=5).options()["refit_every"] == 5
    assert "refit_every" not in gp.GPModel().options()  # today's runs record what they did


def test_refit_every_one_is_todays_fit_bit_for_bit() -> None:
    X, y = _parabola_samples(16)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 9), np.linspace(-1, 1, 9)), -1).reshape(-1, 2)
    a, b = gp.GPModel(), gp.GPModel(refit_every=1)
    for n in range(10, 17):
        a.fit(X[:n], y[:n])
        b.fit(X[:n], y[:n])
        for u, v in zip(a.predict(grid), b.predict(grid), strict=True):
            np.testing.assert_array_equal(u, v)
        assert b.last_path != "update"


@pytest.mark.parametrize(("option", "value"), [("refit_every", 0), ("refit_every", 1.5)])
def test_bad_refit_every_is_a_model_error(option: str, value: object) -> None:
    with pytest.raises(ModelError, match=option):
        gp.GPModel(**{option: value})
    with pytest.raises(ModelError, match="needs optimizer='lbfgs'"):
        gp.GPModel(optimizer="adam", refit_every=3)
