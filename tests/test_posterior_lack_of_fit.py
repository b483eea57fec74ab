"""The posterior's lack-of-fit test (``fitting.posterior``, step 3: ``_Surface.misfits``): a quadratic surface
over a box where the log-likelihood is skewed puts its peak off the true one, and the box must be halved."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.stats import qmc

import fitting.optimise as optimise
from acquisition.load import load_measurement
from fitting.likelihood import LikelihoodResult
from fitting.optimise import FitSettings, _result
from fitting.posterior import DESIGN_MIN_RENDERS, NOISE_RENDERS, _fit_surface, sample_posterior
from renderer.phase.families import family
from tests.slow_size import FULL

SAMPLES = Path(__file__).resolve().parents[1] / "samples"

#: A stand-in for the posterised soap sample's band log-likelihood in g (``hg:0.5``): a linex, quadratic at
#: its peak (curvature 46,000: an sd of 0.0033 in g) and skewed, steeper above the peak; the sd of a
#: render's noise grows off the peak, 80 at it (the sample's, at 480k photons: 83 at the fit; ~200 0.1 off).
PEAK, CURVATURE, SKEW = 0.5, 46_000.0, 19.0


def _linex(g) -> np.ndarray:
    u = np.asarray(g, dtype=float) - PEAK
    return -2.0 * CURVATURE * (np.expm1(SKEW * u) - SKEW * u) / SKEW**2


def _noise_sd(g) -> np.ndarray:
    return 80.0 * (1.0 + np.abs(np.asarray(g, dtype=float) - PEAK) / 0.05)


def _design(rng, lo, hi) -> np.ndarray:
    """The posterior's first round: ``NOISE_RENDERS`` renders at the box's centre, ``DESIGN_MIN_RENDERS`` in a
    Latin hypercube."""
    centre = np.full((NOISE_RENDERS, len(lo)), 0.5)
    return lo + (hi - lo) * np.vstack([centre, qmc.LatinHypercube(d=len(lo), seed=rng).random(DESIGN_MIN_RENDERS)])


@pytest.mark.parametrize("dim,measured", [(1, 0.065), (2, 0.055)])
def test_the_cubic_test_fires_at_about_its_level_on_a_quadratic_with_noise_that_grows_off_the_peak(dim, measured):
    # a quadratic truth whose noise grows 3x from the box's centre to its corners (as the renders' does): the
    # HC3 Wald test at LACK_OF_FIT_P = 0.1 must not halve a box that fits. 400 realisations: the rate is known
    # to +-0.015; measured 0.065 (1-D) and 0.055 (2-D) here, 0.11 and 0.08 on other seeds; HC2 at 0.05 gave
    # 0.06-0.14 at 4 renders a coefficient
    rng = np.random.default_rng(21 + dim)
    lo, hi = np.zeros(dim), np.ones(dim)
    fired = []
    for _ in range(400):
        points = _design(rng, lo, hi)
        s = 2.0 * points - 1.0
        truth = -400.0 * np.sum(s**2, axis=1) + 20.0 * s[:, 0]
        sd = 50.0 + 100.0 * np.linalg.norm(s, axis=1)
        fired.append(_fit_surface(points, truth + sd * rng.normal(size=len(sd)), lo, hi).misfits(50.0, 1.0))
    assert np.mean(fired) <= 0.16, (np.mean(fired), measured)


def test_the_cubic_test_sees_a_skewed_log_likelihood_through_the_renders_noise():
    # the posterised sample's first box, +-0.16 in g about the fit at 0.4728: the quadratic's peak is ~0.046
    # below the linex's (the premise: a posterior 0.011 wide in g would miss), while the residual sd stays
    # within LACK_OF_FIT_RATIO x the noise; the cubic test fires for 90.5 % of 400 realisations (measured)
    rng = np.random.default_rng(3)
    lo, hi = np.array([0.4728 - 0.16]), np.array([0.4728 + 0.16])
    fired, peaks = [], []
    for _ in range(400):
        g = _design(rng, lo, hi)
        surface = _fit_surface(g, _linex(g[:, 0]) + _noise_sd(g[:, 0]) * rng.normal(size=len(g)), lo, hi)
        fired.append(surface.misfits(80.0, 1.0))
        peaks.append(surface.mid[0] - surface.half[0] * surface.coef[1] / (2.0 * surface.quadratic()[0, 0]))
    assert np.median(peaks) - PEAK < -0.03
    assert np.mean(fired) >= 0.75, np.mean(fired)


def test_a_noise_free_skew_misfits_and_a_noise_free_quadratic_does_not():
    # without noise a cubic's test is decided by its size: the linex's moves the peak by many sd, a quadratic's
    # rounding by nothing (a noise-free stand-in must not have its box halved to nothing)
    lo, hi = np.array([0.3]), np.array([0.6])
    g = np.linspace(0.3, 0.6, 38)[:, None]
    assert _fit_surface(g, _linex(g[:, 0]), lo, hi).misfits(0.0, 1.0)
    quadratic = _fit_surface(g, -CURVATURE * (g[:, 0] - PEAK) ** 2, lo, hi)
    assert not quadratic.misfits(0.0, 1.0)
    assert quadratic.cubic_shift(1.0) < 1e-6


@pytest.mark.slow
def test_the_posterior_of_a_skewed_noisy_log_likelihood_covers_its_peak(monkeypatch):
    # the whole posterior on the linex stand-in from the fit at 0.4728, on independent seeds: its 95 %
    # interval must cover the peak. Measured, full size: 18 of 20 seeds (81-141 renders); with 12 renders a
    # round (before DESIGN_MIN_RENDERS), 4 of 8, and without the cubic test 1 of 8. Reduced: seeds 0-3, all
    # covered (the stand-in is deterministic for a seed)
    def score(self, values, photons, seed, weighted=True):
        g = values[0]
        noise = np.random.default_rng([seed, int(1e6 * g) % 2**31]).normal()
        log_l = float(-5250.0 + _linex(g) + _noise_sd(g) * noise)
        self.renders += 1
        return LikelihoodResult(log_likelihood=log_l, scale=1.0, chi2=-2.0 * log_l, n_pixels=1000,
                                nuisance=(0.0,)), None

    monkeypatch.setattr(optimise.ForwardModel, "score", score)
    measurement = load_measurement(SAMPLES / "soap_hg.png")
    fam = family("hg")
    fit = _result(fam, fam.to_unit([0.4728]), True, {}, 0, 0.0)
    seeds = range(20) if FULL else range(4)
    covered = []
    for s in seeds:
        post = sample_posterior(measurement, fam, fit, FitSettings(seed=1 + s), seed=s)
        lo, hi = post.interval95["g"]
        covered.append(lo <= PEAK <= hi)
    assert sum(covered) >= (17 if FULL else 4), covered
