"""Simulated observers for the triplet experiment (Sec. 6.2-6.4), for testing and planning.

An observer sees a triplet (reference i, candidates j and k) and answers
which candidate is more similar to the reference, by a set of distances
(a study's, or a known configuration's), flipping the answer with
probability ``inconsistency``. ``consistency`` is the paper's measure
(Sec. 6.4): the mean, over triplets judged by several observers, of the
fraction of observers agreeing with the majority (75.94 % in the study).
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["all_triplets", "simulate_responses", "consistency", "flip_probability_for_consistency"]


def all_triplets(n: int) -> np.ndarray:
    """Every (reference, candidate, candidate) triplet: n * C(n - 1, 2) of them (30,000 for n = 40... 29,640)."""
    out = []
    for i in range(n):
        others = [x for x in range(n) if x != i]
        out.extend((i, j, k) for j, k in itertools.combinations(others, 2))
    return np.array(out, dtype=np.int64)


def simulate_responses(distances, triplets, inconsistency: float, seed: int = 0) -> np.ndarray:
    """Judged triplets (i, far, near): each presented (i, j, k) reordered so that the observer
    chose ``near`` as more similar, with answers flipped at rate ``inconsistency``."""
    d = np.asarray(distances, dtype=np.float64)
    t = np.asarray(triplets, dtype=np.int64)
    if not 0.0 <= inconsistency <= 0.5:
        raise ValueError(f"`inconsistency` = {inconsistency} must be in [0, 0.5]")
    rng = np.random.default_rng(seed)
    i, j, k = t[:, 0], t[:, 1], t[:, 2]
    k_closer = d[i, k] < d[i, j]
    flip = rng.random(len(t)) < inconsistency
    chose_k = k_closer ^ flip
    near = np.where(chose_k, k, j)
    far = np.where(chose_k, j, k)
    return np.column_stack([i, far, near])


def consistency(answers: np.ndarray) -> float:
    """Mean fraction agreeing with the majority; ``answers`` is (observers, triplets) of booleans."""
    a = np.asarray(answers, dtype=bool)
    votes = a.mean(axis=0)
    return float(np.mean(np.maximum(votes, 1.0 - votes)))


def flip_probability_for_consistency(target: float, observers: int = 8) -> float:
    """The flip rate whose expected consistency with ``observers`` observers is ``target``."""
    from scipy import optimize, stats

    def expected(p):
        m = observers
        ks = np.arange(m + 1)
        pk = stats.binom.pmf(ks, m, 1.0 - p)
        return float(np.sum(pk * np.maximum(ks, m - ks) / m)) - target

    return float(optimize.brentq(expected, 1e-9, 0.5 - 1e-9))
