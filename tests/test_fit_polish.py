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
    # polished (128k photons): 0.897 and 0.902. Tolerance: the issue's 0.02 on C-bar (= g).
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


@pytest.mark.slow
@pytest.mark.parametrize("name", ["soap_hg", "soap_vmf", "wax_hg", "wax_vmf"])
def test_a_single_lobe_fit_meets_the_issues_accuracy_on_the_samples(name):
    # issue 5: |C-bar - truth| <= 0.02 and |D_C - truth| <= 0.05 on synthetic DNGs of soap- and
    # wax-like slabs, each fitted with its own family at the CLI's default budget. Measured:
    # soap_vmf 0.0014 / 0.0009, wax_hg 0.0015 / 0.0195, wax_vmf 0.0007 / 0.007 (the two-lobe
    # wax_mix sample is not yet within them at this budget: README, issue 5)
    import json

    from renderer.phase import parse_phase
    from renderer.phase.families import family_of

    truth = parse_phase(json.loads((SAMPLES / f"{name}.truth.json").read_text())["phase"])
    fam, _ = family_of(truth)
    fit = fit_family(load_measurement(SAMPLES / f"{name}.dng"), family(fam.name), FitSettings())
    assert abs(fit.mean_cosine - truth.mean_cosine) <= 0.02
    assert abs(fit.D_C - truth.D_C) <= 0.05
