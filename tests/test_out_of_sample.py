"""Gower's out-of-sample formula and placement through the learned metric (issue 6)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from analysis.mds import classical_mds
from analysis.out_of_sample import gower_placement


def test_gower_puts_new_points_of_a_planar_configuration_exactly_where_they_are(rng):
    truth = rng.normal(size=(30, 2))
    members, new = truth[:25], truth[25:]
    emb = classical_mds(cdist(members, members), 2).coordinates
    placed = gower_placement(emb, cdist(members, members) ** 2, cdist(new, members) ** 2)
    # in MDS coordinates: compare after the similarity that maps MDS coordinates back to the truth
    from analysis.procrustes import procrustes_superimpose

    fit = procrustes_superimpose(members, emb, allow_reflection=True)
    back = fit.scale * placed @ fit.rotation.T + fit.translation
    assert np.allclose(back, new, atol=1e-9)


def test_gower_reproduces_members_of_a_planar_configuration(rng):
    x = rng.normal(size=(12, 2)) + 5.0  # not centred: the centring is undone
    d2 = cdist(x, x) ** 2
    assert np.allclose(gower_placement(x, d2, d2), x, atol=1e-9)


def test_gower_projects_a_higher_dimensional_point_like_mds_does(rng):
    # members in 3-D with small spread on the third axis; MDS keeps the first two
    members = rng.normal(size=(40, 3)) * [3.0, 2.0, 0.2]
    new = rng.normal(size=(5, 3)) * [3.0, 2.0, 0.2]
    emb = classical_mds(cdist(members, members), 2).coordinates
    both = np.vstack([members, new])
    full = classical_mds(cdist(both, both), 2).coordinates
    placed = gower_placement(emb, cdist(members, members) ** 2, cdist(new, members) ** 2)
    from analysis.procrustes import procrustes_superimpose

    fit = procrustes_superimpose(emb, full[:40], allow_reflection=True)
    ref = fit.scale * full[40:] @ fit.rotation.T + fit.translation
    # the 0.2-wide third axis perturbs the joint MDS slightly; the two agree to a fraction of it
    assert np.max(np.abs(placed - ref)) < 0.15


def test_gower_refuses_mismatched_or_non_finite_input(rng):
    x = rng.normal(size=(5, 2))
    d2 = cdist(x, x) ** 2
    with pytest.raises(ValueError, match="shapes"):
        gower_placement(x, d2, np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        gower_placement(x, d2, np.full(5, np.nan))
    with pytest.raises(ValueError, match="degenerate"):
        gower_placement(np.column_stack([x[:, 0], np.zeros(5)]), d2, d2[0])


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    """A 16-member, one-scene study at 24x24 pixels (seconds), with its embedding file."""
    from renderer.backend import select_backend

    if select_backend().name == "numpy":
        pytest.skip("the study renders with Mitsuba's vectorised variants (a JIT backend)")
    from analysis.study import run_study
    from analysis.study_config import StudyConfig
    from tests.test_study_pipeline import SMALL_RENDER, _config_dict

    config = StudyConfig.from_dict(_config_dict(count=16, scenes=("base",),
                                                render={**SMALL_RENDER, "width": 24, "height": 24, "spp": 32}))
    study = tmp_path_factory.mktemp("small") / "study"
    return study, run_study(config, study, workers=1)


@pytest.mark.slow
def test_learned_metric_placement_agrees_with_placement_by_rendering(small_study):
    """Members placed through the learned metric land near their embedded positions,
    and new phase functions land near where rendering them puts them (tolerances: measured, stated)."""
    from analysis.out_of_sample import LearnedMetricPlacer, place_by_rendering
    from analysis.procrustes import procrustes_distance
    from analysis.study_report import read_embedding
    from renderer.phase import parse_phase

    study, result = small_study
    placer = LearnedMetricPlacer.from_embedding(read_embedding(study / "embedding.json"))
    members = placer.place(placer.phases)
    # members: the learned metric's own embedding superimposed on the image one (Fig. 10's distance)
    fig10 = result.metric_learning["learned"]["procrustes"]
    assert procrustes_distance(placer.embedding, members, allow_reflection=True) == pytest.approx(fig10, abs=0.05)
    new = [parse_phase(s) for s in ("hg:0.3", "0.9*vmf:30+0.1*hg:-0.3", "0.6*hg:0.8+0.4*iso")]
    learned = placer.place(new)
    rendered = place_by_rendering(study, new)
    size = np.sqrt(np.mean(np.sum((placer.embedding - placer.embedding.mean(axis=0)) ** 2, axis=1)))
    error = np.linalg.norm(learned - rendered, axis=1) / size
    # in units of the embedding's RMS radius; bounded by the learned metric's own misfit (fig10).
    # Measured on this 16-member, 24x24-pixel study: fig10 0.63, errors 0.49-0.66 (the paper's
    # full study has fig10 0.34: a better metric gives a proportionally better placement)
    assert np.all(np.isfinite(error)) and np.median(error) < max(0.6, 2.0 * fig10), (error, fig10)
    # a member placed by rendering is exactly its embedded position (Gower reproduces MDS members)
    again = place_by_rendering(study, placer.phases[:3])
    assert np.allclose(again, placer.embedding[:3], atol=1e-6 * size)


@pytest.mark.slow
def test_place_cli_reports_the_embedding_position_and_the_posterior_interval_there(small_study, tmp_path, capsys):
    from slabfit.cli import main

    study, _ = small_study
    embedding = str(study / "embedding.json")
    assert main(["place", "hg:0.6", "--embedding", embedding, "--json"]) == 0
    single = json.loads(capsys.readouterr().out)["embedding"]
    assert len(single["position"]) == 2 and len(single["neighbours"]) == 5
    rng = np.random.default_rng(4)
    g = np.clip(rng.normal(0.6, 0.02, 200), 0.0, 0.99)
    best = {"family": "hg", "phase": "hg:0.6", "mean_cosine": 0.6, "C2": 0.36, "D_C": float(np.sqrt(3 / 1.28)),
            "posterior": {"samples": {"g": g.tolist(), "mean_cosine": g.tolist(), "C2": (g * g).tolist(),
                                      "D_C": np.sqrt(3.0 / (2.0 * (1.0 - g * g))).tolist()}}}
    (tmp_path / "fit.json").write_text(json.dumps({"best": best}))
    png = tmp_path / "space.png"
    assert main(["place", str(tmp_path / "fit.json"), "--embedding", embedding, "--json", "--png", str(png)]) == 0
    placed = json.loads(capsys.readouterr().out)["embedding"]
    assert len(placed["samples"]) == 200
    for k, axis in enumerate(("horizontal", "vertical")):
        lo, hi = placed["interval95"][axis]
        assert lo <= single["position"][k] <= hi
    assert png.stat().st_size > 30_000
    assert main(["place", "hg:0.6", "--embedding", str(tmp_path / "nope.json")]) == 2


def test_shipped_embedding_places_its_own_members_near_their_positions():
    """The laptop study shipped in analysis/data: members placed through the learned metric against
    their embedded positions. Measured: full Procrustes distance 0.45 (the paper's Fig. 10: 0.34);
    the learned metric is the limit, not Gower's formula (exact for rendered members, above)."""
    from analysis.out_of_sample import LearnedMetricPlacer
    from analysis.placement import SHIPPED_EMBEDDING, place
    from analysis.procrustes import procrustes_distance
    from analysis.study_report import read_embedding
    from renderer.phase import parse_phase

    data = read_embedding(SHIPPED_EMBEDDING)
    assert data["provenance"]["config"] == "laptop" and len(data["points"]) == 64
    placer = LearnedMetricPlacer.from_embedding(data)
    placed = placer.place(placer.phases)
    d = procrustes_distance(placer.embedding, placed, allow_reflection=True)
    assert d < 0.5, d
    e = placer.embedding
    size = np.sqrt(np.mean(np.sum((e - e.mean(axis=0)) ** 2, axis=1)))
    error = np.linalg.norm(placed - e, axis=1) / size
    assert np.median(error) < 0.45  # measured 0.36 of the RMS radius (90th percentile 0.70)
    # the placed points keep the axes' meaning (embedded: 0.90 and 0.95; placed: 0.85 and 0.91)
    c2 = np.array([p.C2 for p in placer.phases])
    dc = np.array([p.D_C for p in placer.phases])
    assert np.corrcoef(c2, placed[:, 1])[0, 1] > 0.8 and np.corrcoef(dc, placed[:, 0])[0, 1] > 0.85
    # placement uses the shipped embedding by default
    result = place(parse_phase(data["points"][10]["phase"])).embedding
    assert result["file"].endswith("study_embedding.json") and np.all(np.isfinite(result["position"]))
