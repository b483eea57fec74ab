"""The triplet experiment served over HTTP: sessions, answers saved once, resume, export, simulated observers."""

from __future__ import annotations

import csv
import io
import json
import time

import numpy as np
import pytest
from sqlalchemy import func, select

from analysis.stimuli import StimulusSet
from analysis.triplet_design import make_design
from slabfit.cli import main
from slabfit.service.blobs import BlobStore
from slabfit.service.database import Lab, Response, connect
from slabfit.service.experiments import EXPORT_COLUMNS, create_experiment
from slabfit.service.simulated_observer import simulate_observer
from tests.experiment_harness import known_stimuli
from tests.service_harness import Service, tiny_settings


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    svc = Service(tiny_settings(tmp_path_factory.mktemp("experiment"))).start_web()
    yield svc
    svc.close()


@pytest.fixture(scope="module")
def key(service):
    return service.new_key("Vision lab")


def _create(service, stimuli, **design_args):
    engine, sessions = connect(service.settings.database_url)
    try:
        with sessions() as s:
            lab = s.scalar(select(Lab).where(Lab.name == "Vision lab"))
            exp = create_experiment(s, BlobStore(service.settings.data_dir / "blobs"), lab, stimuli,
                                    make_design(len(stimuli), **design_args), "test")
            return exp.id
    finally:
        engine.dispose()


def _observers(client, experiment_id):
    return client.get(f"/api/experiments/{experiment_id}").json()["observers"]


def _stored_responses(service, observer_id):
    engine, sessions = connect(service.settings.database_url)
    try:
        with sessions() as s:
            return list(s.scalars(select(Response.position).where(Response.observer_id == observer_id)
                                  .order_by(Response.position)))
    finally:
        engine.dispose()


def test_stimulus_set_round_trips_its_folder_with_one_clipping_value(tmp_path):
    stimuli = known_stimuli(6)
    stimuli.save(tmp_path / "set")
    back = StimulusSet.load(tmp_path / "set")
    assert back.phases == stimuli.phases and back.coordinates == stimuli.coordinates
    assert all(np.array_equal(a, b) for a, b in zip(back.images, stimuli.images))
    # one clipping value for the set: the brightest stimulus saturates, the dimmest does not
    peaks = [int(im.max()) for im in back.images]
    assert max(peaks) == 255 and min(peaks) < 255


def test_answers_are_saved_once_and_a_session_resumes_where_it_stopped(service, key):
    stimuli = known_stimuli(8)
    exp = _create(service, stimuli, observers=1, trials_per_observer=40, practice_trials=5, block_size=10)
    with service.client(key) as c:
        (obs,) = _observers(c, exp)
        oid = obs["observer_id"]
        state = c.get(f"/api/observe/{oid}/state").json()
        assert state == {"n_trials": 45, "next_position": 0, "answered": 0, "practice_trials": 5,
                         "block_size": 10, "blocks": 4, "done": False}
        first = simulate_observer(service.url, oid, stimuli.judging_distances(), 0.0, stop_after=17)
        assert first == {"answered": 17, "duplicates": 0, "next_position": 17}
        # the browser resends the last answer (a retry after a lost reply): stored once, the first stands
        again = c.post(f"/api/observe/{oid}/responses", json={"position": 16, "key": "q", "response_ms": 900,
                                                                "shown_at": time.time(), "answered_at": time.time()})
        assert again.json() == {"saved": False, "duplicate": True, "next_position": 17}
        assert c.get(f"/api/observe/{oid}/state").json()["next_position"] == 17
        rest = simulate_observer(service.url, oid, stimuli.judging_distances(), 0.0)
        assert rest == {"answered": 28, "duplicates": 0, "next_position": 45}
        assert c.get(f"/api/observe/{oid}/state").json()["done"] is True
    assert _stored_responses(service, oid) == list(range(45))


def test_bad_answers_are_422_and_unknown_sessions_404(service, key):
    exp = _create(service, known_stimuli(5), observers=1, trials_per_observer=10, practice_trials=0)
    with service.client(key) as c:
        oid = _observers(c, exp)[0]["observer_id"]
        ok = {"position": 0, "key": "q", "response_ms": 1.0, "shown_at": 1.0, "answered_at": 2.0}
        assert c.post(f"/api/observe/{oid}/responses", json=ok | {"key": "x"}).status_code == 422
        assert c.post(f"/api/observe/{oid}/responses", json=ok | {"position": 10}).status_code == 422
        assert c.post(f"/api/observe/{oid}/responses", json=ok | {"response_ms": -1}).status_code == 422
        assert c.post(f"/api/observe/{'0' * 32}/responses", json=ok).status_code == 404
        assert c.get(f"/api/observe/{oid}/stimuli/99.png").status_code == 404
        png = c.get(f"/api/observe/{oid}/stimuli/0.png")
        assert png.status_code == 200 and png.content.startswith(b"\x89PNG")
    with service.client(service.new_key("Other lab")) as other:
        assert other.get(f"/api/experiments/{exp}").status_code == 404
        assert other.get("/api/experiments").json()["experiments"] == []


def test_export_has_every_answer_with_its_trial_and_positions(service, key):
    stimuli = known_stimuli(6)
    exp = _create(service, stimuli, observers=2, trials_per_observer=15, practice_trials=2, catch_per_observer=2)
    with service.client(key) as c:
        for o in _observers(c, exp):
            simulate_observer(service.url, o["observer_id"], stimuli.judging_distances(), 0.0)
        text = c.get(f"/api/experiments/{exp}/responses", params={"format": "csv"}).text
        data = c.get(f"/api/experiments/{exp}/responses", params={"format": "json"}).json()
        assert c.get(f"/api/experiments/{exp}/responses", params={"format": "xml"}).status_code == 422
    rows = list(csv.DictReader(io.StringIO(text)))
    assert tuple(rows[0]) == EXPORT_COLUMNS and len(rows) == 2 * (15 + 2 + 2)
    assert len(data["responses"]) == len(rows) and data["stimuli"]["phases"] == stimuli.phases
    # zero-noise simulated observers always pick the reference in a catch trial
    catches = [r for r in data["responses"] if r["kind"] == "catch"]
    assert catches and all((r["left"] if r["choice"] == "left" else r["right"]) == r["reference"] for r in catches)


def test_simulated_experiment_end_to_end_recovers_the_known_configuration(service, key, tmp_path):
    """Zero noise through the whole API: export, then analyse (near-perfect recovery)."""
    stimuli = known_stimuli(10, seed=3)
    exp = _create(service, stimuli, observers=3, trials_per_observer=120, practice_trials=0, seed=1)
    with service.client(key) as c:
        for n, o in enumerate(_observers(c, exp)):
            simulate_observer(service.url, o["observer_id"], stimuli.judging_distances(), 0.0, seed=n)
        (tmp_path / "responses.json").write_text(
            c.get(f"/api/experiments/{exp}/responses", params={"format": "json"}).text)
    assert main(["experiment", "analyse", str(tmp_path / "responses.json"), "--out", str(tmp_path / "out"),
                 "--bootstrap", "0"]) == 0
    result = json.loads((tmp_path / "out" / "analysis.json").read_text())
    assert result["n_judgements"] == 360
    assert result["heldout_accuracy"] > 0.9
    # 360 noise-free judgements on 10 points pin the configuration down closely (measured ~0.03)
    assert result["comparison"]["procrustes_distance"] < 0.12
    assert 0.8 < result["baselines"]["STE"]["heldout_accuracy"] <= 1.0  # cblearn runs here
    assert (tmp_path / "out" / "embedding.png").stat().st_size > 5000
    assert "Procrustes" in (tmp_path / "out" / "summary.md").read_text()


def test_consistency_group_on_the_experimenter_page_and_api(service, key):
    stimuli = known_stimuli(8, seed=4)
    exp = _create(service, stimuli, observers=0, consistency_observers=4, consistency_trials=150,
                  practice_trials=0, seed=2)
    with service.client(key) as c:
        for n, o in enumerate(_observers(c, exp)):
            simulate_observer(service.url, o["observer_id"], stimuli.judging_distances(), 0.15, seed=10 + n)
        info = c.get(f"/api/experiments/{exp}").json()
        c.cookies.set("slabfit_key", key)
        page = c.get(f"/experiments/{exp}")
    cons = info["consistency"]
    # 4 observers, each flipping 15 %: expected agreement with the majority 0.834 (binomial)
    assert cons["observers"] == 4 and cons["triplets"] == 150
    assert cons["consistency"] == pytest.approx(0.834, abs=0.04) and cons["log10_p_chi2"] < -2
    assert page.status_code == 200 and "Consistency group" in page.text and "150 / 150" in page.text


def test_cli_create_prints_links_and_export_writes_the_responses(service, key, tmp_path, capsys):
    stimuli = known_stimuli(5)
    stimuli.save(tmp_path / "set")
    data_dir = str(service.settings.data_dir)
    assert main(["experiment", "create", str(tmp_path / "set"), "--lab", "Vision lab", "--observers", "2",
                 "--trials", "12", "--practice", "0", "--data-dir", data_dir]) == 0
    out = capsys.readouterr().out
    exp = out.split()[1].rstrip(":")
    links = [line.split()[-1] for line in out.splitlines() if "/observe/" in line]
    assert len(links) == 2
    assert main(["experiment", "create", str(tmp_path / "set"), "--lab", "Nobody", "--data-dir", data_dir]) == 2
    assert "no lab named" in capsys.readouterr().err
    assert main(["experiment", "export", exp, "-o", str(tmp_path / "r.csv"), "--data-dir", data_dir]) == 0
    assert (tmp_path / "r.csv").read_text().startswith("experiment_id,")


def test_analyse_refuses_too_few_judgements_with_exit_status_2(tmp_path, capsys):
    (tmp_path / "r.csv").write_text(",".join(EXPORT_COLUMNS) + "\n")
    assert main(["experiment", "analyse", str(tmp_path / "r.csv"), "--out", str(tmp_path / "o")]) == 2
    assert "too few" in capsys.readouterr().err


def test_count_of_stored_rows_matches_answers(service):
    engine, sessions = connect(service.settings.database_url)
    with sessions() as s:
        total = s.scalar(select(func.count()).select_from(Response))
        distinct = s.scalar(select(func.count()).select_from(
            select(Response.observer_id, Response.position).distinct().subquery()))
    engine.dispose()
    assert total == distinct  # never two answers for one trial


def test_stimuli_come_from_a_finished_study_and_feed_an_experiment(mi, service, key, tmp_path, capsys):
    """Study (tiny, one scene) -> its K exemplars as a stimulus set -> an experiment -> simulated -> analysed."""
    from analysis.study import run_study
    from analysis.study_config import StudyConfig
    from tests.test_study_pipeline import SMALL_RENDER, _config_dict

    config = StudyConfig.from_dict(_config_dict(count=8, scenes=("base",),
                                                render={**SMALL_RENDER, "width": 16, "height": 16}))
    study = tmp_path / "study"
    result = run_study(config, study, workers=1)
    stimuli = StimulusSet.load(study)  # a study folder is read as its exemplars
    assert stimuli.phases == result.exemplars["phases"] and len(stimuli) == 3
    assert stimuli.source["scene"] == "base" and stimuli.images[0].shape == (16, 16)
    d = np.asarray(stimuli.distances)
    assert np.allclose(d, d.T) and np.all(np.diag(d) == 0) and np.all(d[~np.eye(3, dtype=bool)] > 0)
    data_dir = str(service.settings.data_dir)
    assert main(["experiment", "create", str(study), "--lab", "Vision lab", "--observers", "1",
                 "--trials", "3", "--practice", "0", "--data-dir", data_dir]) == 0
    exp = capsys.readouterr().out.split()[1].rstrip(":")
    with service.client(key) as c:
        (obs,) = _observers(c, exp)
        assert simulate_observer(service.url, obs["observer_id"], stimuli.judging_distances(), 0.0)["answered"] == 3
        export = c.get(f"/api/experiments/{exp}/responses", params={"format": "json"}).json()
    assert export["stimuli"]["source"]["study_indices"] == result.exemplars["indices"]


def test_simulated_observers_at_the_papers_consistency_through_the_cli(service, key, tmp_path, capsys):
    """76 % consistency (the paper's 75.94 %): accuracy near the ceiling the noise allows, shape recovered."""
    stimuli = known_stimuli(12, seed=7)
    exp = _create(service, stimuli, observers=4, trials_per_observer=660, practice_trials=0,
                  consistency_observers=8, consistency_trials=150, seed=3)
    assert main(["experiment", "simulate", exp, "--url", service.url, "--key", key, "--consistency", "0.7594",
                 "--seed", "1"]) == 0
    flip = float(capsys.readouterr().out.split()[-1])
    data_dir = str(service.settings.data_dir)
    assert main(["experiment", "export", exp, "-o", str(tmp_path / "r.json"), "--data-dir", data_dir]) == 0
    assert main(["experiment", "analyse", str(tmp_path / "r.json"), "--out", str(tmp_path / "out"),
                 "--bootstrap", "2", "--no-baselines"]) == 0
    result = json.loads((tmp_path / "out" / "analysis.json").read_text())
    ceiling = 1.0 - flip  # a perfect model agrees with a noisy judgement at most this often
    assert ceiling - 0.06 < result["heldout_accuracy"] <= ceiling + 0.04, (result["heldout_accuracy"], ceiling)
    # measured: Procrustes ~0.1 from 3,840 noisy judgements on 12 points
    assert result["comparison"]["procrustes_distance"] < 0.3
    # the consistency group has the paper's 8 observers: 75.94 % up to 150 triplets' sampling error
    assert result["consistency"]["observers"] == 8
    assert result["consistency"]["consistency"] == pytest.approx(0.7594, abs=0.04)
    assert result["consistency"]["log10_p_chi2"] < -2
    assert len(result["bootstrap"]["procrustes_distances"]) == 2
