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
from tests.analytic_renders import AnalyticRenders

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
BASIN = np.array([0.3, 0.7, 0.6])  # unit box of vmf+hg: where the stand-in likelihood peaks
SPIKE_SHARE, SPIKE = 0.05, 15_000.0  # the search seed's lucky renders: how many, how bright


class StandIn(AnalyticRenders):
    """A stand-in for a family's renders: an analytic log-likelihood, peaked at ``BASIN``, plus
    bright-spike artefacts of one seed's random numbers (a sharp lobe's rare bright paths): on that
    seed a ``SPIKE_SHARE`` of the points, drawn by a hash of the point, score ``SPIKE`` higher;
    with a jackknife error of 50 per render."""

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
        monkeypatch.setattr(self.model, "log_likelihood_stderr", lambda render: 50.0)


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
    assert len(raced) == status["global"]["raced"] == 25  # the best 24 and the start
    np.testing.assert_allclose(raced[0][0], start)
    assert all(c[1] == optimise.SCREEN_RACE_PHOTONS_FACTOR * settings.photons and not c[3] for c in raced)


@pytest.mark.parametrize("kappa, method", [(2.0, "crs2"), (6.0, "screen")])
def test_a_two_component_family_screens_when_its_nested_lobe_is_sharp(monkeypatch, kappa, method):
    # the start (the nested lobe's optimum, w = 1) decides: C-bar of vmf:2 is 0.54 (soap-like),
    # of vmf:6 0.83 (wax_mix's nested optimum is vmf:5.7); SCREEN_MEAN_COSINE is 0.7
    settings = FitSettings(global_evaluations=12)
    model, stand_in = _model(monkeypatch, settings=settings)
    monkeypatch.setattr(optimise, "ForwardModel", lambda measurement, fam: model)
    monkeypatch.setattr(optimise, "SCREEN_POINTS_BASE", 2)
    start = model.family.values_at_nested([kappa])
    result = global_fit(model.measurement, model.family, settings, verify=False, start=start)
    assert result.status["global"]["method"] == method
    np.testing.assert_allclose(stand_in.calls[0][0], model.family.to_unit(start), atol=1e-5)
    # the screen's renders are unweighted (data variance alone), CRS2's weighted
    assert all(c[3] == (method == "crs2") for c in stand_in.calls)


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
