"""Placing a phase function (or a posterior) in the appearance space (Sec. 7, 8).

Until the study's computational embedding exists (issue 7), the place is
given in the space of the two analytic axes the study found for it,
C-bar^2 (vertical) and D_C (horizontal) (Sec. 7.1): the coordinates with
their intervals, the nearest members of the study's phase-function set
(Sec. 4.1, ``analysis.phase_function_set``) in those axes (distance after
scaling each axis by its range over the set), and which families can reach
the point (Fig. 11: single lobes, lobe + isotropic, HG-forward and
vMF-forward two-lobe mixtures), from ``analysis.design``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from analysis.appearance_space import AppearancePoint, appearance_from_samples, appearance_point
from analysis.design import design
from analysis.phase_function_set import study_phase_functions
from renderer.phase import PhaseFunction
from renderer.phase.families import FAMILIES

__all__ = ["Placement", "place"]


@dataclass(frozen=True)
class Placement:
    """Where a phase function sits.

    Attributes
    ----------
    point : AppearancePoint
    neighbours : list of dict
        ``{"phase", "C2", "D_C", "distance"}``, nearest first.
    reachable_families : list of str
        Families with a member on the point (relative gap <= 1e-3).
    nearest_by_family : dict
        Family -> its closest member's gap to the point.
    """

    point: AppearancePoint
    neighbours: list
    reachable_families: list
    nearest_by_family: dict

    def to_dict(self) -> dict:
        d = asdict(self)
        d["point"] = self.point.to_dict()
        return d


def place(phase: PhaseFunction | None = None, mean_cosine_samples=None, second_moment_samples=None,
          n_neighbours: int = 5) -> Placement:
    """Place a phase function, or posterior samples of (C-bar, M_C), in the appearance space."""
    if mean_cosine_samples is not None:
        point = appearance_from_samples(mean_cosine_samples, second_moment_samples)
    elif phase is not None:
        point = appearance_point(phase)
    else:
        raise ValueError("give `phase` or posterior samples")
    members = study_phase_functions()
    c2 = np.array([p.C2 for p in members])
    dc = np.array([p.D_C for p in members])
    sc2, sdc = np.ptp(c2), np.ptp(dc)
    dist = np.hypot((c2 - point.C2) / sc2, (dc - point.D_C) / sdc)
    order = np.argsort(dist)[:n_neighbours]
    neighbours = [{"phase": members[i].to_spec(), "C2": float(c2[i]), "D_C": float(dc[i]),
                   "distance": float(dist[i])} for i in order]
    nearest = {}
    for name in FAMILIES:
        try:
            nearest[name] = float(design((point.C2, point.D_C), name, max_solutions=1)[0].gap)
        except ValueError:
            nearest[name] = float("inf")
    reachable = [n for n, g in nearest.items() if g <= 1e-3]
    return Placement(point, neighbours, reachable, nearest)
