"""Posteriors with emcee on a render-trained surrogate of the log-likelihood.

A posterior needs thousands of likelihood evaluations and a render takes
seconds, so the sampler does not render. Instead (an emulator of the
family's log-likelihood around the optimum):

0. **realisations**: the fit's optimum was found with fewer photons, and
   one render's optimum is off the noise-free one by more than the data's
   own precision when the data are very informative (soap hg:0.5, 160k
   photons: 0.0036 in g against 0.0006). The log-likelihood of one
   realisation is only piecewise smooth in the parameters (jumps of ~100
   about a smooth trend at 480k photons, from random decisions that flip)
   and, near g = 0.9, strongly skewed, so a local optimiser stops on its
   steps. The optimum is therefore found in each of ``MC_REALISATIONS``
   independent render realisations (seeds; realisation 0 is the design's)
   by a coordinate-wise polish with least-squares parabolas through
   symmetric stencils (``fitting.parabola_polish``: ``PROFILE_POINTS`` renders over
   +-``PROFILE_STEP`` in the coordinate and in C-bar, halving at a vertex,
   widening while monotone, ``PROFILE_ITERATIONS`` passes) in the sampler's
   coordinates (chosen first: step 1), the first from the fit's optimum
   (until 7c9f3a0 a BOBYQA run of 8 + 5 d renders came first; without it
   the coverage batch stayed at 10 of 10 with 9-19 % fewer renders), the
   others from random
   points about the first (``REALISATION_START_SPREAD``: a common start
   would shrink the scatter). The jackknife over each render's 8 batches
   would estimate this error with no further render, and was measured
   against the realisations' scatter: the jackknife of each realisation's
   last stencils' vertices matched it for one lobe (a soap ``vmf:2`` coverage
   truth: rms 0.00076 against 0.0007 in kappa's unit coordinate) but was 2x
   low for a two-lobe mixture (the wax ``0.9*vmf:25+0.1*hg:-0.3`` truth: kappa
   0.0093 against 0.021, g_b 0.011 against 0.018), whose scatter is the
   polish's path along weakly determined axes rather than its last
   stencils' noise; and the jackknife of the design surrogate's peak (no
   realisations) missed that truth (C-bar [0.8168, 0.8268] against 0.834:
   the surrogate's own error in three dimensions is no render noise);
1. **coordinates and design**: before step 0, at the fit's optimum (unit-box
   coordinates of ``fitting.optimise``) the log-likelihood's Hessian is measured by finite
   differences (``CURVATURE_STEP``; ``2 d + d (d - 1) / 2`` renders). The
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
   in the similarity coordinates, ``tests/test_posterior_degeneracy.py``). In those coordinates the
   log-likelihood is rendered at ``8 d + 4`` Latin-hypercube points of the
   box optimum +- scale; the scale per axis is set from the Hessian's
   inverse (the marginal's width, not the conditional's: along correlated
   axes the diagonal alone made the box too narrow) so that a Gaussian
   with that curvature drops ~``BOX_LOG_L_DROP`` in log-likelihood and at
   least ``BOX_POSTERIOR_DROP`` in log-posterior (the log-likelihood divided
   by the residuals' inflation, below) at the box's walls (wide enough to
   hold the 95 % region many times over; a flat axis spans its range),
   and at least 3x the scatter of the realisations' optima, within
   [0.002, 0.5].
   Every design render uses the same photons (``DESIGN_PHOTONS_FACTOR`` x
   the fit's) and seed (common random numbers), so the sampled surface is smooth.
   The residuals of the render at the optimum are summed over 2x2 and 4x4
   blocks: where they vary more than the noise model's independent pixels
   allow (``fitting.likelihood.residual_correlation``: correlated noise, or a
   systematic misfit), the log-likelihood is divided by that excess (the
   effective number of independent pixels is n / R), so the intervals widen
   by its square root rather than claim the precision of independent pixels;
2. **surrogate**: a thin-plate-spline RBF with a quadratic polynomial
   (``scipy.interpolate.RBFInterpolator``, light smoothing) through the
   design values; outside the design box the log-posterior is -inf, and if
   more than 2 % of the samples sit against the box wall the box is doubled
   along that axis (up to the domain's bounds) and the design repeated (at
   most twice);
3. **sampling**: ``emcee.EnsembleSampler`` with ``4 d + 8`` walkers started
   in a small ball around the optimum, run in chunks until the chain is
   longer than 50 integrated autocorrelation times and tau changed by less
   than 5 % (or ``max_steps``); tau, the acceptance fraction and the
   effective sample size are reported;
4. **forward-model error**: the chain is moved so that its peak (highest
   surrogate value) sits at the mean of the realisations' optima, the better
   estimate of the noise-free optimum (only along directions where the
   chain is at most ``SHIFT_SPREAD_RATIO`` x wider than that error: on a flat
   direction both points are arbitrary), and
   every sample is convolved with the error of that mean: a multivariate
   Student t with the sample covariance / K and K - 1 degrees of freedom
   (the covariance is itself estimated from K). Without this step the
   intervals would be false precision;
5. **derived quantities**: C-bar, D_C and C-bar^2 of every (thinned) sample;
   68 % and 95 % central intervals of parameters and functionals;
6. **verification**: a fresh render (new seed, 4x the design's photons) at the posterior
   median, whose log-likelihood is reported beside the surrogate's.

The prior is uniform in the sampler's coordinates: in the unit box, uniform
in g and w and log-uniform in kappa, sigma_s and sigma_a; in the appearance
coordinates, uniform in C-bar and the others; in the similarity coordinates,
log-uniform in sigma_s' and sigma_tr. Samples that step 4 moves off the family (C-bar < 0,
a forward lobe past its bound: outside the prior's support) are dropped.
Degenerate families (Fig. 1a) show as wide or multi-modal posteriors because
the surrogate is fitted to the rendered surface, not to a Gaussian, over a
box that follows the degenerate direction
(``tests/test_posterior_degeneracy.py``).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import emcee
import numpy as np
from scipy.interpolate import RBFInterpolator
from scipy.stats import qmc

from acquisition.measurement import Measurement
from renderer.phase.families import Family
from fitting.entry_point import bilinear_shift
from fitting.likelihood import ResidualCorrelation, residual_correlation
from fitting.optimise import FitResult, FitSettings, ForwardModel, surface_design_points
from fitting.parabola_polish import (PROFILE_ITERATIONS, PROFILE_POINTS, PROFILE_STEP, parabola_polish,
                                     parabola_steps)

__all__ = ["Posterior", "sample_posterior", "BOX_LOG_L_DROP", "BOX_POSTERIOR_DROP"]

#: The design box reaches about this far below the maximum log-likelihood along each axis.
BOX_LOG_L_DROP = 30.0

#: ... and at least this far below the maximum log-posterior (the log-likelihood divided by the
#: residuals' inflation): a Gaussian marginal's 4.5 sigma. Sized for the log-likelihood alone, a box
#: for an inflation of 12 (the wax mixture truths) reached 2.2 sigma of the posterior and was
#: enlarged every time (28 more renders for three parameters).
BOX_POSTERIOR_DROP = 10.0

#: Independent noise realisations (seeds) of the renders for the forward-model error of the optimum.
MC_REALISATIONS = 5

#: Standard deviation (unit box) of the random start of each further realisation's polish
#: about the first optimum.
REALISATION_START_SPREAD = 0.02

#: Photons of a posterior design render, in units of ``FitSettings.photons``.
DESIGN_PHOTONS_FACTOR = 16

#: The render whose residuals measure their correlation has this many times the design's photons.
CORRELATION_PHOTONS_FACTOR = 4


def _forward_model_error(optima) -> tuple[np.ndarray, np.ndarray]:
    """(mean, covariance) of the optimum over independent render realisations.

    ``optima`` holds the optimum of each realisation (rows, unit box). Their
    mean is the better estimate of the noise-free optimum; the sample
    covariance (ddof 1) is the forward-model error of one realisation's optimum.
    """
    optima = np.atleast_2d(optima)
    cov = np.atleast_2d(np.cov(optima, rowvar=False, ddof=1))
    return optima.mean(axis=0), cov


#: Step 4 moves the chain only along directions where its spread is less than this many times the
#: forward-model error's: along wider ones that error is negligible (it adds < 6 % to the width), and
#: on a flat direction (a degenerate family) the chain's peak and the realisations' optima are both
#: arbitrary, so their difference is noise that would push the chain against the box (measured: a
#: shift of 0.56 in g_b's unit coordinate on the flat-axis test, which piled the chain on the bound).
SHIFT_SPREAD_RATIO = 3.0


def _resolved_shift(shift, chain, mc_cov) -> np.ndarray:
    """The components of step 4's ``shift`` along the directions the data resolve.

    In the eigenbasis of the chain's covariance, a component is kept where the
    chain's standard deviation along it is at most ``SHIFT_SPREAD_RATIO`` x the
    forward-model error's (``mc_cov``) along it, and dropped elsewhere.
    """
    shift = np.asarray(shift, dtype=float)
    if len(chain) < 2 * len(shift) + 2:
        return shift
    vals, vecs = np.linalg.eigh(np.atleast_2d(np.cov(chain, rowvar=False)))
    spread = np.sqrt(np.maximum(vals, 0.0))
    error = np.sqrt(np.maximum(np.einsum("ik,ij,jk->k", vecs, np.atleast_2d(mc_cov), vecs), 0.0))
    keep = spread <= SHIFT_SPREAD_RATIO * error
    return vecs @ np.where(keep, vecs.T @ shift, 0.0)


def _student_t_draws(rng, cov, dof: int, n: int) -> np.ndarray:
    """``n`` draws of a multivariate Student t with scale matrix ``cov`` and ``dof`` degrees of freedom.

    The error of a mean of ``dof + 1`` realisations whose covariance is itself
    estimated from them (the t, not the normal, keeps the interval honest when
    the covariance estimate is low by chance).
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
        Integrated autocorrelation time per coordinate (steps).
    acceptance : float
        Mean acceptance fraction.
    effective_samples : float
        walkers * steps / max(tau).
    converged : bool
        Chain longer than 50 tau with a stable tau.
    design_renders : int
    surrogate_log_likelihood, verified_log_likelihood : float
        At the posterior median: surrogate and a fresh render.
    seconds : float
    notes : list of str
    forward_model_sigma : dict
        By sampler coordinate (``mean_cosine`` first in the appearance
        coordinates, else the parameters' unit-box coordinates): the standard
        deviation of one render realisation's optimum (step 4).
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
    """(log-likelihood, ResidualCorrelation) of a render at ``values`` (step 1).

    The log-likelihood is the design render's (same photons and seed). The residuals are those
    of a fresh render with ``CORRELATION_PHOTONS_FACTOR`` x the photons, with its profiled scale
    and entry shift, compared over blocks with the data's
    variance, net of the render's own block-sum variance from its batches
    (``fitting.likelihood.residual_correlation``). Posterised input: no inflation.
    """
    like, _ = model.score(values, photons, seed)
    m = model.measurement
    if m.kind != "raw" or not like.log_likelihood > -1e299:
        return like.log_likelihood, ResidualCorrelation(1.0, {}, {}, {})
    design_log_l = like.log_likelihood
    # the residuals from a render with CORRELATION_PHOTONS_FACTOR x the photons (a new seed): the
    # render's block-sum variance is subtracted, and the less of it there is, the less noise that adds
    like, render = model.score(values, CORRELATION_PHOTONS_FACTOR * photons, seed + 3001, weighted=False)
    image, _ = m.cells_from_render(render.radiance)
    batches = m.batch_cells(render.batch_radiance)
    dx, dy = like.nuisance[-2:] if len(like.nuisance) >= 3 else (0.0, 0.0)
    if dx or dy:
        image = bilinear_shift(image, dx, dy)
        batches = np.array([bilinear_shift(b, dx, dy) for b in batches])
    correlation = residual_correlation(m.signal, m.variance, m.valid, image, like.scale, batches)
    return design_log_l, correlation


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
    """(H, probe points, their values): minus the log-likelihood's Hessian at ``x0`` (unit box).

    Central second differences along the axes (a side without a phase function mirrors the
    other), one-sided mixed differences ``f(x + a e_i + b e_j)`` off the diagonal (a pair whose
    corner has none: 0): 2 d + d (d - 1) / 2 renders.
    """
    dim = len(x0)
    hess = np.zeros((dim, dim))
    points, values, side, f_side = [], [], np.empty(dim), np.empty(dim)
    for i in range(dim):
        step = np.zeros(dim)
        step[i] = delta
        lo, hi = np.clip(x0 - step, 1e-6, 1 - 1e-6), np.clip(x0 + step, 1e-6, 1 - 1e-6)
        fl, fh = log_l(lo), log_l(hi)
        points += [lo, hi]
        values += [fl, fh]
        side[i], f_side[i] = (hi[i] - x0[i], fh) if fh > -1e299 else (lo[i] - x0[i], fl)
        fl, fh = (fh if fl <= -1e299 else fl), (fl if fh <= -1e299 else fh)
        hess[i, i] = -(fl + fh - 2.0 * f0) / delta**2
    for i in range(dim):
        for j in range(i + 1, dim):
            corner = np.array(x0, dtype=float)
            corner[i] += side[i]
            corner[j] += side[j]
            f = log_l(corner)
            points.append(corner)
            values.append(f)
            if f > -1e299 and side[i] and side[j] and f_side[i] > -1e299 and f_side[j] > -1e299:
                hess[i, j] = hess[j, i] = -(f - f_side[i] - f_side[j] + f0) / (side[i] * side[j])
    return hess, points, values


def _regularised(hessian) -> np.ndarray:
    """The curvature ``hessian`` with its negative eigenvalues clipped to 0 and the prior's precision
    over a unit range added (positive definite)."""
    vals, vecs = np.linalg.eigh(0.5 * (hessian + hessian.T))
    return (vecs * np.maximum(vals, 0.0)) @ vecs.T + PRIOR_PRECISION * np.eye(len(vals))


def _marginal_variance(hessian) -> np.ndarray:
    """Per axis, the variance of the marginal of a Gaussian with curvature ``hessian`` (regularised):
    the diagonal of its inverse, at least 1 / H_ii (the conditional's)."""
    return np.diag(np.linalg.inv(_regularised(hessian)))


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

    def log_l(unit, seed=settings.seed) -> float:
        values = family.from_unit(unit)
        if not family.feasible(values):
            return -1e300
        like, _ = model.score(values, photons, seed)
        if progress is not None:
            progress({"stage": "design", "nfev": model.renders})
        return like.log_likelihood

    # the sampler's coordinates: the unit box's or the appearance coordinates, whichever the
    # log-likelihood's curvature at the fit's optimum is closer to axis-aligned in (the design box
    # is axis-aligned and grows along axes; step 0's polish is coordinate-wise)
    f_fit = log_l(x0)
    hessian_unit, probes_x, probes_y = _unit_hessian(log_l, x0, f_fit, CURVATURE_STEP)
    design_u, design_y = [x0] + probes_x, [f_fit] + probes_y
    coords, hessian = _sampling_coordinates(family, x0, hessian_unit)
    to_unit, z_lo, z_hi = coords.to_unit, coords.lo, coords.hi
    if coords.kind != "unit box":
        notes.append(f"sampled in the {coords.kind} ({', '.join(coords.names)}): the local curvature is closer "
                     "to axis-aligned there")

    def log_l_z(z, seed=settings.seed) -> float:
        unit = to_unit(z)
        return -1e300 if np.isnan(unit[0]) else log_l(unit, seed)

    # 0. the optimum in MC_REALISATIONS independent render realisations (realisation 0 is the
    # design's), from the fit's optimum, which was found with fewer photons
    seeds = [settings.seed + 7919 * k for k in range(MC_REALISATIONS)]
    def feasible(z) -> bool:
        return not np.isnan(to_unit(z)[0])

    first = coords.from_unit(x0)
    steps = parabola_steps(family, first, coords.to_unit, coords.lo, coords.hi)
    optima = [parabola_polish(log_l_z, first, steps, PROFILE_ITERATIONS, PROFILE_POINTS, z_lo, z_hi, feasible)]
    rng = np.random.default_rng(seed)
    for k, seed_k in enumerate(seeds[1:], start=1):
        if progress is not None:
            progress({"stage": "realisations", "realisation": k, "of": MC_REALISATIONS})
        # each polish starts at a random point near the first optimum: on a piecewise smooth
        # surface it ends near where it starts, and a common start would shrink the scatter
        spread = REALISATION_START_SPREAD * steps / PROFILE_STEP
        start = np.clip(optima[0] + spread * rng.normal(size=dim), z_lo, z_hi)
        if not feasible(start):  # off the family (past a bound of the forward lobe): mirrored
            start = np.clip(2.0 * optima[0] - start, z_lo, z_hi)
        optimum = parabola_polish(lambda x, s=seed_k: log_l_z(x, s), start if feasible(start) else optima[0],
                                   steps, PROFILE_ITERATIONS, PROFILE_POINTS, z_lo, z_hi, feasible)
        optima.append(optimum if feasible(optimum) else optima[0])
    optima_z = np.array(optima)
    centre, mc_cov = _forward_model_error(optima_z)
    mc_sigma = np.sqrt(np.diag(mc_cov))
    x0 = optima_z[0]

    # 1. at the optimum, the residuals' correlation (RAW)
    f0, correlation = _optimum_and_correlation(model, family.from_unit(to_unit(x0)), photons, settings.seed)
    inflation = correlation.inflation
    if inflation > 1.0:
        notes.append(f"residuals correlated beyond the noise model (block-sum excess "
                     + ", ".join(f"{k}x{k} px {r:.2f}" for k, r in correlation.ratios.items())
                     + f"): the log-likelihood is divided by {inflation:.2f}")

    # the box reaches ~BOX_LOG_L_DROP below the maximum log-likelihood and BOX_POSTERIOR_DROP below the
    # maximum log-posterior along each axis's marginal, and holds the realisations' optima
    drop = max(BOX_LOG_L_DROP, BOX_POSTERIOR_DROP * inflation)
    scale = np.clip(np.maximum(np.sqrt(2.0 * drop * _marginal_variance(hessian)), 3.0 * mc_sigma), 0.002, 0.5)
    design_x = list(coords.from_unit(np.array(design_u))) + [x0]
    design_y.append(f0)

    for attempt in range(3):
        box_lo = np.clip(x0 - scale, z_lo, z_hi)
        box_hi = np.clip(x0 + scale, z_lo, z_hi)
        lhs = qmc.LatinHypercube(d=dim, seed=rng).random(surface_design_points(dim))
        for u in lhs:
            x = box_lo + u * (box_hi - box_lo)
            design_x.append(x)
            design_y.append(log_l_z(x))
        xs, ys = np.array(design_x), np.array(design_y)
        ok = ys > -1e299
        span = (box_hi - box_lo)
        surrogate = RBFInterpolator((xs[ok] - box_lo) / span, ys[ok], kernel="thin_plate_spline",
                                    degree=2, smoothing=1e-3 * max(len(ys), 1))
        best = float(np.max(ys[ok]))

        def log_prob(x):
            # vectorised over walkers; uniform prior in the appearance coordinates within the box
            x = np.atleast_2d(x)
            inside = np.all((x > box_lo) & (x < box_hi), axis=1) & ~np.isnan(to_unit(x)[:, 0])
            out = np.full(len(x), -np.inf)
            if inside.any():
                value = surrogate((x[inside] - box_lo) / span)
                out[inside] = np.where(np.isfinite(value), (value - best) / inflation, -np.inf)
            return out

        walkers = 4 * dim + 8
        start = x0 + 0.01 * scale * rng.normal(size=(walkers, dim))
        start = np.clip(start, box_lo + 1e-9, box_hi - 1e-9)
        sampler = emcee.EnsembleSampler(walkers, dim, log_prob, vectorize=True)
        # emcee's moves draw from a copy of numpy's global state unless given one: seeded from ``seed``,
        # a posterior is the same in every process (before, two runs of one fit's posterior gave C-bar
        # 95 % upper ends 0.707 and 0.530: soap_hg with its medium, session 32)
        sampler.random_state = np.random.RandomState(int(rng.integers(2**32))).get_state()
        state = start
        tau_old = None
        converged = False
        steps = 0
        while steps < max_steps:
            state = sampler.run_mcmc(state, 500, progress=False)
            steps += 500
            tau = sampler.get_autocorr_time(tol=0)
            if progress is not None:
                progress({"stage": "sampling", "steps": steps, "tau": float(np.max(tau))})
            if tau_old is not None and np.all(steps > 50 * tau) and np.all(np.abs(tau - tau_old) < 0.05 * tau):
                converged = True
                break
            tau_old = tau
        kept = dict(discard=int(2 * np.max(tau)) + 1, flat=True, thin=max(int(np.max(tau) / 2), 1))
        chain = sampler.get_chain(**kept)
        chain_log_prob = sampler.get_log_prob(**kept)
        at_wall = np.mean((chain - box_lo < 0.02 * span) | (box_hi - chain < 0.02 * span), axis=0)
        grow = (at_wall > 0.02) & ((box_lo > z_lo + 1e-5) | (box_hi < z_hi - 1e-5))
        if not grow.any() or attempt == 2:
            if grow.any():
                notes.append("posterior mass still at the design-box wall after two enlargements")
            break
        scale = np.where(grow, np.minimum(2.0 * scale, 1.0), scale)  # the box is clipped to the domain
        notes.append(f"design box enlarged along {[coords.names[i] for i in np.where(grow)[0]]}")

    # 4. the chain's peak moves to the realisations' mean optimum, and the chain is widened by
    # that mean's error. The peak, not realisation 0's optimum: on a render noisy next to the data
    # the surrogate through the design peaks off that profile optimum (soap_hg at 2k photons: by
    # 0.02 in g, and the 95 % interval missed all five realisations' optima)
    shift = _resolved_shift(centre - chain[int(np.argmax(chain_log_prob))], chain, mc_cov)
    moved = chain + shift + _student_t_draws(rng, mc_cov / MC_REALISATIONS, MC_REALISATIONS - 1, len(chain))
    unit = to_unit(moved)
    # samples moved off the family (no phase function there: outside the prior's support) are dropped
    kept_rows = ~np.isnan(unit[:, 0])
    if kept_rows.mean() < 0.5:  # a chain pressed against the support's edge: clip rather than lose it
        unit = to_unit(np.clip(moved, z_lo, z_hi))
        kept_rows = ~np.isnan(unit[:, 0])
        if not kept_rows.any():
            unit, kept_rows = to_unit(chain), np.ones(len(chain), dtype=bool)
    if not kept_rows.all():
        notes.append(f"{1 - kept_rows.mean():.1%} of the samples moved off the family by step 4 were dropped")
    chain = np.clip(unit[kept_rows], 1e-9, 1 - 1e-9)
    forward_model_sigma = {n: float(v) for n, v in zip(coords.names, mc_sigma)}
    notes.append(f"forward-model error of one render's optimum (sampler's coordinates), from {MC_REALISATIONS} "
                 "realisations: " + ", ".join(f"{n} {v:.2g}" for n, v in forward_model_sigma.items())
                 + f"; the chain is centred on their mean (shift {', '.join(f'{v:+.2g}' for v in shift)}) "
                 f"and widened by its error (Student t, {MC_REALISATIONS - 1} degrees of freedom)")

    values = np.array([family.from_unit(x) for x in chain])
    derived = {name: values[:, i] for i, name in enumerate(family.names)}
    phases = [family.phase(v) for v in values]
    derived["mean_cosine"] = np.array([p.mean_cosine for p in phases])
    derived["D_C"] = np.array([p.D_C for p in phases])
    derived["C2"] = np.array([p.C2 for p in phases])

    def central(a, level):
        lo, hi = np.percentile(a, [50 - level / 2, 50 + level / 2])
        return [float(lo), float(hi)]

    median_x = np.median(chain, axis=0)
    like, _ = model.score(family.from_unit(median_x), 4 * photons, settings.seed + 2000, weighted=False)
    tau = sampler.get_autocorr_time(tol=0)
    n_keep = min(len(chain), 2000)
    pick = rng.choice(len(chain), size=n_keep, replace=False) if len(chain) > n_keep else slice(None)
    return Posterior(
        family=family.name,
        median={k: float(np.median(v)) for k, v in derived.items()},
        interval68={k: central(v, 68) for k, v in derived.items()},
        interval95={k: central(v, 95) for k, v in derived.items()},
        samples={k: v[pick].tolist() for k, v in derived.items()},
        tau=[float(t) for t in tau],
        acceptance=float(np.mean(sampler.acceptance_fraction)),
        effective_samples=float(walkers * steps / max(float(np.max(tau)), 1.0)),
        converged=bool(converged), design_renders=model.renders,
        surrogate_log_likelihood=float(surrogate((coords.from_unit(median_x[None, :]) - box_lo) / span)[0]),
        verified_log_likelihood=float(like.log_likelihood),
        seconds=time.perf_counter() - started, notes=notes, forward_model_sigma=forward_model_sigma,
        noise_inflation=float(inflation),
        residual_correlation={str(k): {"ratio": correlation.ratios[k], "stderr": correlation.stderrs[k],
                                       "blocks": correlation.blocks[k]} for k in correlation.ratios})
