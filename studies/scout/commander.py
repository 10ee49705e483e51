"""SYNTHETIC commanders and participants for chapter 4 (no human data: labelled synthetic).

A ``SyntheticCommander`` holds the true value function theta* and judges each proposal with
the Boltzmann plan model (eq. 4.2-4.3) over its own perception of the plans' fluents. What it
is shown sets how well it perceives them: a fluent whose consequence an explanation states is
seen with small noise; otherwise the commander must guess it, with noise that shrinks each
time earlier explanations covered that fluent (the common mind that ritualised explanations
rely on). Optionally it is the cooperative level-2 teacher of eq. 4.5. Its satisfaction score
comes from a hidden utility state that follows the HMM of ``howwhy.models.explanation`` with
``SYNTHETIC_UTILITY`` parameters. As a study participant it also answers the study's question:
its estimate of the scouts' value function, or each scout's next sub-goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howwhy.inference.tom import (
    all_feedbacks,
    conditional_fluents,
    plan_probabilities,
    project_to_simplex,
    updated_beliefs,
)
from howwhy.models.explanation import (
    ATTRIBUTES,
    N_FLUENT_ATTRIBUTES,
    SCORES,
    UtilityHMM,
    log_emission,
    log_transition,
)
from howwhy.sims.scout.names import SUBGOALS
from howwhy.studies.scout.game import RoundView, TeamSettings
from howwhy.studies.scout.names import COMMANDERS

# The synthetic commanders' true utility HMM (a choice, different from the scouts' prior
# DEFAULT_EXPLAINER): sticky states that drift toward "brevity" as the common mind grows.
SYNTHETIC_UTILITY = UtilityHMM(
    initial=[0.5, 0.2, 0.3],
    transition=[[0.85, 0.1, 0.05], [0.05, 0.9, 0.05], [0.05, 0.1, 0.85]],
    drift=[[0.5, -0.5, 0.0], [-1.0, 2.5, -0.5]],
    weights=[[0.7] * 6, [-0.9] * 6, [0.0, 0.0, 0.0, 0.0, 1.5, 1.5]],
    bias=[-1.0, 3.0, -0.5],
    cutpoints=[-2.0, -0.7, 0.7, 2.0],
)


@dataclass(frozen=True)
class PerceptionNoise:
    """Standard deviations (in fluent units) of the commander's view of each plan's fluents.

    ``guess`` when nothing told it a fluent's consequence (about the spread of fbar across
    plans), ``explained`` when the explanation stated it, and ``recall`` the factor by which
    the guess noise shrinks per earlier round that explained that fluent.
    """

    guess: float = 0.05
    explained: float = 0.005
    recall: float = 0.7
    slider: float = 0.03  # noise of a value-function answer read off a stated belief


class SyntheticCommander:
    """A SYNTHETIC commander / participant with value function ``theta_star``."""

    def __init__(
        self,
        theta_star,
        seed: int,
        kind: str = "boltzmann",
        noise: PerceptionNoise | None = None,
        utility: UtilityHMM = SYNTHETIC_UTILITY,
        settings: TeamSettings | None = None,
        question: str | None = None,
    ):
        if kind not in COMMANDERS:
            raise ValueError(f"unknown commander kind {kind!r} (known: {', '.join(COMMANDERS)})")
        self.theta_star = np.asarray(theta_star, dtype=float)
        self.kind = kind
        self.question = question
        self.noise = noise or PerceptionNoise()
        self.utility = utility
        self.settings = settings or TeamSettings()
        self.rng = np.random.default_rng(seed)
        self.utility_state: int | None = None
        self.previous_attributes = np.zeros(len(ATTRIBUTES))
        self.estimate = np.full(len(self.theta_star), 1.0 / len(self.theta_star))

    def _sigma(self, view: RoundView) -> np.ndarray:
        """Perception noise per fluent given what this round shows."""
        recalled = self.noise.guess * self.noise.recall**view.explained_counts
        if view.attributes is None:
            return recalled
        stated = view.attributes[:N_FLUENT_ATTRIBUTES] > 0
        return np.where(stated, self.noise.explained, recalled)

    def perceive(self, view: RoundView) -> np.ndarray:
        """The commander's view of every plan's fluents: the forecast plus perception noise."""
        return view.fbar + self.rng.normal(size=view.fbar.shape) * self._sigma(view)

    def feedback(self, view: RoundView) -> list[int]:
        perceived = self.perceive(view)
        if self.kind == "cooperative":
            return self._cooperative_feedback(view, perceived)
        p = plan_probabilities(self.theta_star, perceived, self.settings.tom.beta1)
        member = view.plans == view.proposal[None, :]
        accept = p @ member  # p(tau_i; theta*) of eq. 4.3 under the commander's perception
        return (self.rng.random(len(accept)) < accept).astype(int).tolist()

    def _cooperative_feedback(self, view: RoundView, perceived: np.ndarray) -> list[int]:
        """eq. 4.5: sample the message whose induced update lands closest to theta*."""
        messages = all_feedbacks(view.plans.shape[1])
        updated = updated_beliefs(
            view.theta_bar,
            perceived,
            view.plans,
            view.proposal[None],
            messages,
            view.round,
            self.settings.tom,
        )[0]
        logits = -self.settings.tom.beta2 * ((updated - self.theta_star) ** 2).sum(-1)
        q = np.exp(logits - logits.max())
        return messages[self.rng.choice(len(messages), p=q / q.sum())].astype(int).tolist()

    def satisfaction(self, view: RoundView) -> int:
        """ss ~ F(a^E)[v_t] after v_t ~ K(a^E_{t-1}, o_t)[v_{t-1}] (the true utility HMM)."""
        if self.utility_state is None:
            probs = np.asarray(self.utility.initial)
        else:
            log_k = log_transition(self.utility, self.previous_attributes, view.common_mind)
            probs = np.exp(np.asarray(log_k))[self.utility_state]
        self.utility_state = int(self.rng.choice(len(probs), p=probs / probs.sum()))
        p_score = np.exp(np.asarray(log_emission(self.utility, view.attributes)))
        self.previous_attributes = view.attributes
        row = p_score[self.utility_state]
        return int(SCORES[self.rng.choice(len(SCORES), p=row / row.sum())])

    def answer(self, view: RoundView, executed) -> dict:
        """The participant's answer after the round to its between-subject question (both
        answers when ``question`` is None): its estimate of thetabar, or each scout's next
        sub-goal, predicted as the one its estimate values most by the perceived fluents."""
        self._update_estimate(view)
        answer = {}
        if self.question in (None, "value"):
            answer["value"] = self.estimate.tolist()
        if self.question in (None, "behavior"):
            perceived = self.perceive(view)
            _, inside, _, mean = conditional_fluents(self.estimate, perceived, view.plans)
            predicted = np.argmax((inside - mean) @ self.estimate, axis=1)
            answer["behavior"] = [SUBGOALS[g] for g in predicted]
        return answer

    def _update_estimate(self, view: RoundView) -> None:
        """The participant's running estimate of the scouts' thetabar.

        A stated belief is read off (with slider noise); otherwise the participant nudges its
        estimate toward the fluents of proposals it accepted and away from those it rejected,
        by the consequences it perceived.
        """
        shown = view.attributes is not None and view.attributes[ATTRIBUTES.index("belief")] > 0
        if shown:
            reading = view.theta_bar + self.rng.normal(size=len(self.estimate)) * self.noise.slider
            self.estimate = project_to_simplex(reading, 1e-3)
            return
        if view.proposal is None or view.feedback is None:
            return
        perceived = self.perceive(view)
        _, inside, outside, _ = conditional_fluents(self.estimate, perceived, view.plans)
        scouts = np.arange(view.plans.shape[1])
        gain = inside[scouts, view.proposal] - outside[scouts, view.proposal]  # (K, F)
        sign = np.asarray(view.feedback) * 2.0 - 1.0
        direction = (sign[:, None] * gain).sum(0)
        step = 0.05 * direction / max(np.abs(direction).max(), 1e-9)
        self.estimate = project_to_simplex(self.estimate + step, 1e-3)
