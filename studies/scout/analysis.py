"""Analysis of chapter-4 game logs (JSON Lines, one record per round): figure 4.6 and t-tests.

The same code reads the synthetic study's logs and logs of real people written by
`howwhy scout play`. Per game: the L2 distance between the scouts' thetabar and theta* at 10%,
20%, ..., 100% of the game's rounds; the final score; for value-question participants the
error of their estimate of thetabar; for behaviour-question participants the share of scouts
whose next sub-goal they predicted. Groups are compared with Student's t-tests per decile and a
one-way ANOVA at game end. A log is checked record by record as it is read (``check_record``):
a bad value is an error naming the file, line and key, so no statistic is computed from it.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import stats

from howwhy.sims.scout.names import FLUENTS, SUBGOALS
from howwhy.studies.scout.names import DECILES, GROUPS, QUESTIONS, SOURCES

REQUIRED = ("participant", "group", "round", "theta_star", "theta_bar", "executed", "score")
# Why a per-format measure is null (there is nothing to average), in ``analyze``'s "notes".
NULL_MEASURES = {
    "value_error": "no value-question answers in the games of that format",
    "behavior_accuracy": "no behaviour-question predictions followed by another round",
    "satisfaction": "no satisfaction scores (only the explanation formats ask for them)",
}
COMPARISONS = {
    "explanation_vs_proposal": ("explanation", "proposal"),
    "ritualized_vs_proposal": ("ritualized", "proposal"),
    "explanation_vs_ritualized": ("explanation", "ritualized"),
}


def read_log(path: Path) -> list[dict]:
    """Records of a JSON Lines log; a bad line raises ValueError naming file, line and key."""
    records = []
    with open(path, "rb") as handle:
        for number, raw in enumerate(handle, start=1):
            source = f"{path} line {number}"
            try:
                line = raw.decode("utf-8")
            except UnicodeDecodeError as error:
                raise ValueError(
                    f"{source}: not UTF-8 text ({error.reason} at byte {error.start + 1})"
                ) from None
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError as error:
                raise ValueError(f"{source}: not JSON ({error.msg})") from None
            except RecursionError:
                raise ValueError(f"{source}: not JSON (nested too deeply)") from None
            check_record(record, source)
            records.append(record)
    if not records:
        raise ValueError(f"{path}: no records")
    return records


def _is_number(value) -> bool:
    """A finite JSON number (not a bool, which Python counts as an int)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _numbers(value, length: int | None = None) -> bool:
    return (
        isinstance(value, list)
        and (length is None or len(value) == length)
        and all(_is_number(v) for v in value)
    )


def _subgoals(value, length: int | None = None) -> bool:
    return (
        isinstance(value, list)
        and len(value) >= 1
        and (length is None or len(value) == length)
        and all(isinstance(v, str) and v in SUBGOALS for v in value)
    )


def check_record(record, source: str) -> None:
    """A ValueError naming ``source`` and the key when a round record lacks a field or has a
    bad one: the fields the analysis and the posterior over theta read (``ROUND_KEYS``)."""
    if not isinstance(record, dict):
        raise ValueError(f"{source}: a record is a JSON object, got {type(record).__name__}")
    missing = [key for key in REQUIRED if key not in record]
    if missing:
        raise ValueError(f"{source}: missing field {missing[0]!r}")

    def bad(key: str, expected: str, value) -> ValueError:
        return ValueError(f"{source}: {key} must be {expected}, got {value!r:.200}")

    if record["group"] not in GROUPS:
        raise ValueError(f"{source}: group {record['group']!r:.200} is not one of {GROUPS}")
    if record.get("question") not in (None, *QUESTIONS):
        raise ValueError(
            f"{source}: question {record['question']!r:.200} is not one of {QUESTIONS}"
        )
    if record.get("source", "synthetic") not in SOURCES:
        raise ValueError(f"{source}: source {record['source']!r:.200} is not one of {SOURCES}")
    if not isinstance(record["participant"], str | int) or isinstance(record["participant"], bool):
        raise bad("participant", "a string or an integer", record["participant"])
    for key in ("theta_star", "theta_bar"):
        if not _numbers(record[key], len(FLUENTS)):
            raise bad(key, f"a list of {len(FLUENTS)} finite numbers", record[key])
    if not isinstance(record["round"], int) or isinstance(record["round"], bool):
        raise bad("round", "a positive integer", record["round"])
    if record["round"] < 1:
        raise ValueError(f"{source}: round must be a positive integer, got {record['round']!r}")
    if not _subgoals(record["executed"]):
        raise bad("executed", f"a list of sub-goals ({', '.join(SUBGOALS)})", record["executed"])
    scouts = len(record["executed"])
    if not _is_number(record["score"]):
        raise bad("score", "a finite number", record["score"])
    satisfaction = record.get("satisfaction")
    if satisfaction is not None and (
        not _is_number(satisfaction) or satisfaction not in (1, 2, 3, 4, 5)
    ):
        raise bad("satisfaction", "null or a whole number from 1 to 5", satisfaction)
    proposal = record.get("proposal")
    if proposal is not None and not _subgoals(proposal, scouts):
        raise bad("proposal", f"null or a list of {scouts} sub-goals like executed", proposal)
    feedback = record.get("feedback")
    if feedback is not None and (
        proposal is None
        or not isinstance(feedback, list)
        or len(feedback) != len(proposal)
        or any(f not in (0, 1) or isinstance(f, float) for f in feedback)
    ):
        raise bad("feedback", "null or a 0/1 per proposed sub-goal", feedback)
    _check_answer(record.get("answer"), scouts, bad)
    survey = record.get("survey")  # the study server's end-of-game questionnaire, if any
    if survey is not None and not (
        isinstance(survey, dict)
        and all(isinstance(k, str) and _is_number(v) for k, v in survey.items())
    ):
        raise bad("survey", "an object of questionnaire item: number", survey)
    if "forecast" in record:
        plans = len(SUBGOALS) ** scouts
        forecast = record["forecast"]
        if not (
            isinstance(forecast, list)
            and len(forecast) == plans
            and all(_numbers(row, len(FLUENTS)) for row in forecast)
        ):
            raise bad(
                "forecast",
                f"{plans} lists (one per joint plan) of {len(FLUENTS)} numbers",
                forecast,
            )


def _check_answer(answer, scouts: int, bad) -> None:
    if answer is None:
        return
    if not isinstance(answer, dict):
        raise bad("answer", "null or an object with 'value' or 'behavior'", answer)
    if "value" in answer and not _numbers(answer["value"], len(FLUENTS)):
        raise bad("answer.value", f"a list of {len(FLUENTS)} finite numbers", answer["value"])
    behavior = answer.get("behavior")
    if behavior is not None and not _subgoals(behavior, scouts):
        raise bad("answer.behavior", f"a list of {scouts} sub-goals like executed", behavior)


def split_games(records: list[dict]) -> dict[str, list[dict]]:
    """Records per participant, in round order; a repeated round is an error."""
    games: dict[str, list[dict]] = defaultdict(list)
    for record in records:
        games[str(record["participant"])].append(record)
    for participant, game in games.items():
        game.sort(key=lambda r: r["round"])
        rounds = [r["round"] for r in game]
        if len(set(rounds)) != len(rounds):
            raise ValueError(f"participant {participant!r}: round numbers repeat ({rounds})")
        if len({r["group"] for r in game}) != 1:
            raise ValueError(f"participant {participant!r}: records from more than one group")
        scouts = sorted({len(r["executed"]) for r in game})
        if len(scouts) != 1:
            raise ValueError(
                f"participant {participant!r}: rounds with different numbers of scouts ({scouts})"
            )
    return dict(games)


def decile_rows(n: int) -> list[int]:
    """Index of the round at 10%, 20%, ..., 100% of a game of ``n`` rounds."""
    return [max(math.ceil(d / 100 * n) - 1, 0) for d in DECILES]


def l2_at_deciles(game: list[dict]) -> list[float]:
    """||thetabar - theta*|| after the round at 10%, ..., 100% of the game (figure 4.6)."""
    rows = decile_rows(len(game))
    return [
        float(np.linalg.norm(np.subtract(game[i]["theta_bar"], game[i]["theta_star"])))
        for i in rows
    ]


def value_error(game: list[dict]) -> float | None:
    """Mean L2 error of the participant's value-function answers against thetabar."""
    errors = [
        np.linalg.norm(np.subtract(r["answer"]["value"], r["theta_bar"]))
        for r in game
        if r.get("question") == "value" and r.get("answer") and "value" in r["answer"]
    ]
    return float(np.mean(errors)) if errors else None


def behavior_accuracy(game: list[dict]) -> float | None:
    """Share of scouts whose next executed sub-goal the participant predicted."""
    hits = []
    for record, following in zip(game, game[1:], strict=False):
        if record.get("question") != "behavior" or not record.get("answer"):
            continue
        predicted = record["answer"].get("behavior")
        if predicted is None:
            continue
        hits += [p == e for p, e in zip(predicted, following["executed"], strict=True)]
    return float(np.mean(hits)) if hits else None


def _ttest(a, b) -> dict:
    """Student's t-test; where it is undefined, t and p are null and "note" says why."""
    if len(a) < 2 or len(b) < 2:
        note = f"needs at least 2 games per format, got {len(a)} and {len(b)}"
        return {"t": None, "p": None, "note": note}
    undefined = _zero_variance([a, b], "t")
    if undefined:
        return {"t": None, "p": None, "note": undefined}
    t, p = stats.ttest_ind(a, b)
    return {"t": _finite(t), "p": _finite(p)}


def effect_size(mean_a, sd_a, n_a, mean_b, sd_b, n_b) -> dict:
    """a vs b from their means, SDs and sizes: the difference a - b with its 95% CI, Cohen's d
    (pooled SD) and Student's t and p (the same pooled variance as ``_ttest``). Null values
    and a "note" where the pooled SD is 0 or a group has fewer than 2 games."""
    difference = mean_a - mean_b
    undefined = dict.fromkeys(("ci95", "d", "t", "p"))
    if n_a < 2 or n_b < 2:
        note = f"needs at least 2 games per format, got {n_a} and {n_b}"
        return {"difference": difference, **undefined, "note": note}
    dof = n_a + n_b - 2
    pooled = math.sqrt(((n_a - 1) * sd_a**2 + (n_b - 1) * sd_b**2) / dof)
    if pooled == 0:
        return {"difference": difference, **undefined, "note": "zero variance within both formats"}
    se = pooled * math.sqrt(1 / n_a + 1 / n_b)
    half = float(stats.t.ppf(0.975, dof)) * se
    t = difference / se
    return {
        "difference": difference,
        "ci95": [difference - half, difference + half],
        "d": difference / pooled,
        "t": t,
        "p": float(2 * stats.t.sf(abs(t), dof)),
    }


def row_effect(row: dict) -> dict:
    """``effect_size`` of explanation vs proposal from a result row's ``l2_<format>``,
    ``sd_<format>`` and ``n_<format>`` (a missing one read as 0)."""
    return effect_size(
        *(row[f"{key}_explanation"] or 0.0 for key in ("l2", "sd", "n")),
        *(row[f"{key}_proposal"] or 0.0 for key in ("l2", "sd", "n")),
    )


def pooled_summary(groups) -> tuple[float, float | None, int]:
    """(mean, SD, n) of the union of samples given as (mean, SD, n) each: the same numbers as
    pooling the raw values (SD with ddof 1; None for a single value)."""
    groups = [(float(m), 0.0 if sd is None else float(sd), int(n)) for m, sd, n in groups]
    total = sum(n for _, _, n in groups)
    mean = sum(n * m for m, _, n in groups) / total
    squares = sum((n - 1) * sd**2 + n * (m - mean) ** 2 for m, sd, n in groups)
    return mean, (math.sqrt(squares / (total - 1)) if total > 1 else None), total


def forecast_spread(records: list[dict]) -> dict | None:
    """How the scouts' forecast fbar differs from plan to plan, over the rounds that logged it.

    Per round: the SD over the joint plans of each fluent, and the correlation over plans of
    every pair of fluents (a fluent with no spread in a round has no correlation there).
    Returns the means over rounds, ``{"rounds", "sd": {fluent: ..}, "r": {"a/b": ..},
    "r_rounds": {"a/b": rounds with that correlation}}``, or None when no record has a
    "forecast".
    """
    forecasts = [np.asarray(r["forecast"], dtype=float) for r in records if "forecast" in r]
    if not forecasts:
        return None
    sds = np.array([f.std(0) for f in forecasts])
    pairs = [(a, b) for a in range(len(FLUENTS)) for b in range(a + 1, len(FLUENTS))]
    r = np.full((len(forecasts), len(pairs)), np.nan)
    for row, (f, sd) in enumerate(zip(forecasts, sds, strict=True)):
        centred = f - f.mean(0)
        for column, (a, b) in enumerate(pairs):
            if sd[a] > 0 and sd[b] > 0:
                r[row, column] = (centred[:, a] @ centred[:, b]) / (len(f) * sd[a] * sd[b])
    counted = (~np.isnan(r)).sum(0)
    mean_r = np.where(counted > 0, np.nansum(r, 0) / np.maximum(counted, 1), np.nan)
    return {
        "rounds": len(forecasts),
        "sd": {name: float(v) for name, v in zip(FLUENTS, sds.mean(0), strict=True)},
        "r": {
            f"{FLUENTS[a]}/{FLUENTS[b]}": _finite(v)
            for (a, b), v in zip(pairs, mean_r, strict=True)
        },
        "r_rounds": {
            f"{FLUENTS[a]}/{FLUENTS[b]}": int(n) for (a, b), n in zip(pairs, counted, strict=True)
        },
    }


def pooled_spread(spreads: list[dict | None]) -> dict | None:
    """``forecast_spread`` results of several games pooled, every round weighing equally."""
    spreads = [s for s in spreads if s is not None]
    if not spreads:
        return None

    def mean(key: str, name: str, weights: list[int]):
        pairs = [(s[key][name], w) for s, w in zip(spreads, weights, strict=True) if w > 0]
        total = sum(w for _, w in pairs)
        return float(sum(v * w for v, w in pairs) / total) if total else None

    rounds = [s["rounds"] for s in spreads]
    return {
        "rounds": sum(rounds),
        "sd": {k: mean("sd", k, rounds) for k in spreads[0]["sd"]},
        "r": {k: mean("r", k, [s["r_rounds"][k] for s in spreads]) for k in spreads[0]["r"]},
        "r_rounds": {k: sum(s["r_rounds"][k] for s in spreads) for k in spreads[0]["r"]},
    }


def _anova(samples: dict[str, list[float]]) -> dict:
    """One-way ANOVA across formats; where it is undefined, F and p are null with a "note"."""
    if len(samples) < 2:
        note = f"needs at least 2 formats with games, got {len(samples)} ({', '.join(samples)})"
        return {"F": None, "p": None, "note": note}
    if any(len(v) < 2 for v in samples.values()):
        counts = ", ".join(f"{g} {len(v)}" for g, v in samples.items())
        return {"F": None, "p": None, "note": f"needs at least 2 games per format, got {counts}"}
    undefined = _zero_variance(list(samples.values()), "F")
    if undefined:
        return {"F": None, "p": None, "note": undefined}
    f, p = stats.f_oneway(*samples.values())
    return {"F": _finite(f), "p": _finite(p)}


def _zero_variance(samples, name: str) -> str | None:
    """Why a test statistic is undefined when no sample varies (the notes of `bottle analyze`)."""
    if any(np.ptp(sample) > 0 for sample in samples):
        return None
    if len({float(sample[0]) for sample in samples}) == 1:
        return f"every value is equal: {name} is undefined (0/0)"
    return f"zero variance within every format: {name} is undefined (infinite)"


def _finite(value) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _mean(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def analyze(records: list[dict]) -> dict:
    """Figure 4.6, its t-tests and the other measures, per explanation format."""
    games = split_games(records)
    by_group: dict[str, list[list[dict]]] = {g: [] for g in GROUPS}
    for game in games.values():
        by_group[game[0]["group"]].append(game)
    present = [g for g in GROUPS if by_group[g]]
    l2 = {g: np.array([l2_at_deciles(game) for game in by_group[g]]) for g in present}
    result = {
        "deciles": list(DECILES),
        "n": {g: len(by_group[g]) for g in present},
        "l2": {g: l2[g].mean(0).tolist() for g in present},
        "l2_sd": {g: l2[g].std(0, ddof=1).tolist() if len(l2[g]) > 1 else None for g in present},
        "ttests": {},
        "score": {g: _mean([game[-1]["score"] for game in by_group[g]]) for g in present},
        "value_error": {g: _mean([value_error(game) for game in by_group[g]]) for g in present},
        "behavior_accuracy": {
            g: _mean([behavior_accuracy(game) for game in by_group[g]]) for g in present
        },
        "satisfaction": {
            g: _mean(
                [
                    r["satisfaction"]
                    for game in by_group[g]
                    for r in game
                    if r.get("satisfaction") is not None
                ]
            )
            for g in present
        },
        "rounds": {g: _mean([len(game) for game in by_group[g]]) for g in present},
    }
    surveys = {
        g: [game[-1]["survey"] for game in by_group[g] if game[-1].get("survey")] for g in present
    }
    if any(surveys.values()):
        # people's trust and satisfaction items (H4, H5), from `participants export`
        result["survey"] = {g: _item_means(surveys[g]) for g in present}
    for name, (a, b) in COMPARISONS.items():
        if a in l2 and b in l2:
            result["ttests"][name] = [_ttest(l2[a][:, d], l2[b][:, d]) for d in range(10)]
    result["anova_final_l2"] = _anova({g: l2[g][:, -1].tolist() for g in present})
    result["anova_score"] = _anova(
        {g: [game[-1]["score"] for game in by_group[g]] for g in present}
    )
    result["notes"] = {
        key: f"null for {', '.join(g for g in present if result[key][g] is None)}: {why}"
        for key, why in NULL_MEASURES.items()
        if any(result[key][g] is None for g in present)
    }
    result["synthetic"] = all(r.get("synthetic", False) for r in records)
    result["human"] = all(r.get("source") == "human" and not r.get("synthetic") for r in records)
    return result


def _item_means(answers: list[dict]) -> dict | None:
    """Mean of each questionnaire item over the games that answered it (None: no answers)."""
    items = sorted({key for answer in answers for key in answer})
    return {k: _mean([a.get(k) for a in answers]) for k in items} if answers else None


def data_label(analysis: dict) -> str:
    """ "synthetic" (simulated commanders), "human" (every record's "source" is "human": people
    in the study server's browser game) or "logged games" (anything else, such as a mix, or
    `scout play` at a terminal, which a script may be typing into)."""
    if analysis["synthetic"]:
        return "synthetic"
    return "human" if analysis.get("human") else "logged games"


def summary_json(analysis: dict) -> dict:
    """The JSON-able headline of ``analyze``: figure 4.6 means, per-decile t-tests, the other
    measures and where the data came from (the study's results.json, `scout analyze --json`).

    ``"data"`` is ``data_label``'s. Degenerate cases are null, never NaN: a t-test or ANOVA
    that is undefined (fewer than 2 games in a format, fewer than 2 formats, no variance) has
    t/F and p null and a "note" saying why; a measure with nothing to average is null and
    "notes" says why. Logs exported from the study server add "survey": the mean of each
    end-of-game questionnaire item per format.
    """
    summary = {
        "data": data_label(analysis),
        "l2": analysis["l2"],
        "ttests": analysis["ttests"],
        "n": analysis["n"],
        "score": analysis["score"],
        "value_error": analysis["value_error"],
        "behavior_accuracy": analysis["behavior_accuracy"],
        "satisfaction": analysis["satisfaction"],
        "anova_final_l2": analysis["anova_final_l2"],
        "notes": analysis["notes"],
    }
    if "survey" in analysis:  # only logs with the study server's questionnaire have it
        summary["survey"] = analysis["survey"]
    return summary
