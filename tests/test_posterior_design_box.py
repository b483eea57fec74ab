"""The posterior's design box (``fitting.posterior`` step 1): its width per axis is the marginal's."""

from __future__ import annotations

import numpy as np
from scipy import integrate

from fitting.posterior import PRIOR_PRECISION, _marginal_variance


def test_marginal_variance_is_the_quadrature_variance_of_the_gaussians_marginal():
    # a correlated curvature (correlation -0.9 of the Gaussian): the marginal of x is wider than the
    # conditional 1 / H_xx by 1 / (1 - 0.9^2) = 5.3x in variance
    hessian = np.array([[400.0, 360.0], [360.0, 400.0]]) - PRIOR_PRECISION * np.eye(2)
    h = hessian + PRIOR_PRECISION * np.eye(2)  # what the box sees (the prior's precision is added)

    def density(y, x):
        v = np.array([x, y])
        return np.exp(-0.5 * v @ h @ v)

    limit = 1.5  # 13 marginal sigmas (sigma 0.115): the truncated tails are below 1e-30
    norm = integrate.dblquad(density, -limit, limit, -limit, limit, epsabs=1e-10)[0]
    second = integrate.dblquad(lambda y, x: x * x * density(y, x), -limit, limit, -limit, limit, epsabs=1e-12)[0]
    variance = _marginal_variance(hessian)
    np.testing.assert_allclose(variance[0], second / norm, rtol=1e-6)
    assert variance[0] > 5.0 / h[0, 0]


def test_marginal_variance_of_a_flat_or_negatively_curved_axis_is_bounded_by_the_prior():
    # a flat axis (a parameter the glow ignores) and a noisy negative curvature: no inf, no NaN, and
    # no wider than the uniform prior's variance over a unit range
    variance = _marginal_variance(np.array([[0.0, 0.0], [0.0, -50.0]]))
    np.testing.assert_allclose(variance, [1.0 / PRIOR_PRECISION] * 2)
