"""The laser entry point as a nuisance parameter of the likelihood (issue 5).

When the entry point was measured from the photo (``acquisition.registration``,
``source == "image"``), it is known only to its uncertainty sigma (one
standard deviation, pixels). A render placed at the estimate is then moved by
a sub-pixel shift delta = (dx, dy) and the log-likelihood is profiled over
delta with a Gaussian prior of that sigma,

    log L_p = max_delta [ log L(render shifted by delta) - |delta|^2 / (2 sigma^2) ],

|delta| at most ``MAX_SIGMAS`` sigma per axis, by Nelder-Mead from delta = 0.
No new render is needed: the shift is bilinear, and the render's Monte Carlo
variance is shifted with the squared weights (the variance of a weighted sum
of independent pixels), so the likelihood's noise model stays right. An entry
point given by the sidecar is exact and is not moved.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

import numpy as np
from scipy import optimize

__all__ = ["bilinear_shift", "profile_entry_shift", "MAX_SIGMAS", "MIN_SIGMA_PX"]

#: The shift is searched within this many standard deviations per axis.
MAX_SIGMAS = 3.0

#: Below this uncertainty (pixels) the entry point is treated as known.
MIN_SIGMA_PX = 0.02


def _shift_axis(a: np.ndarray, shift: float, axis: int, squared: bool) -> np.ndarray:
    """Shift ``a`` by ``shift`` pixels along ``axis`` (content moves towards +shift), edges replicated."""
    whole = math.floor(shift)
    frac = shift - whole
    n = a.shape[axis]
    index = np.clip(np.arange(n) - whole, 0, n - 1)  # out[i] = a[i - whole] ...
    lower = np.take(a, index, axis=axis)
    upper = np.take(a, np.clip(index - 1, 0, n - 1), axis=axis)  # ... mixed with a[i - whole - 1]
    w0, w1 = (1.0 - frac, frac)
    if squared:
        w0, w1 = w0 * w0, w1 * w1
    return w0 * lower + w1 * upper


def bilinear_shift(image, dx: float, dy: float, squared_weights: bool = False) -> np.ndarray:
    """``image`` moved by (dx columns, dy rows); with ``squared_weights`` for shifting a variance map."""
    a = np.asarray(image, dtype=np.float64)
    return _shift_axis(_shift_axis(a, dy, 0, squared_weights), dx, 1, squared_weights)


def profile_entry_shift(score: Callable, radiance, variance, sigma_px: float):
    """Profile ``score(radiance, variance) -> LikelihoodResult`` over the entry shift (module docstring).

    Returns
    -------
    (LikelihoodResult, (dx, dy))
        The profiled result (its ``log_likelihood`` includes the prior term,
        its ``nuisance`` ends with dx, dy) and the shift in pixels.
    """
    base = score(radiance, variance)
    if not (sigma_px > MIN_SIGMA_PX and math.isfinite(sigma_px)):
        return replace(base, nuisance=tuple(base.nuisance) + (0.0, 0.0)), (0.0, 0.0)
    limit = MAX_SIGMAS * sigma_px
    cache: dict = {}

    def evaluate(z):
        dx, dy = (float(np.clip(v, -limit, limit)) for v in z)
        key = (round(dx, 6), round(dy, 6))
        if key not in cache:
            result = score(bilinear_shift(radiance, dx, dy), bilinear_shift(variance, dx, dy, True))
            cache[key] = (result, result.log_likelihood - 0.5 * (dx * dx + dy * dy) / sigma_px**2)
        return cache[key]

    best = optimize.minimize(lambda z: -evaluate(z)[1], np.zeros(2), method="Nelder-Mead",
                             options={"xatol": 0.01, "fatol": 1e-3, "maxfev": 80,
                                      "initial_simplex": [[0, 0], [0.5 * sigma_px, 0], [0, 0.5 * sigma_px]]})
    dx, dy = (float(np.clip(v, -limit, limit)) for v in best.x)
    result, penalised = evaluate([dx, dy])
    if penalised < base.log_likelihood:  # never worse than not moving
        return replace(base, nuisance=tuple(base.nuisance) + (0.0, 0.0)), (0.0, 0.0)
    return replace(result, log_likelihood=float(penalised), nuisance=tuple(result.nuisance) + (dx, dy)), (dx, dy)
