"""The job queue never loses a job: exclusive claims, leases, restarts of the worker and of the service."""

from __future__ import annotations

import signal
import threading
import time

import pytest

from slabfit.service.database import Acquisition, Job, Lab, connect
from slabfit.service.job_queue import LeaseLost, claim, enqueue, finish, release, renew
from tests.service_harness import SAMPLES, Service, tiny_settings, upload, wait_for_job

DNG, SIDECAR = SAMPLES / "soap_hg.dng", SAMPLES / "soap_hg.json"


def _queue_with(sessions, n_jobs: int) -> list[str]:
    with sessions() as s:
        lab = Lab(name="lab")
        s.add(lab)
        s.flush()
        ids = []
        for i in range(n_jobs):
            acq = Acquisition(lab_id=lab.id, photo_sha256=f"{i:064x}", sidecar_sha256="0" * 64,
                              photo_format="raw", photo_bytes=1)
            s.add(acq)
            s.commit()
            ids.append(enqueue(s, acq).id)
    return ids


def claim_concurrently(sessions, workers: int = 4) -> dict[str, list[str]]:
    """Job id -> the workers that claimed it, with ``workers`` threads claiming until the queue is empty."""
    claimed: dict[str, list[str]] = {}
    lock = threading.Lock()

    def worker(name):
        while True:
            with sessions() as s:
                job = claim(s, name, lease_seconds=60, max_attempts=3)
            if job is None:
                return
            with lock:
                claimed.setdefault(job.id, []).append(name)

    threads = [threading.Thread(target=worker, args=(f"w{i}",)) for i in range(workers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return claimed


def test_concurrent_claims_give_every_job_to_exactly_one_worker(tmp_path):
    engine, sessions = connect(f"sqlite:///{tmp_path / 'q.sqlite'}")
    ids = _queue_with(sessions, 30)
    claimed = claim_concurrently(sessions)
    assert sorted(claimed) == sorted(ids)
    assert all(len(v) == 1 for v in claimed.values())
    engine.dispose()


def test_an_expired_lease_lets_another_worker_take_the_job_and_the_first_loses_it(tmp_path):
    engine, sessions = connect(f"sqlite:///{tmp_path / 'q.sqlite'}")
    (job_id,) = _queue_with(sessions, 1)
    with sessions() as s:
        assert claim(s, "a", lease_seconds=0.2, max_attempts=3).id == job_id
        assert claim(s, "b", lease_seconds=60, max_attempts=3) is None  # lease still held
    time.sleep(0.3)
    with sessions() as s:
        taken = claim(s, "b", lease_seconds=60, max_attempts=3)
        assert taken.id == job_id and taken.attempts == 2
        with pytest.raises(LeaseLost):
            renew(s, job_id, "a", 60)
        with pytest.raises(LeaseLost):
            finish(s, job_id, "a", "{}", False, {})
        finish(s, job_id, "b", "{}", False, {"shape_class": "teardrop"})
        assert s.get(Job, job_id, populate_existing=True).state == "done"
    engine.dispose()


def test_a_job_that_keeps_killing_its_worker_is_failed_with_the_reason(tmp_path):
    engine, sessions = connect(f"sqlite:///{tmp_path / 'q.sqlite'}")
    (job_id,) = _queue_with(sessions, 1)
    for attempt in range(3):
        with sessions() as s:
            assert claim(s, f"w{attempt}", lease_seconds=0.05, max_attempts=3).id == job_id
        time.sleep(0.1)  # the worker "died": its lease runs out
    with sessions() as s:
        assert claim(s, "w3", lease_seconds=60, max_attempts=3) is None
        job = s.get(Job, job_id, populate_existing=True)
    assert job.state == "failed" and "3 times" in job.error
    engine.dispose()


def test_a_released_job_goes_back_to_the_queue_without_counting_the_attempt(tmp_path):
    engine, sessions = connect(f"sqlite:///{tmp_path / 'q.sqlite'}")
    (job_id,) = _queue_with(sessions, 1)
    with sessions() as s:
        claim(s, "a", lease_seconds=60, max_attempts=3)
        release(s, job_id, "a")
        again = claim(s, "b", lease_seconds=60, max_attempts=3)
    assert again.id == job_id and again.attempts == 1
    engine.dispose()


@pytest.fixture
def service(tmp_path):
    # 3-s leases, and fits made a little longer (more photons) so a kill lands mid-fit
    svc = Service(tiny_settings(tmp_path / "data", photons=4000, evaluations=6, lease_seconds=3.0))
    svc.start_web()
    yield svc
    svc.close()


def _wait_running(client, job_id, timeout_s=120):
    return wait_for_job(client, job_id, states=("running",), timeout_s=timeout_s)


def test_killed_worker_mid_job_the_job_is_rerun_by_the_next_worker(service):
    key = service.new_key("lab")
    first = service.start_worker()
    with service.client(key) as c:
        job_id = upload(c, DNG, SIDECAR).json()["job"]["id"]
        _wait_running(c, job_id)
        first.send_signal(signal.SIGKILL)  # a crash: no chance to hand the job back
        first.wait(30)
        assert c.get(f"/api/jobs/{job_id}").json()["state"] == "running"  # still leased to the dead one
        service.start_worker()
        job = wait_for_job(c, job_id)
    assert job["state"] == "done", job
    assert job["attempts"] == 2


def test_stopped_worker_hands_its_job_back_and_a_restarted_service_finishes_it(service):
    key = service.new_key("lab")
    worker = service.start_worker()
    with service.client(key) as c:
        job_id = upload(c, DNG, SIDECAR).json()["job"]["id"]
        _wait_running(c, job_id)
    worker.send_signal(signal.SIGTERM)  # polite stop: the job goes back to the queue at once
    assert worker.wait(60) == 0
    service.stop_web()  # and the whole service goes down
    service.start_web()
    with service.client(key) as c:
        job = c.get(f"/api/jobs/{job_id}").json()
        assert job["state"] == "queued" and "stopped" in job["message"]
        service.start_worker()
        job = wait_for_job(c, job_id)
    assert job["state"] == "done" and job["attempts"] == 1
