"""Unpolarised Fresnel reflectance of a smooth dielectric boundary.

For light inside a medium of index ``n_inside`` meeting a boundary with a
medium of index ``n_outside`` at ``cos_i`` from the normal, the reflectance is
the mean of the s and p reflectances [BornWolf1999]_ (Sec. 1.5), and 1 beyond
the critical angle (total internal reflection). Polarisation is not tracked:
the product's laser and camera are unpolarised, and the slab tracer says so
in what it skipped.
"""

from __future__ import annotations

import math

from renderer.arraymath import NUMPY, ArrayNamespace

__all__ = ["fresnel_reflectance", "refracted_cos"]


def refracted_cos(cos_i, eta, xp: ArrayNamespace = NUMPY):
    """cos of the refracted angle, or 0 under total internal reflection.

    Parameters
    ----------
    cos_i : array
        Cosine of the angle of incidence, in [0, 1].
    eta : float
        ``n_outside / n_inside`` (the index ratio across the boundary).
    """
    sin2_t = (1.0 - cos_i * cos_i) * (1.0 / (eta * eta))
    return xp.sqrt(xp.maximum(1.0 - sin2_t, 0.0))


def fresnel_reflectance(cos_i, n_inside: float, n_outside: float, xp: ArrayNamespace = NUMPY):
    """Unpolarised reflectance, in [0, 1], total internal reflection included.

    Parameters
    ----------
    cos_i : array
        |cos| of the angle between the ray and the normal, in [0, 1].
    n_inside, n_outside : float
        Refractive indices on the side the light comes from and beyond.
    """
    eta = n_outside / n_inside
    if eta == 1.0:
        return cos_i * 0.0
    cos_i = xp.clip(cos_i, 0.0, 1.0)
    cos_t = refracted_cos(cos_i, eta, xp)
    rs = (cos_i - eta * cos_t) / xp.maximum(cos_i + eta * cos_t, 1e-30)
    rp = (eta * cos_i - cos_t) / xp.maximum(eta * cos_i + cos_t, 1e-30)
    r = 0.5 * (rs * rs + rp * rp)
    tir = (1.0 - cos_i * cos_i) >= eta * eta
    return xp.where(tir, 1.0, xp.clip(r, 0.0, 1.0))


def normal_incidence_reflectance(n_inside: float, n_outside: float) -> float:
    """((n1 - n2) / (n1 + n2))^2."""
    return ((n_inside - n_outside) / (n_inside + n_outside)) ** 2


def critical_cos(n_inside: float, n_outside: float) -> float:
    """cos of the critical angle (0 when there is none)."""
    if n_outside >= n_inside:
        return 0.0
    return math.sqrt(1.0 - (n_outside / n_inside) ** 2)
