"""Likelihoods: the profiled exposure and band offsets are exact on noise-free data."""

import math

import numpy as np
import pytest

from fitting.likelihood import posterised_log_likelihood, raw_log_likelihood


def _glow(n=64, width=9.0):
    yy, xx = np.mgrid[0:n, 0:n]
    return np.exp(-((xx - 30.3) ** 2 + (yy - 31.1) ** 2) / (2 * width**2)) + 1e-3


def test_raw_scale_is_profiled_exactly_on_noise_free_data():
    model = _glow()
    data = 123.4 * model
    result = raw_log_likelihood(data, np.ones_like(data), np.ones(data.shape, bool), model)
    assert result.scale == pytest.approx(123.4, rel=1e-12)
    assert result.chi2 == pytest.approx(0.0, abs=1e-12)


def test_raw_likelihood_prefers_the_true_model_and_ignores_invalid_pixels(rng):
    model = _glow()
    var = 5.0 + 2.0 * 100 * model
    data = 100 * model + rng.normal(size=model.shape) * np.sqrt(var)
    valid = np.ones(model.shape, bool)
    valid[30:33, 29:32] = False
    data[~valid] = 1e9  # saturated garbage must not matter
    true = raw_log_likelihood(data, var, valid, model)
    wrong = raw_log_likelihood(data, var, valid, _glow(width=10.0))
    assert true.log_likelihood > wrong.log_likelihood + 10
    assert true.chi2 / true.n_pixels == pytest.approx(1.0, abs=0.1)
    scale_stderr = 1.0 / math.sqrt(np.sum((model**2 / var)[valid]))
    assert abs(true.scale - 100.0) < 4.0 * scale_stderr


def test_raw_likelihood_is_finite_for_an_empty_model():
    result = raw_log_likelihood(np.ones((4, 4)), np.ones((4, 4)), np.ones((4, 4), bool), np.zeros((4, 4)))
    assert math.isfinite(result.log_likelihood)


def test_posterised_offsets_are_recovered_and_the_true_model_wins():
    model = _glow()
    step, offset = 0.6, math.log(1e-3) + 0.2
    band = np.clip(np.floor((np.log(model) - offset) / step), 0, 7).astype(int)
    valid = np.ones(model.shape, bool)
    true = posterised_log_likelihood(band, valid, 37.0 * model)  # any model scale
    assert true.nuisance[1] == pytest.approx(step, rel=0.02)
    assert true.nuisance[0] == pytest.approx(offset + math.log(37.0), abs=0.05)
    wrong = posterised_log_likelihood(band, valid, _glow(width=11.0))
    assert true.log_likelihood > wrong.log_likelihood + 50
