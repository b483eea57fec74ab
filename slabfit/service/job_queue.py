"""The job queue, kept in the database so that no job is lost.

A worker *claims* a job by a conditional UPDATE (only one worker can win it,
on SQLite and on PostgreSQL alike) and holds a *lease* that it renews while
it works. If the worker dies (killed, machine restarted) the lease runs out
and the next worker to look takes the job again; a worker that is stopped
politely hands its job straight back. A job that has taken down its worker
``max_attempts`` times is marked failed with that reason, so one poisonous
upload cannot stop the queue.
"""

from __future__ import annotations

import time

from sqlalchemy import and_, or_, select, update

from slabfit.service.database import Acquisition, Job

__all__ = ["enqueue", "claim", "renew", "finish", "fail", "release", "LeaseLost"]


class LeaseLost(RuntimeError):
    """The worker no longer holds the job's lease (another worker took it)."""


def enqueue(session, acquisition: Acquisition) -> Job:
    job = Job(acquisition_id=acquisition.id)
    session.add(job)
    session.commit()
    return job


def _claimable(now: float):
    return or_(Job.state == "queued", and_(Job.state == "running", Job.lease_until < now))


def claim(session, worker_id: str, lease_seconds: float, max_attempts: int) -> Job | None:
    """Take the oldest claimable job for ``worker_id``, or None when there is none."""
    now = time.time()
    # a running job whose worker died max_attempts times: give up on it, with the reason
    session.execute(update(Job).where(Job.state == "running", Job.lease_until < now,
                                      Job.attempts >= max_attempts)
                    .values(state="failed", finished_at=now, stage="failed", lease_until=None,
                            error=f"the fit stopped its worker {max_attempts} times; not retried",
                            message="failed"))
    session.commit()
    while True:
        candidate = session.scalar(select(Job.id).where(_claimable(now)).order_by(Job.created_at).limit(1))
        if candidate is None:
            return None
        won = session.execute(
            update(Job).where(Job.id == candidate, _claimable(now))
            .values(state="running", worker_id=worker_id, lease_until=now + lease_seconds,
                    attempts=Job.attempts + 1, started_at=now, stage="starting",
                    message=f"picked up by worker {worker_id}")).rowcount
        session.commit()
        if won == 1:
            return session.get(Job, candidate, populate_existing=True)
        now = time.time()  # another worker won it: look again


def _held(job_id: str, worker_id: str):
    return and_(Job.id == job_id, Job.worker_id == worker_id, Job.state == "running")


def renew(session, job_id: str, worker_id: str, lease_seconds: float,
          stage: str | None = None, message: str | None = None) -> None:
    """Extend the lease (and record progress); raises :class:`LeaseLost` if the job was taken."""
    values: dict = {"lease_until": time.time() + lease_seconds}
    if stage is not None:
        values["stage"] = stage[:32]
    if message is not None:
        values["message"] = message[:500]
    changed = session.execute(update(Job).where(_held(job_id, worker_id)).values(**values)).rowcount
    session.commit()
    if changed != 1:
        raise LeaseLost(f"job {job_id} is no longer held by worker {worker_id}")


def finish(session, job_id: str, worker_id: str, result_json: str, has_report: bool, summary: dict) -> None:
    """Mark the job done and copy the headline numbers onto its acquisition."""
    now = time.time()
    changed = session.execute(update(Job).where(_held(job_id, worker_id)).values(
        state="done", finished_at=now, lease_until=None, stage="done", message="done",
        result_json=result_json, has_report=has_report)).rowcount
    if changed != 1:
        session.rollback()
        raise LeaseLost(f"job {job_id} is no longer held by worker {worker_id}")
    job = session.get(Job, job_id)
    session.execute(update(Acquisition).where(Acquisition.id == job.acquisition_id).values(**summary))
    session.commit()


def fail(session, job_id: str, worker_id: str, error: str) -> None:
    """Mark the job failed with ``error`` (bad input, or a fit that cannot run)."""
    session.execute(update(Job).where(_held(job_id, worker_id)).values(
        state="failed", finished_at=time.time(), lease_until=None, stage="failed", message="failed",
        error=error[:4000]))
    session.commit()


def release(session, job_id: str, worker_id: str) -> None:
    """Hand a job back to the queue (the worker is stopping); its attempt is not counted."""
    session.execute(update(Job).where(_held(job_id, worker_id)).values(
        state="queued", worker_id=None, lease_until=None, attempts=Job.attempts - 1, stage="queued",
        message="waiting for a worker (the last one stopped)"))
    session.commit()
