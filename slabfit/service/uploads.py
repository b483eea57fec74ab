"""Accepting an upload: store it durably, check it, record it, queue its fit.

The photo and the sidecar are stored (content-addressed, synced to disk)
*before* anything else, so nothing a technician sends is lost, even when it
is refused. Then the sidecar is parsed (field-path errors), the photo is
ingested exactly as the fit will ingest it (its type told by content,
never by name; a corrupt RAW or a saturated glow is refused here, with the
ingest's own one-line reason) and the fit options are checked. A refused
upload is recorded as ``rejected`` with that reason; an accepted one gets a
queued fit job. Uploading the same photo, sidecar and options again returns
the acquisition already made.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from sqlalchemy import select

from acquisition.measurement import AcquisitionError
from acquisition.sidecar import Sidecar, SidecarError
from slabfit.errors import InputError
from slabfit.service.blobs import BlobStore
from slabfit.service.database import Acquisition, Job, Lab
from slabfit.service.job_queue import enqueue

__all__ = ["UploadRejected", "UploadResult", "accept_upload", "materialise", "MAX_SIDECAR_BYTES"]

#: A sidecar is a few hundred bytes of JSON; anything much larger is not one.
MAX_SIDECAR_BYTES = 64 * 1024


class UploadRejected(ValueError):
    """The upload was stored but cannot be fitted; ``acquisition_id`` names the record."""

    def __init__(self, reason: str, acquisition_id: str | None = None):
        super().__init__(reason)
        self.acquisition_id = acquisition_id


@dataclass
class UploadResult:
    acquisition: Acquisition
    job: Job
    created: bool


def materialise(blobs: BlobStore, photo_sha256: str, sidecar_sha256: str, folder: Path) -> tuple[Path, Sidecar]:
    """The photo as ``folder/photo`` (a link to its blob) and the parsed sidecar.

    The file names are fixed, so messages from the ingest read "photo: ..."
    and no name ever comes from the client.
    """
    folder.mkdir(parents=True, exist_ok=True)
    photo = folder / "photo"
    if not photo.exists():
        try:
            os.link(blobs.path(photo_sha256), photo)
        except OSError:  # another file system: a symbolic link does as well
            photo.symlink_to(blobs.path(photo_sha256))
    text = blobs.read_bytes(sidecar_sha256).decode("utf-8", errors="replace")
    return photo, Sidecar.from_json_text(text, source="sidecar")


def _check(blobs: BlobStore, photo_sha: str, sidecar_sha: str, families: str, fit_medium: bool,
           settings) -> str:
    """The photo's format after a full check, or raise UploadRejected with the reason."""
    from acquisition.load import load_measurement
    from slabfit.fit_pipeline import check_fit_request, parse_family_list

    try:
        parse_family_list(families)
    except (InputError, ValueError) as err:
        raise UploadRejected(f"families: {err}") from None
    with tempfile.TemporaryDirectory(dir=blobs.root, prefix=".check-") as tmp:
        try:
            photo, sidecar = materialise(blobs, photo_sha, sidecar_sha, Path(tmp))
        except SidecarError as err:
            raise UploadRejected(str(err)) from None
        try:
            measurement = load_measurement(photo, sidecar)
            check_fit_request(measurement, fit_medium, settings.photons, settings.evaluations, "this photo")
        except (AcquisitionError, InputError) as err:
            raise UploadRejected(str(err)) from None
    return "raw" if measurement.kind == "raw" else "posterised"


def accept_upload(session, blobs: BlobStore, lab: Lab, photo: BinaryIO, sidecar: bytes, *,
                  original_name: str, families: str, fit_medium: bool, posterior: bool,
                  settings) -> UploadResult:
    """Store, check and record one upload (module docstring); raises :class:`UploadRejected`."""
    if len(sidecar) > MAX_SIDECAR_BYTES:
        raise UploadRejected(f"the sidecar is {len(sidecar)} bytes; a sidecar is a small JSON file "
                             f"(at most {MAX_SIDECAR_BYTES} bytes)")
    photo_sha, photo_bytes = blobs.put_stream(photo)
    sidecar_sha, _ = blobs.put_bytes(sidecar)
    families = families.strip().lower() or settings.families
    display_name = "".join(ch for ch in original_name if ch.isprintable())[:255]
    if photo_bytes == 0:
        reason = "the photo is empty (0 bytes)"
        photo_format = "unknown"
    else:
        try:
            photo_format, reason = _check(blobs, photo_sha, sidecar_sha, families, fit_medium, settings), ""
        except UploadRejected as err:
            photo_format, reason = "unknown", str(err)
    if not reason:
        existing = session.scalar(select(Acquisition).where(
            Acquisition.lab_id == lab.id, Acquisition.photo_sha256 == photo_sha,
            Acquisition.sidecar_sha256 == sidecar_sha, Acquisition.status == "accepted",
            Acquisition.families == families, Acquisition.fit_medium == fit_medium,
            Acquisition.posterior == posterior))
        if existing is not None:
            job = session.scalar(select(Job).where(Job.acquisition_id == existing.id)
                                 .order_by(Job.created_at.desc()).limit(1))
            return UploadResult(existing, job, created=False)
    row = Acquisition(lab_id=lab.id, photo_sha256=photo_sha, sidecar_sha256=sidecar_sha,
                      photo_format=photo_format, photo_bytes=photo_bytes, original_name=display_name,
                      status="rejected" if reason else "accepted", reason=reason, families=families,
                      fit_medium=fit_medium, posterior=posterior)
    session.add(row)
    session.commit()
    if reason:
        raise UploadRejected(reason, row.id)
    return UploadResult(row, enqueue(session, row), created=True)
