"""The fitting loop's renders keep common random numbers: a tiny parameter change, a tiny image change."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from acquisition.load import load_measurement
from fitting.optimise import FIT_TRACER_OVERRIDES, ForwardModel
from renderer.phase.families import family
from renderer.slab_tracer import TracerSettings, render_slab

SAMPLES = Path(__file__).resolve().parents[1] / "samples"


def _relative_change(model, a_settings, b_settings, g0, g1):
    a = render_slab(model.scene, model.medium([g0]), a_settings).radiance
    b = render_slab(model.scene, model.medium([g1]), b_settings).radiance
    glow = a > 0.05 * a.max()
    return float(np.median(np.abs(b[glow] - a[glow]) / a[glow]))


@pytest.mark.parametrize("lane_photons", [1, 16])
def test_fitting_renders_change_smoothly_with_the_parameters(lane_photons):
    model = ForwardModel(load_measurement(SAMPLES / "soap_hg.dng"), family("hg"))
    settings = dict(photons=20_000, batches=8, **{**FIT_TRACER_OVERRIDES, "lane_photons": lane_photons})
    same = TracerSettings(seed=3, **settings)
    other = TracerSettings(seed=4, **settings)
    smooth = _relative_change(model, same, same, 0.5, 0.5005)
    noise = _relative_change(model, same, other, 0.5, 0.5)
    # the same seed walks the same walks, bent a little: the change is far below the Monte
    # Carlo noise of a new seed (measured at 200k photons: 0.0015 (1 photon per lane) and 0.0019
    # (16, each photon its own stream) against 0.011; before photons had their own streams a
    # lane's later photons took other walks and 16 per lane gave 0.0137 at 20k photons)
    assert smooth < 0.3 * noise, (smooth, noise)
