"""SYNTHETIC commanders and participants for chapter 4 (no human data: labelled synthetic).

A ``SyntheticCommander`` holds the true value function theta* and judges each proposal with
the Boltzmann plan model (eq. 4.2-4.3) over its own view of the plans' fluents. Two kinds of
view (``COMMANDERS``):

- "noisy" (the original): the scouts' forecast plus Gaussian noise whose sd is set per what a
  format shows (``PerceptionNoise``): small on a fluent the explanation states, large on one it
  must guess, the guess shrinking each time earlier explanations covered that fluent.
- "bayesian": an observer with its own beliefs (``BayesianPerception``). Its prior over every
  plan's fluents comes from its own mental simulation of the map it has been shown (world
  samples drawn from the revealed tiles, plus a calibrated simulation error); each fluent
  clause of an explanation (``Explanation.stated``: the amount and the precision it is stated
  with; a clause of zero, which the words leave out, read as "about none") enters
  as a linear observation of the plans' fluents (``clause_weights``) with the precision its
  wording carries (the rounding of its last printed digit). Its posterior
  (``linear_gaussian_posterior``, Gaussian conjugate) and its uncertainty follow from what it
  was shown; no noise is set per format. It accepts a proposal with its posterior-expected
  p(tau_i; theta*).

"cooperative" is the level-2 teacher of eq. 4.5 with the noisy view. The satisfaction score
comes from a hidden utility state that follows the HMM of ``howwhy.models.explanation`` with
``SYNTHETIC_UTILITY`` parameters. As a study participant it also answers the study's question:
its estimate of the scouts' value function, or each scout's next sub-goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from howwhy.inference.tom import (
    all_feedbacks,
    clause_weights,
    conditional_fluents,
    linear_gaussian_draws,
    linear_gaussian_posterior,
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
from howwhy.sims.scout.forecast import plan_fluents, sample_world
from howwhy.sims.scout.names import FLUENTS, SUBGOALS
from howwhy.studies.scout.game import RoundView, TeamSettings
from howwhy.studies.scout.names import COMMANDER_ALIASES, COMMANDERS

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

    @classmethod
    def with_ratio(cls, ratio: float) -> PerceptionNoise:
        """The default stated noise with ``guess = ratio * explained`` (the noise sweep)."""
        if not ratio > 0:
            raise ValueError(f"noise ratio must be positive, got {ratio!r}")
        explained = cls().explained
        return cls(guess=ratio * explained, explained=explained)


@dataclass(frozen=True)
class BayesianPerception:
    """The Bayesian commander's constants (every one a choice, in fluent units).

    ``mental_samples`` world samples from the revealed tiles feed its own forward simulation
    (the scouts' simulator, eq. 4.1, at the scouts' horizon); ``mental_sd`` is the sd of its
    simulation error per plan and fluent, drawn afresh each round and included in its prior
    variance (so the prior is calibrated), the same size as the noisy commander's guess.
    A stated number read as "about x" with last digit d is taken as x +- d/2 uniformly, sd
    ``hedge`` * d / sqrt(12) after conversion to fluent units (d = 1 round of 60, 0.1 device of
    8, 1 tile of 400, 0.1 resource of 8). ``draws`` posterior draws average its accept
    probabilities.
    """

    mental_samples: int = 2
    mental_sd: float = 0.05
    hedge: float = 1.0
    draws: int = 16

    def __post_init__(self):
        if self.mental_samples < 1 or self.draws < 1:
            raise ValueError(
                f"BayesianPerception: mental_samples and draws must be at least 1, got"
                f" {self.mental_samples} and {self.draws}"
            )
        if not (self.mental_sd > 0 and self.hedge > 0):
            raise ValueError(
                f"BayesianPerception: mental_sd and hedge must be positive, got"
                f" {self.mental_sd} and {self.hedge}"
            )


def fluent_units(config) -> np.ndarray:
    """Clause units per fluent: a stated amount / unit is a change of that fluent."""
    return np.array(
        [config.max_rounds, config.n_devices, config.n_tiles, config.n_resources], dtype=float
    )


def fluent_posterior(prior_mean, prior_variance, weights, stated, resolution, hedge=1.0):
    """The Bayesian commander's posterior over the plans' fluents, per fluent (Gaussian).

    ``prior_mean``, ``prior_variance`` (P, F); ``weights`` (K, P) the clause map of each
    scout's proposal; ``stated`` (K, F) the clauses' amounts in fluent units, NaN where the
    explanation did not state that fluent; ``resolution`` (K, F) the wording's last digit in
    fluent units. Returns the posterior mean (P, F), the posterior variance (P, F) and, per
    fluent, the observations used (a list of (weights, values, noise variances)).
    """
    mean = np.array(prior_mean, dtype=float)
    variance = np.array(prior_variance, dtype=float)
    used = []
    for f in range(mean.shape[1]):
        rows = ~np.isnan(stated[:, f])
        noise = (hedge * resolution[rows, f]) ** 2 / 12.0
        observation = (weights[rows], stated[rows, f], noise)
        m, cov = linear_gaussian_posterior(mean[:, f], variance[:, f], *observation)
        used.append(observation)
        mean[:, f], variance[:, f] = m, np.diag(cov)
    return mean, variance, used


class SyntheticCommander:
    """A SYNTHETIC commander / participant with value function ``theta_star``."""

    def __init__(
        self,
        theta_star,
        seed: int,
        kind: str = "noisy",
        noise: PerceptionNoise | None = None,
        perception: BayesianPerception | None = None,
        utility: UtilityHMM = SYNTHETIC_UTILITY,
        settings: TeamSettings | None = None,
        question: str | None = None,
    ):
        kind = COMMANDER_ALIASES.get(kind, kind)
        if kind not in COMMANDERS:
            raise ValueError(f"unknown commander kind {kind!r} (known: {', '.join(COMMANDERS)})")
        self.theta_star = np.asarray(theta_star, dtype=float)
        self.kind = kind
        self.question = question
        self.noise = noise or PerceptionNoise()
        self.perception = perception or BayesianPerception()
        self._posterior_round = None  # the round whose posterior is cached below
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
        """The commander's view of every plan's fluents: the forecast plus perception noise
        (noisy), or its posterior mean (bayesian)."""
        if self.kind == "bayesian":
            return self.posterior(view)[0]
        return view.fbar + self.rng.normal(size=view.fbar.shape) * self._sigma(view)

    def posterior(self, view: RoundView):
        """The Bayesian commander's (mean, variance) over the plans' fluents this round.

        Prior from its own mental simulation of the map it sees (``BayesianPerception``), then
        each stated clause as a linear observation (``fluent_posterior``); cached per round.
        """
        if self._posterior_round == view.round:
            return self._posterior
        setting = self.perception
        state = view.state
        horizon = self.settings.horizon_rounds(state)
        mental = np.stack(
            [
                plan_fluents(state, sample_world(state, self.rng), view.plans, horizon)
                for _ in range(setting.mental_samples)
            ]
        )
        spread = mental.var(0, ddof=1) if len(mental) > 1 else np.zeros(mental.shape[1:])
        prior_variance = setting.mental_sd**2 + spread / len(mental)
        prior_mean = mental.mean(0) + self.rng.normal(size=mental.shape[1:]) * setting.mental_sd
        mean, variance = prior_mean, prior_variance
        self._observations = None
        if view.explanations is not None and view.proposal is not None:
            stated, resolution = self._read(view)
            # the clauses average plans by the scouts' plan probabilities: the commander
            # evaluates them at its prior mean and its estimate of thetabar (one linearisation)
            theta = self._believed_theta(view)
            weights = clause_weights(theta, prior_mean, view.plans, view.proposal)
            mean, variance, self._observations = fluent_posterior(
                prior_mean, prior_variance, weights, stated, resolution, setting.hedge
            )
        self._prior = (prior_mean, prior_variance)
        self._posterior_round = view.round
        self._posterior = (mean, variance)
        return self._posterior

    def _read(self, view: RoundView):
        """(stated, resolution), (K, F) in fluent units, from the explanations' clauses."""
        units = fluent_units(view.state.config)
        k = len(view.proposal)
        stated = np.full((k, len(FLUENTS)), np.nan)
        resolution = np.ones((k, len(FLUENTS)))
        for scout, explanation in enumerate(view.explanations):
            for name, (amount, digit) in explanation.stated().items():
                f = FLUENTS.index(name)
                stated[scout, f] = amount / units[f]
                resolution[scout, f] = digit / units[f]
        return stated, resolution

    def _believed_theta(self, view: RoundView) -> np.ndarray:
        """The scouts' thetabar as this commander knows it: stated, or its own estimate."""
        shown = view.attributes is not None and view.attributes[ATTRIBUTES.index("belief")] > 0
        return np.asarray(view.theta_bar) if shown else self.estimate

    def _bayesian_accept(self, view: RoundView) -> np.ndarray:
        """E over the posterior of p(tau_i; theta*) (eq. 4.3) per scout."""
        self.posterior(view)
        prior_mean, prior_variance = self._prior
        draws = np.empty((self.perception.draws, *prior_mean.shape))
        for f in range(prior_mean.shape[1]):
            if self._observations is None:
                observation = (np.zeros((0, prior_mean.shape[0])), np.zeros(0), np.zeros(0))
            else:
                observation = self._observations[f]
            draws[:, :, f] = linear_gaussian_draws(
                prior_mean[:, f],
                prior_variance[:, f],
                *observation,
                self.rng,
                self.perception.draws,
            )
        member = view.plans == view.proposal[None, :]
        accept = [
            plan_probabilities(self.theta_star, d, self.settings.tom.beta1) @ member for d in draws
        ]
        return np.mean(accept, axis=0)

    def feedback(self, view: RoundView) -> list[int]:
        if self.kind == "bayesian":
            accept = self._bayesian_accept(view)
            return (self.rng.random(len(accept)) < accept).astype(int).tolist()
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
