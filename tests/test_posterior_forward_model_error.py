"""The posterior's forward-model error (``fitting.posterior`` steps 2-3): its pieces, and the real scatter."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from acquisition.load import load_measurement
from fitting.optimise import FitSettings, ForwardModel, fit_family
from fitting.posterior import Posterior, _student_t_draws, sample_posterior
from renderer.phase.families import family
from tests.chi2 import chi2_pvalue

SAMPLES = Path(__file__).resolve().parents[1] / "samples"


def test_student_t_draws_follow_scipys_t_in_one_dimension():
    rng = np.random.default_rng(5)
    draws = _student_t_draws(rng, np.array([[4.0]]), 5, 40_000)[:, 0]
    edges = stats.t.ppf(np.linspace(0, 1, 21), df=5, scale=2.0)
    counts = np.histogram(draws, bins=edges)[0]
    assert chi2_pvalue(counts, np.full(20, 1 / 20)) > 1e-3


def test_student_t_draws_have_the_scale_matrix_times_dof_over_dof_minus_two():
    rng = np.random.default_rng(6)
    cov = np.array([[1.0, 0.6], [0.6, 2.0]])
    draws = _student_t_draws(rng, cov, 8, 200_000)
    # a multivariate t's covariance is the scale matrix x dof / (dof - 2); 200k draws: ~1 % error
    np.testing.assert_allclose(np.cov(draws, rowvar=False), cov * 8 / 6, rtol=0.05, atol=0.02)


@pytest.mark.slow
def test_posterior_forward_model_error_matches_the_scatter_of_independent_posteriors():
    # the posterior's centre moves with its design's render noise; its estimate of that error (the
    # scatter of the posterior means of the surface's draws, step 3) is checked against a second
    # estimator: the scatter of the medians of 5 posteriors of one fit whose designs have other seeds.
    # Two standard deviations, one from 5 medians: their ratio is within [1/3, 3] ~99 % of the time
    # (chi-square with 4 degrees of freedom)
    measurement = load_measurement(SAMPLES / "soap_hg.dng")
    settings = FitSettings(photons=8_000, global_evaluations=6, local_evaluations=6)
    fit = fit_family(measurement, family("hg"), settings)
    posts = [sample_posterior(measurement, family("hg"), fit, replace(settings, seed=settings.seed + 10 * k),
                              max_steps=2_000, seed=k) for k in range(5)]
    assert Posterior.from_json(posts[0].to_json()) == posts[0]  # the result type's JSON round trip
    empirical = float(np.std([p.median["g"] for p in posts], ddof=1))
    estimated = float(np.median([p.forward_model_sigma["g"] for p in posts])) * 0.98  # unit box -> g
    assert 1 / 3 < estimated / empirical < 3.0, (estimated, empirical)


def test_profile_polish_finds_the_maximum_of_a_skewed_stepped_function():
    from fitting.parabola_polish import parabola_polish

    # a skewed peak at 0.4 (cubic term) with steps of a few per cent of the drop across the
    # stencil on top (one render realisation's log-likelihood: a smooth trend plus flips)
    def log_l(x):
        t = x[0] - 0.4
        return -4e5 * t * t - 6e6 * t**3 + 40.0 * np.floor(x[0] * 400.0) % 3 - 2e4 * (x[1] - 0.7) ** 2

    found = parabola_polish(log_l, np.array([0.43, 0.66]), np.full(2, 0.025), 3, 5)  # starts 1-2 steps off
    # the maximum stays at 0.4 (the cubic skews its sides); steps of 40 against a curvature of
    # 8e5 leave the vertex within ~0.003
    assert abs(found[0] - 0.4) < 0.004 and abs(found[1] - 0.7) < 0.01, found


@pytest.mark.parametrize("name,values", [("vmf", [2.0]), ("vmf", [10.0]), ("hg", [0.5]), ("vmf+hg", [25.0, -0.3, 0.9])])
def test_profile_stencils_span_at_most_the_profile_step_in_mean_cosine(name, values):
    # the unit box is log-uniform in kappa: 0.025 there spans kappa 1.64-2.44 about 2 (C-bar +-0.07),
    # which biased the vMF posteriors; the stencil is narrowed to PROFILE_STEP in C-bar
    from fitting.parabola_polish import PROFILE_STEP, parabola_steps
    from renderer.phase.families import family

    fam = family(name)
    unit = fam.to_unit(values)
    steps = parabola_steps(fam, unit)
    assert np.all(steps <= PROFILE_STEP)
    for i, step in enumerate(steps):
        lo, hi = unit.copy(), unit.copy()
        lo[i] -= step
        hi[i] += step
        span = abs(fam.phase(fam.from_unit(hi)).mean_cosine - fam.phase(fam.from_unit(lo)).mean_cosine) / 2
        assert span <= 1.05 * PROFILE_STEP  # 5 %: C-bar is curved across the stencil
    if name == "vmf" and values == [2.0]:
        assert steps[0] < 0.5 * PROFILE_STEP


def test_the_posterior_divides_the_log_likelihood_by_a_measured_residual_correlation():
    # step 1's check on the soap_hg sample at its truth: the sensor's noise is independent, so no
    # inflation beyond the estimate's noise; the same data with an added noise that is a 2x2 moving sum (correlated, but with
    # the per-pixel variance the noise model states) inflates by more than 1.5 (expected: block
    # sums 13/8 and 65/32 of the stated variance at 2x2 and 4x4; measured 1.79 and 2.14). The render
    # must not be much noisier than the data: at 60k photons its block variance, subtracted,
    # swamped the estimate (clean ratios 0.38 +- 0.41 and 0.16 +- 0.84)
    from scipy import ndimage

    from fitting.posterior import _optimum_and_correlation

    m = load_measurement(SAMPLES / "soap_hg.dng")
    values = np.array([0.5])
    _, clean = _optimum_and_correlation(ForwardModel(m, family("hg")), values, 240_000, 1)
    assert clean.inflation < 1.0 + 3 * max(clean.stderrs.values())
    rng = np.random.default_rng(3)
    extra = ndimage.uniform_filter(rng.normal(size=m.signal.shape), 2) * 2.0 * np.sqrt(m.variance)
    noisy = replace(m, signal=m.signal + extra, variance=2.0 * m.variance)
    log_l, correlation = _optimum_and_correlation(ForwardModel(noisy, family("hg")), values, 240_000, 1)
    assert correlation.inflation > 1.5 and correlation.ratios[4] > 1.5
    assert np.isfinite(log_l)


def test_profile_polish_climbs_to_a_maximum_far_from_its_start():
    from fitting.parabola_polish import parabola_polish

    # a gentle slope along axis 1 (a degenerate family's ridge climbs slowly) to a maximum 0.16 away:
    # at a fixed +-0.025 the three passes would end 0.075 along; the widening stencil (+-0.025,
    # 0.05, 0.1) reaches 0.175
    def log_l(x):
        return -4e5 * (x[0] - 0.4) ** 2 - 2e3 * (x[1] - 0.86) ** 2

    found = parabola_polish(log_l, np.array([0.4, 0.7]), np.full(2, 0.025), 3, 5)
    assert abs(found[1] - 0.86) < 0.01 and abs(found[0] - 0.4) < 0.002, found


def test_the_intervals_cover_the_noise_free_optimum_when_each_render_moves_it(monkeypatch):
    # a stand-in for the renders: each seed's log-likelihood is the data's (sd 0.003 in g) about an
    # optimum moved by that render's noise (sd 0.02, 7x the data's width; soap_mix's forward-model
    # error is 4-10x its chain's width), so one render's surface is off by far more than the data's
    # precision. The design's renders have independent seeds, and the posterior is averaged over the
    # surface's error (steps 2-3). Over 10 posteriors the 95 % interval must cover the noise-free
    # optimum in at least 8 (binomial: P(<= 7 | 0.95) = 1.2 %), and the reported scatter of the
    # posterior's centre over the surface's draws must be that of the 10 posteriors' medians (their
    # only error here: the data's part is the same in each): within a factor of 2 (10 medians: their
    # sd is known to ~25 %)
    import fitting.optimise as optimise
    from fitting.likelihood import LikelihoodResult
    from fitting.optimise import _result

    fam = family("hg")

    def score(self, values, photons, seed, weighted=True):
        moved = 0.5 + 0.02 * np.random.default_rng(seed).normal()
        log_l = -0.5 * ((values[0] - moved) / 0.003) ** 2
        self.renders += 1
        return LikelihoodResult(log_likelihood=float(log_l), scale=1.0, chi2=float(-2 * log_l), n_pixels=1000,
                                nuisance=(0.0,)), None

    monkeypatch.setattr(optimise.ForwardModel, "score", score)
    measurement = load_measurement(SAMPLES / "soap_hg.png")
    covered, sigmas, medians = 0, [], []
    for trial in range(10):
        fit = _result(fam, fam.to_unit([0.5]), True, {}, 0, 0.0)
        post = sample_posterior(measurement, fam, fit, FitSettings(photons=1_000, seed=100 + trial), max_steps=4_000,
                                seed=trial)
        lo, hi = post.interval95["g"]
        covered += lo <= 0.5 <= hi
        sigmas.append(post.forward_model_sigma["g"] * 0.98)  # unit box -> g
        medians.append(post.median["g"])
    assert covered >= 8, (covered, sigmas, medians)
    assert 0.5 < np.median(sigmas) / np.std(medians, ddof=1) < 2.0, (sigmas, medians)


def test_the_surfaces_coefficient_covariance_matches_their_scatter_over_noise_realisations():
    # step 2's regression: a full quadratic in two coordinates through 24 Latin-hypercube points whose
    # noise grows away from the peak (as the renders' does: soap_mix 40-50 in log L at the truth,
    # 120-200 off it). The sandwich (HC2) covariance, averaged over 400 realisations of the noise, must
    # match the coefficients' scatter over them: within 25 % on the diagonal (400 draws: the scatter's
    # variance is itself known to ~7 %). Measured 0.85-1.08; HC3 gave 1.39-1.90 (too wide intervals)
    from scipy.stats import qmc

    from fitting.posterior import _fit_surface

    rng = np.random.default_rng(11)
    lo, hi = np.array([0.2, 0.4]), np.array([0.6, 0.6])
    points = lo + (hi - lo) * qmc.LatinHypercube(d=2, seed=3).random(24)
    s = (points - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
    truth = 100.0 - 300.0 * s[:, 0] ** 2 - 80.0 * s[:, 1] ** 2 + 60.0 * s[:, 0] * s[:, 1] + 20.0 * s[:, 0]
    sd = 40.0 + 120.0 * np.hypot(*s.T)
    coefs, covs = [], []
    for _ in range(400):
        surface = _fit_surface(points, truth + sd * rng.normal(size=len(sd)), lo, hi)
        coefs.append(surface.coef)
        covs.append(surface.coef_cov)
    empirical = np.var(coefs, axis=0, ddof=1)
    estimated = np.diag(np.mean(covs, axis=0))
    np.testing.assert_allclose(np.mean(coefs, axis=0), [100.0, 20.0, 0.0, -300.0, 60.0, -80.0],
                               atol=4 * np.sqrt(empirical.max() / 400))
    assert np.all((estimated / empirical > 0.8) & (estimated / empirical < 1.25)), estimated / empirical


def test_the_quadratic_matrix_reads_the_quadratic_features_coefficients():
    # one layout in one place: z^T Q z from fitting.optimise._quadratic_matrix must be the quadratic part of
    # the design matrix's columns (the posterior's exact draws and its box rule use Q)
    from fitting.optimise import _quadratic_features, _quadratic_matrix

    rng = np.random.default_rng(0)
    z, coef = rng.normal(size=(7, 3)), rng.normal(size=10)
    quad = _quadratic_matrix(coef, 3)
    np.testing.assert_allclose(_quadratic_features(z) @ coef,
                               coef[0] + z @ coef[1:4] + np.einsum("ni,ij,nj->n", z, quad, z), rtol=1e-12)
    np.testing.assert_allclose(quad, quad.T)
