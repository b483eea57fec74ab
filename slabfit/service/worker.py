"""The worker: takes fit jobs from the queue and runs them (``slabfit worker``).

Each job runs :func:`slabfit.fit_pipeline.fit_photo` on the stored photo,
writes the HTML report and the result JSON into ``data_dir/jobs/JOB_ID/``
and records the headline numbers (shape class, best phase, C-bar, C-bar^2,
D_C) on the acquisition. While it works, a heartbeat thread renews the
job's lease and the fit's progress messages are written to the job, so the
status page can show them.

Stopping: on SIGTERM or SIGINT the worker hands its job back to the queue
(at the next progress message) and exits; killed outright, its lease runs
out and another worker takes the job (``slabfit.service.job_queue``).
Input that cannot be fitted fails the job with the ingest's reason; an
unexpected exception fails it with the exception and its traceback in the
worker's log.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import socket
import threading
import time
import traceback
from pathlib import Path

from acquisition.measurement import AcquisitionError
from acquisition.sidecar import SidecarError
from slabfit.errors import InputError
from slabfit.service.blobs import BlobStore
from slabfit.service.database import Acquisition, Job, connect
from slabfit.service.job_queue import LeaseLost, claim, fail, finish, release, renew
from slabfit.service.settings import ServiceSettings

__all__ = ["Worker", "main", "job_folder"]

log = logging.getLogger("slabfit.worker")


class _Stopping(Exception):
    """Raised inside the fit's progress callback to abandon the job (the worker is stopping)."""


def strict_json(value):
    """``value`` with every non-finite float replaced by None (JSON that every parser reads)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    return value


def job_folder(data_dir: Path, job_id: str) -> Path:
    """Where a job's report and result live (the id is ours: 32 hex digits)."""
    if not (len(job_id) == 32 and all(c in "0123456789abcdef" for c in job_id)):
        raise ValueError(f"not a job id: {job_id!r}")
    return Path(data_dir) / "jobs" / job_id


class Worker:
    """Runs jobs from the database in ``settings`` until stopped."""

    def __init__(self, settings: ServiceSettings, worker_id: str | None = None):
        self.settings = settings
        self.worker_id = worker_id or f"{socket.gethostname()}:{os.getpid()}"
        self.engine, self.sessions = connect(settings.database_url)
        self.blobs = BlobStore(settings.data_dir / "blobs")
        self.stop = threading.Event()

    def run(self, max_jobs: int | None = None, idle_exit_seconds: float | None = None) -> int:
        """Work until stopped (or ``max_jobs`` done, or idle for ``idle_exit_seconds``); returns jobs run."""
        done, idle_since = 0, time.monotonic()
        while not self.stop.is_set():
            with self.sessions() as session:
                job = claim(session, self.worker_id, self.settings.lease_seconds, self.settings.max_attempts)
            if job is None:
                if idle_exit_seconds is not None and time.monotonic() - idle_since > idle_exit_seconds:
                    break
                self.stop.wait(self.settings.poll_seconds)
                continue
            self.run_job(job.id)
            done += 1
            idle_since = time.monotonic()
            if max_jobs is not None and done >= max_jobs:
                break
        self.engine.dispose()
        return done

    def run_job(self, job_id: str) -> None:
        """Run one claimed job to done, failed or handed back."""
        lost = threading.Event()
        beat_stop = threading.Event()
        progress_state = {"stage": "starting", "message": "loading the photo"}

        def heartbeat():
            interval = max(self.settings.lease_seconds / 4.0, 0.05)
            while not beat_stop.wait(interval):
                try:
                    with self.sessions() as s:
                        renew(s, job_id, self.worker_id, self.settings.lease_seconds,
                              progress_state["stage"], progress_state["message"])
                except LeaseLost:
                    lost.set()
                    return
                except Exception:  # noqa: BLE001 - a database hiccup: try again next beat
                    log.warning("heartbeat for job %s failed:\n%s", job_id, traceback.format_exc())

        def progress(info: dict):
            progress_state["stage"] = str(info.get("stage", "fit"))
            progress_state["message"] = str(info.get("message", ""))
            if self.stop.is_set():
                raise _Stopping()
            if lost.is_set():
                raise LeaseLost(job_id)

        beat = threading.Thread(target=heartbeat, name=f"lease-{job_id[:8]}", daemon=True)
        beat.start()
        try:
            result, summary, has_report = self._fit(job_id, progress)
            with self.sessions() as s:
                finish(s, job_id, self.worker_id, json.dumps(strict_json(result), allow_nan=False), has_report, summary)
            log.info("job %s done", job_id)
        except _Stopping:
            with self.sessions() as s:
                release(s, job_id, self.worker_id)
            log.info("job %s handed back: the worker is stopping", job_id)
        except LeaseLost:
            log.warning("job %s: lease lost to another worker; dropping it", job_id)
        except (AcquisitionError, SidecarError, InputError, ValueError) as err:
            with self.sessions() as s:
                fail(s, job_id, self.worker_id, str(err))
            log.info("job %s failed: %s", job_id, err)
        except Exception as err:  # noqa: BLE001 - any other failure is recorded, never lost
            log.error("job %s: internal error\n%s", job_id, traceback.format_exc())
            with self.sessions() as s:
                fail(s, job_id, self.worker_id, f"internal error: {type(err).__name__}: {err}")
        finally:
            beat_stop.set()
            beat.join()

    def _fit(self, job_id: str, progress) -> tuple[dict, dict, bool]:
        from acquisition.load import load_measurement
        from analysis.placement import place, place_posterior
        from renderer.phase import parse_phase
        from slabfit.fit_pipeline import fit_photo, parse_family_list, write_report
        from slabfit.service.uploads import materialise

        with self.sessions() as s:
            job = s.get(Job, job_id)
            acq = s.get(Acquisition, job.acquisition_id)
        folder = job_folder(self.settings.data_dir, job_id)
        photo, sidecar = materialise(self.blobs, acq.photo_sha256, acq.sidecar_sha256, folder)
        measurement = load_measurement(photo, sidecar)
        started = time.perf_counter()
        outcome = fit_photo(measurement, parse_family_list(acq.families), fit_medium=acq.fit_medium,
                            photons=self.settings.photons, evaluations=self.settings.evaluations,
                            posterior=acq.posterior, progress=progress)
        has_report = False
        if outcome.contours is not None:
            progress({"stage": "report", "message": "writing the report"})
            write_report(folder / "report.html", measurement, outcome, self.settings.photons,
                         title=acq.original_name or f"acquisition {acq.id}")
            has_report = True
        best = outcome.report.best
        phase = parse_phase(best["phase"])
        post = outcome.posterior
        placement = (place_posterior(phase, best["family"], post.samples) if post is not None
                     else place(phase)).to_dict()
        result = {"job_id": job_id, "acquisition_id": acq.id, "fit": json.loads(outcome.report.to_json()),
                  "contours": outcome.contours.to_dict() if outcome.contours is not None else None,
                  "placement": placement, "seconds": time.perf_counter() - started}
        (folder / "result.json").write_text(json.dumps(strict_json(result), allow_nan=False))
        summary = {"shape_class": outcome.report.shape_class, "best_phase": best["phase"],
                   "mean_cosine": best["mean_cosine"], "C2": best["C2"], "D_C": best["D_C"]}
        return result, summary, has_report


def main(argv: list[str] | None = None) -> int:
    """``python -m slabfit.service.worker``: one worker on the settings from the environment."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    worker = Worker(ServiceSettings.from_environment())

    def stop(signum, _frame):
        log.info("signal %d: stopping after handing back the current job", signum)
        worker.stop.set()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    log.info("worker %s on %s", worker.worker_id, worker.settings.database_url.split("@")[-1])
    worker.run()
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
