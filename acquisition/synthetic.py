"""Synthetic acquisitions: a render of the laser-slab measurement, as a camera records it.

``write_synthetic_acquisition`` renders the measurement of the reference
paper (Sec. 3.1, Fig. 3; spec ``../shared/spec/measurement.md``) with
:func:`renderer.slab_tracer.render_slab`, passes it through the sensor model
below and writes what a lab would hand over, plus the ground truth:

=====================  ==========================================================
``photo.dng``          the RAW: an RGGB Bayer CFA, uint16 DN, with its black and
                       white levels (read by LibRaw/rawpy; ``acquisition.dng``)
``photo.json``         the sidecar (``acquisition.sidecar``), with the medium's
                       sigma_s and sigma_a; ``camera.entry_px`` optional
``photo.png``          the posterised photograph (spec, *Sensor*; Fig. 3): 8 grey
                       levels, bands of log intensity of the green channel
``photo.truth.json``   the ground truth: phase function, sigma_s, sigma_a,
                       exposure, sensor model, band edges, render settings
=====================  ==========================================================

The truth is not in the sidecar because the sidecar rejects unknown keys.

Sensor model
------------
Units: radiance L in 1/(mm^2 sr) per unit incident laser power (the tracer's
unit), electrons e-, digital numbers DN.

1. *Expected photo-electrons.* Photosite (i, j) of colour c collects
   ``mu[i, j] = exposure_e_mm2_sr * L[i, j] * response[c]`` electrons, where
   ``exposure_e_mm2_sr`` [e- mm^2 sr] lumps laser power, exposure time,
   pixel etendue and quantum efficiency (the electrons a unit-response
   photosite collects per unit radiance), and ``response`` is the relative
   spectral response of the R, G, B filters at the laser wavelength. The
   mosaic is RGGB at the render's resolution: (even row, even column) = R,
   (even, odd) and (odd, even) = G, (odd, odd) = B.
2. *Channel responses.* The measured spectral sensitivities of a Nikon D5100
   (``colour.MSDS_CAMERA_SENSITIVITIES["Nikon 5100 (NPL)"]``, National
   Physical Laboratory measurements shipped with colour-science, 380-780 nm
   in 5 nm steps, Sprague-interpolated), normalised so that green at 532 nm is
   1. At 532 nm: R = 0.11785, G = 1, B = 0.15006 (a green laser mostly excites
   the green photosites; red and blue carry a small fraction, as the spec says).
3. *Noise.* Shot noise: electrons ~ Poisson(mu) (mu capped at 1e12 e-, far
   above saturation); read noise: + Normal(0, ``read_noise_electrons``^2).
4. *Digitisation.* ``DN = round(black_level_dn + gain_dn_per_electron *
   electrons)``, clipped to [0, ``white_level_dn``]: a photosite at the white
   level is saturated (its value is exactly ``white_level_dn``) and carries no
   information. Defaults: gain 0.5 DN/e-, read noise 3 e-, black 512 DN, white
   15000 DN (a 14-bit camera), so the full scale is (15000 - 512) / 0.5 =
   28976 e-.

All random draws come from ``numpy.random.default_rng(seed)``: first the
Poisson array, then the Normal array, both in row-major order.

Posterised image
----------------
The green-channel linear signal in electrons is ``(DN - black) / gain`` at the
green photosites and the mean of the four green neighbours (up, down, left,
right; mirrored at the border) at the red and blue ones. With the floor
``f = max(5 * read_noise_electrons, 1st percentile of the signal)`` (or the
caller's ``png_floor_electrons``) and ``t`` the signal's maximum, the eight
band edges are ``e_k = f * (t / f) ** (k / 7)``, k = 0..7 (equal steps of
log intensity; ``e_0 = f``, ``e_7 = t``). Level 0 is the signal below
``e_0``; level k = 1..7 is ``[e_(k-1), e_k)`` (level 7 includes ``t``).
Level k is written as grey ``round(255 k / 7)``: 0, 36, 73, 109, 146, 182,
219, 255. The edges, in electrons and in DN above black, are in the truth file.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from acquisition.dng import MIN_SIZE, write_cfa_dng
from acquisition.posterise import PosteriseError, grey_of_levels, log_band_edges, posterise_levels
from acquisition.sidecar import Sidecar
from renderer.phase import describe
from renderer.slab_scene import Medium, SlabScene
from renderer.slab_tracer import SlabRender, TracerSettings, render_slab

__all__ = [
    "SensorModel",
    "SensorError",
    "SyntheticAcquisition",
    "write_synthetic_acquisition",
    "channel_responses",
    "camera_color_matrix",
    "bayer_channels",
    "expose_cfa",
    "exposure_for_level",
    "green_signal_electrons",
    "posterise_log",
    "acquisition_paths",
    "CAMERA_SENSITIVITY",
    "POSTERISE_LEVELS",
    "TRUTH_FORMAT",
]

#: The colour-science camera whose measured spectral sensitivities the sensor uses.
CAMERA_SENSITIVITY = "Nikon 5100 (NPL)"
#: Grey levels of the posterised image.
POSTERISE_LEVELS = 8
#: The ``format`` field of ``photo.truth.json``.
TRUTH_FORMAT = "slabfit synthetic acquisition truth 1"
#: Wavelength at which green's response is 1 (the normalisation of ``channel_responses``).
_REFERENCE_WAVELENGTH_NM = 532.0
#: Expected electrons above this are capped before the Poisson draw (far above any white level).
_POISSON_CAP_ELECTRONS = 1e12


class SensorError(ValueError):
    """A sensor parameter or exposure outside its physical range."""


# --------------------------------------------------------------------------
# Camera: spectral response and colour matrix
# --------------------------------------------------------------------------


def _camera_sensitivities(camera: str):
    import colour

    try:
        return colour.MSDS_CAMERA_SENSITIVITIES[camera]
    except KeyError:
        valid = ", ".join(sorted(colour.MSDS_CAMERA_SENSITIVITIES))
        raise SensorError(f"unknown `camera_sensitivity` {camera!r}; valid: {valid}") from None


def channel_responses(wavelength_nm: float, camera: str = CAMERA_SENSITIVITY) -> tuple[float, float, float]:
    """Relative (R, G, B) response of the camera's filters at one wavelength.

    Parameters
    ----------
    wavelength_nm : float
        Laser wavelength, inside the camera data's range (380-780 nm for the
        default camera).
    camera : str
        A key of ``colour.MSDS_CAMERA_SENSITIVITIES``.

    Returns
    -------
    (float, float, float)
        Responses normalised so that green at 532 nm is 1 (dimensionless,
        >= 0). For the default camera at 532 nm: (0.11785, 1, 0.15006).
    """
    sens = _camera_sensitivities(camera)
    lo, hi = float(sens.wavelengths[0]), float(sens.wavelengths[-1])
    x = float(wavelength_nm)
    if not (lo <= x <= hi):
        raise SensorError(f"`wavelength_nm` = {wavelength_nm!r} is outside the {camera} "
                          f"sensitivity data, [{lo:g}, {hi:g}] nm")
    reference = float(sens[_REFERENCE_WAVELENGTH_NM][1])
    values = np.maximum(np.asarray(sens[x], dtype=float), 0.0) / reference
    return tuple(float(v) for v in values)


def camera_color_matrix(camera: str = CAMERA_SENSITIVITY) -> tuple[np.ndarray, np.ndarray]:
    """The DNG ``ColorMatrix1`` (CIE XYZ to camera RGB) and ``AsShotNeutral`` under D65.

    The matrix M is the least-squares fit ``S(lambda) ~ M xbar(lambda)`` of
    the camera sensitivities S (normalised as in :func:`channel_responses`) to
    the CIE 1931 2-degree colour matching functions over 400-700 nm in 5 nm
    steps, scaled (as the DNG specification asks) so that the D65 white,
    Y = 1, maps to a camera RGB whose largest component is 1; that camera RGB
    is the neutral. Only a raw converter's colour rendering uses these: the
    fit uses the CFA values, never colour.

    Returns
    -------
    matrix : ndarray, shape (3, 3)
    neutral : ndarray, shape (3,)
        Each in (0, 1].
    """
    import colour

    sens = _camera_sensitivities(camera)
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    wavelengths = np.arange(400.0, 700.0 + 1e-9, 5.0)
    reference = float(sens[_REFERENCE_WAVELENGTH_NM][1])
    s = np.asarray(sens[wavelengths], dtype=float) / reference
    c = np.asarray(cmfs[wavelengths], dtype=float)
    fit, *_ = np.linalg.lstsq(c, s, rcond=None)
    matrix = fit.T
    white = colour.xy_to_XYZ(colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])
    camera_white = matrix @ np.asarray(white, dtype=float)
    scale = float(camera_white.max())
    return matrix / scale, camera_white / scale


# --------------------------------------------------------------------------
# Sensor
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorModel:
    """The camera sensor of the synthetic acquisition (module docstring, *Sensor model*).

    Attributes
    ----------
    gain_dn_per_electron : float
        Conversion gain, > 0 DN per electron. Default 0.5.
    read_noise_electrons : float
        Standard deviation of the Gaussian read noise, >= 0 e-. Default 3.
    black_level_dn : int
        Signal of no light, >= 0 DN. Default 512.
    white_level_dn : int
        Saturation level, black < white <= 65535 DN. Default 15000 (14-bit).
    camera_sensitivity : str
        The colour-science camera whose spectral sensitivities give the
        channel responses. Default ``"Nikon 5100 (NPL)"``.
    """

    gain_dn_per_electron: float = 0.5
    read_noise_electrons: float = 3.0
    black_level_dn: int = 512
    white_level_dn: int = 15000
    camera_sensitivity: str = CAMERA_SENSITIVITY

    def __post_init__(self):
        gain = float(self.gain_dn_per_electron)
        if not (math.isfinite(gain) and gain > 0.0):
            raise SensorError(f"`gain_dn_per_electron` = {self.gain_dn_per_electron!r} must be "
                              "finite and > 0 DN/e-")
        noise = float(self.read_noise_electrons)
        if not (math.isfinite(noise) and noise >= 0.0):
            raise SensorError(f"`read_noise_electrons` = {self.read_noise_electrons!r} must be "
                              "finite and >= 0 e-")
        black, white = self.black_level_dn, self.white_level_dn
        if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (black, white)):
            raise SensorError(f"`black_level_dn` ({black!r}) and `white_level_dn` ({white!r}) "
                              "must be integers (DN)")
        if not (0 <= black < white <= 65535):
            raise SensorError(f"levels must satisfy 0 <= `black_level_dn` ({black}) < "
                              f"`white_level_dn` ({white}) <= 65535 DN")
        object.__setattr__(self, "gain_dn_per_electron", gain)
        object.__setattr__(self, "read_noise_electrons", noise)
        object.__setattr__(self, "black_level_dn", int(black))
        object.__setattr__(self, "white_level_dn", int(white))
        _camera_sensitivities(self.camera_sensitivity)

    @property
    def full_scale_electrons(self) -> float:
        """Electrons that bring a photosite from black to white, (white - black) / gain."""
        return (self.white_level_dn - self.black_level_dn) / self.gain_dn_per_electron

    def to_dict(self) -> dict:
        return {"gain_dn_per_electron": self.gain_dn_per_electron,
                "read_noise_electrons": self.read_noise_electrons,
                "black_level_dn": self.black_level_dn, "white_level_dn": self.white_level_dn,
                "camera_sensitivity": self.camera_sensitivity}

    @classmethod
    def from_dict(cls, d: dict) -> "SensorModel":
        return cls(**d)


def bayer_channels(shape: tuple[int, int]) -> np.ndarray:
    """Colour index of each photosite of an RGGB mosaic: 0 = R, 1 = G, 2 = B.

    Parameters
    ----------
    shape : (int, int)
        (rows, columns).

    Returns
    -------
    ndarray of int8, shape ``shape``
    """
    rows, cols = (int(v) for v in shape)
    i = np.arange(rows)[:, None] % 2
    j = np.arange(cols)[None, :] % 2
    return (i + j).astype(np.int8)  # (0,0) -> 0 R; (0,1), (1,0) -> 1 G; (1,1) -> 2 B


def _check_exposure(exposure_e_mm2_sr) -> float:
    x = float(exposure_e_mm2_sr)
    if not (math.isfinite(x) and x > 0.0):
        raise SensorError(f"`exposure_e_mm2_sr` = {exposure_e_mm2_sr!r} must be finite and > 0 "
                          "(electrons per unit radiance, e- mm^2 sr)")
    return x


def _check_radiance(radiance) -> np.ndarray:
    radiance = np.asarray(radiance, dtype=np.float64)
    if radiance.ndim != 2:
        raise ValueError(f"`radiance` must be a 2-D image, got shape {radiance.shape}")
    if not np.all(np.isfinite(radiance)) or np.any(radiance < 0.0):
        raise ValueError("`radiance` must be finite and >= 0 everywhere")
    return radiance


def expose_cfa(radiance: np.ndarray, exposure_e_mm2_sr: float, sensor: SensorModel,
               channel_response_rgb: tuple[float, float, float],
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Steps 1, 3 and 4 of the sensor model: radiance to a raw RGGB CFA.

    Parameters
    ----------
    radiance : ndarray, shape (rows, cols)
        Radiance per unit laser power, >= 0 [1/(mm^2 sr)].
    exposure_e_mm2_sr : float
        Electrons per unit radiance of a unit-response photosite, > 0 [e- mm^2 sr].
    sensor : SensorModel
    channel_response_rgb : (float, float, float)
        Relative responses of R, G, B at the laser wavelength (>= 0).
    rng : numpy.random.Generator
        Source of the Poisson and Normal draws (in that order).

    Returns
    -------
    cfa : ndarray of uint16, shape (rows, cols)
        Raw values in [0, white_level_dn] DN.
    expected_electrons : ndarray of float64, shape (rows, cols)
        ``mu``, the expected photo-electrons of each photosite (no noise, no clipping).
    """
    radiance = _check_radiance(radiance)
    exposure = _check_exposure(exposure_e_mm2_sr)
    response = np.asarray(channel_response_rgb, dtype=np.float64)
    if response.shape != (3,) or not np.all(np.isfinite(response)) or np.any(response < 0.0):
        raise SensorError(f"`channel_response_rgb` = {channel_response_rgb!r} must be three "
                          "finite numbers >= 0")
    expected = exposure * radiance * response[bayer_channels(radiance.shape)]
    electrons = rng.poisson(np.minimum(expected, _POISSON_CAP_ELECTRONS)).astype(np.float64)
    if sensor.read_noise_electrons > 0.0:
        electrons += rng.normal(0.0, sensor.read_noise_electrons, size=electrons.shape)
    dn = np.rint(sensor.black_level_dn + sensor.gain_dn_per_electron * electrons)
    cfa = np.clip(dn, 0, sensor.white_level_dn).astype(np.uint16)
    return cfa, expected


def exposure_for_level(radiance: np.ndarray, sensor: SensorModel,
                       channel_response_rgb: tuple[float, float, float],
                       level_fraction: float = 0.9, percentile: float = 99.9) -> float:
    """The exposure that puts a bright green photosite at a fraction of full scale.

    Parameters
    ----------
    radiance : ndarray, shape (rows, cols)
        The render [1/(mm^2 sr)].
    sensor : SensorModel
    channel_response_rgb : (float, float, float)
    level_fraction : float
        Fraction of :attr:`SensorModel.full_scale_electrons`, > 0 (> 1 saturates
        the brightest photosites on purpose).
    percentile : float
        Percentile, in (0, 100], of the green photosites' radiance that is put
        at that level (a percentile below 100 keeps one noisy pixel of the
        render from setting the exposure).

    Returns
    -------
    float
        ``exposure_e_mm2_sr`` [e- mm^2 sr].
    """
    radiance = _check_radiance(radiance)
    if not (math.isfinite(level_fraction) and level_fraction > 0.0):
        raise SensorError(f"`level_fraction` = {level_fraction!r} must be finite and > 0")
    if not (0.0 < percentile <= 100.0):
        raise SensorError(f"`percentile` = {percentile!r} must be in (0, 100]")
    green = radiance[bayer_channels(radiance.shape) == 1] * float(channel_response_rgb[1])
    bright = float(np.percentile(green, percentile))
    if not bright > 0.0:
        raise SensorError(f"the render's green photosites are dark at the {percentile:g}th "
                          "percentile; no exposure can reach the requested level")
    return _check_exposure(level_fraction * sensor.full_scale_electrons / bright)


# --------------------------------------------------------------------------
# Posterised image
# --------------------------------------------------------------------------


def green_signal_electrons(cfa: np.ndarray, sensor: SensorModel) -> np.ndarray:
    """The green-channel linear signal of an RGGB CFA, at every pixel [e-].

    ``(DN - black) / gain`` at the green photosites; at red and blue ones the
    mean of the four green neighbours (up, down, left, right), mirrored at the
    image border (which keeps the Bayer parity).

    Parameters
    ----------
    cfa : ndarray, shape (rows, cols), rows and cols >= 2
        Raw values [DN].
    sensor : SensorModel
        Black level and gain.

    Returns
    -------
    ndarray of float64, shape (rows, cols)
        Electrons (may be slightly negative in the dark, from read noise).
    """
    cfa = np.asarray(cfa)
    if cfa.ndim != 2 or min(cfa.shape) < 2:
        raise ValueError(f"`cfa` must be a 2-D image of at least 2 x 2, got shape {cfa.shape}")
    signal = (cfa.astype(np.float64) - sensor.black_level_dn) / sensor.gain_dn_per_electron
    padded = np.pad(signal, 1, mode="reflect")
    neighbours = (padded[:-2, 1:-1] + padded[2:, 1:-1] + padded[1:-1, :-2] + padded[1:-1, 2:]) / 4.0
    green = bayer_channels(cfa.shape) == 1
    return np.where(green, signal, neighbours)


def posterise_log(signal_electrons: np.ndarray, floor_electrons: float,
                  levels: int = POSTERISE_LEVELS) -> tuple[np.ndarray, np.ndarray]:
    """Posterise a linear signal into bands of log intensity (module docstring).

    Parameters
    ----------
    signal_electrons : ndarray, shape (rows, cols)
        Linear signal (finite).
    floor_electrons : float
        Lowest band edge, > 0 and below the signal's maximum.
    levels : int
        Grey levels, >= 2: level 0 below the floor, ``levels - 1`` equal log
        bands from the floor to the maximum.

    Returns
    -------
    image : ndarray of uint8, shape (rows, cols)
        Level k written as ``round(255 k / (levels - 1))``.
    band_edges_electrons : ndarray, shape (levels,)
        ``floor * (max / floor) ** (k / (levels - 1))``, k = 0 .. levels - 1.
    """
    signal = np.asarray(signal_electrons, dtype=np.float64)
    if not np.all(np.isfinite(signal)):
        raise ValueError("`signal_electrons` must be finite")
    if int(levels) < 2:
        raise ValueError(f"`levels` = {int(levels)} must be >= 2")
    top = float(signal.max())
    try:
        edges = log_band_edges(floor_electrons, top, levels)
    except PosteriseError:
        raise SensorError(f"cannot posterise: the floor ({floor_electrons!r} e-) must be > 0 and "
                          f"below the maximum signal ({top:.6g} e-); raise the exposure or lower "
                          "the floor") from None
    grey = grey_of_levels(posterise_levels(signal, edges), levels)
    return grey, edges


# --------------------------------------------------------------------------
# The acquisition
# --------------------------------------------------------------------------


def acquisition_paths(path: str | os.PathLike) -> dict[str, Path]:
    """The four files of an acquisition named by ``path``.

    Parameters
    ----------
    path : path-like
        ``dir/photo`` or ``dir/photo.dng`` (a ``.dng`` suffix is dropped).

    Returns
    -------
    dict
        ``{"dng": photo.dng, "sidecar": photo.json, "png": photo.png,
        "truth": photo.truth.json}``.
    """
    path = Path(path)
    stem = path.with_suffix("") if path.suffix.lower() == ".dng" else path
    if not stem.name:
        raise ValueError(f"`path` {str(path)!r} names no file")
    return {"dng": stem.with_name(stem.name + ".dng"), "sidecar": stem.with_name(stem.name + ".json"),
            "png": stem.with_name(stem.name + ".png"),
            "truth": stem.with_name(stem.name + ".truth.json")}


@dataclass
class SyntheticAcquisition:
    """One synthetic acquisition (the result of :func:`write_synthetic_acquisition`).

    Attributes
    ----------
    cfa : ndarray of uint16, shape (rows, cols)
        The raw RGGB mosaic written to the DNG [DN].
    expected_electrons : ndarray of float64, shape (rows, cols)
        Expected photo-electrons per photosite, before noise and clipping [e-].
    posterised : ndarray of uint8, shape (rows, cols)
        The posterised image written to the PNG.
    sensor : SensorModel
    exposure_e_mm2_sr : float
        Electrons per unit radiance of a unit-response photosite [e- mm^2 sr].
    wavelength_nm : float
        Laser wavelength.
    channel_response_rgb : (float, float, float)
        Relative R, G, B responses at the wavelength (green at 532 nm = 1).
    seed : int
        Seed of the sensor-noise generator (the render's is ``render.settings["seed"]``).
    saturated_fraction : float
        Fraction of all photosites at the white level, in [0, 1].
    saturated_fraction_green : float
        The same over the green photosites.
    band_edges_electrons : tuple of float
        The posterised image's 8 band edges (module docstring) [e-].
    sidecar : Sidecar
        What ``photo.json`` holds.
    render : SlabRender
        The render (arrays included).
    medium : Medium
        The ground-truth medium (phase function included).
    paths : dict of str
        ``dng``, ``sidecar``, ``png``, ``truth``: the files written.
    """

    cfa: np.ndarray
    expected_electrons: np.ndarray
    posterised: np.ndarray
    sensor: SensorModel
    exposure_e_mm2_sr: float
    wavelength_nm: float
    channel_response_rgb: tuple[float, float, float]
    seed: int
    saturated_fraction: float
    saturated_fraction_green: float
    band_edges_electrons: tuple[float, ...]
    sidecar: Sidecar
    render: SlabRender
    medium: Medium
    paths: dict[str, str] = field(default_factory=dict)

    @property
    def render_relative_stderr(self) -> dict:
        """Monte Carlo noise of the render itself (on top of the sensor's), per pixel.

        Medians of ``stderr / radiance`` over the lit pixels (radiance > 0) and
        over the brightest tenth of them; {} when the render has no stderr.
        """
        radiance, stderr = self.render.radiance, self.render.stderr
        if stderr is None:
            return {}
        lit = radiance > 0.0
        if not lit.any():
            return {}
        relative = stderr[lit] / radiance[lit]
        bright = radiance[lit] >= np.percentile(radiance[lit], 90.0)
        return {"median_lit_pixels": float(np.median(relative)),
                "median_brightest_tenth": float(np.median(relative[bright]))}

    @property
    def metadata(self) -> dict:
        """Everything but the arrays, JSON-serialisable: the truth file's contents."""
        render = self.render.to_dict()
        for key in SlabRender._ARRAYS:
            render.pop(key, None)
        gain = self.sensor.gain_dn_per_electron
        rows, cols = self.cfa.shape
        return {
            "format": TRUTH_FORMAT,
            "phase": self.medium.phase.to_spec(),
            "phase_description": json.loads(describe(self.medium.phase).to_json()),
            "sigma_s_per_mm": self.medium.sigma_s_per_mm,
            "sigma_a_per_mm": self.medium.sigma_a_per_mm,
            "scene": self.render.scene,
            "image_shape": [rows, cols],
            "wavelength_nm": self.wavelength_nm,
            "exposure_e_mm2_sr": self.exposure_e_mm2_sr,
            "sensor": self.sensor.to_dict(),
            "cfa_pattern": "RGGB",
            "channel_response_rgb": list(self.channel_response_rgb),
            "seed": self.seed,
            "saturated_fraction": self.saturated_fraction,
            "saturated_fraction_green": self.saturated_fraction_green,
            "posterised": {
                "levels": POSTERISE_LEVELS,
                "signal": "green-channel linear signal, electrons (module acquisition.synthetic)",
                "band_edges_electrons": list(self.band_edges_electrons),
                "band_edges_dn_above_black": [e * gain for e in self.band_edges_electrons],
                "grey_values": [int(round(255 * k / (POSTERISE_LEVELS - 1)))
                                for k in range(POSTERISE_LEVELS)],
            },
            "sidecar_has_entry_px": self.sidecar.camera.entry_px is not None,
            "render_relative_stderr": self.render_relative_stderr,
            "render": render,
            "files": {k: Path(v).name for k, v in self.paths.items()},
        }


def _check_render(render: SlabRender, scene: SlabScene, medium: Medium) -> None:
    if render.radiance is None:
        raise ValueError("`render` has no image (rendered with TracerSettings(image=False))")
    if render.scene != scene.to_dict() or render.medium != medium.to_dict():
        raise ValueError("`render` was made for another scene or medium than the ones given")


def write_synthetic_acquisition(
    path: str | os.PathLike,
    scene: SlabScene,
    medium: Medium,
    settings: TracerSettings | None = None,
    *,
    exposure_e_mm2_sr: float | None = None,
    seed: int = 0,
    sensor: SensorModel | None = None,
    wavelength_nm: float = 532.0,
    include_entry_px: bool = True,
    png_floor_electrons: float | None = None,
    render: SlabRender | None = None,
    backend: str | None = None,
    progress: Callable[[SlabRender], None] | None = None,
) -> SyntheticAcquisition:
    """Render the laser-slab measurement and write it as a camera acquisition.

    Parameters
    ----------
    path : path-like
        ``dir/photo`` or ``dir/photo.dng``; writes ``photo.dng``, ``photo.json``,
        ``photo.png`` and ``photo.truth.json`` there (the directory is created).
    scene : SlabScene
        Geometry (finite thickness: it goes into the sidecar).
    medium : Medium
        The ground truth: sigma_s, sigma_a, phase function.
    settings : TracerSettings, optional
        The render's photons and seed (default ``TracerSettings()``).
    exposure_e_mm2_sr : float, optional
        Electrons per unit radiance [e- mm^2 sr]; default: the exposure that
        puts the 99.9th percentile of the green photosites at 90 % of full
        scale (:func:`exposure_for_level`).
    seed : int
        Seed of the sensor noise, ``numpy.random.default_rng(seed)``.
    sensor : SensorModel, optional
        Default ``SensorModel()``.
    wavelength_nm : float
        Laser wavelength (sidecar ``laser.wavelength_nm`` and channel responses).
    include_entry_px : bool
        Write ``camera.entry_px`` in the sidecar.
    png_floor_electrons : float, optional
        Lowest band edge of the posterised image; default
        ``max(5 * read_noise_electrons, 1st percentile of the green signal)``.
    render : SlabRender, optional
        A render of exactly this scene and medium to use instead of rendering.
    backend : str, optional
        Passed to :func:`render_slab`.
    progress : callable, optional
        Passed to :func:`render_slab` (called with the render so far per chunk).

    Returns
    -------
    SyntheticAcquisition
    """
    sensor = sensor or SensorModel()
    paths = acquisition_paths(path)
    sidecar = Sidecar.from_scene(scene, medium, wavelength_nm=wavelength_nm,
                                 include_entry_px=include_entry_px)
    response = channel_responses(sidecar.laser.wavelength_nm, sensor.camera_sensitivity)
    if min(scene.image_shape) < MIN_SIZE:  # bad input fails before the render, not after
        raise SensorError(f"`image_shape` {scene.image_shape} is below {MIN_SIZE} x {MIN_SIZE} "
                          "pixels, the smallest DNG LibRaw reads")
    if exposure_e_mm2_sr is not None:
        exposure_e_mm2_sr = _check_exposure(exposure_e_mm2_sr)
    if png_floor_electrons is not None and not (math.isfinite(png_floor_electrons)
                                                and png_floor_electrons > 0.0):
        raise SensorError(f"`png_floor_electrons` = {png_floor_electrons!r} must be finite and > 0")
    if render is None:
        render = render_slab(scene, medium, settings, backend=backend, progress=progress)
    _check_render(render, scene, medium)
    if exposure_e_mm2_sr is None:
        exposure_e_mm2_sr = exposure_for_level(render.radiance, sensor, response)
    exposure = _check_exposure(exposure_e_mm2_sr)
    rng = np.random.default_rng(seed)
    cfa, expected = expose_cfa(render.radiance, exposure, sensor, response, rng)

    signal = green_signal_electrons(cfa, sensor)
    if png_floor_electrons is None:
        png_floor_electrons = max(5.0 * sensor.read_noise_electrons, float(np.percentile(signal, 1.0)))
    grey, edges = posterise_log(signal, png_floor_electrons)

    saturated = cfa >= sensor.white_level_dn
    green = bayer_channels(cfa.shape) == 1
    result = SyntheticAcquisition(
        cfa=cfa,
        expected_electrons=expected,
        posterised=grey,
        sensor=sensor,
        exposure_e_mm2_sr=exposure,
        wavelength_nm=sidecar.laser.wavelength_nm,
        channel_response_rgb=response,
        seed=int(seed),
        saturated_fraction=float(saturated.mean()),
        saturated_fraction_green=float(saturated[green].mean()),
        band_edges_electrons=tuple(float(e) for e in edges),
        sidecar=sidecar,
        render=render,
        medium=medium,
        paths={k: str(v) for k, v in paths.items()},
    )
    truth_text = json.dumps(result.metadata, indent=2, allow_nan=False) + "\n"

    paths["dng"].parent.mkdir(parents=True, exist_ok=True)
    matrix, neutral = camera_color_matrix(sensor.camera_sensitivity)
    write_cfa_dng(paths["dng"], cfa, sensor.black_level_dn, sensor.white_level_dn,
                  cfa_pattern="RGGB", color_matrix_xyz_to_camera=matrix, as_shot_neutral=neutral)
    paths["sidecar"].write_text(sidecar.to_json_text(), encoding="utf-8")
    _write_png(paths["png"], grey)
    paths["truth"].write_text(truth_text, encoding="utf-8")
    return result


def _write_png(path: Path, grey: np.ndarray) -> None:
    import cv2

    if not cv2.imwrite(str(path), grey):
        raise OSError(f"OpenCV could not write {path}")
