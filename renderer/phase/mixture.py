"""Two-lobe mixtures ``w * first + (1 - w) * second`` (Sec. 3.3).

The paper's phase-function space mixes a forward and a backward lobe, each HG
or vMF, or a lobe and the isotropic function. Moments are linear in the
mixture, so C-bar, M_C and everything derived from them are exact.

Sampling is by composition: ``xi < w`` picks the first lobe and is rescaled to
``xi / w``, otherwise the second with ``(xi - w) / (1 - w)``. The map from
``xi`` to ``cos_theta`` is then piecewise monotone rather than the single
inverse CDF of the mixture, but it transports the uniform distribution to the
mixture exactly, which is all a renderer needs.
"""

from __future__ import annotations

from renderer.arraymath import NUMPY, ArrayNamespace
from renderer.phase.base import PhaseFunction, check_range

__all__ = ["Mixture"]


class Mixture(PhaseFunction):
    """``weight * first + (1 - weight) * second``; ``weight`` in [0, 1].

    Parameters
    ----------
    weight : float
        Weight of ``first``, in [0, 1].
    first, second : PhaseFunction
        Single lobes (HG, vMF, isotropic or tabulated); a mixture of mixtures
        is rejected, as the text form could not write it.
    """

    __slots__ = ("weight", "first", "second")

    def __init__(self, weight: float, first: PhaseFunction, second: PhaseFunction):
        self.weight = check_range("mixture weight", weight, 0.0, 1.0)
        for name, lobe in (("first", first), ("second", second)):
            if not isinstance(lobe, PhaseFunction):
                raise TypeError(f"`{name}` must be a PhaseFunction, got {type(lobe).__name__}")
            if isinstance(lobe, Mixture):
                raise ValueError(f"`{name}` is itself a mixture; slabfit mixes two single lobes")
        self.first = first
        self.second = second

    def __eq__(self, other):
        return (
            isinstance(other, Mixture)
            and other.weight == self.weight
            and other.first == self.first
            and other.second == self.second
        )

    def __hash__(self):
        return hash(("mix", self.weight, self.first, self.second))

    @property
    def lobes(self) -> tuple[tuple[float, PhaseFunction], tuple[float, PhaseFunction]]:
        """``((weight, first), (1 - weight, second))``."""
        return ((self.weight, self.first), (1.0 - self.weight, self.second))

    def pdf(self, cos_theta, xp: ArrayNamespace = NUMPY):
        w = xp.param(self.weight, cos_theta)
        return w * self.first.pdf(cos_theta, xp) + (1.0 - w) * self.second.pdf(cos_theta, xp)

    def sample_cos_sin(self, xi, xp: ArrayNamespace = NUMPY):
        w_value = self.weight
        w = xp.param(w_value, xi)
        take_first = xi < w
        xi_first = xp.clip(xi / xp.param(max(w_value, 1e-30), xi), 0.0, 1.0)
        xi_second = xp.clip((xi - w) / xp.param(max(1.0 - w_value, 1e-30), xi), 0.0, 1.0)
        c1, s1 = self.first.sample_cos_sin(xi_first, xp)
        c2, s2 = self.second.sample_cos_sin(xi_second, xp)
        return xp.where(take_first, c1, c2), xp.where(take_first, s1, s2)

    @property
    def mean_cosine(self) -> float:
        w = self.weight
        return w * self.first.mean_cosine + (1.0 - w) * self.second.mean_cosine

    @property
    def second_moment(self) -> float:
        w = self.weight
        return w * self.first.second_moment + (1.0 - w) * self.second.second_moment

    def to_spec(self) -> str:
        from renderer.phase.spec import format_mixture

        return format_mixture(self)
