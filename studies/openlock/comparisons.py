"""The tests the openlock-transfer study reports: t, df, p and Cohen's d with its 95% CI.

Every comparison of the study (transfer congruent vs incongruent, CE vs CC baselines, first vs
last room, each ablation vs the full model) goes through `compare`, so each is reported the
same way: both groups' n, mean and SD, the test, and the effect size.

- Two groups: Student's two-sample t (df = n1 + n2 - 2; the dissertation's t(79) for 40 per
  group is read as this test), or Welch's with ``equal_var=False``; Cohen's d is the mean
  difference over the pooled SD.
- Paired (the same agents twice, e.g. their first and last room): t on the differences,
  df = n - 1, and d_z = mean difference / SD of the differences.

The 95% CI of d inverts the noncentral t distribution (the exact interval for normal data):
the noncentrality parameters whose t distributions put the observed t at their 97.5th and
2.5th percentiles, scaled back to d.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

CONFIDENCE = 0.95


def describe(values) -> dict:
    """n, mean and SD (ddof 1; None below two values) of a sample."""
    values = np.asarray(values, dtype=float)
    return {
        "n": int(len(values)),
        "mean": float(values.mean()) if len(values) else None,
        "sd": float(values.std(ddof=1)) if len(values) > 1 else None,
    }


def _finite(value) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def d_interval(t: float, df: int, scale: float) -> tuple[float, float] | None:
    """The CONFIDENCE interval of an effect size d = ncp / ``scale`` from an observed ``t``
    with ``df`` degrees of freedom (``scale``: sqrt(n1 n2 / (n1 + n2)), or sqrt(n) paired)."""
    # scipy.stats and optimize: 0.6 s; `howwhy openlock --help` imports this module (transfer's)
    from scipy import optimize, stats

    if not math.isfinite(t) or df < 1:
        return None
    tail = (1 - CONFIDENCE) / 2

    def cdf(ncp: float) -> float:
        # scipy's nct.cdf can return NaN far in its tails, where the value is 0 or 1
        value = stats.nct.cdf(t, df, ncp)
        return value if math.isfinite(value) else float(ncp < t)

    def bound(quantile: float) -> float:
        # cdf(ncp) falls as ncp grows: widen the bracket until it holds the root
        f = lambda ncp: cdf(ncp) - quantile  # noqa: E731
        low, high = t - 10.0, t + 10.0
        while f(low) < 0:
            low -= 10.0 + abs(low)
        while f(high) > 0:
            high += 10.0 + abs(high)
        return optimize.brentq(f, low, high, xtol=1e-10)

    return bound(1 - tail) / scale, bound(tail) / scale


def compare(a, b, paired: bool = False, equal_var: bool = True) -> dict:
    """Group ``b`` against group ``a`` (t > 0 and d > 0: b's mean is larger).

    Returns ``a`` and ``b`` (n, mean, sd), ``test`` (Student, Welch or paired), ``t``, ``df``,
    ``p`` (two-sided), ``d`` and ``d_ci`` (None where undefined: fewer
    than two values per group, or no spread at all)."""
    from scipy import stats  # 0.6 s (see d_interval)

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    result = {"a": describe(a), "b": describe(b)}
    welch_df = None
    with warnings.catch_warnings():  # constant groups (tiny runs): t is undefined, not an error
        warnings.simplefilter("ignore", RuntimeWarning)
        if paired:
            if len(a) != len(b):
                raise ValueError(f"paired comparison of {len(a)} and {len(b)} values")
            test, df = "paired", len(a) - 1
            difference = b - a
            spread = difference.std(ddof=1) if len(a) > 1 else math.nan
            t, p = stats.ttest_rel(b, a) if len(a) > 1 else (math.nan, math.nan)
            scale = math.sqrt(len(a))
        else:
            test = "Student" if equal_var else "Welch"
            df = len(a) + len(b) - 2
            spread = (
                math.sqrt(((len(a) - 1) * a.var(ddof=1) + (len(b) - 1) * b.var(ddof=1)) / df)
                if len(a) > 1 and len(b) > 1
                else math.nan
            )
            if len(a) > 1 and len(b) > 1:
                outcome = stats.ttest_ind(b, a, equal_var=equal_var)
                t, p = outcome.statistic, outcome.pvalue
                if not equal_var:  # Welch-Satterthwaite degrees of freedom
                    welch_df = float(outcome.df)
            else:
                t, p = math.nan, math.nan
            scale = math.sqrt(len(a) * len(b) / (len(a) + len(b))) if len(a) and len(b) else 0
    d = (b.mean() - a.mean()) / spread if spread and math.isfinite(spread) else math.nan
    # the interval is d's: from the t that d implies (Student's or the paired t), also for Welch
    interval = d_interval(d * scale, df, scale) if math.isfinite(d) else None
    return {
        **result,
        "test": test,
        "t": _finite(float(t)),
        "df": welch_df if welch_df is not None and math.isfinite(welch_df) else int(df),
        "p": _finite(float(p)),
        "d": _finite(d),
        "d_ci": [float(interval[0]), float(interval[1])] if interval else None,
    }


def test_text(result: dict) -> str:
    """One line of a comparison: ``t(78) = 10.85, p = 2.1e-16, d = 2.43 [1.85, 3.0]``."""
    if result["t"] is None:
        return f"t({result['df']}) undefined (no spread)"
    welch = " Welch" if result["test"] == "Welch" else ""
    paired = " paired" if result["test"] == "paired" else ""
    df = f"{result['df']:.1f}" if result["test"] == "Welch" else f"{result['df']}"
    text = f"{welch}{paired} t({df}) = {result['t']:.2f}, p = {result['p']:.3g}".strip()
    if result["d"] is not None:
        low, high = result["d_ci"]
        name = "d_z" if result["test"] == "paired" else "d"
        text += f", {name} = {result['d']:.2f} [{low:.2f}, {high:.2f}]"
    return text
