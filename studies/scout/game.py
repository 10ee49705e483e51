"""One game of chapter 4 (algorithm 1): the scout team's round loop against a commander.

A round: observe (the map as seen), plan (fbar by Monte Carlo over state samples, eq. 4.1),
propose by expected belief change (section 4.2.2.3), explain (algorithm 2, eq. 4.7, only for
the explanation formats), receive accept/reject per scout, update thetabar (eq. 4.4 / 4.6),
act on the best plan consistent with the feedback, transition. Every round becomes one JSON
record (see ``ROUND_KEYS``); `howwhy scout play` and the study write the same records and
``howwhy.studies.scout.analysis`` reads them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from howwhy.inference.hmm import ExplanationChooser
from howwhy.inference.tom import (
    ToMConfig,
    belief_update,
    choose_proposal,
    conditional_fluents,
    monte_carlo_fluents,
    plan_probabilities,
)
from howwhy.models.explanation import (
    ATTRIBUTES,
    DEFAULT_EXPLAINER,
    N_FLUENT_ATTRIBUTES,
    TYPICAL_SLOTS,
    UtilityHMM,
    explanation_cost,
    fill_explanation,
    full_forms,
    ritualized_forms,
)
from howwhy.sims.scout import GameConfig, GameState, execute_round, new_game
from howwhy.sims.scout.forecast import HORIZON_ROUNDS, joint_plans, plan_fluents, sample_world
from howwhy.sims.scout.names import DEVICE, FLUENTS, RESOURCE, SUBGOALS
from howwhy.sims.scout.paths import subgoal_target
from howwhy.studies.scout.names import GROUPS, QUESTIONS

ROUND_KEYS = (
    "participant",
    "group",
    "question",
    "round",
    "theta_star",
    "theta_bar_before",
    "theta_bar",
    "proposal",
    "explanation",
    "attributes",
    "common_mind",
    "feedback",
    "satisfaction",
    "executed",
    "answer",
    "fluents",
    "score",
    "done",
    "synthetic",
)
# Rounds of explaining a fluent after which it is common ground (o_t of the utility HMM).
COMMON_MIND_ROUNDS = 4


@dataclass(frozen=True)
class TeamSettings:
    """The scouts' constants (identical in every group): N_S state samples, horizon, ToM
    update, explanation cost weight lambda_c of eq. 4.7 and the explainer's HMM."""

    n_samples: int = 4
    horizon: int = HORIZON_ROUNDS
    tom: ToMConfig = field(default_factory=ToMConfig)
    cost_weight: float = 0.02
    explainer: UtilityHMM = DEFAULT_EXPLAINER


@dataclass
class RoundView:
    """What one round puts in front of the commander (and what a synthetic one may use)."""

    state: GameState
    round: int
    group: str
    plans: np.ndarray
    fbar: np.ndarray  # the scouts' forecast, (P, 4); a synthetic commander sees it with noise
    theta_bar: np.ndarray
    proposal: np.ndarray | None  # sub-goal index per scout
    explanations: list[str] | None
    attributes: np.ndarray | None
    common_mind: float
    explained_counts: np.ndarray  # rounds each fluent attribute was explained so far
    feedback: list[int] | None = None


class Commander(Protocol):
    """A commander: gives feedback and, in explanation groups, a satisfaction score."""

    def feedback(self, view: RoundView) -> list[int]: ...

    def satisfaction(self, view: RoundView) -> int: ...

    def answer(self, view: RoundView, executed: np.ndarray) -> dict | None: ...


def common_mind_level(explained_counts: np.ndarray) -> float:
    """o_t: how far each fluent's consequences have become common ground, averaged."""
    return float(np.mean(np.minimum(explained_counts / COMMON_MIND_ROUNDS, 1.0)))


def _more_or_fewer(amount: float, digits: int) -> str:
    """An explanation slot value such as "0.4 more" or "3 fewer"."""
    return f"{abs(amount):.{digits}f} {'more' if amount >= 0 else 'fewer'}"


def tile_text(state: GameState, tile: int | None) -> str:
    if tile is None:
        return "its position"
    row, col = divmod(int(tile), state.config.size)
    return f"({row}, {col})"


class ScoutTeam:
    """The robot scouts' mental state x^R = (b(s) via samples, thetabar, alpha over v)."""

    def __init__(self, group: str, settings: TeamSettings, n_scouts: int, seed: int):
        if group not in GROUPS:
            raise ValueError(f"unknown explanation format {group!r} (known: {GROUPS})")
        self.group = group
        self.settings = settings
        self.plans = joint_plans(n_scouts)
        self.theta = np.full(len(FLUENTS), 1.0 / len(FLUENTS))
        self.rng = np.random.default_rng(seed)
        self.explained = np.zeros(N_FLUENT_ATTRIBUTES)
        self.chooser = None
        if group != "proposal":
            forms = full_forms() if group == "explanation" else ritualized_forms()
            costs = [explanation_cost(a, TYPICAL_SLOTS) for a in forms]
            self.chooser = ExplanationChooser(
                settings.explainer, forms, costs, settings.cost_weight
            )

    def forecast(self, state: GameState) -> np.ndarray:
        """fbar(tau) of eq. 4.1 for every joint plan."""
        return monte_carlo_fluents(
            lambda: plan_fluents(
                state, sample_world(state, self.rng), self.plans, self.settings.horizon
            ),
            self.settings.n_samples,
        )

    def explain(self, state: GameState, fbar: np.ndarray, proposal: np.ndarray):
        """Algorithm 2: pick the attribute form (eq. 4.7) and fill one explanation per scout."""
        common_mind = common_mind_level(self.explained)
        index = self.chooser.choose(common_mind)
        attributes = self.chooser.candidates[index]
        _, inside, outside, _ = conditional_fluents(self.theta, fbar, self.plans)
        c = state.config
        seen = state.known
        texts = []
        for scout, subgoal in enumerate(proposal):
            gain = inside[scout, subgoal] - outside[scout, subgoal]
            rounds = gain[0] * c.max_rounds
            slots = {
                "scout": scout + 1,
                "target": tile_text(state, subgoal_target(state, scout, int(subgoal))),
                "time_verb": "saves" if rounds >= 0 else "costs",
                "time_rounds": f"{abs(rounds):.0f}",
                "devices": _more_or_fewer(gain[1] * c.n_devices, 1),
                "explored": _more_or_fewer(gain[2] * c.n_tiles, 0),
                "resources": _more_or_fewer(gain[3] * c.n_resources, 1),
                "seen_devices": int(((state.tiles == DEVICE) & seen).sum()),
                "seen_resources": int((((state.tiles == RESOURCE) | state.collected) & seen).sum()),
                "belief_text": ", ".join(
                    f"{name} {100 * w:.0f}%" for name, w in zip(FLUENTS, self.theta, strict=True)
                ),
            }
            texts.append(fill_explanation(SUBGOALS[subgoal], attributes, slots))
        return index, attributes, texts

    def act(self, fbar: np.ndarray, proposal, feedback) -> np.ndarray:
        """The best plan under thetabar among those the feedback allows (pi of algorithm 1)."""
        p = plan_probabilities(self.theta, fbar, self.settings.tom.beta1)
        if proposal is not None:
            allowed = np.all(
                np.where(np.asarray(feedback) == 1, self.plans == proposal, self.plans != proposal),
                axis=1,
            )
            p = np.where(allowed, p, -1.0)
        return self.plans[int(np.argmax(p))]


def play_game(
    commander: Commander,
    group: str,
    theta_star,
    map_seed: int,
    team_seed: int,
    participant: str = "p0",
    question: str | None = None,
    config: GameConfig | None = None,
    settings: TeamSettings | None = None,
    synthetic: bool = True,
    on_round=None,
    include_forecast: bool = False,
) -> list[dict]:
    """Play one game to the end; returns one record per round (``ROUND_KEYS``).

    ``on_round(record, state)`` is called after every round (the play command prints there).
    ``include_forecast`` adds the round's fbar (P, 4) as "forecast", which the NUTS posterior
    over theta needs.
    """
    config = config or GameConfig()
    settings = settings or TeamSettings()
    if question is not None and question not in QUESTIONS:
        raise ValueError(f"unknown question type {question!r} (known: {QUESTIONS})")
    theta_star = np.asarray(theta_star, dtype=float)
    state = new_game(config, map_seed)
    team = ScoutTeam(group, settings, config.n_scouts, team_seed)
    records = []
    t = 0
    while not state.done:
        t += 1
        fbar = team.forecast(state)
        before = team.theta.copy()
        best, _ = choose_proposal(team.theta, fbar, team.plans, t, settings.tom)
        proposal = None if best is None else team.plans[best]
        view = RoundView(
            state,
            t,
            group,
            team.plans,
            fbar,
            before,
            proposal,
            None,
            None,
            common_mind_level(team.explained),
            team.explained.copy(),
        )
        feedback = satisfaction = index = None
        if proposal is not None:
            if team.chooser is not None:
                index, view.attributes, view.explanations = team.explain(state, fbar, proposal)
            feedback = [int(b) for b in commander.feedback(view)]
            view.feedback = feedback
            team.theta = belief_update(
                team.theta, fbar, team.plans, proposal, feedback, t, settings.tom
            )
            if team.chooser is not None:
                satisfaction = int(commander.satisfaction(view))
                team.chooser.observe(index, satisfaction, view.common_mind)
                team.explained += view.attributes[:N_FLUENT_ATTRIBUTES]
        executed = team.act(fbar, proposal, feedback)
        execute_round(state, executed)
        view.theta_bar = team.theta.copy()
        answer = commander.answer(view, executed) if question else None
        record = {
            "participant": participant,
            "group": group,
            "question": question,
            "round": t,
            "theta_star": theta_star.tolist(),
            "theta_bar_before": before.tolist(),
            "theta_bar": team.theta.tolist(),
            "proposal": None if proposal is None else [SUBGOALS[g] for g in proposal],
            "explanation": view.explanations,
            "attributes": None
            if view.attributes is None
            else [a for a, used in zip(ATTRIBUTES, view.attributes, strict=True) if used],
            "common_mind": view.common_mind,
            "feedback": feedback,
            "satisfaction": satisfaction,
            "executed": [SUBGOALS[g] for g in executed],
            "answer": answer,
            "fluents": state.fluents().tolist(),
            "score": state.score(theta_star),
            "done": state.done,
            "synthetic": synthetic,
        }
        if include_forecast:
            record["forecast"] = np.round(fbar, 6).tolist()
        records.append(record)
        if on_round is not None:
            on_round(record, state)
    return records
