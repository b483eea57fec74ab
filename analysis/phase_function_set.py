"""The study's phase-function set, generated from the rules of Sec. 4.1.

The rules: single HG lobes with g in {0, +-0.3, +-0.5, +-0.8, +-0.9, +-0.95};
single vMF lobes with kappa in {+-1, +-5, +-10, +-25, +-75, +-100}; and
mixtures ``w * forward + (1 - w) * backward`` of a forward and a backward
lobe, each HG or vMF, with the weight of the first lobe w in
{0.2, 0.3, ..., 0.9, 0.99}; then phase functions with a negative average
cosine are removed, and so are those with C-bar > 0.8.

Our reading: the forward lobes are the positive values (HG g > 0, vMF
kappa > 0), the backward lobes the negative ones; g = 0 (isotropic) is a
single lobe only (as a mixture component it would be a "lobe + isotropic"
function, which Sec. 4.1 does not list). That gives 23 single lobes and
11 x 11 x 9 = 1089 mixtures, 1112 in all; 683 have C-bar >= 0 and **592**
also C-bar <= 0.8 (``count_report``, tested). The paper reports 753. Other
readings do not reach it either: letting g = 0 be a forward and a
backward lobe gives 688; g = 0 as a forward lobe only, 592 (with a
backward lobe its C-bar is negative); mixing any two distinct lobes in
either order, 1621. The text leaves open, for instance, whether duplicate
functions were merged or other weights used, so the literal reading is
kept and the difference stated.
"""

from __future__ import annotations

from dataclasses import dataclass

from renderer.phase import HenyeyGreenstein, Mixture, PhaseFunction, VonMisesFisher

__all__ = ["study_phase_functions", "count_report", "G_VALUES", "KAPPA_VALUES", "WEIGHTS"]

G_VALUES = (0.0, 0.3, -0.3, 0.5, -0.5, 0.8, -0.8, 0.9, -0.9, 0.95, -0.95)
KAPPA_VALUES = (1.0, -1.0, 5.0, -5.0, 10.0, -10.0, 25.0, -25.0, 75.0, -75.0, 100.0, -100.0)
WEIGHTS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.99)
MAX_MEAN_COSINE = 0.8


@dataclass(frozen=True)
class SetCounts:
    singles: int
    mixtures: int
    after_nonnegative: int
    after_max_mean_cosine: int


def _candidates() -> tuple[list[PhaseFunction], list[PhaseFunction]]:
    singles = [HenyeyGreenstein(g) for g in G_VALUES] + [VonMisesFisher(k) for k in KAPPA_VALUES]
    forward = [HenyeyGreenstein(g) for g in G_VALUES if g > 0] + [VonMisesFisher(k) for k in KAPPA_VALUES if k > 0]
    backward = [HenyeyGreenstein(g) for g in G_VALUES if g < 0] + [VonMisesFisher(k) for k in KAPPA_VALUES if k < 0]
    mixtures = [Mixture(w, f, b) for f in forward for b in backward for w in WEIGHTS]
    return singles, mixtures


def study_phase_functions(max_mean_cosine: float = MAX_MEAN_COSINE) -> list[PhaseFunction]:
    """The set of Sec. 4.1 under the reading in the module docstring, in a fixed order."""
    singles, mixtures = _candidates()
    return [p for p in singles + mixtures if 0.0 <= p.mean_cosine <= max_mean_cosine + 1e-12]


def count_report() -> SetCounts:
    """How many phase functions each rule of Sec. 4.1 leaves."""
    singles, mixtures = _candidates()
    everything = singles + mixtures
    nonnegative = [p for p in everything if p.mean_cosine >= 0.0]
    return SetCounts(len(singles), len(mixtures), len(nonnegative),
                     len([p for p in nonnegative if p.mean_cosine <= MAX_MEAN_COSINE + 1e-12]))
