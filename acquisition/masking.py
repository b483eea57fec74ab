"""Invalid pixels (saturated, hot) filled for geometry, never for fitting."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

__all__ = ["fill_invalid"]


def fill_invalid(image: np.ndarray, valid: np.ndarray, size: int = 5) -> np.ndarray:
    """``image`` with invalid pixels set to the largest valid value within ``size`` px.

    Saturated pixels sit inside the brightest part of the glow, so the
    neighbourhood maximum keeps them inside the bright contours; an isolated
    hot pixel takes the level of its (dark) surroundings. A pixel with no
    valid neighbour takes the largest valid value of the image.
    """
    image = np.asarray(image, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if valid.all():
        return image
    if not valid.any():
        return image.copy()
    neighbourhood = ndimage.maximum_filter(np.where(valid, image, -np.inf), size=size)
    fallback = float(np.max(image[valid]))
    return np.where(valid, image, np.where(np.isfinite(neighbourhood), neighbourhood, fallback))
