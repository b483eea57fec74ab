"""The service on a real PostgreSQL server (a throw-away cluster started here; skipped without one).

``setup.sh`` installs Debian's postgresql, so CI runs these. The cluster
lives in a temporary folder, listens only on a Unix socket there, and is
stopped and deleted afterwards. As root, the server runs as the
``postgres`` user (PostgreSQL refuses to run as root).
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

from slabfit.service.database import connect
from tests.service_harness import SAMPLES, Service, tiny_settings, upload, wait_for_job


def _bin_dir() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    return Path(initdb).parent if initdb else None


@pytest.fixture(scope="module")
def postgres_url():
    bin_dir = _bin_dir()
    if bin_dir is None:
        pytest.skip("no PostgreSQL server installed (setup.sh installs Debian's postgresql)")
    run_as: list[str] = []
    folder = Path(tempfile.mkdtemp(prefix="slabfit-pg-"))
    if os.geteuid() == 0:
        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and there is no `postgres` user to run the server")
        os.chown(folder, user.pw_uid, user.pw_gid)
        run_as = ["runuser", "-u", "postgres", "--"]
    data = folder / "data"
    try:
        subprocess.run(run_as + [str(bin_dir / "initdb"), "-D", str(data), "-A", "trust", "-U", "slabfit"],
                       check=True, capture_output=True)
        subprocess.run(run_as + [str(bin_dir / "pg_ctl"), "-D", str(data), "-l", str(folder / "log"), "-w",
                                 "-o", f"-k {folder} -c listen_addresses='' -p 5499", "start"],
                       check=True, capture_output=True)
        subprocess.run(run_as + [str(bin_dir / "createdb"), "-h", str(folder), "-p", "5499", "-U", "slabfit",
                                 "slabfit"], check=True, capture_output=True)
    except subprocess.CalledProcessError as err:
        shutil.rmtree(folder, ignore_errors=True)
        pytest.fail(f"could not start a PostgreSQL server: {err.stderr.decode(errors='replace')[-500:]}")
    yield f"postgresql+psycopg://slabfit@/slabfit?host={folder}&port=5499"
    subprocess.run(run_as + [str(bin_dir / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop"],
                   capture_output=True)
    shutil.rmtree(folder, ignore_errors=True)


def test_concurrent_claims_on_postgres_give_each_job_once(postgres_url):
    from tests.test_service_jobs import _queue_with, claim_concurrently

    engine, sessions = connect(postgres_url)
    ids = _queue_with(sessions, 20)
    claimed = claim_concurrently(sessions)
    assert sorted(claimed) == sorted(ids) and all(len(v) == 1 for v in claimed.values())
    engine.dispose()


def test_upload_and_fit_through_a_postgres_backed_service(postgres_url, tmp_path):
    service = Service(tiny_settings(tmp_path / "data", database_url=postgres_url)).start_web()
    try:
        service.start_worker()
        key = service.new_key("Postgres lab")
        with service.client(key) as c:
            created = upload(c, SAMPLES / "soap_hg.dng", SAMPLES / "soap_hg.json")
            assert created.status_code == 201, created.text
            job = wait_for_job(c, created.json()["job"]["id"])
            assert job["state"] == "done", job
            rows = c.get("/api/acquisitions").json()["acquisitions"]
        assert rows[0]["shape_class"] in ("teardrop", "apple") and rows[0]["C2"] > 0
    finally:
        service.close()
