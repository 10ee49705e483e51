"""Synthetic participants for testing the trust-study pipeline end to end. NOT human data.

Each synthetic participant of a group is a noisy next-action predictor: before the study it
draws an insight ``s ~ Beta(m * c, (1 - m) * c)`` around its group's mean insight ``m``; on
each prediction question it answers from the task structure (the correct next action) with
probability ``s`` and otherwise guesses uniformly among the 8 choices of figure 2.14, so its
expected accuracy is ``s + (1 - s) / 8``. Its trust rating is a normal draw around the group's
mean, clipped to 0-100 and rounded to a whole number, as a slider would give.

The group parameters are assumptions of this generator, not estimates: the defaults give the
explanation groups more insight and trust than the baseline in the order section 2.4.2 reports
(GEP and symbolic highest, haptic and text close to baseline), so the analysis has effects of
the dissertation's size to find. What the analysis then recovers checks the pipeline; it says
nothing about people. Every file written from these rows carries the synthetic mark.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from howwhy.studies.bottle.trust_responses import (
    CHOICES,
    GROUPS,
    prediction_questions,
    responses_csv,
)

# The corpus' most frequent demonstration (29 of the 65 OpenBottle sentences), a push-twist
# opening: the default execution whose prediction clips the synthetic participants answer.
DEFAULT_EXECUTION = (
    "approach grasp push twist unpush ungrasp move grasp push twist unpush pull".split()
)


@dataclass(frozen=True)
class GroupModel:
    """How one group's synthetic participants rate trust and predict (see the module doc)."""

    trust_mean: float
    trust_sd: float
    insight: float
    insight_concentration: float = 8.0

    def __post_init__(self):
        if not 0 <= self.trust_mean <= 100 or self.trust_sd < 0:
            raise ValueError(f"trust mean {self.trust_mean} / sd {self.trust_sd} out of range")
        if not 0 < self.insight < 1 or self.insight_concentration <= 0:
            raise ValueError(
                f"insight {self.insight} must lie in (0, 1), concentration "
                f"{self.insight_concentration} above 0"
            )

    @property
    def expected_accuracy(self) -> float:
        return self.insight + (1 - self.insight) / len(CHOICES)


DEFAULT_GROUP_MODELS = {
    "baseline": GroupModel(trust_mean=55, trust_sd=20, insight=0.35),
    "symbolic": GroupModel(trust_mean=67, trust_sd=20, insight=0.55),
    "haptic": GroupModel(trust_mean=59, trust_sd=20, insight=0.42),
    "gep": GroupModel(trust_mean=68, trust_sd=20, insight=0.57),
    "text": GroupModel(trust_mean=56, trust_sd=20, insight=0.49),
}


def _answer_indices(questions: Sequence[tuple[int, str]]) -> np.ndarray:
    if not questions:
        raise ValueError("no prediction questions")
    return np.array([CHOICES.index(answer) for _, answer in questions])


def draw_group(
    rng: np.random.Generator, model: GroupModel, n: int, correct: np.ndarray, replications=()
) -> tuple[np.ndarray, np.ndarray]:
    """Trust ratings ``(*replications, n)`` and answer indices ``(*replications, n, Q)``."""
    shape = (*replications, n)
    c = model.insight_concentration
    insight = rng.beta(model.insight * c, (1 - model.insight) * c, shape)
    trust = np.clip(np.rint(rng.normal(model.trust_mean, model.trust_sd, shape)), 0, 100)
    informed = rng.random((*shape, len(correct))) < insight[..., None]
    guesses = rng.integers(len(CHOICES), size=(*shape, len(correct)))
    return trust, np.where(informed, correct, guesses)


def synthetic_rows(
    rng: np.random.Generator,
    questions: Sequence[tuple[int, str]],
    participants_per_group: int = 30,
    models: Mapping[str, GroupModel] = DEFAULT_GROUP_MODELS,
) -> list[dict]:
    """Response-CSV rows for ``participants_per_group`` synthetic participants per group."""
    if participants_per_group < 1:
        raise ValueError(f"participants per group must be at least 1, got {participants_per_group}")
    unknown = [g for g in models if g not in GROUPS]
    if unknown:
        raise ValueError(f"unknown group {unknown[0]!r} (known: {', '.join(GROUPS)})")
    correct = _answer_indices(questions)
    rows = []
    for group in (g for g in GROUPS if g in models):
        trust, chosen = draw_group(rng, models[group], participants_per_group, correct)
        for person in range(participants_per_group):
            for column, (question, answer) in enumerate(questions):
                rows.append(
                    {
                        "participant_id": f"synthetic-{group}-{person + 1:03d}",
                        "group": group,
                        "trust_rating": int(trust[person]),
                        "question": question,
                        "chosen_action": CHOICES[chosen[person, column]],
                        "correct_action": answer,
                    }
                )
    return rows


def synthetic_csv(
    seed: int,
    participants_per_group: int = 30,
    execution: Sequence[str] = DEFAULT_EXECUTION,
    models: Mapping[str, GroupModel] = DEFAULT_GROUP_MODELS,
    questions: Sequence[tuple[int, str]] | None = None,
) -> str:
    """A complete response CSV of synthetic participants (``data`` column = ``synthetic``).

    They answer the clips of ``execution``, or ``questions`` (question, correct answer) when
    given, for example those of a set of stimuli.
    """
    rng = np.random.default_rng(seed)
    questions = prediction_questions(execution) if questions is None else list(questions)
    rows = synthetic_rows(rng, questions, participants_per_group, models)
    return responses_csv(rows, synthetic=True)


def power(
    rng: np.random.Generator,
    questions: Sequence[tuple[int, str]],
    participants_per_group: int,
    replications: int,
    models: Mapping[str, GroupModel] = DEFAULT_GROUP_MODELS,
    alpha: float = 0.05,
) -> dict[str, float]:
    """How often a study of this size finds the generator's effects at level ``alpha``.

    Simulates ``replications`` whole studies at once and reports, per measure, the fraction
    whose one-way ANOVA has p < alpha, and the fraction whose GEP-vs-baseline t-test does. A
    replication whose test is undefined (no variance: scipy's p is nan) counts as not
    significant.
    """
    correct = _answer_indices(questions)
    groups = [g for g in GROUPS if g in models]
    trust, accuracy = [], []
    for group in groups:
        ratings, chosen = draw_group(
            rng, models[group], participants_per_group, correct, (replications,)
        )
        trust.append(ratings)
        accuracy.append((chosen == correct).mean(axis=-1))
    result = {"participants_per_group": participants_per_group, "replications": replications}
    for name, samples in (("trust", trust), ("prediction", accuracy)):
        result[f"{name}_anova"] = float((stats.f_oneway(*samples, axis=1).pvalue < alpha).mean())
        if "gep" in models and "baseline" in models:
            test = stats.ttest_ind(
                samples[groups.index("gep")], samples[groups.index("baseline")], axis=1
            )
            result[f"{name}_gep_vs_baseline"] = float((test.pvalue < alpha).mean())
    return result
