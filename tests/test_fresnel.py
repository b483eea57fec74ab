"""Unpolarised Fresnel reflectance: closed-form values and symmetries."""

import math

import numpy as np
import pytest

from renderer.fresnel import critical_cos, fresnel_reflectance


def test_normal_incidence_is_the_textbook_value():
    assert float(fresnel_reflectance(np.array(1.0), 1.0, 1.5)) == pytest.approx(0.04, abs=1e-15)
    assert float(fresnel_reflectance(np.array(1.0), 1.5, 1.0)) == pytest.approx(0.04, abs=1e-15)


def test_brewster_angle_has_no_p_reflection():
    theta_b = math.atan(1.5)
    cos_t = math.cos(math.asin(math.sin(theta_b) / 1.5))
    rs = (math.cos(theta_b) - 1.5 * cos_t) / (math.cos(theta_b) + 1.5 * cos_t)
    assert float(fresnel_reflectance(np.array(math.cos(theta_b)), 1.0, 1.5)) == pytest.approx(rs**2 / 2)


def test_reflectance_is_the_same_from_both_sides():
    # Stokes relations: R(theta_i, air->glass) = R(theta_t, glass->air).
    theta_i = np.linspace(0.0, 1.5, 50)
    theta_t = np.arcsin(np.sin(theta_i) / 1.5)
    np.testing.assert_allclose(fresnel_reflectance(np.cos(theta_i), 1.0, 1.5),
                               fresnel_reflectance(np.cos(theta_t), 1.5, 1.0), rtol=1e-12)


def test_total_internal_reflection_beyond_the_critical_angle():
    c = critical_cos(1.5, 1.0)
    assert c == pytest.approx(math.sqrt(1 - 1 / 2.25))
    cos_i = np.array([0.0, c * 0.999, c * 1.001, 1.0])
    r = fresnel_reflectance(cos_i, 1.5, 1.0)
    assert r[0] == 1.0 and r[1] == 1.0 and r[2] < 1.0 and r[3] == pytest.approx(0.04)
    assert np.all(np.isfinite(r))
