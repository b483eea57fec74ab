"""The Henyey-Greenstein lobe, Eq. (2) of the reference paper.

    p_HG(theta) = (1 - g^2) / (4 pi (1 + g^2 - 2 g cos theta)^(3/2))

[HenyeyGreenstein1941]_. ``g`` is the mean cosine: C-bar = g, and the second
Legendre moment of HG is g^2, so M_C = (1 + 2 g^2) / 3.

Numerics. The denominator is evaluated as ``(1 - |g|)^2 + 2 |g| t`` with
``t = 1 - sign(g) cos theta``, which has no cancellation near the peak (the
textbook form loses all digits for g -> 1 in float32). The inverse CDF is
written, for g >= 0, as

    1 - cos theta = (1 - g)(1 - xi)(S + 1 - g) / (1 - g + 2 g xi),
    S = (1 - g^2) / (1 - g + 2 g xi),

which is algebraically the usual inverse but has no division by g (g = 0 gives
the isotropic ``cos theta = 2 xi - 1``) and no cancellation; a backward lobe is
the mirror image (``renderer.phase.base.flip_for_backward``).
"""

from __future__ import annotations

import math

from renderer.arraymath import NUMPY, ArrayNamespace
from renderer.phase.base import (
    PhaseFunction,
    check_range,
    flip_for_backward,
    one_minus_signed_cos,
)

__all__ = ["HenyeyGreenstein", "G_MAX"]

#: Largest |g| the library accepts (and tests for NaN/inf and normalisation).
G_MAX = 0.999

_INV_4PI = 1.0 / (4.0 * math.pi)


class HenyeyGreenstein(PhaseFunction):
    """HG(g), Eq. (2); ``g`` in [-0.999, 0.999], negative g is a backward lobe."""

    __slots__ = ("g",)

    def __init__(self, g: float):
        self.g = check_range("hg g", g, -G_MAX, G_MAX)

    def __eq__(self, other):
        return isinstance(other, HenyeyGreenstein) and other.g == self.g

    def __hash__(self):
        return hash(("hg", self.g))

    def pdf(self, cos_theta, xp: ArrayNamespace = NUMPY):
        # 1 - |g| is formed in float64 before any cast: in float32, 1 - g(float32)
        # would carry g's own rounding (6e-5 relative at g = 0.999).
        a = xp.param(abs(self.g), cos_theta)
        one_minus_a = xp.param(1.0 - abs(self.g), cos_theta)
        norm = xp.param(_INV_4PI * (1.0 - self.g * self.g), cos_theta)
        t = one_minus_signed_cos(self.g, cos_theta)
        denom = one_minus_a * one_minus_a + 2.0 * a * xp.maximum(t, 0.0)
        return norm / (denom * xp.sqrt(denom))

    def sample_cos_sin(self, xi, xp: ArrayNamespace = NUMPY):
        def forward_t(a_value, u):
            a = xp.param(a_value, u)
            one_minus_a = xp.param(1.0 - a_value, u)
            one_minus_a2 = xp.param(1.0 - a_value * a_value, u)
            denom = one_minus_a + 2.0 * a * u
            big_s = one_minus_a2 / denom
            t = one_minus_a * (1.0 - u) * (big_s + one_minus_a) / denom
            return xp.clip(t, 0.0, 2.0)

        return flip_for_backward(forward_t, self.g, xi, xp)

    @property
    def mean_cosine(self) -> float:
        return self.g

    @property
    def second_moment(self) -> float:
        return (1.0 + 2.0 * self.g * self.g) / 3.0

    def to_spec(self) -> str:
        from renderer.phase.spec import format_number

        return f"hg:{format_number(self.g)}"
