"""The service process: the web server (uvicorn) and its supervised worker processes.

Workers are separate processes (a fit holds a core for minutes; the web
server must stay responsive). A worker that dies is started again after a
pause; its job comes back to the queue when its lease runs out. On shutdown
the workers get SIGTERM and hand their jobs back, so a restarted service
resumes them.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading
import time

from slabfit.service.settings import ServiceSettings

__all__ = ["WorkerPool", "serve"]

log = logging.getLogger("slabfit.service")


class WorkerPool:
    """``count`` worker processes (``python -m slabfit.service.worker``), restarted when they die."""

    def __init__(self, settings: ServiceSettings, count: int, restart_pause_seconds: float = 2.0):
        self.settings, self.count, self.pause = settings, count, restart_pause_seconds
        self.processes: list[subprocess.Popen] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._supervise, name="worker-pool", daemon=True)

    def _spawn(self) -> subprocess.Popen:
        env = {**os.environ, **self.settings.to_environment()}
        return subprocess.Popen([sys.executable, "-m", "slabfit.service.worker"], env=env)

    def start(self) -> "WorkerPool":
        self.processes = [self._spawn() for _ in range(self.count)]
        self._thread.start()
        return self

    def _supervise(self) -> None:
        while not self._stop.wait(self.pause):
            for i, proc in enumerate(self.processes):
                if proc.poll() is not None and not self._stop.is_set():
                    log.warning("worker %d (pid %d) exited with %s; starting another", i, proc.pid,
                                proc.returncode)
                    self.processes[i] = self._spawn()

    def stop(self, timeout_seconds: float = 30.0) -> None:
        """SIGTERM every worker (they hand their jobs back), then wait; kill what is left."""
        self._stop.set()
        for proc in self.processes:
            if proc.poll() is None:
                proc.terminate()
        deadline = time.monotonic() + timeout_seconds
        for proc in self.processes:
            try:
                proc.wait(max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def serve(settings: ServiceSettings, host: str = "127.0.0.1", port: int = 8000, workers: int = 1) -> None:
    """Run the web server in this process and ``workers`` worker processes until interrupted."""
    import uvicorn

    from slabfit.service.app import create_app

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    app = create_app(settings)
    pool = WorkerPool(settings, workers).start() if workers > 0 else None
    try:
        uvicorn.run(app, host=host, port=port, log_level="info")
    finally:
        if pool is not None:
            pool.stop()
