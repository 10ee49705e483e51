"""The human trust study of section 2.4.2: participant-response CSV, its validator, the analysis.

Participant-response CSV (UTF-8, comma-separated, one header row, one row per prediction
question a participant answered; column order free, extra columns kept out of the analysis):

==================  ========================================================================
column              content
==================  ========================================================================
``participant_id``  non-empty text; a participant belongs to exactly one group
``group``           ``baseline`` (no explanation), ``symbolic``, ``haptic``, ``gep``, ``text``
``trust_rating``    number from 0 to 100: the familiarisation-phase answer to "to what extent
                    do you trust/believe this robot possesses the ability to open a medicine
                    bottle?" (figure 2.13); the same value on every row of one participant
``question``        whole number >= 1: the prediction clip the row answers (clip ``i`` shows the
                    execution up to its ``i``-th action boundary, see ``stimuli``)
``chosen_action``   the participant's answer, one of the 8 choices of figure 2.14:
                    ``push pinch pull twist grasp ungrasp move nothing``
``correct_action``  what the robot did next, same vocabulary
==================  ========================================================================

An optional column ``data`` holding ``synthetic`` on every row marks a file of synthetic
participants (``synthetic_participants``); every output of its analysis then says so,
and so does a ``data`` column in each CSV it writes. A file mixing synthetic and other rows is
rejected.

The analysis (section 2.4.2.2, figure 2.15): per participant, the trust rating and the
prediction accuracy (fraction of questions answered correctly); per measure, a one-way ANOVA
across groups (F, dfs, p), two-tailed independent-samples Student t-tests (pooled variance, as
the dissertation's t(58) for 30 + 30 participants implies) for every pair of groups, group means
with 95% t confidence intervals, and for prediction the chance level 1/8.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from howwhy.studies.run import atomic
from howwhy.studies.run.registry import study
from scipy import stats

GROUPS = ("baseline", "symbolic", "haptic", "gep", "text")  # figure 2.12E's order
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
# The answers offered after each prediction clip (figure 2.14), in its order.
CHOICES = ("push", "pinch", "pull", "twist", "grasp", "ungrasp", "move", "nothing")
CHANCE_LEVEL = 1 / len(CHOICES)
COLUMNS = (
    "participant_id",
    "group",
    "trust_rating",
    "question",
    "chosen_action",
    "correct_action",
)
DATA_COLUMN, SYNTHETIC = "data", "synthetic"
MEASURES = ("trust", "prediction")


class ResponseFormatError(ValueError):
    """A malformed participant-response file; the message names the file, row and column."""


@dataclass(frozen=True)
class Participant:
    """One participant's two trust measures (section 2.4.2.1)."""

    participant_id: str
    group: str
    trust_rating: float
    questions: int
    correct: int

    @property
    def prediction_accuracy(self) -> float:
        return self.correct / self.questions


@dataclass(frozen=True)
class Responses:
    """A validated response file: participants in file order, and whether it is synthetic."""

    participants: tuple[Participant, ...]
    synthetic: bool
    source: str

    def measure(self, name: str, group: str) -> np.ndarray:
        """``trust`` ratings or ``prediction`` accuracies of one group's participants."""
        values = [
            p.trust_rating if name == "trust" else p.prediction_accuracy
            for p in self.participants
            if p.group == group
        ]
        return np.asarray(values, dtype=float)

    @property
    def groups(self) -> tuple[str, ...]:
        present = {p.group for p in self.participants}
        return tuple(g for g in GROUPS if g in present)


def parse_responses(
    text: str, source: str = "<responses>", answers: Mapping[int, str] | None = None
) -> Responses:
    """Validate a participant-response CSV (format in the module docstring).

    ``answers`` (question -> correct answer, from the stimuli's ``prediction/questions.csv``,
    see ``load_answers``) also checks every row's question and ``correct_action`` against the
    stimuli that were shown.

    Every error names ``source``, the data row (1 = first row after the header), its file line
    and the column, for example ``responses.csv: row 4 (line 5), column 'group': unknown group
    'control' (known: baseline, symbolic, haptic, gep, text)``.
    """
    reader = csv.DictReader(io.StringIO(text))
    header = reader.fieldnames
    if not header:
        raise ResponseFormatError(
            f"{source}: no header row (expected columns {', '.join(COLUMNS)})"
        )
    header = [name.strip() for name in header]
    reader.fieldnames = header
    missing = [name for name in COLUMNS if name not in header]
    if missing:
        raise ResponseFormatError(
            f"{source}: line 1: missing column {', '.join(map(repr, missing))} "
            f"(header has {', '.join(map(repr, header))})"
        )
    seen: dict[str, dict[str, Any]] = {}
    synthetic_rows: list[bool] = []
    for row_number, row in enumerate(reader, start=1):
        where = f"{source}: row {row_number} (line {reader.line_num})"
        if None in row or any(row[name] is None for name in COLUMNS):
            raise ResponseFormatError(
                f"{where}: has {len([v for v in row.values() if v is not None])} fields, "
                f"the header has {len(header)}"
            )
        record = _parse_row({k: row[k].strip() for k in COLUMNS}, where)
        synthetic_rows.append((row.get(DATA_COLUMN) or "").strip() == SYNTHETIC)
        if synthetic_rows[-1] != synthetic_rows[0]:
            raise ResponseFormatError(
                f"{where}, column {DATA_COLUMN!r}: row 1 is "
                f"{'' if synthetic_rows[0] else 'not '}synthetic but this row is "
                f"{'' if synthetic_rows[-1] else 'not'}; keep synthetic and real responses apart"
            )
        pid = record["participant_id"]
        entry = seen.setdefault(
            pid, {"group": record["group"], "trust": record["trust_rating"], "answers": {}}
        )
        if record["group"] != entry["group"]:
            raise ResponseFormatError(
                f"{where}, column 'group': participant {pid!r} is in group {entry['group']!r} "
                f"on an earlier row, not {record['group']!r}"
            )
        if record["trust_rating"] != entry["trust"]:
            raise ResponseFormatError(
                f"{where}, column 'trust_rating': participant {pid!r} rated {entry['trust']:g} "
                f"on an earlier row, not {record['trust_rating']:g} (one rating per participant)"
            )
        if record["question"] in entry["answers"]:
            raise ResponseFormatError(
                f"{where}, column 'question': participant {pid!r} answered question "
                f"{record['question']} twice"
            )
        if answers is not None:
            _check_answer(record, answers, where)
        entry["answers"][record["question"]] = record["chosen_action"] == record["correct_action"]
    if not seen:
        raise ResponseFormatError(f"{source}: no response rows after the header")
    participants = tuple(
        Participant(pid, e["group"], e["trust"], len(e["answers"]), sum(e["answers"].values()))
        for pid, e in seen.items()
    )
    return Responses(participants, synthetic_rows[0], source)


def _parse_row(row: dict[str, str], where: str) -> dict[str, Any]:
    def fail(column: str, message: str):
        raise ResponseFormatError(f"{where}, column {column!r}: {message}")

    if not row["participant_id"]:
        fail("participant_id", "empty participant id")
    if row["group"] not in GROUPS:
        fail("group", f"unknown group {row['group']!r} (known: {', '.join(GROUPS)})")
    try:
        rating = float(row["trust_rating"])
    except ValueError:
        fail("trust_rating", f"{row['trust_rating']!r} is not a number")
    if not 0 <= rating <= 100:  # also rejects nan
        fail("trust_rating", f"rating {row['trust_rating']} is outside 0-100")
    try:
        question = int(row["question"])
    except ValueError:
        fail("question", f"{row['question']!r} is not a whole number")
    if question < 1:
        fail("question", f"question {question} must be 1 or more")
    for column in ("chosen_action", "correct_action"):
        if row[column] not in CHOICES:
            fail(column, f"unknown choice {row[column]!r} (the 8 choices: {', '.join(CHOICES)})")
    return {**row, "trust_rating": rating, "question": question}


def _check_answer(record: dict[str, Any], answers: Mapping[int, str], where: str) -> None:
    if record["question"] not in answers:
        raise ResponseFormatError(
            f"{where}, column 'question': the stimuli have no question {record['question']} "
            f"(they have {', '.join(map(str, sorted(answers)))})"
        )
    expected = answers[record["question"]]
    if record["correct_action"] != expected:
        raise ResponseFormatError(
            f"{where}, column 'correct_action': {record['correct_action']!r}, but the robot's "
            f"next action after clip {record['question']} is {expected!r}"
        )


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8-sig")  # spreadsheets often write a BOM
    except FileNotFoundError:
        raise ResponseFormatError(f"{path}: no such file") from None
    except UnicodeDecodeError as error:
        raise ResponseFormatError(f"{path}: not UTF-8 text ({error.reason})") from None


def load_answers(path: str | Path) -> dict[int, str]:
    """Question -> correct answer from the stimuli's ``prediction/questions.csv``."""
    path = Path(path)
    reader = csv.DictReader(io.StringIO(_read(path)))
    if not reader.fieldnames or not {"question", "correct_action"} <= set(reader.fieldnames):
        raise ResponseFormatError(f"{path}: line 1: needs columns 'question' and 'correct_action'")
    answers = {}
    for row_number, row in enumerate(reader, start=1):
        where = f"{path}: row {row_number} (line {reader.line_num})"
        try:
            question = int(row["question"])
        except (TypeError, ValueError):
            raise ResponseFormatError(f"{where}, column 'question': not a whole number") from None
        if row["correct_action"] not in CHOICES:
            raise ResponseFormatError(
                f"{where}, column 'correct_action': unknown choice {row['correct_action']!r}"
            )
        answers[question] = row["correct_action"]
    return answers


def load_responses(path: str | Path, answers: Mapping[int, str] | None = None) -> Responses:
    """Read and validate a participant-response CSV file (see ``parse_responses``)."""
    path = Path(path)
    return parse_responses(_read(path), str(path), answers)


def csv_text(rows: list[dict[str, Any]], synthetic: bool) -> str:
    """Rows as CSV text; synthetic rows get a last column ``data`` = ``synthetic``."""
    if synthetic:
        rows = [{**row, DATA_COLUMN: SYNTHETIC} for row in rows]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def responses_csv(rows: Iterable[dict[str, Any]], synthetic: bool) -> str:
    """Rows with the ``COLUMNS`` keys as a response CSV (with the synthetic mark if so)."""
    return csv_text([{k: row[k] for k in COLUMNS} for row in rows], synthetic)


# --- statistics -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Anova:
    """One-way ANOVA: F = (SS_between / (k - 1)) / (SS_within / (N - k)), p = P(F' > F)."""

    f: float
    df_between: int
    df_within: int
    p: float


@dataclass(frozen=True)
class TTest:
    """Two-tailed independent-samples Student t-test with pooled variance, df = n_a + n_b - 2."""

    t: float
    df: int
    p: float


def one_way_anova(samples: Sequence[np.ndarray]) -> Anova:
    """Between- and within-group sums of squares of ``samples`` (one array per group)."""
    samples = [np.asarray(s, dtype=float) for s in samples]
    if len(samples) < 2 or any(len(s) == 0 for s in samples):
        raise ValueError("one-way ANOVA needs at least two non-empty groups")
    everything = np.concatenate(samples)
    k, n = len(samples), len(everything)
    if n <= k:
        raise ValueError(f"one-way ANOVA needs more observations ({n}) than groups ({k})")
    grand = everything.mean()
    between = sum(len(s) * (s.mean() - grand) ** 2 for s in samples)
    within = sum(((s - s.mean()) ** 2).sum() for s in samples)
    df_between, df_within = k - 1, n - k
    if within == 0:
        f = math.inf if between > 0 else math.nan
    else:
        f = (between / df_between) / (within / df_within)
    p = float(stats.f.sf(f, df_between, df_within)) if not math.isnan(f) else math.nan
    return Anova(float(f), df_between, df_within, p)


def independent_t_test(a: np.ndarray, b: np.ndarray) -> TTest:
    """t = (mean_a - mean_b) / (s_pooled * sqrt(1/n_a + 1/n_b)); positive when a is higher."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) < 2 or len(b) < 2:
        raise ValueError("an independent t-test needs at least two participants per group")
    df = len(a) + len(b) - 2
    pooled = (((a - a.mean()) ** 2).sum() + ((b - b.mean()) ** 2).sum()) / df
    difference = a.mean() - b.mean()
    if pooled == 0:
        t = math.copysign(math.inf, difference) if difference else math.nan
    else:
        t = difference / math.sqrt(pooled * (1 / len(a) + 1 / len(b)))
    p = float(2 * stats.t.sf(abs(t), df)) if not math.isnan(t) else math.nan
    return TTest(float(t), df, p)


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
    """NaN has no JSON spelling; an undefined statistic is written as null."""
    return None if math.isnan(value) else value


def analyze_measure(responses: Responses, measure: str) -> dict[str, Any]:
    """Group summaries, the ANOVA and every pairwise t-test of one measure."""
    groups = [g for g in responses.groups if len(responses.measure(measure, g)) > 0]
    summary = {}
    for group in groups:
        values = responses.measure(measure, group)
        mean, low, high = mean_confidence_interval(values)
        sd = float(values.std(ddof=1)) if len(values) > 1 else math.nan
        summary[group] = {
            "n": len(values),
            "mean": mean,
            "sd": _finite(sd),
            "ci95": [_finite(low), _finite(high)],
        }
    result: dict[str, Any] = {"groups": summary, "anova": None, "t_tests": {}}
    samples = [responses.measure(measure, g) for g in groups]
    if len(groups) >= 2 and sum(map(len, samples)) > len(groups):
        anova = one_way_anova(samples)
        result["anova"] = {
            "f": _finite(anova.f),
            "df_between": anova.df_between,
            "df_within": anova.df_within,
            "p": _finite(anova.p),
        }
    ordered = [g for g in PAIR_ORDER if g in groups]
    for first, second in itertools.combinations(ordered, 2):
        a, b = responses.measure(measure, first), responses.measure(measure, second)
        if len(a) < 2 or len(b) < 2:
            continue
        test = independent_t_test(a, b)
        result["t_tests"][f"{first}_vs_{second}"] = {
            "t": _finite(test.t),
            "df": test.df,
            "p": _finite(test.p),
        }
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
                "trust_mean": _round(trust["mean"], 2),
                "trust_ci_low": _round(trust["ci95"][0], 2),
                "trust_ci_high": _round(trust["ci95"][1], 2),
                "prediction_mean": _round(prediction["mean"], 4),
                "prediction_ci_low": _round(prediction["ci95"][0], 4),
                "prediction_ci_high": _round(prediction["ci95"][1], 4),
            }
        )
    return rows


def statistics_rows(analysis: dict[str, Any]) -> list[dict[str, Any]]:
    """The ANOVA and every t-test of both measures, one row each."""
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
                    "value": _round(anova["f"], 3),
                    "df": f"{anova['df_between']}, {anova['df_within']}",
                    "p": _significant(anova["p"]),
                }
            )
        for pair, test in analysis[measure]["t_tests"].items():
            rows.append(
                {
                    "measure": measure,
                    "test": "two-tailed t-test",
                    "groups": pair.replace("_", " "),
                    "statistic": "t",
                    "value": _round(test["t"], 3),
                    "df": str(test["df"]),
                    "p": _significant(test["p"]),
                }
            )
    return rows


def _nan_if_none(value: float | None) -> float:
    return math.nan if value is None else value


def _significant(value: float | None, digits: int = 3) -> float | None:
    """p-values keep 3 significant digits, so 4.3e-05 is not printed as 0.0."""
    return None if value is None else float(f"{value:.{digits}g}")


def _round(value: float | None, digits: int) -> float | None:
    return None if value is None else round(value, digits)


def headline(analysis: dict[str, Any]) -> str:
    """One report line: both ANOVAs (prefixed 'SYNTHETIC participants' when they are)."""
    parts = []
    for measure, label in (("trust", "trust"), ("prediction", "prediction accuracy")):
        anova = analysis[measure]["anova"]
        if anova is None or anova["f"] is None:
            parts.append(f"{label}: ANOVA undefined")
        else:
            parts.append(
                f"{label} F({anova['df_between']},{anova['df_within']}) = {anova['f']:.3f}, "
                f"p = {anova['p']:.3g}"
            )
    prefix = "SYNTHETIC participants: " if analysis["data"] == "synthetic" else ""
    return f"{prefix}{analysis['participants']} participants; " + "; ".join(parts)


def plot_figure_2_15(analysis: dict[str, Any]):
    """Figure 2.15: (A) mean trust rating, (B) mean prediction accuracy, 95% CI error bars."""
    import matplotlib.pyplot as plt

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
            "prediction_accuracy": round(p.prediction_accuracy, 4),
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
    folder = Path(folder)
    analysis = analyze(responses)
    synthetic = responses.synthetic
    atomic.write_json(folder / "analysis.json", analysis)
    atomic.write_text(folder / "group_means.csv", csv_text(summary_rows(analysis), synthetic))
    atomic.write_text(folder / "statistics.csv", csv_text(statistics_rows(analysis), synthetic))
    atomic.write_text(folder / "participants.csv", csv_text(participant_rows(responses), synthetic))
    fig = plot_figure_2_15(analysis)
    import matplotlib.pyplot as plt

    atomic.write_atomically(
        folder / "figure_2_15.png", lambda tmp: fig.savefig(tmp, format="png", dpi=110)
    )
    plt.close(fig)
    return analysis


# What the synthetic run cannot supply: the closing note of the study.
LAB_CHECKLIST = (
    "To run the real study a lab needs: ethics approval and consent forms; 150+ participants "
    "randomly assigned to the 5 groups (the dissertation recruited 163 and excluded 13 who failed "
    "a haptic-panel recognition check); the stimuli of `howwhy bottle stimuli` (familiarisation "
    "videos per group, success and failure in counterbalanced order, and the panel-free "
    "prediction clips); a survey tool that shows them, asks the 0-100 trust question of figure "
    "2.13 and the 8-choice prediction question of figure 2.14 after each clip, and exports one "
    "row per answer in the participant-response CSV format; then `howwhy bottle analyze "
    "responses.csv --out DIR`."
)


def _synthetic_table(ctx, name: str, rows: list[dict[str, Any]], reading: str) -> None:
    """ctx.table, but the CSV itself also carries the synthetic mark."""
    atomic.write_text(ctx.folder / f"{name}.csv", csv_text(rows, synthetic=True))
    ctx.attach("table", f"{name}.csv", reading)


@study(
    "trust-study-synthetic",
    title="Trust-study pipeline on synthetic participants (section 2.4.2, figure 2.15)",
    chapter="chapter 2",
    synthetic=True,
)
def trust_study_synthetic(ctx):
    from howwhy.studies.bottle import synthetic_participants as sp

    per_group = 30  # the dissertation's group size, cheap at either scale
    text = sp.synthetic_csv(ctx.seed_for("participants"), per_group)
    atomic.write_text(ctx.folder / "responses_synthetic.csv", text)
    responses = parse_responses(text, "responses_synthetic.csv")
    analysis = write_analysis(responses, ctx.folder)
    ctx.attach("table", "responses_synthetic.csv", "synthetic participant responses (CSV)")
    for name, reading in OUTPUT_FILES.items():
        if name != "analysis.json":
            ctx.attach("figure" if name.endswith(".png") else "table", name, reading)

    recovery = []
    for group, model in sp.DEFAULT_GROUP_MODELS.items():
        trust = analysis["trust"]["groups"][group]
        prediction = analysis["prediction"]["groups"][group]
        recovery.append(
            {
                "group": group,
                "generator_trust_mean": model.trust_mean,
                "estimated_trust_mean": round(trust["mean"], 2),
                "trust_ci_covers": trust["ci95"][0] <= model.trust_mean <= trust["ci95"][1],
                "generator_accuracy": round(model.expected_accuracy, 4),
                "estimated_accuracy": round(prediction["mean"], 4),
                "accuracy_ci_covers": prediction["ci95"][0]
                <= model.expected_accuracy
                <= prediction["ci95"][1],
            }
        )
    covered = sum(r["trust_ci_covers"] + r["accuracy_ci_covers"] for r in recovery)
    _synthetic_table(
        ctx,
        "recovery",
        recovery,
        f"the 95% CIs cover the generator's own group values in {covered} of "
        f"{2 * len(recovery)} cases (a check of the pipeline, not of people)",
    )

    replications = 300 if ctx.quick else 3000
    sizes = (10, 20, 30, 50) if ctx.quick else (10, 20, 30, 40, 50, 75, 100)
    questions = sp.prediction_questions(sp.DEFAULT_EXECUTION)
    power_rows = []
    with ctx.bar(len(sizes), "power") as advance:
        for n in sizes:
            power_rows.append(sp.power(ctx.rng("power", n), questions, n, replications))
            advance()
    at_30 = next(r for r in power_rows if r["participants_per_group"] == 30)
    _synthetic_table(
        ctx,
        "power",
        power_rows,
        f"fraction of {replications} simulated studies per size with p < .05, under the "
        f"generator's assumed effects; at 30 per group: trust ANOVA "
        f"{at_30['trust_anova']:.2f}, prediction ANOVA {at_30['prediction_anova']:.2f}",
    )
    ctx.note(
        "Synthetic participants: the group effects are inputs of the generator "
        "(studies/synthetic_participants.py), so these numbers test the analysis code and "
        "size a study; they are not human results and do not test the dissertation's claims."
    )
    ctx.note(LAB_CHECKLIST)
    return {
        "headline": headline(analysis),
        "participants": analysis["participants"],
        "trust_anova": analysis["trust"]["anova"],
        "prediction_anova": analysis["prediction"]["anova"],
        "gep_vs_baseline": {m: analysis[m]["t_tests"]["gep_vs_baseline"] for m in MEASURES},
        "ci_coverage_of_generator_values": f"{covered}/{2 * len(recovery)}",
        "power_at_30_per_group": at_30,
    }
