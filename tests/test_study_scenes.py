"""The study's procedural meshes, environment maps and Mitsuba scenes (Sec. 4.1-4.2)."""

import numpy as np
import pytest

from renderer.environment_maps import LIGHTINGS, environment_map, texel_directions
from renderer.procedural_meshes import SHAPES, mesh_volume_mm3, procedural_mesh, write_ply
from renderer.study_scenes import (MEDIA, StudyRenderSettings, StudyScene, StudySceneError, foreground_mask,
                                   render_study_image, scene_fingerprint)


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_procedural_meshes_are_closed_two_manifold_and_outward(name):
    mesh = procedural_mesh(name)
    f = mesh.faces
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    directed = set(map(tuple, edges))
    assert len(directed) == len(edges), "an edge is used twice in one direction"
    assert all((b, a) in directed for a, b in directed), "an edge has no opposite half-edge (hole)"
    assert mesh_volume_mm3(mesh) > 0
    assert mesh.vertices_mm[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.isfinite(mesh.vertices_mm))


def test_procedural_meshes_have_thin_parts():
    # the fins of the radiator are 1 mm of a 20 mm-wide shape before scaling: thin against the core
    from renderer.procedural_meshes import finned_prism

    with pytest.raises(ValueError, match="fin_thickness_mm"):
        finned_prism(fins=8, core_mm=2.0, fin_thickness_mm=2.0)


def test_ply_round_trips_through_mitsuba(mi, tmp_path):
    mesh = procedural_mesh("candle")
    path = write_ply(mesh, tmp_path / "candle.ply")
    shape = mi.load_dict({"type": "ply", "filename": str(path)})
    assert shape.vertex_count() == len(mesh.vertices_mm)
    assert shape.face_count() == len(mesh.faces)
    lo, hi = np.array(shape.bbox().min).ravel(), np.array(shape.bbox().max).ravel()
    np.testing.assert_allclose(lo, mesh.vertices_mm.min(axis=0), atol=1e-5)
    np.testing.assert_allclose(hi, mesh.vertices_mm.max(axis=0), atol=1e-5)


@pytest.mark.parametrize("name", sorted(LIGHTINGS))
def test_environment_maps_are_finite_non_negative_and_lit_from_their_side(name):
    image = environment_map(name, rows=32)
    assert image.shape == (32, 64, 3) and image.dtype == np.float32
    assert np.all(np.isfinite(image)) and image.min() >= 0
    d = texel_directions(32)
    lum = image.mean(axis=-1)
    brightest = d[np.unravel_index(np.argmax(lum), lum.shape)]
    if name == "back":  # behind the object as the camera sees it (+y)
        assert brightest[1] > 0.8
    elif name == "side":  # to the camera's right (+x), above the horizon
        assert brightest[0] > 0.7 and brightest[2] > 0
    else:
        assert brightest[2] > 0.3  # from above


def test_texel_directions_match_mitsuba_envmap_lookup(mi):
    import drjit as dr

    from renderer.environment_maps import ENVMAP_ROTATION_DEG

    # Mitsuba pads the map with a wrap-around column, so its texel centres sit a fraction of a
    # texel off ours: compare a smooth map finely tabulated, where that fraction changes little
    rows = 128
    image = environment_map("side", rows)
    emitter = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(image),
                            "to_world": mi.ScalarTransform4f().rotate(axis=[1, 0, 0], angle=ENVMAP_ROTATION_DEG)})
    rng = np.random.default_rng(7)
    d = texel_directions(rows)
    idx = (rng.integers(2, rows - 2, 40), rng.integers(0, 2 * rows, 40))
    dirs = d[idx]
    si = dr.zeros(mi.SurfaceInteraction3f, len(dirs))
    si.wi = mi.Vector3f(*(-dirs.T.astype(np.float32)))
    got = np.array(emitter.eval(si)).ravel()
    lum = image[idx] @ np.array([0.212671, 0.715160, 0.072169])
    np.testing.assert_allclose(got, lum, rtol=0.03, atol=1e-4)


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="candle"):
        procedural_mesh("lucy")
    with pytest.raises(ValueError, match="side"):
        environment_map("campus")
    with pytest.raises(StudySceneError, match="`medium`.*marble"):
        StudyScene(name="x", medium="jade")
    with pytest.raises(StudySceneError, match="`shape`"):
        StudyScene(name="x", shape="lucy")
    with pytest.raises(StudySceneError, match="`sigma_s_per_mm`"):
        StudyScene(name="x", medium="custom", sigma_a_per_mm=0.1)
    with pytest.raises(StudySceneError, match="render `spp`"):
        StudyRenderSettings(spp=0)
    with pytest.raises(StudySceneError, match="unknown field"):
        StudyScene.from_dict({"name": "x", "colour": "red"})


def test_media_are_those_of_sec_4_1():
    s_m, a_m = MEDIA["marble"]
    s_t, a_t = MEDIA["thin"]
    s_l, a_l = MEDIA["low_absorption"]
    assert (s_m, a_m) == (2.62, 0.0041)
    assert s_t + a_t == pytest.approx((s_m + a_m) / 2)  # twice the mean free path
    assert s_t / (s_t + a_t) == pytest.approx(s_m / (s_m + a_m))  # same albedo
    assert s_l + a_l == pytest.approx(s_m + a_m, rel=1e-3) and a_l == pytest.approx(a_m / 10)


def test_fingerprint_follows_user_file_content_not_its_name(tmp_path):
    a = write_ply(procedural_mesh("pagoda"), tmp_path / "a.ply")
    b = tmp_path / "moved.ply"
    b.write_bytes(a.read_bytes())
    fa = scene_fingerprint(StudyScene(name="one", shape=str(a)))
    fb = scene_fingerprint(StudyScene(name="two", shape=str(b)))
    assert fa == fb
    write_ply(procedural_mesh("candle"), b)
    assert scene_fingerprint(StudyScene(name="two", shape=str(b))) != fa
    with pytest.raises(StudySceneError, match="does not exist"):
        scene_fingerprint(StudyScene(name="x", shape=str(tmp_path / "missing.obj")))


def test_render_is_finite_and_mask_frames_the_object(mi, tmp_path):
    from renderer.phase import parse_phase

    settings = StudyRenderSettings(width=16, height=16, spp=4, max_depth=16, rr_depth=8, envmap_rows=16)
    scene = StudyScene(name="base")
    mask = foreground_mask(scene, settings, tmp_path)
    assert 0.05 < mask.mean() < 0.9
    rows, cols = np.nonzero(mask)
    assert abs(rows.mean() - 7.5) < 4 and abs(cols.mean() - 7.5) < 4
    image = render_study_image(scene, parse_phase("hg:0.5"), settings, tmp_path)
    assert image.shape == (16, 16) and np.all(np.isfinite(image)) and image.min() >= 0 and image.max() > 0


def test_user_mesh_is_scaled_to_the_scene_height(mi, tmp_path):
    from renderer.procedural_meshes import TriangleMesh
    from renderer.study_scenes import study_scene_dict

    mesh = procedural_mesh("candle")
    big = write_ply(TriangleMesh(mesh.vertices_mm * 37.0 + [100.0, 0.0, 5.0], mesh.faces), tmp_path / "big.ply")
    scene = StudyScene(name="user", shape=str(big), height_mm=8.0)
    d = study_scene_dict(scene, None, StudyRenderSettings(width=8, height=8), tmp_path, mi, object_only=True)
    shape = mi.load_dict(d["object"])
    lo, hi = np.array(shape.bbox().min).ravel(), np.array(shape.bbox().max).ravel()
    assert hi[2] - lo[2] == pytest.approx(8.0, rel=1e-5)
    assert lo[2] == pytest.approx(0.0, abs=1e-4)
    assert abs(lo[0] + hi[0]) < 1e-4


def test_user_exr_map_lights_like_the_same_procedural_map(mi, tmp_path):
    from renderer.phase import parse_phase

    rows = 16
    settings = StudyRenderSettings(width=12, height=12, spp=4, max_depth=12, rr_depth=6, envmap_rows=rows)
    path = tmp_path / "top.exr"
    mi.Bitmap(environment_map("top", rows)).write(str(path))
    phase = parse_phase("hg:0.5")
    procedural = render_study_image(StudyScene(name="a", lighting="top"), phase, settings, tmp_path)
    from_file = render_study_image(StudyScene(name="b", lighting=str(path)), phase, settings, tmp_path)
    np.testing.assert_allclose(from_file, procedural, rtol=1e-4, atol=1e-6)
    darker = render_study_image(StudyScene(name="c", lighting="back", background="none"), phase, settings,
                                tmp_path)
    assert not np.allclose(darker, procedural, rtol=0.05)
