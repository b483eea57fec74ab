"""A phase function tabulated on a grid of scattering angles (Sec. 7.2).

The learned phase-function metric of Sec. 7.2 compares phase functions as
vectors of values on a theta grid; this class turns such a vector back into a
phase function that can be rendered, sampled and measured.

Definition. Between grid nodes the density is linear in ``mu = cos theta``.
With that choice every quantity the library needs is exact rather than
approximate: the normalisation and the moments C-bar and M_C (integrals of
polynomials of degree <= 3 on each segment, computed with Simpson's rule,
which is exact there), and the inverse CDF (a quadratic on each segment,
solved in the cancellation-free form ``u = 2 r / (q0 + sqrt(q0^2 + 2 r dq / h))``).
The values given are rescaled so that ``2 pi int p dmu = 1``.
"""

from __future__ import annotations

import math

import numpy as np

from renderer.arraymath import NUMPY, ArrayNamespace
from renderer.phase.base import PhaseFunction, sin_from_one_minus_plus

__all__ = ["Tabulated"]


class Tabulated(PhaseFunction):
    """A phase function given by its values on a theta grid.

    Parameters
    ----------
    theta_rad : array_like
        Strictly increasing angles from 0 to pi (radians), at least 2.
    values : array_like
        Non-negative density values at those angles, at any positive scale:
        they are kept as given (``values``, so the text form round-trips
        exactly) and normalised for ``pdf`` and sampling.
    """

    __slots__ = ("theta_rad", "values", "_mu", "_q", "_cdf")

    def __init__(self, theta_rad, values):
        theta = np.asarray(theta_rad, dtype=np.float64)
        q = np.asarray(values, dtype=np.float64)
        if theta.ndim != 1 or q.shape != theta.shape or theta.size < 2:
            raise ValueError(
                "`theta_rad` and `values` must be 1-D arrays of one length >= 2, "
                f"got shapes {theta.shape} and {q.shape}"
            )
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(q))):
            raise ValueError("`theta_rad` and `values` must be finite")
        if np.any(np.diff(theta) <= 0.0):
            raise ValueError("`theta_rad` must be strictly increasing")
        if abs(theta[0]) > 1e-9 or abs(theta[-1] - math.pi) > 1e-9:
            raise ValueError(
                f"`theta_rad` must run from 0 to pi, got [{theta[0]!r}, {theta[-1]!r}]"
            )
        if np.any(q < 0.0):
            raise ValueError("`values` must be non-negative (a density)")
        mu = np.cos(theta[::-1])
        mu[0], mu[-1] = -1.0, 1.0
        q_mu = q[::-1]
        seg_mass = 2.0 * math.pi * 0.5 * (q_mu[:-1] + q_mu[1:]) * np.diff(mu)
        total = float(seg_mass.sum())
        if not total > 0.0:
            raise ValueError("`values` integrate to zero; a phase function needs mass")
        self.theta_rad = theta
        self.values = q
        self._mu = mu
        self._q = q_mu / total
        self._cdf = np.concatenate(([0.0], np.cumsum(seg_mass / total)))
        self._cdf[-1] = 1.0

    @classmethod
    def from_phase(cls, phase: PhaseFunction, n_theta: int = 181) -> "Tabulated":
        """Tabulate ``phase`` on ``n_theta`` equally spaced angles in [0, pi]."""
        theta = np.linspace(0.0, math.pi, int(n_theta))
        return cls(theta, phase.pdf(np.cos(theta)))

    def __eq__(self, other):
        return (
            isinstance(other, Tabulated)
            and np.array_equal(other.theta_rad, self.theta_rad)
            and np.array_equal(other.values, self.values)
        )

    def __hash__(self):
        return hash(("tab", self.theta_rad.tobytes(), self.values.tobytes()))

    def pdf(self, cos_theta, xp: ArrayNamespace = NUMPY):
        mu = xp.table(self._mu, cos_theta)
        q = xp.table(self._q, cos_theta)
        x = xp.clip(cos_theta, -1.0, 1.0)
        i = xp.interval(mu, x)
        m0, m1 = xp.lookup(mu, i), xp.lookup(mu, i + 1)
        q0, q1 = xp.lookup(q, i), xp.lookup(q, i + 1)
        f = xp.clip((x - m0) / (m1 - m0), 0.0, 1.0)
        return q0 + (q1 - q0) * f

    def sample_cos_sin(self, xi, xp: ArrayNamespace = NUMPY):
        mu = xp.table(self._mu, xi)
        q = xp.table(self._q, xi)
        cdf = xp.table(self._cdf, xi)
        i = xp.interval(cdf, xi)
        m0, m1 = xp.lookup(mu, i), xp.lookup(mu, i + 1)
        q0, q1 = xp.lookup(q, i), xp.lookup(q, i + 1)
        h = m1 - m0
        r = xp.maximum(xi - xp.lookup(cdf, i), 0.0) * (1.0 / (2.0 * math.pi))
        disc = xp.sqrt(xp.maximum(q0 * q0 + 2.0 * r * (q1 - q0) / h, 0.0))
        u = xp.clip(2.0 * r / xp.maximum(q0 + disc, 1e-30), 0.0, h)
        cos_theta = xp.clip(m0 + u, -1.0, 1.0)
        t = xp.clip((1.0 - m0) - u, 0.0, 2.0)
        s = xp.clip((1.0 + m0) + u, 0.0, 2.0)
        return cos_theta, sin_from_one_minus_plus(t, s, xp)

    def _segment_integral(self, power: int) -> float:
        m0, m1 = self._mu[:-1], self._mu[1:]
        q0, q1 = self._q[:-1], self._q[1:]
        mid = 0.5 * (m0 + m1)
        f = lambda x, q: x**power * q  # noqa: E731
        simpson = (m1 - m0) / 6.0 * (f(m0, q0) + 4.0 * f(mid, 0.5 * (q0 + q1)) + f(m1, q1))
        return float(2.0 * math.pi * simpson.sum())

    @property
    def mean_cosine(self) -> float:
        return self._segment_integral(1)

    @property
    def second_moment(self) -> float:
        return self._segment_integral(2)

    def to_spec(self) -> str:
        from renderer.phase.spec import format_tabulated

        return format_tabulated(self)
