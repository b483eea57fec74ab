"""Design tools (Sec. 8.2): reach a point of the appearance space, and interpolate uniformly.

``design(target, family)``: the phase functions of a family whose
(C-bar^2, D_C) is the target. The two axes are two equations; a family with
one parameter reaches only a curve (the nearest point on it is returned
with its gap), a family with two parameters generically reaches a point,
and a two-lobe mixture (three parameters) reaches a one-parameter set of
solutions, of which a spread of distinct ones is returned. Solved by
``scipy.optimize.least_squares`` in the family's unbounded coordinates from
a grid of starts; the residual is measured relative to the target.

``interpolate(a, b, steps)``: a perceptually uniform sequence from a to b
(Sec. 8.2): uniform in C-bar^2 and D_C. For two single lobes of one kind
this is the g^2 rule (HG: g = sqrt of the interpolated C-bar^2; the
midpoint of g = 0 and 0.9 is 0.6364, Table IV) and Eq. (12) for vMF (kappa
from the interpolated C-bar^2 by the inverse Langevin function); for a pair
in one mixture family each step is designed in that family, taking the
solution nearest the previous step.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import optimize

from renderer.phase import HenyeyGreenstein, PhaseFunction, VonMisesFisher, vmf_kappa_from_mean_cosine
from renderer.phase.families import Family, family_of

__all__ = ["DesignSolution", "design", "interpolate", "DesignError"]

#: A design whose relative gap to the target is below this is "on target".
ON_TARGET = 1e-3


class DesignError(ValueError):
    """A target outside the appearance space, or a pair that cannot be interpolated."""


@dataclass(frozen=True)
class DesignSolution:
    """A phase function designed for a target point.

    Attributes
    ----------
    phase : str
        Text form.
    family : str
    parameters : dict
    C2, D_C : float
        Where it lands.
    gap : float
        Relative distance to the target, sqrt(dC2^2 + (dD_C / D_C)^2) with
        dC2 absolute (C-bar^2 is in [0, 1]).
    on_target : bool
        ``gap <= ON_TARGET``.
    """

    phase: str
    family: str
    parameters: dict
    C2: float  # noqa: N815
    D_C: float  # noqa: N815
    gap: float
    on_target: bool

    def to_json(self) -> str:
        return json.dumps(asdict(self))


def _check_target(c2: float, dc: float) -> None:
    if not (0.0 <= c2 < 1.0):
        raise DesignError(f"target C-bar^2 = {c2!r} must be in [0, 1)")
    if not (dc >= 1.0 and math.isfinite(dc)):
        raise DesignError(f"target D_C = {dc!r} must be finite and >= 1 (D_C = 1 / sqrt(1 - M_C))")


def _residual(fam: Family, z, c2, dc):
    phase = fam.phase(fam.from_unbounded(z))
    return np.array([phase.C2 - c2, (phase.D_C - dc) / dc])


def _solution(fam: Family, values, c2, dc) -> DesignSolution:
    phase = fam.phase(values)
    gap = float(np.hypot(phase.C2 - c2, (phase.D_C - dc) / dc))
    return DesignSolution(phase.to_spec(), fam.name, {n: float(v) for n, v in zip(fam.names, values)},
                          phase.C2, phase.D_C, gap, gap <= ON_TARGET)


def design(target: tuple[float, float], family_name: str, max_solutions: int = 5) -> list[DesignSolution]:
    """Phase functions of ``family_name`` at the appearance point ``target`` = (C-bar^2, D_C).

    Returns
    -------
    list of DesignSolution
        Best first; when none is on target, the nearest the family can get.
    """
    from renderer.phase.families import family

    c2, dc = (float(v) for v in target)
    _check_target(c2, dc)
    fam = family(family_name)
    grid = np.linspace(-3.0, 3.0, 5 if fam.dimension <= 2 else 4)
    starts = np.array(np.meshgrid(*[grid] * fam.dimension)).reshape(fam.dimension, -1).T
    found = []
    for z0 in starts:
        res = optimize.least_squares(lambda z: _residual(fam, z, c2, dc), z0, method="lm" if fam.dimension == 2 else "trf",
                                     xtol=1e-12, ftol=1e-12, max_nfev=400)
        values = fam.from_unbounded(res.x)
        if fam.feasible(values):
            found.append(_solution(fam, values, c2, dc))
    if not found:
        raise DesignError(f"no feasible member of {family_name!r} found near the target")
    found.sort(key=lambda s: s.gap)
    distinct = []
    for sol in found:
        if sol.gap > max(found[0].gap * 10, ON_TARGET):
            continue
        key = np.array(list(sol.parameters.values()))
        if all(np.max(np.abs(key - np.array(list(d.parameters.values())))
                      / (np.abs(key) + 1e-3)) > 0.02 for d in distinct):
            distinct.append(sol)
        if len(distinct) >= max_solutions:
            break
    return distinct


def interpolate(a: PhaseFunction, b: PhaseFunction, steps: int = 7) -> list[DesignSolution]:
    """A perceptually uniform sequence of ``steps`` phase functions from ``a`` to ``b`` (module docstring)."""
    steps = int(steps)
    if steps < 2:
        raise DesignError(f"`steps` = {steps} must be >= 2")
    t = np.linspace(0.0, 1.0, steps)
    c2 = (1 - t) * a.C2 + t * b.C2
    dc = (1 - t) * a.D_C + t * b.D_C
    if isinstance(a, HenyeyGreenstein) and isinstance(b, HenyeyGreenstein):
        sign = np.where((1 - t) * a.g + t * b.g >= 0, 1.0, -1.0)
        phases = [HenyeyGreenstein(s * math.sqrt(v)) for s, v in zip(sign, c2)]
    elif isinstance(a, VonMisesFisher) and isinstance(b, VonMisesFisher):
        sign = np.where((1 - t) * a.kappa + t * b.kappa >= 0, 1.0, -1.0)
        kappa = vmf_kappa_from_mean_cosine(np.minimum(np.sqrt(c2), 1 - 1e-12) * sign)
        phases = [VonMisesFisher(float(k)) for k in kappa]
    else:
        fa, va = family_of(a)
        fb, _ = family_of(b)
        if fa.name != fb.name:
            raise DesignError(f"cannot interpolate between families {fa.name!r} and {fb.name!r}; "
                              "give two phase functions of one family")
        sequence = []
        previous = fa.to_unbounded(va)
        for x, y in zip(c2, dc):
            candidates = design((x, y), fa.name, max_solutions=8)
            best = min(candidates, key=lambda s: (not s.on_target,
                                                  np.linalg.norm(fa.to_unbounded(list(s.parameters.values()))
                                                                 - previous)))
            previous = fa.to_unbounded(list(best.parameters.values()))
            sequence.append(best)
        return sequence
    out = []
    for phase, x, y in zip(phases, c2, dc):
        fam, values = family_of(phase)
        out.append(_solution(fam, values, x, phase.D_C))
    return out
