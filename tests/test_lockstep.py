"""Lockstep: episodes as threads whose fits are batched, each with the outcome it has alone."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from models.base import Model, ModelError
from rover_sim.episode.lockstep import Lockstep, fits_together


class Batched(Model):
    """A model that fits together, logging each batch's members."""

    batches: list[list[str]] = []

    def __init__(self, label: str) -> None:
        self.label, self.fitted = label, []

    def fit(self, X, y):
        raise AssertionError("a batched model is fitted through fit_together")

    def predict(self, X):
        return np.zeros(len(X)), np.zeros(len(X))

    def batch_key(self, X):
        return len(X)

    @classmethod
    def fit_together(cls, models, Xs, ys):
        assert len({len(X) for X in Xs}) == 1, "a batch mixes keys"
        cls.batches.append(sorted(model.label for model in models))
        errors = []
        for model, X, y in zip(models, Xs, ys, strict=True):
            model.fitted.append(len(X))
            errors.append(ModelError(f"{model.label} diverged") if np.isnan(y).any() else None)
        return errors


class Alone(Model):
    """A model with the default fit_together (one fit at a time)."""

    def __init__(self) -> None:
        self.fitted = []

    def fit(self, X, y):
        self.fitted.append(len(X))

    def predict(self, X):
        return np.zeros(len(X)), np.zeros(len(X))


def episode(
    model: Model, fits: int, lockstep: Lockstep, *, fail_at: int | None = None, bad_at: int | None = None
):
    """A stand-in for an episode: `fits` fits with n = 1, 2, ..., some own work between them."""
    owner = threading.get_ident()
    for n in range(1, fits + 1):
        if fail_at == n:
            raise RuntimeError("the strategy failed")
        y = np.full(n, np.nan) if bad_at == n else np.zeros(n)
        seconds = lockstep.fit(model, np.zeros((n, 2)), y)
        assert seconds >= 0 and threading.get_ident() == owner
    return model


def test_fits_wait_for_every_running_episode_and_batch_by_key():
    Batched.batches = []
    lockstep = Lockstep()
    models = [Batched(label) for label in "abcd"]
    jobs = [
        lambda: episode(models[0], 3, lockstep),
        lambda: episode(models[1], 3, lockstep),
        lambda: episode(models[2], 1, lockstep),  # ends early: the rest go on without it
        lambda: episode(models[3], 3, lockstep, fail_at=3),  # fails between fits
    ]
    results = lockstep.run(jobs)
    assert results[:3] == models[:3]
    assert isinstance(results[3], RuntimeError) and "strategy failed" in str(results[3])
    assert Batched.batches == [["a", "b", "c", "d"], ["a", "b", "d"], ["a", "b"]]
    assert [m.fitted for m in models] == [[1, 2, 3], [1, 2, 3], [1], [1, 2]]


def test_a_fit_error_is_raised_in_its_own_episode_only():
    Batched.batches = []
    lockstep = Lockstep()
    good, bad = Batched("good"), Batched("bad")
    results = lockstep.run([lambda: episode(good, 3, lockstep), lambda: episode(bad, 3, lockstep, bad_at=2)])
    assert results[0] is good and good.fitted == [1, 2, 3]
    assert isinstance(results[1], ModelError) and "bad diverged" in str(results[1])


def test_models_that_do_not_fit_together_fit_alone_and_keys_split_batches():
    Batched.batches = []
    lockstep = Lockstep(on_fit=lambda models, seconds: sizes.append(models))
    sizes: list[int] = []
    plain = [Alone(), Alone()]
    batched = [Batched("x"), Batched("y")]
    jobs = [lambda model=model: episode(model, 2, lockstep) for model in plain]
    jobs.append(lambda: episode(batched[0], 2, lockstep))
    jobs.append(lambda: episode(batched[1], 1, lockstep) and episode(batched[1], 1, lockstep))
    results = lockstep.run(jobs)
    assert not any(isinstance(r, BaseException) for r in results)
    assert [m.fitted for m in plain] == [[1, 2], [1, 2]]
    # y fits n = 1 twice: its second fit (n = 1) cannot join x's (n = 2).
    assert Batched.batches[0] == ["x", "y"] and sorted(Batched.batches[1:]) == [["x"], ["y"]]
    assert sorted(sizes) == [1, 1, 1, 1, 1, 1, 2]
    assert fits_together(Batched) and fits_together(batched[0])
    assert not fits_together(Alone) and not fits_together(plain[0])


def test_a_single_job_and_no_jobs():
    lockstep = Lockstep()
    model = Batched("solo")
    assert lockstep.run([lambda: episode(model, 2, lockstep)]) == [model]
    assert lockstep.run([]) == []


@pytest.mark.parametrize("size", [1, 2, 5])
def test_bnn_episodes_in_lockstep_equal_lone_episodes(size):
    # The real model: short BNN episodes on the parabola, in lockstep, end as they do alone.
    import torch

    from rover_sim.episode import run_episode
    from rover_sim.registry import make_model, make_strategy, make_terrain

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        terrain = make_terrain("parabola")
        options = dict(iterations=60, mc_samples=10)

        def run(seed, fitter=None):
            model = make_model("bnn", seed=seed, **options)
            strategy = make_strategy("active", horizon="nn")
            return run_episode(terrain, model, strategy, seed=seed, samples=13, fitter=fitter)

        alone = [run(seed) for seed in range(size)]
        lockstep = Lockstep()
        together = lockstep.run([lambda seed=seed: run(seed, lockstep.fit) for seed in range(size)])
        for lone, joint in zip(alone, together, strict=True):
            assert lone.rms == joint.rms
            assert [s.cell for s in lone.samples] == [s.cell for s in joint.samples]
            np.testing.assert_array_equal(lone.final_mean, joint.final_mean)
            assert all(s is None or s >= 0 for s in joint.fit_seconds)
    finally:
        torch.set_num_threads(threads)


def test_a_model_whose_batch_key_fails_fits_alone():
    class BadKey(Batched):
        def batch_key(self, X):
            raise RuntimeError("no key")

    Batched.batches = []
    lockstep = Lockstep()
    models = [BadKey("p"), BadKey("q")]
    results = lockstep.run([lambda model=model: episode(model, 2, lockstep) for model in models])
    assert results == models
    assert sorted(Batched.batches) == [["p"], ["p"], ["q"], ["q"]]
