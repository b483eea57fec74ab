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
import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["all_triplets", "simulate_responses", "consistency", "flip_probability_for_consistency",
           "ConsistencyTest", "consistency_test", "judged_triplets", "simulated_choice"]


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


def simulated_choice(distances, reference: int, left: int, right: int, inconsistency: float, rng) -> str:
    """A simulated observer's answer to one shown trial: ``"left"`` or ``"right"``.

    The nearer candidate by ``distances`` (ties to the left), flipped with
    probability ``inconsistency``; the same rule as :func:`simulate_responses`.
    """
    d = np.asarray(distances, dtype=np.float64)
    left_nearer = d[reference, left] <= d[reference, right]
    if rng.random() < inconsistency:
        left_nearer = not left_nearer
    return "left" if left_nearer else "right"


def judged_triplets(reference, left, right, chose_left) -> np.ndarray:
    """Responses as judged triplets (i, far, near): the chosen candidate is ``near`` (App. C's (i, j, k))."""
    ref = np.asarray(reference, dtype=np.int64)
    lft = np.asarray(left, dtype=np.int64)
    rgt = np.asarray(right, dtype=np.int64)
    cl = np.asarray(chose_left, dtype=bool)
    return np.column_stack([ref, np.where(cl, rgt, lft), np.where(cl, lft, rgt)])


@dataclass(frozen=True)
class ConsistencyTest:
    """Inter-observer consistency (Sec. 6.4) and its tests against observers who answer by chance.

    Under the null hypothesis every observer picks either candidate with
    probability 1/2, independently, so the number ``c`` of the M observers
    who agree with the majority on a triplet has the folded binomial
    distribution P(c) = C(M, c) 2^(1-M) (c > M/2; halved at c = M/2). The
    observed histogram of ``c`` over the triplets is compared with it by
    Pearson's chi-squared and by the likelihood-ratio (G) test (Casella and
    Berger 2001), cells with an expected count below 5 pooled into their
    neighbour. p-values are given as log10 (they are far below 1e-300 for
    2000 triplets at 76 % consistency).
    """

    consistency: float
    chance_consistency: float
    observers: int
    triplets: int
    chi2: float
    g: float
    dof: int
    log10_p_chi2: float
    log10_p_g: float

    def significant(self, level: float = 0.01) -> bool:
        return max(self.log10_p_chi2, self.log10_p_g) < math.log10(level)

    def to_dict(self) -> dict:
        return asdict(self)


def consistency_test(answers) -> ConsistencyTest:
    """:class:`ConsistencyTest` of ``answers``, (observers, triplets) booleans (same triplets for all)."""
    from scipy import stats

    from analysis.axis_statistics import log_chi2_sf

    a = np.asarray(answers, dtype=bool)
    if a.ndim != 2 or a.shape[0] < 2 or a.shape[1] < 1:
        raise ValueError("`answers` must be (observers >= 2, triplets >= 1)")
    m, t = a.shape
    yes = a.sum(axis=0)
    majority = np.maximum(yes, m - yes)
    cells = np.arange((m + 1) // 2, m + 1)  # possible majority sizes
    pmf = stats.binom.pmf(cells, m, 0.5) * np.where(2 * cells == m, 1.0, 2.0)
    expected = pmf * t
    observed = np.array([(majority == c).sum() for c in cells], dtype=np.float64)
    # pool cells with expected < 5 into the next one down (the tail is the high-agreement end)
    obs, exp = list(observed), list(expected)
    i = len(exp) - 1
    while i > 0 and len(exp) > 2:
        if exp[i] < 5.0:
            exp[i - 1] += exp.pop(i)
            obs[i - 1] += obs.pop(i)
        i -= 1
    obs_a, exp_a = np.array(obs), np.array(exp)
    chi2 = float(np.sum((obs_a - exp_a) ** 2 / exp_a))
    nz = obs_a > 0
    g = float(2.0 * np.sum(obs_a[nz] * np.log(obs_a[nz] / exp_a[nz])))
    dof = len(obs_a) - 1
    if dof < 1:
        raise ValueError("too few triplets or observers for a test (one cell after pooling)")
    log10 = math.log(10.0)
    return ConsistencyTest(consistency=float(np.mean(majority / m)),
                           chance_consistency=float(np.sum(pmf * cells / m)), observers=m, triplets=t,
                           chi2=chi2, g=g, dof=dof, log10_p_chi2=log_chi2_sf(chi2, dof) / log10,
                           log10_p_g=log_chi2_sf(g, dof) / log10)
