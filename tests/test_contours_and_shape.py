"""Contours: sub-pixel accuracy on analytic glows; shape descriptors; shape class of renders."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acquisition.contours import extract_contours, mirror_average
from acquisition.registration import Registration
from acquisition.shape import classify_contours, describe_contour
from tests.slow_size import FULL

REG = Registration((63.3, 64.1), 0.0, (1.0, 0.0), 0.0, "truth")


def _grid(n=128):
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    return xx - REG.entry_px[0], yy - REG.entry_px[1]


def _egg_and_apple():
    """An egg-shaped glow (a teardrop) and a glow with a notch at its back (an apple)."""
    dx, dy = _grid()
    r = np.hypot(dx, dy)
    phi = np.arctan2(dy, dx)
    egg = np.exp(-np.hypot(dx / np.where(dx > 0, 18.0, 11.0), dy / 12.0) ** 2)
    notch = 1.0 - 0.35 * np.exp(-((np.abs(phi) - math.pi) / 0.35) ** 2)
    apple = np.exp(-(r / (15.0 * notch)) ** 2)
    return egg, apple


def test_contours_of_a_gaussian_are_circles_to_a_twentieth_of_a_pixel():
    # I = exp(-r^2 / (2 s^2)): the contour at level L is the circle
    # r = s sqrt(2 ln(1/L)). Sub-pixel refinement must find it (no smoothing).
    dx, dy = _grid()
    s = 12.0
    image = np.exp(-(dx**2 + dy**2) / (2 * s * s))
    edges = np.array([0.05, 0.2, 0.5, 0.8, 1.0])
    contours = extract_contours(image, edges, REG, pixel_pitch_mm=0.1, smoothing_px=0.0)
    assert [c.edge_index for c in contours] == [0, 1, 2, 3]
    for c in contours:
        radius = np.hypot(*(c.points_px - np.array(REG.entry_px)).T)
        expected = s * math.sqrt(2 * math.log(1 / c.level))
        assert np.mean(radius) == pytest.approx(expected, abs=0.05)
        assert np.max(np.abs(radius - expected)) < 0.15
        # mm, relative to the entry point
        assert np.mean(np.hypot(*c.points_mm.T)) == pytest.approx(0.1 * expected, abs=0.005)
        assert not c.touches_border


def test_a_dimpled_glow_is_an_apple_and_an_egg_a_teardrop():
    egg, apple = _egg_and_apple()
    edges = np.array([0.1, 0.3, 0.6, 1.0])
    egg_class = classify_contours(extract_contours(egg, edges, REG, 0.1, smoothing_px=0.0))
    apple_class = classify_contours(extract_contours(apple, edges, REG, 0.1, smoothing_px=0.0))
    assert egg_class.shape_class == "teardrop"
    assert apple_class.shape_class == "apple"
    shapes = [describe_contour(c) for c in extract_contours(egg, edges, REG, 0.1, smoothing_px=0.0)]
    assert all(s.solidity > 0.99 and s.forward_ratio > 1.3 for s in shapes)


def test_mirror_average_of_a_symmetric_image_changes_nothing_and_halves_noise(rng):
    dx, dy = _grid()
    image = np.exp(-(dx**2 + dy**2) / 200.0)
    np.testing.assert_allclose(mirror_average(image, REG), image, atol=1e-3)
    noise = rng.normal(size=image.shape)
    # the mirror of row y is row 2 * 64.1 - y: bilinear weights 0.8 / 0.2 keep
    # 0.8^2 + 0.2^2 of the variance, so the mean has (1 + 0.68) / 4
    f = (2 * REG.entry_px[1]) % 1.0
    expected = (1.0 + (1 - f) ** 2 + f**2) / 4.0
    assert np.var(mirror_average(noise, REG)[20:-20, 20:-20]) == pytest.approx(expected, rel=0.05)


def test_contour_cut_by_the_border_is_flagged():
    dx, dy = _grid()
    image = np.exp(-(dx**2 + dy**2) / (2 * 60.0**2))
    contours = extract_contours(image, np.array([0.3, 0.9, 1.0]), REG, 0.1, smoothing_px=0.0)
    assert contours[0].touches_border and not contours[1].touches_border
    assert classify_contours(contours[:1]).shape_class == "unknown"


def test_back_trough_finds_the_apple_and_not_the_egg():
    from acquisition.shape import back_trough

    egg, apple = _egg_and_apple()
    assert back_trough(egg, REG, 0.1) == 0.0
    assert back_trough(apple, REG, 0.1) > 0.05
    # with noise: a trough below 4 noise sigmas does not count
    assert back_trough(apple, REG, 0.1, variance=np.full(apple.shape, 1.0)) == 0.0
    banded = np.floor(np.log(apple + 1e-6) / 0.4).clip(-8, 0) + 8
    assert back_trough(banded, REG, 0.1, banded=True) >= 1.0


def test_trough_weights_are_the_adjoint_of_bilinear_sampling(rng):
    # the trough's standard deviation rests on this: the profile is sum(w * bilinear(image, x, y)),
    # so it is <W, image> with W from _bilinear_weights, and its variance sum(W^2 var)
    from scipy import ndimage

    from acquisition.shape import _bilinear_weights

    image = rng.normal(size=(40, 50))
    x, y = rng.uniform(-2.0, 52.0, 30), rng.uniform(-2.0, 42.0, 30)  # some beyond the border
    weight = rng.normal(size=30)
    sampled = ndimage.map_coordinates(image, [y, x], order=1, mode="nearest")
    assert np.sum(_bilinear_weights(image.shape, x, y, weight) * image) == pytest.approx(
        np.sum(weight * sampled), rel=1e-12)


def test_noise_alone_rarely_makes_a_trough_at_its_stated_variance(rng):
    # a flat glow has no trough: every one found is noise. At 4 sigma of the (exact) standard
    # deviation of the averaged profiles, 1.5 % of 200 realisations had one (the most of ~100
    # correlated across-samples and windows); with the variance understated 4x (the gate at
    # 2 sigma) 51 %: the gate is at the scale of the noise, not far above it
    from acquisition.shape import back_trough

    flat, sd = np.ones((128, 128)), 0.1
    images = [flat + rng.normal(0.0, sd, flat.shape) for _ in range(200)]
    stated = np.mean([back_trough(im, REG, 0.1, np.full(flat.shape, sd**2)) > 0 for im in images])
    understated = np.mean([back_trough(im, REG, 0.1, np.full(flat.shape, sd**2 / 4)) > 0
                           for im in images[:50]])
    assert stated <= 0.05
    assert understated >= 0.3


def _soap_render(spec, seed, photons=600_000):
    from renderer.phase import parse_phase
    from renderer.slab_scene import Medium, SlabScene
    from renderer.slab_tracer import TracerSettings, render_slab

    scene = SlabScene(image_shape=(128, 128), pixel_pitch_mm=0.1)
    truth = Registration(scene.entry_px, 0.0, scene.travel_direction_px, 0.0, "truth")
    medium = Medium(0.99, 0.01, parse_phase(spec))
    render = render_slab(scene, medium, TracerSettings(photons=photons, seed=seed))
    return render, truth


def test_one_noisy_spot_behind_the_entry_does_not_make_an_apple():
    # soap hg:0.8, seed 3: the deepest of the 27 single profiles (1.15 mm back, 0.85 mm across)
    # had a 4.1-sigma trough of 21 %, an apple by the former rule; averaged over 0.4 mm windows
    # the profile peaks on the axis, as its 16x reference does
    from acquisition.shape import back_trough

    render, truth = _soap_render("hg:0.8", seed=3)
    assert back_trough(render.radiance, truth, 0.1, render.stderr**2) == 0.0


def test_a_strongly_forward_lobe_with_a_dim_entry_is_an_apple():
    # soap vmf:12: the light behind the entry is 0.1 of the peak and at 600k photons only ~11
    # sigma per profile point; the former 20-sigma gate on the axis missed it (a trough of 0.7
    # in the reference). The light wraps round wide: the trough's rim is 3-6 mm off the axis
    from acquisition.shape import back_trough

    render, truth = _soap_render("vmf:12", seed=1)
    assert back_trough(render.radiance, truth, 0.1, render.stderr**2) > 0.3


#: The labels of the soap glows' 16x-photon references (a back trough of 1 % or more: apple):
#: vmf:5 in soap is an apple, the same lobe with a tenth of backward HG a teardrop; vmf:12, whose
#: dim entry region the former rule's axis gate missed, an apple. SLABFIT_SLOW=full renders the
#: references (9.6M photons each, ~12 s on 2 cores) and checks these labels against them.
REFERENCE_LABELS = {"hg:0.5": "teardrop", "vmf:5": "apple", "vmf:12": "apple",
                    "0.9*vmf:5+0.1*hg:-0.3": "teardrop"}


@pytest.mark.slow
@pytest.mark.parametrize("spec", sorted(REFERENCE_LABELS))
def test_shape_class_of_a_render_is_that_of_its_low_noise_reference(spec):
    # the calibration's labels (acquisition/shape_calibration.py): a render of 600k photons is
    # classified as its 16x-photon reference glow looks
    from acquisition.shape_calibration import REFERENCE_FACTOR, REFERENCE_SEED, VISIBLE_TROUGH, measure
    from renderer.phase import parse_phase
    from renderer.slab_scene import Medium, SlabScene
    from renderer.slab_tracer import TracerSettings, render_slab

    scene = SlabScene(image_shape=(128, 128), pixel_pitch_mm=0.1)
    truth = Registration(scene.entry_px, 0.0, scene.travel_direction_px, 0.0, "truth")
    medium = Medium(0.99, 0.01, parse_phase(spec))
    label = REFERENCE_LABELS[spec]
    if FULL:
        reference = render_slab(scene, medium, TracerSettings(photons=REFERENCE_FACTOR * 600_000,
                                                               seed=1 + REFERENCE_SEED))
        trough = measure(reference.radiance, reference.stderr, scene, truth)[1]
        assert ("apple" if trough >= VISIBLE_TROUGH else "teardrop") == label, trough
    render = render_slab(scene, medium, TracerSettings(photons=600_000, seed=1))
    _, trough, contours = measure(render.radiance, render.stderr, scene, truth)
    assert classify_contours(contours, trough).shape_class == label
