"""The entry point as a nuisance parameter: bilinear shifts and the profiled likelihood (issue 5)."""

from __future__ import annotations

import numpy as np
import pytest

from fitting.entry_point import bilinear_shift, profile_entry_shift
from fitting.likelihood import raw_log_likelihood


def _glow(shape=(40, 40), centre=(20.0, 20.0), width=4.0):
    rows, cols = np.mgrid[0:shape[0], 0:shape[1]]
    return np.exp(-((cols - centre[0]) ** 2 + (rows - centre[1]) ** 2) / (2 * width**2))


def test_bilinear_shift_moves_content_by_the_shift():
    a = _glow()
    moved = bilinear_shift(a, 1.3, -0.6)
    cols = np.arange(40)
    com_x = np.sum(moved * cols[None, :]) / moved.sum()
    com_y = np.sum(moved * cols[:, None]) / moved.sum()
    assert com_x == pytest.approx(21.3, abs=0.02) and com_y == pytest.approx(19.4, abs=0.02)
    assert np.array_equal(bilinear_shift(a, 0.0, 0.0), a)
    assert np.allclose(bilinear_shift(a, 2.0, 3.0)[10:30, 10:30], a[7:27, 8:28])


def test_shifted_variance_is_the_variance_of_the_interpolated_noise(rng):
    # independent pixels of variance 1: a half-pixel bilinear shift in x and y averages four of them
    var = np.ones((30, 30))
    assert np.allclose(bilinear_shift(var, 0.5, 0.5, squared_weights=True)[2:-2, 2:-2], 0.25)
    noise = rng.normal(size=(4000, 30, 30))
    shifted = np.array([bilinear_shift(n, 0.5, 0.5) for n in noise[:, :, :]])
    assert np.var(shifted[:, 10, 10]) == pytest.approx(0.25, rel=0.1)


def test_profiled_shift_recovers_a_misregistered_entry_point(rng):
    truth = _glow(centre=(20.6, 19.7))
    scale = 2000.0
    data_var = scale * truth + 4.0
    data = scale * truth + rng.normal(size=truth.shape) * np.sqrt(data_var)
    valid = np.ones(truth.shape, dtype=bool)
    render = _glow(centre=(20.0, 20.0))  # placed at the estimate, 0.6 px and -0.3 px off
    render_var = np.full(truth.shape, 1e-8)

    def score(model, model_var):
        return raw_log_likelihood(data, data_var, valid, model, model_var)

    fixed = score(render, render_var)
    profiled, (dx, dy) = profile_entry_shift(score, render, render_var, sigma_px=0.5)
    assert dx == pytest.approx(0.6, abs=0.1) and dy == pytest.approx(-0.3, abs=0.1)
    assert profiled.log_likelihood > fixed.log_likelihood + 10
    assert profiled.nuisance[-2:] == pytest.approx((dx, dy))


def test_a_known_entry_point_is_not_moved(rng):
    render = _glow()
    data = 100 * render
    calls = []

    def score(model, model_var):
        calls.append(1)
        return raw_log_likelihood(data, data + 1.0, np.ones(data.shape, bool), model, model_var)

    result, shift = profile_entry_shift(score, render, np.zeros_like(render), sigma_px=0.0)
    assert shift == (0.0, 0.0) and len(calls) == 1 and result.nuisance[-2:] == (0.0, 0.0)
