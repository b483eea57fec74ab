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

What a grid pixel measures: a RAW cell's signal is a weighted mean of its
four photosites (``acquisition.raw_ingest`` step 5: inverse-variance weights
of the channels at the laser wavelength, so mostly the two green sites, on
a diagonal), not the mean over the cell's area. Where the glow changes
within a cell (a sharp single-scattering spike at 0.2 mm photosites) the two
differ by many noise sigmas (wax hg:0.9: chi2/pixel 5.5 against 0.9 for the
exact model, and g fitted 0.884). So a render is made on the photosite grid
(:meth:`Measurement.to_scene_kwargs`) and sampled as the cells were
(:meth:`Measurement.cells_from_render`, ``cell_weights``).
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
    cell_weights : ndarray or None, shape (4, rows, cols)
        RAW: the weight of each photosite of a cell in its signal, in the
        order (0, 0), (0, 1), (1, 0), (1, 1) of the 2x2 cell; they sum to 1.
        None: a grid pixel measures the mean over its area (posterised input).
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
    cell_weights: np.ndarray | None = None

    _ARRAYS = ("signal", "variance", "valid", "band", "cell_weights")

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.valid.shape)

    def to_scene_kwargs(self) -> dict:
        """SlabScene arguments for rendering what this measurement sees.

        The grid itself, or, with ``cell_weights``, the photosite grid (2x the
        cells per axis, half the pitch; a cell's centre ``c`` is at photosite
        coordinate ``2 c + 0.5``): sample the render with :meth:`cells_from_render`.
        """
        laser, slab = self.sidecar.laser, self.sidecar.slab
        pitch, shape, entry = self.pixel_pitch_mm, self.shape, self.registration.entry_px
        if self.cell_weights is not None:
            pitch, shape = pitch / 2.0, (2 * shape[0], 2 * shape[1])
            entry = (2.0 * entry[0] + 0.5, 2.0 * entry[1] + 0.5)
        return dict(thickness_mm=slab.thickness_mm, ior=slab.ior, incidence_deg=laser.incidence_deg,
                    beam_radius_mm=laser.beam_radius_mm, pixel_pitch_mm=pitch,
                    image_shape=shape, entry_px=entry,
                    travel_direction_px=self.registration.travel_direction_px)

    def cells_from_render(self, radiance, variance=None, batch_radiance=None):
        """A render made with :meth:`to_scene_kwargs` -> (image, variance) on this measurement's grid.

        With ``cell_weights`` each cell is the weighted sum of its photosites'
        radiance. Its variance comes from the render's per-batch estimates
        (``batch_radiance``, shape (batches, rows, cols)) when given: neighbouring
        photosites are lit by the same photons, so their errors are correlated
        (the squared-weights sum of their variances, the fallback, is 20 %
        low for the soap sample at 32k photons). Without ``cell_weights`` the
        render is already on the grid (its variance from the batches when given).
        """
        radiance = np.asarray(radiance, dtype=np.float64)
        if batch_radiance is not None:
            batches = self.batch_cells(batch_radiance)
            return self._sample(radiance), batches.var(axis=0, ddof=1) / batches.shape[0]
        if self.cell_weights is None:
            return radiance, (None if variance is None else np.asarray(variance, dtype=np.float64))
        return self._sample(radiance), (None if variance is None else self._sample(variance, squared=True))

    def batch_cells(self, batch_radiance) -> np.ndarray:
        """A render's per-batch images (shape (batches, rows, cols) of photosites) on this grid.

        Sampling is linear, so the batches' mean and variance on the grid are those of the
        sampled batches (what :meth:`cells_from_render` and the jackknife of
        ``fitting.optimise.ForwardModel.log_likelihood_stderr`` use).
        """
        return self._sample(np.asarray(batch_radiance, dtype=np.float64))

    def _sample(self, a: np.ndarray, squared: bool = False) -> np.ndarray:
        """Photosite images (any leading axes) to cells with ``cell_weights`` (squared for variances)."""
        if self.cell_weights is None:
            return np.asarray(a, dtype=np.float64)
        rows, cols = self.shape
        w = self.cell_weights * self.cell_weights if squared else self.cell_weights
        a = np.asarray(a, dtype=np.float64).reshape(*np.shape(a)[:-2], rows, 2, cols, 2)
        sites = (a[..., 0, :, 0], a[..., 0, :, 1], a[..., 1, :, 0], a[..., 1, :, 1])
        return sum(wk * site for wk, site in zip(w, sites))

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
                   source=meta["source"], cell_weights=arrays["cell_weights"])
