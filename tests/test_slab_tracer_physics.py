"""The laser-slab tracer against adding-doubling, energy conservation and a second estimator."""

from __future__ import annotations

import math
from dataclasses import replace

import iadpython
import numpy as np
import pytest

from adding_doubling import total_reflectance_transmittance
from renderer.phase import parse_phase
from renderer.slab_scene import Medium, SlabScene
from renderer.slab_tracer import SlabRender, TracerSettings, render_slab

from tests.slow_size import FULL

# (albedo, optical thickness b = sigma_t T with sigma_t = 1/mm, g)
AD_MEDIA_FULL = [(a, b, g) for a in (0.5, 0.9, 0.99) for b in (0.5, 2.0, 10.0) for g in (0.0, 0.5, 0.9)]
AD_MEDIA_REDUCED = [(0.5, 0.5, 0.0), (0.9, 2.0, 0.5), (0.99, 10.0, 0.9), (0.9, 10.0, 0.0)]
AD_CASES = [(a, b, g, n, inc) for (a, b, g) in (AD_MEDIA_FULL if FULL else AD_MEDIA_REDUCED)
            for n in (1.0, 1.5) for inc in (0.0, 45.0)]
#: Bonferroni-corrected two-sided 1 % z bound over the cases (two tallies each).
Z_BOUND = float(__import__("scipy").stats.norm.isf(0.005 / (2 * len(AD_CASES))))


def test_adding_doubling_helper_reproduces_iadpython_and_fresnel():
    r, t = total_reflectance_transmittance(0.9, 2.0, 0.5, 1.5, 0.0)
    ur1, ut1, _, _ = iadpython.Sample(a=0.9, b=2.0, g=0.5, n=1.5, quad_pts=48).rt()
    assert (r, t) == pytest.approx((ur1, ut1), rel=1e-12)
    r45, _ = total_reflectance_transmittance(1e-9, 50.0, 0.0, 1.5, 45.0)
    assert r45 == pytest.approx(0.0502399, abs=1e-6)  # Fresnel, unpolarised, 45 deg, n = 1.5


@pytest.mark.slow
@pytest.mark.parametrize("albedo,b,g,ior,incidence_deg", AD_CASES)
def test_total_reflectance_and_transmittance_match_adding_doubling(albedo, b, g, ior, incidence_deg):
    # Within 1 % relative (issue 3) *and* statistically consistent (|z| under
    # a Bonferroni bound). The photon count grows until 4 standard errors are
    # below 1 %: 4e5 photons to start, up to 6.4e6 (printed with -s).
    scene = SlabScene(thickness_mm=b, ior=ior, incidence_deg=incidence_deg, beam_radius_mm=0.0,
                      image_shape=(1, 1))
    medium = Medium(albedo, 1.0 - albedo, parse_phase(f"hg:{g}"))
    r_ad, t_ad = total_reflectance_transmittance(albedo, b, g, ior, incidence_deg)
    photons = 400_000
    while True:
        result = render_slab(scene, medium, TracerSettings(photons=photons, seed=7, image=False,
                                                           cutoff_tolerance=0.0))
        worst = max(result.reflectance_stderr / r_ad, result.transmittance_stderr / max(t_ad, 1e-12))
        if 4.0 * worst <= 0.01 or photons >= 6_400_000:
            break
        photons *= 4
    r_mc = result.specular + result.reflectance
    print(f"a={albedo} b={b} g={g} n={ior} inc={incidence_deg}: photons={photons} "
          f"R {r_mc:.5f} vs {r_ad:.5f}  T {result.transmittance:.5f} vs {t_ad:.5f}")
    assert abs(r_mc - r_ad) <= 0.01 * r_ad
    assert abs(r_mc - r_ad) <= Z_BOUND * result.reflectance_stderr
    if t_ad > 1e-3:
        assert abs(result.transmittance - t_ad) <= 0.01 * t_ad
        assert abs(result.transmittance - t_ad) <= Z_BOUND * result.transmittance_stderr


MEDIA = [
    Medium(0.99, 0.01, parse_phase("hg:0.5")),
    Medium(1.96, 0.04, parse_phase("0.9*vmf:25+0.1*hg:-0.3")),
    Medium(2.62, 0.0041, parse_phase("vmf:-5")),
]


@pytest.mark.parametrize("medium", MEDIA, ids=lambda m: m.phase.to_spec())
def test_energy_is_conserved(medium):
    scene = SlabScene(thickness_mm=5.0, image_shape=(32, 32), pixel_pitch_mm=0.25)
    result = render_slab(scene, medium, TracerSettings(photons=50_000, seed=1))
    assert result.energy_total == pytest.approx(1.0, abs=1e-5)
    assert abs(result.roulette) < 0.01  # zero in expectation
    assert min(result.reflectance, result.transmittance, result.absorbed) > 0.0


@pytest.mark.parametrize("backend", ["default", "numpy"])
def test_same_seed_same_image_and_a_new_seed_a_new_one(backend):
    # The random walks are identical for one seed, and so is the image, bit for bit, on every
    # backend: a multi-threaded JIT backend's threads deposit in whatever order they finish, into
    # fixed-point sums whose integer additions do not depend on it (with float32 sums two runs
    # differed by ~1e-8, which a fit's polish amplified: soap_mix, session 31). Several chunks, so
    # the chunks' sums are added too. A new seed differs at the noise level.
    backend = None if backend == "default" else backend
    scene = SlabScene(image_shape=(24, 24), pixel_pitch_mm=0.3)
    medium = MEDIA[0]
    settings = TracerSettings(photons=20_000, seed=5, chunk_photons=8_192)
    a = render_slab(scene, medium, settings, backend=backend)
    b = render_slab(scene, medium, settings, backend=backend)
    c = render_slab(scene, medium, replace(settings, seed=6), backend=backend)
    np.testing.assert_array_equal(a.radiance, b.radiance)
    np.testing.assert_array_equal(a.stderr, b.stderr)
    assert a.reflectance == b.reflectance
    assert a.events == b.events
    glow = a.radiance > 0.1 * a.radiance.max()
    assert np.median(np.abs(a.radiance - c.radiance)[glow] / a.stderr[glow]) > 0.3


def test_an_overflowed_fixed_point_image_sum_raises_rather_than_wrapping():
    # The JIT backend sums deposits as int64 (deposit x 2^32). A pixel that passes 2^63 units wraps
    # to a negative sum, and an out-of-range or NaN deposit converts to -2^63: both are named.
    from renderer.backend import dr_array_module
    from renderer.slab_tracer import IMAGE_FIXED_POINT_SCALE, _from_fixed_point

    import drjit as dr

    m = dr_array_module("llvm")
    summed = dr.zeros(m.Int64, 3)
    deposits = m.Float64([2.0 ** 30, 2.0 ** 30, 1.0, float("nan"), 0.5])
    dr.scatter_reduce(dr.ReduceOp.Add, summed, m.Int64(dr.round(deposits * IMAGE_FIXED_POINT_SCALE)),
                      m.UInt32([0, 0, 1, 2, 2]))
    with pytest.raises(OverflowError, match=r"'radiance'.*2 pixel\(s\).*chunk_photons"):
        _from_fixed_point({"radiance": summed})
    fine = dr.zeros(m.Int64, 2)
    dr.scatter_reduce(dr.ReduceOp.Add, fine, m.Int64(dr.round(m.Float64([0.25, 1.5]) * IMAGE_FIXED_POINT_SCALE)),
                      m.UInt32([0, 1]))
    np.testing.assert_array_equal(_from_fixed_point({"radiance": fine})["radiance"], [0.25, 1.5])


EXTREME_PHASES = ["hg:0.999", "hg:-0.999", "vmf:10000", "vmf:-10000", "iso", "0.5*vmf:10000+0.5*hg:-0.999"]


@pytest.mark.parametrize("sigma_t", [0.01, 1.0, 100.0])
@pytest.mark.parametrize("albedo", [0.0, 0.5, 0.9999])
def test_no_nan_or_inf_for_extreme_media(sigma_t, albedo):
    scene = SlabScene(image_shape=(16, 16), pixel_pitch_mm=0.5)
    for spec in EXTREME_PHASES:
        medium = Medium(albedo * sigma_t, (1.0 - albedo) * sigma_t, parse_phase(spec))
        result = render_slab(scene, medium, TracerSettings(photons=2_000, seed=2, max_events=20_000))
        for array in (result.radiance, result.stderr):
            assert np.all(np.isfinite(array)) and np.all(array >= 0.0)
        values = [result.reflectance, result.transmittance, result.absorbed, result.lost, result.roulette]
        assert all(math.isfinite(v) for v in values), spec
        assert result.energy_total == pytest.approx(1.0, abs=1e-4), spec


def test_next_event_image_matches_exit_tallies():
    # Second estimator: photons leaving within 10 degrees of +z. Compared on
    # 4x4-pixel blocks of the glow (each block's z-score from both estimators'
    # standard errors) plus a 3 % bound on the glow's total, which covers the
    # estimator's cone-averaging bias (the exit radiance changes by ~1 % over
    # 10 degrees).
    scene = SlabScene(image_shape=(48, 48), pixel_pitch_mm=0.25, beam_radius_mm=0.1)
    medium = Medium(0.99, 0.01, parse_phase("hg:0.5"))
    result = render_slab(scene, medium, TracerSettings(photons=400_000, seed=3, exit_cone_deg=10.0))

    def blocks(a):
        return a.reshape(12, 4, 12, 4).sum(axis=(1, 3))

    nee, exit_ = blocks(result.radiance), blocks(result.exit_radiance)
    var = blocks(result.stderr**2) + blocks(result.exit_stderr**2)  # pixels ~independent
    glow = nee > 0.05 * nee.max()
    z = (nee - exit_)[glow] / np.sqrt(var[glow])
    assert glow.sum() >= 10
    assert np.mean(z**2) < 2.0
    assert exit_[glow].sum() == pytest.approx(nee[glow].sum(), rel=0.03)


def test_track_length_and_collision_estimators_agree():
    # Two estimators of one image from independent walks: the per-pixel
    # z-scores must look like unit normals (mean square < 1.5 over the glow)
    # and the glow totals must agree within 4 combined standard errors.
    scene = SlabScene(image_shape=(32, 32), pixel_pitch_mm=0.3)
    medium = Medium(1.96, 0.04, parse_phase("0.9*vmf:25+0.1*hg:-0.3"))
    track = render_slab(scene, medium, TracerSettings(photons=200_000, seed=11, estimator="track"))
    collision = render_slab(scene, medium, TracerSettings(photons=200_000, seed=12, estimator="collision"))
    glow = collision.radiance > 0.02 * collision.radiance.max()
    z = (track.radiance - collision.radiance)[glow] / np.hypot(track.stderr, collision.stderr)[glow]
    assert np.mean(z**2) < 1.5
    total_sigma = math.sqrt((track.stderr[glow] ** 2).sum() + (collision.stderr[glow] ** 2).sum())
    assert abs(track.radiance[glow].sum() - collision.radiance[glow].sum()) < 4.0 * total_sigma
    # and the track-length image is the less noisy one at equal photons
    assert np.median(track.stderr[glow] / collision.stderr[glow]) < 0.8


def test_numpy_and_drjit_backends_agree_statistically():
    from renderer.backend import select_backend

    if select_backend().name == "numpy":
        pytest.skip("no Dr.Jit backend here")
    scene = SlabScene(thickness_mm=3.0, image_shape=(16, 16), pixel_pitch_mm=0.5)
    medium = Medium(1.96, 0.04, parse_phase("0.9*vmf:25+0.1*hg:-0.3"))
    jit = render_slab(scene, medium, TracerSettings(photons=100_000, seed=4))
    ref = render_slab(scene, medium, TracerSettings(photons=50_000, seed=4), backend="numpy")
    for name in ("reflectance", "transmittance"):
        diff = getattr(jit, name) - getattr(ref, name)
        sigma = math.hypot(getattr(jit, f"{name}_stderr"), getattr(ref, f"{name}_stderr"))
        assert abs(diff) < 4.5 * sigma, name
    glow = ref.radiance > 0.05 * ref.radiance.max()
    z = (jit.radiance - ref.radiance)[glow] / np.hypot(jit.stderr, ref.stderr)[glow]
    assert np.mean(z**2) < 2.0


def test_render_round_trips_through_json():
    scene = SlabScene(image_shape=(8, 8), pixel_pitch_mm=1.0)
    result = render_slab(scene, MEDIA[1], TracerSettings(photons=4_000, seed=9))
    again = SlabRender.from_json(result.to_json())
    np.testing.assert_array_equal(again.radiance, result.radiance)
    assert again.to_json() == result.to_json()
    assert SlabScene.from_dict(again.scene) == scene
    assert Medium.from_dict(again.medium) == MEDIA[1]
