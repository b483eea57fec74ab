"""Correlations of embedding axes with phase-function functionals (Sec. 7.1, Tables I-III).

* ``correlation_test(x, y)``: Pearson's r, and the linear-regression test of
  y on x (slope t-test, which for simple regression is the same test as
  r = 0), with the p-value given as log10 so that it does not underflow
  (|r| = 0.99 on hundreds of points has p far below 1e-300).
* ``exponent_search``: the vertical axis against C-bar^a for a in
  [1.5, 2.5] (Sec. 7.1 chose a = 2).
* ``horizontal_candidates``: the functionals of M_C and V_C of Table II
  against the horizontal axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import special, stats

__all__ = ["CorrelationTest", "correlation_test", "log_t_sf", "log_chi2_sf", "exponent_search", "horizontal_candidates"]


@dataclass(frozen=True)
class CorrelationTest:
    r: float
    log10_p: float
    slope: float
    intercept: float
    n: int

    def significant(self, level: float = 0.01) -> bool:
        return self.log10_p < math.log10(level)


def log_t_sf(t: float, dof: int, force_identity: bool = False) -> float:
    """log of the Student-t survival function, finite however far in the tail.

    scipy's ``logsf`` underflows to -inf near t ~ 100 for hundreds of degrees
    of freedom; beyond that (or with ``force_identity``) the exact identity
    sf(t) = I_x(nu/2, 1/2) / 2, x = nu / (nu + t^2), with
    I_x(a, b) = x^a (1 - x)^b / (a B(a, b)) 2F1(a + b, 1; a + 1; x), is used in logs.
    """
    log_sf = float(stats.t.logsf(t, dof))
    if math.isfinite(log_sf) and not force_identity:
        return log_sf
    a, b = 0.5 * dof, 0.5
    xb = dof / (dof + t * t)
    return (a * math.log(xb) + b * math.log1p(-xb) - math.log(a) - special.betaln(a, b)
            + math.log(special.hyp2f1(a + b, 1.0, a + 1.0, xb)) - math.log(2.0))


def log_chi2_sf(x: float, dof: int, force_asymptotic: bool = False) -> float:
    """log of the chi-squared survival function, finite however far in the tail.

    sf(x) = Gamma(a, x/2) / Gamma(a), a = dof / 2. Where scipy's ``logsf``
    underflows (or with ``force_asymptotic``), the asymptotic expansion
    Gamma(a, y) ~ y^(a-1) e^(-y) sum_k (a-1)(a-2)...(a-k) / y^k (y = x/2 >> a),
    summed in logs until its terms stop shrinking, is used.
    """
    log_sf = float(stats.chi2.logsf(x, dof))
    if math.isfinite(log_sf) and not force_asymptotic:
        return log_sf
    a, y = 0.5 * dof, 0.5 * x
    total, term = 1.0, 1.0
    for k in range(1, 60):
        nxt = term * (a - k) / y
        if abs(nxt) >= abs(term) or abs(nxt) < 1e-17:
            break
        term = nxt
        total += term
    return (a - 1.0) * math.log(y) - y + math.log(total) - special.gammaln(a)


def correlation_test(x, y) -> CorrelationTest:
    """Pearson r and the two-sided regression test, p as log10 (module docstring)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1 or len(x) < 3:
        raise ValueError("`x` and `y` must be 1-D of one length >= 3")
    r = float(np.corrcoef(x, y)[0, 1])
    n = len(x)
    dof = n - 2
    r_clip = min(abs(r), 1.0 - 1e-16)
    t = r_clip * math.sqrt(dof / (1.0 - r_clip * r_clip))
    log_sf = log_t_sf(t, dof)
    log10_p = float((math.log(2.0) + log_sf) / math.log(10.0))
    slope, intercept = np.polyfit(x, y, 1)
    return CorrelationTest(r, log10_p, float(slope), float(intercept), n)


def exponent_search(mean_cosine, vertical, exponents=None) -> tuple[float, dict]:
    """Best a in C-bar^a for the vertical axis, and |r| for every a tried."""
    c = np.abs(np.asarray(mean_cosine, dtype=np.float64))
    exponents = np.round(np.arange(1.5, 2.5001, 0.05), 3) if exponents is None else np.asarray(exponents)
    table = {float(a): abs(correlation_test(c**a, vertical).r) for a in exponents}
    best = max(table, key=table.get)
    return best, table


def horizontal_candidates(second_moment, variance, mean_cosine, horizontal) -> dict:
    """|r| of the Table II functionals of M_C and V_C with the horizontal axis."""
    m = np.asarray(second_moment, dtype=np.float64)
    v = np.asarray(variance, dtype=np.float64)
    c = np.asarray(mean_cosine, dtype=np.float64)
    candidates = {
        "1/sqrt(1-M_C)": 1.0 / np.sqrt(1.0 - m),
        "sqrt(1-M_C)": np.sqrt(1.0 - m),
        "M_C": m,
        "sqrt(M_C)": np.sqrt(m),
        "sqrt((1-M_C) C)": np.sqrt(np.maximum((1.0 - m) * c, 0.0)),
        "1/sqrt(M_C)": 1.0 / np.sqrt(m),
        "V_C": v,
        "C/(1-V_C)": c / (1.0 - v),
        "1/M_C": 1.0 / m,
        "sqrt(V_C)": np.sqrt(v),
    }
    return {k: abs(correlation_test(f, horizontal).r) for k, f in candidates.items()}
