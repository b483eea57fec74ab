"""The sidecar (``../shared/spec/measurement.md``, *The sidecar*): defaults, round trip, errors."""

from __future__ import annotations

import json
import math

import pytest

from acquisition import sidecar as sidecar_module
from acquisition.sidecar import (
    Camera,
    Laser,
    MediumCoefficients,
    Sidecar,
    SidecarError,
    Slab,
    load_sidecar,
    save_sidecar,
)
from renderer.slab_scene import Medium, SlabScene

SPEC_EXAMPLE = {
    "laser": {"incidence_deg": 45, "wavelength_nm": 532, "beam_radius_mm": 0.1,
              "travel_direction_px": [1, 0]},
    "camera": {"pixel_pitch_mm": 0.1, "entry_px": [128, 128]},
    "slab": {"thickness_mm": 40, "ior": 1.5},
    "medium": {"sigma_s_per_mm": 0.99, "sigma_a_per_mm": 0.01},
}


def test_the_spec_example_parses_to_its_values():
    s = Sidecar.from_dict(SPEC_EXAMPLE)
    assert s.laser == Laser(45.0, 532.0, 0.1, (1.0, 0.0))
    assert s.camera == Camera(0.1, (128.0, 128.0))
    assert s.slab == Slab(40.0, 1.5)
    assert s.medium_coefficients == (0.99, 0.01)
    assert isinstance(s.laser.incidence_deg, float) and isinstance(s.camera.entry_px[0], float)


def test_an_empty_object_gives_the_spec_defaults():
    s = Sidecar.from_json_text("{}")
    assert s.laser.incidence_deg == 45.0 and s.laser.wavelength_nm == 532.0
    assert s.laser.beam_radius_mm == 0.1 and s.laser.travel_direction_px == (1.0, 0.0)
    assert s.camera.pixel_pitch_mm == 0.1 and s.camera.entry_px is None
    assert s.slab.thickness_mm == 40.0 and s.slab.ior == 1.5
    assert s.medium is None and s.medium_coefficients is None
    assert s == Sidecar()


def test_absent_fields_in_a_partial_section_take_their_defaults():
    s = Sidecar.from_dict({"laser": {"incidence_deg": 30}, "slab": {"ior": 1.33}})
    assert s.laser == Laser(incidence_deg=30.0)
    assert s.slab == Slab(thickness_mm=40.0, ior=1.33)


@pytest.mark.parametrize("d", [
    SPEC_EXAMPLE,
    {},
    {"camera": {"pixel_pitch_mm": 0.037}, "laser": {"travel_direction_px": [0.6, -0.8]}},
    {"medium": {"sigma_s_per_mm": 0, "sigma_a_per_mm": 0.3}, "camera": {"entry_px": [-3.25, 1e3]}},
])
def test_json_round_trip_is_exact(d):
    s = Sidecar.from_dict(d)
    assert Sidecar.from_dict(s.to_dict()) == s
    assert Sidecar.from_json_text(s.to_json_text()) == s
    assert Sidecar.from_dict(json.loads(json.dumps(s.to_dict()))).to_dict() == s.to_dict()


def test_absent_optional_fields_stay_absent_in_the_json():
    d = Sidecar().to_dict()
    assert set(d) == {"laser", "camera", "slab"} and "entry_px" not in d["camera"]
    # null means absent for the two optional parts
    s = Sidecar.from_dict({"camera": {"entry_px": None}, "medium": None})
    assert s == Sidecar()


def test_load_and_save_through_a_file(tmp_path):
    s = Sidecar.from_dict(SPEC_EXAMPLE)
    path = save_sidecar(s, tmp_path / "photo.json")
    assert load_sidecar(path) == s


def test_to_scene_maps_every_field_and_centres_an_absent_entry_point():
    s = Sidecar.from_dict(SPEC_EXAMPLE)
    scene = s.to_scene((200, 300))
    assert scene == SlabScene(thickness_mm=40.0, ior=1.5, incidence_deg=45.0, beam_radius_mm=0.1,
                              pixel_pitch_mm=0.1, image_shape=(200, 300), entry_px=(128.0, 128.0),
                              travel_direction_px=(1.0, 0.0))
    centred = Sidecar().to_scene((200, 300))
    assert centred.entry_px == (149.5, 99.5)
    # a non-unit travel direction is normalised by the scene, not rejected
    tilted = Sidecar(laser=Laser(travel_direction_px=(0.0, -2.0))).to_scene((8, 8))
    assert tilted.travel_direction_px == (0.0, -1.0)


def test_from_scene_inverts_to_scene():
    scene = SlabScene(thickness_mm=25.0, ior=1.4, incidence_deg=30.0, beam_radius_mm=0.0,
                      pixel_pitch_mm=0.2, image_shape=(64, 96), entry_px=(20.0, 31.5))
    medium = Medium(1.96, 0.04, "vmf:10")
    s = Sidecar.from_scene(scene, medium, wavelength_nm=633.0)
    assert s.to_scene(scene.image_shape) == scene
    assert s.laser.wavelength_nm == 633.0 and s.medium_coefficients == (1.96, 0.04)
    assert s.to_medium("vmf:10") == medium
    assert Sidecar.from_scene(scene, include_entry_px=False).camera.entry_px is None
    with pytest.raises(SidecarError, match=r"slab\.thickness_mm"):
        Sidecar.from_scene(SlabScene(thickness_mm=math.inf))
    with pytest.raises(SidecarError, match="no `medium`"):
        Sidecar().to_medium("iso")


def _error_for(d) -> SidecarError:
    with pytest.raises(SidecarError) as info:
        Sidecar.from_dict(d)
    return info.value


def _with(section: str, key: str, value) -> dict:
    d = json.loads(json.dumps(SPEC_EXAMPLE))
    d[section][key] = value
    return d


# (section, key, bad value, text of the accepted range the message must carry)
OUT_OF_RANGE = [
    ("laser", "incidence_deg", 90, "[0, 90)"),
    ("laser", "incidence_deg", -1, "[0, 90)"),
    ("laser", "wavelength_nm", 250, "[300, 1100]"),
    ("laser", "wavelength_nm", 1200.5, "[300, 1100]"),
    ("laser", "beam_radius_mm", -0.01, "[0, inf)"),
    ("camera", "pixel_pitch_mm", 0, "(0, inf)"),
    ("camera", "pixel_pitch_mm", -0.1, "(0, inf)"),
    ("slab", "thickness_mm", 0, "(0, inf)"),
    ("slab", "ior", 0.99, "[1, inf)"),
    ("medium", "sigma_s_per_mm", -0.5, "[0, inf)"),
    ("medium", "sigma_a_per_mm", -1e-9, "[0, inf)"),
]


@pytest.mark.parametrize("section, key, value, accepted", OUT_OF_RANGE)
def test_out_of_range_values_name_the_field_path_and_the_range(section, key, value, accepted):
    err = _error_for(_with(section, key, value))
    assert err.field == f"{section}.{key}"
    assert f"`{section}.{key}`" in str(err) and accepted in str(err) and "out of range" in str(err)


@pytest.mark.parametrize("section, key, value, accepted", [
    ("laser", "incidence_deg", "45", "[0, 90)"),
    ("laser", "wavelength_nm", True, "[300, 1100]"),
    ("slab", "ior", None, "[1, inf)"),
    ("camera", "pixel_pitch_mm", [0.1], "(0, inf)"),
])
def test_wrong_types_name_the_field_path_and_the_range(section, key, value, accepted):
    err = _error_for(_with(section, key, value))
    assert err.field == f"{section}.{key}"
    assert f"`{section}.{key}` must be a number in {accepted}" in str(err)


@pytest.mark.parametrize("section, key", [("laser", "incidence_deg"), ("slab", "thickness_mm"),
                                          ("medium", "sigma_s_per_mm")])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers_are_rejected(section, key, value):
    err = _error_for(_with(section, key, value))
    assert err.field == f"{section}.{key}" and "out of range" in str(err)


@pytest.mark.parametrize("value", [[0, 0], [0.0, -0.0], [1], [1, 0, 0], "x", [1, "0"], [True, 0],
                                   [math.nan, 1]])
def test_travel_direction_must_be_a_non_zero_pair(value):
    err = _error_for(_with("laser", "travel_direction_px", value))
    assert err.field == "laser.travel_direction_px" and "[x, y]" in str(err)


@pytest.mark.parametrize("value", [[1], [1, 2, 3], [math.inf, 0], [0, math.nan], "128,128", [None, 1]])
def test_entry_point_must_be_two_finite_numbers(value):
    err = _error_for(_with("camera", "entry_px", value))
    assert err.field == "camera.entry_px" and "two" in str(err) and "[x, y]" in str(err)


@pytest.mark.parametrize("d, path", [
    ({"lazer": {}}, "lazer"),
    ({"laser": {"incidence": 45}}, "laser.incidence"),
    ({"camera": {"pitch_mm": 0.1}}, "camera.pitch_mm"),
    ({"slab": {"ior": 1.5, "n": 1.5}}, "slab.n"),
    ({"medium": {"sigma_s_per_mm": 1, "sigma_a_per_mm": 0, "g": 0.5}}, "medium.g"),
])
def test_unknown_keys_at_any_level_are_rejected_by_path(d, path):
    err = _error_for(d)
    assert err.field == path and f"unknown key `{path}`" in str(err)
    assert "accepted keys" in str(err)


def test_a_section_that_is_not_an_object_is_rejected():
    err = _error_for({"laser": [45, 532]})
    assert err.field == "laser" and "must be a JSON object" in str(err) and "incidence_deg" in str(err)


def test_medium_needs_both_coefficients_and_a_positive_sum():
    err = _error_for({"medium": {"sigma_s_per_mm": 1.0}})
    assert err.field == "medium.sigma_a_per_mm" and "required" in str(err)
    err = _error_for({"medium": {"sigma_s_per_mm": 0, "sigma_a_per_mm": 0}})
    assert err.field == "medium" and "> 0" in str(err)


def test_direct_construction_validates_too():
    with pytest.raises(SidecarError, match=r"`laser\.incidence_deg` = 91 .*\[0, 90\)"):
        Laser(incidence_deg=91)
    with pytest.raises(SidecarError, match=r"`medium\.sigma_a_per_mm`"):
        MediumCoefficients(1.0, -2.0)
    with pytest.raises(SidecarError, match="`camera` must be a Camera"):
        Sidecar(camera={"pixel_pitch_mm": 0.1})


@pytest.mark.parametrize("text, reason", [
    ("{bad json", "not valid JSON"),
    ("", "not valid JSON"),
    ("[1, 2]", "must be a JSON object"),
    ('"laser"', "must be a JSON object"),
])
def test_bad_files_name_the_file(tmp_path, text, reason):
    path = tmp_path / "photo.json"
    path.write_text(text)
    with pytest.raises(SidecarError) as info:
        load_sidecar(path)
    assert str(info.value).startswith(f"{path}: ") and reason in str(info.value)
    assert info.value.source == str(path)


def test_a_bad_field_in_a_file_names_the_file_and_the_field(tmp_path):
    path = tmp_path / "photo.json"
    path.write_text(json.dumps(_with("slab", "ior", 0.5)))
    with pytest.raises(SidecarError, match=r"photo\.json: `slab\.ior` = 0\.5 is out of range"):
        load_sidecar(path)


def test_missing_and_non_utf8_files_are_sidecar_errors(tmp_path):
    with pytest.raises(SidecarError, match="no such sidecar file"):
        load_sidecar(tmp_path / "absent.json")
    path = tmp_path / "latin1.json"
    path.write_bytes(b'{"slab": {"ior": 1.5}, "x": "\xe9"}')
    with pytest.raises(SidecarError, match="cannot read"):
        load_sidecar(path)


def test_sidecar_error_is_a_value_error():
    assert issubclass(SidecarError, ValueError)
    assert set(sidecar_module.__all__) >= {"Sidecar", "SidecarError", "load_sidecar"}
