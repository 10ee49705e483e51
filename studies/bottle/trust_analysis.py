"""The trust study's analysis (section 2.4.2.2, figure 2.15): statistics, tables, the figure.

Per participant, the trust rating and the prediction accuracy (fraction of questions answered
correctly); per measure, a one-way ANOVA across groups (F, dfs, p), two-tailed
independent-samples Student t-tests (pooled variance, as the dissertation's t(58) for 30 + 30
participants implies) for every pair of groups, group means with 95% t confidence intervals,
and for prediction the chance level 1/8. The tests are scipy's (``f_oneway``, ``ttest_ind``,
``t.ppf``).

A statistic the data leave undefined is null, with a ``note`` key beside it saying why:

- ANOVA F and p when no group varies: ``"zero within-group variance: F is undefined
  (infinite)"`` when the group means differ, ``"every value is equal: F is undefined (0/0)"``
  when they do not (equal means with some variance give F = 0, p = 1);
- a t-test's t and p when neither group varies (``"zero variance in both groups: t is undefined
  (infinite)"``, or ``"every value is equal: t is undefined (0/0)"``);
- a group's sd and 95% CI with one participant (``"one participant: sd and 95% CI are
  undefined"``).

So the analysis holds no NaN or infinity, and its JSON is valid (RFC 8259).
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from howwhy.studies.bottle.trust_responses import CHOICES, GROUPS, Responses, marked_csv_text
from howwhy.studies.run import atomic

# Pairs are named first_vs_second in this order, so t > 0 means the explanation group (or the
# real-time one, against text) scored higher, as the dissertation reports them ("GEP vs baseline").
PAIR_ORDER = ("gep", "symbolic", "haptic", "text", "baseline")
GROUP_LABELS = {
    "baseline": "Baseline",
    "symbolic": "Symbolic",
    "haptic": "Haptic",
    "gep": "GEP",
    "text": "Text",
}
CHANCE_LEVEL = 1 / len(CHOICES)
MEASURES = ("trust", "prediction")
NO_ANOVA = "it needs two groups with data and more participants than groups"


@dataclass(frozen=True)
class Anova:
    """One-way ANOVA: F = (SS_between / (k - 1)) / (SS_within / (N - k)), p = P(F' > F).

    ``f`` and ``p`` are None where the data leave them undefined; ``note`` says why."""

    f: float | None
    df_between: int
    df_within: int
    p: float | None
    note: str = ""


@dataclass(frozen=True)
class TTest:
    """Two-tailed independent-samples Student t-test with pooled variance, df = n_a + n_b - 2.

    ``t`` and ``p`` are None where the data leave them undefined; ``note`` says why."""

    t: float | None
    df: int
    p: float | None
    note: str = ""


def _undefined_when_constant(samples: Sequence[np.ndarray], statistic: str) -> str:
    """Why ``statistic`` (F or t) is undefined when no sample varies ("" when one does)."""
    if any(np.ptp(s) > 0 for s in samples):
        return ""
    if len({float(s[0]) for s in samples}) == 1:
        return f"every value is equal: {statistic} is undefined (0/0)"
    which = "within-group variance" if statistic == "F" else "variance in both groups"
    return f"zero {which}: {statistic} is undefined (infinite)"


def _quietly(test, *args, **kwargs):
    """scipy warns on constant groups; their statistics come back as nan or inf, which we keep."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", stats.ConstantInputWarning)
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        return test(*args, **kwargs)


def one_way_anova(samples: Sequence[np.ndarray]) -> Anova:
    """``scipy.stats.f_oneway`` over ``samples`` (one array per group)."""
    samples = [np.asarray(s, dtype=float) for s in samples]
    if len(samples) < 2 or any(len(s) == 0 for s in samples):
        raise ValueError("one-way ANOVA needs at least two non-empty groups")
    k, n = len(samples), sum(map(len, samples))
    if n <= k:
        raise ValueError(f"one-way ANOVA needs more observations ({n}) than groups ({k})")
    note = _undefined_when_constant(samples, "F")
    if note:
        return Anova(None, k - 1, n - k, None, note)
    result = _quietly(stats.f_oneway, *samples)
    f, p = float(result.statistic), float(result.pvalue)
    if f < 0:  # equal group means: scipy's SS_between rounds below 0, and its p is then nan
        f, p = 0.0, 1.0
    if not (math.isfinite(f) and math.isfinite(p)):
        return Anova(None, k - 1, n - k, None, f"F is not finite for these data (F = {f})")
    return Anova(f, k - 1, n - k, p)


def independent_t_test(a: np.ndarray, b: np.ndarray) -> TTest:
    """``scipy.stats.ttest_ind`` (pooled variance); t is positive when ``a`` is higher."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) < 2 or len(b) < 2:
        raise ValueError("an independent t-test needs at least two participants per group")
    df = len(a) + len(b) - 2
    note = _undefined_when_constant([a, b], "t")
    if note:
        return TTest(None, df, None, note)
    result = _quietly(stats.ttest_ind, a, b)
    t, p = float(result.statistic), float(result.pvalue)
    if not (math.isfinite(t) and math.isfinite(p)):
        return TTest(None, df, None, f"t is not finite for these data (t = {t})")
    return TTest(t, df, p)


def mean_confidence_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """Mean and the Student-t interval mean +- t_{(1+level)/2, n-1} * sd / sqrt(n)."""
    values = np.asarray(values, dtype=float)
    mean = float(values.mean())
    if len(values) < 2:
        return mean, math.nan, math.nan
    half = (
        stats.t.ppf((1 + level) / 2, len(values) - 1) * values.std(ddof=1) / math.sqrt(len(values))
    )
    return mean, mean - float(half), mean + float(half)


def _finite(value: float) -> float | None:
    """NaN and infinities have no JSON spelling; an undefined statistic is written as null."""
    return value if math.isfinite(value) else None


def _noted(entry: dict[str, Any], note: str) -> dict[str, Any]:
    return {**entry, "note": note} if note else entry


def analyze_measure(responses: Responses, measure: str) -> dict[str, Any]:
    """Group summaries, the ANOVA and every pairwise t-test of one measure."""
    groups = [g for g in responses.groups if len(responses.measure(measure, g)) > 0]
    summary = {}
    for group in groups:
        values = responses.measure(measure, group)
        mean, low, high = mean_confidence_interval(values)
        sd = float(values.std(ddof=1)) if len(values) > 1 else math.nan
        summary[group] = _noted(
            {
                "n": len(values),
                "mean": mean,
                "sd": _finite(sd),
                "ci95": [_finite(low), _finite(high)],
            },
            "one participant: sd and 95% CI are undefined" if len(values) < 2 else "",
        )
    result: dict[str, Any] = {"groups": summary, "anova": None, "t_tests": {}}
    samples = [responses.measure(measure, g) for g in groups]
    if len(groups) >= 2 and sum(map(len, samples)) > len(groups):
        anova = one_way_anova(samples)
        result["anova"] = _noted(
            {
                "f": anova.f,
                "df_between": anova.df_between,
                "df_within": anova.df_within,
                "p": anova.p,
            },
            anova.note,
        )
    ordered = [g for g in PAIR_ORDER if g in groups]
    for first, second in itertools.combinations(ordered, 2):
        a, b = responses.measure(measure, first), responses.measure(measure, second)
        if len(a) < 2 or len(b) < 2:
            continue
        test = independent_t_test(a, b)
        result["t_tests"][f"{first}_vs_{second}"] = _noted(
            {"t": test.t, "df": test.df, "p": test.p}, test.note
        )
    if measure == "prediction":
        result["chance"] = CHANCE_LEVEL
    return result


def analyze(responses: Responses) -> dict[str, Any]:
    """Both measures of figure 2.15 (``trust`` 0-100, ``prediction`` accuracy 0-1)."""
    counts = {g: sum(p.group == g for p in responses.participants) for g in GROUPS}
    return {
        "data": "synthetic" if responses.synthetic else "participant responses",
        "source": responses.source,
        "participants": len(responses.participants),
        "participants_per_group": counts,
        "missing_groups": [g for g in GROUPS if counts[g] == 0],
        "trust": analyze_measure(responses, "trust"),
        "prediction": analyze_measure(responses, "prediction"),
    }


# --- outputs ----------------------------------------------------------------------------------


def summary_rows(analysis: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per group: n, mean and 95% CI of both measures."""
    rows = []
    for group, trust in analysis["trust"]["groups"].items():
        prediction = analysis["prediction"]["groups"][group]
        rows.append(
            {
                "group": group,
                "n": trust["n"],
                "trust_mean": trust["mean"],
                "trust_ci_low": trust["ci95"][0],
                "trust_ci_high": trust["ci95"][1],
                "prediction_mean": prediction["mean"],
                "prediction_ci_low": prediction["ci95"][0],
                "prediction_ci_high": prediction["ci95"][1],
            }
        )
    return rows


def statistics_rows(analysis: dict[str, Any]) -> list[dict[str, Any]]:
    """The ANOVA and every t-test of both measures, one row each (``note``: why a statistic
    left blank is undefined)."""
    rows = []
    for measure in MEASURES:
        anova = analysis[measure]["anova"]
        if anova is not None:
            rows.append(
                {
                    "measure": measure,
                    "test": "one-way ANOVA",
                    "groups": "all",
                    "statistic": "F",
                    "value": anova["f"],
                    "df": f"{anova['df_between']}, {anova['df_within']}",
                    "p": anova["p"],
                    "note": anova.get("note", ""),
                }
            )
        for pair, test in analysis[measure]["t_tests"].items():
            rows.append(
                {
                    "measure": measure,
                    "test": "two-tailed t-test",
                    "groups": pair.replace("_", " "),
                    "statistic": "t",
                    "value": test["t"],
                    "df": str(test["df"]),
                    "p": test["p"],
                    "note": test.get("note", ""),
                }
            )
    return rows


def _nan_if_none(value: float | None) -> float:
    return math.nan if value is None else value


def headline(analysis: dict[str, Any]) -> str:
    """One report line: both ANOVAs (prefixed 'SYNTHETIC participants' when they are)."""
    parts = []
    for measure, label in (("trust", "trust"), ("prediction", "prediction accuracy")):
        anova = analysis[measure]["anova"]
        if anova is None:
            parts.append(f"{label}: ANOVA undefined ({NO_ANOVA})")
        elif anova["f"] is None:
            parts.append(f"{label}: ANOVA undefined ({anova.get('note', 'no F')})")
        else:
            parts.append(
                f"{label} F({anova['df_between']},{anova['df_within']}) = {anova['f']:.3f}, "
                f"p = {anova['p']:.3g}"
            )
    prefix = "SYNTHETIC participants: " if analysis["data"] == "synthetic" else ""
    return f"{prefix}{analysis['participants']} participants; " + "; ".join(parts)


def plot_figure_2_15(analysis: dict[str, Any]):
    """Figure 2.15: (A) mean trust rating, (B) mean prediction accuracy, 95% CI error bars."""
    import matplotlib.pyplot as plt  # 0.28 s; `bottle analyze` without --out draws nothing

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    panels = (
        ("trust", "A: qualitative trust", "trust rating (0-100)", (0, 100)),
        ("prediction", "B: prediction accuracy", "accuracy", (0, 1)),
    )
    colours = {"baseline": "0.6", "symbolic": "C0", "haptic": "C2", "gep": "C3", "text": "C4"}
    for ax, (measure, title, ylabel, ylim) in zip(axes, panels, strict=True):
        groups = analysis[measure]["groups"]
        names = list(groups)
        means = np.array([groups[g]["mean"] for g in names])
        low = np.array([_nan_if_none(groups[g]["ci95"][0]) for g in names])
        errors = np.nan_to_num(means - low)
        ax.bar(
            [GROUP_LABELS[g] for g in names],
            means,
            yerr=errors,
            capsize=4,
            color=[colours[g] for g in names],
        )
        if measure == "prediction":
            ax.axhline(CHANCE_LEVEL, color="k", ls="--", lw=1, label="chance (1/8)")
            ax.legend(loc="upper left", fontsize=8)
        anova = analysis[measure]["anova"]
        if anova is not None and anova["f"] is not None:
            dfs = f"{anova['df_between']},{anova['df_within']}"
            p = "p < .001" if anova["p"] < 0.001 else f"p = {anova['p']:.3f}"
            title += f"\nF({dfs}) = {anova['f']:.2f}, {p}"
        elif anova is not None:
            title += f"\n{anova.get('note', 'F undefined')}"
        ax.set(title=title, ylabel=ylabel, ylim=ylim)
        ax.title.set_fontsize(10)
    synthetic = analysis["data"] == "synthetic"
    fig.suptitle(
        "SYNTHETIC participants (not human data)" if synthetic else "participant responses",
        color="firebrick" if synthetic else "k",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def participant_rows(responses: Responses) -> list[dict[str, Any]]:
    """One row per participant: group, trust rating, questions answered, accuracy."""
    return [
        {
            "participant_id": p.participant_id,
            "group": p.group,
            "trust_rating": p.trust_rating,
            "questions": p.questions,
            "correct": p.correct,
            "prediction_accuracy": p.prediction_accuracy,
        }
        for p in responses.participants
    ]


# Files write_analysis puts in its folder, with what each shows.
OUTPUT_FILES = {
    "analysis.json": "every statistic of both measures (ANOVA, t-tests, means, 95% CIs)",
    "group_means.csv": "group means of trust rating and prediction accuracy with 95% CIs",
    "statistics.csv": "one-way ANOVA and two-tailed t-test for every pair of groups, per measure",
    "participants.csv": "each participant's trust rating and prediction accuracy",
    "figure_2_15.png": "figure 2.15: trust ratings (A) and prediction accuracy (B), 95% CIs",
}


def write_analysis(responses: Responses, folder: str | Path) -> dict[str, Any]:
    """Analyse ``responses`` and write ``OUTPUT_FILES`` into ``folder``; return the analysis."""
    import matplotlib.pyplot as plt  # 0.28 s (see plot_figure_2_15)

    folder = Path(folder)
    analysis = analyze(responses)
    synthetic = responses.synthetic
    atomic.write_json(folder / "analysis.json", analysis)
    tables = {
        "group_means.csv": summary_rows(analysis),
        "statistics.csv": statistics_rows(analysis),
        "participants.csv": participant_rows(responses),
    }
    for name, rows in tables.items():
        atomic.write_text(folder / name, marked_csv_text(rows, synthetic))
    fig = plot_figure_2_15(analysis)
    atomic.write_figure(folder / "figure_2_15.png", fig)
    plt.close(fig)
    return analysis
