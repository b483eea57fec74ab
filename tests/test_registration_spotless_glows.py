"""Registration of glows with and without a distinct entry spot (strongly forward vMF lobes)."""

from __future__ import annotations

import numpy as np
import pytest

from acquisition.registration import RegistrationError, register
from renderer.phase import parse_phase
from renderer.slab_scene import Medium, SlabScene
from renderer.slab_tracer import TracerSettings, render_slab

SOAP = (0.99, 0.01)


def _render(spec, pitch=0.1):
    scene = SlabScene(image_shape=(128, 128), pixel_pitch_mm=pitch)
    render = render_slab(scene, Medium(*SOAP, parse_phase(spec)), TracerSettings(photons=300_000, seed=1))
    return scene, render


def _error_and_sigma(spec, pitch=0.1):
    scene, render = _render(spec, pitch)
    reg = register(render.radiance, variance=render.stderr**2)
    return float(np.hypot(*np.subtract(reg.entry_px, scene.entry_px))), reg.entry_uncertainty_px


def test_a_glow_with_a_sharp_entry_spot_keeps_its_small_uncertainty():
    error, sigma = _error_and_sigma("hg:0.5")
    assert error < 0.3 and sigma < 0.3


@pytest.mark.parametrize("spec", ["vmf:5"])
def test_a_soft_entry_edge_gets_an_uncertainty_that_covers_its_error(spec):
    # measured: 2.5 px off; the edge fit alone said 1.0 px, the light behind it widens that to 3.6
    error, sigma = _error_and_sigma(spec)
    assert error < 2.0 * sigma and sigma > 1.5


def test_a_glow_without_an_entry_spot_is_refused_with_a_reason():
    # vmf:8 in soap: the brightest spot is 30 px ahead of the entry point and the edge fit there
    # claimed 0.13 px; the glow behind it is 89 % of the peak
    _, render = _render("vmf:8")
    with pytest.raises(RegistrationError, match="no distinct laser entry spot.*camera.entry_px"):
        register(render.radiance, variance=render.stderr**2)


def test_a_given_entry_point_is_not_second_guessed():
    scene, render = _render("vmf:8")
    reg = register(render.radiance, variance=render.stderr**2, entry_px=scene.entry_px)
    assert reg.entry_px == pytest.approx(scene.entry_px) and reg.entry_uncertainty_px == 0.0
