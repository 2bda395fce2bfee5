"""The paper's metrics on constructed curves."""

import numpy as np
import pytest

from rover_sim.episode.metrics import (
    cumulative_path_length,
    min_location_error,
    rms_error,
    settling_convergence,
)


def test_rms_error_of_a_constant_offset_is_the_offset():
    truth = np.linspace(-1, 1, 50)
    assert rms_error(truth + 0.3, truth) == pytest.approx(0.3)


def test_an_exponentially_settling_curve_converges_where_it_enters_the_band():
    e = 1.0 * np.exp(-np.arange(100) / 8.0) + 0.1
    result = settling_convergence(e)
    assert result.converged
    e0, ef = e.max(), e[-1]
    band = 0.02 * (e0 - ef)
    i = result.index
    # From the settling index on, every error lies within the band of the tail's mean...
    assert np.all(np.abs(e[i:] - e[i:].mean()) <= band + 1e-12)
    # ...and one step earlier it did not (it is the *first* such index).
    assert np.any(np.abs(e[i - 1 :] - e[i - 1 :].mean()) > band)
    assert result.rms == pytest.approx(e[i])


def test_a_curve_that_keeps_falling_does_not_converge():
    e = np.linspace(1.0, 0.0, 60)
    assert not settling_convergence(e).converged


def test_an_oscillating_curve_does_not_converge():
    k = np.arange(80)
    e = 1.0 + 0.5 * np.sin(k) * (k > 5)
    e[0] = 3.0
    assert not settling_convergence(e).converged


def test_convergence_needs_ten_settled_points():
    short = np.concatenate([[1.0], np.full(9, 0.1)])
    assert not settling_convergence(short).converged
    enough = np.concatenate([[1.0], np.full(10, 0.1)])
    result = settling_convergence(enough)
    assert result.converged and result.index == 1


def test_an_empty_or_non_finite_curve_is_not_converged():
    assert not settling_convergence([]).converged
    assert not settling_convergence([1.0, np.nan] + [0.1] * 20).converged


def test_path_length_is_the_sum_of_euclidean_steps_not_squares():
    points = np.array([[0, 0], [3, 4], [3, 10]], dtype=float)
    np.testing.assert_allclose(cumulative_path_length(points), [0, 5, 11])


def test_min_location_error():
    grid = np.array([[0, 0], [1, 0], [0, 2]], dtype=float)
    assert min_location_error(grid, np.array([3.0, 1.0, 2.0]), np.array([0.0, 0.0])) == pytest.approx(1.0)
