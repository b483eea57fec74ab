"""The tracer's variance reduction changes the noise, never the answer.

The default ``TracerSettings`` trace with importance roulette, the
expected-value track estimator, roulette on small deposits, photons
regenerated per SIMD lane and multiple importance sampling of the direction
after a scattering vertex. ``PLAIN`` switches all five off (the tracer as it
was before them: one photon per lane, realised-flight track estimator, weight
roulette only). Each test renders one scene both ways from independent seeds
and compares them within their own standard errors.

The image comparison is a block chi-square: the scene's pixels are coarse
(each one a block of the product's 0.1 mm pixels), so each block's standard
error comes straight from the tracer's batches. With 16 batches a block's
difference over its combined standard error is roughly Student-t with 15
degrees of freedom (E[z^2] = 15/13, Var[z^2] = 3.4), so the mean of z^2 over
M blocks is tested against 15/13 + 4 sqrt(3.4 / M) (about 4 standard
deviations) and against a lower bound of 0.5 (standard errors not grossly
overstated). Neighbouring blocks share photons, so their z-scores are
correlated and their mean says little about a common shift (two plain
renders of the soap scene differ by a mean z of -0.16 over 256 blocks); a
common shift is tested on the glow's total instead, whose standard error is
exact: a scene of one 8 mm pixel over the entry point.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.phase import parse_phase
from renderer.slab_scene import Medium, SlabScene
from renderer.slab_tracer import TracerSettings, render_slab

#: The tracer without its variance reduction.
PLAIN = {"estimator": "track", "importance_floor": 0.0, "deposit_floor": 0.0, "lane_photons": 1,
         "direction_mis": False}

CASES = {
    # soap in the product's 40 mm slab: optically semi-infinite, ~290 events
    # a photon without importance roulette
    "soap-40mm": (SlabScene(image_shape=(16, 16), pixel_pitch_mm=0.6),
                  Medium(0.99, 0.01, parse_phase("hg:0.5")), 120_000, 240_003),
    # a thin slab with a forward lobe: both faces and total internal reflection
    "vmf-mixture-3mm": (SlabScene(thickness_mm=3.0, image_shape=(16, 16), pixel_pitch_mm=0.4,
                                  beam_radius_mm=0.5),
                        Medium(1.96, 0.04, parse_phase("0.9*vmf:25+0.1*hg:-0.3")), 100_000, 200_003),
}


def _chi_square_bound(blocks: int) -> float:
    return 15.0 / 13.0 + 4.0 * math.sqrt(3.4 / blocks)


@pytest.mark.parametrize("case", sorted(CASES))
def test_variance_reduction_gives_the_plain_image_and_tallies(case):
    scene, medium, plain_photons, photons = CASES[case]
    plain = render_slab(scene, medium, TracerSettings(photons=plain_photons, seed=21, **PLAIN))
    fast = render_slab(scene, medium, TracerSettings(photons=photons, seed=22))
    assert fast.culled > 0 and plain.culled == 0
    glow = plain.radiance > 0.01 * plain.radiance.max()
    z = (fast.radiance - plain.radiance)[glow] / np.hypot(fast.stderr, plain.stderr)[glow]
    assert glow.sum() >= 30
    print(f"{case}: {glow.sum()} blocks, mean z^2 {np.mean(z**2):.3f} "
          f"(bound {_chi_square_bound(glow.sum()):.3f}), mean z {np.mean(z):+.3f}")
    assert 0.5 < np.mean(z**2) < _chi_square_bound(glow.sum())
    # the energy tallies: both balance, and the escapes agree within 4.5 sigma
    for result in (plain, fast):
        assert result.energy_total == pytest.approx(1.0, abs=1e-5)
    for name in ("reflectance", "transmittance"):
        diff = getattr(fast, name) - getattr(plain, name)
        sigma = math.hypot(getattr(fast, f"{name}_stderr"), getattr(plain, f"{name}_stderr"))
        if getattr(plain, name) > 1e-3:
            assert abs(diff) < 4.5 * sigma, name
    # absorbed + lost + roulette: what did not escape, the same in expectation
    rest_fast = fast.absorbed + fast.lost + fast.roulette
    rest_plain = plain.absorbed + plain.lost + plain.roulette
    sigma_rest = math.hypot(fast.reflectance_stderr + fast.transmittance_stderr,
                            plain.reflectance_stderr + plain.transmittance_stderr)
    assert abs(rest_fast - rest_plain) < 4.5 * sigma_rest


GLOW_SCENE = SlabScene(image_shape=(1, 1), pixel_pitch_mm=8.0)
GLOW_MEDIUM = Medium(0.99, 0.01, parse_phase("hg:0.5"))


@pytest.fixture(scope="module")
def plain_glow_total():
    return render_slab(GLOW_SCENE, GLOW_MEDIUM, TracerSettings(photons=100_000, seed=31, **PLAIN))


#: One variance-reduction technique at a time, switched on in ``PLAIN``.
TECHNIQUES = {"importance": {"importance_floor": 0.5},
              "expected": {"estimator": "expected", "direction_mis": False},
              "direction-mis": {"estimator": "expected", "direction_mis": True},
              "deposit": {"deposit_floor": 0.2}, "lanes": {"lane_photons": 16}}


@pytest.mark.parametrize("change", [*TECHNIQUES.values(), None], ids=[*TECHNIQUES, "defaults"])
def test_variance_reduction_keeps_the_glow_total(plain_glow_total, change):
    # One pixel of 8 mm over the entry point: its value is the radiance
    # averaged over the glow, and its standard error (from the batches) is
    # exact, correlations between the product's pixels included. Each
    # technique alone and all of them (the defaults) against the plain tracer.
    plain = plain_glow_total
    settings = {**PLAIN, **change} if change is not None else {}
    fast = render_slab(GLOW_SCENE, GLOW_MEDIUM, TracerSettings(photons=100_000, seed=32, **settings))
    diff = float(fast.radiance[0, 0] - plain.radiance[0, 0])
    sigma = float(math.hypot(fast.stderr[0, 0], plain.stderr[0, 0]))
    print(f"{change}: glow mean radiance {fast.radiance[0, 0]:.6g} vs {plain.radiance[0, 0]:.6g}, "
          f"sigma {sigma / plain.radiance[0, 0]:.2%}, z = {diff / sigma:+.2f}")
    assert abs(diff) < 4.0 * sigma
    assert sigma < 0.01 * plain.radiance[0, 0]  # a 1 % comparison, not a vacuous one


def test_each_technique_alone_is_unbiased():
    # The switches one at a time against the plain tracer (same scene,
    # a 3 mm slab so that the plain runs stay short).
    scene = SlabScene(thickness_mm=3.0, image_shape=(12, 12), pixel_pitch_mm=0.5)
    medium = Medium(0.99, 0.01, parse_phase("hg:0.5"))
    plain = render_slab(scene, medium, TracerSettings(photons=100_000, seed=41, **PLAIN))
    glow = plain.radiance > 0.01 * plain.radiance.max()
    for i, change in enumerate(TECHNIQUES.values()):
        settings = TracerSettings(photons=100_001, seed=42 + i, **{**PLAIN, **change})
        other = render_slab(scene, medium, settings)
        z = (other.radiance - plain.radiance)[glow] / np.hypot(other.stderr, plain.stderr)[glow]
        assert 0.5 < np.mean(z**2) < _chi_square_bound(glow.sum()), change
        assert other.energy_total == pytest.approx(1.0, abs=1e-5), change


@pytest.mark.parametrize("phase,most", [("hg:0.9", 0.6), ("vmf:25", 0.8)])
def test_direction_mis_keeps_a_sharp_lobes_image_and_cuts_its_pixel_variance(phase, most):
    # A sharp forward lobe (p(d . z) up to 190x isotropic for hg:0.9, 50x for vmf:25) is where
    # the walk's own direction sampling spikes; the balance heuristic bounds each deposit by
    # min(p_in, p_z). The wax slab at 0.3 mm pixels, with and without, from independent seeds:
    # the same image (block chi-square), and at equal photons a median pixel variance at most
    # ``most`` x (measured 0.40 and 0.58 here; 0.3-0.4x on the bundled wax samples' 192 x 192
    # images, where the time per photon grows 1.2x: ``benchmarks/results/slab_tracer.md``).
    scene = SlabScene(image_shape=(32, 32), pixel_pitch_mm=0.3)
    medium = Medium(1.96, 0.04, parse_phase(phase))
    off = render_slab(scene, medium, TracerSettings(photons=200_000, seed=51, direction_mis=False))
    on = render_slab(scene, medium, TracerSettings(photons=200_000, seed=52))
    glow = off.radiance > 0.01 * off.radiance.max()
    z = (on.radiance - off.radiance)[glow] / np.hypot(on.stderr, off.stderr)[glow]
    ratio = float(np.median((on.stderr[glow] / off.stderr[glow]) ** 2))
    print(f"{phase}: {glow.sum()} pixels, mean z^2 {np.mean(z**2):.3f}, median variance ratio {ratio:.2f}")
    assert glow.sum() >= 300
    assert 0.5 < np.mean(z**2) < _chi_square_bound(glow.sum())
    assert ratio < most


@pytest.mark.parametrize("phase", ["vmf:60", "vmf:100"])
def test_direction_mis_keeps_a_lobe_whose_far_side_underflows(phase):
    # vMF lobes of kappa > ~44 underflow to 0 in float32 on their far side: the second strategy's
    # direction then has p_in = 0, which must weigh 0 (the walk could not have drawn it), not 1
    # as the walk's own flights that did not start at a vertex do; it once made the image 1.7e5x
    # too bright at kappa 60. A dim, spiky glow (transport mean free path ~60 mm): the glow's
    # total over one 8 mm pixel, whose standard error is exact, within 4 sigma.
    medium = Medium(0.99, 0.01, parse_phase(phase))
    off = render_slab(GLOW_SCENE, medium, TracerSettings(photons=400_000, seed=61, direction_mis=False))
    on = render_slab(GLOW_SCENE, medium, TracerSettings(photons=400_000, seed=62))
    diff = float(on.radiance[0, 0] - off.radiance[0, 0])
    sigma = float(math.hypot(on.stderr[0, 0], off.stderr[0, 0]))
    print(f"{phase}: {on.radiance[0, 0]:.4g} vs {off.radiance[0, 0]:.4g}, z = {diff / sigma:+.2f}")
    assert sigma > 0.0 and abs(diff) < 4.0 * sigma


def test_importance_roulette_reports_what_it_skipped():
    scene = SlabScene(image_shape=(16, 16), pixel_pitch_mm=0.5)
    medium = Medium(0.99, 0.01, parse_phase("hg:0.5"))
    fast = render_slab(scene, medium, TracerSettings(photons=20_000, seed=5))
    lines = [s for s in fast.skipped if "importance roulette" in s]
    assert len(lines) == 1
    assert f"{fast.culled:,} of 20,000 photons" in lines[0]
    assert 0 < fast.culled <= fast.photons
    assert any("deposits" in s and "roulette" in s for s in fast.skipped)
    # events: far fewer than without it, at equal photons
    plain = render_slab(scene, medium, TracerSettings(photons=20_000, seed=5, importance_floor=0.0))
    assert plain.culled == 0 and not any("importance roulette" in s for s in plain.skipped)
    assert fast.events < 0.5 * plain.events
    # energy-only renders have no image to be important to: no importance roulette
    tallies = render_slab(scene, medium, TracerSettings(photons=20_000, seed=5, image=False))
    assert tallies.culled == 0 and not any("importance roulette" in s for s in tallies.skipped)
    # and the count survives the JSON round trip
    from renderer.slab_tracer import SlabRender

    assert SlabRender.from_json(fast.to_json()).culled == fast.culled


def test_lane_loop_counts_every_photon_once():
    # Photon counts that do not divide into lanes or batches, and a chunk
    # smaller than the photon count: the images are per-photon means, so a
    # photon lost or counted twice shows as a shift of the reflectance.
    scene = SlabScene(thickness_mm=2.0, image_shape=(4, 4), pixel_pitch_mm=1.0)
    medium = Medium(0.9, 0.1, parse_phase("iso"))
    for photons, chunk in [(1_000, 1 << 20), (50_021, 8_192), (17, 1 << 20)]:
        result = render_slab(scene, medium, TracerSettings(photons=photons, seed=3, batches=4,
                                                           chunk_photons=chunk))
        assert result.photons == photons
        assert result.energy_total == pytest.approx(1.0, abs=1e-5)
        assert np.all(np.isfinite(result.stderr)) and np.all(result.stderr >= 0.0)


@pytest.mark.parametrize("name,value", [("importance_floor", -0.1), ("importance_floor", 1.0),
                                        ("importance_radius_mm", -1.0), ("deposit_floor", 2.0),
                                        ("lane_photons", 0), ("estimator", "nee")])
def test_bad_variance_reduction_settings_name_the_parameter(name, value):
    with pytest.raises(ValueError, match=f"`{name}`"):
        TracerSettings(**{name: value})


def test_expected_estimator_on_long_rays_stays_finite_on_numpy():
    # A nearly horizontal ray deep in a thick slab runs hundreds of mean free
    # paths to a face: exp(a L) underflows there, which once made the
    # compensated expm1 return < -1 and the last point's position NaN (float64
    # on numpy; warnings are errors in the test run).
    scene = SlabScene(pixel_pitch_mm=0.3, image_shape=(32, 32))
    medium = Medium(0.99, 0.01, parse_phase("hg:0.5"))
    result = render_slab(scene, medium, TracerSettings(photons=10_000, seed=5), backend="numpy")
    assert np.all(np.isfinite(result.radiance)) and np.all(result.radiance >= 0.0)
    assert result.energy_total == pytest.approx(1.0, abs=1e-9)
