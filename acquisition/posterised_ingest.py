"""Posterised photographs (PNG, TIFF, JPEG, ...) to a Measurement.

A posterised photograph (Fig. 3) shows the glow in a handful of grey levels
that are bands of log intensity (``acquisition.posterise``); only the band
boundaries are data. Reading one:

1. the image is read with OpenCV (``cv2.imread``, unchanged depth); colour
   images are converted to grey (the bands are grey in every channel);
2. the grey levels are found: the distinct values when there are at most 32
   (lossless formats), else the peaks of the grey histogram that hold at
   least 0.02 % of the pixels (and 4) (JPEG ringing spreads values around each band),
   every pixel taking its nearest peak;
3. each pixel's band index is its level's rank (0 = darkest);
4. the entry point and direction come from the sidecar, or are measured on
   the band image itself (it is monotone in intensity).

Errors: not an image, one grey level only (no contour), a band image whose
brightest band touches the border.
"""

from __future__ import annotations

import hashlib

import numpy as np
from scipy import ndimage

from acquisition.measurement import AcquisitionError, Measurement
from acquisition.registration import RegistrationError, register
from acquisition.sidecar import Sidecar, photo_and_sidecar

__all__ = ["read_posterised", "grey_levels"]

_MAX_DISTINCT = 32
_PEAK_FRACTION = 2e-4


def grey_levels(grey: np.ndarray) -> np.ndarray:
    """The grey levels of a posterised image (module docstring, step 2), increasing."""
    values, counts = np.unique(grey, return_counts=True)
    if len(values) <= _MAX_DISTINCT:
        return values.astype(np.float64)
    hist = np.bincount(grey.ravel().astype(np.int64), minlength=int(grey.max()) + 1).astype(float)
    smooth = np.concatenate([[-1.0], ndimage.gaussian_filter1d(hist, 1.5, mode="constant"), [-1.0]])
    peaks = [i - 1 for i in range(1, len(smooth) - 1)
             if smooth[i] >= smooth[i - 1] and smooth[i] > smooth[i + 1]
             and hist[max(i - 4, 0):i + 3].sum() >= max(_PEAK_FRACTION * grey.size, 4)]
    return np.array(peaks, dtype=np.float64)


def read_posterised(path, sidecar: Sidecar | None = None) -> Measurement:
    """Read a posterised photograph and its sidecar into a :class:`Measurement`.

    Raises
    ------
    AcquisitionError
        With the file name and what is wrong.
    """
    import cv2

    path, sidecar, explicit_direction = photo_and_sidecar(path, sidecar)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise AcquisitionError(f"{path.name}: not an image OpenCV can read (PNG, TIFF, JPEG, ...)")
    if image.ndim == 3:
        image = cv2.cvtColor(image[..., :3], cv2.COLOR_BGR2GRAY)
    grey = np.asarray(image)
    levels = grey_levels(grey)
    if len(levels) < 2:
        raise AcquisitionError(f"{path.name}: the image has a single grey level; a posterised "
                               "photograph needs at least two bands to have a contour")
    band = np.argmin(np.abs(grey[..., None].astype(np.float64) - levels[None, None, :]), axis=-1)
    band = band.astype(np.int16)
    entry = sidecar.camera.entry_px
    direction = sidecar.laser.travel_direction_px if (explicit_direction or entry is not None) else None
    # register on the band image: monotone in log intensity, so its symmetry and
    # its bright spot are the glow's; exp makes it look like an intensity
    pseudo = np.exp(band.astype(np.float64))
    try:
        registration = register(pseudo, entry_px=entry, travel_direction_px=direction)
    except RegistrationError as err:
        raise AcquisitionError(f"{path.name}: {err}") from None
    top = band == band.max()
    if top.any() and (top[0].any() or top[-1].any() or top[:, 0].any() or top[:, -1].any()):
        raise AcquisitionError(f"{path.name}: the brightest band touches the image border: the glow "
                               "is cut off; centre the laser spot and photograph again")
    return Measurement(
        kind="posterised", signal=None, variance=None, valid=np.ones(band.shape, bool), band=band,
        levels=int(len(levels)), pixel_pitch_mm=sidecar.camera.pixel_pitch_mm, grid_scale=1.0,
        grid_offset=0.0, registration=registration, saturation_fraction=0.0, sidecar=sidecar,
        noise_model={}, source={"path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                                "format": path.suffix.lower().lstrip("."), "grey_levels": levels.tolist()},
    )
