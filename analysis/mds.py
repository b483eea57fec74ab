"""Classical multidimensional scaling (Torgerson 1952), as used in Sec. 5.

From a matrix of pairwise distances D (n x n, symmetric, zero diagonal),
the doubly centred Gram matrix B = -1/2 J D^2 J (J = I - 11'/n) is
eigendecomposed in full; the embedding in k dimensions is V_k sqrt(L_k)
for the k largest eigenvalues. The *energy* of the first k dimensions is
sum(L_1..L_k) / sum(|L|) over the full spectrum (negative eigenvalues of a
non-Euclidean distance count with their magnitude), the quantity Sec. 5
reports (>= 99 % for two dimensions). Computed in float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MDSResult", "classical_mds"]


@dataclass(frozen=True)
class MDSResult:
    """An embedding and its spectrum.

    Attributes
    ----------
    coordinates : ndarray, shape (n, k)
    eigenvalues : ndarray, shape (n,)
        The full spectrum of B, decreasing.
    energy : float
        Fraction of the spectrum's magnitude in the first k eigenvalues.
    """

    coordinates: np.ndarray
    eigenvalues: np.ndarray
    energy: float


def classical_mds(distances, dimensions: int = 2) -> MDSResult:
    """Torgerson's classical MDS of a distance matrix (module docstring)."""
    d = np.asarray(distances, dtype=np.float64)
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise ValueError(f"`distances` must be a square matrix, got shape {d.shape}")
    if not np.all(np.isfinite(d)) or np.any(d < 0):
        raise ValueError("`distances` must be finite and non-negative")
    if not np.allclose(d, d.T, rtol=1e-10, atol=1e-12 * max(d.max(), 1.0)):
        raise ValueError("`distances` must be symmetric")
    n = d.shape[0]
    k = int(dimensions)
    if not 1 <= k <= n:
        raise ValueError(f"`dimensions` = {dimensions} must be in [1, {n}]")
    j = np.eye(n) - np.full((n, n), 1.0 / n)
    b = -0.5 * j @ (d * d) @ j
    b = 0.5 * (b + b.T)
    values, vectors = np.linalg.eigh(b)
    order = np.argsort(values)[::-1]
    values, vectors = values[order], vectors[:, order]
    positive = np.maximum(values[:k], 0.0)
    coords = vectors[:, :k] * np.sqrt(positive)
    total = float(np.sum(np.abs(values)))
    energy = float(np.sum(values[:k]) / total) if total > 0 else 1.0
    return MDSResult(coords, values, energy)
