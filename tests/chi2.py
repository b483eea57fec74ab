"""Chi-square goodness of fit of sampled scattering angles against a CDF.

After Mitsuba 3's ``chi2.py``: bins concentrated near both poles (log-spaced
in 1 - cos and 1 + cos, down to 1e-12) and linear in between; adjacent bins
with an expected count below 5 pooled; the caller applies the multiple-test
correction. Samples are binned by ``1 - cos`` and ``1 + cos`` recomputed from
``(cos, sin)`` so that float32 samples keep their precision near the poles.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

_LOG_EDGES = np.geomspace(1e-12, 1.0, 45)
HALF_EDGES = np.unique(np.concatenate([[0.0], _LOG_EDGES, np.linspace(0.0, 1.0, 26)[1:]]))


def distances_from_poles(cos_theta, sin_theta):
    """(1 - cos, 1 + cos) in float64, accurate near both poles."""
    c = np.asarray(cos_theta, dtype=np.float64)
    s2 = np.asarray(sin_theta, dtype=np.float64) ** 2
    forward = c >= 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(forward, s2 / (1.0 + c), 1.0 - c)
        s = np.where(forward, 1.0 + c, s2 / (1.0 - c))
    return t, s, forward


def observed_counts(cos_theta, sin_theta):
    """Counts in the forward-half bins (by 1 - cos) then the backward ones (by 1 + cos)."""
    t, s, forward = distances_from_poles(cos_theta, sin_theta)
    fwd, _ = np.histogram(t[forward], bins=HALF_EDGES)
    bwd, _ = np.histogram(s[~forward], bins=HALF_EDGES)
    return np.concatenate([fwd, bwd])


def expected_probabilities(cdf_forward_tail, cdf_backward_tail):
    """Bin probabilities from the two tail functions.

    Parameters
    ----------
    cdf_forward_tail : callable
        ``P(1 - cos <= t)`` for t in [0, 1].
    cdf_backward_tail : callable
        ``P(1 + cos <= s)`` for s in [0, 1].
    """
    fwd = np.diff([cdf_forward_tail(t) for t in HALF_EDGES])
    bwd = np.diff([cdf_backward_tail(s) for s in HALF_EDGES])
    return np.concatenate([fwd, bwd])


def chi2_pvalue(observed, probabilities, min_expected: float = 5.0) -> float:
    """p-value of the chi-square test after pooling low-expectation bins."""
    n = observed.sum()
    expected = probabilities * n
    pooled_o, pooled_e, acc_o, acc_e = [], [], 0.0, 0.0
    for o, e in zip(observed, expected):
        acc_o += o
        acc_e += e
        if acc_e >= min_expected:
            pooled_o.append(acc_o)
            pooled_e.append(acc_e)
            acc_o = acc_e = 0.0
    if acc_e > 0 or acc_o > 0:
        if pooled_e:
            pooled_o[-1] += acc_o
            pooled_e[-1] += acc_e
        else:
            pooled_o.append(acc_o)
            pooled_e.append(acc_e)
    pooled_o, pooled_e = np.array(pooled_o), np.array(pooled_e)
    if len(pooled_e) < 2:
        return 1.0
    statistic = float(np.sum((pooled_o - pooled_e) ** 2 / pooled_e))
    return float(stats.chi2.sf(statistic, len(pooled_e) - 1))
