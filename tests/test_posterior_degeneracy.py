"""Degenerate families show as wide posteriors, not as false precision (issue 5, Fig. 1a)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import fitting.optimise as optimise
from acquisition.load import load_measurement
from fitting.likelihood import LikelihoodResult
from fitting.optimise import FitSettings, _result
from fitting.posterior import sample_posterior
from renderer.phase.families import family
from tests.analytic_renders import patch_every_forward_model

SAMPLES = Path(__file__).resolve().parents[1] / "samples"


def test_a_ridge_of_equal_appearance_gives_a_wide_posterior_along_it(monkeypatch):
    # Fig. 1a: different phase functions, one appearance. A stand-in for the renders whose
    # likelihood depends on hg+iso's (g, w) only through C-bar = w g (a perfect ridge, 0.002
    # wide in C-bar; each render seed shifts it by up to 1e-4, as render noise would). The
    # posterior must follow the ridge across the box (g from 0.5 at w = 1 to the bound 0.98 at
    # w = 0.51): g's 95 % interval spans most of that, while C-bar stays pinned to the ridge.
    # In the unit box the ridge is a curve across the axes, and the axis-aligned design box (which
    # grows only where the chain presses on its wall) held g to [0.69, 0.75]: false precision. The
    # local curvature is axis-aligned in the appearance coordinates (C-bar, w), so the posterior
    # samples there (fitting.posterior, step 1), where the ridge is the w axis: measured g
    # [0.51, 0.96], w [0.52, 0.98], C-bar [0.496, 0.504].
    fam = family("hg+iso")

    def score(self, values, photons, seed, weighted=True):
        g, w = values
        ridge = 0.5 + 1e-4 * (seed % 7) / 7
        log_l = -0.5 * ((w * g - ridge) / 0.002) ** 2
        self.renders += 1
        return LikelihoodResult(log_likelihood=float(log_l), scale=1.0, chi2=float(-2 * log_l), n_pixels=1000,
                                nuisance=(0.0,)), None

    monkeypatch.setattr(optimise.ForwardModel, "score", score)
    measurement = load_measurement(SAMPLES / "soap_hg.png")
    assert measurement.kind != "raw"  # no residual correlation to measure from a render
    fit = _result(fam, fam.to_unit([0.7, 0.5 / 0.7]), True, {}, 0, 0.0)
    post = sample_posterior(measurement, fam, fit, FitSettings(photons=1_000), max_steps=4_000)
    g_lo, g_hi = post.interval95["g"]
    c_lo, c_hi = post.interval95["mean_cosine"]
    assert g_hi - g_lo > 0.25
    assert post.interval95["w"][1] - post.interval95["w"][0] > 0.2
    assert c_hi - c_lo < 0.01 and c_lo < 0.5 < c_hi
    samples = np.array([post.samples["g"], post.samples["w"]])
    assert np.all(np.abs(samples[0] * samples[1] - 0.5) < 0.01)  # on the ridge
    assert any("appearance coordinates" in note for note in post.notes)


def test_a_parameter_the_glow_does_not_constrain_has_a_posterior_as_wide_as_its_prior(monkeypatch):
    # the degeneracy along an axis: hg+hg's backward g_b, with a backward weight too small to show,
    # leaves the stand-in likelihood flat (it depends on g and w only). The curvature is axis-
    # aligned in the unit box (in the appearance coordinates the flat line would cross C-bar), so
    # the posterior samples there (fitting.posterior, step 1); g_b's axis curvature is zero, the
    # design box spans its range, and the 95 % interval is as wide as the prior's: measured
    # [-0.93, -0.02] of [-0.95, 0] (a uniform prior's central 95 %: [-0.93, -0.02]); g stays at its
    # width (2 x 1.96 x 0.003 = 0.012)
    fam = family("hg+hg")

    def score(self, values, photons, seed, weighted=True):
        g, g_b, w = values
        log_l = -0.5 * ((g - 0.5) / 0.003) ** 2 - 0.5 * ((w - 0.97) / 0.01) ** 2
        self.renders += 1
        return LikelihoodResult(log_likelihood=float(log_l), scale=1.0, chi2=float(-2 * log_l), n_pixels=1000,
                                nuisance=(0.0,)), None

    monkeypatch.setattr(optimise.ForwardModel, "score", score)
    measurement = load_measurement(SAMPLES / "soap_hg.png")
    fit = _result(fam, fam.to_unit([0.5, -0.4, 0.97]), True, {}, 0, 0.0)
    post = sample_posterior(measurement, fam, fit, FitSettings(photons=1_000), max_steps=4_000)
    lo, hi = post.interval95["g_b"]
    assert hi - lo > 0.8 * 0.95, (post.interval95, post.notes)
    assert post.interval95["g"][1] - post.interval95["g"][0] < 0.03
    assert not any("appearance coordinates" in note for note in post.notes)


def test_misalignment_is_zero_for_an_axis_aligned_curvature_and_grows_with_correlation():
    from fitting.posterior import _misalignment

    assert _misalignment(np.diag([4e4, 0.0, 9e2])) == pytest.approx(0.0, abs=1e-12)
    ridge = 1e5 * np.outer([0.7, 0.5], [0.7, 0.5])  # rank 1: curvature across a ridge only
    # the marginal of each axis is wider than its conditional by the whole ridge (the prior's
    # precision, 12 per unit range, bounds it): log(H_ii (H^-1)_ii) ~ log(1e5 n_i^2 n_j^2 / 12) each
    assert _misalignment(ridge) > 2 * 5.0
    assert _misalignment(np.array([[1e4, 3e3], [3e3, 1e4]])) > _misalignment(np.array([[1e4, 1e3], [1e3, 1e4]]))


def test_a_one_parameter_family_is_sampled_in_its_own_coordinate_whatever_the_rounding():
    # one axis is aligned in either coordinate system, and log(h * (1/h)) is 0 only up to the last
    # bit: the choice once followed that bit (CI drew the appearance coordinate for soap_hg while
    # the same test on another machine drew g)
    from fitting.posterior import _misalignment, _sampling_coordinates

    hg = family("hg")
    curvatures = np.geomspace(1.0, 1e6, 200)
    rounded_below = [h for h in curvatures if _misalignment(np.array([[h / 0.98**2]])) < 0.0]
    assert rounded_below, "no curvature in the sweep rounds below zero: the test would not test the tie"
    for h in curvatures:
        coords, _ = _sampling_coordinates(hg, np.array([0.5]), np.array([[h]]))
        assert coords.names == hg.names


def test_a_lobe_with_its_medium_is_sampled_along_the_similarity_relation(monkeypatch):
    # A stand-in for the renders of hg with its medium whose likelihood is a product of Gaussians in
    # g, log sigma_s' (= sigma_s (1 - g)) and log sigma_tr (= sqrt(3 sigma_a (sigma_a + sigma_s'))):
    # the similarity relation's ridges, which in the unit box (g, sigma_s, sigma_a) curve across the
    # axes. The curvature is axis-aligned in the similarity coordinates, so the posterior samples
    # there, and its marginals are the stand-in's: g 0.5 +- 0.05 (95 %: 0.5 +- 0.098), and sigma_s =
    # sigma_s' / (1 - g) inherits g's spread (log sd 0.05 / 0.5 = 0.1: 95 % 0.99 x exp(+-0.196)).
    fam = family("hg", fit_medium=True)
    reduced0, tr0 = 0.99 * 0.5, math.sqrt(3 * 0.01 * (0.01 + 0.99 * 0.5))

    def score(self, values, photons, seed, weighted=True):
        g, sigma_s, sigma_a = values
        reduced = sigma_s * (1 - g)
        tr = math.sqrt(3 * sigma_a * (sigma_a + reduced))
        log_l = (-0.5 * ((g - 0.5) / 0.05) ** 2 - 0.5 * (math.log(reduced / reduced0) / 0.002) ** 2
                 - 0.5 * (math.log(tr / tr0) / 0.002) ** 2)
        self.renders += 1
        return LikelihoodResult(log_likelihood=float(log_l), scale=1.0, chi2=float(-2 * log_l), n_pixels=1000,
                                nuisance=(0.0,)), None

    monkeypatch.setattr(optimise.ForwardModel, "score", score)
    measurement = load_measurement(SAMPLES / "soap_hg.png")
    fit = _result(fam, fam.to_unit([0.5, 0.99, 0.01]), True, {}, 0, 0.0)
    post = sample_posterior(measurement, fam, fit, FitSettings(photons=1_000), max_steps=6_000)
    assert any(note.startswith("sampled in the similarity coordinates") for note in post.notes), post.notes
    lo, hi = post.interval95["g"]
    assert lo == pytest.approx(0.402, abs=0.03) and hi == pytest.approx(0.598, abs=0.03), post.interval95
    lo, hi = post.interval95["sigma_s_per_mm"]
    assert lo == pytest.approx(0.99 * math.exp(-0.196), rel=0.04) and hi == pytest.approx(0.99 * math.exp(0.196), rel=0.04)
    reduced = np.array(post.samples["sigma_s_per_mm"]) * (1 - np.array(post.samples["g"]))
    assert np.std(np.log(reduced / reduced0)) < 0.004  # the ridge is followed, not crossed


def test_a_posterior_is_the_same_whatever_numpys_global_random_state(monkeypatch):
    # emcee draws its moves from a copy of numpy's global random state unless it is given one, and
    # that state is seeded from the OS at import: the sampler is seeded from sample_posterior's seed
    fam = family("hg")
    patch_every_forward_model(monkeypatch, lambda values, seed: -0.5 * ((values[0] - 0.5) / 0.01) ** 2)
    measurement = load_measurement(SAMPLES / "soap_hg.png")
    fit = _result(fam, fam.to_unit([0.5]), True, {}, 0, 0.0)
    posteriors = []
    for global_seed in (1, 2):
        np.random.seed(global_seed)
        posteriors.append(sample_posterior(measurement, fam, fit, FitSettings(photons=1_000), max_steps=2_000))
    assert posteriors[0].interval95 == posteriors[1].interval95
    assert posteriors[0].samples == posteriors[1].samples
    other = sample_posterior(measurement, fam, fit, FitSettings(photons=1_000), max_steps=2_000, seed=7)
    assert other.samples != posteriors[0].samples  # and the seed is the posterior's own
