"""Float images on disk: ``.npy`` (numpy) and single-channel float32 OpenEXR.

OpenEXR goes through Mitsuba's ``Bitmap`` (pixel format ``Y``, float32):
the OpenCV wheel slabfit depends on (opencv-contrib-python-headless 5.x) is
built without OpenEXR ("could not find a writer for the specified
extension"), whatever ``OPENCV_IO_ENABLE_OPENEXR`` says.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["write_float_image", "read_float_image", "FLOAT_IMAGE_SUFFIXES"]

#: File name endings :func:`write_float_image` understands.
FLOAT_IMAGE_SUFFIXES = (".npy", ".exr")


def write_float_image(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write a 2-D float image: ``.npy`` as float64, ``.exr`` as float32 luminance ``Y``.

    Parameters
    ----------
    path : path-like
        Ends in ``.npy`` or ``.exr`` (case-insensitive).
    image : ndarray, shape (rows, cols)
        Finite values.

    Returns
    -------
    Path
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FLOAT_IMAGE_SUFFIXES:
        raise ValueError(f"image file {str(path)!r} must end in {' or '.join(FLOAT_IMAGE_SUFFIXES)}")
    image = np.asarray(image, dtype=np.float64)
    if image.ndim != 2 or not np.all(np.isfinite(image)):
        raise ValueError(f"the image must be 2-D and finite, got shape {image.shape}")
    if suffix == ".npy":
        np.save(path, image)
        return path
    from renderer.backend import mitsuba_module

    mi = mitsuba_module()
    bitmap = mi.Bitmap(np.ascontiguousarray(image, dtype=np.float32), mi.Bitmap.PixelFormat.Y)
    bitmap.write(str(path), mi.Bitmap.FileFormat.OpenEXR)
    return path


def read_float_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image written by :func:`write_float_image` (shape (rows, cols))."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        return np.load(path)
    if suffix == ".exr":
        from renderer.backend import mitsuba_module

        mi = mitsuba_module()
        image = np.array(mi.Bitmap(str(path)), dtype=np.float32)
        return image[..., 0] if image.ndim == 3 and image.shape[2] == 1 else image
    raise ValueError(f"image file {str(path)!r} must end in {' or '.join(FLOAT_IMAGE_SUFFIXES)}")
