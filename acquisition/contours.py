"""Iso-brightness contours of the glow at the band boundaries (Fig. 3).

For each band edge, the boundary of ``{smoothed image >= edge}`` is traced
with OpenCV (``cv2.findContours``, every boundary pixel kept), the component
that holds the entry point (else the largest) is kept, and each boundary
point is moved to the sub-pixel level crossing by one Newton step along the
gradient of the bilinearly interpolated log image (at most one pixel).
Points are reported in image pixels and in millimetres in the canonical
frame of the measurement: ``u`` along the travel direction, ``v`` across it,
both relative to the entry point.

A contour that touches the image border is kept but flagged: it is cut by
the field of view and its shape is not the glow's.

With ``symmetrize=True`` (the default) the image is first averaged with its
mirror image about the travel line. The scene is exactly symmetric about the
plane of incidence (spec, *The physical setup*), so this halves the noise
variance and removes asymmetric noise from the contours without biasing them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from acquisition.masking import fill_invalid
from acquisition.registration import Registration

__all__ = ["Contour", "extract_contours", "to_measurement_frame", "mirror_average", "MIN_SNR"]

#: Contours whose level is below this many noise standard deviations are not used for shape.
MIN_SNR = 20.0


@dataclass
class Contour:
    """One iso-brightness contour.

    Attributes
    ----------
    edge_index : int
        Which band edge (0 = the floor).
    level : float
        The intensity at the contour, in the image's units.
    points_px : ndarray, shape (n, 2)
        (x, y) image coordinates, sub-pixel, in order around the contour.
    points_mm : ndarray, shape (n, 2)
        (u, v) millimetres: along and across the travel direction, from the
        entry point.
    touches_border : bool
        True when the contour reaches the image border (cut by the field of view).
    snr : float
        The level over the noise of the smoothed image along the contour
        (inf when no variance was given); contours below ``MIN_SNR`` are
        shaped by noise and are not used to classify.
    """

    edge_index: int
    level: float
    points_px: np.ndarray
    points_mm: np.ndarray
    touches_border: bool
    snr: float = float("inf")

    @property
    def reliable(self) -> bool:
        """Not cut by the border and well above the noise."""
        return not self.touches_border and self.snr >= MIN_SNR

    @property
    def area_mm2(self) -> float:
        u, v = self.points_mm[:, 0], self.points_mm[:, 1]
        return float(0.5 * abs(np.dot(u, np.roll(v, 1)) - np.dot(v, np.roll(u, 1))))

    def to_dict(self) -> dict:
        return {"edge_index": self.edge_index, "level": self.level,
                "points_px": self.points_px.round(4).tolist(),
                "points_mm": self.points_mm.round(5).tolist(),
                "touches_border": self.touches_border, "snr": self.snr, "area_mm2": self.area_mm2}

    @classmethod
    def from_dict(cls, d: dict) -> "Contour":
        return cls(int(d["edge_index"]), float(d["level"]), np.asarray(d["points_px"], float),
                   np.asarray(d["points_mm"], float), bool(d["touches_border"]), float(d["snr"]))


def to_measurement_frame(points_px: np.ndarray, registration: Registration,
                         pixel_pitch_mm: float) -> np.ndarray:
    """Image points (x, y) in px -> (u, v) in mm along/across the travel direction."""
    tx, ty = registration.travel_direction_px
    dx = points_px[:, 0] - registration.entry_px[0]
    dy = points_px[:, 1] - registration.entry_px[1]
    return np.column_stack([dx * tx + dy * ty, -dx * ty + dy * tx]) * pixel_pitch_mm


def mirror_average(image: np.ndarray, registration: Registration) -> np.ndarray:
    """The mean of ``image`` and its mirror about the travel line (bilinear; border: nearest)."""
    rows, cols = image.shape
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float64)
    tx, ty = registration.travel_direction_px
    ex, ey = registration.entry_px
    dx, dy = xx - ex, yy - ey
    along = dx * tx + dy * ty
    mx = ex + 2.0 * along * tx - dx
    my = ey + 2.0 * along * ty - dy
    mirrored = ndimage.map_coordinates(image, [my, mx], order=1, mode="nearest")
    return 0.5 * (image + mirrored)


def extract_contours(image: np.ndarray, edges: np.ndarray, registration: Registration,
                     pixel_pitch_mm: float, smoothing_px: float = 1.0,
                     mask: np.ndarray | None = None, min_points: int = 12,
                     symmetrize: bool = True, variance: np.ndarray | None = None) -> list[Contour]:
    """Contours of ``image`` at each band edge.

    Parameters
    ----------
    image : ndarray, shape (rows, cols)
        Linear intensity.
    edges : array_like
        Levels to contour, increasing (``acquisition.posterise.log_band_edges``);
        the top edge (the image's maximum) has no contour and is skipped.
    registration : Registration
        Entry point and travel direction.
    pixel_pitch_mm : float
        Pixel size on the slab.
    smoothing_px : float
        Gaussian smoothing (standard deviation, px) before contouring; 0 for none.
    mask : ndarray of bool, optional
        Valid pixels; invalid ones (saturated) are filled with their smoothed
        neighbourhood's maximum so they lie inside the bright contours.
    min_points : int
        Contours with fewer boundary pixels are dropped (noise islands).
    symmetrize : bool
        Average the image with its mirror about the travel line first.
    variance : ndarray, optional
        Per-pixel noise variance of ``image``, for each contour's ``snr``.

    Returns
    -------
    list of Contour
        One per edge that has a contour, in increasing level.
    """
    img = np.asarray(image, dtype=np.float64)
    if mask is not None:
        img = fill_invalid(img, mask)
    if symmetrize:
        img = mirror_average(img, registration)
    smooth = ndimage.gaussian_filter(img, smoothing_px) if smoothing_px > 0 else img
    noise_sd = None
    if variance is not None:
        # white noise through the Gaussian (variance / (4 pi s^2)) and the mirror mean (/ 2)
        factor = 1.0 / (4.0 * math.pi * smoothing_px**2) if smoothing_px > 0 else 1.0
        factor *= 0.5 if symmetrize else 1.0
        noise_sd = np.sqrt(np.maximum(np.asarray(variance, float), 0.0) * min(factor, 1.0))
    rows, cols = smooth.shape
    positive = smooth[smooth > 0]
    tiny = positive.min() * 0.5 if positive.size else 1e-300
    log_smooth = np.log(np.maximum(smooth, tiny))
    gy, gx = np.gradient(log_smooth)
    entry = registration.entry_px
    contours = []
    edges = np.asarray(edges, dtype=np.float64)
    for k, level in enumerate(edges[:-1]):
        binary = (smooth >= level).astype(np.uint8)
        found, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        found = [c[:, 0, :].astype(np.float64) for c in found if len(c) >= min_points]
        if not found:
            continue
        holding = [c for c in found
                   if cv2.pointPolygonTest(c.astype(np.float32).reshape(-1, 1, 2), entry, False) >= 0]
        pool = holding or found
        chosen = max(pool, key=lambda c: cv2.contourArea(c.astype(np.float32).reshape(-1, 1, 2)))
        touches = bool(np.any((chosen[:, 0] <= 0) | (chosen[:, 0] >= cols - 1) |
                              (chosen[:, 1] <= 0) | (chosen[:, 1] >= rows - 1)))
        refined = _refine(chosen, log_smooth, gx, gy, math.log(level))
        snr = float("inf")
        if noise_sd is not None:
            sd = ndimage.map_coordinates(noise_sd, [refined[:, 1], refined[:, 0]], order=1, mode="nearest")
            snr = float(level / max(np.sqrt(np.mean(sd**2)), 1e-300))
        contours.append(Contour(k, float(level), refined,
                                to_measurement_frame(refined, registration, pixel_pitch_mm), touches, snr))
    return contours


def _refine(points, log_image, gx, gy, log_level):
    """One Newton step per point towards the level crossing along the gradient (<= 1 px)."""
    x, y = points[:, 0], points[:, 1]
    coords = [y, x]
    f = ndimage.map_coordinates(log_image, coords, order=1, mode="nearest")
    ux = ndimage.map_coordinates(gx, coords, order=1, mode="nearest")
    uy = ndimage.map_coordinates(gy, coords, order=1, mode="nearest")
    g2 = ux * ux + uy * uy
    step = np.where(g2 > 1e-12, (log_level - f) / np.maximum(g2, 1e-12), 0.0)
    sx, sy = step * ux, step * uy
    length = np.hypot(sx, sy)
    scale = np.where(length > 1.0, 1.0 / np.maximum(length, 1e-12), 1.0)
    rows, cols = log_image.shape
    return np.column_stack([np.clip(x + sx * scale, 0, cols - 1), np.clip(y + sy * scale, 0, rows - 1)])
