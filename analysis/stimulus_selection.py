"""Stimulus selection by affinity propagation tuned to exactly K exemplars (Sec. 6.2).

Affinity propagation (Frey and Dueck 2007; ``sklearn.cluster.AffinityPropagation``)
on similarities ``-d`` (the cube-root image distances in the study) picks
its number of exemplars from the *preference*; the preference giving
exactly ``k`` is found by bisection between the minimum and the maximum
similarity (more preference, more exemplars).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Exemplars", "select_exemplars"]


@dataclass(frozen=True)
class Exemplars:
    """Exemplar indices (sorted), each item's cluster label, and the preference used."""

    indices: np.ndarray
    labels: np.ndarray
    preference: float
    iterations: int


def _run(similarity, preference, seed):
    from sklearn.cluster import AffinityPropagation

    ap = AffinityPropagation(affinity="precomputed", preference=preference, damping=0.9,
                             max_iter=2000, convergence_iter=50, random_state=seed)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # non-convergence is handled by the bisection
            ap.fit(similarity)
    centers = np.asarray(ap.cluster_centers_indices_ if ap.cluster_centers_indices_ is not None else [])
    return centers, np.asarray(ap.labels_)


def select_exemplars(distances, k: int = 40, seed: int = 0, max_bisections: int = 60) -> Exemplars:
    """Exactly ``k`` exemplars of the items with pairwise ``distances``.

    Raises
    ------
    ValueError
        When no preference gives exactly ``k`` (reported with the nearest counts).
    """
    d = np.asarray(distances, dtype=np.float64)
    n = d.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"`k` = {k} must be in [1, {n}]")
    similarity = -d
    off = similarity[~np.eye(n, dtype=bool)]
    lo, hi = float(off.min()) * 2.0, float(off.max())
    seen = {}
    for i in range(max_bisections):
        mid = 0.5 * (lo + hi)
        centers, labels = _run(similarity, mid, seed)
        count = len(centers)
        seen[count] = mid
        if count == k:
            return Exemplars(np.sort(centers), labels, mid, i + 1)
        if count < k:
            lo = mid
        else:
            hi = mid
    raise ValueError(f"no preference gave exactly {k} exemplars; counts seen: {sorted(seen)}")
