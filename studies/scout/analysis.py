"""Analysis of chapter-4 game logs (JSON Lines, one record per round): figure 4.6 and t-tests.

The same code reads the synthetic study's logs and logs of real people written by
`howwhy scout play`. Per game: the L2 distance between the scouts' thetabar and theta* at 10%,
20%, ..., 100% of the game's rounds; the final score; for value-question participants the
error of their estimate of thetabar; for behaviour-question participants the share of scouts
whose next sub-goal they predicted. Groups are compared with Student's t-tests per decile and a
one-way ANOVA at game end.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import stats

from howwhy.studies.scout.names import DECILES, GROUPS, QUESTIONS

REQUIRED = ("participant", "group", "round", "theta_star", "theta_bar", "executed", "score")
COMPARISONS = {
    "explanation_vs_proposal": ("explanation", "proposal"),
    "ritualized_vs_proposal": ("ritualized", "proposal"),
    "explanation_vs_ritualized": ("explanation", "ritualized"),
}


def read_log(path: Path) -> list[dict]:
    """Records of a JSON Lines log; a bad line raises ValueError naming file and line."""
    records = []
    with open(path, encoding="utf-8") as handle:
        for number, line in enumerate(handle, start=1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError as error:
                raise ValueError(f"{path} line {number}: not JSON ({error.msg})") from None
            check_record(record, f"{path} line {number}")
            records.append(record)
    if not records:
        raise ValueError(f"{path}: no records")
    return records


def check_record(record, source: str) -> None:
    """A ValueError naming ``source`` when a round record lacks a field or has a bad one."""
    if not isinstance(record, dict):
        raise ValueError(f"{source}: a record is a JSON object, got {type(record).__name__}")
    missing = [key for key in REQUIRED if key not in record]
    if missing:
        raise ValueError(f"{source}: missing field {missing[0]!r}")
    if record["group"] not in GROUPS:
        raise ValueError(f"{source}: group {record['group']!r} is not one of {GROUPS}")
    if record.get("question") not in (None, *QUESTIONS):
        raise ValueError(f"{source}: question {record['question']!r} is not one of {QUESTIONS}")
    for key in ("theta_star", "theta_bar"):
        value = record[key]
        if not isinstance(value, list) or len(value) != 4:
            raise ValueError(f"{source}: {key} must be a list of 4 weights, got {value!r}")
    if not isinstance(record["round"], int) or record["round"] < 1:
        raise ValueError(f"{source}: round must be a positive integer, got {record['round']!r}")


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
    return dict(games)


def l2_at_deciles(game: list[dict]) -> list[float]:
    """||thetabar - theta*|| after the round at 10%, ..., 100% of the game (figure 4.6)."""
    n = len(game)
    rows = [max(math.ceil(d / 100 * n) - 1, 0) for d in DECILES]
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
    if len(a) < 2 or len(b) < 2:
        return {"t": None, "p": None}
    t, p = stats.ttest_ind(a, b)
    return {"t": _finite(t), "p": _finite(p)}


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
    for name, (a, b) in COMPARISONS.items():
        if a in l2 and b in l2:
            result["ttests"][name] = [_ttest(l2[a][:, d], l2[b][:, d]) for d in range(10)]
    if len(present) >= 2 and all(len(l2[g]) >= 2 for g in present):
        f, p = stats.f_oneway(*[l2[g][:, -1] for g in present])
        result["anova_final_l2"] = {"F": _finite(f), "p": _finite(p)}
        f, p = stats.f_oneway(*[[game[-1]["score"] for game in by_group[g]] for g in present])
        result["anova_score"] = {"F": _finite(f), "p": _finite(p)}
    result["synthetic"] = all(r.get("synthetic", False) for r in records)
    return result


def summary_json(analysis: dict) -> dict:
    """The JSON-able headline of ``analyze``: figure 4.6 means, per-decile t-tests, the other
    measures and where the data came from (the study's results.json, `scout analyze --json`)."""
    return {
        "data": "synthetic" if analysis["synthetic"] else "logged games",
        "l2": analysis["l2"],
        "ttests": analysis["ttests"],
        "n": analysis["n"],
        "score": analysis["score"],
        "value_error": analysis["value_error"],
        "behavior_accuracy": analysis["behavior_accuracy"],
        "satisfaction": analysis["satisfaction"],
        "anova_final_l2": analysis.get("anova_final_l2"),
    }
