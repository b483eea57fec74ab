"""The web service's API, over HTTP (httpx) against a running server and a real worker process."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import httpx
import pytest

from tests.service_harness import SAMPLES, Service, tiny_settings, upload, wait_for_job

DNG, SIDECAR = SAMPLES / "soap_hg.dng", SAMPLES / "soap_hg.json"


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    svc = Service(tiny_settings(tmp_path_factory.mktemp("service"), max_upload_bytes=1_000_000)).start_web()
    svc.start_worker()
    yield svc
    svc.close()


@pytest.fixture(scope="module")
def key(service):
    return service.new_key("Soap lab")


@pytest.fixture(scope="module")
def fitted(service, key):
    """One sample DNG uploaded and fitted (shared by the tests that read its results)."""
    with service.client(key) as c:
        created = upload(c, DNG, SIDECAR)
        assert created.status_code == 201, created.text
        body = created.json()
        job = wait_for_job(c, body["job"]["id"])
    return body, job


def test_upload_is_fitted_and_the_result_has_fit_contours_and_placement(service, key, fitted):
    body, job = fitted
    assert job["state"] == "done", job
    assert body["acquisition"]["photo_format"] == "raw"
    with service.client(key) as c:
        result = c.get(f"/api/jobs/{job['id']}/result")
    assert result.status_code == 200
    data = result.json()
    best = data["fit"]["best"]
    truth = json.loads((SAMPLES / "soap_hg.truth.json").read_text())
    assert best["family"] == "hg"
    # the small budget (4000 photons, 8 renders a stage) still lands near the truth (g = 0.5)
    assert abs(best["mean_cosine"] - truth["phase_description"]["mean_cosine"]) < 0.1, best
    assert data["contours"]["shape_class"] in ("teardrop", "apple")
    assert set(data["placement"]["point"]) >= {"C2", "D_C"}
    assert "Infinity" not in result.text and "NaN" not in result.text  # strict JSON


def test_report_is_served_as_html_with_the_contours_picture(service, key, fitted):
    _, job = fitted
    with service.client(key) as c:
        report = c.get(f"/api/jobs/{job['id']}/report")
    assert report.status_code == 200 and report.headers["content-type"].startswith("text/html")
    assert "contours, entry point" in report.text and "data:image/png;base64," in report.text
    assert "soap_hg.dng" in report.text  # the technician's name for it, not the blob's


def test_acquisition_list_shows_shape_class_and_axes(service, key, fitted):
    body, job = fitted
    with service.client(key) as c:
        rows = c.get("/api/acquisitions").json()["acquisitions"]
    row = next(r for r in rows if r["id"] == body["acquisition"]["id"])
    assert row["job_state"] == "done" and row["shape_class"] in ("teardrop", "apple")
    assert row["C2"] == pytest.approx(row["mean_cosine"] ** 2)
    assert row["D_C"] >= 1.0


def test_same_upload_again_returns_the_same_acquisition(service, key, fitted):
    body, _ = fitted
    with service.client(key) as c:
        again = upload(c, DNG, SIDECAR)
    assert again.status_code == 200
    assert again.json()["acquisition"]["id"] == body["acquisition"]["id"]
    assert again.json()["job"]["id"] == body["job"]["id"]


def test_upload_is_stored_content_addressed_under_no_name_from_the_user(service, key):
    with service.client(key) as c:
        response = upload(c, DNG, SIDECAR, photo_name="../../../evil name.dng", families="hg", posterior=False,
                          fit_medium=False)
    assert response.status_code in (200, 201)
    sha = response.json()["acquisition"]["photo_sha256"]
    data_dir = Path(service.settings.data_dir)
    assert (data_dir / "blobs" / sha[:2] / sha).read_bytes() == DNG.read_bytes()
    assert not any("evil" in p.name for p in data_dir.parent.rglob("*"))


def test_missing_or_wrong_key_is_401_and_another_labs_key_sees_nothing(service, key, fitted):
    body, job = fitted
    with service.client() as c:
        assert c.get("/api/acquisitions").status_code == 401
        assert upload(c, DNG, SIDECAR).status_code == 401
    with service.client("sfk_not-a-key") as c:
        assert c.get(f"/api/jobs/{job['id']}").status_code == 401
    other = service.new_key("Wax lab")
    with service.client(other) as c:
        assert c.get("/api/acquisitions").json()["acquisitions"] == []
        for path in (f"/api/jobs/{job['id']}", f"/api/jobs/{job['id']}/result", f"/api/jobs/{job['id']}/report",
                     f"/api/acquisitions/{body['acquisition']['id']}"):
            response = c.get(path)
            assert response.status_code == 404, path
            assert "for this key" in response.json()["detail"]


def test_corrupt_raw_is_refused_with_the_reason_and_kept(service, key, tmp_path):
    truncated = tmp_path / "cut.dng"
    truncated.write_bytes(DNG.read_bytes()[:30_000])
    with service.client(key) as c:
        response = upload(c, truncated, SIDECAR)
        assert response.status_code == 422
        assert "truncated or corrupt" in response.json()["detail"]
        record = c.get(f"/api/acquisitions/{response.json()['acquisition_id']}").json()
    assert record["status"] == "rejected" and "truncated" in record["reason"]
    sha = record["photo_sha256"]
    assert (Path(service.settings.data_dir) / "blobs" / sha[:2] / sha).stat().st_size == 30_000


def test_bad_sidecar_is_refused_naming_the_field(service, key, tmp_path):
    sidecar = json.loads(SIDECAR.read_text())
    sidecar["slab"]["ior"] = 0.5
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(sidecar))
    with service.client(key) as c:
        response = upload(c, DNG, bad)
    assert response.status_code == 422
    assert "slab.ior" in response.json()["detail"]


def test_missing_sidecar_and_unknown_family_are_422_with_one_line(service, key):
    with service.client(key) as c, open(DNG, "rb") as p:
        missing = c.post("/api/acquisitions", files={"photo": ("a.dng", p)})
        assert missing.status_code == 422 and missing.json()["detail"].startswith("sidecar")
        unknown = upload(c, DNG, SIDECAR, families="hg,lorentz")
        assert unknown.status_code == 422 and "lorentz" in unknown.json()["detail"]


def test_file_type_is_told_by_content_not_name(service, key):
    with service.client(key) as c:
        posterised_named_raw = upload(c, SAMPLES / "soap_hg.png", SIDECAR, photo_name="soap.dng")
        raw_named_png = upload(c, DNG, SIDECAR, photo_name="soap.png", families="vmf")
    assert posterised_named_raw.status_code == 201, posterised_named_raw.text
    assert posterised_named_raw.json()["acquisition"]["photo_format"] == "posterised"
    assert raw_named_png.status_code == 201, raw_named_png.text
    assert raw_named_png.json()["acquisition"]["photo_format"] == "raw"


def test_oversized_upload_is_413_with_or_without_a_length(service, key):
    big = b"\0" * 1_200_000
    with service.client(key) as c:
        declared = c.post("/api/acquisitions", files={"photo": ("big.dng", big), "sidecar": ("s.json", b"{}")})
        assert declared.status_code == 413 and "limit" in declared.json()["detail"]
    # a chunked body (no Content-Length) is counted as it arrives
    with socket.create_connection(("127.0.0.1", service.port)) as s:
        s.sendall(b"POST /api/acquisitions HTTP/1.1\r\nHost: x\r\nX-API-Key: " + key.encode()
                  + b"\r\nContent-Type: multipart/form-data; boundary=b\r\nTransfer-Encoding: chunked\r\n\r\n")
        chunk = b"x" * 100_000
        try:
            for _ in range(15):
                s.sendall(b"%x\r\n%s\r\n" % (len(chunk), chunk))
        except (BrokenPipeError, ConnectionResetError):
            pass
        reply = s.recv(4096)
    assert reply.startswith(b"HTTP/1.1 413")


def test_result_and_report_are_409_until_done_and_unknown_ids_404(service, key):
    with service.client(key) as c:
        # a new acquisition (the same photo with other options is one; the same options would return
        # the fixture's finished job), fitted with one lobe: the cheapest job that is not done at once
        created = upload(c, DNG, SIDECAR, families="vmf").json()
        job_id = created["job"]["id"]
        early = c.get(f"/api/jobs/{job_id}/result")
        early_report = c.get(f"/api/jobs/{job_id}/report")
        if early.status_code != 200:  # (a very fast worker may have finished already)
            assert early.status_code == 409 and "comes when it is done" in early.json()["detail"]
            assert early_report.status_code == 409
        assert c.get("/api/jobs/" + "0" * 32).status_code == 404
        assert c.get("/api/jobs/../../etc/passwd").status_code == 404
        assert c.get("/api/acquisitions/nope").status_code == 404
        assert wait_for_job(c, job_id)["state"] == "done"
        assert c.get(f"/api/jobs/{job_id}/result").status_code == 200
        assert c.get(f"/api/jobs/{job_id}/report").status_code == 200


def test_openapi_document_lists_the_api(service):
    spec = httpx.get(service.url + "/openapi.json").json()
    assert {"/api/acquisitions", "/api/jobs/{job_id}", "/api/jobs/{job_id}/result"} <= set(spec["paths"])
