"""The two axes of the perceptual appearance space (Sec. 7.1, 8).

* vertical: C-bar^2, the square of the average cosine (Eq. 5): the amount of
  diffusion (Fig. 9a; |r| = 0.99 with the embedding's vertical axis);
* horizontal: D_C = 1 / sqrt(1 - M_C) (Eq. 9): the sharpness (Fig. 9b,
  Table II; |r| = 0.91).

For a posterior, the axes are mapped sample by sample, so their
uncertainty is the posterior's (no linearisation).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from renderer.phase import PhaseFunction

__all__ = ["AppearancePoint", "appearance_point", "appearance_from_samples"]


@dataclass(frozen=True)
class AppearancePoint:
    """A place in the appearance space.

    Attributes
    ----------
    C2, D_C : float
        The coordinates (median for samples).
    C2_interval68, D_C_interval68, C2_interval95, D_C_interval95 : list or None
        Central intervals from posterior samples.
    """

    C2: float  # noqa: N815
    D_C: float  # noqa: N815
    C2_interval68: list | None = None  # noqa: N815
    D_C_interval68: list | None = None  # noqa: N815
    C2_interval95: list | None = None  # noqa: N815
    D_C_interval95: list | None = None  # noqa: N815

    def to_dict(self) -> dict:
        return asdict(self)


def appearance_point(phase: PhaseFunction) -> AppearancePoint:
    """(C-bar^2, D_C) of a phase function (Eq. 5, 9)."""
    return AppearancePoint(phase.C2, phase.D_C)


def appearance_from_samples(mean_cosine, second_moment) -> AppearancePoint:
    """Axes of posterior samples of C-bar and M_C, with 68 % and 95 % central intervals."""
    c = np.asarray(mean_cosine, dtype=np.float64)
    m = np.asarray(second_moment, dtype=np.float64)
    if c.shape != m.shape or c.size < 2:
        raise ValueError("`mean_cosine` and `second_moment` must be samples of one shape (>= 2)")
    c2 = c * c
    dc = 1.0 / np.sqrt(np.maximum(1.0 - m, 1e-300))

    def central(a, level):
        return [float(v) for v in np.percentile(a, [50 - level / 2, 50 + level / 2])]

    return AppearancePoint(float(np.median(c2)), float(np.median(dc)), central(c2, 68), central(dc, 68),
                           central(c2, 95), central(dc, 95))
