"""The global stage's screening and racing: on renders far noisier than the data, a broad sample
and a re-scoring on a fresh seed in place of CRS2's maximum over lucky renders."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from acquisition.load import load_measurement
from fitting import optimise
from fitting.optimise import FitSettings, ForwardModel, global_fit, screen_and_race
from renderer.phase.families import family
from tests.analytic_renders import AnalyticRenders, MeanCosineRidge

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
BASIN = np.array([0.3, 0.7, 0.6])  # unit box of vmf+hg: where the stand-in likelihood peaks
SPIKE_SHARE, SPIKE = 0.05, 15_000.0  # the search seed's lucky renders: how many, how bright


class StandIn(AnalyticRenders):
    """A stand-in for a family's renders: an analytic log-likelihood, peaked at ``BASIN``, plus
    bright-spike artefacts of one seed's random numbers (a sharp lobe's rare bright paths): on that
    seed a ``SPIKE_SHARE`` of the points, drawn by a hash of the point, score ``SPIKE`` higher;
    with a jackknife error of 50 per render, and on a spiked render the spike's own size too: the
    jackknife over batches of a render whose one batch holds the spike is the spike's effect
    (leave-one-out values S B / (B - 1) above, B - 1 times, and the one without it: error |S|)."""

    def __init__(self, model: ForwardModel, spike_seed: int):
        super().__init__(model)
        self.spike_seed = spike_seed

    def value(self, unit, seed):
        return -20_000.0 * float(np.sum((unit - BASIN) ** 2)) + SPIKE * self.spiked(unit, seed)

    def spiked(self, unit, seed) -> bool:
        draw = np.random.default_rng([abs(hash(tuple(np.round(unit, 9)))), seed]).random()
        return bool(seed == self.spike_seed and draw < SPIKE_SHARE)

    def install(self, monkeypatch):
        super().install(monkeypatch)
        monkeypatch.setattr(self.model, "log_likelihood_stderr",
                            lambda render: math.hypot(50.0, SPIKE * self.spiked(render.unit, render.seed)))


def _model(monkeypatch, settings):
    model = ForwardModel(load_measurement(SAMPLES / "wax_mix.dng"), family("vmf+hg"))
    stand_in = StandIn(model, settings.seed)
    stand_in.install(monkeypatch)
    return model, stand_in


def test_the_race_on_a_fresh_seed_drops_the_lucky_render_and_keeps_the_basin(monkeypatch):
    # the best score on the search's seed is a spike's (the maximum over renders this noisy is
    # the luckiest one); on the race's seed the spikes are gone, so the raced point nearest the
    # basin wins: a Sobol sample of 256 points has points within ~0.1-0.15 of any point of the cube
    settings = FitSettings(seed=3)
    model, stand_in = _model(monkeypatch, settings=settings)
    status = {}
    start = np.array([0.5, 0.5, 0.99])
    x = screen_and_race(model, start, settings, status)
    search = [c for c in stand_in.calls if c[2] == settings.seed]
    best_search = max(search, key=lambda c: stand_in.value(c[0], c[2]))
    assert stand_in.spiked(best_search[0], settings.seed)  # CRS2-like: the maximum is a lucky one
    fresh = settings.seed + optimise.SCREEN_RACE_SEED_OFFSET
    assert stand_in.value(x, fresh) > stand_in.value(best_search[0], fresh) + 1_000  # a better point
    assert np.linalg.norm(x - BASIN) < 0.2
    nearest = min(np.linalg.norm(c[0] - BASIN) for c in search)
    assert np.linalg.norm(x - BASIN) == pytest.approx(nearest)
    assert status["global"]["method"] == "screen" and status["global"]["points"] == 256
    raced = [c for c in stand_in.calls if c[2] == settings.seed + optimise.SCREEN_RACE_SEED_OFFSET]
    # the start and those of the best 24 that could be the best (every spiked one among them)
    assert len(raced) == status["global"]["raced"] <= 25
    best = sorted(search[1:], key=lambda c: -stand_in.value(c[0], c[2]))[:24]
    assert all(any(np.array_equal(c[0], r[0]) for r in raced) for c in best if stand_in.spiked(c[0], c[2]))
    np.testing.assert_allclose(raced[0][0], start)
    assert all(c[1] == optimise.SCREEN_RACE_PHOTONS_FACTOR * settings.photons and not c[3] for c in raced)


def test_the_race_skips_the_screened_points_that_cannot_be_the_best(monkeypatch):
    # with no lucky renders the screen ranks well, and a point whose score is more than
    # SCREEN_PRUNE_STDERRS jackknife errors (50 each) below the best's is not raced; the start is
    settings = FitSettings(seed=3)
    model = ForwardModel(load_measurement(SAMPLES / "wax_mix.dng"), family("vmf+hg"))
    stand_in = StandIn(model, spike_seed=-1)
    stand_in.install(monkeypatch)
    status = {}
    start = np.array([0.5, 0.5, 0.99])
    x = screen_and_race(model, start, settings, status)
    search = [c for c in stand_in.calls if c[2] == settings.seed]
    raced = [c for c in stand_in.calls if c[2] != settings.seed]
    best = max(stand_in.value(c[0], c[2]) for c in search)
    margin = optimise.SCREEN_PRUNE_STDERRS * (50.0 + 50.0)
    assert 2 <= len(raced) < 25 and status["global"]["raced"] == len(raced)
    np.testing.assert_allclose(raced[0][0], start)
    assert all(stand_in.value(c[0], settings.seed) >= best - margin for c in raced[1:])
    top = sorted(search[1:], key=lambda c: -stand_in.value(c[0], c[2]))[:24]
    left_out = [c for c in top if not any(np.array_equal(c[0], r[0]) for r in raced)]
    assert left_out and all(stand_in.value(c[0], settings.seed) < best - margin for c in left_out)
    assert status["global"]["eliminated"] >= len(left_out)
    assert np.linalg.norm(x - BASIN) == pytest.approx(min(np.linalg.norm(c[0] - BASIN) for c in search))


@pytest.mark.parametrize("kappa, method", [(2.0, "appearance_screen"), (6.0, "screen")])
def test_a_two_component_family_screens_the_unit_box_when_its_lobe_is_sharp_and_about_its_mean_cosine_if_not(
        monkeypatch, kappa, method):
    # the start (the nested lobe's optimum, w = 1) decides: C-bar of vmf:2 is 0.54 (soap-like),
    # of vmf:6 0.83 (wax_mix's nested optimum is vmf:5.7); SCREEN_MEAN_COSINE is 0.7
    settings = FitSettings(global_evaluations=12)
    model, stand_in = _model(monkeypatch, settings=settings)
    monkeypatch.setattr(optimise, "ForwardModel", lambda measurement, fam: model)
    monkeypatch.setattr(optimise, "SCREEN_POINTS_BASE", 2)
    start = model.family.values_at_nested([kappa])
    result = global_fit(model.measurement, model.family, settings, verify=False, start=start)
    glob = result.status["global"]
    assert glob["method"] == method
    assert glob["points"] == (16 if method == "screen" else optimise.appearance_screen_size(3)[0])
    np.testing.assert_allclose(stand_in.calls[0][0], model.family.to_unit(start), atol=1e-5)
    # the screen's renders are unweighted (data variance alone), as the verification's
    assert not any(c[3] for c in stand_in.calls)
    screen = [c for c in stand_in.calls if c[2] == settings.seed]
    assert len(screen) == glob["scored"] <= glob["points"] + 1
    if method == "appearance_screen":  # every point scored is within the half width of the start's C-bar
        centre = model.family.appearance_from_unit(model.family.to_unit(start))[0]
        offsets = [model.family.appearance_from_unit(c[0])[0] - centre for c in screen]
        assert max(abs(o) for o in offsets) <= optimise.APPEARANCE_SCREEN_HALF_WIDTH + 1e-9
        half = optimise.APPEARANCE_SCREEN_HALF_WIDTH
        assert min(offsets) < -0.5 * half < 0.5 * half < max(offsets)  # and the window is spanned


def test_a_two_component_family_with_its_medium_screens_about_its_lobes_medium_in_similarity_coordinates(
        monkeypatch):
    # the nested lobe's fit tells the diffuse glow, hence sigma_s' and sigma_tr (the similarity
    # relation): the screen about C-bar holds them within SIMILARITY_SCREEN_HALF_WIDTH of the start's
    # (over the whole box, 128 points in five dimensions left soap_mix's medium unsampled; 0.005 off in
    # either costs it ~3,000 in log L)
    class Bowl(AnalyticRenders):
        def value(self, unit, seed):
            return -1e4 * float(np.sum((np.asarray(unit) - 0.5) ** 2))

    fam = family("hg+hg", fit_medium=True)
    model = ForwardModel(load_measurement(SAMPLES / "soap_hg.dng"), fam)
    bowl = Bowl(model)
    bowl.install(monkeypatch)
    monkeypatch.setattr(model, "log_likelihood_stderr", lambda render: 50.0)
    start = fam.to_unit(fam.values_at_nested([0.3, 0.9, 0.008]))
    status = {}
    screen_and_race(model, start, FitSettings(seed=4), status, about_mean_cosine=True)
    assert status["global"]["method"] == "appearance_screen"
    screened = np.array([c[0] for c in bowl.calls if c[2] == 4][1:])  # after the start
    assert len(screened) >= 0.5 * status["global"]["points"]
    offsets = fam.similarity_from_unit(screened)[:, 3:] - fam.similarity_from_unit(start)[3:]
    half = optimise.SIMILARITY_SCREEN_HALF_WIDTH
    assert np.all(np.abs(offsets) <= half + 1e-9)
    assert np.all(offsets.min(axis=0) < -0.5 * half) and np.all(offsets.max(axis=0) > 0.5 * half)
    c_bar = fam.appearance_from_unit(screened)[:, 0]
    assert np.all(np.abs(c_bar - 0.3) <= optimise.APPEARANCE_SCREEN_HALF_WIDTH + 1e-9)
    sigma_s = fam.from_unit(screened[0])[3]
    assert 0.5 < sigma_s < 1.6  # sigma_s' / (1 - C-bar) about 0.9 x 0.7 / (1 - C-bar)


class NoisyMeanCosineRidge(MeanCosineRidge):
    """soap_mix's ridge of constant C-bar (``MeanCosineRidge``) on renders too noisy to rank points
    along it on the search seed (uniform noise of +-``NOISE``); the race's seed is quiet (its
    jackknife error 50)."""

    NOISE = 3_000.0

    def __init__(self, model: ForwardModel, noisy_seed: int):
        super().__init__(model)
        self.noisy_seed = noisy_seed

    def value(self, unit, seed):
        noise = 0.0
        if seed == self.noisy_seed:
            noise = np.random.default_rng([abs(hash(tuple(np.round(unit, 9)))) % 2**32, seed]).uniform(-1, 1)
        return -27_000.0 + self.below_top(unit) + self.NOISE * noise


def test_the_screen_about_the_lobes_mean_cosine_lands_nearer_the_ridges_top_than_the_unit_boxs(monkeypatch):
    # from the nested lobe's C-bar (0.02 off the top's), 64 points about it and a race on the quiet
    # seed end nearer the top than any of 64 points of the unit box could: the sample spends its
    # points along the ridge rather than across it (soap_mix: fitting.optimise's APPEARANCE_SCREEN_POINTS_BASE)
    from scipy.stats import qmc

    settings = FitSettings(seed=2)
    fam = family("hg+hg")
    model = ForwardModel(load_measurement(SAMPLES / "soap_hg.dng"), fam)
    ridge = NoisyMeanCosineRidge(model, settings.seed)
    ridge.install(monkeypatch)
    monkeypatch.setattr(model, "log_likelihood_stderr", lambda render: 50.0)
    start = fam.to_unit(fam.values_at_nested([0.38]))
    status = {}
    x = screen_and_race(model, start, settings, status, about_mean_cosine=True)
    assert status["global"]["method"] == "appearance_screen"
    assert status["global"]["raced"] <= optimise.appearance_screen_size(3)[1] + 1  # the best and the start
    unit_box = qmc.Sobol(3, scramble=True, seed=settings.seed).random(optimise.appearance_screen_size(3)[0])
    best_unit_box = max(ridge.below_top(u) for u in unit_box if fam.feasible(fam.from_unit(u)))
    assert ridge.below_top(x) > best_unit_box
    assert ridge.below_top(x) > ridge.below_top(start) + 1_000  # and well above the lobe alone


def test_a_screened_fit_starts_at_its_nested_lobe_and_runs_its_local_stage_with_more_photons(monkeypatch):
    # a real (small) fit of the two-lobe wax sample, the Sobol sample cut to 16 points. No start
    # given: the vmf lobe's global stage runs first (its renders are counted), and vmf+hg's start
    # is its optimum at w = 1 (C-bar 0.83, sharp), so the stage screens, and the local stage runs
    # at SCREEN_LOCAL_PHOTONS_FACTOR x the photons
    monkeypatch.setattr(optimise, "SCREEN_POINTS_BASE", 2)
    settings = FitSettings(photons=8_000, global_evaluations=10, local_evaluations=4)
    fam = family("vmf+hg")
    measurement = load_measurement(SAMPLES / "wax_mix.dng")
    result = global_fit(measurement, fam, settings, verify=False)
    glob = result.status["global"]
    assert glob["method"] == "screen" and glob["points"] == 16
    assert result.nfev >= 10 + glob["raced"]  # the lobe's global stage, then the screen and the race
    fit = optimise.continue_fit(measurement, fam, result, settings, polish=False)
    assert fit.status["local"]["photons"] == optimise.SCREEN_LOCAL_PHOTONS_FACTOR * settings.photons
    assert math.isfinite(fit.log_likelihood) and fit.success


def test_a_fit_screened_about_its_mean_cosine_goes_on_from_its_race_winner_without_a_local_search(monkeypatch):
    # the race scored the winner at 8x the photons on a fresh seed; BOBYQA on the local stage's
    # 2x renders followed their noise off it (soap_mix), so the only render after the global stage
    # is the verification's, at the winner's point
    settings = FitSettings(seed=4)
    model, stand_in = _model(monkeypatch, settings=settings)
    monkeypatch.setattr(optimise, "ForwardModel", lambda measurement, fam: model)
    start = model.family.values_at_nested([2.0])
    result = global_fit(model.measurement, model.family, settings, verify=False, start=start)
    assert result.status["global"]["method"] == "appearance_screen"
    before = len(stand_in.calls)
    fit = optimise.continue_fit(model.measurement, model.family, result, settings, polish=False)
    assert fit.status["local"]["message"].startswith("not run")
    assert fit.status["local"]["photons"] == optimise.LOCAL_PHOTONS_FACTOR * settings.photons
    after = stand_in.calls[before:]
    assert [c[2] for c in after] == [settings.seed + optimise.VERIFY_SEED_OFFSET] * len(after)
    assert fit.parameters == pytest.approx(result.parameters)


def test_a_two_component_family_with_its_medium_starts_at_its_lobes_local_optimum(monkeypatch):
    # the lobe's global stage (a screen at 30,000 photons) can leave its medium 0.026 off in the unit
    # similarity coordinates (soap_mix, seed 2: C-bar 0.09, sigma_a 0.0036), where log L falls by ~3,000
    # per 0.005; the mixture's screen holds the medium within SIMILARITY_SCREEN_HALF_WIDTH of its
    # start's, so that start is the lobe after its local stage
    peak = {3: np.array([0.6, 0.55, 0.45]), 5: np.array([0.6, 0.4, 0.8, 0.55, 0.45])}

    class Bowl(AnalyticRenders):
        def value(self, unit, seed):
            unit = np.asarray(unit)
            return -1e5 * float(np.sum((unit - peak[len(unit)]) ** 2))

    screens, locals_ = [], []
    real_model, real_screen, real_continue = optimise.ForwardModel, optimise.screen_and_race, optimise.continue_fit

    def forward_model(measurement, fam):
        model = real_model(measurement, fam)
        Bowl(model).install(monkeypatch)
        monkeypatch.setattr(model, "log_likelihood_stderr", lambda render: 50.0)
        return model

    def screen_and_race(model, first, settings, status, progress=None, **kwargs):
        screens.append((model.family.name, np.array(first), kwargs))
        return real_screen(model, first, settings, status, progress, **kwargs)

    def continue_fit(measurement, fam, result, settings=None, progress=None, polish=True, quiet=True):
        locals_.append((fam.name, result, polish))
        out = real_continue(measurement, fam, result, settings, progress, polish, quiet)
        locals_[-1] = (fam.name, out, polish)
        return out

    monkeypatch.setattr(optimise, "ForwardModel", forward_model)
    monkeypatch.setattr(optimise, "screen_and_race", screen_and_race)
    monkeypatch.setattr(optimise, "continue_fit", continue_fit)
    monkeypatch.setattr(optimise, "SCREEN_POINTS_BASE", 2)  # the lobe's screen: 16 points
    fam = family("hg+hg", fit_medium=True)
    result = global_fit(load_measurement(SAMPLES / "soap_mix.dng"), fam, FitSettings(seed=2), verify=False)
    (lobe_name, lobe, polished), = locals_
    assert lobe_name == "hg" and not polished and lobe.status["local"]["coordinates"] == "similarity"
    lobe_unit = family("hg", fit_medium=True).to_unit([lobe.parameters[n] for n in ("g", "sigma_s_per_mm",
                                                                                    "sigma_a_per_mm")])
    np.testing.assert_allclose(lobe_unit, peak[3], atol=2e-3)  # the local stage converged on the bowl
    screen_name, first, kwargs = screens[-1]
    assert screen_name == "hg+hg" and kwargs == {"about_mean_cosine": True}
    np.testing.assert_allclose(first, fam.to_unit(optimise.nested_start(fam, lobe)), atol=1e-6)
    assert result.status["global"]["method"] == "appearance_screen"
    assert result.nfev > lobe.nfev  # the lobe's renders, global and local, are counted
