"""Image distance metrics of Sec. 5.1, on foreground pixels.

For HDR images a and b restricted to the foreground mask:

* ``l1``:        sum |a - b|
* ``l2``:        sqrt(sum (a - b)^2)
* ``cube_root``: sqrt(sum (a^(1/3) - b^(1/3))^2), the metric the study
  settled on (a perceptual compression of intensity).

``distance_matrix`` computes all pairs in float64, in row chunks (so a
study's hundreds of images never need more than ``chunk`` x pixels of
working memory at once), with exact differences (``scipy.spatial.distance.cdist``)
rather than the cancellation-prone ``|a|^2 + |b|^2 - 2 a.b``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist

__all__ = ["METRICS", "distance_matrix", "image_distance"]

METRICS = ("l1", "l2", "cube_root")


def _features(images, mask, metric):
    x = np.asarray(images, dtype=np.float64).reshape(len(images), -1)
    if mask is not None:
        m = np.asarray(mask, bool).ravel()
        if m.size != x.shape[1]:
            raise ValueError(f"`mask` has {m.size} pixels, the images {x.shape[1]}")
        x = x[:, m]
    if not np.all(np.isfinite(x)):
        raise ValueError("images must be finite")
    if metric == "cube_root":
        if np.any(x < 0):
            raise ValueError("the cube-root metric needs non-negative (HDR radiance) images")
        x = np.cbrt(x)
    return x


def distance_matrix(images, metric: str = "cube_root", mask=None, chunk: int = 64) -> np.ndarray:
    """All pairwise distances of ``images`` (n, rows, cols) under ``metric`` (module docstring)."""
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; valid metrics: {', '.join(METRICS)}")
    x = _features(images, mask, metric)
    kind = "cityblock" if metric == "l1" else "euclidean"
    n = len(x)
    out = np.empty((n, n))
    for start in range(0, n, int(chunk)):
        out[start:start + chunk] = cdist(x[start:start + chunk], x, metric=kind)
    return 0.5 * (out + out.T)


def image_distance(a, b, metric: str = "cube_root", mask=None) -> float:
    """The distance between two images."""
    return float(distance_matrix(np.stack([a, b]), metric, mask)[0, 1])
