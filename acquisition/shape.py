"""Shape class of iso-brightness contours: convex "teardrop" or dimpled "apple" (Fig. 3).

HG phase functions, and mixtures of HG lobes, give convex, teardrop-shaped
iso-brightness contours; phase functions with a forward vMF lobe can give an
"apple": a contour with a dimple at its back, on the side of the entry point
(Sec. 3.1-3.2). The descriptors, each computed in the measurement frame
(u along the travel direction, v across, from the entry point):

* ``dimple_depth``: the deepest convexity defect (the largest distance of a
  contour stretch from the chord of the convex hull that spans it) located
  at the back of the contour and on its axis (behind the centroid along u,
  within 0.2 equivalent diameters of the axis v = 0: by the mirror symmetry
  of the scene an apple's dimple is on the axis, while noise makes defects
  anywhere), relative to the contour's equivalent diameter sqrt(4 area / pi);
* ``solidity``: area / convex-hull area;
* ``elongation``: extent along u / extent along v;
* ``forward_ratio``: how far the contour reaches ahead of the entry point
  over how far it reaches behind it.

A contour is "apple" when ``dimple_depth`` exceeds ``DIMPLE_THRESHOLD``; the
confidence is a logistic function of the margin in units of
``DIMPLE_SCALE``. A measurement is an apple when at least two of its
reliable contours (not cut by the border, well above the noise) are: its
score is the second-largest dimple depth, so one contour bent by noise
cannot make an apple. The contours decide only when the image's *back trough* is not known
(:func:`back_trough`, which decides whenever it is computed, as
``slabfit contours`` does): just behind the entry point, the profile across
the axis, averaged over windows along the beam and over both sides of it,
dips on the axis when the light wraps round the entry point, significantly
(in units of its own noise) and by more than ``TROUGH_THRESHOLD`` of the
axis intensity. Both rules' constants were calibrated on synthetic
renders of known families (``acquisition/shape_calibration.py``; the
measured accuracy is in ``acquisition/data/shape_calibration.json`` and the
README).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from acquisition.contours import Contour

__all__ = ["ContourShape", "ShapeClass", "describe_contour", "classify_contours", "measurement_score",
           "back_trough", "TROUGH_THRESHOLD",
           "DIMPLE_THRESHOLD", "DIMPLE_SCALE"]

_CALIBRATION = Path(__file__).with_name("data") / "shape_calibration.json"


def _load_rule() -> tuple[float, float]:
    if _CALIBRATION.exists():
        rule = json.loads(_CALIBRATION.read_text())["rule"]
        return float(rule["dimple_threshold"]), float(rule["dimple_scale"])
    return 0.03, 0.01  # before the first calibration run


#: Dimple depth (relative to the contour's equivalent diameter) above which a contour is an apple.
DIMPLE_THRESHOLD, DIMPLE_SCALE = _load_rule()


def _load_trough_rule() -> tuple[float, float]:
    if _CALIBRATION.exists():
        rule = json.loads(_CALIBRATION.read_text()).get("trough_rule")
        if rule:
            return float(rule["trough_threshold"]), float(rule["trough_scale"])
    return 0.02, 0.01  # before the first calibration run


#: Back-trough depth (relative to the axis intensity) above which a measurement is an apple.
TROUGH_THRESHOLD, TROUGH_SCALE = _load_trough_rule()


@dataclass(frozen=True)
class ContourShape:
    """Shape descriptors of one contour (module docstring)."""

    edge_index: int
    dimple_depth: float
    solidity: float
    elongation: float
    forward_ratio: float
    shape_class: str
    confidence: float


@dataclass(frozen=True)
class ShapeClass:
    """Shape class of a measurement.

    Attributes
    ----------
    shape_class : {"teardrop", "apple", "unknown"}
    confidence : float
        In [0.5, 1]: the logistic of the decisive contour's margin.
    decisive_edge : int or None
        The contour that decided.
    contours : list of ContourShape
    """

    shape_class: str
    confidence: float
    decisive_edge: int | None
    contours: list
    back_trough: float | None = None

    def to_dict(self) -> dict:
        return {"shape_class": self.shape_class, "confidence": self.confidence,
                "decisive_edge": self.decisive_edge, "back_trough": self.back_trough,
                "contours": [asdict(c) for c in self.contours]}

    @classmethod
    def from_dict(cls, d: dict) -> "ShapeClass":
        return cls(d["shape_class"], float(d["confidence"]), d["decisive_edge"],
                   [ContourShape(**c) for c in d["contours"]], d.get("back_trough"))


def _logistic(margin: float) -> float:
    return 1.0 / (1.0 + math.exp(-max(min(margin, 50.0), -50.0)))


def describe_contour(contour: Contour) -> ContourShape:
    """The shape descriptors and class of one contour."""
    pts = np.asarray(contour.points_mm, dtype=np.float64)
    area = contour.area_mm2
    hull_idx = cv2.convexHull(pts.astype(np.float32).reshape(-1, 1, 2), returnPoints=False,
                              clockwise=False)
    hull_idx = np.sort(hull_idx.ravel())
    hull_area = float(cv2.contourArea(pts[hull_idx].astype(np.float32).reshape(-1, 1, 2)))
    diameter = math.sqrt(4.0 * max(area, 1e-30) / math.pi)
    centroid = pts.mean(axis=0)
    n = len(pts)
    depth = 0.0
    for a, b in zip(hull_idx, np.roll(hull_idx, -1)):
        span = np.arange(a, b + 1) if b > a else np.r_[np.arange(a, n), np.arange(0, b + 1)]
        if len(span) < 3:
            continue
        p, q = pts[a], pts[b]
        chord = q - p
        length = math.hypot(*chord)
        if length < 1e-12:
            continue
        seg = pts[span]
        dist = np.abs(chord[0] * (seg[:, 1] - p[1]) - chord[1] * (seg[:, 0] - p[0])) / length
        i = int(np.argmax(dist))
        where = seg[i] - centroid
        on_axis = abs(seg[i][1]) < 0.2 * diameter
        behind = where[0] < 0.0 and abs(math.degrees(math.atan2(where[1], where[0]))) > 110.0
        if behind and on_axis:
            depth = max(depth, float(dist[i]))
    dimple = depth / diameter
    u, v = pts[:, 0], pts[:, 1]
    elongation = float((u.max() - u.min()) / max(v.max() - v.min(), 1e-12))
    forward_ratio = float(u.max() / max(-u.min(), 1e-12)) if u.min() < 0 else float("inf")
    margin = (dimple - DIMPLE_THRESHOLD) / DIMPLE_SCALE
    apple = margin > 0
    return ContourShape(
        edge_index=contour.edge_index,
        dimple_depth=float(dimple),
        solidity=float(area / max(hull_area, 1e-30)),
        elongation=elongation,
        forward_ratio=min(forward_ratio, 1e6),
        shape_class="apple" if apple else "teardrop",
        confidence=float(_logistic(abs(margin))),
    )


def measurement_score(shapes: list[ContourShape]) -> float:
    """The second-largest dimple depth of ``shapes`` (the largest when there is one)."""
    depths = sorted((s.dimple_depth for s in shapes), reverse=True)
    return depths[1] if len(depths) > 1 else (depths[0] if depths else float("nan"))


#: Behind the entry point, the trough is looked for between these distances (mm) ...
TROUGH_BACK_MM = (0.2, 1.5)
#: ... averaged over windows this long (mm) along the travel line ...
TROUGH_WINDOW_MM = 0.4
#: ... and up to this far across the axis (mm).
TROUGH_ACROSS_MM = 5.0
#: A trough counts when its depth is this many of its standard deviations ...
TROUGH_SIGMAS = 4.0
#: ... and the axis intensity under it this many of its own (the relative depth is then good to 20 %).
AXIS_SIGMAS = 5.0


def _bilinear_weights(shape, x, y, weight):
    """The image whose inner product with any image is ``sum(weight * bilinear(image, x, y))``.

    The adjoint of bilinear sampling (border: nearest), so the variance of a
    linear functional of a noisy image follows from the pixel variances.
    """
    rows, cols = shape
    x = np.clip(np.asarray(x, float), 0.0, cols - 1.0)
    y = np.clip(np.asarray(y, float), 0.0, rows - 1.0)
    x0 = np.minimum(np.floor(x).astype(int), cols - 2)
    y0 = np.minimum(np.floor(y).astype(int), rows - 2)
    fx, fy = x - x0, y - y0
    out = np.zeros(shape)
    for dy, wy in ((0, 1.0 - fy), (1, fy)):
        for dx, wx in ((0, 1.0 - fx), (1, fx)):
            np.add.at(out, (y0 + dy, x0 + dx), weight * wy * wx)
    return out


def back_trough(image: np.ndarray, registration, pixel_pitch_mm: float, variance=None, valid=None,
                banded: bool = False) -> float:
    """Depth of the trough on the axis just behind the entry point (module docstring).

    RAW: the image, smoothed by a Gaussian of 1 px, is averaged over windows
    ``TROUGH_WINDOW_MM`` long (half-overlapping) of the band ``TROUGH_BACK_MM``
    behind the entry point and over the two mirror sides of the travel line,
    giving one profile across the axis per window; a window's trough is its
    profile's maximum less its value on the axis, relative to the axis value.
    Its standard deviation is exact for independent pixel noise (the profile
    is a linear functional of the image: :func:`_bilinear_weights`), and the
    trough counts when it is ``TROUGH_SIGMAS`` of them deep and the axis
    ``AXIS_SIGMAS`` of its own above zero; the deepest counted trough is
    returned. Averaging, rather than taking the deepest of 27 single
    profiles, keeps the noise of one spot from making an apple (soap hg:0.8,
    seed 3: one 4.1-sigma spot did): no trough in 104 teardrop renders of
    150k photons, every one of 12 apples found in the calibration
    (``acquisition/shape_calibration.py``).

    Parameters
    ----------
    image : ndarray
        Linear signal (RAW) or band index (``banded=True``).
    registration : Registration
    pixel_pitch_mm : float
    variance : ndarray, optional
        Noise variance of ``image`` (RAW); without it every trough counts.
    valid : ndarray of bool, optional
    banded : bool
        ``image`` holds band indices: the depth is the largest in bands over
        the profiles of the band (no smoothing, no averaging: a posterised
        image has no noise left to average).

    Returns
    -------
    float
        The relative depth (bands for banded input); 0 when the axis is
        highest or the trough is not significant.
    """
    from scipy import ndimage

    from acquisition.masking import fill_invalid

    img = np.asarray(image, dtype=np.float64)
    if valid is not None:
        img = fill_invalid(img, valid)
    ex, ey = registration.entry_px
    tx, ty = registration.travel_direction_px
    step = 0.5
    across = np.arange(0.0, TROUGH_ACROSS_MM / pixel_pitch_mm + step, step)
    backs = np.arange(TROUGH_BACK_MM[0] / pixel_pitch_mm, TROUGH_BACK_MM[1] / pixel_pitch_mm + step, step)
    b, a = backs[:, None], across[None, :]
    sides = [(ex - b * tx - side * a * ty, ey - b * ty + side * a * tx) for side in (1.0, -1.0)]
    if banded:
        prof = np.mean([ndimage.map_coordinates(img, [y.ravel(), x.ravel()], order=0, mode="nearest")
                        .reshape(x.shape) for x, y in sides], axis=0)
        return float(max(0.0, (prof.max(axis=1) - prof[:, 0]).max()))
    smooth = ndimage.gaussian_filter(img, 1.0)
    samples = np.mean([ndimage.map_coordinates(smooth, [y.ravel(), x.ravel()], order=1, mode="nearest")
                       .reshape(x.shape) for x, y in sides], axis=0)
    var = None if variance is None else np.asarray(variance, dtype=np.float64)
    if var is not None and valid is not None:
        var = np.where(valid, var, 0.0)
    width = max(int(round(TROUGH_WINDOW_MM / pixel_pitch_mm / step)), 1)
    best = 0.0
    for start in range(0, max(len(backs) - width, 0) + 1, max(width // 2, 1)):
        rows = slice(start, start + width)
        prof = samples[rows].mean(axis=0)
        k = int(np.argmax(prof))
        depth = prof[k] - prof[0]
        if depth <= 0.0 or prof[0] <= 0.0:
            continue
        if var is not None:
            n = 2 * (rows.stop - rows.start)

            def functional(column):
                w = sum(_bilinear_weights(img.shape, x[rows, column], y[rows, column], 1.0 / n)
                        for x, y in sides)
                return ndimage.gaussian_filter(w, 1.0)

            axis = functional(0)
            sd_depth = math.sqrt(float(np.sum((functional(k) - axis) ** 2 * var)))
            sd_axis = math.sqrt(float(np.sum(axis**2 * var)))
            if depth < TROUGH_SIGMAS * sd_depth or prof[0] < AXIS_SIGMAS * sd_axis:
                continue
        best = max(best, float(depth / prof[0]))
    return best


def classify_contours(contours: list[Contour], trough: float | None = None,
                      banded: bool = False) -> ShapeClass:
    """The measurement's class (module docstring).

    Parameters
    ----------
    contours : list of Contour
    trough : float, optional
        :func:`back_trough` of the image; when given it decides.
    banded : bool
        The trough is in bands (posterised input): apple when >= 1 band.
    """
    shapes = [describe_contour(c) for c in contours]
    usable = [s for s, c in zip(shapes, contours) if c.reliable]
    if trough is not None:
        if banded:
            margin = (trough - 0.5) / 0.25
        else:
            margin = (trough - TROUGH_THRESHOLD) / TROUGH_SCALE
        return ShapeClass("apple" if margin > 0 else "teardrop", _logistic(abs(margin)), None, shapes,
                          float(trough))
    if not usable:
        return ShapeClass("unknown", 0.5, None, shapes)
    score = measurement_score(usable)
    ranked = sorted(usable, key=lambda s: s.dimple_depth, reverse=True)
    decisive = ranked[1] if len(ranked) > 1 else ranked[0]
    margin = (score - DIMPLE_THRESHOLD) / DIMPLE_SCALE
    return ShapeClass("apple" if margin > 0 else "teardrop", _logistic(abs(margin)),
                      decisive.edge_index, shapes)
