"""Writing a Bayer colour-filter-array image as a DNG that LibRaw (rawpy) reads.

The DNG is built with ``pidng`` (``pidng.core.RAW2DNG`` and ``pidng.dng.DNGTags``):
one uncompressed 16-bit tile holding the whole CFA, ``PhotometricInterpretation``
= CFA (32803), ``CFARepeatPatternDim`` 2 x 2 and ``CFAPattern`` (RGGB by
default), ``BlackLevel`` and ``WhiteLevel`` in DN, and the colour tags a DNG
reader expects for a colour CFA (``ColorMatrix1``, ``CalibrationIlluminant1``,
``AsShotNeutral``). What LibRaw then reports (checked by the tests):
``raw_image_visible`` is the array written, ``black_level_per_channel`` and
``white_level`` are the levels written, and ``raw_pattern`` read through
``color_desc`` (``b"RGBG"``: LibRaw numbers the second green 3) spells the
pattern.

Notes on pidng 4.0 (``pidng/core.py``), worked around here:

* it always adds ``NewSubfileType`` 0, ``DNGVersion`` 1.4 and ``DNGBackwardVersion`` 1.0 itself, so
  these tags must not be set again (a duplicate tag would be written);
* it stores the image as one tile, so ``TileWidth`` and ``TileLength`` must be
  set to the image size (the TIFF rule that tiles are multiples of 16 pixels
  is not enforced by LibRaw, which reads any size; the tests use odd sizes);
* ``RAW2DNG.convert(image, filename)`` joins the filename to a directory and
  appends ``.dng``; called without a filename it returns the bytes, which this
  module writes itself (so any path works);
* it writes ``Software = "PiDNG"``, which cannot be changed.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import numpy as np

__all__ = ["write_cfa_dng", "CFA_PATTERNS", "MIN_SIZE"]

#: Smallest image side LibRaw accepts (it reports smaller DNGs as "not RAW").
MIN_SIZE = 22

#: Bayer patterns as the DNG ``CFAPattern`` tag spells them (0 = R, 1 = G, 2 = B),
#: row-major over the 2 x 2 cell.
CFA_PATTERNS = {
    "RGGB": (0, 1, 1, 2),
    "BGGR": (2, 1, 1, 0),
    "GRBG": (1, 0, 2, 1),
    "GBRG": (1, 2, 0, 1),
}

_DENOMINATOR = 10_000


def _rational(x: float, signed: bool) -> list[int]:
    """``x`` as [numerator, denominator] with a fixed denominator of 10 000."""
    f = Fraction(float(x)).limit_denominator(_DENOMINATOR)
    num, den = f.numerator, f.denominator
    limit = 2**31 - 1 if signed else 2**32 - 1
    if abs(num) > limit or (not signed and num < 0):
        raise ValueError(f"{x!r} cannot be written as a DNG {'S' if signed else ''}RATIONAL")
    return [num, den]


def write_cfa_dng(path: str | os.PathLike, cfa: np.ndarray, black_level_dn: int,
                  white_level_dn: int, *, cfa_pattern: str = "RGGB",
                  color_matrix_xyz_to_camera: np.ndarray | None = None,
                  as_shot_neutral: tuple[float, float, float] | None = None,
                  make: str = "slabfit", model: str = "synthetic sensor") -> Path:
    """Write a Bayer CFA image as an uncompressed 16-bit DNG.

    Parameters
    ----------
    path : path-like
        The file to write (any name; ``.dng`` is conventional).
    cfa : ndarray of uint16, shape (rows, cols)
        Raw values in DN, one per photosite, at least 22 x 22 (``MIN_SIZE``:
        LibRaw rejects smaller images) and at most 65535 x 65535.
    black_level_dn, white_level_dn : int
        The sensor's black level (signal of no light) and white level
        (saturation), 0 <= black < white <= 65535.
    cfa_pattern : {"RGGB", "BGGR", "GRBG", "GBRG"}
        Colours of the 2 x 2 cell, row-major, starting at pixel (0, 0).
    color_matrix_xyz_to_camera : ndarray, shape (3, 3), optional
        ``ColorMatrix1``: CIE XYZ (D65) to camera RGB. Default identity.
    as_shot_neutral : (float, float, float), optional
        Camera RGB of a neutral (white) object, each in (0, 1]. Default (1, 1, 1).
    make, model : str
        ``Make`` and ``Model`` (``UniqueCameraModel`` is "make model").

    Returns
    -------
    Path
        ``path``.
    """
    from pidng.core import RAW2DNG
    from pidng.defs import CalibrationIlluminant, Orientation, PhotometricInterpretation
    from pidng.dng import DNGTags, Tag

    cfa = np.asarray(cfa)
    if cfa.dtype != np.uint16 or cfa.ndim != 2:
        raise ValueError(f"`cfa` must be a 2-D uint16 array, got {cfa.dtype} with shape {cfa.shape}")
    rows, cols = cfa.shape
    if not (MIN_SIZE <= rows <= 65535 and MIN_SIZE <= cols <= 65535):
        raise ValueError(f"`cfa` shape {cfa.shape} must be between {MIN_SIZE} x {MIN_SIZE} (LibRaw "
                         "rejects smaller images as 'not RAW') and 65535 x 65535")
    black, white = int(black_level_dn), int(white_level_dn)
    if not (0 <= black < white <= 65535):
        raise ValueError(f"levels must satisfy 0 <= `black_level_dn` ({black_level_dn}) < "
                         f"`white_level_dn` ({white_level_dn}) <= 65535")
    if cfa_pattern not in CFA_PATTERNS:
        raise ValueError(f"`cfa_pattern` = {cfa_pattern!r}; valid patterns are {', '.join(CFA_PATTERNS)}")
    matrix = np.eye(3) if color_matrix_xyz_to_camera is None else np.asarray(color_matrix_xyz_to_camera,
                                                                              dtype=float)
    if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)):
        raise ValueError("`color_matrix_xyz_to_camera` must be a finite 3 x 3 matrix")
    neutral = (1.0, 1.0, 1.0) if as_shot_neutral is None else tuple(float(v) for v in as_shot_neutral)
    if len(neutral) != 3 or not all(0.0 < v <= 1.0 for v in neutral):
        raise ValueError(f"`as_shot_neutral` = {as_shot_neutral!r} must be three numbers in (0, 1]")

    tags = DNGTags()
    tags.set(Tag.ImageWidth, cols)
    tags.set(Tag.ImageLength, rows)
    tags.set(Tag.TileWidth, cols)
    tags.set(Tag.TileLength, rows)
    tags.set(Tag.Orientation, Orientation.Horizontal)
    tags.set(Tag.PhotometricInterpretation, PhotometricInterpretation.Color_Filter_Array)
    tags.set(Tag.SamplesPerPixel, 1)
    tags.set(Tag.BitsPerSample, 16)
    tags.set(Tag.CFARepeatPatternDim, [2, 2])
    tags.set(Tag.CFAPattern, list(CFA_PATTERNS[cfa_pattern]))
    tags.set(Tag.BlackLevel, black)
    tags.set(Tag.WhiteLevel, white)
    tags.set(Tag.ColorMatrix1, [_rational(v, signed=True) for v in matrix.ravel()])
    tags.set(Tag.CalibrationIlluminant1, CalibrationIlluminant.D65)
    tags.set(Tag.AsShotNeutral, [_rational(v, signed=False) for v in neutral])
    tags.set(Tag.Make, make)
    tags.set(Tag.Model, model)
    tags.set(Tag.UniqueCameraModel, f"{make} {model}")

    writer = RAW2DNG()
    writer.options(tags, path="", compress=False)
    data = writer.convert(np.ascontiguousarray(cfa))
    path = Path(path)
    with open(path, "wb") as fh:
        fh.write(bytes(data))
    return path
