"""The verification log-likelihood's Monte Carlo standard error against the spread over fresh renders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from acquisition.load import load_measurement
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
