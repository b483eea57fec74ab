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
   estimated from the data by regressing, over patches, the mean square of a
   high-pass filter of the green photosites on their mean signal (a robust
   least-squares fit). The greens form a square lattice turned by 45 degrees;
   the filter is the product of second differences along its two axes
   (Immerkaer, "Fast noise variance estimation", CVIU 64, 1996, on that
   lattice): 4 at the site, -2 at its four diagonal green neighbours, 1 at
   the four greens two photosites away along the rows and columns. It
   annihilates every polynomial of degree 3 in the image, so a glow's
   gradient and curvature do not pass for noise (the difference of the two
   greens of a cell, used before, called a sharp wax glow's curvature noise
   and overestimated the gain 2x); for white noise its output's variance is
   sum(w^2) = 36 times the photosite's.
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


#: The high-pass filter of the noise model on the green lattice (module docstring, step 4):
#: (row offset, column offset, weight) in photosites.
_NOISE_STENCIL = ((0, 0, 4.0), (1, 1, -2.0), (-1, -1, -2.0), (1, -1, -2.0), (-1, 1, -2.0),
                  (2, 0, 1.0), (-2, 0, 1.0), (0, 2, 1.0), (0, -2, 1.0))
_NOISE_GAIN = sum(w * w for _, _, w in _NOISE_STENCIL)  # 36: variance gain for white noise
#: Independent samples per filtered green site of a patch: overlapping stencils correlate
#: neighbouring outputs (measured on white noise, 16 x 16 patches: the patch mean of the squared
#: output has the variance of 0.30 x the greens' count of independent squares).
_NOISE_EFFICIENCY = 0.30


def estimate_noise_model(signal: np.ndarray, green: np.ndarray, valid: np.ndarray, patch: int = 16):
    """(a, b) of ``var = a * s + b`` from the green photosites (module docstring, step 4).

    Parameters
    ----------
    signal : ndarray, shape (rows, cols)
        The CFA in DN above black (after any dark frame).
    green : ndarray of bool, same shape
        The green photosites.
    valid : ndarray of bool, same shape
        Photosites to use (unsaturated and away from saturation).
    patch : int
        Patch size in photosites.

    Raises
    ------
    AcquisitionError
        Fewer than four patches with enough usable greens.
    """
    signal = np.asarray(signal, dtype=np.float64)
    rows, cols = signal.shape
    use = green & valid
    inner = (slice(2, rows - 2), slice(2, cols - 2))

    def shifted(a, dr, dc):
        return a[2 + dr:rows - 2 + dr, 2 + dc:cols - 2 + dc]

    filtered = np.zeros_like(signal)
    usable = np.zeros_like(use)
    filtered[inner] = sum(w * shifted(signal, dr, dc) for dr, dc, w in _NOISE_STENCIL)
    usable[inner] = np.logical_and.reduce([shifted(use, dr, dc) for dr, dc, _ in _NOISE_STENCIL])
    means, variances, counts = [], [], []
    for i in range(0, rows - patch + 1, patch):
        for j in range(0, cols - patch + 1, patch):
            ok = usable[i:i + patch, j:j + patch]
            if ok.sum() < 0.45 * patch * patch:  # 90 % of the patch's greens
                continue
            means.append(signal[i:i + patch, j:j + patch][ok].mean())
            variances.append(np.mean(filtered[i:i + patch, j:j + patch][ok] ** 2) / _NOISE_GAIN)
            counts.append(ok.sum())
    if len(means) < 4:
        raise AcquisitionError("too few flat patches to estimate the sensor noise; is the image tiny?")
    x, y = np.array(means), np.array(variances)
    # Robust weighted straight-line fit. A patch's mean square from n_eff independent squares has
    # a standard deviation of var * sqrt(2 / n_eff), so each patch is weighted by 1 / var^2 of the
    # current line (iteratively reweighted least squares); otherwise the bright patches, whose
    # variances are hundreds of times larger, decide the intercept b by extrapolation and it
    # swings with the seed. Patches more than 3 of their own standard deviations off the line
    # are dropped.
    n_eff = _NOISE_EFFICIENCY * np.array(counts, dtype=np.float64)
    keep = np.ones(len(x), bool)
    weight = np.ones(len(x))
    coef = np.zeros(2)
    for _ in range(6):
        design = np.column_stack([x[keep], np.ones(keep.sum())]) * np.sqrt(weight[keep])[:, None]
        coef, *_ = np.linalg.lstsq(design, y[keep] * np.sqrt(weight[keep]), rcond=None)
        line = np.maximum(coef[0] * x + coef[1], 1e-6 * max(float(np.max(y)), 1e-12))
        weight = 1.0 / line**2
        keep = np.abs(y - line) < 3.0 * line * np.sqrt(2.0 / n_eff) + 0.05 * np.abs(y)
        if keep.sum() < 4:
            keep = np.ones(len(x), bool)
    a, b = float(max(coef[0], 1e-6)), float(max(coef[1], 1e-6))
    return a, b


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
        a, b = estimate_noise_model(signal, green_sites, ~invalid_sites)
    except AcquisitionError:
        if saturated.mean() > 0.1:  # no unsaturated patches left to measure the noise in
            raise _saturated(path, saturated.mean(), "image") from None
        raise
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
        raise _saturated(path, saturation_fraction, "glow")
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
