"""The fitting loop's renders keep common random numbers: a tiny parameter change, a tiny image change."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from acquisition.load import load_measurement
from fitting.optimise import FIT_TRACER_OVERRIDES, ForwardModel
from renderer.phase.families import family
from renderer.slab_tracer import TracerSettings, render_slab

SAMPLES = Path(__file__).resolve().parents[1] / "samples"


def _change(model, settings, g0, g1):
    a = render_slab(model.scene, model.medium([g0]), settings).radiance
    b = render_slab(model.scene, model.medium([g1]), settings).radiance
    glow = a > 0.05 * a.max()
    return float(np.median(np.abs(b[glow] - a[glow]) / a[glow]))


def test_fitting_renders_change_smoothly_with_the_parameters():
    model = ForwardModel(load_measurement(SAMPLES / "soap_hg.dng"), family("hg"))
    fit = TracerSettings(photons=20_000, seed=3, batches=8, **FIT_TRACER_OVERRIDES)
    lanes = TracerSettings(photons=20_000, seed=3, batches=8, lane_photons=16, deposit_floor=0.0)
    smooth = _change(model, fit, 0.5, 0.5005)
    broken = _change(model, lanes, 0.5, 0.5005)
    # with one photon per lane the walks are the same walks, bent a little: the change is far
    # below the Monte Carlo noise that several photons per lane bring back (measured: median
    # relative change 0.0036 against 0.0137; the roulette decisions that flip keep it above zero)
    assert smooth < 0.5 * broken, (smooth, broken)
