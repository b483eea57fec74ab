"""Contours and shape class of a measurement: what ``slabfit contours`` reports.

For a RAW measurement the band edges are ``levels`` equal log steps from
``floor_fraction`` (default 1 %) of the smoothed peak to the peak
(``contour_levels``; the same levels calibrated the shape rule), contoured
on the mirror-averaged, 1.5-px-smoothed signal with each contour's SNR from
the noise model. For a posterised measurement the contours are the band
boundaries themselves (no smoothing beyond 0.7 px, which places the contour
half-way between the bands). Contours are reported in millimetres in the
measurement frame and in the photograph's pixels.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from acquisition.contours import Contour, extract_contours
from acquisition.measurement import AcquisitionError, Measurement
from acquisition.posterise import log_band_edges
from acquisition.shape import ShapeClass, back_trough, classify_contours

__all__ = ["ContourReport", "contour_levels", "measure_contours"]


def contour_levels(smoothed_peak: float, levels: int = 8, floor_fraction: float = 1e-2) -> np.ndarray:
    """``levels`` band edges in equal log steps from ``floor_fraction`` of the peak to the peak."""
    return log_band_edges(smoothed_peak * floor_fraction, smoothed_peak, levels)


@dataclass
class ContourReport:
    """The contours of one measurement and its shape class.

    Attributes
    ----------
    entry_px, travel_direction_px : list of float
        In the photograph's pixel coordinates.
    entry_uncertainty_px, direction_uncertainty_deg : float
    levels : list of float
        The band edges (signal units for RAW, band index + 0.5 for posterised).
    contours : list of Contour
        In increasing level; points in the measurement grid's pixels and in mm.
    shape : ShapeClass
    saturation_fraction : float
    """

    entry_px: list
    travel_direction_px: list
    entry_uncertainty_px: float
    direction_uncertainty_deg: float
    levels: list
    contours: list
    shape: ShapeClass
    saturation_fraction: float
    grid_scale: float = 1.0
    grid_offset: float = 0.0
    warnings: list = field(default_factory=list)

    @property
    def shape_class(self) -> str:
        return self.shape.shape_class

    @property
    def confidence(self) -> float:
        return self.shape.confidence

    def to_dict(self) -> dict:
        contours = []
        for c in self.contours:
            d = c.to_dict()
            d["points_photo_px"] = (c.points_px * self.grid_scale + self.grid_offset).round(4).tolist()
            contours.append(d)
        return {"entry_px": self.entry_px, "travel_direction_px": self.travel_direction_px,
                "entry_uncertainty_px": self.entry_uncertainty_px,
                "direction_uncertainty_deg": self.direction_uncertainty_deg,
                "levels": self.levels, "contours": contours, "shape_class": self.shape_class,
                "confidence": self.confidence, "shape": self.shape.to_dict(),
                "saturation_fraction": self.saturation_fraction, "grid_scale": self.grid_scale,
                "grid_offset": self.grid_offset, "warnings": self.warnings}

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, d: dict) -> "ContourReport":
        return cls(d["entry_px"], d["travel_direction_px"], d["entry_uncertainty_px"],
                   d["direction_uncertainty_deg"], d["levels"],
                   [Contour.from_dict(c) for c in d["contours"]], ShapeClass.from_dict(d["shape"]),
                   d["saturation_fraction"], d["grid_scale"], d["grid_offset"], d["warnings"])


def measure_contours(measurement: Measurement, levels: int = 8,
                     floor_fraction: float = 1e-2) -> ContourReport:
    """Contours at the band edges of ``measurement`` and their shape class.

    Raises
    ------
    AcquisitionError
        When a contour of the upper half of the levels reaches the image
        border (the glow's core does not fit in the field of view).
    """
    reg = measurement.registration
    pitch = measurement.pixel_pitch_mm
    if measurement.kind == "raw":
        valid_signal = np.where(measurement.valid, measurement.signal, 0.0)
        peak = float(ndimage.gaussian_filter(valid_signal, 1.0).max())
        edges = contour_levels(peak, levels, floor_fraction)
        contours = extract_contours(measurement.signal, edges, reg, pitch, smoothing_px=1.5,
                                    mask=measurement.valid, variance=measurement.variance)
    else:
        band = measurement.band.astype(np.float64)
        top = int(band.max())
        if top < 1:
            raise AcquisitionError("the posterised image has a single band: no contour")
        edges = np.exp(np.arange(top + 1) + 0.5)
        edges[-1] = math.exp(top)
        contours = extract_contours(np.exp(band), edges, reg, pitch, smoothing_px=0.7)
    cut = [c for c in contours if c.touches_border]
    warnings = []
    # the glow's core must be in the frame: the contours of the upper half of
    # the levels may not reach the border (faint outer ones may)
    upper = [c for c in contours if c.edge_index >= (len(edges) - 1) // 2]
    if not contours or any(c.touches_border for c in upper):
        reached = sum(c.touches_border for c in upper)
        raise AcquisitionError(
            f"the glow is cut by the image border: {reached} of the {len(upper)} brighter contours "
            "reach it" if contours else "no contour found: is there a glow?")
    if cut:
        warnings.append(f"{len(cut)} faint contour(s) reach the image border and are not used for shape")
    if measurement.kind == "raw":
        trough = back_trough(measurement.signal, reg, pitch, measurement.variance, measurement.valid)
        shape = classify_contours(contours, trough)
    else:
        trough = back_trough(measurement.band, reg, pitch, banded=True)
        shape = classify_contours(contours, trough, banded=True)
    s, o = measurement.grid_scale, measurement.grid_offset
    ex, ey = reg.entry_px
    return ContourReport(
        entry_px=[ex * s + o, ey * s + o], travel_direction_px=list(reg.travel_direction_px),
        entry_uncertainty_px=reg.entry_uncertainty_px * s,
        direction_uncertainty_deg=reg.direction_uncertainty_deg, levels=[float(e) for e in edges],
        contours=contours, shape=shape, saturation_fraction=measurement.saturation_fraction,
        grid_scale=s, grid_offset=o, warnings=warnings)
