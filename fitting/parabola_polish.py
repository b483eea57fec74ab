"""The coordinate-wise parabola polish of a maximum of a noisy rendered log-likelihood.

One render realisation's log-likelihood is only piecewise smooth in the parameters (random
decisions of the paths flip as they move: jumps of ~100 about a smooth trend at 480k photons on
the soap samples) and, near g = 0.9, strongly skewed, so a trust-region optimiser stops on its
steps. A least-squares parabola through a symmetric stencil of renders averages over them. Used
for the polish of posterised fits (``fitting.optimise``, stage 3); until session 35 also for the
posterior's realisation optima (``fitting.posterior`` now fits one surface to renders of
independent seeds).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from renderer.phase.families import Family

__all__ = ["parabola_polish", "parabola_steps", "PROFILE_STEP", "PROFILE_STEP_MIN", "PROFILE_STEP_MAX",
           "PROFILE_ITERATIONS", "PROFILE_POINTS"]

#: The stencils of :func:`parabola_polish` (measured on the posterior's realisation optima):
#: initial half-width (unit box), passes over the axes, renders per parabola. The half-width of
#: an axis is PROFILE_STEP in C-bar or less (:func:`parabola_steps`): the unit box is uniform in g but
#: log-uniform in kappa, where 0.025 spans kappa 1.64-2.44 about 2 (C-bar +-0.07), and a parabola
#: over so skewed a stretch put its vertex off (soap vmf:2 posteriors +0.0015..0.0024 in C-bar,
#: every single-vMF truth missed by the 95 % interval; the likelihood's own vertices at 480k and
#: 1.92M photons are within 0.0006 of the truth).
PROFILE_STEP = 0.025
PROFILE_STEP_MIN = 0.002
#: The half-width doubles while a stencil's end is its best point, up to this (a start far along
#: a degenerate family's ridge: soap_hg's hg+iso fit stopped at w 0.72 with the ridge's top at
#: w 0.9-1, and three passes at +-0.025 climbed to 0.79-0.87 only).
PROFILE_STEP_MAX = 0.2
PROFILE_ITERATIONS = 3
#: 4 renders per parabola, not 5: a least-squares parabola's vertex over 4 evenly spaced points has
#: 6 % more noise than over 5 (for independent noise: sum t^2 = 2.22 against 2.5 on [-1, 1]), at
#: 4/5 of the renders; with 5 points the polishes were most of a posterior's renders (5 x 45 of 312
#: for a two-lobe mixture, 5 x 15 of ~88 for one lobe), and the realisations' scatter is measured,
#: so that noise is in the intervals (coverage at 4c94632: 10 of 10 for C-bar and for D_C).
PROFILE_POINTS = 4


def parabola_steps(family: Family, x, to_unit: Callable[[np.ndarray], np.ndarray] | None = None,
                   lo=1e-6, hi=1 - 1e-6) -> np.ndarray:
    """Per-axis half-widths of :func:`parabola_polish` at ``x``: at most ``PROFILE_STEP`` in the
    coordinate and in C-bar (by a central difference of C-bar along the axis), at least
    ``PROFILE_STEP_MIN``.

    ``x`` is in coordinates that ``to_unit`` maps to the family's unit box (default: the unit box
    itself), within bounds ``lo`` and ``hi``; a side where there is no phase function (``to_unit``
    gives NaN there) keeps the default.
    """
    to_unit = to_unit or (lambda rows: np.asarray(rows, dtype=float))
    x = np.asarray(x, dtype=float)
    lo, hi = np.broadcast_to(lo, x.shape), np.broadcast_to(hi, x.shape)
    steps = np.full(len(x), PROFILE_STEP)
    h = 1e-4
    for i in range(len(x)):
        below, above = x.copy(), x.copy()
        below[i], above[i] = max(x[i] - h, lo[i]), min(x[i] + h, hi[i])
        c_lo, c_hi = family.appearance_from_unit(to_unit(np.array([below, above])))[:, 0]
        slope = abs(c_hi - c_lo) / max(above[i] - below[i], 1e-12)
        if not math.isfinite(slope):  # no phase function at a side: keep the default
            continue
        if slope > 1.0:  # C-bar moves faster than the unit coordinate: narrow the stencil
            steps[i] = max(PROFILE_STEP / slope, PROFILE_STEP_MIN)
    return steps


def parabola_polish(log_l, x0, step, iterations: int = PROFILE_ITERATIONS, points: int = PROFILE_POINTS,
                    lo=1e-6, hi=1 - 1e-6, feasible: Callable[[np.ndarray], bool] | None = None) -> np.ndarray:
    """Coordinate-wise polish of a maximum of ``log_l`` by symmetric least-squares parabolas.

    Along each axis in turn: ``points`` renders evenly over +-``step`` about the
    current point, a least-squares parabola through them, and a move to its
    vertex when it is a maximum within the stencil (then the step halves), else
    to the best stencil point (and the step doubles, up to ``PROFILE_STEP_MAX``,
    when the values are monotone across the stencil: the maximum is further
    on). The log-likelihood of one render realisation is only piecewise smooth
    and, near g = 0.9, strongly skewed: a parabola through a symmetric stencil
    averages over its steps, where a local optimiser stops on them or a wide
    response surface is pulled by the skew. A vertex where ``feasible`` says
    there is no phase function is not moved to.
    """
    x = np.array(x0, dtype=float)
    step = np.array(step, dtype=float)
    lo, hi = np.broadcast_to(lo, x.shape), np.broadcast_to(hi, x.shape)
    offsets = np.linspace(-1.0, 1.0, points)
    for _ in range(iterations):
        for i in range(len(x)):
            trial = np.repeat(x[None, :], points, axis=0)
            trial[:, i] = np.clip(x[i] + offsets * step[i], lo[i], hi[i])
            t = trial[:, i] - x[i]
            y = np.array([log_l(p) for p in trial])
            ok = y > -1e299
            if ok.sum() < 3:
                continue
            c = np.polyfit(t[ok], y[ok], 2)
            vertex = x.copy()
            if c[0] < 0:
                vertex[i] = float(np.clip(x[i] - c[1] / (2 * c[0]), lo[i], hi[i]))
            if c[0] < 0 and abs(-c[1] / (2 * c[0])) <= step[i] and (feasible is None or feasible(vertex)):
                x = vertex
                step[i] *= 0.5
            else:
                best = int(np.argmax(np.where(ok, y, -np.inf)))
                x[i] = float(trial[best, i])
                rising = np.diff(y[ok]) > 0
                if (rising.all() or not rising.any()) and lo[i] < x[i] < hi[i]:
                    # still climbing (monotone across the stencil, not render noise about a maximum):
                    # the next stencil is twice as wide, so a start far along a ridge reaches its top
                    step[i] = min(2.0 * step[i], PROFILE_STEP_MAX)
    return x
