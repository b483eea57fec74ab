"""Degenerate families show as wide posteriors, not as false precision (issue 5, Fig. 1a)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import fitting.optimise as optimise
from acquisition.load import load_measurement
from fitting.likelihood import LikelihoodResult
from fitting.optimise import FitSettings, _result
from fitting.posterior import sample_posterior
from renderer.phase.families import family

SAMPLES = Path(__file__).resolve().parents[1] / "samples"


@pytest.mark.xfail(strict=True, reason="known gap (issue 5): the design box is axis-aligned and grows only where the "
                   "chain presses on its wall; on a curved ridge across the axes the surrogate falls off past the "
                   "design points and the chain stays there (measured: g's 95 % interval [0.69, 0.75] of the ridge's "
                   "0.5-0.98). Pushing the chain's farthest samples out (1.5x, 2x) did not follow the curved ridge.")
def test_a_ridge_of_equal_appearance_gives_a_wide_posterior_along_it(monkeypatch):
    # Fig. 1a: different phase functions, one appearance. A stand-in for the renders whose
    # likelihood depends on hg+iso's (g, w) only through C-bar = w g (a perfect ridge, 0.002
    # wide in C-bar; each render seed shifts it by up to 1e-4, as render noise would). The
    # posterior must follow the ridge across the box (g from 0.5 at w = 1 to the bound 0.98 at
    # w = 0.51): g's 95 % interval spans most of that, while C-bar stays pinned to the ridge.
    # The design box starts around the optimum and grows where the chain presses on its wall
    # (fitting.posterior, step 2); a posterior held to that first box would be false precision.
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
    assert any("enlarged" in note for note in post.notes)


def test_a_parameter_the_glow_does_not_constrain_has_a_posterior_as_wide_as_its_prior(monkeypatch):
    # the degeneracy along an axis: hg+hg's backward g_b, with a backward weight too small to show,
    # leaves the stand-in likelihood flat (it depends on g and w only). Its axis curvature is
    # zero, so the design box spans g_b's range about the optimum (fitting.posterior, step 1),
    # and the 95 % interval is wide: measured [-0.60, 0.00] of [-0.95, 0] (a uniform prior's
    # central 95 % would be 0.90 wide; step 4's centring on the realisations' mean optimum, which
    # is arbitrary along a flat axis, moved the chain by +0.33 towards the bound 0, where the
    # clipped samples pile up: a distortion, not false precision), while g stays at its width
    # (2 x 1.96 x 0.003 = 0.012, with the forward-model error)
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
    assert hi - lo > 0.5 * 0.95, (post.interval95, post.notes)
    assert post.interval95["g"][1] - post.interval95["g"][0] < 0.03
