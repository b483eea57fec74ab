"""Posteriors of a family's parameters from renders: a regression surface of the log-likelihood with its error.

A posterior needs thousands of likelihood evaluations and a render takes
seconds, so the sampler does not render: it samples a quadratic response
surface of the log-likelihood fitted to a design of renders, and averages
over that surface's own error, which is the forward model's Monte Carlo
error (an emulator of the family's log-likelihood around the optimum):

1. **coordinates**: at the fit's optimum (unit-box coordinates of
   ``fitting.optimise``) the log-likelihood's Hessian is measured by finite
   differences (``CURVATURE_STEP``; ``2 d + d (d - 1) / 2`` renders on one seed). The
   sampler's coordinates are the unit box's or the *appearance coordinates*
   (C-bar in place of the forward lobe's coordinate,
   ``Family.appearance_from_unit``) or, with the medium fitted, either of
   them with the medium in similarity coordinates (sigma_s' and sigma_tr,
   ``Family.similarity_from_unit``), whichever the Hessian, carried over by
   the map's Jacobian, is closest to axis-aligned in (``_misalignment``: the
   summed log variance inflation of the axes, with the prior's precision over
   a unit range). A degenerate family's ridge of one appearance (Fig. 1a:
   w g = const for hg+iso) is a curve across the unit box's axes but the w
   axis of the appearance coordinates; a parameter the glow ignores (a faint
   backward lobe's g_b) is an axis of the unit box; a lobe with its medium
   has the similarity relation's ridges (sigma_s (1 - C-bar) and sigma_tr
   fixed) across the unit box's g and sigma_s (a stand-in whose g is known to
   +-0.05: a 95 % interval 0.104 wide in the unit box, 0.196 as it should be
   in the similarity coordinates, ``tests/test_posterior_degeneracy.py``).
   The residuals of a render at the optimum are summed over 2x2 and 4x4
   blocks: where they vary more than the noise model's independent pixels
   allow (``fitting.likelihood.residual_correlation``: correlated noise, or a
   systematic misfit), the log-likelihood is divided by that excess (the
   effective number of independent pixels is n / R), so the intervals widen
   by its square root rather than claim the precision of independent pixels.
   ``NOISE_RENDERS`` renders at the optimum on fresh seeds measure the noise of
   one render's log-likelihood;
2. **design and surface**: the design box reaches, along each axis, to where
   the log-likelihood drops ``BOX_LOG_L_DROP``, ``BOX_POSTERIOR_DROP`` in
   log-posterior and ``BOX_NOISE_DROPS`` x that noise (``_axial_half_widths``:
   stencils on one seed, doubling up to ``BOX_MAX_STEP``), so that the
   surface's curvature stands out of its renders' noise. In it,
   ``DESIGN_COEFFICIENT_FACTOR`` x the quadratic's coefficients Latin-hypercube
   points are rendered (``DESIGN_PHOTONS_FACTOR`` x the fit's photons), **each
   on its own seed**, and a full quadratic is fitted by least squares with the
   sandwich covariance of its coefficients (``_fit_surface``). With independent
   seeds the points' noise is independent and the coefficients' error is the
   forward model's. On one seed (common random numbers, sessions 20-34) the
   noise is one field that moves the whole surface, whose error was then
   estimated from the optima of five more realisations: on a valley flat within
   the renders' noise a polish ends where it starts, the realisations agreed
   with each other and not with the truth (soap_mix ``hg+hg`` with its medium:
   C-bar 95 % [0.263, 0.342], D_C [1.408, 1.439] for 0.36, 1.531), and the
   spline through the one seed's renders, whose jumps of ~100-300 in log L are
   30-100 in log-posterior, held the chain in the highest of them (false
   precision);
3. **the posterior averaged over the surface's error**: ``SURFACE_DRAWS``
   draws of the coefficients (a Student t with the regression's degrees of
   freedom), each draw's log-likelihood divided by the residuals' inflation,
   uniform prior within the box and the family; a draw whose curvature is
   negative definite is sampled exactly (its Gaussian, by rejection), any other
   by ``emcee.EnsembleSampler`` (``4 d + 8`` walkers; the first chain in chunks
   until it is longer than 50 integrated autocorrelation times and tau changed
   by less than 5 %, or ``max_steps``; each later one from where the last ended,
   for ``BURN_TAUS`` tau of burn-in and ``SAMPLES_PER_DRAW`` independent
   samples); ``SAMPLES_PER_DRAW`` samples of each are pooled. Where the
   surface's own posterior (its least-squares coefficients) reaches a wall of
   the box, the box moves there and, along an axis the surface does not resolve
   (``_Surface.resolved``), doubles; where only the draws reach it, the next
   round adds renders to the same box; where the quadratic misfits its box
   (``_Surface.misfits``: a residual sd over ``LACK_OF_FIT_RATIO`` x the noise,
   or significant cubic terms), the box is halved; ``DESIGN_ROUNDS`` rounds at
   most. (Growing an axis the surface resolves took the quadratic past its
   reach: soap_mix's sharp medium axes doubled twice and the residual sd rose
   from 294 to 5,394.)
   The scatter of the draws' posterior means is reported as the forward model's
   error of the posterior's centre (``Posterior.forward_model_sigma``);
4. **derived quantities**: C-bar, D_C and C-bar^2 of every sample; 68 % and 95 %
   central intervals of parameters and functionals;
5. **verification**: a fresh render (new seed, 4x the design's photons) at the
   posterior median, whose log-likelihood is reported beside the surface's.

The prior is uniform in the sampler's coordinates: in the unit box, uniform
in g and w and log-uniform in kappa, sigma_s and sigma_a; in the appearance
coordinates, uniform in C-bar and the others; in the similarity coordinates,
log-uniform in sigma_s' and sigma_tr. Degenerate families (Fig. 1a) show as
wide posteriors: the box follows the degenerate direction, along which the
surface is flat and its draws tilt either way
(``tests/test_posterior_degeneracy.py``).
"""

from __future__ import annotations

import itertools
import json
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import emcee
import numpy as np
from scipy import stats
from scipy.stats import qmc

from acquisition.measurement import Measurement
from renderer.phase.families import Family
from fitting.entry_point import bilinear_shift
from fitting.likelihood import ResidualCorrelation, residual_correlation
from fitting.optimise import FitResult, FitSettings, ForwardModel, _quadratic_features, _quadratic_matrix

__all__ = ["Posterior", "sample_posterior", "BOX_LOG_L_DROP", "BOX_POSTERIOR_DROP"]

#: The design box reaches about this far below the maximum log-likelihood along each axis.
BOX_LOG_L_DROP = 30.0

#: ... and at least this far below the maximum log-posterior (the log-likelihood divided by the
#: residuals' inflation): a Gaussian marginal's 4.5 sigma. Sized for the log-likelihood alone, a box
#: for an inflation of 12 (the wax mixture truths) reached 2.2 sigma of the posterior and was
#: enlarged every time (28 more renders for three parameters).
BOX_POSTERIOR_DROP = 10.0

#: Photons of a posterior design render, in units of ``FitSettings.photons``.
DESIGN_PHOTONS_FACTOR = 16

#: The render whose residuals measure their correlation has this many times the design's photons.
CORRELATION_PHOTONS_FACTOR = 4


def _student_t_draws(rng, cov, dof: int, n: int) -> np.ndarray:
    """``n`` draws of a multivariate Student t with scale matrix ``cov`` and ``dof`` degrees of freedom.

    The error of an estimate whose covariance is itself estimated with ``dof`` degrees of freedom
    (the surface's coefficients, step 3): the t, not the normal, keeps the interval honest when the
    covariance estimate is low by chance.
    """
    d = cov.shape[0]
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    root = vecs * np.sqrt(np.maximum(vals, 0.0))
    z = rng.normal(size=(n, d)) @ root.T
    return z / np.sqrt(rng.chisquare(dof, size=(n, 1)) / dof)


@dataclass
class Posterior:
    """The posterior of one family.

    Attributes
    ----------
    family : str
    median, interval68, interval95 : dict
        By name: parameters and the functionals ``mean_cosine``, ``D_C``, ``C2``.
    samples : dict
        Thinned samples by name (lists), for plots.
    tau : list of float
        Integrated autocorrelation time per coordinate (steps) of the first
        chain (step 3); 1 when every draw was sampled exactly.
    acceptance : float
        Mean acceptance fraction (of the chains' moves, or of the exact draws'
        rejection sampling).
    effective_samples : float
        The exact draws' samples plus walkers * steps / max(tau) of the chains.
    converged : bool
        The first chain longer than 50 tau with a stable tau (True with no chain).
    design_renders : int
    surrogate_log_likelihood, verified_log_likelihood : float
        At the posterior median: the surface and a fresh render.
    seconds : float
    notes : list of str
    forward_model_sigma : dict
        By sampler coordinate (``mean_cosine`` first in the appearance
        coordinates, else the parameters' unit-box coordinates): the standard
        deviation of the posterior's mean over the surface's draws, the
        forward model's Monte Carlo error of the posterior's centre (step 3).
    noise_inflation : float
        The residual correlation's inflation (step 1: the largest block-sum
        ratio, at least 1), by which the log-likelihood was divided.
    residual_correlation : dict
        By block size (pixels, as text): ``ratio``, ``stderr``, ``blocks``
        (``fitting.likelihood.residual_correlation``).
    """

    family: str
    median: dict
    interval68: dict
    interval95: dict
    samples: dict
    tau: list
    acceptance: float
    effective_samples: float
    converged: bool
    design_renders: int
    surrogate_log_likelihood: float
    verified_log_likelihood: float
    seconds: float
    notes: list = field(default_factory=list)
    forward_model_sigma: dict = field(default_factory=dict)
    noise_inflation: float = 1.0
    residual_correlation: dict = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "Posterior":
        return cls(**json.loads(text))


def _optimum_and_correlation(model: ForwardModel, values, photons: int, seed: int):
    """(log-likelihood, ResidualCorrelation) at ``values`` (step 1), from one render with
    ``CORRELATION_PHOTONS_FACTOR`` x ``photons`` on a new seed, unweighted: its residuals, with its
    profiled scale and entry shift, are compared over blocks with the data's variance, net of the
    render's own block-sum variance from its batches (``fitting.likelihood.residual_correlation``; the
    more photons, the less noise that subtraction adds). Posterised input: the design render's
    log-likelihood and no inflation."""
    m = model.measurement
    if m.kind != "raw":
        like, _ = model.score(values, photons, seed)
        return like.log_likelihood, ResidualCorrelation(1.0, {}, {}, {})
    like, render = model.score(values, CORRELATION_PHOTONS_FACTOR * photons, seed + 3001, weighted=False)
    if not like.log_likelihood > -1e299:
        return like.log_likelihood, ResidualCorrelation(1.0, {}, {}, {})
    image, _ = m.cells_from_render(render.radiance)
    batches = m.batch_cells(render.batch_radiance)
    dx, dy = like.nuisance[-2:] if len(like.nuisance) >= 3 else (0.0, 0.0)
    if dx or dy:
        image = bilinear_shift(image, dx, dy)
        batches = np.array([bilinear_shift(b, dx, dy) for b in batches])
    return like.log_likelihood, residual_correlation(m.signal, m.variance, m.valid, image, like.scale, batches)


@dataclass(frozen=True)
class _Coordinates:
    """The sampler's coordinates (step 1): names, bounds and maps from and to unit-box rows.

    ``to_unit`` gives NaN rows where there is no phase function of the family (C-bar < 0).
    """

    names: list
    lo: np.ndarray
    hi: np.ndarray
    to_unit: Callable[[np.ndarray], np.ndarray]
    from_unit: Callable[[np.ndarray], np.ndarray]
    kind: str = "unit box"


def _unit_coordinates(family: Family) -> _Coordinates:
    """The unit box itself (uniform in g and w, log-uniform in kappa)."""
    def to_unit(x):
        x = np.array(x, dtype=float)
        rows = np.atleast_2d(x)
        rows[family.appearance_from_unit(rows)[:, 0] < 0.0] = np.nan
        return rows.reshape(x.shape)

    dim = family.dimension
    return _Coordinates(family.names, np.full(dim, 1e-6), np.full(dim, 1 - 1e-6), to_unit,
                        lambda u: np.array(u, dtype=float))


def _appearance_coordinates(family: Family) -> _Coordinates:
    """C-bar in place of the forward lobe's coordinate (``Family.appearance_from_unit``); C-bar
    within [0, the forward lobe's largest], the others within the unit box."""
    dim = family.dimension
    lo, hi = np.full(dim, 1e-6), np.full(dim, 1 - 1e-6)
    lo[0], hi[0] = 0.0, family.forward_mean_cosine_range()[1]
    return _Coordinates(["mean_cosine"] + family.names[1:], lo, hi, family.unit_from_appearance,
                        family.appearance_from_unit, "appearance coordinates")


def _similarity_coordinates(family: Family, appearance: bool = False) -> _Coordinates:
    """A fitted medium's similarity coordinates (``Family.similarity_from_unit``: the unit coordinates
    of sigma_s' and sigma_tr in place of sigma_s's and sigma_a's), the phase function's in the unit
    box or, with ``appearance``, in the appearance coordinates; C-bar >= 0 (the unit box's prior)."""
    names = (["mean_cosine"] + family.names[1:] if appearance else list(family.names))
    names[-2:] = ["reduced_sigma_s_unit", "sigma_tr_unit"]
    base = _appearance_coordinates(family) if appearance else _unit_coordinates(family)

    def to_unit(z):
        z = np.array(z, dtype=float)
        return family.unit_from_similarity(base.to_unit(np.atleast_2d(z))).reshape(z.shape)

    return _Coordinates(names, base.lo, base.hi, to_unit,
                        lambda u: family.coordinates_from_unit(u, appearance, similarity=True),
                        "appearance and similarity coordinates" if appearance else "similarity coordinates")


#: Step of the finite differences of the log-likelihood's curvature at the optimum (unit box).
CURVATURE_STEP = 0.02

#: Precision of the uniform prior over a unit range (variance 1/12): regularises flat directions in
#: the comparison of coordinates (``_misalignment``).
PRIOR_PRECISION = 12.0


def _unit_hessian(log_l, x0, f0: float, delta: float):
    """Minus the log-likelihood's Hessian at ``x0`` (unit box).

    Central second differences along the axes (a side without a phase function mirrors the
    other), one-sided mixed differences ``f(x + a e_i + b e_j)`` off the diagonal (a pair whose
    corner has none: 0): 2 d + d (d - 1) / 2 renders.
    """
    dim = len(x0)
    hess = np.zeros((dim, dim))
    side, f_side = np.empty(dim), np.empty(dim)
    for i in range(dim):
        step = np.zeros(dim)
        step[i] = delta
        lo, hi = np.clip(x0 - step, 1e-6, 1 - 1e-6), np.clip(x0 + step, 1e-6, 1 - 1e-6)
        fl, fh = log_l(lo), log_l(hi)
        side[i], f_side[i] = (hi[i] - x0[i], fh) if fh > -1e299 else (lo[i] - x0[i], fl)
        fl, fh = (fh if fl <= -1e299 else fl), (fl if fh <= -1e299 else fh)
        hess[i, i] = -(fl + fh - 2.0 * f0) / delta**2
    for i in range(dim):
        for j in range(i + 1, dim):
            corner = np.array(x0, dtype=float)
            corner[i] += side[i]
            corner[j] += side[j]
            f = log_l(corner)
            if f > -1e299 and side[i] and side[j] and f_side[i] > -1e299 and f_side[j] > -1e299:
                hess[i, j] = hess[j, i] = -(f - f_side[i] - f_side[j] + f0) / (side[i] * side[j])
    return hess


def _regularised(hessian) -> np.ndarray:
    """The curvature ``hessian`` with its negative eigenvalues clipped to 0 and the prior's precision
    over a unit range added (positive definite)."""
    vals, vecs = np.linalg.eigh(0.5 * (hessian + hessian.T))
    return (vecs * np.maximum(vals, 0.0)) @ vecs.T + PRIOR_PRECISION * np.eye(len(vals))


#: Differences of ``_misalignment`` below this are rounding (a sum of logs of ratios near 1).
MISALIGNMENT_TIE = 1e-9


def _misalignment(hessian) -> float:
    """How far a curvature is from axis-aligned: the sum over axes of log(H_ii (H^-1)_ii), each the
    variance inflation of that axis's marginal over its conditional (0 when H is diagonal), with H's
    negative eigenvalues clipped and the prior precision over a unit range added."""
    h = _regularised(hessian)
    return float(np.sum(np.log(np.diag(h) * np.diag(np.linalg.inv(h)))))


def _sampling_coordinates(family: Family, x0, hessian_unit) -> tuple[_Coordinates, np.ndarray]:
    """The sampler's coordinates (step 1) and the curvature in them.

    The unit box, the appearance coordinates (C-bar in place of the forward lobe's coordinate) or,
    with the medium fitted, either of those with the medium in similarity coordinates
    (``_similarity_coordinates``), whichever the curvature, carried over by the coordinate map's
    Jacobian (H_z = J^T H_u J), is closest to axis-aligned in (``_misalignment``, by more than
    ``MISALIGNMENT_TIE``); a map with no derivative at ``x0`` is not a candidate, and a
    one-parameter family keeps the unit box (a tie).
    """
    unit = _unit_coordinates(family)
    candidates = [_appearance_coordinates(family)]
    if family.fit_medium:
        candidates += [_similarity_coordinates(family), _similarity_coordinates(family, appearance=True)]
    best, best_hessian, best_misalignment = unit, hessian_unit, _misalignment(hessian_unit)
    x0 = np.asarray(x0, dtype=float)
    h = 1e-6
    dim = len(x0)
    for coords in candidates:
        z0 = coords.from_unit(x0)
        jacobian = np.empty((dim, dim))
        for k in range(dim):
            dz = np.zeros(dim)
            dz[k] = h
            jacobian[:, k] = (coords.to_unit(z0 + dz) - coords.to_unit(z0 - dz)) / (2 * h)
        if not np.all(np.isfinite(jacobian)):
            continue
        hessian_z = jacobian.T @ hessian_unit @ jacobian
        misalignment = _misalignment(hessian_z)
        # a tie (one axis: both are aligned, and log(h / h) is 0 up to rounding) keeps the earlier:
        # the choice must not follow the last bit of the curvature
        if misalignment < best_misalignment - MISALIGNMENT_TIE:
            best, best_hessian, best_misalignment = coords, hessian_z, misalignment
    return best, best_hessian


#: Renders of each design round per coefficient of the full quadratic ((d + 1)(d + 2) / 2).
DESIGN_COEFFICIENT_FACTOR = 4

#: ... and at least this many: the lack-of-fit test (``LACK_OF_FIT_P``) needs them to see a skewed
#: log-likelihood through the renders' noise. A stand-in for the posterised soap sample's band
#: log-likelihood in g (a linex, -2 x 46,000 (e^(19 u) - 1 - 19 u) / 19^2 with u = g - 0.5, the sd of its
#: noise 80 x (1 + |u| / 0.05)) from a fit at 0.4728: with 12 renders a round the 95 % interval covered
#: the peak for 4 of 8 seeds (the test fired for 4), with 21 for 3 of 8, with 30 for 18 of 20 (81-141
#: renders; ``tests/test_posterior_lack_of_fit.py``).
DESIGN_MIN_RENDERS = 30

#: Design rounds at most (step 3: the box halved, moved or grown, or refined, between them).
DESIGN_ROUNDS = 4

#: Renders at the fit's optimum on fresh seeds, for the noise of one render's log-likelihood.
NOISE_RENDERS = 8

#: The design box's walls are where the log-likelihood has dropped at least this many times the
#: renders' noise (besides ``BOX_LOG_L_DROP`` and ``BOX_POSTERIOR_DROP``): the surface's curvature
#: must stand out of the noise of its design's renders.
BOX_NOISE_DROPS = 8.0

#: The axial probes that size the box: their first half-width (sampler's coordinates), and how far it
#: may halve or double.
BOX_FIRST_STEP = 0.02
BOX_MIN_STEP = 5e-4
BOX_MAX_STEP = 0.16

#: A surface whose residual sd exceeds this many times one render's noise at the optimum misfits its box:
#: the next round halves the box. Measured ratios: 1.2 (soap ``hg:0.5``), 4.6 (soap_mix ``hg+hg`` with its
#: medium, whose noise grows off the peak to 120-200), 9.7 (the wax ``0.9*vmf:25+0.1*hg:-0.3`` truth, whose
#: 95 % intervals then missed C-bar and D_C: [0.8188, 0.8315] for 0.834, [2.452, 2.549] for 2.776).
LACK_OF_FIT_RATIO = 6.0

#: ... and a surface whose pure cubic terms (each axis's s_i^3, added to the quadratic: a skewed
#: log-likelihood) are significant at this level (HC3 Wald test, the conservative sandwich for a test at
#: 4 renders per coefficient) and move the quadratic's peak by more than ``LACK_OF_FIT_SHIFT`` of the
#: posterior's own sd (``_Surface.cubic_shift``; a noise-free stand-in's rounding is no misfit) misfits its
#: box too. The posterised soap sample's band log-likelihood (``hg:0.5``) over +-0.16 in g: residual sd 202,
#: 2.4x the noise at the optimum (the noise grows off the peak to ~200), a cubic of -1124 +- 541 (p 0.054)
#: that moved the peak by 14 sd, and a 95 % interval [0.4441, 0.4883] that missed 0.5. On quadratic
#: truths with the posterior's design and noise that grows 3x off the peak, the test fires on 2-11 % of
#: noise realisations (``tests/test_posterior_lack_of_fit.py``; HC2 at 0.05: 6-14 %).
LACK_OF_FIT_P = 0.1
LACK_OF_FIT_SHIFT = 1.0

#: Draws of the surface's coefficients (their posterior: the regression's Student t), each sampled
#: by its own chain; and the samples kept of each.
SURFACE_DRAWS = 40
SAMPLES_PER_DRAW = 250

#: Burn-in of each later draw's chain, in autocorrelation times of the first draw's.
BURN_TAUS = 5

#: Seeds of the design's renders: ``settings.seed + DESIGN_SEED_OFFSET + k`` for the k-th.
DESIGN_SEED_OFFSET = 40_000


@dataclass(frozen=True)
class _Surface:
    """A full quadratic of the log-likelihood over the design box (step 2) and the error of its
    coefficients: ``value(z) = features((z - mid) / half) @ coef``."""

    mid: np.ndarray
    half: np.ndarray
    coef: np.ndarray
    coef_cov: np.ndarray
    dof: int
    residual_sd: float
    points: int
    cubic_p: float = 1.0
    cubic_slope_change: np.ndarray | None = None

    def value(self, z, coef=None) -> np.ndarray:
        z = np.atleast_2d(z)
        return _quadratic_features((z - self.mid) / self.half) @ (self.coef if coef is None else coef)

    def quadratic(self, coef=None) -> np.ndarray:
        """The quadratic term's matrix Q (``s^T Q s`` in the box's scaled coordinates s)."""
        return _quadratic_matrix(self.coef if coef is None else coef, len(self.mid))

    def precision(self, inflation: float) -> np.ndarray:
        """The precision of the posterior's own Gaussian in the box's scaled coordinates: the surface's
        curvature divided by ``inflation``, negative eigenvalues clipped and the prior's precision added
        (``_regularised``)."""
        return _regularised(-2.0 * self.quadratic() / inflation)

    def cubic_shift(self, inflation: float) -> float:
        """How far the pure cubic terms move the quadratic's peak, in sd of the posterior's own Gaussian
        (:meth:`precision`). A cubic c s^3 over the box projects onto the slope (by 3/5 for a uniform
        design): the quadratic's slope differs from the cubic fit's by ``cubic_slope_change`` = d, its
        peak by H^-1 d / inflation, H the posterior's precision; that shift's Mahalanobis length is
        sqrt(d^T H^-1 d) / inflation."""
        if self.cubic_slope_change is None:
            return 0.0
        d = self.cubic_slope_change / inflation
        return float(np.sqrt(d @ np.linalg.solve(self.precision(inflation), d)))

    def misfits(self, noise: float, inflation: float) -> bool:
        """Whether the quadratic misfits its box (step 3): a residual sd over ``LACK_OF_FIT_RATIO`` x the
        renders' noise (at least one unit of log-posterior, ``inflation``: a noise-free stand-in's surface
        halved its box to nothing), or significant cubic terms that move the peak (``LACK_OF_FIT_P``,
        ``LACK_OF_FIT_SHIFT``)."""
        return bool(self.residual_sd > LACK_OF_FIT_RATIO * max(noise, inflation)
                    or (self.cubic_p < LACK_OF_FIT_P and self.cubic_shift(inflation) > LACK_OF_FIT_SHIFT))

    def resolved(self, inflation: float) -> np.ndarray:
        """Per axis, whether the posterior's marginal along it (of its own Gaussian, :meth:`precision`)
        has its 95 % within a quarter of the box's width: such an axis's wall is not what holds the
        posterior in. (The conditional, the diagonal alone, called the soap_mix mixture's
        g_b and w resolved, and the box moved along its valley without reaching its end.)"""
        variance = np.diag(np.linalg.inv(self.precision(inflation)))
        return 1.96 * np.sqrt(variance) < 0.25

    def draws(self, rng, n: int) -> np.ndarray:
        """``n`` coefficient vectors from the coefficients' posterior (a Student t about the least-squares
        estimate with the sandwich covariance and the residuals' degrees of freedom)."""
        return self.coef + _student_t_draws(rng, self.coef_cov, self.dof, n)


def _least_squares_hc(features, values, power: int = 1):
    """(coefficients, their sandwich covariance, residuals) of the least-squares fit of ``values`` on the
    columns of ``features``: HC2 (``power`` 1: squared residuals over 1 - leverage) or HC3 (2: over
    (1 - leverage)^2) [MacKinnon1985]_ (:func:`_fit_surface`)."""
    coef, *_ = np.linalg.lstsq(features, values, rcond=None)
    residuals = values - features @ coef
    bread = np.linalg.pinv(features.T @ features)
    leverage = np.clip(np.einsum("ij,jk,ik->i", features, bread, features), 0.0, 1.0 - 1e-6)
    meat = features.T @ (features * (residuals**2 / (1.0 - leverage) ** power)[:, None])
    cov = bread @ meat @ bread
    return coef, 0.5 * (cov + cov.T), residuals


def _fit_surface(points, values, box_lo, box_hi) -> _Surface:
    """A full quadratic through ``values`` at ``points`` by least squares [Box1951]_, with the
    heteroscedasticity-consistent (HC2: squared residuals over 1 - leverage) covariance of its
    coefficients [MacKinnon1985]_: the renders' noise grows away from the peak (soap_mix: sd 40-50 in
    log L at the truth, 120-200 0.01 off in C-bar), and a misfit of the quadratic shows in the
    residuals where it is. HC3 (over (1 - leverage)^2) overstated the coefficients' scatter by 1.4-1.9x
    at 4 points per coefficient; HC2 is within 0.85-1.08 of it
    (``tests/test_posterior_forward_model_error.py``).

    The lack of fit's test: the quadratic plus each axis's cube, whose cubic coefficients' Wald statistic
    (their HC3 covariance) over the number of axes is referred to an F distribution (``cubic_p``); the
    slope of the quadratic alone less the extended fit's is ``cubic_slope_change``
    (:meth:`_Surface.cubic_shift`). Too few renders for the extended fit: no test (p 1).

    .. [Box1951] G. E. P. Box and K. B. Wilson, "On the experimental attainment of optimum conditions",
       *J. R. Stat. Soc. B* 13, 1-45 (1951).
    .. [MacKinnon1985] J. G. MacKinnon and H. White, "Some heteroskedasticity-consistent covariance
       matrix estimators with improved finite sample properties", *J. Econometrics* 29, 305-325 (1985).
    """
    mid, half = 0.5 * (box_lo + box_hi), 0.5 * (box_hi - box_lo)
    scaled = (np.asarray(points) - mid) / half
    features = _quadratic_features(scaled)
    values = np.asarray(values, dtype=float)
    n, p = features.shape
    dim = scaled.shape[1]
    if n < p + 2:
        raise ValueError(f"the posterior's design box holds {n} renders with a phase function of the family, "
                         f"too few for a quadratic's {p} coefficients and its error")
    coef, cov, residuals = _least_squares_hc(features, values)
    cubic_p, slope_change = 1.0, None
    if n >= p + dim + 2:
        extended, extended_cov, _ = _least_squares_hc(np.column_stack([features, scaled**3]), values, power=2)
        cubic, cubic_cov = extended[p:], extended_cov[p:, p:]
        wald = float(cubic @ np.linalg.pinv(cubic_cov) @ cubic)
        cubic_p = float(stats.f.sf(wald / dim, dim, n - p - dim)) if np.isfinite(wald) else 0.0
        slope_change = coef[1:dim + 1] - extended[1:dim + 1]
    return _Surface(mid, half, coef, cov, max(n - p, 1), float(np.sqrt(residuals @ residuals / max(n - p, 1))), n,
                    cubic_p, slope_change)


def _axial_half_widths(log_l_z, z0, f0: float, target: float, lo, hi) -> np.ndarray:
    """Per axis of the sampler's coordinates, the half-width over which the log-likelihood drops about
    ``target`` from ``f0`` at ``z0`` (one seed: common random numbers): from ``BOX_FIRST_STEP``,
    doubling while it drops less (up to ``BOX_MAX_STEP``); where the first stencil drops more than 4x,
    the width of a parabola through it that drops ``target`` (at least ``BOX_MIN_STEP``); the end of a
    stencil outside the family does not count."""
    dim = len(z0)
    half = np.full(dim, BOX_FIRST_STEP)
    for i in range(dim):
        while True:
            ends = []
            for sign in (-1.0, 1.0):
                z = np.array(z0, dtype=float)
                z[i] = np.clip(z[i] + sign * half[i], lo[i], hi[i])
                value = log_l_z(z)
                if value > -1e299:
                    ends.append(value)
            drop = f0 - float(np.mean(ends)) if ends else math.inf
            if drop < target and half[i] < BOX_MAX_STEP:
                half[i] = min(2.0 * half[i], BOX_MAX_STEP)
            elif drop > 4.0 * target and math.isfinite(drop) and half[i] == BOX_FIRST_STEP:
                # a sharp axis, where the renders' noise is small beside the drop: the quadratic's width
                half[i] = max(half[i] * math.sqrt(target / drop), BOX_MIN_STEP)
                break
            else:
                break
    return half


#: A draw of the surface whose curvature is negative definite is sampled exactly, by rejection from
#: its Gaussian onto the box and the family, when at least this fraction of the Gaussian is there.
GAUSSIAN_ACCEPTANCE = 0.05


def _gaussian_draw(surface: _Surface, coef, inflation: float, box_lo, box_hi, feasible, rng):
    """``SAMPLES_PER_DRAW`` samples of the draw ``coef`` of the surface (divided by ``inflation``) within
    the box and the family, drawn from its Gaussian by rejection; None when that draw's curvature is
    not negative definite or too little of its Gaussian is there (``GAUSSIAN_ACCEPTANCE``). (samples,
    the fraction accepted)."""
    dim = len(surface.mid)
    gradient = coef[1:dim + 1]
    quad = surface.quadratic(coef)
    precision = -2.0 * quad / inflation  # in the box's scaled coordinates
    vals, vecs = np.linalg.eigh(precision)
    if not np.all(vals > 0.0):
        return None
    mean = np.linalg.solve(-2.0 * quad, gradient)
    kept, accepted, tried = [], 0, 0
    while accepted < SAMPLES_PER_DRAW:
        batch = 4 * SAMPLES_PER_DRAW
        scaled = mean + (rng.normal(size=(batch, dim)) / np.sqrt(vals)) @ vecs.T
        z = surface.mid + surface.half * scaled
        ok = np.all((z > box_lo) & (z < box_hi), axis=1)
        ok[ok] = feasible(z[ok])
        kept.append(z[ok])
        accepted, tried = accepted + int(ok.sum()), tried + batch
        if accepted < GAUSSIAN_ACCEPTANCE * tried:
            return None
    return np.vstack(kept)[:SAMPLES_PER_DRAW], accepted / tried


def _sample_draw(log_prob, start, walkers: int, max_steps: int, rng, tau=None):
    """One chain (``emcee.EnsembleSampler``) of one draw of the surface: (flat chain after burn-in and
    thinning, the walkers' last positions, tau, acceptance, steps, converged).

    Without ``tau``, in chunks of 500 steps until the chain is longer than 50 integrated
    autocorrelation times and tau changed by less than 5 % (or ``max_steps``). With the ``tau`` of a
    converged chain of a neighbouring draw (the next draw starts where that chain ended), for
    ``BURN_TAUS`` tau of burn-in and as many more steps as give ``SAMPLES_PER_DRAW`` independent samples
    (at least ``BURN_TAUS`` tau): 40 draws of a converged chain each took 110 s for three coordinates.
    """
    dim = start.shape[1]
    sampler = emcee.EnsembleSampler(walkers, dim, log_prob, vectorize=True)
    # emcee's moves draw from a copy of numpy's global state unless given one: seeded from ``rng``,
    # a posterior is the same in every process (before, two runs of one fit's posterior gave C-bar
    # 95 % upper ends 0.707 and 0.530: soap_hg with its medium, session 32)
    sampler.random_state = np.random.RandomState(int(rng.integers(2**32))).get_state()
    if tau is not None:
        t = max(float(np.max(tau)), 1.0)
        burn = int(math.ceil(BURN_TAUS * t))
        steps = min(burn + max(burn, int(math.ceil(t * SAMPLES_PER_DRAW / walkers))), max(max_steps // 10, 1000))
        burn = min(burn, steps // 2)
        sampler.run_mcmc(start, steps, progress=False)
        chain = sampler.get_chain(discard=burn, flat=True, thin=max(int(t / 2), 1))
        return (chain, sampler.get_last_sample().coords, np.asarray(tau), float(np.mean(sampler.acceptance_fraction)),
                steps, True)
    state, tau_old, converged, steps = start, None, False, 0
    while steps < max_steps:
        state = sampler.run_mcmc(state, 500, progress=False)
        steps += 500
        tau = sampler.get_autocorr_time(tol=0)
        if tau_old is not None and np.all(steps > 50 * tau) and np.all(np.abs(tau - tau_old) < 0.05 * tau):
            converged = True
            break
        tau_old = tau
    chain = sampler.get_chain(discard=int(2 * np.max(tau)) + 1, flat=True, thin=max(int(np.max(tau) / 2), 1))
    return chain, sampler.get_last_sample().coords, tau, float(np.mean(sampler.acceptance_fraction)), steps, converged


@dataclass
class _DrawsRun:
    """Samples of the posteriors of some draws of the surface (:func:`_posterior_of_draws`)."""

    chains: list
    centres: list
    acceptances: list
    tau: np.ndarray
    converged: bool
    effective_samples: float


def _posterior_of_draws(coefs, surface: _Surface, inflation: float, box, feasible, top: float, start,
                        max_steps: int, rng, progress=None) -> _DrawsRun:
    """``SAMPLES_PER_DRAW`` samples of the posterior of each draw ``coefs`` of the surface (log-likelihood
    divided by ``inflation``, uniform within the box and the family): exactly from a Gaussian
    (:func:`_gaussian_draw`) where it can, else by a chain (:func:`_sample_draw`; the first chain
    runs to convergence, each later one starts where the last ended). tau is the first chain's (1
    with none: independent samples); the effective samples count the exact ones and walkers x steps /
    tau of the chains."""
    box_lo, box_hi = box
    walkers, dim = start.shape
    start = np.clip(start, box_lo + 1e-9 * (box_hi - box_lo), box_hi - 1e-9 * (box_hi - box_lo))
    start[~feasible(start)] = 0.5 * (box_lo + box_hi) if not feasible(surface.mid)[0] else surface.mid
    chains, centres, acceptances = [], [], []
    tau, converged, exact_samples, steps_run = None, True, 0, 0
    for coef in coefs:
        def log_prob(x, coef=coef):
            x = np.atleast_2d(x)
            ok = np.all((x > box_lo) & (x < box_hi), axis=1) & feasible(x)
            out = np.full(len(x), -np.inf)
            if ok.any():
                out[ok] = (surface.value(x[ok], coef) - top) / inflation
            return out

        exact = _gaussian_draw(surface, coef, inflation, box_lo, box_hi, feasible, rng)
        if exact is not None:
            chain, acceptance = exact
            exact_samples += len(chain)
        else:
            chain, start, tau_b, acceptance, steps, converged_b = _sample_draw(log_prob, start, walkers, max_steps,
                                                                              rng, tau)
            if tau is None:  # the first chain (converged): its tau sets the later chains' lengths
                tau, converged = tau_b, converged_b
            steps_run += steps
        acceptances.append(acceptance)
        pick = rng.choice(len(chain), size=SAMPLES_PER_DRAW, replace=len(chain) < SAMPLES_PER_DRAW)
        chains.append(chain[pick])
        centres.append(chain.mean(axis=0))
        if progress is not None:
            progress({"stage": "sampling", "draw": len(chains), "of": len(coefs)})
    tau = np.ones(dim) if tau is None else np.asarray(tau)
    return _DrawsRun(chains, centres, acceptances, tau, converged,
                     exact_samples + walkers * steps_run / max(float(np.max(tau)), 1.0))


def sample_posterior(measurement: Measurement, family: Family, fit: FitResult,
                     settings: FitSettings | None = None, max_steps: int = 20_000,
                     seed: int = 0, progress: Callable[[dict], None] | None = None) -> Posterior:
    """Posterior of ``family`` around its best fit ``fit`` (module docstring)."""
    settings = settings or FitSettings()
    started = time.perf_counter()
    model = ForwardModel(measurement, family)
    photons = DESIGN_PHOTONS_FACTOR * settings.photons
    dim = family.dimension
    x0 = family.to_unit([fit.parameters[n] for n in family.names])
    notes = []
    rng = np.random.default_rng(seed)
    design_seeds = itertools.count(settings.seed + DESIGN_SEED_OFFSET)

    def rendered() -> None:
        if progress is not None:
            progress({"stage": "design", "nfev": model.renders})

    def log_l(unit, seed=settings.seed) -> float:
        values = family.from_unit(unit)
        if not family.feasible(values):
            return -1e300
        like, _ = model.score(values, photons, seed)
        rendered()
        return like.log_likelihood

    # 1. the sampler's coordinates: those the log-likelihood's curvature at the fit's optimum is
    # closest to axis-aligned in (the design box is axis-aligned and grows along axes)
    f_fit = log_l(x0)
    hessian_unit = _unit_hessian(log_l, x0, f_fit, CURVATURE_STEP)
    coords, _ = _sampling_coordinates(family, x0, hessian_unit)
    to_unit, z_lo, z_hi = coords.to_unit, coords.lo, coords.hi
    if coords.kind != "unit box":
        notes.append(f"sampled in the {coords.kind} ({', '.join(coords.names)}): the local curvature is closer "
                     "to axis-aligned there")

    def log_l_z(z, seed=settings.seed) -> float:
        unit = to_unit(z)
        return -1e300 if np.isnan(unit[0]) else log_l(unit, seed)

    def feasible(rows) -> np.ndarray:
        return ~np.isnan(to_unit(np.atleast_2d(rows))[:, 0])

    # the residuals' correlation (RAW) at the optimum, and the noise of one render's log-likelihood there
    z0 = coords.from_unit(x0)
    _, correlation = _optimum_and_correlation(model, family.from_unit(x0), photons, settings.seed)
    rendered()
    inflation = correlation.inflation
    if inflation > 1.0:
        notes.append(f"residuals correlated beyond the noise model (block-sum excess "
                     + ", ".join(f"{k}x{k} px {r:.2f}" for k, r in correlation.ratios.items())
                     + f"): the log-likelihood is divided by {inflation:.2f}")
    design_z, design_y = [], []
    for _ in range(NOISE_RENDERS):
        design_z.append(z0)
        design_y.append(log_l_z(z0, next(design_seeds)))
    noise = float(np.std([f_fit] + design_y, ddof=1))

    # 2. the design box: along each axis to where log L has dropped BOX_LOG_L_DROP, BOX_POSTERIOR_DROP in
    # log-posterior and BOX_NOISE_DROPS x the renders' noise; grown where the posterior reaches a wall
    target = max(BOX_LOG_L_DROP, BOX_POSTERIOR_DROP * inflation, BOX_NOISE_DROPS * noise)
    half = _axial_half_widths(log_l_z, z0, f_fit, target, z_lo, z_hi)
    n_design = max(DESIGN_COEFFICIENT_FACTOR * (dim + 1) * (dim + 2) // 2, DESIGN_MIN_RENDERS)
    walkers = 4 * dim + 8
    centre = z0
    for attempt in range(DESIGN_ROUNDS):
        box_lo, box_hi = np.clip(centre - half, z_lo, z_hi), np.clip(centre + half, z_lo, z_hi)
        # every design render has its own seed: the noise of the points is independent, and the
        # regression's error is the renders' (a common seed's noise is one smooth field that moves
        # the whole surface's peak: the "realisations" of sessions 20-34, start-dependent on a valley)
        added = 0
        for _ in range(4):  # a box partly off the family (C-bar < 0) gets more hypercubes, up to 4
            for u in qmc.LatinHypercube(d=dim, seed=rng).random(n_design):
                z = box_lo + u * (box_hi - box_lo)
                if feasible(z)[0] and added < n_design:
                    design_z.append(z)
                    design_y.append(log_l_z(z, next(design_seeds)))
                    added += 1
            if added >= n_design:
                break
        zs, ys = np.array(design_z), np.array(design_y)
        inside = np.all((zs >= box_lo - 1e-12) & (zs <= box_hi + 1e-12), axis=1) & (ys > -1e299)
        surface = _fit_surface(zs[inside], ys[inside], box_lo, box_hi)

        # 3. the posterior averaged over the surface's error: each draw of its coefficients, divided by
        # the residuals' inflation, within the box (uniform prior). The box grows along an axis where
        # the surface's own posterior (its least-squares coefficients) reaches a wall; where only its
        # draws do, the surface is too uncertain and the next round adds renders to the same box
        # (growing then doubled a sharp axis past the quadratic's reach: soap_mix with its medium, the
        # residual sd rose from 294 to 1,684)
        span = box_hi - box_lo

        def wall_share(chain) -> np.ndarray:
            return np.mean((chain - box_lo < 0.02 * span) | (box_hi - chain < 0.02 * span), axis=0)

        openable = (box_lo > z_lo + 1e-5) | (box_hi < z_hi - 1e-5)
        top = float(np.max(surface.value(zs[inside])))
        sample = dict(surface=surface, inflation=inflation, box=(box_lo, box_hi), feasible=feasible, top=top,
                      start=centre + 0.01 * half * rng.normal(size=(walkers, dim)), max_steps=max_steps, rng=rng)
        own = np.vstack(_posterior_of_draws([surface.coef], **sample).chains)
        if surface.misfits(noise, inflation) and attempt < DESIGN_ROUNDS - 1:
            # the quadratic misfits its box (a sharp lobe's skewed log-likelihood): a box half as wide
            # about the surface's posterior, where a quadratic reaches
            centre, half = np.median(own, axis=0), 0.5 * half
            notes.append(f"design box halved: the surface's residual sd {surface.residual_sd:.3g} (the renders' "
                         f"noise {noise:.3g}); its cubic terms (p {surface.cubic_p:.2g}) move its peak by "
                         f"{surface.cubic_shift(inflation):.2g} sd")
            continue
        walled = (wall_share(own) > 0.02) & openable
        if walled.any() and attempt < DESIGN_ROUNDS - 1:
            # along a resolved axis the surface's peak is past the wall: the box moves there; along
            # another the box also grows
            grow = walled & ~surface.resolved(inflation)
            centre = np.where(walled, np.median(own, axis=0), centre)
            half = np.where(grow, np.minimum(2.0 * half, 1.0), half)  # the box is clipped to the domain
            notes.append(f"design box moved along {[coords.names[i] for i in np.where(walled)[0]]}"
                         + (f", enlarged along {[coords.names[i] for i in np.where(grow)[0]]}" if grow.any() else ""))
            continue
        run = _posterior_of_draws(surface.draws(rng, SURFACE_DRAWS), progress=progress, **sample)
        chain = np.vstack(run.chains)
        refine = (wall_share(chain) > 0.02) & openable
        if not refine.any() or attempt == DESIGN_ROUNDS - 1:
            if walled.any() or refine.any():
                notes.append("posterior mass still at the design-box wall after the last design round")
            break
        notes.append(f"design refined: the surface's draws reach the box's wall along "
                     f"{[coords.names[i] for i in np.where(refine)[0]]}")

    centres = np.array(run.centres)
    forward_model_sigma = {n: float(v) for n, v in zip(coords.names, np.std(centres, axis=0, ddof=1))}
    notes.append(f"surface: a quadratic through {surface.points} renders of independent seeds (residual sd "
                 f"{surface.residual_sd:.3g} in log L; one render's noise at the optimum {noise:.3g}); the "
                 f"posterior is averaged over {SURFACE_DRAWS} draws of its coefficients, whose means scatter by "
                 + ", ".join(f"{n} {v:.2g}" for n, v in forward_model_sigma.items()))
    unit = np.clip(to_unit(chain), 1e-9, 1 - 1e-9)

    values = np.array([family.from_unit(x) for x in unit])
    derived = {name: values[:, i] for i, name in enumerate(family.names)}
    phases = [family.phase(v) for v in values]
    derived["mean_cosine"] = np.array([p.mean_cosine for p in phases])
    derived["D_C"] = np.array([p.D_C for p in phases])
    derived["C2"] = np.array([p.C2 for p in phases])

    def central(a, level):
        lo, hi = np.percentile(a, [50 - level / 2, 50 + level / 2])
        return [float(lo), float(hi)]

    median_z = np.median(chain, axis=0)
    median_x = to_unit(median_z) if feasible(median_z)[0] else np.median(unit, axis=0)
    like, _ = model.score(family.from_unit(median_x), 4 * photons, settings.seed + 2000, weighted=False)
    tau = run.tau
    n_keep = min(len(chain), 2000)
    pick = rng.choice(len(chain), size=n_keep, replace=False) if len(chain) > n_keep else slice(None)
    return Posterior(
        family=family.name,
        median={k: float(np.median(v)) for k, v in derived.items()},
        interval68={k: central(v, 68) for k, v in derived.items()},
        interval95={k: central(v, 95) for k, v in derived.items()},
        samples={k: v[pick].tolist() for k, v in derived.items()},
        tau=[float(t) for t in tau],
        acceptance=float(np.mean(run.acceptances)),
        effective_samples=float(run.effective_samples),
        converged=bool(run.converged), design_renders=model.renders,
        surrogate_log_likelihood=float(surface.value(coords.from_unit(median_x[None, :]))[0]),
        verified_log_likelihood=float(like.log_likelihood),
        seconds=time.perf_counter() - started, notes=notes, forward_model_sigma=forward_model_sigma,
        noise_inflation=float(inflation),
        residual_correlation={str(k): {"ratio": correlation.ratios[k], "stderr": correlation.stderrs[k],
                                       "blocks": correlation.blocks[k]} for k in correlation.ratios})
