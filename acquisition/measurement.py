"""A calibrated laser-slab measurement: what every fit and contour starts from.

One type for both inputs the spec allows (``../shared/spec/measurement.md``):

* ``kind = "raw"``: a linear signal per cell with its per-pixel variance and
  a validity mask (``acquisition.raw_ingest``);
* ``kind = "posterised"``: the band index of every pixel; only the band
  boundaries are data (``acquisition.posterised_ingest``).

Coordinates: the measurement's grid may be coarser than the photograph's
(RAW cells are 2x2 photosites). ``photo_px = grid_scale * grid_px +
grid_offset`` maps grid coordinates to the photograph's pixel coordinates
(pixel centres at integers in both), and ``pixel_pitch_mm`` is the grid's
pitch. ``registration`` is in grid coordinates.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from acquisition.registration import Registration
from acquisition.sidecar import Sidecar

__all__ = ["Measurement", "AcquisitionError"]


class AcquisitionError(ValueError):
    """A file that cannot be turned into a measurement; the message says why and what to do."""


@dataclass
class Measurement:
    """A calibrated measurement (module docstring).

    Attributes
    ----------
    kind : {"raw", "posterised"}
    signal : ndarray or None
        Linear signal per grid pixel, in electrons-equivalent of the green
        channel (RAW), None for posterised input.
    variance : ndarray or None
        Noise variance of ``signal`` (Poisson-Gaussian model), same units squared.
    valid : ndarray of bool
        Pixels that may be fitted (False: saturated, near-saturated and their
        neighbours, hot pixels).
    band : ndarray of int or None
        Posterisation level of every pixel (posterised input), else None.
    levels : int or None
        Number of grey levels of a posterised input.
    pixel_pitch_mm : float
        Size of one grid pixel on the slab.
    grid_scale, grid_offset : float
        ``photo_px = grid_scale * grid_px + grid_offset``.
    registration : Registration
        Entry point and travel direction, in grid coordinates.
    saturation_fraction : float
        Fraction of the glow's photosites that are saturated.
    sidecar : Sidecar
    noise_model : dict
        ``{"a": ..., "b": ...}`` with variance = a * signal + b (signal units).
    source : dict
        ``path``, ``sha256``, ``format`` of the input file.
    """

    kind: str
    signal: np.ndarray | None
    variance: np.ndarray | None
    valid: np.ndarray
    band: np.ndarray | None
    levels: int | None
    pixel_pitch_mm: float
    grid_scale: float
    grid_offset: float
    registration: Registration
    saturation_fraction: float
    sidecar: Sidecar
    noise_model: dict = field(default_factory=dict)
    source: dict = field(default_factory=dict)

    _ARRAYS = ("signal", "variance", "valid", "band")

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.valid.shape)

    def to_scene_kwargs(self) -> dict:
        """SlabScene arguments for rendering this measurement's grid."""
        laser, slab = self.sidecar.laser, self.sidecar.slab
        return dict(thickness_mm=slab.thickness_mm, ior=slab.ior, incidence_deg=laser.incidence_deg,
                    beam_radius_mm=laser.beam_radius_mm, pixel_pitch_mm=self.pixel_pitch_mm,
                    image_shape=self.shape, entry_px=self.registration.entry_px,
                    travel_direction_px=self.registration.travel_direction_px)

    def save(self, path) -> Path:
        """Write to one ``.npz`` file (arrays, and the metadata as JSON)."""
        path = Path(path)
        meta = {k: getattr(self, k) for k in ("kind", "levels", "pixel_pitch_mm", "grid_scale",
                                               "grid_offset", "saturation_fraction", "noise_model",
                                               "source")}
        meta["registration"] = self.registration.to_dict()
        meta["sidecar"] = self.sidecar.to_dict()
        arrays = {k: getattr(self, k) for k in self._ARRAYS if getattr(self, k) is not None}
        buffer = io.BytesIO()
        np.savez_compressed(buffer, meta=np.array(json.dumps(meta)), **arrays)
        path.write_bytes(buffer.getvalue())
        return path

    @classmethod
    def load(cls, path) -> "Measurement":
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: (np.array(data[k]) if k in data else None) for k in cls._ARRAYS}
        return cls(kind=meta["kind"], signal=arrays["signal"], variance=arrays["variance"],
                   valid=arrays["valid"], band=arrays["band"], levels=meta["levels"],
                   pixel_pitch_mm=meta["pixel_pitch_mm"], grid_scale=meta["grid_scale"],
                   grid_offset=meta["grid_offset"],
                   registration=Registration.from_dict(meta["registration"]),
                   saturation_fraction=meta["saturation_fraction"],
                   sidecar=Sidecar.from_dict(meta["sidecar"]), noise_model=meta["noise_model"],
                   source=meta["source"])
