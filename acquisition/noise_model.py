"""The sensor's noise model: a photosite's variance as a function of its signal.

A photosite ``s`` DN above black has the variance (DN^2)

    ``var(s) = b + a * s + c * s^2``

the photon-transfer model of EMVA 1288 (release 4.0, Sec. 2) as seen within
one frame: ``b`` is the read noise (with the ADC's quantisation, at least
1/12 DN^2), ``a * s`` the shot noise through the gain ``a`` (DN per electron)
and ``c * s^2`` noise proportional to the signal, the photo-response
non-uniformity between neighbouring photosites, which one frame cannot tell
from temporal noise (and the Monte Carlo noise of a synthetic acquisition's
truth, whose relative error is the same at every signal level).

Estimated from the photo itself (:func:`estimate_noise_model`) by regressing,
over patches of 16 x 16 photosites, the mean square of a high-pass filter of
the green photosites on their mean signal. The greens form a square lattice
turned by 45 degrees; the filter is the product of second differences along
its two axes (Immerkaer, "Fast noise variance estimation", CVIU 64, 1996, on
that lattice): 4 at the site, -2 at its four diagonal green neighbours, 1 at
the four greens two photosites away along the rows and columns. It
annihilates every polynomial of degree 3 in the image, so a glow's gradient
and curvature do not pass for noise (the difference of the two greens of a
cell, used before, called a sharp wax glow's curvature noise and
overestimated the gain 2x); for white noise its output's variance is
sum(w^2) = 36 times the photosite's. The regression is non-negative least
squares, weighted by each patch's own sampling variance and refitted without
outlying patches.

Why three terms: with the straight line ``a * s + b`` alone, a variance that
grows faster than ``s`` (the bundled samples: their truths' Monte Carlo
noise) tilts the line, its intercept went negative and was clipped to 1e-6,
and every dark pixel's weight in the fit was a million times too large (the
``wax_mix`` sample: chi^2 3,700 per pixel at its truth).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from acquisition.measurement import AcquisitionError

__all__ = ["NoiseModel", "estimate_noise_model", "QUANTISATION_VARIANCE_DN2"]

#: The variance of rounding to whole DN, the least read noise a photosite can have.
QUANTISATION_VARIANCE_DN2 = 1.0 / 12.0

#: The high-pass filter on the green lattice (module docstring):
#: (row offset, column offset, weight) in photosites.
_STENCIL = ((0, 0, 4.0), (1, 1, -2.0), (-1, -1, -2.0), (1, -1, -2.0), (-1, 1, -2.0),
            (2, 0, 1.0), (-2, 0, 1.0), (0, 2, 1.0), (0, -2, 1.0))
_GAIN = sum(w * w for _, _, w in _STENCIL)  # 36: variance gain for white noise
#: Independent samples per filtered green site of a patch: overlapping stencils correlate
#: neighbouring outputs (measured on white noise, 16 x 16 patches: the patch mean of the squared
#: output has the variance of 0.30 x the greens' count of independent squares).
_EFFICIENCY = 0.30


@dataclass(frozen=True)
class NoiseModel:
    """``var(s) = b + a * s + c * s^2`` in DN^2 for a photosite ``s`` DN above black (module docstring).

    Attributes
    ----------
    a : float
        Gain, DN per electron (the shot noise's slope).
    b : float
        Read noise variance, DN^2 (at least ``QUANTISATION_VARIANCE_DN2``).
    c : float
        Relative variance of the noise proportional to the signal (photo-response
        non-uniformity); ``sqrt(c)`` is its relative standard deviation.
    """

    a: float
    b: float
    c: float = 0.0

    def variance(self, signal_dn):
        """The variance (DN^2) of photosites at ``signal_dn`` (negative signal counts as 0)."""
        s = np.maximum(np.asarray(signal_dn, dtype=np.float64), 0.0)
        return self.b + s * (self.a + self.c * s)

    def to_dict(self) -> dict:
        return {"a": self.a, "b": self.b, "c": self.c, "variance": "b + a*s + c*s^2",
                "units": "DN above black (green-equivalent)"}


def _patch_statistics(signal, green, valid, patch):
    """Per patch: mean green signal, the filter's mean square / 36, usable greens."""
    rows, cols = signal.shape
    use = green & valid
    inner = (slice(2, rows - 2), slice(2, cols - 2))

    def shifted(a, dr, dc):
        return a[2 + dr:rows - 2 + dr, 2 + dc:cols - 2 + dc]

    filtered = np.zeros_like(signal)
    usable = np.zeros_like(use)
    filtered[inner] = sum(w * shifted(signal, dr, dc) for dr, dc, w in _STENCIL)
    usable[inner] = np.logical_and.reduce([shifted(use, dr, dc) for dr, dc, _ in _STENCIL])
    means, variances, counts = [], [], []
    for i in range(0, rows - patch + 1, patch):
        for j in range(0, cols - patch + 1, patch):
            ok = usable[i:i + patch, j:j + patch]
            if ok.sum() < 0.45 * patch * patch:  # 90 % of the patch's greens
                continue
            means.append(signal[i:i + patch, j:j + patch][ok].mean())
            variances.append(np.mean(filtered[i:i + patch, j:j + patch][ok] ** 2) / _GAIN)
            counts.append(ok.sum())
    return np.array(means), np.array(variances), np.array(counts, dtype=np.float64)


def estimate_noise_model(signal: np.ndarray, green: np.ndarray, valid: np.ndarray,
                         patch: int = 16) -> NoiseModel:
    """The :class:`NoiseModel` of a CFA, from its green photosites (module docstring).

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
    x, y, counts = _patch_statistics(np.asarray(signal, dtype=np.float64), green, valid, patch)
    if len(x) < 4:
        raise AcquisitionError("too few flat patches to estimate the sensor noise; is the image tiny?")
    # A patch's mean square from n_eff independent squares has a standard deviation of
    # var * sqrt(2 / n_eff), so each patch is weighted by 1 / var^2 of the current model
    # (iteratively reweighted); otherwise the bright patches, whose variances are hundreds of
    # times larger, decide the intercept b by extrapolation and it swings with the seed. Patches
    # more than 3 of their own standard deviations off the model are dropped.
    n_eff = _EFFICIENCY * counts
    design = np.column_stack([x.clip(0.0), np.ones_like(x), x.clip(0.0) ** 2])
    column_scale = np.maximum(np.max(np.abs(design), axis=0), 1e-300)  # conditioning
    keep = np.ones(len(x), bool)
    weight = np.ones(len(x))
    coef = np.zeros(3)
    for _ in range(6):
        root = np.sqrt(weight[keep])
        coef, _ = optimize.nnls(design[keep] / column_scale * root[:, None], y[keep] * root)
        coef = coef / column_scale
        model = np.maximum(design @ coef, 1e-6 * max(float(np.max(y)), 1e-12))
        weight = 1.0 / model**2
        keep = np.abs(y - model) < 3.0 * model * np.sqrt(2.0 / n_eff) + 0.05 * np.abs(y)
        if keep.sum() < 4:
            keep = np.ones(len(x), bool)
    a, b, c = (float(v) for v in coef)
    return NoiseModel(a=max(a, 1e-6), b=max(b, QUANTISATION_VARIANCE_DN2), c=c)
