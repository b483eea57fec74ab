"""Information-theoretic metric learning (ITML; Davis, Kulis, Jain, Sra, Dhillon 2007).

The learned phase-function metric of Sec. 7.2 is a Mahalanobis metric
d_A(x, y)^2 = (x - y)' A (x - y) on phase functions tabulated over theta,
learned so that pairs the image metric finds close are close and pairs it
finds far are far. ITML finds the A nearest to a prior A_0 in LogDet
divergence subject to d_A(i, j)^2 <= u for similar and >= l for dissimilar
pairs, with slack (trade-off ``gamma``), by cyclic Bregman projections
(Algorithm 1 of Davis et al. 2007): for each constraint (i, j) with
v = x_i - x_j, p = v' A v and delta = +1 (similar) or -1 (dissimilar),

    alpha = min(lambda_ij, delta / 2 (1 / p - gamma / xi_ij)),
    beta  = delta alpha / (1 - delta alpha p),
    xi_ij <- gamma xi_ij / (gamma + delta alpha xi_ij),
    lambda_ij <- lambda_ij - alpha,
    A <- A + beta A v v' A,

until the change of the dual variables is below ``tol``. Written here
because the released metric-learn does not run with current scikit-learn
(issue 7).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ITMLResult", "itml", "pairs_from_distances"]


@dataclass(frozen=True)
class ITMLResult:
    """The learned metric.

    Attributes
    ----------
    matrix : ndarray, shape (d, d)
        A, symmetric positive definite.
    iterations : int
        Sweeps over the constraints.
    converged : bool
    satisfied : float
        Fraction of constraints met by the learned metric (without slack).
    """

    matrix: np.ndarray
    iterations: int
    converged: bool
    satisfied: float

    def distance(self, x, y) -> np.ndarray:
        v = np.atleast_2d(np.asarray(x, float) - np.asarray(y, float))
        return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", v, self.matrix, v), 0.0))


def pairs_from_distances(distances, fraction: float = 0.05, max_pairs: int = 4000, seed: int = 0):
    """Similar and dissimilar pairs from a target distance matrix: the closest and farthest ``fraction``."""
    d = np.asarray(distances, float)
    i, j = np.triu_indices(d.shape[0], k=1)
    values = d[i, j]
    lo, hi = np.quantile(values, [fraction, 1.0 - fraction])
    rng = np.random.default_rng(seed)
    similar = np.flatnonzero(values <= lo)
    dissimilar = np.flatnonzero(values >= hi)
    similar = rng.permutation(similar)[: max_pairs // 2]
    dissimilar = rng.permutation(dissimilar)[: max_pairs // 2]
    pairs = np.concatenate([np.column_stack([i[similar], j[similar]]),
                            np.column_stack([i[dissimilar], j[dissimilar]])])
    labels = np.concatenate([np.ones(len(similar)), -np.ones(len(dissimilar))])
    return pairs, labels


def itml(x, pairs, labels, u: float | None = None, l: float | None = None, gamma: float = 1.0,
         prior=None, max_sweeps: int = 1000, tol: float = 1e-4) -> ITMLResult:
    """Learn A from similar (+1) and dissimilar (-1) pairs (module docstring).

    Parameters
    ----------
    x : ndarray, shape (n, d)
        The items (rows).
    pairs : ndarray of int, shape (m, 2)
    labels : ndarray, shape (m,)
        +1 similar, -1 dissimilar.
    u, l : float, optional
        Distance bounds (squared); default the 5th and 95th percentiles of the
        squared Euclidean distances of the given pairs, as Davis et al. do.
    gamma : float
        Slack trade-off (larger: constraints enforced harder).
    prior : ndarray, optional
        A_0 (default the identity).
    """
    x = np.asarray(x, dtype=np.float64)
    pairs = np.asarray(pairs, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.float64)
    if pairs.ndim != 2 or pairs.shape[1] != 2 or len(pairs) != len(labels):
        raise ValueError("`pairs` must be (m, 2) and `labels` (m,)")
    if not np.all(np.isin(labels, (-1.0, 1.0))):
        raise ValueError("`labels` must be +1 (similar) or -1 (dissimilar)")
    dim = x.shape[1]
    a = np.eye(dim) if prior is None else np.array(prior, dtype=np.float64)
    v_all = x[pairs[:, 0]] - x[pairs[:, 1]]
    sq = np.einsum("ij,ij->i", v_all, v_all)
    if u is None or l is None:
        lo, hi = np.percentile(sq, [5, 95])
        u = lo if u is None else u
        l = hi if l is None else l
    xi = np.where(labels > 0, u, l).astype(np.float64)
    lam = np.zeros(len(pairs))
    converged = False
    sweeps = 0
    for sweeps in range(1, max_sweeps + 1):
        lam_old = lam.copy()
        for c in range(len(pairs)):
            v = v_all[c]
            av = a @ v
            p = float(v @ av)
            if p <= 1e-300:
                continue
            delta = labels[c]
            alpha = min(lam[c], 0.5 * delta * (1.0 / p - gamma / xi[c]))
            beta = delta * alpha / (1.0 - delta * alpha * p)
            xi[c] = gamma * xi[c] / (gamma + delta * alpha * xi[c])
            lam[c] -= alpha
            a += beta * np.outer(av, av)
        change = np.linalg.norm(lam - lam_old) / max(np.linalg.norm(lam_old), 1e-12)
        if change < tol:
            converged = True
            break
    a = 0.5 * (a + a.T)
    learned = np.einsum("ij,jk,ik->i", v_all, a, v_all)
    ok = np.where(labels > 0, learned <= u * (1 + 1e-6), learned >= l * (1 - 1e-6))
    return ITMLResult(a, sweeps, converged, float(np.mean(ok)))
