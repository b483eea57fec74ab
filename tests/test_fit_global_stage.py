"""The global stage of a one-parameter family (a single lobe, the medium given): DIRECT-L."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from acquisition.load import load_measurement
from fitting import optimise
from fitting.optimise import DIRECT_EVALUATIONS, FitSettings, ForwardModel, global_fit
from renderer.phase.families import family
from tests.analytic_renders import AnalyticRenders

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
#: Where vmf's log-likelihood peaks on the 256 x 256 soap benchmark truth (hg:0.5), in its unit
#: interval (kappa ~2), and the peak's half-width: measured on a 25-point grid of 30k-photon renders
#: (-69,000 at 0.46, -74,000 at 0.42, -96,000 at 0.50, -970,000 flat from 0.86 on)
PEAK, WIDTH, DEPTH = 0.463, 0.05, 900_000.0


class NarrowPeak(AnalyticRenders):
    """A single lobe's log-likelihood in shape: a narrow peak off the interval's centre on a flat floor."""

    def value(self, unit, seed):
        return -70_000.0 - DEPTH * (1.0 - math.exp(-(((float(unit[0]) - PEAK) / WIDTH) ** 2)))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_single_lobes_global_stage_trisects_its_interval_onto_a_narrow_peak(monkeypatch, seed):
    # CRS2 in 20 renders ended at vmf:1.41 and vmf:1.13 on that truth (seeds 1, 3): 0.04-0.08 below
    # the peak in unit coordinates, 90,000-290,000 in log L below it (in 40, kappa 1.62-1.79).
    # DIRECT-L is deterministic (every seed trisects alike) and lands within its trisections'
    # resolution (3^-4 of the interval after 20 renders: 0.012) of the peak
    settings = FitSettings(seed=seed)
    model = ForwardModel(load_measurement(SAMPLES / "soap_hg.dng"), family("vmf"))
    stand_in = NarrowPeak(model)
    stand_in.install(monkeypatch)
    monkeypatch.setattr(optimise, "ForwardModel", lambda measurement, fam: model)
    result = global_fit(model.measurement, model.family, settings, verify=False)
    assert result.status["global"]["method"] == "direct_l"
    assert len(stand_in.calls) <= DIRECT_EVALUATIONS == model.renders
    unit = model.family.to_unit([result.parameters["kappa"]])[0]
    assert abs(unit - PEAK) < 0.012
    assert stand_in.value([unit], seed) > -70_000.0 - 0.05 * DEPTH
    # the searches' renders are weighted and on the settings' seed (common random numbers)
    assert all(c[2] == seed and c[3] for c in stand_in.calls)


#: soap_hg's truth (g, sigma_s, sigma_a per mm), and the stand-in's widths in the similarity coordinates
MEDIUM_TRUTH, SIMILARITY_WIDTHS = [0.5, 0.99, 0.01], np.array([0.3, 0.05, 0.05])


class SimilarityRidges(AnalyticRenders):
    """A lobe with its medium in shape: log L peaked at ``MEDIUM_TRUTH``, sharp in the reduced
    scattering coefficient's and the effective attenuation's coordinates and broad in g's (the
    similarity relation's ridges, ``Family.similarity_from_unit``), with a jackknife error of 50."""

    def value(self, unit, seed):
        fam = self.model.family
        d = (fam.similarity_from_unit(unit) - fam.similarity_from_unit(fam.to_unit(MEDIUM_TRUTH))) / SIMILARITY_WIDTHS
        return -30_000.0 - 1e4 * float(d @ d)


def test_a_lobe_fitted_with_its_medium_is_screened_and_raced_in_the_similarity_coordinates(monkeypatch):
    # CRS2 in the unit box ended on the ridges far from the truth (soap_hg C-bar 0.31-0.34 off),
    # and with more evaluations on its luckiest render (session 31): the screen samples the
    # similarity coordinates, whose points with a medium out of range are not rendered, scores the
    # start first, and races its best on a fresh seed; the winner is within the sample's spacing
    # (256 points in three dimensions: 0.16 an axis) of the truth along the sharp axes
    fam = family("hg", fit_medium=True)
    model = ForwardModel(load_measurement(SAMPLES / "soap_hg.dng"), fam)
    stand_in = SimilarityRidges(model)
    stand_in.install(monkeypatch)
    monkeypatch.setattr(model, "log_likelihood_stderr", lambda render: 50.0)
    monkeypatch.setattr(optimise, "ForwardModel", lambda measurement, f: model)
    start = fam.from_unit(np.array([0.4, 0.5, 0.5]))
    result = global_fit(model.measurement, model.family, FitSettings(), verify=False, start=start)
    status = result.status["global"]
    assert status["method"] == "similarity_screen"
    np.testing.assert_allclose(stand_in.calls[0][0], fam.to_unit(start), atol=1e-5)
    assert status["points"] == 256 and 30 < status["scored"] < 256  # the rest leave the medium's range
    assert {c[2] for c in stand_in.calls} == {FitSettings().seed, FitSettings().seed + optimise.SCREEN_RACE_SEED_OFFSET}
    z = fam.similarity_from_unit(fam.to_unit([result.parameters[n] for n in fam.names]))
    truth = fam.similarity_from_unit(fam.to_unit(MEDIUM_TRUTH))
    assert np.all(np.abs(z - truth)[1:] < 0.08), (z, truth)
    assert stand_in.value(fam.to_unit([result.parameters[n] for n in fam.names]), 0) > stand_in.value(
        fam.to_unit(start), 0)
