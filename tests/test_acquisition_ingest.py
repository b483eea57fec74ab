"""RAW and posterised ingest: round trips through real DNG files, and bad input."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from acquisition.dng import write_cfa_dng
from acquisition.load import load_measurement
from acquisition.measurement import AcquisitionError, Measurement
from acquisition.registration import Registration
from acquisition.contour_report import measure_contours
from acquisition.sidecar import SidecarError
from acquisition.synthetic import SensorModel, write_synthetic_acquisition
from renderer.phase import parse_phase
from renderer.slab_scene import Medium, SlabScene
from renderer.slab_tracer import TracerSettings, render_slab

ENTRY = (61.3, 70.6)
ANGLE_DEG = 25.0
DIRECTION = (math.cos(math.radians(ANGLE_DEG)), math.sin(math.radians(ANGLE_DEG)))
SCENE = SlabScene(image_shape=(128, 128), pixel_pitch_mm=0.1, entry_px=ENTRY, travel_direction_px=DIRECTION)
MEDIUM = Medium(0.99, 0.01, parse_phase("hg:0.5"))


@pytest.fixture(scope="module")
def smooth_render():
    """A render with its Monte Carlo noise smoothed away, so the sensor noise is all there is."""
    render = render_slab(SCENE, MEDIUM, TracerSettings(photons=300_000, seed=21))
    render.radiance = ndimage.gaussian_filter(render.radiance, 1.0)
    return render


@pytest.fixture(scope="module")
def acquisition(tmp_path_factory, smooth_render):
    path = tmp_path_factory.mktemp("acq") / "photo.dng"
    acq = write_synthetic_acquisition(path, SCENE, MEDIUM, render=smooth_render, seed=3,
                                      include_entry_px=False)
    # the sidecar must not give the direction either: measure both
    sidecar = json.loads(path.with_suffix(".json").read_text())
    sidecar["laser"].pop("travel_direction_px", None)
    path.with_suffix(".json").write_text(json.dumps(sidecar))
    return acq, path


def test_raw_round_trip_recovers_the_geometry(acquisition):
    _, path = acquisition
    m = load_measurement(path)
    assert m.kind == "raw" and m.pixel_pitch_mm == pytest.approx(0.2)
    entry_photo = np.array(m.registration.entry_px) * m.grid_scale + m.grid_offset
    assert np.hypot(*(entry_photo - ENTRY)) < 0.5  # photo pixels (issue 4)
    got = math.degrees(math.atan2(m.registration.travel_direction_px[1], m.registration.travel_direction_px[0]))
    assert abs(got - ANGLE_DEG) < 2.0


def test_raw_signal_is_proportional_to_the_render_within_the_noise(acquisition, smooth_render):
    acq, path = acquisition
    m = load_measurement(path)
    sensor = acq.sensor
    exposure = acq.metadata["exposure_e_mm2_sr"]
    cells = smooth_render.radiance.reshape(64, 2, 64, 2).mean(axis=(1, 3))
    use = m.valid & (cells > 0.05 * cells.max())
    ratio = m.signal[use] / cells[use]
    scale = np.median(ratio)
    # green-equivalent DN per unit radiance = gain * exposure (green response 1 at 532 nm)
    assert scale == pytest.approx(sensor.gain_dn_per_electron * exposure, rel=0.02)
    z = (m.signal[use] - scale * cells[use]) / np.sqrt(m.variance[use])
    assert abs(np.mean(z)) < 0.2 and np.mean(z**2) < 2.0


@pytest.mark.parametrize("seed", [21, 22])
def test_noise_model_recovers_the_sensor(tmp_path, seed):
    # The read-noise term b is the intercept of variance against signal: it needs dark patches.
    # SCENE's 12.8 mm field is nearly all glow, which left b to extrapolation (it swung from 0 to
    # 15 DN^2 with the render seed); a 38 mm field, like a real photo's, has the background.
    # The render's own texture is noise the photo's model sees too: at 600k photons, with the
    # tracer's direction MIS (less correlated between neighbours), b came out 3.9-4.6 DN^2 and a
    # 0.47-0.48 (without it 2.3-3.1 and 0.50); at 2.4M 2.25-2.27 and 0.50.
    scene = SlabScene(image_shape=(256, 256), pixel_pitch_mm=0.15, travel_direction_px=DIRECTION)
    render = render_slab(scene, MEDIUM, TracerSettings(photons=2_400_000, seed=seed))
    render.radiance = ndimage.gaussian_filter(render.radiance, 1.0)
    path = tmp_path / "photo.dng"
    acq = write_synthetic_acquisition(path, scene, MEDIUM, render=render, seed=3, include_entry_px=False)
    m = load_measurement(path)
    gain = acq.sensor.gain_dn_per_electron
    read_dn2 = (gain * acq.sensor.read_noise_electrons) ** 2
    assert m.noise_model["a"] == pytest.approx(gain, rel=0.15)
    assert m.noise_model["b"] == pytest.approx(read_dn2, rel=0.5)


def test_measurement_round_trips_through_npz(acquisition, tmp_path):
    _, path = acquisition
    m = load_measurement(path)
    again = Measurement.load(m.save(tmp_path / "m.npz"))
    np.testing.assert_array_equal(again.signal, m.signal)
    assert again.registration == m.registration and again.sidecar == m.sidecar


def test_saturated_photosites_are_masked_and_reported(tmp_path, smooth_render):
    path = tmp_path / "bright.dng"
    full_scale = SensorModel().full_scale_electrons
    acq = write_synthetic_acquisition(path, SCENE, MEDIUM, render=smooth_render, seed=4,
                                      exposure_e_mm2_sr=3 * full_scale / smooth_render.radiance.max())
    m = load_measurement(path)
    assert acq.saturated_fraction > 0
    assert m.saturation_fraction > 0 and not m.valid.all()
    cfa = acq.cfa.reshape(64, 2, 64, 2)
    saturated_cells = (cfa >= acq.sensor.white_level_dn).any(axis=(1, 3))
    assert not np.any(m.valid & saturated_cells)


def test_all_saturated_glow_is_rejected(tmp_path, smooth_render):
    path = tmp_path / "blown.dng"
    full_scale = SensorModel().full_scale_electrons
    write_synthetic_acquisition(path, SCENE, MEDIUM, render=smooth_render, seed=4,
                                exposure_e_mm2_sr=200 * full_scale / smooth_render.radiance.max())
    with pytest.raises(AcquisitionError, match="saturated; lower the exposure"):
        load_measurement(path)


def test_hot_pixel_is_masked(tmp_path, acquisition):
    acq, path = acquisition
    cfa = acq.cfa.copy()
    cfa[5, 7] = 9000  # a dark corner photosite, hot
    hot = tmp_path / "photo.dng"
    write_cfa_dng(hot, cfa, acq.sensor.black_level_dn, acq.sensor.white_level_dn)
    shutil.copy(path.with_suffix(".json"), hot.with_suffix(".json"))
    m = load_measurement(hot)
    assert not m.valid[2, 3]
    assert m.valid[10:20, 10:20].all()


def _copy_sidecar(src, dst):
    shutil.copy(src.with_suffix(".json"), dst.with_suffix(".json"))


def test_not_an_image_is_a_clear_error(tmp_path, acquisition):
    _, path = acquisition
    bad = tmp_path / "photo.dng"
    bad.write_text("this is not a photograph\n")
    _copy_sidecar(path, bad)
    with pytest.raises(AcquisitionError, match="photo.dng: .*(not a RAW|corrupt)"):
        load_measurement(bad)


def test_truncated_dng_is_a_clear_error(tmp_path, acquisition):
    _, path = acquisition
    bad = tmp_path / "photo.dng"
    bad.write_bytes(path.read_bytes()[:4000])
    _copy_sidecar(path, bad)
    with pytest.raises(AcquisitionError, match="photo.dng: "):
        load_measurement(bad)


def test_dark_image_has_no_glow(tmp_path, acquisition):
    acq, path = acquisition
    rng = np.random.default_rng(0)
    cfa = (acq.sensor.black_level_dn + rng.normal(0, 1.5, acq.cfa.shape)).round().astype(np.uint16)
    dark = tmp_path / "photo.dng"
    write_cfa_dng(dark, cfa, acq.sensor.black_level_dn, acq.sensor.white_level_dn)
    _copy_sidecar(path, dark)
    with pytest.raises(AcquisitionError, match="no laser glow"):
        load_measurement(dark)


def test_glow_cut_by_the_border_is_rejected(tmp_path):
    scene = SlabScene(image_shape=(64, 64), pixel_pitch_mm=0.1, entry_px=(3.0, 32.0))
    path = tmp_path / "edge.dng"
    write_synthetic_acquisition(path, scene, MEDIUM, TracerSettings(photons=60_000, seed=5), seed=1,
                                include_entry_px=True)
    m = load_measurement(path)
    with pytest.raises(AcquisitionError, match="cut by the image border"):
        measure_contours(m)


def test_bad_sidecar_is_rejected(tmp_path, acquisition):
    _, path = acquisition
    bad = tmp_path / "photo.dng"
    shutil.copy(path, bad)
    sidecar = json.loads(path.with_suffix(".json").read_text())
    sidecar["slab"]["ior"] = 0.8
    bad.with_suffix(".json").write_text(json.dumps(sidecar))
    with pytest.raises(SidecarError, match="slab.ior"):
        load_measurement(bad)


def test_posterised_png_round_trip(acquisition):
    _, path = acquisition
    m = load_measurement(path.with_suffix(".png"))
    assert m.kind == "posterised" and m.levels == 8
    assert m.band.min() == 0 and m.band.max() == 7
    got = math.degrees(math.atan2(m.registration.travel_direction_px[1], m.registration.travel_direction_px[0]))
    assert abs(got - ANGLE_DEG) < 2.0
    report = measure_contours(m)
    assert len(report.contours) >= 5


def test_posterised_image_with_one_level_is_rejected(tmp_path, acquisition):
    import cv2

    _, path = acquisition
    flat = tmp_path / "photo.png"
    cv2.imwrite(str(flat), np.full((64, 64), 128, np.uint8))
    _copy_sidecar(path, flat)
    with pytest.raises(AcquisitionError, match="single grey level"):
        load_measurement(flat)


def test_jpeg_posterised_levels_survive_compression(tmp_path, acquisition):
    import cv2

    _, path = acquisition
    grey = cv2.imread(str(path.with_suffix(".png")), cv2.IMREAD_UNCHANGED)
    jpeg = tmp_path / "photo.jpg"
    cv2.imwrite(str(jpeg), grey, [cv2.IMWRITE_JPEG_QUALITY, 90])
    _copy_sidecar(path, jpeg)
    m = load_measurement(jpeg)
    assert m.levels == 8
    png = load_measurement(path.with_suffix(".png"))
    assert np.mean(m.band == png.band) > 0.97


def test_noise_model_is_not_fooled_by_a_sharp_glow():
    # A glow 2.5 photosites wide (a wax glow on a fine sensor) with no render noise: its curvature
    # is not noise. The earlier estimator (difference of a cell's two greens, 3x3 mean removed)
    # made the gain 0.5 into 95 here. Stderr of one estimate ~9 % (measured over seeds), so the
    # mean of three is held to 12 %; b to 25 % (stderr ~7 %).
    from acquisition.noise_model import estimate_noise_model
    from acquisition.synthetic import bayer_channels

    gain, read_e = 0.5, 3.0
    rows, cols = np.indices((256, 256))
    electrons = (25_000 * np.exp(-0.5 * ((rows - 128.3) ** 2 + (cols - 120.7) ** 2) / 2.5**2)
                 * (1 + 0.3 * np.cos(cols / 7.0)) + 40 * np.exp(-np.hypot(rows - 128, cols - 128) / 60))
    green = bayer_channels(electrons.shape) == 1
    rng = np.random.default_rng(5)
    fits = [estimate_noise_model(np.round(gain * (rng.poisson(electrons) + rng.normal(0, read_e, electrons.shape))),
                                 green, np.ones_like(green)) for _ in range(3)]
    a, b = np.mean([(f.a, f.b) for f in fits], axis=0)
    assert a == pytest.approx(gain, rel=0.12)
    assert b == pytest.approx(gain**2 * read_e**2 + 1 / 12, rel=0.25)  # + DN rounding


def _noisy_cfa(electrons, gain, read_e, prnu, seed):
    """DN above black of a sensor with shot, read and photo-response (PRNU) noise, rounded."""
    rng = np.random.default_rng(seed)
    response = 1.0 + prnu * rng.standard_normal(electrons.shape)
    return np.round(gain * (rng.poisson(electrons * response) + rng.normal(0, read_e, electrons.shape)))


def test_noise_model_recovers_a_signal_proportional_noise():
    # A 5 % photo-response non-uniformity adds (0.05 s)^2: c = 0.0025. A straight line through
    # these patches tilts (its gain came out 6-8x too high and its intercept negative, clipped).
    # Tolerances about twice the worst of 8 seeds (a 7 %, b 24 %, c 10 %).
    from acquisition.noise_model import estimate_noise_model
    from acquisition.synthetic import bayer_channels

    gain, read_e, prnu = 0.5, 3.0, 0.05
    rows, cols = np.indices((256, 256))
    electrons = 20_000 * np.exp(-np.hypot(rows - 128.0, cols - 100.0) / 20.0)
    green = bayer_channels(electrons.shape) == 1
    for seed in (1, 2, 3):
        noise = estimate_noise_model(_noisy_cfa(electrons, gain, read_e, prnu, seed), green, np.ones_like(green))
        assert noise.a == pytest.approx(gain, rel=0.15)
        assert noise.b == pytest.approx(gain**2 * read_e**2 + 1 / 12, rel=0.4)
        assert noise.c == pytest.approx(prnu**2, rel=0.2)


def test_read_noise_without_dark_patches_stays_at_the_quantisation_floor():
    # No patch darker than 4,000 e-: the intercept is not measurable and comes out 0; the variance
    # of a photosite is then never taken below the rounding's 1/12 DN^2 (it was 1e-6, weighting
    # any dark cell a million times too much).
    from acquisition.noise_model import QUANTISATION_VARIANCE_DN2, estimate_noise_model
    from acquisition.synthetic import bayer_channels

    rows, cols = np.indices((256, 256))
    electrons = 4_000 + 16_000 * np.exp(-np.hypot(rows - 128.0, cols - 100.0) / 60.0)
    green = bayer_channels(electrons.shape) == 1
    noise = estimate_noise_model(_noisy_cfa(electrons, 0.5, 0.0, 0.05, 4), green, np.ones_like(green))
    assert noise.b == QUANTISATION_VARIANCE_DN2
    assert np.all(noise.variance(np.array([-5.0, 0.0, 1.0])) >= QUANTISATION_VARIANCE_DN2)


def test_a_dim_glows_cells_are_weighted_without_bias(tmp_path, smooth_render):
    # Exposed to 1,000 e- at its peak, the dimmest cells have a few DN. Weighted by a variance from
    # their own noisy values, the low ones weighed most: the dimmest cells' inverse-variance mean
    # was 12 standard errors below the truth. From the neighbours' level (raw_ingest.neighbour_level)
    # it is within the noise: over three sensor seeds the mean z is held to 2.5 / sqrt(3) x ~1.4.
    exposure = 1000.0 / smooth_render.radiance.max()
    cells = smooth_render.radiance.reshape(64, 2, 64, 2).mean(axis=(1, 3))
    z = []
    for seed in (3, 4, 5):
        acq = write_synthetic_acquisition(tmp_path / "dim.dng", SCENE, MEDIUM, render=smooth_render, seed=seed,
                                          exposure_e_mm2_sr=exposure)
        truth = cells * acq.sensor.gain_dn_per_electron * exposure
        m = load_measurement(tmp_path / "dim.dng")
        dim = m.valid & (truth < 0.1 * truth.max())
        w = 1.0 / m.variance[dim]
        z.append(np.sum(w * (m.signal[dim] - truth[dim])) / math.sqrt(np.sum(w)))
    assert abs(np.mean(z)) < 2.0


SAMPLES = Path(__file__).resolve().parents[1] / "samples"


def _without_entry(tmp_path, name):
    """The sample ``name`` with its sidecar's ``camera.entry_px`` removed (the glow registers itself)."""
    shutil.copy(SAMPLES / f"{name}.dng", tmp_path / f"{name}.dng")
    sidecar = json.loads((SAMPLES / f"{name}.json").read_text())
    sidecar["camera"].pop("entry_px", None)
    (tmp_path / f"{name}.json").write_text(json.dumps(sidecar))
    return tmp_path / f"{name}.dng"


@pytest.mark.parametrize("name", ["soap_hg_no_entry", "wax_hg", "wax_mix"])
def test_a_saturated_laser_spot_is_registered_to_half_a_pixel(tmp_path, name):
    # Each sample's laser spot is clipped from the entry point to 7-8 px ahead, hiding the edge
    # that marks the entry. On the photosites, with the clipped ones as censored data, the errors
    # measured are 0.23 (soap hg:0.5), 0.04 (wax hg:0.9) and 0.18 px (wax vMF+HG); fitted on the
    # 2x2 cells with the clipped ones left out they were 1.05, 2.80 and 1.09 px. Bar: issue 4's
    # 0.5 photo px, and the stated uncertainty must not be below the error.
    m = load_measurement(_without_entry(tmp_path, name))
    truth = json.loads((SAMPLES / f"{name}.truth.json").read_text())
    assert truth["saturated_fraction"] > 0  # the case this test is about
    entry_photo = np.array(m.registration.entry_px) * m.grid_scale + m.grid_offset
    error = float(np.hypot(*(entry_photo - truth["scene"]["entry_px"])))
    assert error < 0.5
    assert m.registration.entry_uncertainty_px * m.grid_scale > error


def test_a_registration_moves_to_a_coarser_grid_and_back():
    reg = Registration((64.0, 95.5), 0.4, (0.6, 0.8), 0.3, "image")
    cells = reg.to_grid(2.0, 0.5)
    assert cells.entry_px == pytest.approx((31.75, 47.5)) and cells.entry_uncertainty_px == pytest.approx(0.2)
    back = cells.to_grid(0.5, -0.25)
    assert back.entry_px == pytest.approx(reg.entry_px) and back.entry_uncertainty_px == pytest.approx(0.4)
    assert back.travel_direction_px == reg.travel_direction_px


@pytest.mark.parametrize("width,length", [(0.3, 0.5), (1.0, 4.0), (0.05, 0.05), (3.0, 0.2)])
def test_the_edge_model_is_its_pixel_average(width, length):
    # _emg_pixel (the closed form through the EMG's integral) against adaptive quadrature of _emg
    # over each pixel; the quadrature's own error is ~1e-12 of the amplitude
    from scipy import integrate

    from acquisition.registration import _emg, _emg_pixel

    x = np.linspace(-4.0, 6.0, 21)
    got = _emg_pixel(x, 2.0, 0.2, width, length)
    want = [integrate.quad(lambda z: float(_emg(np.array([z]), 2.0, 0.2, width, length)[0]), a - 0.5, a + 0.5,
                           points=[0.2], epsabs=1e-13)[0] for a in x]
    assert got == pytest.approx(want, abs=1e-9)
