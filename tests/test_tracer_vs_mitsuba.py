"""The slab tracer against Mitsuba 3's ``volpath`` on index-matched slabs.

Two renderers that share nothing but the phase-function densities:
``renderer.slab_tracer`` traces from the laser, ``volpath``
(``renderer.mitsuba_slab``) from the camera, with next-event estimation to a
``spot`` whose projection texture gives it the tracer's Gaussian beam profile.
With ``ior = 1`` volpath can see the beam, so the two images must agree.

How the comparison is made, and why
-----------------------------------
Both images are 32 x 32 pixels of 0.5 mm of a slab lit by a Gaussian beam of
1/e^2 radius 1 mm (the same profile in both, so no region near the beam has
to be left out). Both renderers produce 16 independent replicas (the tracer:
16 seeds; volpath: 16 sampler seeds), and every quantity compared gets its
standard error from those replicas, so correlations between pixels (one
photon lights many pixels) are accounted for.

* **Blocks.** The images are averaged over square blocks of ``BLOCK_PX``
  pixels (2 mm in the reduced run, 1 mm in the full one). Every block
  brighter than 10 % of the brightest gets a Welch t statistic
  (Welch-Satterthwaite degrees of freedom), mapped through its t
  distribution to a normal score. The sum of their squares must pass a
  chi-square test at p > 1e-3, and the largest |score| must stay below the
  two-sided Bonferroni bound for a family-wise 1e-3. Why 10 %: volpath
  reaches the beam with a camera path only rarely, so in the dim blocks its
  replicas are skewed (skewness 1 to 3) and a t statistic of a skewed mean
  is biased (its sample variance is small exactly when its mean is low). A
  replica study at the reduced size (6 seeds per case, 4096 spp for both
  cases) gave chi-square p values down to 1e-7 with a 1 % threshold and none
  below 0.2 with 10 %.
* **Flux.** The total over the glow (pixels brighter than 1 % of the
  brightest) must agree within 3.29 combined standard errors (two-sided 1e-3)
  *and* within a hard relative bound (``FLUX_BOUND``: 5 % reduced, 2 % full).
  The combined relative standard error must itself be below a third of that
  bound, so the test can fail: a tracer that is 5 % (2 %) too bright or too
  dark -- a wrong Fresnel factor, a missing 1/n^2, a wrong pixel area --
  fails it. At the reduced size, against the same volpath images, tracer
  images rendered with g = 0.4 instead of 0.5, with sigma_a 10 % too high, or
  at 40 instead of 45 degrees incidence each failed (chi-square p < 2e-3 or a
  flux score beyond 4).
* **Units.** The pixels of both are radiance per unit incident beam power,
  1/(mm^2 sr): volpath's W/(mm^2 sr) divided by the spot's power through the
  top face. The fast tests below check that power against the analytic
  Gaussian value, the spot's irradiance profile against the tracer's beam,
  and the sensor's pixel footprints against the tracer's pixel grid.

Mitsuba tests skip when the backend is numpy (no vectorised variant).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from renderer.backend import select_backend
from renderer.mitsuba_slab import VolpathSettings, render_volpath, spot_geometry, volpath_scene_dict
from renderer.slab_scene import Medium, SlabScene
from renderer.slab_tracer import TracerSettings, render_slab

from tests.slow_size import FULL

#: Independent replicas per renderer.
REPLICAS = 16
#: Family-wise false-alarm rate of each assertion.
ALPHA = 1e-3
#: Hard relative bound on the glow's total flux.
FLUX_BOUND = 0.02 if FULL else 0.05
#: Blocks compared: brighter than this fraction of the brightest block.
BLOCK_THRESHOLD = 0.1
#: Side of the blocks, in pixels.
BLOCK_PX = 2 if FULL else 4


def _mitsuba_or_skip():
    backend = select_backend()
    if backend.name == "numpy":
        pytest.skip(f"Mitsuba's vectorised variants need a Dr.Jit backend ({backend.reason})")
    from renderer.backend import mitsuba_module

    return mitsuba_module()


# --------------------------------------------------------------------------
# statistics
# --------------------------------------------------------------------------


def block_means(images: np.ndarray, block_px: int) -> np.ndarray:
    """Means over square blocks of ``block_px`` pixels, (K, rows, cols) -> (K, rows/b, cols/b)."""
    k, rows, cols = images.shape
    return images.reshape(k, rows // block_px, block_px, cols // block_px, block_px).mean(axis=(2, 4))


def welch_scores(a: np.ndarray, b: np.ndarray):
    """Welch t statistics of the replica means of ``a`` and ``b`` (axis 0), as normal scores.

    Returns
    -------
    score : ndarray
        The t statistic mapped through its t distribution (Welch-Satterthwaite
        degrees of freedom) to a standard normal score of the same tail area.
    difference, sigma : ndarray
        mean(a) - mean(b) and its standard error.
    """
    var_a = a.var(axis=0, ddof=1) / len(a)
    var_b = b.var(axis=0, ddof=1) / len(b)
    sigma = np.sqrt(var_a + var_b)
    difference = a.mean(axis=0) - b.mean(axis=0)
    t = difference / sigma
    dof = (var_a + var_b) ** 2 / (var_a**2 / (len(a) - 1) + var_b**2 / (len(b) - 1))
    score = np.sign(t) * stats.norm.isf(stats.t.sf(np.abs(t), dof))
    return score, difference, sigma


def compare(tracer: np.ndarray, volpath: np.ndarray, block_px: int = BLOCK_PX,
            block_threshold: float = BLOCK_THRESHOLD) -> dict:
    """Block chi-square, largest block score and glow flux of two replica stacks (K, rows, cols)."""
    tb, vb = block_means(tracer, block_px), block_means(volpath, block_px)
    glow_blocks = tb.mean(axis=0) > block_threshold * tb.mean(axis=0).max()
    score, _, _ = welch_scores(tb, vb)
    score = score[glow_blocks]
    n = int(glow_blocks.sum())
    chi2 = float(np.sum(score**2))
    glow = tracer.mean(axis=0) > 0.01 * tracer.mean(axis=0).max()
    ft, fv = tracer[:, glow].sum(axis=1), volpath[:, glow].sum(axis=1)
    flux_score, flux_difference, flux_sigma = welch_scores(ft, fv)
    flux = float(ft.mean())
    return {
        "blocks": n,
        "chi2": chi2,
        "chi2_p": float(stats.chi2.sf(chi2, n)),
        "max_score": float(np.abs(score).max()),
        "bonferroni": float(stats.norm.isf(ALPHA / (2 * n))),
        "flux_ratio": float(fv.mean() / flux),
        "flux_relative_difference": float(flux_difference / flux),
        "flux_relative_sigma": float(flux_sigma / flux),
        "flux_score": float(flux_score),
        "glow_pixels": int(glow.sum()),
    }


# --------------------------------------------------------------------------
# fast checks of the Mitsuba scene: pixel footprint, beam profile, units
# --------------------------------------------------------------------------


@pytest.mark.parametrize("travel, entry", [((1.0, 0.0), None), ((0.6, -0.8), (3.25, 9.5))])
def test_sensor_pixels_cover_the_tracer_pixel_footprints(travel, entry):
    # A ray through film point ((j + 0.5) / cols, (i + 0.5) / rows) must start
    # above the centre of tracer pixel (row i, column j): the point whose image
    # coordinates are (x = j, y = i) (renderer.slab_scene's convention).
    mi = _mitsuba_or_skip()
    scene = SlabScene(ior=1.0, beam_radius_mm=0.5, pixel_pitch_mm=0.5, image_shape=(6, 10),
                      entry_px=entry, travel_direction_px=travel)
    loaded = mi.load_dict(volpath_scene_dict(scene, Medium(1.0, 0.05, "iso"), mi=mi))
    sensor = loaded.sensors()[0]
    rows, cols = scene.image_shape
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    film = mi.Point2f(((j + 0.5) / cols).ravel(), ((i + 0.5) / rows).ravel())
    ray, _ = sensor.sample_ray(0.0, 0.5, film, mi.Point2f(0.5, 0.5))
    x, y = np.asarray(ray.o.x), np.asarray(ray.o.y)
    tx, ty = scene.travel_direction_px
    ex, ey = scene.entry_px
    u = ex + (x * tx - y * ty) / scene.pixel_pitch_mm
    v = ey + (x * ty + y * tx) / scene.pixel_pitch_mm
    np.testing.assert_allclose(u, j.ravel(), atol=1e-4)
    np.testing.assert_allclose(v, i.ravel(), atol=1e-4)
    np.testing.assert_allclose(np.asarray(ray.d.z), -1.0, atol=1e-6)
    assert np.all(np.asarray(ray.o.z) > 0.0)


@pytest.mark.parametrize("incidence_deg, beam_radius_mm", [(45.0, 0.5), (0.0, 1.0), (70.0, 0.1)])
def test_spot_irradiance_is_the_tracer_gaussian_beam(incidence_deg, beam_radius_mm):
    # On the top face the tracer's beam has irradiance
    # P 2 / (pi w^2 / cos i) exp(-2 ((x cos i)^2 + y^2) / w^2) per unit power P.
    # The spot's, from its own sample_direction, must be that Gaussian within
    # 1 % of the peak (bilinear texture, 0.1 degree divergence), and its power
    # (the unit divisor of the volpath image) the analytic one within 1e-4.
    import drjit as dr

    mi = _mitsuba_or_skip()
    scene = SlabScene(ior=1.0, incidence_deg=incidence_deg, beam_radius_mm=beam_radius_mm)
    settings = VolpathSettings()
    loaded = mi.load_dict(volpath_scene_dict(scene, Medium(1.0, 0.05, "iso"), settings, mi=mi))
    emitter = loaded.emitters()[0]
    spot = spot_geometry(scene, settings)
    from renderer.mitsuba_slab import _beam_power_w

    power = _beam_power_w(mi, emitter, scene, spot, 2048)
    analytic = (math.pi * beam_radius_mm**2 / (2.0 * spot.distance_mm**2)
                * (1.0 - math.exp(-2.0 * settings.truncation_radii**2)))
    assert power == pytest.approx(analytic, rel=1e-4)
    cos_i = math.cos(math.radians(incidence_deg))
    rng = np.random.default_rng(3)
    x = rng.uniform(-2.5, 2.5, 4000) * beam_radius_mm / cos_i
    y = rng.uniform(-2.5, 2.5, 4000) * beam_radius_mm
    it = dr.zeros(mi.Interaction3f, x.size)
    it.p = mi.Point3f(mi.Float(x.astype(np.float32)), mi.Float(y.astype(np.float32)), 0.0)
    ds, spec = emitter.sample_direction(it, mi.Point2f(0.5, 0.5))
    irradiance = np.asarray(spec).ravel() * np.abs(np.asarray(ds.d.z)) / power
    peak = 2.0 * cos_i / (math.pi * beam_radius_mm**2)
    expected = peak * np.exp(-2.0 * ((x * cos_i) ** 2 + y**2) / beam_radius_mm**2)
    np.testing.assert_allclose(irradiance, expected, rtol=0.0, atol=0.01 * peak)


def test_volpath_render_round_trips_through_json():
    _mitsuba_or_skip()
    from renderer.mitsuba_slab import VolpathRender

    scene = SlabScene(ior=1.0, beam_radius_mm=1.0, pixel_pitch_mm=1.0, image_shape=(8, 8))
    result = render_volpath(scene, Medium(1.0, 0.05, "hg:0.5"), VolpathSettings(spp=8, batches=2, seed=3))
    assert result.radiance.shape == (8, 8) and result.batch_radiance.shape == (2, 8, 8)
    assert np.all(np.isfinite(result.radiance)) and result.radiance.max() > 0.0
    again = VolpathRender.from_json(result.to_json())
    np.testing.assert_array_equal(again.radiance, result.radiance)
    assert again.to_json() == result.to_json()
    assert SlabScene.from_dict(again.scene) == scene


def test_volpath_refuses_what_it_cannot_render():
    with pytest.raises(ValueError, match="`ior`"):
        render_volpath(SlabScene(ior=1.5), Medium(1.0, 0.05, "iso"))
    with pytest.raises(ValueError, match="`beam_radius_mm`"):
        render_volpath(SlabScene(ior=1.0, beam_radius_mm=0.0), Medium(1.0, 0.05, "iso"))
    with pytest.raises(ValueError, match="`spp`"):
        VolpathSettings(spp=100, batches=16)


# --------------------------------------------------------------------------
# the comparison
# --------------------------------------------------------------------------

#: (phase, thickness_mm, incidence_deg, volpath spp at the reduced size): a thick
#: slab (the tracer's depth cut-off active) and a thin one (its bottom face a real
#: face); HG, vMF and, in the full run, a two-lobe mixture (Mitsuba ``blendphase``).
#: The vMF case gets twice the samples: volpath's error there is twice HG's.
CASES = [("hg:0.5", 40.0, 45.0, 4096), ("vmf:5", 5.0, 30.0, 8192)]
if FULL:
    CASES.append(("0.8*vmf:5+0.2*hg:-0.3", 40.0, 60.0, 4096))

#: Tracer photons over all replicas (its error is a few times below volpath's).
PHOTONS = 2_097_152 if FULL else 262_144
#: volpath samples per pixel = the case's reduced count times this.
SPP_SCALE = 8 if FULL else 1


def _replicas(scene, medium, spp, seed):
    tracer = np.stack([
        render_slab(scene, medium, TracerSettings(photons=PHOTONS // REPLICAS, batches=2,
                                                  seed=seed * 1000 + k)).radiance
        for k in range(REPLICAS)])
    volpath = render_volpath(scene, medium, VolpathSettings(spp=spp, batches=REPLICAS, seed=seed))
    return tracer, volpath


@pytest.mark.slow
@pytest.mark.parametrize("phase, thickness_mm, incidence_deg, spp", CASES)
def test_tracer_image_matches_volpath(phase, thickness_mm, incidence_deg, spp):
    _mitsuba_or_skip()
    scene = SlabScene(thickness_mm=thickness_mm, ior=1.0, incidence_deg=incidence_deg,
                      beam_radius_mm=1.0, pixel_pitch_mm=0.5, image_shape=(32, 32))
    medium = Medium(1.0, 0.05, phase)
    tracer, volpath = _replicas(scene, medium, spp * SPP_SCALE, seed=17)
    result = compare(tracer, volpath.batch_radiance)
    print(f"{phase} T={thickness_mm} inc={incidence_deg}: {result}")
    assert result["blocks"] >= 10
    assert result["chi2_p"] > ALPHA, result
    assert result["max_score"] < result["bonferroni"], result
    assert result["flux_relative_sigma"] < FLUX_BOUND / 3.0, result
    assert abs(result["flux_score"]) < stats.norm.isf(ALPHA / 2.0), result
    assert abs(result["flux_relative_difference"]) < FLUX_BOUND, result
