"""The verification log-likelihood's Monte Carlo standard error against the spread over fresh renders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from acquisition.load import load_measurement
from fitting.likelihood import raw_log_likelihood
from fitting.optimise import ForwardModel
from renderer.phase.families import family

SAMPLES = Path(__file__).resolve().parents[1] / "samples"


@pytest.mark.parametrize("sample", ["soap_hg.dng", "soap_hg.png"])
def test_log_likelihood_stderr_matches_the_spread_over_render_seeds(sample):
    measurement = load_measurement(SAMPLES / sample)
    model = ForwardModel(measurement, family("hg"))
    values, stderrs = [], []
    for seed in range(10):
        like, render = model.score([0.5], 60_000, 100 + seed, weighted=False)
        values.append(like.log_likelihood)
        stderrs.append(model.log_likelihood_stderr(render))
    spread = float(np.std(values, ddof=1))
    stated = float(np.median(stderrs))
    # second estimator: 10 independent renders (their sd is itself ~25 % uncertain); measured
    # at 60k photons: 1026 against 837 (RAW), 376 against 343 (posterised)
    assert 0.5 < stated / spread < 2.0, (stated, spread)
    assert all(np.isfinite(stderrs))


def test_the_verification_log_likelihood_does_not_depend_on_the_renders_photons():
    # The likelihood subtracts the render's own noise (s^2 u, fitting.likelihood), so a
    # verification scores the same on average at any photon count and only its error shrinks:
    # the race compares 120k-photon global verifications with 480k local ones
    # (fitting.model_selection). Measured on this sample at g = 0.5 (hg:0.5 truth): 30 renders
    # at 60k -29,631 +- 202, 12 at 240k -29,639 +- 64, 6 at 960k -29,565 +- 49; without the
    # subtraction -75,026, -40,924 and -32,373.
    measurement = load_measurement(SAMPLES / "soap_hg.dng")
    model = ForwardModel(measurement, family("hg"))
    means, errors, plain = {}, {}, {}
    for photons, seeds in ((60_000, range(200, 216)), (960_000, range(300, 302))):
        values, stderrs, undebiased = [], [], []
        for seed in seeds:
            like, render = model.score([0.5], photons, seed, weighted=False)
            values.append(like.log_likelihood)
            stderrs.append(model.log_likelihood_stderr(render))
            image, _ = model.cells(render)  # the same render scored without the subtraction
            undebiased.append(raw_log_likelihood(measurement.signal, measurement.variance, measurement.valid,
                                                 image).log_likelihood)
        means[photons], plain[photons] = float(np.mean(values)), float(np.mean(undebiased))
        errors[photons] = float(np.median(stderrs)) / np.sqrt(len(values))
    difference = means[60_000] - means[960_000]
    error = float(np.hypot(errors[60_000], errors[960_000]))
    assert abs(difference) < 3.5 * error, (means, errors)
    # the renders are noisy enough for the test to tell: unsubtracted, the 60k renders score far lower
    assert plain[60_000] - plain[960_000] < -30.0 * error, (plain, error)
