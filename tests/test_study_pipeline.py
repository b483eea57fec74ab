"""The study pipeline: configs, render farm and cache, analysis, report, CLI (issue 7)."""

import json
import math
import os

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from analysis.render_farm import RenderCache, RenderTask, run_farm
from analysis.study import StudyResult, analyse_study, reanalyse, run_study
from analysis.study_config import StudyConfig, StudyConfigError, load_study_config, select_phase_functions
from renderer.study_scenes import StudyRenderSettings, StudyScene

from tests.slow_size import FULL

SMALL_RENDER = {"width": 12, "height": 12, "spp": 4, "max_depth": 12, "rr_depth": 6, "seed": 0,
                "envmap_rows": 16}


def _config_dict(count=8, scenes=("base", "candle"), render=None):
    shapes = {"base": "urchin", "candle": "candle", "back": "urchin"}
    lights = {"base": "side", "candle": "side", "back": "back"}
    return {"name": "unit", "base_scene": scenes[0], "workers": 1,
            "phase_functions": {"selection": "spread", "count": count},
            "render": render or SMALL_RENDER,
            "analysis": {"exemplars": 3, "itml_theta_bins": 12, "itml_pair_fraction": 0.2, "itml_max_sweeps": 50},
            "scenes": [{"name": s, "shape": shapes[s], "lighting": lights[s]} for s in scenes]}


@pytest.mark.parametrize("name", ["tiny", "laptop", "paper"])
def test_named_configs_load_and_round_trip(name):
    config = load_study_config(name)
    assert StudyConfig.from_dict(config.to_dict()) == config
    assert config.base_scene in [s.name for s in config.scenes]


def test_paper_config_is_nine_scenes_in_three_groups_of_all_functions():
    config = load_study_config("paper")
    assert len(config.scenes) == 9 and config.count == 592
    groups = [s.group for s in config.scenes]
    assert groups.count("medium") == 2 and groups.count("shape") == 3 and groups.count("lighting") == 3
    base = config.scene("base")
    for s in config.scenes:  # each scene changes one component of the base (Sec. 4.3)
        changed = [k for k in ("shape", "lighting", "medium") if getattr(s, k) != getattr(base, k)]
        assert len(changed) <= 1 and (not changed or changed[0] == {"medium": "medium", "shape": "shape",
                                                                    "lighting": "lighting"}[s.group])


@pytest.mark.parametrize("change, field", [
    ({"render": {"spp": 0}}, "render"),
    ({"scenes": [{"name": "a", "medium": "jade"}]}, "scenes[0]"),
    ({"colour": 1}, "colour"),
    ({"base_scene": "nope"}, "base_scene"),
    ({"metrics": ["l2"]}, "metrics"),
    ({"phase_functions": {"selection": "some"}}, "phase_functions.selection"),
    ({"phase_functions": {"count": 10_000}}, "phase_functions.count"),
    ({"analysis": {"exemplars": 99}}, "analysis.exemplars"),
    ({"analysis": {"itml_pair_fraction": 0.9}}, "analysis.itml_pair_fraction"),
])
def test_bad_config_field_is_named(change, field):
    d = _config_dict()
    d.update(change)
    with pytest.raises(StudyConfigError, match=f"`{field.replace('[', '.').replace(']', '.')}"):
        StudyConfig.from_dict(d)


def test_unknown_config_name_lists_the_named_ones(tmp_path):
    with pytest.raises(StudyConfigError, match="tiny"):
        load_study_config("huge")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [", encoding="utf-8")
    with pytest.raises(StudyConfigError, match="not valid TOML"):
        load_study_config(bad)


def test_spread_selection_is_deterministic_and_covers_the_axes():
    a = select_phase_functions("spread", 20)
    assert [p.to_spec() for p in a] == [p.to_spec() for p in select_phase_functions("spread", 20)]
    everything = select_phase_functions("all", 0)
    c2 = np.array([p.C2 for p in everything])
    picked = np.array([p.C2 for p in a])
    assert picked.min() == c2.min() and picked.max() > 0.9 * c2.max()
    assert len({p.to_spec() for p in a}) == 20


def test_cache_key_changes_with_what_changes_the_image_only():
    settings = StudyRenderSettings(**SMALL_RENDER)
    base = RenderTask(StudyScene(name="a"), "hg:0.5", settings)
    assert base.key() == RenderTask(StudyScene(name="renamed", group="other"), "hg:0.5", settings).key()
    assert base.key() != RenderTask(StudyScene(name="a"), "hg:0.3", settings).key()
    assert base.key() != RenderTask(StudyScene(name="a", medium="thin"), "hg:0.5", settings).key()
    assert base.key() != RenderTask(StudyScene(name="a"), "hg:0.5",
                                    StudyRenderSettings(**{**SMALL_RENDER, "spp": 8})).key()
    # the mask ignores lighting, medium and sample counts
    m = RenderTask(StudyScene(name="a"), "", settings, "mask")
    assert m.key() == RenderTask(StudyScene(name="a", lighting="back", medium="thin"), "",
                                 StudyRenderSettings(**{**SMALL_RENDER, "spp": 8}), "mask").key()
    assert m.key() != RenderTask(StudyScene(name="a", shape="candle"), "", settings, "mask").key()


def test_farm_renders_each_task_once_and_resumes(mi, tmp_path):
    settings = StudyRenderSettings(**SMALL_RENDER)
    scene = StudyScene(name="base")
    tasks = [RenderTask(scene, "", settings, "mask"), RenderTask(scene, "hg:0.5", settings),
             RenderTask(scene, "vmf:10", settings), RenderTask(scene, "hg:0.5", settings)]
    cache = RenderCache(tmp_path / "renders")
    seen = []
    first = run_farm(tasks, cache, workers=1, progress=seen.append, mesh_dir=str(tmp_path))
    assert (first.rendered, first.cached) == (3, 0)  # the duplicate is one task
    assert seen[-1].done == seen[-1].total == 3
    assert first.workers == 1 and first.variants == [mi.variant()]
    image = cache.get(first.keys[1])
    assert image.shape == (12, 12) and np.all(np.isfinite(image))
    assert cache.path(first.keys[1]).suffix == ".exr"
    again = run_farm(tasks, cache, workers=1)
    assert (again.rendered, again.cached) == (0, 3)
    os.remove(cache.path(first.keys[2]).with_suffix(".json"))  # as if interrupted mid-write
    resumed = run_farm(tasks, cache, workers=1, mesh_dir=str(tmp_path))
    assert (resumed.rendered, resumed.cached) == (1, 2)
    assert json.loads(json.dumps(resumed.to_dict())) == resumed.to_dict()


def _synthetic_distances(config, rotation=0.4, scale=3.0, decorrelate=False):
    """Scenes whose images sit exactly at (D_C, C-bar^2) (standardised): a similar copy per scene.

    With ``decorrelate`` the first column is D_C's part orthogonal to C-bar^2 and C-bar^2 has twice
    its spread, so MDS's principal axes are exactly C-bar^2 (first) and that residual (second).
    """
    phases = config.phase_functions()
    pts = np.array([[p.D_C, p.C2] for p in phases])
    pts = (pts - pts.mean(axis=0)) / pts.std(axis=0)
    if decorrelate:
        h = pts[:, 0] - (pts[:, 0] @ pts[:, 1]) / (pts[:, 1] @ pts[:, 1]) * pts[:, 1]
        pts = np.column_stack([h / h.std(), 2.0 * pts[:, 1]])
    out = {}
    for k, s in enumerate(config.scenes):
        a = rotation * k
        r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        q = scale ** k * pts @ r.T
        for metric in config.metrics:
            out[f"{s.name}/{metric}"] = cdist(q, q)
    return out


def test_analysis_recovers_axes_of_an_exactly_planar_study():
    config = StudyConfig.from_dict(_config_dict(count=12))
    result = analyse_study(config, _synthetic_distances(config))
    ch = result.checks
    assert ch["energy_2d_min"] == pytest.approx(1.0, abs=1e-9)
    # the plane holds both functionals exactly, whatever MDS's orientation
    assert ch["R_C2_plane"]["base"] == pytest.approx(1.0, abs=1e-9)
    assert ch["R_D_C_plane"]["candle"] == pytest.approx(1.0, abs=1e-9)
    assert all(v == pytest.approx(0.0, abs=1e-7) for v in ch["scene_procrustes"].values())
    assert ch["rms_procrustes"]["cube_root"] == pytest.approx(0.0, abs=1e-7)
    assert len(result.exemplars["indices"]) == 3
    assert StudyResult.from_json(result.to_json()).to_dict() == json.loads(result.to_json())


def test_vertical_axis_is_the_mds_axis_of_c2_even_when_it_is_the_first():
    config = StudyConfig.from_dict(_config_dict(count=12))
    result = analyse_study(config, _synthetic_distances(config, decorrelate=True))
    assert result.checks["base"]["r_C2_vertical"] == pytest.approx(1.0, abs=1e-9)
    assert result.table1["candle"]["r_C2"] == pytest.approx(1.0, abs=1e-9)
    emb = np.asarray(result.embeddings["cube_root"]["candle"])
    c2 = np.asarray(result.functionals["C2"])
    assert np.corrcoef(emb[:, 1], c2)[0, 1] > 0.999  # C-bar^2 grows upwards after alignment
    assert np.corrcoef(emb[:, 0], result.functionals["D_C"])[0, 1] > 0  # D_C to the right


def test_analysis_rejects_distances_of_another_study():
    config = StudyConfig.from_dict(_config_dict(count=12))
    other = StudyConfig.from_dict(_config_dict(count=8))
    with pytest.raises(ValueError, match="do not match its config"):
        analyse_study(config, _synthetic_distances(other))


def test_metric_learning_comparison_is_bounded_and_finite():
    config = StudyConfig.from_dict(_config_dict(count=12))
    ml = analyse_study(config, _synthetic_distances(config)).metric_learning
    for name in ("learned", "l2"):
        assert 0.0 <= ml[name]["procrustes"] <= 1.0
        assert 0.0 <= ml[name]["r_vertical"] <= 1.0 and 0.0 <= ml[name]["r_horizontal"] <= 1.0
    assert np.all(np.isfinite(ml["diagonal"]))


@pytest.mark.slow
def test_study_runs_end_to_end_and_report_regenerates(mi, tmp_path):
    """The tiny config end to end (full size with SLABFIT_SLOW=full, else a smaller copy)."""
    if FULL:
        config = load_study_config("tiny")
    else:
        config = StudyConfig.from_dict(_config_dict(count=8, scenes=("base", "candle", "back"),
                                                    render={**SMALL_RENDER, "width": 16, "height": 16,
                                                            "spp": 16}))
    out = tmp_path / "study"
    result = run_study(config, out, workers=2)
    for name in ("summary.md", "summary.json", "embedding.json", "study.json", "tables/table1_vertical.csv",
                 "tables/fig10_metric_learning.md", "figures/fig4_embeddings.png", "figures/fig9_base_axes.png",
                 "figures/fig5a_metrics.png", "figures/fig5cde_scene_pairs.png", "figures/fig10_metric_learning.png"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert 0.0 < summary["checks"]["energy_2d_min"] <= 1.0
    embedding = json.loads((out / "embedding.json").read_text())
    assert embedding["format"] == "slabfit-study-embedding-1"
    assert len(embedding["points"]) == config.count
    assert embedding["provenance"]["counts"]["renders"] == config.count * len(config.scenes)
    shapes = {s.shape for s in config.scenes}  # scenes of one shape share their mask
    assert result.farm["rendered"] == len(config.scenes) * (config.count + 3) + len(shapes)  # + 3 seed pairs
    again = reanalyse(out)
    assert again.checks == result.checks
    assert set(result.checks["noise"]) == {s.name for s in config.scenes}
    assert all(0 < v["ratio"] for v in result.checks["noise"].values())
    if FULL:  # the measured tiny study (README): the axes are found despite the noise
        assert result.checks["base"]["r_D_C_horizontal"] > 0.8
        assert result.checks["base"]["r_C2_vertical"] > 0.7


def test_cli_study_errors_are_one_line_exit_2(tmp_path, capsys):
    from slabfit.cli import main

    assert main(["study", "run", "huge"]) == 2
    assert "no study config named 'huge'" in capsys.readouterr().err
    assert main(["study", "report", str(tmp_path)]) == 2
    assert "finished study folder" in capsys.readouterr().err


def test_cli_report_rewrites_outputs_without_rendering(tmp_path, capsys):
    from slabfit.cli import main

    config = StudyConfig.from_dict(_config_dict(count=12))
    (tmp_path / "data").mkdir()
    (tmp_path / "config.json").write_text(json.dumps(config.to_dict()))
    np.savez(tmp_path / "data" / "distances.npz", **_synthetic_distances(config, decorrelate=True))
    assert main(["study", "report", str(tmp_path)]) == 0
    assert "|r| C-bar^2 vs vertical: 1.000" in capsys.readouterr().out
    assert (tmp_path / "summary.md").is_file() and (tmp_path / "figures" / "fig4_embeddings.png").is_file()
    assert not (tmp_path / "renders").exists()
    from analysis.study_report import read_embedding

    data = read_embedding(tmp_path / "embedding.json")
    assert [p["phase"] for p in data["points"]] == [p.to_spec() for p in config.phase_functions()]
    with pytest.raises(ValueError, match="not a study embedding file"):
        read_embedding(tmp_path / "summary.json")


def test_farm_runs_on_a_given_scheduler_address(mi, tmp_path):
    from dask.distributed import LocalCluster

    settings = StudyRenderSettings(**SMALL_RENDER)
    tasks = [RenderTask(StudyScene(name="base"), "hg:0.2", settings)]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=40) as cluster:
        result = run_farm(tasks, RenderCache(tmp_path / "renders"), scheduler=cluster.scheduler_address)
    assert result.rendered == 1 and result.scheduler == cluster.scheduler_address
    assert result.workers == 1


@pytest.mark.slow
def test_cli_study_run_with_a_user_mesh_relative_to_its_config(tmp_path, capsys):
    from renderer.procedural_meshes import procedural_mesh, write_ply
    from slabfit.cli import main

    (tmp_path / "meshes").mkdir()
    write_ply(procedural_mesh("pagoda"), tmp_path / "meshes" / "mine.ply")
    config = tmp_path / "mine.toml"
    config.write_text("""
name = "mine"
workers = 1
[phase_functions]
selection = "spread"
count = 5
[render]
width = 12
height = 12
spp = 4
max_depth = 12
rr_depth = 6
envmap_rows = 16
[analysis]
exemplars = 2
itml_theta_bins = 8
itml_pair_fraction = 0.3
itml_max_sweeps = 20
[[scenes]]
name = "base"
shape = "meshes/mine.ply"
lighting = "top"
""", encoding="utf-8")
    out = tmp_path / "out"
    assert main(["study", "run", str(config), "--out", str(out)]) == 0
    assert "|r| C-bar^2 vs vertical" in capsys.readouterr().out
    saved = json.loads((out / "config.json").read_text())
    assert saved["scenes"][0]["shape"] == str((tmp_path / "meshes" / "mine.ply").resolve())
    assert (out / "summary.md").is_file()


def test_exemplars_not_found_is_a_status_in_the_report(monkeypatch, tmp_path):
    import analysis.study as study
    from analysis.study_report import write_report

    def no_k(*args, **kwargs):
        raise ValueError("no preference gave exactly 3 exemplars; counts seen: [2, 4]")

    monkeypatch.setattr(study, "select_exemplars", no_k)
    config = StudyConfig.from_dict(_config_dict(count=12))
    result = analyse_study(config, _synthetic_distances(config))
    assert result.exemplars["found"] is False and "counts seen" in result.exemplars["message"]
    write_report(result, tmp_path)
    assert "not found" in (tmp_path / "tables" / "exemplars.md").read_text()
