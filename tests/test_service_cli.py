"""``slabfit keys``, ``slabfit serve`` (web server + supervised workers) as a technician's admin runs them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import httpx

from slabfit.cli import main
from tests.service_harness import SAMPLES, free_port, tiny_settings, upload, wait_for_job


def test_keys_create_prints_a_key_and_list_shows_its_lab_only_by_fingerprint(tmp_path, capsys):
    assert main(["keys", "--data-dir", str(tmp_path), "create", "Jade lab"]) == 0
    key = capsys.readouterr().out.strip()
    assert key.startswith("sfk_") and len(key) > 40
    assert main(["keys", "--data-dir", str(tmp_path), "list"]) == 0
    listing = capsys.readouterr().out
    assert "Jade lab" in listing and key not in listing
    assert main(["keys", "--data-dir", str(tmp_path), "revoke", key]) == 0
    assert main(["keys", "--data-dir", str(tmp_path), "revoke", "sfk_unknown"]) == 2
    assert "no such key" in capsys.readouterr().err


def test_serve_rejects_bad_settings_with_exit_status_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SLABFIT_PHOTONS", "lots")
    assert main(["serve", "--data-dir", str(tmp_path)]) == 2
    assert "SLABFIT_PHOTONS" in capsys.readouterr().err


def test_serve_runs_fits_with_its_workers_and_stops_cleanly_on_sigint(tmp_path):
    settings = tiny_settings(tmp_path / "data")
    env = {**os.environ, **settings.to_environment()}
    key = subprocess.run([sys.executable, "-m", "slabfit", "keys", "create", "Soap lab"], env=env,
                         capture_output=True, text=True, check=True).stdout.strip()
    port = free_port()
    log = open(tmp_path / "serve.log", "wb")
    server = subprocess.Popen([sys.executable, "-m", "slabfit", "serve", "--port", str(port), "--workers", "1"],
                              env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(url + "/api/health").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline and server.poll() is None, (tmp_path / "serve.log").read_text()
            time.sleep(0.2)
        with httpx.Client(base_url=url, headers={"X-API-Key": key}, timeout=60) as c:
            created = upload(c, SAMPLES / "soap_hg.dng", SAMPLES / "soap_hg.json")
            assert created.status_code == 201
            job = wait_for_job(c, created.json()["job"]["id"])
        assert job["state"] == "done", job
        server.send_signal(signal.SIGINT)
        assert server.wait(60) == 0
    finally:
        if server.poll() is None:
            server.kill()
        log.close()
    text = (tmp_path / "serve.log").read_text()
    assert "stopping after handing back" in text  # the pool's worker got SIGTERM and stopped
