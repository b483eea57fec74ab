"""The bundled samples (``samples/``): every file valid and consistent with its truth."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import rawpy

from acquisition.sidecar import load_sidecar
from renderer.phase import parse_phase
from renderer.slab_scene import SlabScene

SAMPLES_DIR = Path(__file__).resolve().parents[1] / "samples"
NAMES = ["soap_hg", "soap_vmf", "wax_hg", "wax_vmf", "wax_mix", "soap_mix", "soap_hg_no_entry"]


def _load_script(monkeypatch):
    spec = importlib.util.spec_from_file_location("make_samples", SAMPLES_DIR / "make_samples.py")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "make_samples", module)  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", NAMES)
def test_bundled_sample_files_agree_with_their_truth(name):
    truth = json.loads((SAMPLES_DIR / f"{name}.truth.json").read_text())
    sidecar = load_sidecar(SAMPLES_DIR / f"{name}.json")
    assert sidecar.medium_coefficients == (truth["sigma_s_per_mm"], truth["sigma_a_per_mm"])
    assert parse_phase(truth["phase"]).to_spec() == truth["phase"]
    rows, cols = truth["image_shape"]
    scene = SlabScene.from_dict(truth["scene"])
    assert (sidecar.camera.entry_px is not None) == truth["sidecar_has_entry_px"]
    if truth["sidecar_has_entry_px"]:
        assert sidecar.to_scene((rows, cols)) == scene
    with rawpy.imread(str(SAMPLES_DIR / f"{name}.dng")) as raw:
        cfa = raw.raw_image_visible.copy()
        assert list(raw.black_level_per_channel) == [truth["sensor"]["black_level_dn"]] * 4
        assert raw.white_level == truth["sensor"]["white_level_dn"]
        assert "".join(chr(raw.color_desc[k]) for k in raw.raw_pattern.ravel()) == "RGGB"
    assert cfa.shape == (rows, cols)
    assert np.mean(cfa == truth["sensor"]["white_level_dn"]) == pytest.approx(truth["saturated_fraction"])
    png = cv2.imread(str(SAMPLES_DIR / f"{name}.png"), cv2.IMREAD_UNCHANGED)
    assert png.shape == (rows, cols) and np.unique(png).tolist() == truth["posterised"]["grey_values"]


def test_samples_are_listed_in_the_readme_and_small():
    readme = (SAMPLES_DIR / "README.md").read_text()
    for name in NAMES:
        assert f"`{name}`" in readme
    total = sum(p.stat().st_size for p in SAMPLES_DIR.iterdir() if p.is_file())
    assert total < 5 * 2**20


def test_make_samples_writes_every_sample_and_the_readme(tmp_path, monkeypatch):
    script = _load_script(monkeypatch)
    assert [s.name for s in script.SAMPLES] == NAMES
    monkeypatch.setattr(script, "SCENE", SlabScene(pixel_pitch_mm=0.3, image_shape=(32, 32)))
    rows = script.make_samples(tmp_path, photons=2_000)
    assert len(rows) == len(NAMES)
    for name in NAMES:
        for suffix in (".dng", ".json", ".png", ".truth.json"):
            assert (tmp_path / f"{name}{suffix}").is_file()
    readme = (tmp_path / "README.md").read_text()
    assert "| `wax_mix` |" in readme and "(reused)" in readme
    assert load_sidecar(tmp_path / "soap_hg_no_entry.json").camera.entry_px is None


def test_making_one_sample_again_keeps_the_others_rows(tmp_path, monkeypatch):
    script = _load_script(monkeypatch)
    monkeypatch.setattr(script, "SCENE", SlabScene(pixel_pitch_mm=0.3, image_shape=(32, 32)))
    script.make_samples(tmp_path, photons=2_000)
    before = (tmp_path / "README.md").read_text().splitlines()
    kept = {name: (tmp_path / f"{name}.dng").read_bytes() for name in NAMES}
    rows = script.make_samples(tmp_path, photons=4_000, only=["wax_mix"])
    assert [row["sample"].name for row in rows] == ["wax_mix"]
    after = (tmp_path / "README.md").read_text().splitlines()
    changed = [name for name in NAMES if (tmp_path / f"{name}.dng").read_bytes() != kept[name]]
    assert changed == ["wax_mix"]
    for name in NAMES:
        old = [line for line in before if line.startswith(f"| `{name}` |")]
        new = [line for line in after if line.startswith(f"| `{name}` |")]
        assert len(old) == len(new) == 1
        assert (old == new) == (name != "wax_mix")  # only its photons, noise and time change
        assert ("| 4000 |" in new[0]) == (name == "wax_mix")


def test_making_a_sample_that_reuses_a_render_makes_that_render_too(tmp_path, monkeypatch):
    script = _load_script(monkeypatch)
    monkeypatch.setattr(script, "SCENE", SlabScene(pixel_pitch_mm=0.3, image_shape=(32, 32)))
    with pytest.raises(FileNotFoundError, match="soap_vmf"):  # the README needs every sample
        script.make_samples(tmp_path, photons=2_000, only=["soap_hg_no_entry"])
    made = sorted(p.name for p in tmp_path.glob("*.dng"))
    assert made == ["soap_hg.dng", "soap_hg_no_entry.dng"]
    with pytest.raises(ValueError, match="unknown sample.*soap_jade"):
        script.make_samples(tmp_path, photons=2_000, only=["soap_jade"])


def test_the_bundled_readme_lists_what_the_truth_files_say(monkeypatch):
    script = _load_script(monkeypatch)
    table = [line for line in script.readme(SAMPLES_DIR).splitlines() if line.startswith("| `")]
    bundled = [line for line in (SAMPLES_DIR / "README.md").read_text().splitlines() if line.startswith("| `")]
    assert table == bundled and len(table) == 4 + len(NAMES)  # the files table's 4 rows, one per sample
