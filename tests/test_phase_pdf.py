"""Densities: normalisation, finiteness, precision and independent references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from phase_cases import all_phase_functions
from renderer.phase import HenyeyGreenstein, Mixture, Tabulated, VonMisesFisher
from sphere_quadrature import sphere_integral

PHASES = all_phase_functions()
IDS = [p.to_spec() for p in PHASES]


@pytest.mark.parametrize("phase", PHASES, ids=IDS)
def test_pdf_integrates_to_one(phase):
    # Tolerance 1e-6 (issue 2); the quadrature itself is good to ~1e-12.
    assert sphere_integral(phase.pdf) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("phase", PHASES, ids=IDS)
def test_pdf_is_finite_and_nonnegative_everywhere(phase):
    mu = np.concatenate([[-1.0, -1.0 + 1e-16, -0.5, 0.0, 0.5, 1.0 - 1e-16, 1.0],
                         np.linspace(-1.0, 1.0, 2001)])
    for dtype in (np.float32, np.float64):
        p = phase.pdf(mu.astype(dtype))
        assert p.dtype == dtype
        assert np.all(np.isfinite(p)) and np.all(p >= 0.0)


@pytest.mark.parametrize("phase", PHASES, ids=IDS)
def test_float32_pdf_matches_float64_at_the_same_inputs(phase):
    # float32 cannot represent mu closer than 6e-8 to 1, so "normalised in
    # float32" means: at float32 inputs it returns the float64 value to float32
    # accuracy. Relative 2e-5 covers exp(-k t) with k t up to ~100 (error
    # ~ k t eps32); values below 1e-7 of the peak are compared absolutely.
    mu32 = np.concatenate([np.linspace(-1, 1, 4001), 1.0 - np.geomspace(1e-7, 1, 200),
                           -1.0 + np.geomspace(1e-7, 1, 200)]).astype(np.float32)
    p32 = phase.pdf(mu32).astype(np.float64)
    p64 = phase.pdf(mu32.astype(np.float64))
    assert np.all(np.abs(p32 - p64) <= 2e-5 * p64 + 1e-7 * p64.max())


@pytest.mark.parametrize("g", [-0.95, -0.3, 0.0, 0.5, 0.9, 0.999])
def test_hg_pdf_matches_textbook_formula(g):
    # Eq. (2) evaluated as printed, in float64, away from the peak where the
    # printed form is still accurate.
    mu = np.linspace(-1.0, 0.9, 50)
    textbook = (1 - g * g) / (4 * math.pi * (1 + g * g - 2 * g * mu) ** 1.5)
    np.testing.assert_allclose(HenyeyGreenstein(g).pdf(mu), textbook, rtol=1e-10)


@pytest.mark.parametrize("kappa", [-100.0, -5.0, 0.5, 1.0, 25.0, 300.0])
def test_vmf_pdf_matches_scipy_vonmises_fisher(kappa, rng):
    # scipy.stats.vonmises_fisher is the density per steradian on S^2 (it
    # wants kappa > 0: a backward lobe is the forward one about -z).
    directions = rng.normal(size=(500, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    axis = np.array([0.0, 0.0, 1.0 if kappa > 0 else -1.0])
    reference = stats.vonmises_fisher(axis, abs(kappa)).pdf(directions)
    ours = VonMisesFisher(kappa).pdf(directions[:, 2])
    np.testing.assert_allclose(ours, reference, rtol=1e-9, atol=1e-300)


def test_mixture_pdf_is_the_weighted_sum():
    a, b = VonMisesFisher(25.0), HenyeyGreenstein(-0.3)
    mu = np.linspace(-1, 1, 101)
    np.testing.assert_allclose(Mixture(0.9, a, b).pdf(mu), 0.9 * a.pdf(mu) + 0.1 * b.pdf(mu), rtol=1e-14)


def test_tabulated_pdf_interpolates_linearly_in_cos_theta():
    theta = np.arccos(np.linspace(1.0, -1.0, 5))  # nodes uniform in mu
    table = Tabulated(theta, [5.0, 3.0, 2.0, 1.0, 1.0])
    # values at mu = 1, 0.5, 0, -0.5, -1; normalisation 2 pi * trapezoid (h = 0.5)
    z = 2 * math.pi * 0.25 * (5 + 2 * 3 + 2 * 2 + 2 * 1 + 1)
    np.testing.assert_allclose(table.pdf(np.array([1.0, 0.75, 0.25, -1.0])),
                               np.array([5.0, 4.0, 2.5, 1.0]) / z, rtol=1e-13)


@pytest.mark.parametrize("bad", [
    dict(theta_rad=[0.0, 1.0], values=[1.0, 1.0]),          # does not reach pi
    dict(theta_rad=[0.0, math.pi], values=[1.0, -1.0]),     # negative density
    dict(theta_rad=[0.0, math.pi], values=[0.0, 0.0]),      # no mass
    dict(theta_rad=[math.pi, 0.0], values=[1.0, 1.0]),      # not increasing
    dict(theta_rad=[0.0, math.pi], values=[1.0, np.nan]),   # not finite
])
def test_tabulated_rejects_bad_tables_with_a_reason(bad):
    with pytest.raises(ValueError, match="theta_rad|values"):
        Tabulated(**bad)
