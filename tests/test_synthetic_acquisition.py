"""Synthetic acquisitions: sensor model, DNG through rawpy, posterised PNG, sidecar, truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import rawpy

from acquisition.dng import CFA_PATTERNS, write_cfa_dng
from acquisition.sidecar import load_sidecar
from acquisition.synthetic import (
    POSTERISE_LEVELS,
    SensorError,
    SensorModel,
    acquisition_paths,
    bayer_channels,
    channel_responses,
    expose_cfa,
    exposure_for_level,
    green_signal_electrons,
    posterise_log,
    write_synthetic_acquisition,
)
from renderer.slab_scene import Medium, SlabScene
from renderer.slab_tracer import TracerSettings, render_slab

SCENE = SlabScene(pixel_pitch_mm=0.2, image_shape=(64, 72), entry_px=(26.0, 31.5))
MEDIUM = Medium(0.99, 0.01, "hg:0.5")
SETTINGS = TracerSettings(photons=100_000, seed=7)
GREYS = [0, 36, 73, 109, 146, 182, 219, 255]


def _json(path) -> dict:
    return json.loads(Path(path).read_text())


@pytest.fixture(scope="module")
def render():
    return render_slab(SCENE, MEDIUM, SETTINGS)


@pytest.fixture(scope="module")
def acquisition(render, tmp_path_factory):
    """One acquisition at the automatic exposure (a little saturation at the entry point)."""
    out = tmp_path_factory.mktemp("acq") / "photo.dng"
    return write_synthetic_acquisition(out, SCENE, MEDIUM, SETTINGS, seed=11, render=render)


@pytest.fixture(scope="module")
def overexposed(render, tmp_path_factory):
    out = tmp_path_factory.mktemp("over") / "photo"
    auto = exposure_for_level(render.radiance, SensorModel(), channel_responses(532.0))
    return write_synthetic_acquisition(out, SCENE, MEDIUM, SETTINGS, seed=12, render=render,
                                       exposure_e_mm2_sr=30 * auto, include_entry_px=False)


# -- channel responses ------------------------------------------------------------


def test_channel_responses_at_532_nm_are_the_nikon_d5100_values():
    # colour-science 0.4.7, MSDS_CAMERA_SENSITIVITIES["Nikon 5100 (NPL)"] (NPL measurement),
    # Sprague-interpolated at 532 nm: (0.117747, 0.999124, 0.149932), divided by green
    r, g, b = channel_responses(532.0)
    assert g == 1.0
    assert r == pytest.approx(0.117850, abs=2e-6) and b == pytest.approx(0.150063, abs=2e-6)
    assert channel_responses(633.0)[0] > channel_responses(633.0)[1]  # a red laser: red dominates
    with pytest.raises(SensorError, match=r"\[380, 780\] nm"):
        channel_responses(1000.0)


def test_bayer_layout_is_rggb():
    ch = bayer_channels((3, 4))
    assert ch.tolist() == [[0, 1, 0, 1], [1, 2, 1, 2], [0, 1, 0, 1]]


# -- the sensor model, without a render ------------------------------------------


def test_shot_and_read_noise_match_the_model(rng):
    sensor = SensorModel()
    radiance = np.full((200, 200), 2.0)
    cfa, expected = expose_cfa(radiance, 500.0, sensor, (0.2, 1.0, 0.1), rng)
    green = bayer_channels(cfa.shape) == 1
    assert np.all(expected[green] == 1000.0) and np.all(expected[bayer_channels(cfa.shape) == 0] == 200.0)
    electrons = (cfa[green].astype(float) - sensor.black_level_dn) / sensor.gain_dn_per_electron
    n = electrons.size
    variance = 1000.0 + sensor.read_noise_electrons**2 + 1.0 / (12 * sensor.gain_dn_per_electron**2)
    assert abs(electrons.mean() - 1000.0) < 5 * math.sqrt(variance / n)
    # sample variance of ~20000 near-normal values: relative standard error sqrt(2/n) = 1 %
    assert electrons.var(ddof=1) == pytest.approx(variance, rel=5 * math.sqrt(2 / n))


def test_read_noise_alone_sits_on_the_black_level(rng):
    sensor = SensorModel(read_noise_electrons=4.0, gain_dn_per_electron=1.0)
    cfa, _ = expose_cfa(np.zeros((100, 100)), 1e3, sensor, (1, 1, 1), rng)
    dn = cfa.astype(float)
    assert abs(dn.mean() - 512) < 5 * 4.0 / 100
    assert dn.std() == pytest.approx(math.sqrt(16 + 1 / 12), rel=0.05)


def test_noiseless_sensor_is_the_rounded_expectation():
    sensor = SensorModel(read_noise_electrons=0.0, gain_dn_per_electron=2.0, black_level_dn=100,
                         white_level_dn=4000)
    rng = np.random.default_rng(0)
    radiance = np.zeros((4, 4))
    cfa, expected = expose_cfa(radiance, 1.0, sensor, (1, 1, 1), rng)
    assert np.all(cfa == 100) and np.all(expected == 0.0)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_bad_exposures_are_rejected(bad, rng):
    with pytest.raises(SensorError, match="exposure_e_mm2_sr"):
        expose_cfa(np.ones((4, 4)), bad, SensorModel(), (1, 1, 1), rng)


@pytest.mark.parametrize("kwargs, name", [
    ({"gain_dn_per_electron": 0}, "gain_dn_per_electron"),
    ({"read_noise_electrons": -1}, "read_noise_electrons"),
    ({"black_level_dn": 15000}, "black_level_dn"),
    ({"white_level_dn": 70000}, "white_level_dn"),
    ({"black_level_dn": 1.5}, "black_level_dn"),
    ({"camera_sensitivity": "Nikon D0"}, "camera_sensitivity"),
])
def test_bad_sensor_parameters_are_named(kwargs, name):
    with pytest.raises(SensorError, match=name):
        SensorModel(**kwargs)


def test_radiance_with_nan_is_rejected(rng):
    radiance = np.ones((4, 4))
    radiance[1, 2] = math.nan
    with pytest.raises(ValueError, match="finite"):
        expose_cfa(radiance, 1.0, SensorModel(), (1, 1, 1), rng)


# -- the DNG ------------------------------------------------------------------------


def _pattern_from_rawpy(raw) -> str:
    return "".join(chr(raw.color_desc[k]) for k in raw.raw_pattern.ravel())


@pytest.mark.parametrize("pattern", sorted(CFA_PATTERNS))
@pytest.mark.parametrize("shape", [(22, 22), (37, 50)])
def test_dng_writer_round_trips_through_rawpy(tmp_path, rng, pattern, shape):
    cfa = rng.integers(0, 4096, size=shape).astype(np.uint16)
    path = write_cfa_dng(tmp_path / "x.dng", cfa, 64, 4095, cfa_pattern=pattern)
    with rawpy.imread(str(path)) as raw:
        assert np.array_equal(raw.raw_image_visible, cfa)
        assert list(raw.black_level_per_channel) == [64] * 4 and raw.white_level == 4095
        assert _pattern_from_rawpy(raw) == pattern


def test_dng_writer_rejects_what_libraw_cannot_read(tmp_path):
    with pytest.raises(ValueError, match="22 x 22"):
        write_cfa_dng(tmp_path / "x.dng", np.zeros((8, 8), np.uint16), 0, 100)
    with pytest.raises(ValueError, match="uint16"):
        write_cfa_dng(tmp_path / "x.dng", np.zeros((32, 32), np.float32), 0, 100)
    with pytest.raises(ValueError, match="black_level_dn"):
        write_cfa_dng(tmp_path / "x.dng", np.zeros((32, 32), np.uint16), 100, 100)
    with pytest.raises(ValueError, match="RGGB"):
        write_cfa_dng(tmp_path / "x.dng", np.zeros((32, 32), np.uint16), 0, 100, cfa_pattern="RGBW")


def test_acquisition_dng_reads_back_with_levels_and_pattern(acquisition):
    with rawpy.imread(acquisition.paths["dng"]) as raw:
        assert np.array_equal(raw.raw_image_visible, acquisition.cfa)
        assert raw.raw_image_visible.dtype == np.uint16
        assert list(raw.black_level_per_channel) == [512] * 4
        assert raw.white_level == 15000
        assert _pattern_from_rawpy(raw) == "RGGB" and raw.num_colors == 3
        rgb = raw.postprocess(no_auto_bright=True, output_bps=16)  # the colour tags are usable
        assert rgb.shape == (*acquisition.cfa.shape, 3)


# -- the signal is the render --------------------------------------------------------


def test_green_sites_are_proportional_to_the_render_within_the_noise_model(acquisition, render):
    sensor = acquisition.sensor
    with rawpy.imread(acquisition.paths["dng"]) as raw:
        cfa = raw.raw_image_visible.astype(float)
    measured = (cfa - sensor.black_level_dn) / sensor.gain_dn_per_electron
    predicted = acquisition.exposure_e_mm2_sr * render.radiance  # unit response: green at 532 nm
    green = bayer_channels(cfa.shape) == 1
    bright = green & (predicted > 300.0) & (predicted < 0.7 * sensor.full_scale_electrons)
    assert bright.sum() > 300
    sigma = np.sqrt(predicted + sensor.read_noise_electrons**2 + 1.0 / (12 * sensor.gain_dn_per_electron**2))
    z = (measured - predicted)[bright] / sigma[bright]
    n = z.size
    assert abs(z.mean()) < 5 / math.sqrt(n)
    assert z.std(ddof=1) == pytest.approx(1.0, abs=5 * math.sqrt(0.5 / n) + 0.02)
    ratio = measured[bright].sum() / predicted[bright].sum()
    assert ratio == pytest.approx(1.0, abs=5 * math.sqrt((sigma[bright] ** 2).sum()) / predicted[bright].sum())
    # red and blue sites record the same glow scaled by their response at 532 nm
    for channel, response in ((0, 0.11785), (2, 0.15006)):
        sites = (bayer_channels(cfa.shape) == channel) & (predicted * response > 200.0)
        expected = predicted[sites] * response
        spread = math.sqrt((expected + sensor.read_noise_electrons**2).sum())
        assert sites.sum() > 50
        assert measured[sites].sum() == pytest.approx(expected.sum(), abs=5 * spread)


def test_saturation_is_reported_and_clipped_to_exactly_the_white_level(overexposed):
    acq, sensor = overexposed, overexposed.sensor
    white = sensor.white_level_dn
    assert acq.cfa.max() == white
    at_white = acq.cfa == white
    assert acq.saturated_fraction == pytest.approx(at_white.mean()) and 0.02 < acq.saturated_fraction < 0.9
    green = bayer_channels(acq.cfa.shape) == 1
    assert acq.saturated_fraction_green == pytest.approx(at_white[green].mean())
    # every photosite whose expectation is far above full scale reads exactly white
    far_above = acq.expected_electrons > sensor.full_scale_electrons + 10 * np.sqrt(acq.expected_electrons)
    assert far_above.sum() > 20 and np.all(acq.cfa[far_above] == white)
    truth = _json(acq.paths["truth"])
    assert truth["saturated_fraction"] == acq.saturated_fraction


def test_automatic_exposure_puts_the_bright_green_sites_near_90_percent(acquisition):
    sensor, expected = acquisition.sensor, acquisition.expected_electrons
    green = bayer_channels(expected.shape) == 1
    assert np.percentile(expected[green], 99.9) == pytest.approx(0.9 * sensor.full_scale_electrons)
    assert acquisition.saturated_fraction < 0.01


# -- the posterised PNG -----------------------------------------------------------------


def test_png_has_eight_grey_levels_monotone_in_the_green_signal(acquisition):
    png = cv2.imread(acquisition.paths["png"], cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint8 and png.shape == acquisition.cfa.shape
    assert np.unique(png).tolist() == GREYS
    assert np.array_equal(png, acquisition.posterised)
    with rawpy.imread(acquisition.paths["dng"]) as raw:
        signal = green_signal_electrons(raw.raw_image_visible, acquisition.sensor)
    order = np.argsort(signal, axis=None, kind="stable")
    assert np.all(np.diff(png.ravel()[order].astype(int)) >= 0)  # monotone non-decreasing
    truth = _json(acquisition.paths["truth"])
    edges = truth["posterised"]["band_edges_electrons"]
    assert truth["posterised"]["grey_values"] == GREYS and len(edges) == POSTERISE_LEVELS
    assert edges[-1] == pytest.approx(signal.max()) and np.all(np.diff(edges) > 0)
    assert np.allclose(np.diff(np.log(edges)), np.log(edges[-1] / edges[0]) / 7)
    level = np.searchsorted(GREYS, png)
    assert np.all(signal[level == 0] < edges[0])
    for k in range(1, POSTERISE_LEVELS):
        inside = signal[level == k]
        assert np.all(inside >= edges[k - 1] * (1 - 1e-12)) and np.all(inside <= edges[k] * (1 + 1e-12))


def test_posterise_log_bands_and_errors():
    signal = np.logspace(0, 4, 1000).reshape(20, 50)
    grey, edges = posterise_log(signal, floor_electrons=10.0)
    assert edges[0] == 10.0 and edges[-1] == signal.max()
    assert np.unique(grey).tolist() == GREYS
    assert grey[signal < 10.0].max() == 0 and grey.ravel()[-1] == 255
    with pytest.raises(SensorError, match="floor"):
        posterise_log(signal, floor_electrons=1e5)
    with pytest.raises(SensorError, match="floor"):
        posterise_log(signal, floor_electrons=0.0)


def test_green_signal_interpolates_red_and_blue_sites():
    sensor = SensorModel(gain_dn_per_electron=1.0, black_level_dn=0)
    cfa = np.zeros((4, 4), np.uint16)
    green = bayer_channels(cfa.shape) == 1
    cfa[green] = np.arange(1, 9) * 10
    signal = green_signal_electrons(cfa, sensor)
    assert np.array_equal(signal[green], cfa[green].astype(float))
    # red site (2, 2): greens above (1, 2), below (3, 2), left (2, 1), right (2, 3)
    assert signal[2, 2] == (cfa[1, 2] + cfa[3, 2] + cfa[2, 1] + cfa[2, 3]) / 4.0


# -- sidecar and truth --------------------------------------------------------------------


def test_sidecar_validates_and_describes_the_scene(acquisition, overexposed):
    sidecar = load_sidecar(acquisition.paths["sidecar"])
    assert sidecar == acquisition.sidecar
    assert sidecar.to_scene(SCENE.image_shape) == SCENE
    assert sidecar.medium_coefficients == (0.99, 0.01) and sidecar.laser.wavelength_nm == 532.0
    without = load_sidecar(overexposed.paths["sidecar"])
    assert without.camera.entry_px is None and without.medium_coefficients == (0.99, 0.01)
    assert "entry_px" not in _json(overexposed.paths["sidecar"])["camera"]


def test_truth_file_holds_the_ground_truth(acquisition):
    truth = _json(acquisition.paths["truth"])
    assert truth == json.loads(json.dumps(acquisition.metadata))
    assert truth["phase"] == "hg:0.5" and truth["sigma_s_per_mm"] == 0.99
    assert truth["sigma_a_per_mm"] == 0.01 and truth["seed"] == 11
    assert truth["exposure_e_mm2_sr"] == acquisition.exposure_e_mm2_sr
    assert truth["sensor"] == SensorModel().to_dict()
    assert truth["render"]["settings"]["photons"] == 100_000 and truth["render"]["settings"]["seed"] == 7
    assert "radiance" not in truth["render"] and truth["scene"]["entry_px"] == [26.0, 31.5]
    assert truth["phase_description"]["mean_cosine"] == pytest.approx(0.5)
    noise = truth["render_relative_stderr"]
    assert 0 < noise["median_brightest_tenth"] < noise["median_lit_pixels"] < 1
    assert truth["files"] == {"dng": "photo.dng", "sidecar": "photo.json", "png": "photo.png",
                              "truth": "photo.truth.json"}


def test_paths_from_a_stem_or_a_dng_name(tmp_path):
    for given in (tmp_path / "a" / "photo", tmp_path / "a" / "photo.dng", tmp_path / "a" / "photo.DNG"):
        paths = acquisition_paths(given)
        assert paths["truth"] == tmp_path / "a" / "photo.truth.json"
        assert paths["sidecar"] == tmp_path / "a" / "photo.json"


def test_a_render_of_another_scene_is_refused(render, tmp_path):
    with pytest.raises(ValueError, match="another scene or medium"):
        write_synthetic_acquisition(tmp_path / "x", SCENE, Medium(0.99, 0.01, "hg:0.6"), render=render)


# -- reproducibility ---------------------------------------------------------------------------


def test_same_seed_same_bytes_and_another_seed_other_bytes(render, acquisition, tmp_path):
    again = write_synthetic_acquisition(tmp_path / "again", SCENE, MEDIUM, SETTINGS, seed=11, render=render)
    assert again.cfa.tobytes() == acquisition.cfa.tobytes()
    assert Path(again.paths["dng"]).read_bytes() == Path(acquisition.paths["dng"]).read_bytes()
    other = write_synthetic_acquisition(tmp_path / "other", SCENE, MEDIUM, SETTINGS, seed=12, render=render)
    assert other.cfa.tobytes() != acquisition.cfa.tobytes()


def test_whole_pipeline_is_reproducible_from_the_seeds(tmp_path):
    # the numpy backend sums deterministically (Dr.Jit's atomic adds may reorder float sums)
    scene = SlabScene(pixel_pitch_mm=0.3, image_shape=(32, 32))
    settings = TracerSettings(photons=10_000, seed=5)
    first = write_synthetic_acquisition(tmp_path / "a", scene, MEDIUM, settings, seed=3, backend="numpy")
    second = write_synthetic_acquisition(tmp_path / "b", scene, MEDIUM, settings, seed=3, backend="numpy")
    assert first.cfa.tobytes() == second.cfa.tobytes()
    assert first.render.backend == "numpy"
