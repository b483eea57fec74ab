"""``slabfit render`` and ``slabfit synth``: small renders, files written, exit statuses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rawpy

from acquisition.sidecar import Camera, Laser, MediumCoefficients, Sidecar, load_sidecar, save_sidecar
from slabfit import cli
from slabfit.cli import main
from slabfit.image_files import read_float_image

SMALL = ["--shape", "32", "40", "--photons", "20000", "--seed", "4"]
SOAP = ["--phase", "hg:0.5", "--sigma-s-per-mm", "0.99", "--sigma-a-per-mm", "0.01"]


def _json(path) -> dict:
    return json.loads(Path(path).read_text())


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err
    assert err.startswith("slabfit: error: ")
    return err


def test_render_writes_npy_and_metadata_and_reports_progress(tmp_path, capsys):
    out = tmp_path / "glow.npy"
    assert main(["render", *SOAP, *SMALL, "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert "render: 20000/20000 photons (100%)" in captured.err
    assert str(out) in captured.out
    image = np.load(out)
    assert image.shape == (32, 40) and image.dtype == np.float64
    assert np.all(np.isfinite(image)) and image.min() >= 0.0 and image.max() > 0.0
    meta = _json(tmp_path / "glow.render.json")
    assert "radiance" not in meta and "stderr" not in meta
    assert meta["photons"] == 20000 and meta["settings"]["seed"] == 4
    assert meta["scene"]["image_shape"] == [32, 40] and meta["scene"]["entry_px"] == [19.5, 15.5]
    assert meta["medium"] == {"sigma_s_per_mm": 0.99, "sigma_a_per_mm": 0.01, "phase": "hg:0.5"}
    assert meta["image"]["unit"] == "1/(mm^2 sr)" and meta["image"]["file"] == "glow.npy"
    # the brightest pixel is on the refracted beam's side of the entry point, near it
    row, col = np.unravel_index(np.argmax(image), image.shape)
    assert abs(row - 15.5) <= 2 and 19 <= col <= 24


def test_render_exr_holds_the_same_image_in_float32(tmp_path):
    npy, exr = tmp_path / "a.npy", tmp_path / "b.exr"
    assert main(["render", *SOAP, *SMALL, "--backend", "numpy", "-o", str(npy)]) == 0
    assert main(["render", *SOAP, *SMALL, "--backend", "numpy", "-o", str(exr)]) == 0
    assert exr.read_bytes()[:4] == b"\x76\x2f\x31\x01"  # the OpenEXR magic number
    from_exr = read_float_image(exr)
    assert from_exr.dtype == np.float32 and from_exr.shape == (32, 40)
    assert np.array_equal(from_exr, np.load(npy).astype(np.float32))
    assert _json(tmp_path / "b.render.json")["image"]["dtype"] == "float32"


def test_render_takes_geometry_and_coefficients_from_a_sidecar(tmp_path):
    sidecar = Sidecar(laser=Laser(incidence_deg=30.0, travel_direction_px=(0.0, 1.0)),
                      camera=Camera(pixel_pitch_mm=0.25, entry_px=(10.0, 12.0)),
                      medium=MediumCoefficients(1.96, 0.04))
    path = save_sidecar(sidecar, tmp_path / "photo.json")
    out = tmp_path / "wax.npy"
    assert main(["render", "--phase", "vmf:10", "--sidecar", str(path), *SMALL, "-o", str(out)]) == 0
    meta = _json(tmp_path / "wax.render.json")
    assert meta["scene"]["pixel_pitch_mm"] == 0.25 and meta["scene"]["incidence_deg"] == 30.0
    assert meta["scene"]["entry_px"] == [10.0, 12.0] and meta["scene"]["travel_direction_px"] == [0.0, 1.0]
    assert meta["medium"]["sigma_s_per_mm"] == 1.96 and meta["medium"]["phase"] == "vmf:10"
    # a flag overrides the sidecar's coefficient
    assert main(["render", "--phase", "vmf:10", "--sidecar", str(path), "--sigma-a-per-mm", "0.1",
                 *SMALL, "-o", str(out)]) == 0
    assert _json(tmp_path / "wax.render.json")["medium"]["sigma_a_per_mm"] == 0.1


def test_synth_writes_the_four_files(tmp_path, capsys):
    out = tmp_path / "photo.dng"
    assert main(["synth", *SOAP, "--shape", "48", "48", "--photons", "30000", "-o", str(out)]) == 0
    assert "render: 30000/30000 photons (100%)" in capsys.readouterr().err
    for name in ("photo.dng", "photo.json", "photo.png", "photo.truth.json"):
        assert (tmp_path / name).is_file()
    sidecar = load_sidecar(tmp_path / "photo.json")
    assert sidecar.medium_coefficients == (0.99, 0.01) and sidecar.camera.entry_px == (23.5, 23.5)
    truth = _json(tmp_path / "photo.truth.json")
    assert truth["phase"] == "hg:0.5" and truth["seed"] == 0
    with rawpy.imread(str(out)) as raw:
        assert raw.raw_image_visible.shape == (48, 48) and raw.white_level == truth["sensor"]["white_level_dn"]


def test_synth_with_explicit_exposure_and_no_entry_point(tmp_path):
    out = tmp_path / "photo.dng"
    assert main(["synth", *SOAP, "--shape", "40", "40", "--photons", "20000", "--exposure", "2e6",
                 "--no-entry-px", "-o", str(out)]) == 0
    assert _json(tmp_path / "photo.truth.json")["exposure_e_mm2_sr"] == 2e6
    assert load_sidecar(tmp_path / "photo.json").camera.entry_px is None


@pytest.mark.parametrize("argv, needle", [
    (["render", "--phase", "hg:1.5", "--sigma-s-per-mm", "1", "--sigma-a-per-mm", "0"], "[-0.999, 0.999]"),
    (["render", "--phase", "hg:0.5", "--sigma-s-per-mm", "-1", "--sigma-a-per-mm", "0"], "sigma_s_per_mm"),
    (["render", "--phase", "hg:0.5", "--sigma-s-per-mm", "nan", "--sigma-a-per-mm", "0"], "sigma_s_per_mm"),
    (["render", "--phase", "hg:0.5"], "--sigma-s-per-mm and --sigma-a-per-mm"),
    (["render", "--phase", "hg:0.5", "--sigma-a-per-mm", "0.1"], "give --sigma-s-per-mm"),
    (["synth", *SOAP, "--exposure", "-1"], "exposure_e_mm2_sr"),
    (["synth", *SOAP, "--exposure", "inf"], "exposure_e_mm2_sr"),
    (["synth", *SOAP, "--shape", "16", "64"], "22 x 22"),
])
def test_bad_values_exit_2_with_one_line_before_rendering(tmp_path, capsys, argv, needle):
    suffix = ".dng" if argv[0] == "synth" else ".npy"
    assert main([argv[0], *SMALL, *argv[1:], "-o", str(tmp_path / f"x{suffix}")]) == 2
    err = _one_error_line(capsys)
    assert needle in err
    assert not any(tmp_path.iterdir())  # nothing written


def test_a_bad_sidecar_exits_2_naming_the_file_and_field(tmp_path, capsys):
    bad = tmp_path / "photo.json"
    bad.write_text(json.dumps({"laser": {"incidence_deg": 95}}))
    assert main(["render", *SOAP, "--sidecar", str(bad), *SMALL, "-o", str(tmp_path / "x.npy")]) == 2
    err = _one_error_line(capsys)
    assert str(bad) in err and "`laser.incidence_deg`" in err and "[0, 90)" in err
    bad.write_text("{not json")
    assert main(["synth", *SOAP, "--sidecar", str(bad), *SMALL, "-o", str(tmp_path / "x.dng")]) == 2
    assert "not valid JSON" in _one_error_line(capsys)
    assert main(["synth", *SOAP, "--sidecar", str(tmp_path / "absent.json"), *SMALL,
                 "-o", str(tmp_path / "x.dng")]) == 2
    assert "no such sidecar file" in _one_error_line(capsys)


@pytest.mark.parametrize("command, name", [("render", "x.png"), ("render", "x"), ("synth", "x.npy"),
                                           ("render", "missing/x.npy"), ("synth", "missing/x.dng")])
def test_bad_output_names_exit_2(tmp_path, capsys, command, name):
    assert main([command, *SOAP, *SMALL, "-o", str(tmp_path / name)]) == 2
    err = _one_error_line(capsys)
    assert "must end in" in err or "does not exist" in err


@pytest.mark.parametrize("flags", [["--photons", "8"], ["--shape", "0", "10"], ["--seed", "-1"],
                                   ["--backend", "opencl"]])
def test_argument_errors_exit_2(tmp_path, flags):
    with pytest.raises(SystemExit) as info:
        main(["render", *SOAP, *flags, "-o", str(tmp_path / "x.npy")])
    assert info.value.code == 2


def test_an_internal_failure_exits_1_with_the_log_named(tmp_path, capsys, monkeypatch):
    import renderer.slab_tracer

    def broken(*args, **kwargs):
        raise RuntimeError("kernel exploded")

    monkeypatch.setattr(renderer.slab_tracer, "render_slab", broken)
    monkeypatch.setenv("SLABFIT_LOG", str(tmp_path / "slabfit.log"))
    assert main(["render", *SOAP, *SMALL, "-o", str(tmp_path / "x.npy")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "internal error: RuntimeError: kernel exploded" in err
    assert "kernel exploded" in (tmp_path / "slabfit.log").read_text()


def test_sidecar_scene_and_sensor_errors_are_input_errors():
    from acquisition.sidecar import SidecarError
    from acquisition.synthetic import SensorError
    from renderer.slab_scene import SceneError

    assert {SidecarError, SceneError, SensorError} <= set(cli.INPUT_ERRORS)
