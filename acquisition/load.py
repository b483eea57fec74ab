"""Open any photograph slabfit accepts: a RAW file or a posterised image, told apart by content.

The file's first bytes decide, never its name: PNG and JPEG signatures are
posterised images; a TIFF signature is tried as a RAW first (DNG is TIFF),
then as an image; anything else is tried as a RAW (CR2, NEF, ARW, ...).
"""

from __future__ import annotations

from pathlib import Path

from acquisition.measurement import AcquisitionError, Measurement
from acquisition.sidecar import Sidecar

__all__ = ["load_measurement", "sniff_format"]

_IMAGE_SIGNATURES = (b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff", b"BM")
_TIFF_SIGNATURES = (b"II*\x00", b"MM\x00*")


def sniff_format(path) -> str:
    """``"image"``, ``"tiff"`` or ``"raw"`` from the file's first bytes."""
    with open(path, "rb") as fh:
        head = fh.read(16)
    if not head:
        raise AcquisitionError(f"{Path(path).name}: the file is empty")
    if head.startswith(_IMAGE_SIGNATURES):
        return "image"
    if head.startswith(_TIFF_SIGNATURES):
        return "tiff"
    return "raw"


def load_measurement(path, sidecar: Sidecar | None = None, dark_frame=None) -> Measurement:
    """A :class:`Measurement` from a RAW or posterised photograph and its sidecar."""
    from acquisition.posterised_ingest import read_posterised
    from acquisition.raw_ingest import read_raw

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    kind = sniff_format(path)
    if kind == "image":
        return read_posterised(path, sidecar)
    if kind == "tiff":
        try:
            return read_raw(path, sidecar, dark_frame)
        except AcquisitionError as err:
            if "not a RAW format" not in str(err):
                raise
            return read_posterised(path, sidecar)
    return read_raw(path, sidecar, dark_frame)
