"""A real slabfit service for tests: uvicorn on a free port, worker processes, a fresh data folder.

The web server runs in a thread of the test process (so tests can stop and
restart it); workers are real ``python -m slabfit.service.worker``
processes, so killing one is a real crash. Fits are made tiny (one family,
4000 photons, 8 renders a stage, no posterior) so a job takes seconds.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import uvicorn

from slabfit.service.api_keys import create_key
from slabfit.service.app import create_app
from slabfit.service.database import connect
from slabfit.service.settings import ServiceSettings

SAMPLES = Path(__file__).resolve().parents[1] / "samples"


def tiny_settings(data_dir, database_url: str = "", **changes) -> ServiceSettings:
    base = dict(data_dir=data_dir, database_url=database_url, families="hg", photons=4000, evaluations=8,
                posterior=False, lease_seconds=3.0, poll_seconds=0.1, max_upload_bytes=20 * 2**20)
    base.update(changes)
    return ServiceSettings(**base)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Service:
    """One service: start/stop the web server and worker processes independently."""

    def __init__(self, settings: ServiceSettings):
        self.settings = settings
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.server: uvicorn.Server | None = None
        self.thread: threading.Thread | None = None
        self.workers: list[subprocess.Popen] = []

    # ---- web server ---------------------------------------------------------------------------
    def start_web(self) -> "Service":
        config = uvicorn.Config(create_app(self.settings), host="127.0.0.1", port=self.port, log_level="warning")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("the web server did not start")
            time.sleep(0.05)
        return self

    def stop_web(self) -> None:
        if self.server is not None:
            self.server.should_exit = True
            self.thread.join(30)
            self.server = None

    # ---- workers ------------------------------------------------------------------------------
    def start_worker(self) -> subprocess.Popen:
        env = {**os.environ, **self.settings.to_environment()}
        log = open(Path(self.settings.data_dir) / f"worker-{len(self.workers)}.log", "wb")
        proc = subprocess.Popen([sys.executable, "-m", "slabfit.service.worker"], env=env,
                                stdout=log, stderr=subprocess.STDOUT)
        log.close()
        self.workers.append(proc)
        return proc

    def stop_workers(self, sig=signal.SIGTERM) -> None:
        for proc in self.workers:
            if proc.poll() is None:
                proc.send_signal(sig)
        for proc in self.workers:
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.workers = []

    def close(self) -> None:
        self.stop_workers(signal.SIGKILL)
        self.stop_web()

    # ---- helpers ------------------------------------------------------------------------------
    def new_key(self, lab: str) -> str:
        engine, sessions = connect(self.settings.database_url)
        try:
            with sessions() as s:
                return create_key(s, lab)
        finally:
            engine.dispose()

    def client(self, key: str | None = None) -> httpx.Client:
        headers = {"X-API-Key": key} if key else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=60)


def upload(client: httpx.Client, photo: Path, sidecar: Path, photo_name: str | None = None, **fields):
    with open(photo, "rb") as p, open(sidecar, "rb") as j:
        return client.post("/api/acquisitions", files={"photo": (photo_name or photo.name, p),
                                                        "sidecar": ("photo.json", j)},
                           data={k: str(v).lower() if isinstance(v, bool) else v for k, v in fields.items()})


def wait_for_job(client: httpx.Client, job_id: str, states=("done", "failed"), timeout_s: float = 240) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        job = client.get(f"/api/jobs/{job_id}").json()
        if job["state"] in states:
            return job
        if time.monotonic() > deadline:
            raise TimeoutError(f"job {job_id} still {job['state']} after {timeout_s} s: {job}")
        time.sleep(0.1)
