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
4. **Noise model**: the variance of a photosite is ``a * s + b`` (DN^2, s in
   DN above black: shot noise through the gain a = DN/e-, read noise b),
   estimated from the data by regressing the local variance of the
   difference G1 - G2 of the two greens of each cell (which removes most of
   the signal), with its 3x3 local mean removed (which removes the rest, a
   locally linear gradient; for white noise this keeps 8/9 of the
   variance), on their mean, over patches (a robust least-squares fit).
5. **Channel weights** from the laser wavelength: the relative responses r_c
   of the camera's R, G, B filters at ``laser.wavelength_nm``
   (``acquisition.synthetic.channel_responses``, colour-science's measured
   camera sensitivities). The cell signal, in green-equivalent DN, is the
   inverse-variance weighted least-squares estimate
   ``S = sum(r_c x_c / v_c) / sum(r_c^2 / v_c)`` with ``v_c = a r_c S + b``
   (one refinement), whose variance ``1 / sum(r_c^2 / v_c)`` is returned.
6. **Masking**: a cell with any photosite at or above 98 % of the white level
   is saturated; it and its 8 neighbours are invalid. Hot photosites (above
   10 noise standard deviations and 3x the median of their 3x3 same-colour
   neighbourhood, in one colour plane only: a real bright feature such as
   the laser spot stands out in every plane) invalidate their cell.
7. **Registration**: from the sidecar when it gives the entry point, else
   measured (``acquisition.registration``).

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
from acquisition.registration import RegistrationError, register
from acquisition.sidecar import Sidecar, photo_and_sidecar
from acquisition.synthetic import channel_responses

__all__ = ["read_raw", "estimate_noise_model", "SATURATION_FRACTION_MAX"]

#: A glow with more than this fraction of its photosites saturated is rejected.
SATURATION_FRACTION_MAX = 0.5
_NEAR_SATURATION = 0.98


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


def estimate_noise_model(g1: np.ndarray, g2: np.ndarray, valid: np.ndarray, patch: int = 8):
    """(a, b) of ``var = a * s + b`` from the two greens of each cell (module docstring, step 4).

    Parameters
    ----------
    g1, g2 : ndarray
        The two green planes, DN above black.
    valid : ndarray of bool
        Cells to use (unsaturated).
    patch : int
        Patch size in cells.
    """
    rows, cols = g1.shape
    means, variances = [], []
    diff = g1 - g2
    diff = diff - ndimage.uniform_filter(diff, size=3, mode="mirror")  # var kept: 8/9
    mean = 0.5 * (g1 + g2)
    for i in range(0, rows - patch + 1, patch):
        for j in range(0, cols - patch + 1, patch):
            ok = valid[i:i + patch, j:j + patch]
            if ok.sum() < patch * patch * 0.9:
                continue
            d = diff[i:i + patch, j:j + patch][ok]
            m = mean[i:i + patch, j:j + patch][ok]
            means.append(m.mean())
            variances.append(0.5 * np.var(d, ddof=1) * 9.0 / 8.0)  # var(g1 - g2) = 2 var(g)
    if len(means) < 4:
        raise AcquisitionError("too few flat patches to estimate the sensor noise; is the image tiny?")
    x, y = np.array(means), np.array(variances)
    # Robust weighted straight-line fit. A patch variance from n samples has a standard deviation
    # of var * sqrt(2 / (n - 1)), so each patch is weighted by 1 / var^2 of the current line
    # (iteratively reweighted least squares); otherwise the bright patches, whose variances are
    # hundreds of times larger, decide the intercept b by extrapolation and it swings with the
    # seed. Patches more than 3 of their own standard deviations off the line are dropped.
    n_eff = 0.9 * patch * patch
    keep = np.ones(len(x), bool)
    weight = np.ones(len(x))
    coef = np.zeros(2)
    for _ in range(6):
        design = np.column_stack([x[keep], np.ones(keep.sum())]) * np.sqrt(weight[keep])[:, None]
        coef, *_ = np.linalg.lstsq(design, y[keep] * np.sqrt(weight[keep]), rcond=None)
        line = np.maximum(coef[0] * x + coef[1], 1e-6 * max(float(np.max(y)), 1e-12))
        weight = 1.0 / line**2
        keep = np.abs(y - line) < 3.0 * line * np.sqrt(2.0 / (n_eff - 1.0)) + 0.05 * np.abs(y)
        if keep.sum() < 4:
            keep = np.ones(len(x), bool)
    a, b = float(max(coef[0], 1e-6)), float(max(coef[1], 1e-6))
    return a, b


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
    a, b = estimate_noise_model(greens[0], greens[1], ~invalid)
    outlier = []
    for p in planes:
        med = ndimage.median_filter(p, size=3, mode="mirror")
        outlier.append((p - med > 10.0 * np.sqrt(a * np.maximum(med, 0.0) + b))
                       & (p > 3.0 * np.maximum(med, 1.0)))
    hot = np.sum(outlier, axis=0) == 1
    valid = ~(invalid | hot)
    responses = dict(zip("RGB", channel_responses(sidecar.laser.wavelength_nm)))
    r = np.array([responses[n] for n in names])
    x = np.stack(planes)
    estimate = np.mean(np.stack(greens), axis=0)  # first guess: the greens
    for _ in range(2):
        v = a * np.maximum(r[:, None, None] * estimate[None], 0.0) + b
        weight = r[:, None, None] / v
        info = np.sum(r[:, None, None] * weight, axis=0)
        estimate = np.sum(weight * x, axis=0) / info
    variance = 1.0 / info
    # what each photosite contributes to its cell's signal (Measurement.cells_from_render)
    cell_weights = (r[:, None, None] * weight / info[None]).astype(np.float32)
    # the glow: cells well above the noise (or saturated)
    glow = ndimage.gaussian_filter(np.where(valid, estimate, 0.0), 1.0) > 10.0 * math.sqrt(b) + 0.01 * (
        np.max(np.where(valid, estimate, 0.0)))
    glow |= saturated
    saturation_fraction = float(saturated.sum() / max(glow.sum(), 1))
    if glow.any() and saturation_fraction > SATURATION_FRACTION_MAX:
        raise AcquisitionError(
            f"{path.name}: {100 * saturation_fraction:.0f} % of the glow is saturated; lower the "
            "exposure (shorter time, smaller aperture, ND filter) and photograph again")
    pitch = 2.0 * sidecar.camera.pixel_pitch_mm
    entry = None
    if sidecar.camera.entry_px is not None:
        entry = tuple((np.asarray(sidecar.camera.entry_px, float) - 0.5) / 2.0)
    direction = sidecar.laser.travel_direction_px if (explicit_direction or entry is not None) else None
    try:
        registration = register(estimate, variance=variance, mask=valid, entry_px=entry,
                                travel_direction_px=direction)
    except RegistrationError as err:
        raise AcquisitionError(f"{path.name}: {err}") from None
    return Measurement(
        kind="raw", signal=estimate, variance=variance, valid=valid, band=None, levels=None,
        pixel_pitch_mm=pitch, grid_scale=2.0, grid_offset=0.5, registration=registration,
        saturation_fraction=saturation_fraction, sidecar=sidecar,
        noise_model={"a": a, "b": b, "units": "DN above black (green-equivalent)"},
        source={"path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                "format": path.suffix.lower().lstrip(".")},
        cell_weights=cell_weights,
    )
