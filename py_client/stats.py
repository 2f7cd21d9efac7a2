"""Statistics of the study report: means with confidence intervals over seeds, Welch's t-test.

Every interval is a Student-t interval over independent runs (seeds), never over the
iterations of one run:

    mean +- t_{1 - a/2, n - 1} s / sqrt(n)                    (s the sample standard deviation)

and a config is compared with the baseline by Welch's unequal-variance t-test:

    d = mean(x) - mean(y),  se = sqrt(s_x^2 / n_x + s_y^2 / n_y),  t = d / se
    df = se^4 / ((s_x^2 / n_x)^2 / (n_x - 1) + (s_y^2 / n_y)^2 / (n_y - 1))   (Welch-Satterthwaite)
    p = 2 (1 - F_t(|t|; df)),  CI of d: d +- t_{1 - a/2, df} se

With fewer than two runs on a side there is no interval (NaN), and the report says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats as _st


@dataclass(frozen=True)
class MeanCI:
    """Mean of `n` runs and the half-width of its confidence interval (NaN if n < 2)."""

    mean: float
    half_width: float
    n: int

    @property
    def low(self) -> float:
        return self.mean - self.half_width

    @property
    def high(self) -> float:
        return self.mean + self.half_width

    def format(self, digits: int = 3, unit: str = "") -> str:
        if self.n == 0:
            return "n/a"
        if math.isnan(self.half_width):
            return f"{self.mean:.{digits}f}{unit} (n = {self.n})"
        return f"{self.mean:.{digits}f} ± {self.half_width:.{digits}f}{unit} (n = {self.n})"


def mean_ci(values, confidence: float = 0.95) -> MeanCI:
    """Student-t interval of the mean of `values` (NaNs dropped)."""
    x = np.asarray(values, np.float64)
    x = x[~np.isnan(x)]
    n = int(x.size)
    if n == 0:
        return MeanCI(math.nan, math.nan, 0)
    if n == 1:
        return MeanCI(float(x[0]), math.nan, 1)
    s = float(x.std(ddof=1))
    q = float(_st.t.ppf(0.5 + confidence / 2, n - 1))
    return MeanCI(float(x.mean()), q * s / math.sqrt(n), n)


@dataclass(frozen=True)
class WelchResult:
    """x - y: the difference of means, its CI half-width, Welch's t, df and two-sided p."""

    diff: float
    half_width: float
    t: float
    df: float
    p: float

    def format_diff(self, digits: int = 3) -> str:
        if math.isnan(self.half_width):
            return "n/a" if math.isnan(self.diff) else f"{self.diff:+.{digits}f}"
        return f"{self.diff:+.{digits}f} ± {self.half_width:.{digits}f}"

    def format_p(self) -> str:
        return "n/a" if math.isnan(self.p) else f"{self.p:.3f}"


def welch(x, y, confidence: float = 0.95) -> WelchResult:
    """Welch's t-test of mean(x) - mean(y) (NaNs dropped; NaN fields when a side has < 2)."""
    a = np.asarray(x, np.float64)
    b = np.asarray(y, np.float64)
    a, b = a[~np.isnan(a)], b[~np.isnan(b)]
    if a.size == 0 or b.size == 0:
        return WelchResult(math.nan, math.nan, math.nan, math.nan, math.nan)
    diff = float(a.mean() - b.mean())
    if a.size < 2 or b.size < 2:
        return WelchResult(diff, math.nan, math.nan, math.nan, math.nan)
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se == 0.0:
        p = 1.0 if diff == 0.0 else 0.0
        return WelchResult(diff, 0.0, math.copysign(math.inf, diff) if diff else 0.0, math.nan, p)
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    t = diff / se
    p = float(2.0 * _st.t.sf(abs(t), df))
    q = float(_st.t.ppf(0.5 + confidence / 2, df))
    return WelchResult(diff, q * se, float(t), float(df), p)


def first_reach(steps, values, threshold: float) -> float:
    """The first step at which `values` is <= `threshold` (NaN if never)."""
    for s, v in zip(steps, values, strict=True):
        if v is not None and not math.isnan(v) and v <= threshold:
            return float(s)
    return math.nan


def end_slope(steps, values, fraction: float = 0.25) -> float:
    """Least-squares slope of `values` against `steps` over the last `fraction` of the steps
    (units of value per step; NaN with fewer than 3 points there)."""
    s = np.asarray(steps, np.float64)
    v = np.asarray(values, np.float64)
    if s.size == 0:
        return math.nan
    keep = s >= s.max() - fraction * (s.max() - s.min())
    s, v = s[keep], v[keep]
    ok = ~np.isnan(v)
    s, v = s[ok], v[ok]
    if s.size < 3 or np.ptp(s) == 0:
        return math.nan
    return float(np.polyfit(s, v, 1)[0])
