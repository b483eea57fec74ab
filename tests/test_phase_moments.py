"""Moment functionals, Eq. (4)-(9) and (12), against quadrature and identities."""

from __future__ import annotations

import math

import numpy as np
import pytest

from phase_cases import all_phase_functions
from renderer.phase import (
    HenyeyGreenstein,
    Isotropic,
    Mixture,
    Tabulated,
    VonMisesFisher,
    langevin,
    vmf_c2,
    vmf_kappa_from_mean_cosine,
)
from sphere_quadrature import sphere_integral

PHASES = all_phase_functions()
IDS = [p.to_spec() for p in PHASES]


@pytest.mark.parametrize("phase", PHASES, ids=IDS)
def test_analytic_moments_match_quadrature_of_the_pdf(phase):
    # Quadrature good to ~1e-12 (see sphere_quadrature); 1e-9 leaves margin.
    c_bar = sphere_integral(lambda mu: mu * phase.pdf(mu))
    m_c = sphere_integral(lambda mu: mu * mu * phase.pdf(mu))
    v_c = sphere_integral(lambda mu: (mu - c_bar) ** 2 * phase.pdf(mu))
    assert phase.mean_cosine == pytest.approx(c_bar, abs=1e-9)
    assert phase.second_moment == pytest.approx(m_c, abs=1e-9)
    assert phase.variance == pytest.approx(v_c, abs=1e-9)
    assert phase.D_C == pytest.approx(1.0 / math.sqrt(1.0 - m_c), rel=1e-6)
    assert phase.C2 == pytest.approx(c_bar**2, abs=1e-9)


@pytest.mark.parametrize("g", [-0.999, -0.5, 0.0, 0.3, 0.9, 0.999])
def test_hg_moments_follow_the_legendre_identities(g):
    # HG's Legendre coefficients are g^l: <P1> = g, <P2> = (3 M_C - 1)/2 = g^2.
    hg = HenyeyGreenstein(g)
    m_c = sphere_integral(lambda mu: mu * mu * hg.pdf(mu))
    assert sphere_integral(lambda mu: mu * hg.pdf(mu)) == pytest.approx(g, abs=1e-9)
    assert m_c == pytest.approx((1 + 2 * g * g) / 3, abs=1e-9)
    assert (3 * m_c - 1) / 2 == pytest.approx(g * g, abs=1e-9)


@pytest.mark.parametrize("kappa", [-1e4, -25.0, -1e-7, 0.0, 1e-7, 0.5, 5.0, 100.0, 1e4])
def test_eq4_recovers_kappa_of_a_vmf_lobe(kappa):
    vmf = VonMisesFisher(kappa)
    if kappa == 0.0:
        assert vmf.kappa_from_moments == 0.0
    else:
        assert vmf.kappa_from_moments == pytest.approx(kappa, rel=1e-9)


def test_eq12_is_the_squared_langevin_function():
    kappa = np.array([1e-8, 1e-3, 0.1, 1.0, 5.0, 25.0, 100.0])
    expected = (1.0 / np.tanh(kappa) - 1.0 / kappa) ** 2
    # The direct form loses digits below kappa ~ 1e-3; there, the series value.
    expected[:2] = (kappa[:2] / 3.0) ** 2
    np.testing.assert_allclose(vmf_c2(kappa), expected, rtol=1e-6)
    np.testing.assert_allclose(vmf_c2(-kappa), vmf_c2(kappa), rtol=0)
    assert VonMisesFisher(25.0).C2 == pytest.approx(float(vmf_c2(25.0)), rel=1e-15)


def test_inverse_langevin_round_trips():
    c = np.array([-0.99, -0.5, -1e-9, 0.0, 1e-6, 0.2, 0.6364, 0.9, 0.99, 0.9999])
    kappa = vmf_kappa_from_mean_cosine(c)
    np.testing.assert_allclose(langevin(kappa), c, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="mean_cosine"):
        vmf_kappa_from_mean_cosine(1.0)


def test_isotropic_and_mixture_functionals():
    iso = Isotropic()
    assert (iso.mean_cosine, iso.second_moment) == (0.0, pytest.approx(1 / 3))
    assert iso.D_C == pytest.approx(math.sqrt(1.5))
    mix = Mixture(0.9, VonMisesFisher(25.0), HenyeyGreenstein(-0.3))
    assert mix.mean_cosine == pytest.approx(0.9 * 0.96 - 0.03, abs=1e-12)


def _piecewise_gauss(table, power):
    """2 pi int mu^power p(mu) dmu, 3-point Gauss-Legendre per segment (exact: degree <= 3)."""
    nodes, weights = np.polynomial.legendre.leggauss(3)
    mu = np.sort(np.cos(table.theta_rad))
    lo, hi = mu[:-1, None], mu[1:, None]
    x = 0.5 * (hi - lo) * nodes + 0.5 * (hi + lo)
    return 2 * np.pi * np.sum(0.5 * (hi - lo) * weights * x**power * table.pdf(x))


def test_tabulated_moments_are_exact_for_its_own_interpolant():
    table = Tabulated.from_phase(VonMisesFisher(5.0), n_theta=721)
    assert _piecewise_gauss(table, 0) == pytest.approx(1.0, abs=1e-12)
    assert table.mean_cosine == pytest.approx(_piecewise_gauss(table, 1), abs=1e-12)
    assert table.second_moment == pytest.approx(_piecewise_gauss(table, 2), abs=1e-12)
    # and close to the lobe it tabulates (a 0.25 degree grid)
    assert table.mean_cosine == pytest.approx(VonMisesFisher(5.0).mean_cosine, abs=1e-4)
