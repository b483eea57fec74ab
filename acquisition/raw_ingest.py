"""RAW photographs (DNG, CR2, NEF, ARW, ... anything LibRaw reads) to a Measurement.

Steps (spec, *Sensor*):

1. **Read** the CFA with rawpy: ``raw_image_visible`` straight from the file,
   no demosaicing, gamma or auto-brightness; black level per channel and the
   white level from the file; the Bayer pattern from ``raw_pattern`` and
   ``color_desc``.
2. **Dark frame** (optional): a second RAW of the same size taken with the
   laser off, subtracted photosite by photosite (its black level removed too).
3. **Cells**: each 2x2 Bayer cell gives one grid pixel (pitch doubled) with
   four values R, G1, G2, B in DN above black.
4. **Noise model** (``acquisition.noise_model``): the variance of a
   photosite is ``b + a * s + c * s^2`` (read, shot and signal-proportional
   noise), estimated from the green photosites of the photo itself.
5. **Channel weights** from the laser wavelength: the relative responses r_c
   of the camera's R, G, B filters at ``laser.wavelength_nm``
   (``acquisition.synthetic.channel_responses``, colour-science's measured
   camera sensitivities). The cell signal, in green-equivalent DN, is the
   inverse-variance weighted least-squares estimate
   ``S = sum(r_c x_c / v_c) / sum(r_c^2 / v_c)`` with ``v_c`` the noise
   model's at ``r_c S'`` (one refinement), whose variance
   ``1 / sum(r_c^2 / v_c)`` is returned. ``S'`` is S estimated from the
   cell's neighbours alone (:func:`neighbour_level`): with its own noisy
   value a cell would set its own weight in the fit, the cells that came out
   low too heavy (on the ``wax_mix`` sample the darkest 1 % of the cells had
   chi^2 102 per cell at its truth so; a dim synthetic glow's weighted mean
   was 12 standard errors low).
6. **Masking**: a cell with any photosite at or above 98 % of the white level
   is saturated; it and its 8 neighbours are invalid. Hot photosites (above
   10 noise standard deviations and 3x the median of their 3x3 same-colour
   neighbourhood, in one colour plane only: a real bright feature such as
   the laser spot stands out in every plane) invalidate their cell.
7. **Registration**: from the sidecar when it gives the entry point, else
   measured (``acquisition.registration``) on the green photosites at full
   resolution, saturated photosites as censored data
   (:func:`register_photosites`).

Errors (:class:`~acquisition.measurement.AcquisitionError`, one line each):
not a RAW file, a truncated or corrupt one, an unsupported format, a
non-Bayer sensor, an image with no glow, an all-saturated glow.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
from scipy import ndimage

from acquisition.measurement import AcquisitionError, Measurement
from acquisition.noise_model import estimate_noise_model
from acquisition.registration import RegistrationError, register
from acquisition.sidecar import Sidecar, photo_and_sidecar
from acquisition.synthetic import channel_responses

__all__ = ["read_raw", "SATURATION_FRACTION_MAX"]

#: A glow with more than this fraction of its photosites saturated is rejected.
SATURATION_FRACTION_MAX = 0.5
_NEAR_SATURATION = 0.98
#: A cell's centre in photo pixels: ``_CELL_SCALE * cell + _CELL_OFFSET`` (Measurement.grid_scale/offset).
_CELL_SCALE, _CELL_OFFSET = 2.0, 0.5
#: The Gaussian (cells) of the neighbours' signal at which the noise model gives a cell's variance (step 5).
VARIANCE_SMOOTHING_CELLS = 1.0


def neighbour_level(signal: np.ndarray, valid: np.ndarray, sigma_cells: float = VARIANCE_SMOOTHING_CELLS):
    """Each cell's signal estimated from its valid neighbours alone (module docstring, step 5).

    A Gaussian of ``sigma_cells`` (5 x 5 cells at 1) with its centre weight removed, normalised
    over the valid cells it covers; a cell with no valid neighbour keeps its own value. Being
    independent of the cell's own noise, it weights the cell without bias.
    """
    half = max(1, int(math.ceil(2.0 * sigma_cells)))
    offsets = np.arange(-half, half + 1)
    kernel = np.exp(-0.5 * (offsets[:, None] ** 2 + offsets[None, :] ** 2) / sigma_cells**2)
    kernel[half, half] = 0.0
    mask = np.asarray(valid, dtype=np.float64)
    total = ndimage.convolve(np.where(valid, signal, 0.0), kernel, mode="constant")
    norm = ndimage.convolve(mask, kernel, mode="constant")
    return np.where(norm > 1e-3 * kernel.sum(), total / np.maximum(norm, 1e-300), signal)


def register_photosites(signal, cfa, green_sites, site_response, near_white, clip_dn, hot_sites, noise,
                        entry_px=None, travel_direction_px=None):
    """Register the glow on the photosites (module docstring, step 7); coordinates in photo pixels.

    The entry edge of a sharp glow is a pixel or two wide, under a 2x2 cell:
    it is fitted on the green photosites at full resolution (the others
    interpolated from their four green neighbours for the geometry). A
    saturated photosite of any colour is censored data, its green-equivalent
    signal at least ``(clip - offset) / r`` (``clipped_at`` of
    :func:`acquisition.registration.register`): the laser spot is often
    saturated, and it hides the very edge that marks the entry point (on the
    ``soap_hg_no_entry`` sample the spot is clipped from the entry to 7 px
    ahead; fitted on cells without the censored pixels the entry point came
    out 1.05 px ahead). Unlike the fit's cells (step 6), the neighbours of a
    saturated photosite stay data here: a guard ring would blank the very
    pixel or two where the edge rises out of the clipped spot (on the
    ``wax_hg`` sample a one-photosite ring put the entry 0.8 px behind, with
    a stated uncertainty of 0.26 px), and the sensor is linear up to the
    clipping level.

    Parameters
    ----------
    signal, cfa : ndarray
        DN above black (dark frame removed) and the raw DN, per photosite.
    green_sites, near_white, hot_sites : ndarray of bool
        Green photosites; those at or above ``clip_dn``; those of hot cells.
    site_response : ndarray
        Each photosite's relative response at the laser wavelength (green 1).
    noise : NoiseModel
        Photosite variance against signal.
    """
    k = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    green = np.where(green_sites, signal, 0.0)
    around = ndimage.convolve(green, k, mode="mirror") / np.maximum(
        ndimage.convolve(green_sites.astype(float), k, mode="mirror"), 1.0)
    plane = np.where(green_sites, signal, around)  # the green plane at every photosite
    valid = ~(near_white | hot_sites)
    variance = noise.variance(np.maximum(neighbour_level(plane, valid), 0.0))
    clipped_at = np.where(near_white, (clip_dn - (cfa - signal)) / site_response, np.nan)
    return register(plane, variance=variance, mask=valid, entry_px=entry_px,
                    travel_direction_px=travel_direction_px, clipped_at=clipped_at, measured=green_sites)


def _rawpy_error_types():
    import rawpy

    return (rawpy.LibRawError, rawpy.NotSupportedError, OSError)


def _read_cfa(path: Path):
    import rawpy

    try:
        with rawpy.imread(str(path)) as raw:
            cfa = np.array(raw.raw_image_visible, dtype=np.float64)
            colors = np.array(raw.raw_colors_visible)
            desc = raw.color_desc.decode("ascii", "replace")
            black = np.array(raw.black_level_per_channel, dtype=np.float64)
            white = float(raw.white_level)
            pattern = np.array(raw.raw_pattern)
    except _rawpy_error_types() as err:
        kind = type(err).__name__
        if "Unsupported" in kind or "NotSupported" in kind:
            why = "not a RAW format LibRaw supports (is it a JPEG or PNG? then it is a posterised image)"
        elif "IO" in kind or "Data" in kind:
            why = "the file is truncated or corrupt"
        else:
            why = f"LibRaw cannot read it ({kind}: {err})"
        raise AcquisitionError(f"{path.name}: {why}") from None
    if cfa.ndim != 2 or pattern is None or pattern.shape != (2, 2) or len(desc) < 3:
        raise AcquisitionError(f"{path.name}: not a 2x2 Bayer sensor (pattern {pattern!r}, colours {desc!r})")
    return cfa, colors, desc, black, white


def _saturated(path: Path, fraction: float, where: str) -> AcquisitionError:
    """The error for a photo too saturated to use: how much of ``where`` and what to do."""
    return AcquisitionError(f"{path.name}: {100 * fraction:.0f} % of the {where} is saturated; lower the "
                            "exposure (shorter time, smaller aperture, ND filter) and photograph again")


def read_raw(path, sidecar: Sidecar | None = None, dark_frame=None) -> Measurement:
    """Read a RAW photograph and its sidecar into a :class:`Measurement`.

    Parameters
    ----------
    path : path-like
        The RAW file.
    sidecar : Sidecar, optional
        Defaults to ``path`` with the suffix ``.json``.
    dark_frame : path-like, optional
        A RAW of the same scene with the laser off.

    Raises
    ------
    AcquisitionError
        With the file name and what is wrong (module docstring).
    """
    path, sidecar, explicit_direction = photo_and_sidecar(path, sidecar)
    cfa, colors, desc, black, white = _read_cfa(path)
    rows, cols = (cfa.shape[0] // 2) * 2, (cfa.shape[1] // 2) * 2
    cfa, colors = cfa[:rows, :cols], colors[:rows, :cols]
    near_white = cfa >= _NEAR_SATURATION * white
    signal = cfa - black[colors]
    if dark_frame is not None:
        dark, dark_colors, _, dark_black, _ = _read_cfa(Path(dark_frame))
        if dark.shape[0] < rows or dark.shape[1] < cols:
            raise AcquisitionError(f"{Path(dark_frame).name}: dark frame {dark.shape} is smaller "
                                   f"than the photo {cfa.shape}")
        signal = signal - (dark[:rows, :cols] - dark_black[dark_colors[:rows, :cols]])
    # planes of the 2x2 cells, by colour name
    names = [desc[colors[i, j]] for i in (0, 1) for j in (0, 1)]
    planes = [signal[i::2, j::2] for i in (0, 1) for j in (0, 1)]
    sat_planes = [near_white[i::2, j::2] for i in (0, 1) for j in (0, 1)]
    if sorted(names) != ["B", "G", "G", "R"]:
        raise AcquisitionError(f"{path.name}: unsupported colour filter array {''.join(names)} "
                               "(slabfit reads RGGB-family Bayer sensors)")
    saturated = np.logical_or.reduce(sat_planes)
    invalid = ndimage.binary_dilation(saturated, structure=np.ones((3, 3), bool))
    greens = [p for p, n in zip(planes, names) if n == "G"]
    green_sites = np.isin(colors, [k for k, n in enumerate(desc) if n == "G"])
    invalid_sites = np.repeat(np.repeat(invalid, 2, axis=0), 2, axis=1)
    try:
        noise = estimate_noise_model(signal, green_sites, ~invalid_sites)
    except AcquisitionError:
        if saturated.mean() > 0.1:  # no unsaturated patches left to measure the noise in
            raise _saturated(path, saturated.mean(), "image") from None
        raise
    outlier = []
    for p in planes:
        med = ndimage.median_filter(p, size=3, mode="mirror")
        outlier.append((p - med > 10.0 * np.sqrt(noise.variance(med)))
                       & (p > 3.0 * np.maximum(med, 1.0)))
    hot = np.sum(outlier, axis=0) == 1
    valid = ~(invalid | hot)
    responses = dict(zip("RGB", channel_responses(sidecar.laser.wavelength_nm)))
    r = np.array([responses[n] for n in names])
    x = np.stack(planes)
    estimate = np.mean(np.stack(greens), axis=0)  # first guess: the greens
    for _ in range(2):
        level = neighbour_level(estimate, valid)
        v = noise.variance(r[:, None, None] * level[None])
        weight = r[:, None, None] / v
        info = np.sum(r[:, None, None] * weight, axis=0)
        estimate = np.sum(weight * x, axis=0) / info
    variance = 1.0 / info
    # what each photosite contributes to its cell's signal (Measurement.cells_from_render)
    cell_weights = (r[:, None, None] * weight / info[None]).astype(np.float32)
    # the glow: cells well above the noise (or saturated)
    glow = ndimage.gaussian_filter(np.where(valid, estimate, 0.0), 1.0) > 10.0 * math.sqrt(noise.b) + 0.01 * (
        np.max(np.where(valid, estimate, 0.0)))
    glow |= saturated
    saturation_fraction = float(saturated.sum() / max(glow.sum(), 1))
    if glow.any() and saturation_fraction > SATURATION_FRACTION_MAX:
        raise _saturated(path, saturation_fraction, "glow")
    pitch = 2.0 * sidecar.camera.pixel_pitch_mm
    entry = sidecar.camera.entry_px
    direction = sidecar.laser.travel_direction_px if (explicit_direction or entry is not None) else None
    site_response = np.tile(r.reshape(2, 2), (rows // 2, cols // 2))
    hot_sites = np.repeat(np.repeat(hot, 2, axis=0), 2, axis=1)
    try:
        registration = register_photosites(signal, cfa, green_sites, site_response, near_white,
                                           _NEAR_SATURATION * white, hot_sites, noise,
                                           entry_px=entry, travel_direction_px=direction)
    except RegistrationError as err:
        raise AcquisitionError(f"{path.name}: {err}") from None
    registration = registration.to_grid(_CELL_SCALE, _CELL_OFFSET)  # photo pixels -> cells
    return Measurement(
        kind="raw", signal=estimate, variance=variance, valid=valid, band=None, levels=None,
        pixel_pitch_mm=pitch, grid_scale=_CELL_SCALE, grid_offset=_CELL_OFFSET, registration=registration,
        saturation_fraction=saturation_fraction, sidecar=sidecar,
        noise_model=noise.to_dict(),
        source={"path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                "format": path.suffix.lower().lstrip(".")},
        cell_weights=cell_weights,
    )
