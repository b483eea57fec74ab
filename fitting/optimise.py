"""Best fits by rendering in the loop, with NLopt.

For one family, the objective is minus the log-likelihood of the measurement
(``fitting.likelihood``) given a render of the laser-slab forward model
(``renderer.slab_tracer``) on the measurement's grid. The search runs in
the unit box of the family's mapped parameters (``renderer.phase.families``), in
three stages with a growing photon budget:

1. **global**: NLopt ``GN_CRS2_LM`` (controlled random search with local
   mutation) with ``global_evaluations`` renders of ``photons`` photons (a
   family of one parameter: ``GN_DIRECT_L``, ``DIRECT_EVALUATIONS``); or,
   for a two-component family whose forward lobe must be sharp (its nested
   lobe's optimum has C-bar >= ``SCREEN_MEAN_COSINE``: the wax samples),
   **screening and racing** (:func:`screen_and_race`): a Sobol sample of the
   unit box scored at ``photons``, its best re-scored on a fresh seed with
   more photons, the best of those by log L less two Monte Carlo errors. A
   sharp lobe's renders have rare bright spikes, CRS2's best render among them
   is mostly its luckiest noise (the winner's curse), and it lost the two-lobe
   wax_mix truth's basin for 3 of 4 seeds. Any other two-component family is
   screened and raced in **appearance coordinates about its nested lobe's C-bar**
   (:func:`appearance_screen_size` points with C-bar within
   ``APPEARANCE_SCREEN_HALF_WIDTH`` of the lobe's): its 30,000-photon renders
   cannot rank its mixtures (soap_mix: CRS2 left the truth's basin for 3 of 5
   seeds), and the lobe's optimum tells C-bar, the best-determined coordinate.
   A lobe with its medium is screened and raced in the **similarity
   coordinates** (``Family.similarity_from_unit``: the reduced scattering
   coefficient and the effective attenuation in place of sigma_s and sigma_a),
   along whose axes its likelihood's ridges lie; the local stage and the polish
   search them too (CRS2 in the unit box ended on the ridges 0.31-0.34 off in
   C-bar on soap_hg and soap_vmf, and in these coordinates 0.02-0.11 off, its
   luckiest render at 80 or 120 evaluations; screened, soap_hg's seeds 1 and 2
   ended 0.010 and 0.002 off, session 31);
2. **local**: NLopt ``LN_BOBYQA`` from the global optimum, with
   ``LOCAL_PHOTONS_FACTOR`` (2) x the photons (``SCREEN_LOCAL_PHOTONS_FACTOR`` (16) x after
   screening the unit box), relative tolerance ``xtol_rel`` on the unit coordinates and at
   most ``local_evaluations`` renders. Not after a screen about C-bar: its race's winner,
   scored at 8x the photons on a fresh seed, stands, and the polish goes on from it (soap_mix,
   ``hg+hg``, seeds 1-8, judged at 1.92M photons: median -27,060 without the local stage, -27,250
   with it, better for 5 of 8 seeds, 8 s faster a fit; D_C within 0.05 for 7 of 8 seeds (8 with
   it), C-bar within 0.02 for 6 of 8 either way);
3. **polish** (``polish=True``, and for the winner of ``fitting.model_selection``):
   when a render at the local optimum is noisier than the data (its
   variance over ``POLISH_NOISE_SHARE`` = 2 times the data's), the local
   search again from there (at most ``POLISH_EVALUATIONS_FACTOR`` x BOBYQA's 2 d + 1
   interpolation points) with the photons that make it quiet enough: a
   render's variance falls as 1 / photons, so the share measured at the local
   optimum says how many (``POLISH_TARGET_SHARE``, :func:`polish_photons`;
   at most ``POLISH_MAX_PHOTONS_FACTOR`` x ``FitSettings.photons``; the
   status keeps the final ``polish_share``, and ``FitReport.noisy_best``
   flags a winner still above it). With common random numbers a search on renders
   noisier than the data follows their noise, and a sharp lobe (wax HG
   g = 0.9, whose phase function peaks 190x above isotropic) makes rare
   bright spikes: on the bundled soap_hg sample g 0.489 at a share of 6.5,
   0.4991 polished; wax_hg g 0.8947 still 11x noisier at 1.92M photons,
   0.8996 at 7.68M. Only the answer pays for it: the losing families'
   log-likelihoods are far enough apart without it. After screening (a sharp
   two-component fit) the polish is by response surfaces instead
   (:func:`response_surface_polish`): rounds of quadratic least squares over a
   box of renders at the local stage's photons, a fresh seed per round, for
   ``RESPONSE_SURFACE_ROUNDS`` rounds and more while the surface's maximum is
   on its box's wall. Such a fit's weakly determined
   direction is a ridge across the axes (wax_mix: mostly the backward lobe's
   g), along which BOBYQA's small steps stop on the renders' noise.
   Posterised data are polished by coordinate-wise parabolas
   (``fitting.parabola_polish``, :func:`band_polish_photons`) when the Monte Carlo error of
   the band log-likelihood at the local optimum exceeds the data's own spread of log L: the
   bands locate the glow's contours to ``LOG_JITTER``, far more sharply than the local
   stage's renders do;
4. **verification**: a fresh render (new seed) with ``VERIFY_PHOTONS_FACTOR``
   x the photons at the optimum (:func:`verify_fit`); its log-likelihood,
   with the data's variance alone as weights, is the one reported, with its
   Monte Carlo standard error (:meth:`ForwardModel.log_likelihood_stderr`).
   The likelihood is unbiased at any photon count (``fitting.likelihood``),
   so more photons only shrink that error: a render whose error exceeds
   ``VERIFY_STDERR_FACTOR`` x the data's own spread of log L is rendered again
   with the photons that bring it there (:func:`verify_quietly`, at most
   ``VERIFY_MAX_PHOTONS_FACTOR`` x), and model selection asks for more
   where two families are too close to call (:func:`refine_verification`,
   ``fitting.model_selection``), not for every family.

Within a stage every render uses the same seed (common random numbers), so
the objective changes smoothly with the parameters between the rare flips
of a random decision, rather than being fresh noise at every point. The
weights of the search stages' likelihood include a fixed reference render
variance (:meth:`ForwardModel.reset_weights`). The
result says why each stage stopped (NLopt's return code and message).
Parameters are clipped to their bounds by construction.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import nlopt
import numpy as np
from scipy import ndimage, optimize
from scipy.stats import qmc

from acquisition.measurement import Measurement
from acquisition.shape import ShapeClass, back_trough, classify_contours
from renderer.phase.families import Family
from renderer.phase.families import family as family_by_name
from fitting.entry_point import MIN_SIGMA_PX, profile_entry_shift
from fitting.likelihood import (LikelihoodResult, band_render, posterised_log_likelihood, raw_log_likelihood,
                                smooth_batches)
from fitting.parabola_polish import PROFILE_STEP_MAX, parabola_polish, parabola_steps
from renderer.phase import describe
from renderer.slab_scene import Medium, SlabScene
from renderer.slab_tracer import TracerSettings, render_slab

__all__ = ["FitResult", "FitSettings", "fit_family", "global_fit", "continue_fit", "refine_nested_lobe", "ForwardModel",
           "verify_fit",
           "refine_verification", "polish_fit", "nested_start", "screen_and_race", "appearance_screen_size", "screened",
           "response_surface_polish",
           "surface_design_points", "band_polish_photons", "BAND_POLISH_STDERR", "VERIFY_PHOTONS_FACTOR",
           "VERIFY_SEED_OFFSET", "VERIFICATION_KEYS", "verify_quietly", "quieter_verification",
           "VERIFY_STDERR_FACTOR", "VERIFY_MAX_PHOTONS_FACTOR"]

_NLOPT_MESSAGES = {
    nlopt.SUCCESS: "success", nlopt.STOPVAL_REACHED: "stopval reached",
    nlopt.FTOL_REACHED: "ftol reached", nlopt.XTOL_REACHED: "xtol reached",
    nlopt.MAXEVAL_REACHED: "maximum evaluations reached", nlopt.MAXTIME_REACHED: "maximum time reached",
    nlopt.FAILURE: "failure", nlopt.INVALID_ARGS: "invalid arguments",
    nlopt.OUT_OF_MEMORY: "out of memory", nlopt.ROUNDOFF_LIMITED: "roundoff limited",
    nlopt.FORCED_STOP: "forced stop",
}


@dataclass(frozen=True)
class FitSettings:
    """Budgets and tolerances of :func:`fit_family`.

    Attributes
    ----------
    photons : int
        Photons per render in the global stage (``LOCAL_PHOTONS_FACTOR`` = 2x in the local
        stage, ``SCREEN_LOCAL_PHOTONS_FACTOR`` = 16x after screening, ``VERIFY_PHOTONS_FACTOR``
        = 16x in the verification).
    global_evaluations, local_evaluations : int
        Render budgets of the two search stages (CRS2's and BOBYQA's; screening's sample size
        follows the family's dimension, :func:`screen_and_race`).
    xtol_rel : float
        Relative tolerance on the unit-box coordinates (local stage).
    seed : int
        Seed of the common random numbers.
    """

    photons: int = 30_000
    global_evaluations: int = 40
    local_evaluations: int = 40
    xtol_rel: float = 1e-3
    seed: int = 1


@dataclass
class FitResult:
    """The best fit of one family.

    Attributes
    ----------
    family : str
    parameters : dict
        Natural parameter values by name.
    phase : str
        The fitted phase function's text form.
    mean_cosine, D_C, C2 : float
        Its functionals (Eq. 5, 9, Sec. 7.1).
    log_likelihood : float
        From the verification render.
    chi2_per_pixel : float
    scale : float
        The profiled exposure scale.
    nfev : int
        Renders made.
    success : bool
    status : dict
        Per stage (``global``, ``local``, ``polish`` when it ran): NLopt's return code and
        message and the stage's photons; ``polish_share`` (the render's variance over the
        data's at the local optimum, :meth:`ForwardModel.render_noise_share`, after any
        polish; RAW data), ``polish_stderr`` (the band log-likelihood's Monte Carlo error at the
        local optimum, :func:`band_polish_photons`; posterised data), ``verification_photons``
        and ``verification_seed``; ``entry_shift`` (grid
        pixels dx, dy: the verification's profiled move of a measured entry point,
        ``fitting.entry_point``) when the entry point was measured from the photo.
    seconds : float
    skipped : list of str
        What the forward model skipped (from the verification render).
    log_likelihood_stderr : float
        Monte Carlo standard error of ``log_likelihood`` (the verification
        render's noise; :meth:`ForwardModel.log_likelihood_stderr`).
    """

    family: str
    parameters: dict
    phase: str
    mean_cosine: float
    D_C: float  # noqa: N815
    C2: float  # noqa: N815
    log_likelihood: float
    chi2_per_pixel: float
    scale: float
    nfev: int
    success: bool
    status: dict
    seconds: float
    skipped: list = field(default_factory=list)
    log_likelihood_stderr: float = 0.0

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "FitResult":
        return cls(**json.loads(text))


#: Tracer settings of the fitting renders, where they differ from ``TracerSettings``' defaults.
#: The roulette on small deposits (``deposit_floor``) keeps each image unbiased but makes dim
#: pixels spiky, so the residuals' noise changes from one parameter value to the next (measured
#: with the earlier likelihood, which had the render's variance in its variance: fresh soap hg:0.5
#: truths g 0.490-0.492 with it, 0.499-0.507 without; ``benchmarks/fit_benchmark.py``).
#: Lane packing (``lane_photons`` > 1, 3.5x faster) keeps common random numbers because every
#: photon has its own random stream (``renderer.slab_tracer``; ``tests/test_common_random_numbers.py``).
FIT_TRACER_OVERRIDES = {"deposit_floor": 0.0}

#: The global stage of a family with one parameter (a single lobe with the medium given) is NLopt's
#: ``GN_DIRECT_L`` (DIRECT's locally biased variant [Gablonsky2001]_: deterministic trisection of the
#: unit interval) with at most this many renders (and ``FitSettings.global_evaluations``): as good
#: as CRS2's 40 in half the renders, where CRS2 in 20 (its population of 10 and as many mutations)
#: is erratic in one dimension. Measured on the 256 x 256 soap benchmark truth (``hg:0.5``), the
#: optima verified at 120k photons, seeds 1 / 2 / 3: vmf by CRS2 in 40 renders kappa 1.78 / 1.79 /
#: 1.62, log L -57,600 / -59,300 / -75,700; by CRS2 in 20 kappa 1.41 / - / 1.13, -153,900 / - /
#: -347,000; by DIRECT-L in 20 kappa 1.73 / 1.84 / 1.84, -60,600 / -60,400 / -60,700 (in 14: -65,800 /
#: -65,400 / -68,300); hg by CRS2 in 40 -54,100 / -54,600 / -55,400, by DIRECT-L in 20 -59,700 /
#: -54,000 / -56,800. The local stage starts from there; a poor start's large local gain also widens
#: the race's allowance (``fitting.model_selection``), so that it skips fewer families.
#:
#: .. [Gablonsky2001] J. M. Gablonsky and C. T. Kelley, "A locally-biased form of the DIRECT
#:    algorithm", J. Global Optim. 21, 2001.
DIRECT_EVALUATIONS = 20
#: Photons of the local stage's renders, in multiples of ``FitSettings.photons``. 2 since the
#: tracer's direction MIS (``TracerSettings.direction_mis``) halved a render's per-pixel variance
#: at equal photons (0.43-0.69x on the samples' scene: ``benchmarks/results/slab_tracer.md``), so
#: the local stage's renders are as quiet as its 4x were before; all families on the 256 x 256
#: soap benchmark truth: 121-140 s with 4x (two rivals polished), 74 s with 2x. The global stage
#: stays at 1x: at 1/2 (it only has to find the basin) all families took 58 s instead of 61 s
#: alone, but the two-lobe wax_mix sample's D_C came out 0.038 off instead of 0.014 (one run each
#: at the default budget; 0.015 in an earlier run at 1x), and the time-against-error mixture rows
#: at 16k-32k 0.11-0.17 (0.009-0.14 at 1x): accuracy first.
LOCAL_PHOTONS_FACTOR = 2
#: Polish (module docstring) when the render's variance at the local optimum exceeds this multiple
#: of the data's (median over the glow, :meth:`ForwardModel.render_noise_share`); the polish's
#: photons are those that bring it to ``POLISH_TARGET_SHARE`` (:func:`polish_photons`, re-measured
#: ``POLISH_PROBES`` times at most), at most ``POLISH_MAX_PHOTONS_FACTOR`` x ``FitSettings.photons``
#: (more: a larger ``FitSettings.photons``). Measured on the bundled samples (192 x 192
#: photosites, truths of 16M-64M photons) at the default budget: soap_hg's local optimum at a share
#: of 6.5 had g 0.489, polished (480k photons, share 1.7) 0.4991; wax hg:0.9 is 11x noisier than
#: the data at 1.92M photons (g 0.8947, D_C off by 0.068), at 7.68M 2.6x (g 0.8996, D_C 0.005).
#: With the tracer's direction MIS (renders half as noisy) the polish's photons fell under the cap:
#: wax_hg 4.71M (share 1.4, D_C off by 0.007, 88 s), the two-lobe wax_mix 4.44M (share 1.5, D_C
#: off by 0.015, 224 s; 0.124 at the 7.68M cap before, its renders then 2.3x the data's noise).
POLISH_NOISE_SHARE = 2.0
POLISH_TARGET_SHARE = 2.0
POLISH_MARGIN = 1.25
POLISH_PROBES = 2
POLISH_MAX_PHOTONS_FACTOR = 256
#: The polish of a posterised fit (:func:`band_polish_photons`, :func:`_band_polish`): when the
#: jackknife error of the band log-likelihood at the local optimum
#: (:meth:`ForwardModel.log_likelihood_stderr`) exceeds ``BAND_POLISH_STDERR`` x sqrt(n / 2),
#: sqrt(n / 2) being the data's own sampling spread of log L over n cells, the fit is polished by
#: coordinate-wise parabolas (``fitting.parabola_polish``) at the photons that bring that error there
#: (it falls as 1 / sqrt(photons)), at least ``BAND_POLISH_MIN_PHOTONS_FACTOR`` x
#: ``FitSettings.photons``, on the polish's seed, with stencils ``BAND_POLISH_STEP_FACTOR`` x the
#: posterior's half-widths and ``BAND_POLISH_POINTS`` renders each. The band likelihood of one
#: render is jagged (jumps of ~200 in log L between g 0.01 apart at 480k photons on the soap
#: sample), and over the posterior's +-0.025 stencils the curvature changes log L by less than that;
#: over +-0.1 it dominates. The floor: below ~400k photons the renders' noise still biases the
#: band likelihood (parabola vertices at 240k: 0.483 for the truth 0.5). Measured at the default
#: budget (60k-photon local stage, errors there 300-1,890; C-bar errors after the polish):
#: - this setting: soap_hg (hg:0.5) -0.018, -0.015 (480k, 31-34 s); -0.010, -0.002, -0.002, -0.002
#:   at 420k without the floor; soap_vmf (vmf:2) -0.014, -0.001 (480k, 36 s); wax_vmf (vmf:10)
#:   -0.0014, D_C -0.014 (the 7.68M cap, 24 renders, 348 s);
#: - the posterior's stencils (+-0.025, 4 renders): at 0.5 x sqrt(n / 2), soap_hg +0.001, -0.007,
#:   -0.010, +0.022 (1.68M, 48-61 s), soap_vmf -0.009 (3.12M, 122 s), wax_vmf D_C +0.0009 (the cap,
#:   237 s); at 1 x: soap_hg -0.007, -0.042 (420k), soap_vmf -0.0015, -0.020 (780k);
#: - +-0.06, 6 renders: soap_hg -0.015, -0.011, -0.006, +0.006 (420k, 23 s); +0.016, +0.009,
#:   -0.006, +0.009 (870k, 45 s);
#: - two realisations averaged (the posterior's stencils, 1.68M): -0.009, -0.020, -0.004 in twice
#:   the time. One realisation's optimum scatters by ~0.01 whatever the photons: the posterior,
#:   which averages five and widens by their scatter, covers the truth (soap_hg.png from the 0.482
#:   fit: median 0.4910, 95 % [0.4560, 0.5238]).
#: BOBYQA at such photons stopped on the jumps (g 0.44-0.47 from 0.41-0.45, session 20, before the
#: smoothing of ``fitting.likelihood.band_render``).
BAND_POLISH_STDERR = 1.0
BAND_POLISH_MIN_PHOTONS_FACTOR = 16
BAND_POLISH_STEP_FACTOR = 4.0
BAND_POLISH_POINTS = 8
#: The polish's renders: at most this many times BOBYQA's interpolation set (2 d + 1 points for d
#: parameters), and at most ``FitSettings.local_evaluations``. It starts within the render noise's
#: displacement of the data's optimum, and its renders cost 8-160x the local stage's: measured from
#: one local optimum each at the default budget (the bundled samples), 2 x the set against 40
#: renders: wax_hg C-bar / D_C errors 0.0001 / 0.0014 in 54 s against 0.0005 / 0.0066 in 118 s, the
#: two-lobe wax_mix 0.0038 / 0.038 in 147 s against 0.0040 / 0.041 in 276 s; all families on the
#: 256 x 256 soap benchmark truth: the winner hg's polish g 0.4986 in 9.5 s against 0.4985 in 18 s.
POLISH_EVALUATIONS_FACTOR = 2
#: The polish's first steps: ``POLISH_STEP`` in the unit box for one parameter; for more, BOBYQA
#: runs in the posterior's appearance coordinates (``Family.appearance_from_unit``: C-bar in place of
#: the forward lobe's coordinate, ``fitting.posterior`` step 1) with steps of ``POLISH_APPEARANCE_STEP``.
#: A two-component family's likelihood has a ridge along which C-bar stays put; across the unit box's
#: axes BOBYQA's first quadratic model (2 d + 1 points, no cross terms) stops on the realisation's
#: roughness short of its optimum. Measured on the two-lobe ``soap_mix`` sample
#: (``0.8*hg:0.6+0.2*hg:-0.6``), ``hg+hg`` polished from each seed's local optimum with 14 renders at
#: 390k photons, judged on a fresh 1.92M render (the truth -26,876), seeds 1 / 3 / 7 / 8: in the unit
#: box with step 0.02 D_C 0.059 / 0.003 / 0.125 / 0.090 off (-27,409 / -27,226 / -29,020 / -27,288);
#: step 0.05 0.055 / - / 0.124 / 0.082; in appearance coordinates with 0.02 0.049 / 0.004 / 0.097 /
#: 0.063, with 0.05 0.021 / 0.035 / 0.029 / 0.049 (-27,148 / -27,220 / -27,243 / -27,129). On seed
#: 1's polish realisation the truth scores -27,532, the unit box's end -27,669, this end -27,487.
POLISH_STEP = 0.02
POLISH_APPEARANCE_STEP = 0.05
#: The polish's renders are on ``FitSettings.seed`` + this (its own common random numbers; the
#: response surfaces' rounds on this + 0, 1, ...).
POLISH_SEED_OFFSET = 500
#: Photons of the verification render, in multiples of ``FitSettings.photons``, and its seed's
#: offset from ``FitSettings.seed`` (the search stages' renders are on the seed and the polish's on
#: ``POLISH_SEED_OFFSET``: the verification's noise is its own).
VERIFY_PHOTONS_FACTOR = 16
VERIFY_SEED_OFFSET = 1000
#: A fit's verification (:func:`verify_quietly`) is rendered again with more photons while its Monte
#: Carlo error exceeds ``VERIFY_STDERR_FACTOR`` x sqrt(n / 2), the sampling spread of the data's own
#: log-likelihood over n pixels (-2 log L is chi-square with n degrees of freedom), at most
#: ``VERIFY_MAX_PHOTONS_FACTOR`` x ``FitSettings.photons``: the families' log-likelihoods are then
#: compared near the data's precision, not the renders'. A sharp lobe's renders are spiky: on the
#: two-lobe wax_mix sample (9,182 valid cells, sqrt(n / 2) = 68, a target of 542) the jackknife
#: errors at 480k photons were 680-1,300 for vMF-forward fits and 5,500-10,500 for HG-forward ones
#: (g 0.92-0.95), 150-650 at 7.68M; on the 256 x 256 soap benchmark truth (16,384 cells, a target
#: of 724) 120-300 at 480k, which stay as they are. 8 rather than 4 (a target of 271 on wax_mix
#: would take every one of its fits to the cap, 16 s each; the close calls are refined anyway).
VERIFY_STDERR_FACTOR = 8.0
VERIFY_MAX_PHOTONS_FACTOR = 256
#: The keys of ``FitResult.status`` that a verification (:func:`verify_fit`) writes: they describe
#: its render, and go with the log-likelihood they came with.
VERIFICATION_KEYS = ("verification_photons", "verification_seed", "entry_shift", "predicted_shape")
#: :func:`global_fit`'s verification: photons (multiples of ``FitSettings.photons``) and seed offset
#: (a render's photons are the first of a larger render's with the same seed: a new seed, so the
#: two verifications are independent).
GLOBAL_VERIFY_PHOTONS_FACTOR = 4
GLOBAL_VERIFY_SEED_OFFSET = 2000
#: Screening and racing the unit box (:func:`screen_and_race`) is the global stage of a
#: two-component family whose start (its nested lobe's optimum, :func:`global_fit`) has C-bar of
#: at least ``SCREEN_MEAN_COSINE`` (the others are screened about C-bar, ``APPEARANCE_SCREEN_*``).
#: Its forward lobe is then sharper still (C-bar = w C-bar_f +
#: (1 - w) C-bar_b with C-bar_b <= 0 and w <= 1, so C-bar_f >= C-bar), and a sharp lobe's renders
#: are spiky: at the wax_mix truth (forward vMF kappa 25) 270 times noisier than the data at
#: 30,000 photons, soap's truths 16-28 (``ForwardModel.render_noise_share``). The start's own
#: render does not tell: wax_mix's nested vmf optimum (kappa 5.7) renders as quietly as soap's
#: (share 40 against 17-29, jackknife error in log L 2,900 against 2,900-6,800). Measured starts:
#: soap 0.49-0.50 (CRS2 finds their basins: the coverage runs), wax 0.83-0.89. Screening costs
#: ~45 s per three-parameter family on the 256 x 256 soap benchmark truth. Not every soap start's
#: CRS2 finds the basin: on the two-lobe ``soap_mix`` sample (start ``hg:0.37``) ``hg+hg``'s ended
#: D_C 0.085 / 0.469 / 0.007 / 0.158 off (seeds 1-4; in 80 renders 0.026 / 0.231 / 0.090 / 0.168),
#: screening's 0.012 / 0.003 / 0.038 / 0.031 in 23 s, but its fits' D_C were no better after the
#: local stage and polish (0.013-0.092 off from a 64-point screen): README, *How well it works*.
SCREEN_MEAN_COSINE = 0.7
#: The Sobol sample: ``SCREEN_POINTS_BASE`` x 2^d points for d parameters (256 for three), at most
#: ``SCREEN_MAX_POINTS``; the best ``SCREEN_RACE_FRACTION`` of them (24 of 256) and the start are
#: re-scored on a fresh seed (offset ``SCREEN_RACE_SEED_OFFSET``) with ``SCREEN_RACE_PHOTONS_FACTOR``
#: x the photons, and the best by log L - ``SCREEN_RACE_STDERRS`` jackknife errors wins. Measured on
#: the two-lobe wax_mix sample (``benchmarks/results/fit_wax_mix_basins.md``): the point of the
#: sample nearest the truth ranked 6-14th of ~195 feasible ones at 30,000 photons, and the race
#: picked a point of the truth's basin for the three seeds CRS2 lost (2, 3, 4).
SCREEN_POINTS_BASE = 32
SCREEN_MAX_POINTS = 1024
SCREEN_RACE_FRACTION = 3 / 32
SCREEN_RACE_PHOTONS_FACTOR = 8
SCREEN_RACE_SEED_OFFSET = 3000
SCREEN_RACE_STDERRS = 2.0
#: Racing's elimination [Maron1994]_: a screened point whose score + ``SCREEN_PRUNE_STDERRS`` jackknife
#: errors is below the largest score - as many of its own is not raced (the start always is). A
#: render whose one batch holds a lucky bright path has that path's effect as its jackknife error,
#: so a lucky score does not eliminate the basin. Measured (``benchmarks/results/fit_history.md``,
#: session 32): a lobe with its medium (soap_hg) raced 24 points whose 30,000-photon order the race
#: kept exactly, 10-50 x their errors apart, and three media of high albedo (2,500 scattering events
#: a photon) cost 64 s of its 83; with the elimination it races one point and the start, and its fits
#: (soap_hg seeds 1, 2, soap_vmf) are the same in 60-83 s instead of 134-182 s. The two-lobe race
#: winners of wax_mix (seeds 1, 2) and soap_mix (1, 2) survive 3 errors; one of wax_mix's not 2.
#:
#: .. [Maron1994] O. Maron and A. W. Moore, "Hoeffding races: accelerating model selection search for
#:    classification and function approximation", NIPS 6, 1994.
SCREEN_PRUNE_STDERRS = 4.0
#: The screen of the other two-component families (the start's C-bar below ``SCREEN_MEAN_COSINE``):
#: ``APPEARANCE_SCREEN_POINTS_BASE`` x 2^d scrambled Sobol points for d parameters (64 for three, at most
#: ``APPEARANCE_SCREEN_MAX_POINTS``) in appearance coordinates (``Family.appearance_from_unit``), C-bar within
#: +-``APPEARANCE_SCREEN_HALF_WIDTH`` of the start's (its nested lobe's optimum), the other coordinates over
#: their unit range; its best 2^d (at most ``APPEARANCE_SCREEN_MAX_RACED``) and the start are raced as above.
#: Measured on the two-lobe soap_mix sample (``hg+hg``, truth C-bar 0.36, D_C 1.531; the start
#: ``hg:0.37``-``0.39``), the global optimum's D_C off by, seeds 1-8: +0.057 / -0.001 / -0.009 / -0.022 /
#: +0.026 / -0.043 / +0.033 / +0.046 (judged at 1.92M photons -27,100 to -27,700; the truth -26,876), where
#: CRS2's was -0.085 / +0.469 / +0.007 / -0.158 / +1.047 (seeds 1-5), a 64-point screen of the unit box's
#: -0.062 to -0.112 for 6 of 8; 32 points about C-bar left seeds 1-3 -0.146 / -0.085 / -0.149 off, 4 raced
#: seeds 2 / 3 / 5 -0.077 / -0.119 / -0.081, and a race at 4x the photons seeds 2 / 3 +0.071 / -0.119 (of 6).
#: With the medium fitted, the screen about C-bar also holds the medium within +-``SIMILARITY_SCREEN_HALF_WIDTH``
#: of the start's in the unit coordinates of its similarity coordinates (``Family.similarity_from_unit``:
#: 0.005 is a factor 1.07 in sigma_s' and in sigma_tr), and the start is the nested lobe after its local
#: stage (:func:`global_fit`): the lobe's fit tells the diffuse glow, which the similarity relation ties
#: to sigma_s' and sigma_tr, and those are sharp: on soap_mix at the truth (-26,700 in log L at 120k
#: photons) 0.005 off in either costs ~3,000 and 0.01 ~10,000, where the phase function's ridge from a
#: fit 0.12 low in C-bar to the truth gains ~1,600. Measured (``benchmarks/results/fit_history.md``,
#: session 33), soap_mix's hg+hg with its medium, seeds 1 / 2, log L at 480k photons (the truth -26,833 /
#: -26,919): over the whole box (128 points in five dimensions, a point within +-0.03 of the medium in
#: both: 0.4 %) -43,600 (1.92M); +-0.03 about the lobe's global optimum C-bar 0.136 / 0.149 low, -31,700 /
#: -28,300 (that optimum was 0.026 off the truth's medium: seed 2's, C-bar 0.09, sigma_a 0.0036); +-0.005
#: about it 0.301 low (seed 2); +-0.005 about the lobe's local optimum, with the polish's steps
#: ``SIMILARITY_STEP`` in the medium's coordinates, 0.100 / 0.046 low at -27,488 / -26,896: the
#: phase function's ridge is left, not the medium (whose sigma_s' is right to 1-2 % in all of them).
SIMILARITY_SCREEN_HALF_WIDTH = 0.005
#: The BOBYQA polish's initial step in the medium's similarity coordinates (the phase function's:
#: ``POLISH_APPEARANCE_STEP``): ``SIMILARITY_SCREEN_HALF_WIDTH``'s sharpness. The local stage of a lobe
#: with its medium keeps 0.05 in all (soap_vmf, seed 1, with this step there: sigma_a 0.0165 for 0.01,
#: log L -41,100 at 480k photons).
SIMILARITY_STEP = 0.005
APPEARANCE_SCREEN_POINTS_BASE = 8
APPEARANCE_SCREEN_MAX_POINTS = 128
APPEARANCE_SCREEN_HALF_WIDTH = 0.08
APPEARANCE_SCREEN_MAX_RACED = 16
#: The local stage's photons after screening, in multiples of ``FitSettings.photons``: for sharp
#: lobes the local stage at 2x follows the renders' noise (from the wax_mix truth itself it moved
#: from kappa 25 to 38.3, log L -39,100 against -28,300; at 16x it stayed at kappa 25.3).
SCREEN_LOCAL_PHOTONS_FACTOR = 16
#: The polish after screening (:func:`response_surface_polish`): at least ``RESPONSE_SURFACE_ROUNDS``
#: rounds of ``8 d + 4`` Latin-hypercube renders (the posterior's design size, ``fitting.posterior``)
#: in a box of +-``RESPONSE_SURFACE_HALF_WIDTH`` (unit coordinates) about the current point, at the
#: local stage's photons, each round on a fresh seed; more (at most ``RESPONSE_SURFACE_MAX_ROUNDS``)
#: while the surface's maximum is on the box's wall (beyond ``RESPONSE_SURFACE_WALL`` of the half
#: width): the ridge goes on. Measured on the two-lobe wax_mix sample from seed 1's
#: local optimum (kappa 14.2, g_b -0.595, w 0.933), scored at 4M photons on a fresh seed (the truth:
#: -25,500 to -26,000): BOBYQA polish at 2.64M photons (14 renders, step 0.02) -30,800, with 35
#: renders -30,700, with step 0.05 -28,760, 0.1 -31,980; coordinate-wise parabolas
#: (``fitting.posterior``'s ``_profile_optimum``, 45 renders at 480k) -30,020; these response
#: surfaces at 480k (87 renders, 106 s against the BOBYQA polish's 112-123 s) -27,940, with a box of
#: +-0.15 shrinking 0.6x per round -27,310. The weakly determined direction is a ridge across the
#: axes (from that local optimum to the truth: g_b +0.31, kappa +0.07, w -0.07 in unit coordinates);
#: a quadratic's cross terms follow it where axis steps and small trust regions stop on the
#: renders' piecewise noise. At least 6 rounds, not 3 (session 22): one round's maximum inside its
#: box is a weak signal at 480k photons (the surfaces' residual sd ~2,500 in log L on wax_mix), and
#: after 3 rounds all eight families' ``vmf+hg`` polish (from its race's local optimum) stopped at
#: kappa 17.1, g_b -0.56, w 0.92 (D_C 0.084 off), 4,900 below the truth's log L, losing to ``hg+hg``
#: (D_C 0.060 off: the wrong kind won). From that end, nine rounds, each centre scored at 2M photons:
#: -29,800 (start), -27,100, -27,200, -25,600, -27,300, -24,700, -24,500 (kappa 25.7, g_b -0.32,
#: w 0.90: the truth's point, which scores -24,400 at 4M), then along the ridge's flat top to kappa
#: 29.6 (-24,900, within the 2M renders' errors of 550-1,070); D_C within 0.04 of the truth from the
#: third round on. The surfaces' predicted gains (0.6-2.8 standard errors in every round) did not tell
#: the ridge's climb from its top.
RESPONSE_SURFACE_ROUNDS = 6
RESPONSE_SURFACE_MAX_ROUNDS = 9
RESPONSE_SURFACE_WALL = 0.95
RESPONSE_SURFACE_HALF_WIDTH = 0.06


class ForwardModel:
    """Renders and scores a measurement for natural parameters of a family."""

    def __init__(self, measurement: Measurement, family: Family):
        self.measurement = measurement
        self.family = family
        self.scene = SlabScene(**measurement.to_scene_kwargs())
        coefficients = measurement.sidecar.medium_coefficients
        if coefficients is None and not family.fit_medium:
            raise ValueError("the sidecar gives no `medium`: fit it too (`fit_medium=True`, "
                             "`slabfit fit --fit-medium`)")
        self.coefficients = coefficients
        self.renders = 0
        # a measured entry point moves within its uncertainty (fitting.entry_point); a given one does not
        reg = measurement.registration
        self.entry_sigma_px = float(reg.entry_uncertainty_px) if reg.source == "image" else 0.0
        self._weights = None
        self._last = None  # (values, photons, seed, render): the last render, for :meth:`render`

    def reset_weights(self) -> None:
        """Forget the reference render variance of the weights (at the start of a search stage).

        The next weighted :meth:`score` takes its render's variance (scaled to the data,
        smoothed over 1 px) as the reference; later ones scale it by the photon ratio. The
        reference is the same for every parameter value, so it sets the weights of the
        likelihood (``fitting.likelihood``) without steering the fit.
        """
        self._weights = None

    def medium(self, values) -> Medium:
        fitted = self.family.medium(values)
        sigma_s, sigma_a = fitted if fitted is not None else self.coefficients
        return Medium(sigma_s, sigma_a, self.family.phase(values))

    def render_noise_share(self, render, scale: float) -> float:
        """Median over the glow of the render's variance over the data's (RAW); 0 for posterised data.

        The glow is the valid pixels where the render exceeds 5 % of its brightest pixel, or of
        its brightest valid one when that leaves none (a sharp lobe's render at few photons can
        have its brightest spike on a saturated, masked pixel). The polish's thresholds were
        measured with the first: counted from the brightest valid pixel, the glow takes in dimmer,
        quieter pixels (wax_hg's polish then stopped at 3.87M photons, D_C 0.057 off, against
        4.71M and 0.007).
        """
        m = self.measurement
        if m.kind != "raw" or not m.valid.any():
            return 0.0
        image, variance = m.cells_from_render(render.radiance, render.stderr**2, render.batch_radiance)
        glow = m.valid & (image > 0.05 * float(np.max(image)))
        if not glow.any():
            glow = m.valid & (image > 0.05 * float(np.max(image[m.valid])))
        if not glow.any() or not math.isfinite(scale):
            return 0.0
        return float(np.median(scale * scale * variance[glow] / np.maximum(m.variance[glow], 1e-300)))

    def log_likelihood_stderr(self, render) -> float:
        """Monte Carlo standard error of an unweighted :meth:`score` (the verification's).

        The jackknife over the render's independent batch images [Efron1982]_: the
        log-likelihood (data variance as weights, no entry shift) of each leave-one-batch-out
        image, with its variance from the remaining batches; the error is
        ``sqrt((B - 1) / B * sum (L_(b) - mean)^2)``. It holds for the nonlinear
        statistic (the render's noise enters the debiased residuals squared) and for
        correlated pixels. 0 when the render kept no batches.

        .. [Efron1982] B. Efron, *The Jackknife, the Bootstrap and Other Resampling
           Plans*, SIAM, 1982, ch. 3.
        """
        m = self.measurement
        batches = render.batch_radiance
        if batches is None or len(batches) < 3:
            return 0.0
        cells = m.batch_cells(batches)
        if m.kind != "raw":  # smoothed once: each leave-one-out image is then smoothed as a render is
            cells = smooth_batches(cells)
        values = []
        for k in range(len(cells)):
            rest = np.delete(cells, k, axis=0)
            variance = rest.var(axis=0, ddof=1) / rest.shape[0]
            values.append(self._likelihood(rest.mean(axis=0), variance).log_likelihood)
        values = np.array(values)
        if np.any(values <= -1e299):
            return 0.0
        n = len(values)
        return float(math.sqrt((n - 1) / n * np.sum((values - values.mean()) ** 2)))

    def score(self, values, photons: int, seed: int, weighted: bool = True) -> tuple[LikelihoodResult, object]:
        """Render at natural parameter ``values`` and score it: (likelihood, the render).

        The render is on the grid of ``Measurement.to_scene_kwargs`` (photosites for RAW) and
        sampled as the measurement's pixels were (``Measurement.cells_from_render``). RAW:
        ``weighted`` adds the reference render variance to the weights (:meth:`reset_weights`);
        without it the weights are the data's variance alone, the same for every family (model
        selection compares those).
        """
        render = self.render(values, photons, seed)
        m = self.measurement
        image, variance = self.cells(render)
        extra = None
        if m.kind == "raw" and weighted:
            if self._weights is None:
                base = self._likelihood(image, variance)
                self._weights = (ndimage.gaussian_filter(base.scale**2 * variance, 1.0), photons)
            reference, reference_photons = self._weights
            extra = reference * (reference_photons / photons)
        like, _ = profile_entry_shift(lambda model, model_variance: self._likelihood(model, model_variance, extra),
                                      image, variance, self.entry_sigma_px)
        return like, render

    def render(self, values, photons: int, seed: int):
        """The forward model's render at natural parameter ``values`` (``renderer.slab_tracer``).

        The same parameters (to 1e-12), photons and seed as the last render return that render
        again rather than tracing it twice (the polish's last photon probe is its search's first
        point); :attr:`renders` counts the renders traced.
        """
        values = np.asarray(values, dtype=float)
        last = self._last
        if (last is not None and last[1] == photons and last[2] == seed and last[0].shape == values.shape
                and np.allclose(last[0], values, rtol=1e-12, atol=1e-15)):
            return last[3]
        render = render_slab(self.scene, self.medium(values), TracerSettings(
            photons=photons, seed=seed, batches=8, keep_batches=True, **FIT_TRACER_OVERRIDES))
        self.renders += 1
        self._last = (values.copy(), int(photons), int(seed), render)
        return render

    def shape(self, render) -> ShapeClass:
        """The shape class of a render's glow, by the rule that classifies the photograph.

        The render is sampled on the measurement's grid (``Measurement.cells_from_render``, with its
        variance) and its back trough decides (``acquisition.shape.back_trough``, which decides
        whenever it is computed): the prediction and the contours answer the same question of the
        same kind of image. The shape calibration found every apple of 12 in renders of 150,000
        photons and a trough in none of 104 teardrops (``acquisition/data/shape_calibration.json``);
        a verification has 120,000 (a global optimum's) to 7.68M photons.
        """
        m = self.measurement
        image, variance = m.cells_from_render(render.radiance, render.stderr**2, render.batch_radiance)
        return classify_contours([], back_trough(image, m.registration, m.pixel_pitch_mm, variance))

    def cells(self, render) -> tuple[np.ndarray, np.ndarray | None]:
        """A render on the measurement's grid as its likelihood compares it: (image, variance).

        ``Measurement.cells_from_render``; for posterised data then smoothed
        (``fitting.likelihood.band_render``, the variance from the smoothed batches).
        """
        m = self.measurement
        if m.kind == "raw":
            return m.cells_from_render(render.radiance, render.stderr**2, render.batch_radiance)
        if render.batch_radiance is None:
            image, variance = m.cells_from_render(render.radiance, render.stderr**2)
            return band_render(image, variance=variance)
        image, _ = m.cells_from_render(render.radiance)  # the variance comes from the smoothed batches
        return band_render(image, m.batch_cells(render.batch_radiance))

    def _likelihood(self, image, variance, weight_variance=None) -> LikelihoodResult:
        """The measurement's likelihood (RAW or posterised) of a render sampled on its grid."""
        m = self.measurement
        if m.kind == "raw":
            return raw_log_likelihood(m.signal, m.variance, m.valid, image, variance, weight_variance)
        return posterised_log_likelihood(m.band, m.valid, image, variance)


def fit_family(measurement: Measurement, family: Family, settings: FitSettings | None = None,
               progress: Callable[[dict], None] | None = None, polish: bool = True,
               start=None) -> FitResult:
    """Best fit of ``family`` to ``measurement`` (module docstring): :func:`global_fit`, then
    :func:`continue_fit`.

    Parameters
    ----------
    polish : bool
        Run stage 3 when the local stage's renders were too noisy for the data.
    progress : callable, optional
        Called after every render with ``{"stage", "nfev", "best_log_likelihood"}``.
    start : array_like, optional
        Natural parameter values in the global stage's first population (:func:`global_fit`).
    """
    settings = settings or FitSettings()
    result = global_fit(measurement, family, settings, progress, verify=False, start=start)
    return continue_fit(measurement, family, result, settings, progress, polish=polish)


def _result(family: Family, unit, success: bool, status: dict, nfev: int, seconds: float) -> FitResult:
    """An unverified :class:`FitResult` at the unit-box point ``unit``."""
    values = family.from_unit(unit)
    phase = family.phase(values)
    d = describe(phase)
    return FitResult(family=family.name, parameters={n: float(v) for n, v in zip(family.names, values)},
                     phase=phase.to_spec(), mean_cosine=d.mean_cosine, D_C=d.D_C, C2=d.C2,
                     log_likelihood=-math.inf, chi2_per_pixel=math.inf, scale=0.0, nfev=nfev,
                     success=success, status=status, seconds=seconds)


def refine_nested_lobe(measurement: Measurement, lobe_family: Family, lobe: FitResult,
                       settings: FitSettings | None = None,
                       progress: Callable[[dict], None] | None = None) -> FitResult | None:
    """The local stage a lobe runs before a two-component family starts from its optimum ``lobe``
    (its global stage's), or None where it runs none (the medium given).

    With the medium fitted, a mixture's screen holds the medium within ``SIMILARITY_SCREEN_HALF_WIDTH``
    of its start's, and the medium of a lobe's global optimum (a screen at ``FitSettings.photons``) is
    off by more (soap_mix, seed 2: sigma_s' and sigma_tr 0.026 and 0.025 off the truth's, in unit
    similarity coordinates): the mixture starts from the lobe's local stage instead
    (:func:`continue_fit` without polish). Used by :func:`global_fit` and, among all families, by
    ``fitting.model_selection``, which keeps that local fit as the lobe's race entry.
    """
    if not lobe_family.fit_medium:
        return None
    return continue_fit(measurement, lobe_family, lobe, settings, progress, polish=False, quiet=False)


def global_fit(measurement: Measurement, family: Family, settings: FitSettings | None = None,
               progress: Callable[[dict], None] | None = None, verify: bool = True,
               start=None) -> FitResult:
    """Stage 1 alone: the global search (module docstring).

    With ``verify`` its optimum is scored on a fresh render of ``GLOBAL_VERIFY_PHOTONS_FACTOR`` x
    the photons (data variance as weights, as every verification), so that families can be
    compared before their local stages (``fitting.model_selection``); ``status["local"]`` is absent.
    ``start`` (natural values) is the first point of CRS2's population, the others random, or the
    first point raced: the search's optimum is no worse than it on the stage's renders. Without one
    a two-component family starts at its nested lobe's global optimum (``Family.values_at_nested``;
    that lobe's global stage is run first, and counted in ``nfev`` and ``seconds``;
    ``fitting.model_selection`` passes the one it has), any other family at the unit box's centre.
    With the medium fitted, the nested lobe's global stage is followed by its local stage
    (:func:`refine_nested_lobe`), whose medium the screen about C-bar holds
    (``SIMILARITY_SCREEN_HALF_WIDTH``).
    A two-component family is screened and raced (:func:`screen_and_race`): in the unit box when the
    start's C-bar is at least ``SCREEN_MEAN_COSINE``, about the start's C-bar otherwise; a lobe of one
    parameter is searched by DIRECT-L, one with the medium screened and raced in the similarity
    coordinates; CRS2 searches what is left (a lobe of one parameter with a given start).
    """
    settings = settings or FitSettings()
    model = ForwardModel(measurement, family)
    started = time.perf_counter()
    status = {}
    dim = family.dimension
    renders, seconds = 0, 0.0
    if start is None and family.nested_lobe is not None:
        lobe_family = family_by_name(family.nested_lobe, family.fit_medium)
        lobe = global_fit(measurement, lobe_family, settings, progress, verify=False)
        lobe = refine_nested_lobe(measurement, lobe_family, lobe, settings, progress) or lobe
        start = nested_start(family, lobe)
        renders, seconds = lobe.nfev, lobe.seconds
    first = np.full(dim, 0.5) if start is None else family.to_unit(start)
    if family.nested_lobe is not None:
        sharp = describe(family.phase(family.from_unit(first))).mean_cosine >= SCREEN_MEAN_COSINE
        x, code = screen_and_race(model, first, settings, status, progress, about_mean_cosine=not sharp), \
            nlopt.SUCCESS
    elif dim == 1 and start is None:  # one parameter: DIRECT-L's trisections (its start is the centre)
        glob = nlopt.opt(nlopt.GN_DIRECT_L, dim)
        glob.set_maxeval(int(min(settings.global_evaluations, DIRECT_EVALUATIONS)))
        x, code = _search(model, glob, first, settings.photons, settings.seed, "global", status, progress)
        status["global"]["method"] = "direct_l"
    elif family.fit_medium:
        x, code = screen_and_race(model, first, settings, status, progress, similarity=True), nlopt.SUCCESS
    else:
        nlopt.srand(int(settings.seed))  # CRS2's own random numbers: a fit is reproducible
        glob = nlopt.opt(nlopt.GN_CRS2_LM, dim)
        glob.set_maxeval(int(settings.global_evaluations))
        glob.set_population(max(10 * (dim + 1) // 2, dim + 2))
        glob.set_local_optimizer(nlopt.opt(nlopt.LN_BOBYQA, dim))
        x, code = _search(model, glob, first, settings.photons, settings.seed, "global", status, progress)
        status["global"]["method"] = "crs2"
    result = _result(family, x, code > 0, status, renders + model.renders, time.perf_counter() - started)
    if verify:
        result = verify_fit(model, result, GLOBAL_VERIFY_PHOTONS_FACTOR * settings.photons,
                            settings.seed + GLOBAL_VERIFY_SEED_OFFSET, started=started)
    return result


def nested_start(family: Family, lobe: FitResult) -> np.ndarray:
    """Natural values of the two-component ``family`` at its nested lobe's fit ``lobe`` (w = 1,
    ``Family.values_at_nested``): where its global stage starts."""
    names = family_by_name(family.nested_lobe, family.fit_medium).names
    return family.values_at_nested([lobe.parameters[n] for n in names])


def screen_and_race(model: ForwardModel, first, settings: FitSettings, status: dict, progress=None,
                    about_mean_cosine: bool = False, similarity: bool = False):
    """The global stage by screening and racing: for renders too noisy for CRS2 (unit-box point).

    The start ``first`` and a scrambled Sobol sample (``scipy.stats.qmc.Sobol`` seeded by
    ``settings.seed``) are scored at the global stage's photons, on one seed, with the data's variance
    as weights. The sample spans the unit box (``SCREEN_POINTS_BASE`` x 2^d points, at most
    ``SCREEN_MAX_POINTS``; the best ``SCREEN_RACE_FRACTION`` are raced) or, with ``about_mean_cosine``,
    the appearance coordinates with C-bar within ``APPEARANCE_SCREEN_HALF_WIDTH`` of the start's
    (:func:`appearance_screen_size`; points with no phase function of the family are skipped; a
    fitted medium within ``SIMILARITY_SCREEN_HALF_WIDTH`` of the start's similarity coordinates), or
    the similarity coordinates (``similarity``, ``Family.unit_from_similarity``: a lobe with its
    medium; points whose medium leaves its range are skipped). Of those best, the points that
    cannot be the best (``SCREEN_PRUNE_STDERRS``: racing's elimination) are dropped. The
    raced points and the start are scored again on a fresh seed with ``SCREEN_RACE_PHOTONS_FACTOR`` x
    the photons, and the point with the largest log L - ``SCREEN_RACE_STDERRS`` jackknife errors
    (:meth:`ForwardModel.log_likelihood_stderr`) is the stage's optimum.

    Why: a maximum over many renders that are noisier than the differences between basins picks
    the luckiest render (the winner's curse; on the two-lobe wax_mix sample CRS2's best 30,000-photon
    score was +55,854 at a point that scores -30,000 +- 49,000 on a fresh render); a broad sample
    keeps many points of the true basin among its best, and the fresh seed removes the lucky ones.
    About C-bar: a two-component family's appearance is set first by its C-bar (Eq. 5), which its
    nested lobe's optimum already tells; the sample then spends its points along the ridge of
    mixtures with that C-bar, whose D_C (Eq. 9) the 30,000-photon renders cannot rank (soap_mix).
    ``status["global"]`` records the method (``"screen"`` or ``"appearance_screen"``), the sample's
    size, the raced points and the winner's lower bound.
    """
    family = model.family
    dim = family.dimension
    photons, seed = int(settings.photons), int(settings.seed)
    start = np.clip(first, 1e-6, 1 - 1e-6)
    if about_mean_cosine:
        n_points, keep = appearance_screen_size(dim)
        z = qmc.Sobol(dim, scramble=True, seed=seed).random(n_points)
        centre = float(family.appearance_from_unit(start)[0])
        z[:, 0] = centre + APPEARANCE_SCREEN_HALF_WIDTH * (2.0 * z[:, 0] - 1.0)
        if family.fit_medium:  # and the medium about the start's, in similarity coordinates
            k = dim - 2
            about = family.similarity_from_unit(start)[k:]
            z[:, k:] = about + SIMILARITY_SCREEN_HALF_WIDTH * (2.0 * z[:, k:] - 1.0)
        # NaN rows: no phase function of the family there, or the medium leaves its range
        sample = family.unit_from_coordinates(z, appearance=True, similarity=family.fit_medium)
    else:
        n_points = int(min(SCREEN_MAX_POINTS, SCREEN_POINTS_BASE * 2**dim))
        keep = max(1, int(round(SCREEN_RACE_FRACTION * n_points)))
        sample = qmc.Sobol(dim, scramble=True, seed=seed).random(n_points)
        sample = family.unit_from_coordinates(sample, similarity=similarity)  # NaN rows: the medium leaves its range
    points = np.vstack([start, sample])
    scores, stderrs = np.full(len(points), -math.inf), np.zeros(len(points))
    for k, point in enumerate(points):
        if np.all(np.isfinite(point)):
            points[k] = np.clip(point, 1e-6, 1 - 1e-6)
            values = family.from_unit(points[k])
            if family.feasible(values):
                like, render = model.score(values, photons, seed, weighted=False)
                if math.isfinite(like.log_likelihood):
                    scores[k], stderrs[k] = like.log_likelihood, model.log_likelihood_stderr(render)
        if progress is not None:
            progress({"stage": "global", "nfev": model.renders, "best_log_likelihood": float(np.max(scores))})
    # racing's elimination: a point whose upper bound is below the best lower bound is not raced
    best_lower = float(np.max(scores - SCREEN_PRUNE_STDERRS * stderrs))
    plausible = scores + SCREEN_PRUNE_STDERRS * stderrs >= best_lower
    order = [int(k) for k in np.argsort(-scores)[:keep] if np.isfinite(scores[k]) and plausible[k]]
    raced = (list(dict.fromkeys([0, *order])) if math.isfinite(scores[0]) else order) or [0]
    race_photons, race_seed = SCREEN_RACE_PHOTONS_FACTOR * photons, seed + SCREEN_RACE_SEED_OFFSET
    winner, winner_value, winner_log_likelihood = raced[0], -math.inf, -math.inf
    for k in raced:
        like, render = model.score(family.from_unit(points[k]), race_photons, race_seed, weighted=False)
        value = like.log_likelihood - SCREEN_RACE_STDERRS * model.log_likelihood_stderr(render)
        if math.isfinite(value) and value > winner_value:
            winner, winner_value, winner_log_likelihood = k, value, like.log_likelihood
        if progress is not None:
            progress({"stage": "global", "nfev": model.renders, "best_log_likelihood": winner_log_likelihood})
    status["global"] = {"code": int(nlopt.SUCCESS), "message": "screened and raced",
                        "method": ("appearance_screen" if about_mean_cosine
                                   else "similarity_screen" if similarity else "screen"),
                        "photons": photons, "points": int(n_points), "scored": int(np.isfinite(scores).sum()),
                        "raced": len(raced), "eliminated": int(np.sum(np.isfinite(scores[1:]) & ~plausible[1:])),
                        "race_photons": int(race_photons),
                        "race_lower_bound": float(winner_value)}
    return points[winner].copy()


def appearance_screen_size(dim: int) -> tuple[int, int]:
    """(points, raced) of the screen about C-bar (:func:`screen_and_race`) for ``dim`` parameters:
    ``APPEARANCE_SCREEN_POINTS_BASE`` x 2^d and 2^d, at most ``APPEARANCE_SCREEN_MAX_POINTS`` and
    ``APPEARANCE_SCREEN_MAX_RACED`` (32 and 4 for two, 64 and 8 for three)."""
    return (int(min(APPEARANCE_SCREEN_MAX_POINTS, APPEARANCE_SCREEN_POINTS_BASE * 2**dim)),
            int(min(APPEARANCE_SCREEN_MAX_RACED, 2**dim)))


def screened(status: dict) -> bool:
    """Whether the global stage screened and raced the unit box or the similarity coordinates
    (:func:`screen_and_race`): a sharp two-component fit, a lobe with its medium."""
    return status.get("global", {}).get("method") in ("screen", "similarity_screen")


def screened_about_mean_cosine(status: dict) -> bool:
    """Whether the global stage screened and raced about the nested lobe's C-bar
    (:func:`screen_and_race` with ``about_mean_cosine``): a two-component fit that is not sharp."""
    return status.get("global", {}).get("method") == "appearance_screen"


def continue_fit(measurement: Measurement, family: Family, result: FitResult,
                 settings: FitSettings | None = None, progress: Callable[[dict], None] | None = None,
                 polish: bool = True, quiet: bool = True) -> FitResult:
    """Stages 2-4 from a :func:`global_fit` result: local search, polish (``polish``), verification.

    The verification is :func:`verify_quietly`'s, or with ``quiet=False`` its first render alone
    (:func:`quieter_verification` adds the second where it is needed: ``fitting.model_selection``).
    """
    settings = settings or FitSettings()
    model = ForwardModel(measurement, family)
    started = time.perf_counter()
    dim = family.dimension
    status = {k: v for k, v in result.status.items() if k in ("global", "global_error")}
    start = family.to_unit([result.parameters[n] for n in family.names])
    factor = SCREEN_LOCAL_PHOTONS_FACTOR if screened(status) else LOCAL_PHOTONS_FACTOR
    if screened_about_mean_cosine(status):
        # the race's winner stands: a search on the local stage's renders, 4x noisier than the race's,
        # follows their noise off it (module docstring)
        x, code = np.clip(start, 1e-6, 1 - 1e-6), nlopt.SUCCESS
        status["local"] = {"code": int(code), "message": "not run: the race's winner is the local optimum",
                           "photons": int(factor * settings.photons), "searched": False}
    else:
        local = nlopt.opt(nlopt.LN_BOBYQA, dim)
        local.set_maxeval(int(settings.local_evaluations))
        local.set_xtol_rel(settings.xtol_rel)
        local.set_initial_step(np.full(dim, 0.05))
        x, code = _search(model, local, start, factor * settings.photons, settings.seed, "local", status, progress,
                          similarity=family.fit_medium)
        status["local"]["coordinates"] = "similarity" if family.fit_medium else "unit"
    out = _result(family, x, bool(result.success and code > 0), status, result.nfev, 0.0)
    local_optimum = out
    if polish:
        out = _polish(model, out, settings, progress)
    out = (verify_quietly if quiet else _first_verification)(model, out, settings, started=started)
    out = _kept_polish(model, local_optimum, out)
    return replace(out, nfev=result.nfev + model.renders, seconds=result.seconds + out.seconds)


def _kept_polish(model: ForwardModel, before: FitResult, after: FitResult) -> FitResult:
    """The verified polished fit ``after``, or ``before`` (the polish's start) when that scores clearly better.

    ``before`` is verified again with ``after``'s verification photons and seed (common random
    numbers: the two renders' noise is partly shared). It is kept when it scores more than two
    Monte Carlo errors of the difference (the two jackknife errors in quadrature, an upper bound
    under common random numbers) above the polished point: a polish on renders far noisier than
    the data can end worse than it started. ``status["polish"]["kept"]`` says which, with both
    log-likelihoods. Measured on the two-lobe wax_mix sample (truth ``0.9*vmf:25+0.1*hg:-0.3``):
    the response-surface polish of ``hg+iso``, its renders 120x noisier than the data, ended on
    g's bound 0.98 fitted alone (-55,000 in log L at 7.68M photons) and among all families
    (-77,900 at 1.92M), where an earlier local optimum, 0.88 ``hg:0.95`` + 0.12 iso, scores -35,800.
    """
    if "polish" not in after.status:
        return after
    t0 = time.perf_counter()
    photons = int(after.status["verification_photons"])
    seed = int(after.status["verification_seed"])
    rendered = (before.status.get("verification_photons"), before.status.get("verification_seed")) != (photons, seed)
    if rendered:
        before = verify_fit(model, before, photons, seed)
    seconds = after.seconds + time.perf_counter() - t0
    difference = before.log_likelihood - after.log_likelihood
    margin = 2.0 * math.hypot(before.log_likelihood_stderr, after.log_likelihood_stderr)
    kept = not difference > margin
    record = {**after.status["polish"], "kept": kept, "polished_log_likelihood": after.log_likelihood,
              "start_log_likelihood": before.log_likelihood}
    if kept:
        return replace(after, seconds=seconds, status={**after.status, "polish": record})
    record["message"] = (f"{record.get('message', '')}; not kept: its start scores {difference:.0f} higher "
                         f"(more than 2 se of the difference, {margin:.0f})")
    status = {**{k: v for k, v in after.status.items() if k not in VERIFICATION_KEYS},
              **{k: before.status[k] for k in VERIFICATION_KEYS if k in before.status}, "polish": record}
    return replace(before, nfev=after.nfev + int(rendered), seconds=seconds, success=after.success, status=status)


def _search(model: ForwardModel, opt, start, photons: int, seed: int, stage: str, status: dict,
            progress=None, appearance: bool = False, similarity: bool = False):
    """Run NLopt ``opt`` from the unit-box point ``start`` on renders of ``photons`` photons: (unit x, code).

    Every render of the stage has the same seed (common random numbers); the reference weights
    are reset. The best point seen is returned when NLopt's answer is worse or it fails; the stage's
    return code and message go into ``status[stage]``. NLopt searches the unit box, or with
    ``appearance`` the appearance coordinates (``Family.appearance_from_unit``: C-bar in place of the
    forward lobe's coordinate, C-bar in [0, the forward lobe's largest]), where a point with no phase
    function of the family is infeasible; with ``similarity`` (a fitted medium) the medium's sigma_s
    coordinates are those of the reduced scattering coefficient and the effective attenuation
    (``Family.similarity_from_unit``), where a point whose sigma_s or sigma_a would leave its range
    is infeasible (not clipped onto it: clipped, soap_vmf's fit rendered at sigma_s 50 per mm and
    took over 5 minutes; soap_hg's C-bar ended 0.11-0.14 off against 0.02-0.06, session 31).
    """
    family = model.family
    dim = family.dimension
    model.reset_weights()
    best = {"value": math.inf, "unit": None}
    lower, upper = np.zeros(dim), np.ones(dim)
    if appearance:
        upper[0] = family.forward_mean_cosine_range()[1]

    def to_unit(point):
        return family.unit_from_coordinates(point, appearance, similarity)

    def objective(point, grad):
        unit = to_unit(point)
        if not np.all(np.isfinite(unit)):
            return 1e300
        values = family.from_unit(unit)
        if not family.feasible(values):
            return 1e300
        like, _ = model.score(values, photons, seed)
        value = -like.log_likelihood
        if value < best["value"]:
            best["value"], best["unit"] = value, np.array(unit, dtype=float)
        if progress is not None:
            progress({"stage": stage, "nfev": model.renders, "best_log_likelihood": -best["value"]})
        return float(value)

    opt.set_lower_bounds(lower)
    opt.set_upper_bounds(upper)
    opt.set_min_objective(objective)
    start = np.clip(np.asarray(start, dtype=float), 1e-6, 1 - 1e-6)
    first = np.clip(family.coordinates_from_unit(start, appearance, similarity), lower + 1e-6, upper - 1e-6)
    try:
        x = to_unit(opt.optimize(first))
        code = opt.last_optimize_result()
    except (nlopt.RoundoffLimited, RuntimeError) as err:
        x, code = best["unit"] if best["unit"] is not None else start, nlopt.FAILURE
        status[f"{stage}_error"] = str(err)
    status[stage] = {"code": int(code), "message": _NLOPT_MESSAGES.get(code, str(code)), "photons": int(photons)}
    if best["unit"] is not None and (code == nlopt.FAILURE or opt.last_optimum_value() > best["value"]
                                     or not np.all(np.isfinite(x))):
        x = best["unit"]
    if not np.all(np.isfinite(x)):
        x = start
    return np.asarray(x, dtype=float), code


def polish_photons(photons: int, share: float, step: int, cap: int,
                   target_share: float = POLISH_TARGET_SHARE) -> int:
    """The photons that bring a render-noise ``share`` measured at ``photons`` to the polish's target.

    A render's variance falls as 1 / photons, so the share does: ``photons * share /
    target_share`` (``POLISH_TARGET_SHARE`` by default), with ``POLISH_MARGIN`` to spare (a sharp
    lobe's rare bright spikes make the measured share itself noisy), rounded up to a multiple of
    ``step``, at most ``cap``.
    """
    wanted = photons * share * POLISH_MARGIN / target_share
    return int(min(cap, max(photons + step, step * math.ceil(wanted / step))))


def _polish(model: ForwardModel, result: FitResult, settings: FitSettings, progress=None,
            target_share: float = POLISH_TARGET_SHARE) -> FitResult:
    """Stage 3 (module docstring): the local search again with photons enough for the data, or by
    response surfaces after screening (:func:`response_surface_polish`).

    ``target_share``: the render-noise share the polish's photons aim at (and below which none is
    needed), ``POLISH_TARGET_SHARE`` by default; a larger one polishes with fewer photons (the
    scout of a rival, ``fitting.model_selection``). The response surfaces keep their photons."""
    family = model.family
    renders = model.renders
    values = np.array([result.parameters[n] for n in family.names])
    photons = int(result.status.get("local", {}).get("photons") or LOCAL_PHOTONS_FACTOR * settings.photons)
    like, render = model.score(values, photons, settings.seed, weighted=False)
    if model.measurement.kind != "raw":
        return _band_polish(model, result, settings, photons, model.log_likelihood_stderr(render), renders,
                            progress, target_share)
    share = model.render_noise_share(render, like.scale)
    status = dict(result.status, polish_share=share)
    quiet = max(POLISH_NOISE_SHARE, target_share)
    if share <= quiet:
        return replace(result, status=status, nfev=result.nfev + model.renders - renders)
    if screened(result.status):
        x = response_surface_polish(model, family.to_unit(values), photons,
                                    settings.seed + POLISH_SEED_OFFSET, status, progress)
        return _moved(result, family, x, model.renders - renders, result.success, status)
    cap = POLISH_MAX_PHOTONS_FACTOR * settings.photons
    for _ in range(POLISH_PROBES):
        if share <= target_share or photons >= cap:
            break
        photons = polish_photons(photons, share, settings.photons, cap, target_share)
        like, render = model.score(values, photons, settings.seed + POLISH_SEED_OFFSET, weighted=False)
        share = model.render_noise_share(render, like.scale)
    status["polish_share"] = share
    polish = nlopt.opt(nlopt.LN_BOBYQA, family.dimension)
    polish.set_maxeval(min(int(settings.local_evaluations), POLISH_EVALUATIONS_FACTOR * (2 * family.dimension + 1)))
    polish.set_xtol_rel(settings.xtol_rel)
    appearance = family.dimension > 1
    step = np.full(family.dimension, POLISH_APPEARANCE_STEP if appearance else POLISH_STEP)
    if family.fit_medium and appearance:
        step[-2:] = SIMILARITY_STEP
    polish.set_initial_step(step)
    x, code = _search(model, polish, family.to_unit(values), photons, settings.seed + POLISH_SEED_OFFSET, "polish",
                      status, progress, appearance=appearance, similarity=family.fit_medium)
    status["polish"]["method"] = "bobyqa"
    status["polish"]["coordinates"] = ("appearance" if appearance else "unit") + (
        "+similarity" if family.fit_medium else "")
    return _moved(result, family, x, model.renders - renders, bool(result.success and code > 0), status)


def band_polish_photons(photons: int, stderr: float, n_cells: int, step: int, cap: int,
                        target_share: float = POLISH_TARGET_SHARE) -> int | None:
    """The photons of a posterised fit's polish, from the band log-likelihood's Monte Carlo error
    ``stderr`` at ``photons``; None when it is within the target already.

    The target is ``BAND_POLISH_STDERR`` x sqrt(n / 2) for ``n_cells`` valid cells, times
    sqrt(``target_share`` / ``POLISH_TARGET_SHARE``) (a rival's scout polishes at a larger share:
    fewer photons, as for RAW data). The error falls as 1 / sqrt(photons): ``photons`` x
    (stderr / target)^2, at least ``BAND_POLISH_MIN_PHOTONS_FACTOR`` x ``step`` (``step`` is
    ``FitSettings.photons``; the floor, too, scaled by ``POLISH_TARGET_SHARE`` / ``target_share``),
    rounded up to a multiple of ``step``, at least ``photons`` + ``step``, at most ``cap``.
    """
    target = BAND_POLISH_STDERR * math.sqrt(max(n_cells, 1) / 2.0) * math.sqrt(target_share / POLISH_TARGET_SHARE)
    if not stderr > target:
        return None
    floor = BAND_POLISH_MIN_PHOTONS_FACTOR * step * POLISH_TARGET_SHARE / target_share
    wanted = max(photons * (stderr / target) ** 2, floor)
    return int(min(cap, max(photons + step, step * math.ceil(wanted / step))))


def _band_polish(model: ForwardModel, result: FitResult, settings: FitSettings, photons: int, stderr: float,
                 renders: int, progress=None, target_share: float = POLISH_TARGET_SHARE) -> FitResult:
    """Stage 3 for posterised data (module docstring): coordinate-wise parabolas
    (``fitting.parabola_polish``) at :func:`band_polish_photons`, unless the local optimum's render
    (``photons``, band log-likelihood error ``stderr``) is quiet enough already. ``renders``: the
    model's render count before that render."""
    family = model.family
    status = dict(result.status, polish_stderr=float(stderr))
    cap = POLISH_MAX_PHOTONS_FACTOR * settings.photons
    polish = band_polish_photons(photons, stderr, int(model.measurement.valid.sum()), settings.photons, cap,
                                 target_share)
    if polish is None:
        return replace(result, status=status, nfev=result.nfev + model.renders - renders)
    seed = settings.seed + POLISH_SEED_OFFSET
    best = {"value": -math.inf}

    def log_l(unit) -> float:
        values = family.from_unit(unit)
        if not family.feasible(values):
            return -1e300
        value = model.score(values, polish, seed, weighted=False)[0].log_likelihood
        best["value"] = max(best["value"], value)
        if progress is not None:
            progress({"stage": "polish", "nfev": model.renders, "best_log_likelihood": best["value"]})
        return value

    start = np.clip(family.to_unit([result.parameters[n] for n in family.names]), 1e-6, 1 - 1e-6)
    steps = np.minimum(BAND_POLISH_STEP_FACTOR * parabola_steps(family, start), PROFILE_STEP_MAX)
    x = parabola_polish(log_l, start, steps, points=BAND_POLISH_POINTS,
                        feasible=lambda unit: family.feasible(family.from_unit(unit)))
    status["polish"] = {"code": int(nlopt.SUCCESS), "message": "coordinate-wise parabolas", "method": "parabolas",
                        "photons": int(polish)}
    return _moved(result, family, x, model.renders - renders, result.success, status)


def _moved(result: FitResult, family: Family, unit, renders: int, success: bool, status: dict) -> FitResult:
    """``result`` at the unit-box point ``unit`` (still unverified), ``renders`` more renders."""
    values = family.from_unit(unit)
    phase = family.phase(values)
    d = describe(phase)
    return replace(result, parameters={n: float(v) for n, v in zip(family.names, values)},
                   phase=phase.to_spec(), mean_cosine=d.mean_cosine, D_C=d.D_C, C2=d.C2,
                   nfev=result.nfev + renders, success=success, status=status)


def response_surface_polish(model: ForwardModel, start, photons: int, seed: int, status: dict,
                            progress=None) -> np.ndarray:
    """The polish of a screened fit by response surfaces [Box1951]_ (unit box): the end point.

    Rounds (``RESPONSE_SURFACE_ROUNDS`` at least, more while the surface's maximum is on its box's
    wall, ``RESPONSE_SURFACE_MAX_ROUNDS`` at most); each renders the current point and ``8 d + 4``
    points of a Latin hypercube (``scipy.stats.qmc.LatinHypercube``) over
    +-``RESPONSE_SURFACE_HALF_WIDTH`` about it (clipped to the unit box) at ``photons`` photons, on
    one seed per round (``seed`` + round: common random numbers within a round, a fresh realisation
    of the renders' noise in the next), scored with the data's variance as weights; fits a full
    quadratic to the log-likelihoods by least squares and moves to its maximum within the box
    (L-BFGS-B from the centre and the three best points), or to the best rendered point when that
    maximum is no phase function of the family; the last round's maximum is the end point.
    The regression averages the renders' piecewise noise over the box and its cross terms follow a
    ridge across the axes, where a trust-region search with small steps stops on that noise
    (``RESPONSE_SURFACE_ROUNDS``' measurements). ``status["polish"]`` records the method, photons,
    rounds, design size and the last surface's residual standard deviation.

    .. [Box1951] G. E. P. Box and K. B. Wilson, "On the experimental attainment of optimum
       conditions", *J. R. Stat. Soc. B* 13, 1-45 (1951).
    """
    family = model.family
    dim = family.dimension
    n_points = surface_design_points(dim)
    half = RESPONSE_SURFACE_HALF_WIDTH
    centre = np.clip(np.asarray(start, dtype=float), 1e-6, 1 - 1e-6)
    residual_sd, rounds = math.nan, 0
    for round_ in range(RESPONSE_SURFACE_MAX_ROUNDS):
        rounds = round_ + 1
        lo, hi = _box(centre, half)
        design = qmc.LatinHypercube(dim, seed=seed + round_).random(n_points)
        points = np.vstack([centre, lo + (hi - lo) * design])
        scores = np.full(len(points), -math.inf)
        for k, point in enumerate(points):
            values = family.from_unit(point)
            if family.feasible(values):
                like, _ = model.score(values, photons, seed + round_, weighted=False)
                if math.isfinite(like.log_likelihood) and like.log_likelihood > -1e299:
                    scores[k] = like.log_likelihood
            if progress is not None:
                progress({"stage": "polish", "nfev": model.renders, "best_log_likelihood": float(np.max(scores))})
        ok = np.isfinite(scores)
        best = points[int(np.argmax(scores))] if ok.any() else centre
        fit = _surface_maximum(points[ok], scores[ok], centre, half)
        if fit is None:  # too few phase functions in the box for a surface: its best point
            centre = best
            continue
        vertex, on_wall, residual_sd = fit
        feasible = family.feasible(family.from_unit(vertex))
        centre = vertex if feasible else best
        if rounds >= RESPONSE_SURFACE_ROUNDS and not (feasible and on_wall):
            break
    status["polish"] = {"code": int(nlopt.SUCCESS), "message": "response surfaces", "method": "response_surface",
                        "photons": int(photons), "rounds": rounds, "points": n_points + 1,
                        "residual_sd": residual_sd}
    return centre


def surface_design_points(dim: int) -> int:
    """Renders of a Latin-hypercube design for a surface over ``dim`` parameters: ``8 d + 4``, 2.3x
    a full quadratic's coefficients for three (the response-surface polish; the posterior's design is
    ``fitting.posterior.DESIGN_COEFFICIENT_FACTOR`` x the coefficients)."""
    return 8 * dim + 4


def _box(centre, half: float) -> tuple[np.ndarray, np.ndarray]:
    """The response surface's box about ``centre``: +-``half``, within the unit box."""
    return np.clip(centre - half, 1e-6, 1 - 1e-6), np.clip(centre + half, 1e-6, 1 - 1e-6)


def _surface_maximum(points, scores, centre, half: float):
    """A full quadratic through ``scores`` at ``points`` by least squares, maximised in the box about
    ``centre`` (:func:`_box`): (vertex, whether it is on the box's wall (not the unit box's), residual
    standard deviation), or None with fewer points than twice the quadratic's coefficients."""
    dim = len(centre)
    lo, hi = _box(centre, half)
    z = (np.asarray(points, dtype=float) - centre) / half
    features = _quadratic_features(z)
    if len(z) < 2 * features.shape[1]:
        return None
    coef, *_ = np.linalg.lstsq(features, scores, rcond=None)
    residual_sd = float(np.std(scores - features @ coef))

    def minus(zz):
        return -float((_quadratic_features(zz[None, :]) @ coef)[0])

    bounds = list(zip((lo - centre) / half, (hi - centre) / half))
    starts = [np.zeros(dim), *z[np.argsort(-scores)[:3]]]
    top = min((optimize.minimize(minus, z0, method="L-BFGS-B", bounds=bounds) for z0 in starts),
              key=lambda r: r.fun)
    on_wall = bool(np.any(((top.x > RESPONSE_SURFACE_WALL) & (hi < 1 - 1e-6))
                          | ((top.x < -RESPONSE_SURFACE_WALL) & (lo > 1e-6))))
    return np.clip(centre + half * top.x, lo, hi), on_wall, residual_sd


def _quadratic_features(z) -> np.ndarray:
    """Columns 1, z_i, z_i z_j (i <= j) of the rows of ``z``: a full quadratic's design matrix."""
    z = np.atleast_2d(z)
    dim = z.shape[1]
    return np.column_stack([np.ones(len(z)), *z.T, *(z[:, i] * z[:, j] for i in range(dim) for j in range(i, dim))])


def _quadratic_matrix(coef, dim: int) -> np.ndarray:
    """The symmetric Q of ``z^T Q z`` from coefficients on :func:`_quadratic_features`' columns."""
    quad = np.zeros((dim, dim))
    k = dim + 1
    for i in range(dim):
        for j in range(i, dim):
            quad[i, j] = quad[j, i] = coef[k] if i == j else coef[k] / 2.0
            k += 1
    return quad


def verify_fit(model: ForwardModel, result: FitResult, photons: int, seed: int,
               started: float | None = None) -> FitResult:
    """``result`` with its log-likelihood from a fresh render of ``photons`` photons (stage 4).

    The render's seed differs from the search's, its weights are the data's variance alone (the
    same for every family: model selection compares these), and the reported
    ``log_likelihood_stderr`` is its Monte Carlo error. ``status["predicted_shape"]`` is the
    shape class of the render's glow (:meth:`ForwardModel.shape`), so that model selection knows each
    verified fit's class without rendering it again. ``nfev`` counts the render; ``seconds``
    grows by the time spent (or is the time since ``started``).
    """
    t0 = time.perf_counter()
    values = np.array([result.parameters[n] for n in model.family.names])
    renders = model.renders
    like, render = model.score(values, int(photons), int(seed), weighted=False)
    shape = model.shape(render)
    status = dict(result.status, verification_photons=int(photons), verification_seed=int(seed),
                  predicted_shape={"shape_class": shape.shape_class, "confidence": float(shape.confidence),
                                   "back_trough": shape.back_trough})
    if model.entry_sigma_px > MIN_SIGMA_PX and len(like.nuisance) >= 3:
        # the entry point fitted with the phase function (fitting.entry_point), grid pixels
        status["entry_shift"] = [float(v) for v in like.nuisance[-2:]]
    success = bool(result.success and math.isfinite(like.log_likelihood) and like.log_likelihood > -1e299)
    seconds = (time.perf_counter() - started) if started is not None else result.seconds + time.perf_counter() - t0
    return replace(result, log_likelihood=like.log_likelihood,
                   chi2_per_pixel=like.chi2 / max(like.n_pixels, 1), scale=like.scale,
                   nfev=result.nfev + model.renders - renders, success=success, status=status,
                   seconds=seconds, skipped=list(render.skipped),
                   log_likelihood_stderr=model.log_likelihood_stderr(render))


def verify_quietly(model: ForwardModel, result: FitResult, settings: FitSettings,
                   started: float | None = None) -> FitResult:
    """A fit's verification (:func:`verify_fit`, ``VERIFY_PHOTONS_FACTOR`` x the photons, seed
    ``FitSettings.seed`` + ``VERIFY_SEED_OFFSET``), rendered once more with more photons when its
    error is too large.

    The target is ``VERIFY_STDERR_FACTOR`` x sqrt(n / 2) for the measurement's n valid pixels.
    The second render's photons are predicted from the first's error as if it fell as
    1 / sqrt(photons) (it falls faster where the render's noise dominates the residuals), in
    powers of 4 up to ``VERIFY_MAX_PHOTONS_FACTOR`` x ``FitSettings.photons``.
    """
    return quieter_verification(model, _first_verification(model, result, settings, started), settings)


def _first_verification(model: ForwardModel, result: FitResult, settings: FitSettings,
                        started: float | None = None) -> FitResult:
    """:func:`verify_fit` with ``VERIFY_PHOTONS_FACTOR`` x the photons on the verification's seed."""
    return verify_fit(model, result, VERIFY_PHOTONS_FACTOR * settings.photons, settings.seed + VERIFY_SEED_OFFSET,
                      started=started)


def quieter_verification(model: ForwardModel, verified: FitResult, settings: FitSettings) -> FitResult:
    """``verified`` (a :func:`verify_fit` result) rendered once more, on its seed, when its error
    is over :func:`verify_quietly`'s target; as it is otherwise.

    :func:`verify_quietly` is a verification followed by this; ``fitting.model_selection``'s race
    verifies first and asks for this only for the families that could lead.
    """
    photons = int(verified.status["verification_photons"])
    seed = int(verified.status["verification_seed"])
    target = VERIFY_STDERR_FACTOR * math.sqrt(max(int(model.measurement.valid.sum()), 1) / 2.0)
    cap = VERIFY_MAX_PHOTONS_FACTOR * settings.photons
    stderr = verified.log_likelihood_stderr
    if not stderr > target or photons >= cap:
        return verified
    factor = 4 ** math.ceil(math.log((stderr / target) ** 2, 4))
    t0 = time.perf_counter()
    again = verify_fit(model, verified, int(min(cap, factor * photons)), seed)
    return replace(again, nfev=verified.nfev + 1, seconds=verified.seconds + time.perf_counter() - t0)


def refine_verification(measurement: Measurement, family: Family, result: FitResult,
                        factor: int = 4) -> FitResult:
    """Verify ``result`` again with ``factor`` x its verification photons and a new seed.

    Shrinks the Monte Carlo error of its log-likelihood by about ``sqrt(factor)``
    (``fitting.model_selection`` calls it for families too close to call).
    """
    photons = int(result.status.get("verification_photons", VERIFY_PHOTONS_FACTOR * FitSettings.photons))
    seed = int(result.status.get("verification_seed", VERIFY_SEED_OFFSET)) + 1
    return verify_fit(ForwardModel(measurement, family), result, factor * photons, seed)


def polish_fit(measurement: Measurement, family: Family, result: FitResult,
               settings: FitSettings | None = None, progress: Callable[[dict], None] | None = None,
               target_share: float = POLISH_TARGET_SHARE, model: ForwardModel | None = None) -> FitResult:
    """Stage 3 and a new verification for a fit made with ``polish=False`` (module docstring).

    ``result`` is returned as it is when its renders were quiet enough already (below
    ``target_share``: :func:`_polish`). ``model``: a :class:`ForwardModel` of ``measurement`` and
    ``family`` to render with (its last render is not traced again: a scout's probe, for the full
    polish after it, ``fitting.model_selection``); a new one by default.
    """
    settings = settings or FitSettings()
    model = model or ForwardModel(measurement, family)
    t0 = time.perf_counter()
    polished = _polish(model, result, settings, progress, target_share)
    if "polish" in polished.status:
        polished = verify_quietly(model, polished, settings)
        polished = _kept_polish(model, result, polished)
    return replace(polished, seconds=result.seconds + time.perf_counter() - t0)
