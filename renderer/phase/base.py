"""The phase-function interface and the moment functionals of Sec. 3 and 7.1.

Every phase function in slabfit is rotationally symmetric about the incident
direction, so it is a density ``p(cos_theta)`` per steradian on the sphere,
normalised as ``2 pi int_{-1}^{1} p(mu) d mu = 1``. ``theta`` is the angle
between the incident propagation direction and the scattered direction:
``cos_theta = 1`` is forward scattering.

The functionals are those of the reference paper (Gkioulekas et al. 2013):

* ``mean_cosine``     C-bar, Eq. (5), in [-1, 1];
* ``second_moment``   M_C, Eq. (6), in [0, 1];
* ``variance``        V_C = M_C - C-bar^2, Eq. (8);
* ``D_C``             1 / sqrt(1 - M_C), Eq. (9), the horizontal
                      (sharpness) axis of the appearance space, in [1, inf);
* ``C2``              C-bar^2, the vertical (diffusion) axis, Sec. 7.1;
* ``kappa_from_moments``  2 C-bar / (1 - M_C), Eq. (4); exact for a vMF lobe.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

from renderer.arraymath import NUMPY, ArrayNamespace

__all__ = ["PhaseFunction", "ParameterRangeError"]


class ParameterRangeError(ValueError):
    """A phase-function parameter outside the range the library supports."""


def check_range(name: str, value: float, lo: float, hi: float) -> float:
    """``value`` as a float, or a :class:`ParameterRangeError` naming it.

    Parameters
    ----------
    name : str
        How the parameter is spelled for the user (``"hg g"``, ``"vmf kappa"``).
    value : float
        The value to check; NaN and inf are rejected.
    lo, hi : float
        The closed range accepted.
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterRangeError(f"`{name}` must be a number, got {value!r}") from None
    if not (lo <= x <= hi):  # also rejects NaN
        raise ParameterRangeError(f"`{name}` = {value!r} is outside the valid range [{lo:g}, {hi:g}]")
    return x + 0.0  # normalise -0.0


class PhaseFunction(ABC):
    """A rotationally symmetric phase function ``p(cos_theta)``.

    Subclasses give the density, the inverse-CDF sampler and the first two
    moments of ``cos_theta``; the paper's functionals follow from those. The
    density and the sampler take an array namespace ``xp``
    (:data:`renderer.arraymath.NUMPY` by default) so that the same code runs
    on numpy arrays and inside Dr.Jit kernels.
    """

    # -- what each phase function provides ------------------------------------
    @abstractmethod
    def pdf(self, cos_theta, xp: ArrayNamespace = NUMPY):
        """Density per steradian at ``cos_theta`` (array, in [-1, 1])."""

    @abstractmethod
    def sample_cos_sin(self, xi, xp: ArrayNamespace = NUMPY):
        """Inverse-CDF sample of the scattering angle.

        Parameters
        ----------
        xi : array
            Uniform random numbers in [0, 1).
        xp : ArrayNamespace
            The array operations to use.

        Returns
        -------
        cos_theta, sin_theta : array
            ``sin_theta`` is computed from ``1 - cos_theta`` and ``1 + cos_theta``
            directly, so it keeps full relative precision for sharp lobes.
        """

    @property
    @abstractmethod
    def mean_cosine(self) -> float:
        """C-bar, Eq. (5)."""

    @property
    @abstractmethod
    def second_moment(self) -> float:
        """M_C, Eq. (6)."""

    @abstractmethod
    def to_spec(self) -> str:
        """The compact text form (see :mod:`renderer.phase.spec`)."""

    # -- derived ----------------------------------------------------------------
    def sample_cos_theta(self, xi, xp: ArrayNamespace = NUMPY):
        """Inverse-CDF sample of ``cos_theta`` for uniform ``xi`` in [0, 1)."""
        return self.sample_cos_sin(xi, xp)[0]

    @property
    def variance(self) -> float:
        """V_C = M_C - C-bar^2, Eq. (8); never negative."""
        return max(self.second_moment - self.mean_cosine**2, 0.0)

    @property
    def D_C(self) -> float:  # noqa: N802 - the paper's symbol
        """D_C = 1 / sqrt(1 - M_C), Eq. (9)."""
        return 1.0 / math.sqrt(max(1.0 - self.second_moment, 1e-300))

    @property
    def C2(self) -> float:  # noqa: N802 - the paper's symbol
        """C-bar^2, the vertical axis of the appearance space (Sec. 7.1)."""
        return self.mean_cosine**2

    @property
    def kappa_from_moments(self) -> float:
        """kappa = 2 C-bar / (1 - M_C), Eq. (4); the vMF lobe with the same ratio."""
        return 2.0 * self.mean_cosine / max(1.0 - self.second_moment, 1e-300)

    def __str__(self) -> str:
        return self.to_spec()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.to_spec()!r})"


def sin_from_one_minus_plus(t, s, xp: ArrayNamespace):
    """``sin(theta)`` from ``t = 1 - cos(theta)`` and ``s = 1 + cos(theta)``."""
    return xp.sqrt(xp.maximum(t * s, 0.0))


def flip_for_backward(sample_forward, param: float, xi, xp: ArrayNamespace):
    """Sample a lobe whose sign parameter may point backwards.

    ``sample_forward(abs_param, xi)`` returns ``t = 1 - cos`` for the forward
    lobe of strength ``abs_param``. A backward lobe is the mirror image
    ``p_param(mu) = p_|param|(-mu)``; sampling it with ``1 - xi`` keeps the map
    from ``xi`` to ``cos_theta`` monotone increasing (a true inverse CDF).
    """
    if param >= 0.0:
        t = sample_forward(abs(param), xi)
        s = 2.0 - t
        return 1.0 - t, sin_from_one_minus_plus(t, s, xp)
    s = sample_forward(abs(param), 1.0 - xi)
    t = 2.0 - s
    return s - 1.0, sin_from_one_minus_plus(t, s, xp)


def one_minus_signed_cos(param: float, cos_theta):
    """``1 - sign(param) cos_theta``: the distance from the lobe's peak direction."""
    return 1.0 - cos_theta if param >= 0.0 else 1.0 + cos_theta
