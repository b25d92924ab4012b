"""Statistics for the experiment summaries: Student t distribution, Welch's t-test, 95 % bands.

The distribution and the test are ``scipy.stats``'; this module keeps the names the summaries
and plots call, the input checks, and the one case scipy answers with NaN (two constant samples:
p = 1 when their means are equal, 0 otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import special
from scipy import stats as scipy_stats


def betainc(a: float, b: float, x: float) -> float:
    """Regularized incomplete beta function I_x(a, b) for a, b > 0 and 0 ≤ x ≤ 1."""
    if not (a > 0 and b > 0):
        raise ValueError(f"betainc needs a, b > 0, got a={a}, b={b}")
    return float(special.betainc(a, b, min(1.0, max(0.0, x))))


def t_cdf(t: float, df: float) -> float:
    """CDF of Student's t distribution with ``df`` (> 0, may be fractional) degrees of freedom."""
    if not df > 0:
        raise ValueError(f"degrees of freedom must be > 0, got {df}")
    return float(scipy_stats.t.cdf(t, df))


def t_ppf(p: float, df: float) -> float:
    """Quantile of Student's t distribution (inverse of :func:`t_cdf`)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {p}")
    if not df > 0:
        raise ValueError(f"degrees of freedom must be > 0, got {df}")
    return float(scipy_stats.t.ppf(p, df))


@dataclass(frozen=True)
class WelchResult:
    """Welch's unequal-variance t-test of mean(a) − mean(b)."""

    t: float
    df: float
    p_value: float  # two-sided
    mean_a: float
    mean_b: float


def welch_ttest(a, b) -> WelchResult:
    """Two-sided Welch t-test; each sample needs ≥ 2 values. Equal constant samples give p = 1."""
    x = np.asarray(a, dtype=np.float64).ravel()
    y = np.asarray(b, dtype=np.float64).ravel()
    if x.size < 2 or y.size < 2:
        raise ValueError(f"Welch's t-test needs >= 2 values per sample, got {x.size} and {y.size}")
    mx, my = float(x.mean()), float(y.mean())
    if x.var() == 0.0 and y.var() == 0.0:
        same = mx == my
        return WelchResult(0.0 if same else math.copysign(math.inf, mx - my), math.inf,
                           1.0 if same else 0.0, mx, my)
    result = scipy_stats.ttest_ind(x, y, equal_var=False)
    return WelchResult(float(result.statistic), float(result.df), float(result.pvalue), mx, my)


def mean_confidence_band(samples, confidence: float = 0.95):
    """Mean over axis 0 and its t-distribution confidence half-width (runs × points).

    With a single run the half-width is 0 (no spread to estimate).
    """
    x = np.asarray(samples, dtype=np.float64)
    n = x.shape[0]
    mean = x.mean(axis=0)
    if n < 2:
        return mean, np.zeros_like(mean)
    q = t_ppf(0.5 + confidence / 2.0, n - 1)
    return mean, q * x.std(axis=0, ddof=1) / math.sqrt(n)


def moving_average(x, window: int) -> np.ndarray:
    """Trailing moving average along the last axis; the first points average what exists."""
    a = np.asarray(x, dtype=np.float64)
    if window <= 1:
        return a.copy()
    c = np.cumsum(a, axis=-1)
    out = np.empty_like(c)
    out[..., :window] = c[..., :window] / np.arange(1, min(window, a.shape[-1]) + 1)
    if a.shape[-1] > window:
        out[..., window:] = (c[..., window:] - c[..., :-window]) / window
    return out


def holm(p_values: list[float]) -> list[float]:
    """Holm's step-down adjustment of ``p_values`` (same order)."""
    order = np.argsort(p_values)
    m = len(p_values)
    out = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        out[i] = running
    return out
