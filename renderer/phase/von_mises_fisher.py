"""The von Mises-Fisher lobe, Eq. (3), its sampling, Eq. (13), and Eq. (12).

    p_vMF(theta) = kappa / (4 pi sinh kappa) exp(kappa cos theta)

[Fisher1953]_; a negative ``kappa`` is the mirror-image backward lobe
(``../shared/spec/measurement.md``). Eq. (3) as printed has ``2 pi`` in the
denominator; with the paper's own normalisation (Eq. 5 and 6 integrate
``2 pi p sin theta d theta``, so ``2 pi int p d mu = 1``) the constant must be
``4 pi``, which is also the standard vMF constant on the 2-sphere
(``scipy.stats.vonmises_fisher``; checked in the tests). Moments, with the Langevin function
L(kappa) = coth(kappa) - 1/kappa:

    C-bar = L(kappa),            Eq. (5), and so C-bar^2 = L(kappa)^2, Eq. (12)
    M_C   = 1 - 2 L(kappa)/kappa  Eq. (6); Eq. (4) then returns kappa exactly.

Numerics. With k = |kappa| and t = 1 - sign(kappa) cos theta the density is
written ``k / (2 pi (1 - exp(-2k))) exp(-k t)`` (the same function), which neither overflows for
k = 1e4 nor loses digits for k -> 0 (a series takes over below k = 0.05). The
sampler is Eq. (13) rearranged to

    t = -log1p(-(1 - xi) (1 - exp(-2k))) / k,

exact for k -> 0 (``t = 2 (1 - xi)``) and for k -> inf (``t = -log(xi) / k``).
"""

from __future__ import annotations

import math

import numpy as np

from renderer.arraymath import NUMPY, ArrayNamespace
from renderer.phase.base import (
    PhaseFunction,
    check_range,
    flip_for_backward,
    one_minus_signed_cos,
)

__all__ = [
    "VonMisesFisher",
    "KAPPA_MAX",
    "langevin",
    "vmf_c2",
    "vmf_kappa_from_mean_cosine",
]

#: Largest |kappa| the library accepts (and tests for NaN/inf and normalisation).
KAPPA_MAX = 1.0e4

_SERIES_BELOW = 0.05
_INV_2PI = 1.0 / (2.0 * math.pi)


def _k_over_one_minus_exp(k, xp: ArrayNamespace):
    """k / (1 - exp(-2k)) for k >= 0, with its Bernoulli series near 0."""
    k2 = k * k
    series = 0.5 + 0.5 * k + k2 * (1.0 / 6.0 - k2 * (1.0 / 90.0 - k2 * (1.0 / 945.0)))
    small = k < _SERIES_BELOW
    k_safe = xp.where(small, 1.0, k)
    direct = k_safe / (-xp.expm1(-2.0 * k_safe))
    return xp.where(small, series, direct)


class VonMisesFisher(PhaseFunction):
    """vMF(kappa), Eq. (3); ``kappa`` in [-1e4, 1e4], negative is backward."""

    __slots__ = ("kappa",)

    def __init__(self, kappa: float):
        self.kappa = check_range("vmf kappa", kappa, -KAPPA_MAX, KAPPA_MAX)

    def __eq__(self, other):
        return isinstance(other, VonMisesFisher) and other.kappa == self.kappa

    def __hash__(self):
        return hash(("vmf", self.kappa))

    def pdf(self, cos_theta, xp: ArrayNamespace = NUMPY):
        k = xp.param(abs(self.kappa), cos_theta)
        t = xp.maximum(one_minus_signed_cos(self.kappa, cos_theta), 0.0)
        return (_INV_2PI * _k_over_one_minus_exp(k, xp)) * xp.exp(-k * t)

    def sample_cos_sin(self, xi, xp: ArrayNamespace = NUMPY):
        def forward_t(k_value, u):
            # Below 1e-20 the lobe is isotropic to any floating-point precision;
            # the floor keeps k = 0 from dividing 0 by 0.
            k = xp.param(max(k_value, 1e-20), u)
            a = (1.0 - u) * (-xp.expm1(-2.0 * k))
            t = -xp.log1p(-a) / k
            return xp.clip(t, 0.0, 2.0)

        return flip_for_backward(forward_t, self.kappa, xi, xp)

    @property
    def mean_cosine(self) -> float:
        return float(langevin(self.kappa))

    @property
    def second_moment(self) -> float:
        return float(1.0 - 2.0 * _langevin_over_kappa(self.kappa))

    def to_spec(self) -> str:
        from renderer.phase.spec import format_number

        return f"vmf:{format_number(self.kappa)}"


def _langevin_over_kappa(kappa):
    """L(kappa) / kappa, even in kappa; 1/3 at kappa = 0."""
    k = np.abs(np.asarray(kappa, dtype=np.float64))
    k2 = k * k
    series = 1.0 / 3.0 - k2 * (1.0 / 45.0 - k2 * (2.0 / 945.0 - k2 * (1.0 / 4725.0)))
    small = k < 1e-2
    k_safe = np.where(small, 1.0, k)
    direct = (1.0 / np.tanh(k_safe) - 1.0 / k_safe) / k_safe
    return np.where(small, series, direct)


def langevin(kappa):
    """The Langevin function coth(kappa) - 1/kappa: the vMF mean cosine.

    Parameters
    ----------
    kappa : array_like
        vMF concentration, any real value (odd function, L(0) = 0).

    Returns
    -------
    ndarray
        C-bar in (-1, 1), float64.
    """
    kappa = np.asarray(kappa, dtype=np.float64)
    return kappa * _langevin_over_kappa(kappa)


def vmf_c2(kappa):
    """C-bar^2 = (coth(kappa) - 1/kappa)^2, Eq. (12)."""
    return langevin(kappa) ** 2


def vmf_kappa_from_mean_cosine(mean_cosine, tol: float = 1e-13, max_iter: int = 50):
    """Invert the Langevin function: the vMF kappa with a given C-bar.

    Starts from Cohen's Pade approximant kappa ~ C (3 - C^2) / (1 - C^2) and
    refines with Newton's method on L(kappa) - C (L' = 1/kappa^2 - 1/sinh^2).

    Parameters
    ----------
    mean_cosine : array_like
        Target C-bar in (-1, 1).
    tol : float
        Relative tolerance on kappa.
    max_iter : int
        Newton iterations at most.

    Returns
    -------
    ndarray
        kappa, float64, clipped to [-KAPPA_MAX, KAPPA_MAX].
    """
    c = np.asarray(mean_cosine, dtype=np.float64)
    if np.any(~np.isfinite(c)) or np.any(np.abs(c) >= 1.0):
        raise ValueError("`mean_cosine` must lie strictly inside (-1, 1)")
    kappa = c * (3.0 - c * c) / (1.0 - c * c)
    for _ in range(max_iter):
        k = np.abs(kappa)
        small = k < 1e-2
        k_safe = np.where(small, 1.0, k)
        # d L / d kappa, even in kappa; its series near 0 is 1/3 - kappa^2/15
        # 1 / sinh^2 k = 4 e^-2k / (1 - e^-2k)^2, which cannot overflow
        e2k = np.exp(-2.0 * k_safe)
        slope = np.where(small, 1.0 / 3.0 - k * k / 15.0,
                         1.0 / k_safe**2 - 4.0 * e2k / (-np.expm1(-2.0 * k_safe)) ** 2)
        step = (langevin(kappa) - c) / np.maximum(slope, 1e-300)
        kappa = kappa - step
        if np.all(np.abs(step) <= tol * np.maximum(np.abs(kappa), 1e-300)):
            break
    return np.clip(kappa, -KAPPA_MAX, KAPPA_MAX)
