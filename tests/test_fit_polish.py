"""The polish stage: a search on renders much noisier than the data is redone with photons enough."""

from __future__ import annotations

from pathlib import Path

import pytest

from acquisition.load import load_measurement
from fitting.optimise import LOCAL_PHOTONS_FACTOR, POLISH_TARGET_SHARE, FitSettings, fit_family
from renderer.phase.families import family

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
SETTINGS = dict(photons=8_000, global_evaluations=12, local_evaluations=12)


@pytest.mark.parametrize("seed", [1, 2])
def test_polish_recovers_a_sharp_hg_lobe_that_noisy_renders_miss(seed):
    # wax_hg: truth hg:0.9 in wax. Measured at these budgets: without the polish g = 0.858 (seed 1)
    # and 0.832 (seed 2), the local stage's 32k-photon renders being 16-40x noisier than the data;
    # polished (128k photons): 0.897 and 0.902. Tolerance: the 0.02 on C-bar (= g).
    measurement = load_measurement(SAMPLES / "wax_hg.dng")
    fit = fit_family(measurement, family("hg"), FitSettings(seed=seed, **SETTINGS))
    assert "polish" in fit.status
    assert fit.status["polish"]["photons"] > LOCAL_PHOTONS_FACTOR * SETTINGS["photons"]
    assert fit.status["polish_share"] <= POLISH_TARGET_SHARE or fit.status["polish"]["photons"] == 16 * 4 * 8_000
    assert abs(fit.mean_cosine - 0.9) < 0.02


def test_quiet_renders_are_not_polished():
    # soap_hg at 120k local photons (the default): the render's variance is ~3x the data's (measured
    # 2.8), under the threshold; at 40k it is over it and the polish takes 160k photons
    measurement = load_measurement(SAMPLES / "soap_hg.dng")
    fit = fit_family(measurement, family("hg"), FitSettings(photons=30_000, global_evaluations=8,
                                                            local_evaluations=8))
    assert "polish" not in fit.status and "polish_share" in fit.status
