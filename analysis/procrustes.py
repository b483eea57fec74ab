"""Full Procrustes analysis of planar configurations (App. B; Dryden and Mardia 1998).

* ``procrustes_superimpose(x, y)``: the similarity transform (rotation,
  uniform scale, translation) of ``y`` that best matches ``x`` in least
  squares, Eq. (15).
* ``procrustes_distance(x, y)``: the *full Procrustes distance* d_P: both
  configurations centred and scaled to unit size, then the square root of
  the minimum of Eq. (15); symmetric, in [0, 1].
* ``generalized_procrustes(configs)``: the full Procrustes mean and the RMS
  of full Procrustes distances over a set of configurations, Eq. (17),
  by the standard iteration (superimpose all on the current mean, average,
  normalise) to convergence.

Reflection policy: the paper's Eq. (15) minimises over T in SO(2), proper
rotations only, and so does ``allow_reflection=False`` (the default). MDS
embeddings are defined only up to a reflection, so for comparing
embeddings pass ``allow_reflection=True``, which minimises over O(2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ProcrustesFit", "procrustes_superimpose", "procrustes_distance", "generalized_procrustes"]


@dataclass(frozen=True)
class ProcrustesFit:
    """``fitted = scale * y @ rotation.T + translation`` matches ``x``."""

    rotation: np.ndarray
    scale: float
    translation: np.ndarray
    fitted: np.ndarray
    residual: float


def _check(x, y):
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"configurations must be equal-shaped (n, k) arrays, n >= 2: {x.shape}, {y.shape}")
    return x, y


def _rotation(a, b, allow_reflection):
    """R minimising |a - b R^T| for centred a, b."""
    u, s, vt = np.linalg.svd(a.T @ b)
    d = np.ones(len(s))
    if not allow_reflection and np.linalg.det(u @ vt) < 0:
        d[-1] = -1.0
    return u @ np.diag(d) @ vt, float(np.sum(s * d))


def procrustes_superimpose(x, y, allow_reflection: bool = False) -> ProcrustesFit:
    """Best similarity transform of ``y`` onto ``x`` (Eq. 15)."""
    x, y = _check(x, y)
    mx, my = x.mean(axis=0), y.mean(axis=0)
    a, b = x - mx, y - my
    r, trace = _rotation(a, b, allow_reflection)
    norm_b = float(np.sum(b * b))
    scale = trace / norm_b if norm_b > 0 else 0.0
    fitted = scale * b @ r.T + mx
    return ProcrustesFit(r, scale, mx - scale * my @ r.T, fitted, float(np.sum((x - fitted) ** 2)))


def _normalise(x):
    c = x - x.mean(axis=0)
    size = np.sqrt(np.sum(c * c))
    if size == 0:
        raise ValueError("a configuration with all points equal has no shape")
    return c / size


def procrustes_distance(x, y, allow_reflection: bool = False) -> float:
    """Full Procrustes distance d_P between two configurations (App. B)."""
    x, y = _check(x, y)
    a, b = _normalise(x), _normalise(y)
    r, trace = _rotation(a, b, allow_reflection)
    # the minimum of Eq. (15) is 1 - trace^2; formed from the residual itself, which
    # keeps full precision for nearly identical shapes (1 - trace^2 would cancel)
    return float(np.sqrt(np.sum((a - trace * b @ r.T) ** 2)))


def generalized_procrustes(configurations, allow_reflection: bool = False, tol: float = 1e-12,
                           max_iter: int = 500) -> tuple[np.ndarray, float]:
    """Full Procrustes mean and RMS of full Procrustes distances (Eq. 17)."""
    configs = [_normalise(np.asarray(c, dtype=np.float64)) for c in configurations]
    if len(configs) < 2:
        raise ValueError("need at least two configurations")
    mean = configs[0]
    for _ in range(max_iter):
        aligned = [procrustes_superimpose(mean, c, allow_reflection).fitted for c in configs]
        new = _normalise(np.mean(aligned, axis=0))
        if np.sum((new - mean) ** 2) < tol:
            mean = new
            break
        mean = new
    rms = float(np.sqrt(np.mean([procrustes_distance(mean, c, allow_reflection) ** 2 for c in configs])))
    return mean, rms
