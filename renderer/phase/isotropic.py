"""The isotropic phase function, p = 1 / (4 pi)."""

from __future__ import annotations

import math

from renderer.arraymath import NUMPY, ArrayNamespace
from renderer.phase.base import PhaseFunction, sin_from_one_minus_plus

__all__ = ["Isotropic"]

_INV_4PI = 1.0 / (4.0 * math.pi)


class Isotropic(PhaseFunction):
    """Scattering with equal probability into every direction."""

    __slots__ = ()

    def __eq__(self, other):
        return isinstance(other, Isotropic)

    def __hash__(self):
        return hash("iso")

    def pdf(self, cos_theta, xp: ArrayNamespace = NUMPY):
        return cos_theta * 0.0 + _INV_4PI

    def sample_cos_sin(self, xi, xp: ArrayNamespace = NUMPY):
        t = 2.0 * (1.0 - xi)  # 1 - cos, exact near the forward pole
        s = 2.0 * xi  # 1 + cos, exact near the backward pole
        return 2.0 * xi - 1.0, sin_from_one_minus_plus(t, s, xp)

    @property
    def mean_cosine(self) -> float:
        return 0.0

    @property
    def second_moment(self) -> float:
        return 1.0 / 3.0

    def to_spec(self) -> str:
        return "iso"
