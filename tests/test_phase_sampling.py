"""Inverse-CDF sampling against exact CDFs (chi-square, Bonferroni-corrected)."""

from __future__ import annotations

import mpmath
import numpy as np
import pytest
from scipy import integrate, stats

from chi2 import chi2_pvalue, expected_probabilities, observed_counts
from phase_cases import all_phase_functions
from renderer.phase import HenyeyGreenstein, Isotropic, Mixture, Tabulated, VonMisesFisher

mpmath.mp.dps = 50
PHASES = all_phase_functions()
CASES = [(p, dtype) for p in PHASES for dtype in (np.float32, np.float64)]
SAMPLES = 200_000
#: Family-wise false-alarm rate 1 %, split over every case of this module.
ALPHA = 0.01 / (len(CASES) + 2)


def exact_cdf(phase, mu):
    """P(cos theta <= mu) in 50-digit arithmetic (closed forms, no library code)."""
    mu = mpmath.mpf(mu)
    if isinstance(phase, Isotropic):
        return (1 + mu) / 2
    if isinstance(phase, HenyeyGreenstein):
        g = mpmath.mpf(phase.g)
        if g == 0:
            return (1 + mu) / 2
        return (1 - g * g) / (2 * g) * (1 / mpmath.sqrt(1 + g * g - 2 * g * mu) - 1 / (1 + g))
    if isinstance(phase, VonMisesFisher):
        k = mpmath.mpf(phase.kappa)
        if k == 0:
            return (1 + mu) / 2
        return (mpmath.exp(k * mu) - mpmath.exp(-k)) / (mpmath.exp(k) - mpmath.exp(-k))
    if isinstance(phase, Mixture):
        w = mpmath.mpf(phase.weight)
        return w * exact_cdf(phase.first, mu) + (1 - w) * exact_cdf(phase.second, mu)
    raise TypeError(phase)


def exact_bin_probabilities(phase):
    one = mpmath.mpf(1)
    return expected_probabilities(
        lambda t: float(one - exact_cdf(phase, one - mpmath.mpf(t))),
        lambda s: float(exact_cdf(phase, mpmath.mpf(s) - one)),
    )


@pytest.mark.parametrize(
    "phase,dtype", CASES, ids=[f"{p.to_spec()}-{np.dtype(d).name}" for p, d in CASES]
)
def test_sampling_matches_the_exact_distribution(phase, dtype, rng):
    xi = rng.random(SAMPLES, dtype=dtype)
    cos_theta, sin_theta = phase.sample_cos_sin(xi)
    assert cos_theta.dtype == dtype and sin_theta.dtype == dtype
    assert np.all(np.isfinite(cos_theta)) and np.all(np.isfinite(sin_theta))
    assert np.all(np.abs(cos_theta) <= 1.0) and np.all((sin_theta >= 0) & (sin_theta <= 1.0))
    p_value = chi2_pvalue(observed_counts(cos_theta, sin_theta), exact_bin_probabilities(phase))
    assert p_value > ALPHA


@pytest.mark.parametrize("phase", PHASES, ids=[p.to_spec() for p in PHASES])
def test_sampling_is_finite_at_the_ends_of_the_unit_interval(phase):
    for dtype in (np.float32, np.float64):
        xi = np.array([0.0, np.finfo(dtype).tiny, 1e-7, 0.5, 1 - 1e-7, 1 - np.finfo(dtype).eps], dtype=dtype)
        c, s = phase.sample_cos_sin(xi)
        assert np.all(np.isfinite(c)) and np.all(np.isfinite(s))
        np.testing.assert_allclose(c * c + s * s, 1.0, atol=1e-5 if dtype == np.float32 else 1e-12)


@pytest.mark.parametrize("phase", [HenyeyGreenstein(0.7), VonMisesFisher(-10.0), Isotropic()],
                         ids=["hg", "vmf-back", "iso"])
def test_single_lobe_sampling_is_a_monotone_inverse_cdf(phase):
    xi = np.linspace(0.0, 1.0, 10001)[:-1]
    c = phase.sample_cos_theta(xi)
    assert np.all(np.diff(c) >= 0.0)


def test_tabulated_sampling_matches_its_pdf(rng):
    table = Tabulated.from_phase(Mixture(0.8, VonMisesFisher(10.0), HenyeyGreenstein(-0.4)), n_theta=91)

    def mass(lo, hi):
        value, _ = integrate.quad(lambda mu: 2 * np.pi * table.pdf(np.array(mu)), lo, hi,
                                  points=[m for m in table._mu if lo < m < hi][:50], limit=200)
        return value

    edges = np.cos(np.linspace(np.pi, 0.0, 61))
    edges[0], edges[-1] = -1.0, 1.0
    probabilities = np.array([mass(a, b) for a, b in zip(edges[:-1], edges[1:])])
    for dtype in (np.float32, np.float64):
        c = table.sample_cos_theta(rng.random(SAMPLES, dtype=dtype))
        observed, _ = np.histogram(c.astype(np.float64), bins=edges)
        assert chi2_pvalue(observed, probabilities) > ALPHA


def test_vmf_sampling_agrees_with_scipy_samples(rng):
    # A second, independent sampler: scipy's vonmises_fisher (Wood 1994).
    kappa = 7.5
    ours = VonMisesFisher(kappa).sample_cos_theta(rng.random(SAMPLES))
    theirs = stats.vonmises_fisher([0, 0, 1], kappa).rvs(SAMPLES, random_state=rng)[:, 2]
    assert stats.ks_2samp(ours, theirs).pvalue > ALPHA
