"""One game of chapter 4 (algorithm 1): the scout team's round loop, round by round.

A round: observe (the map as seen), plan (fbar by Monte Carlo over state samples, eq. 4.1),
propose by expected belief change (section 4.2.2.3), explain (algorithm 2, eq. 4.7, only for
the explanation formats), receive accept/reject per scout, update thetabar (eq. 4.4 / 4.6, or
the exact posterior with ``TeamSettings.update = "posterior"``), act on the best plan
consistent with the feedback, transition. Every round becomes one JSON record (``ROUND_KEYS``,
plus the optional "source" and "forecast"); `howwhy scout play`, the study and the study
server write the same records and ``howwhy.studies.scout.analysis`` reads them.

The round-by-round driver ``ScoutGame`` is what a commander outside this process (a person in
the browser, through the study server) plays against; ``play_game`` drives the same class with
a commander object, so a server game runs algorithm 1 exactly as the simulated study does::

    game = ScoutGame("explanation", theta_star, map_seed, team_seed, participant="p7",
                     question="value", source="human")
    while not game.finished:
        payload = game.round_json()   # {"round", "map", "proposals", "ask", "finished"}
        record = game.apply({"accept": [True, False, True], "rating": 4,
                             "answer": [0.1, 0.4, 0.1, 0.4]})   # one ROUND_KEYS record
    again = ScoutGame.replay(game.feedback_log(), "explanation", theta_star, map_seed,
                             team_seed, participant="p7", question="value", source="human")
    assert again.records == game.records      # the state is rebuilt exactly from the log

- ``round_json()``: ``"map"`` is the map as the commander sees it (``map_json``: size, tiles
  row-major with -1 unknown / 0 free / 1 obstacle / 2 device / 3 resource, ``legend``, scout
  positions and base/destination as [row, col], investigated devices and collected resources as
  [row, col] lists); ``"proposals"`` one ``{"scout", "plan", "explanation", "heading",
  "target"}`` per scout (plan a sub-goal name, explanation the format's text (``render`` of
  the structured ``Explanation``) or null, heading what the map shows where the scout would go
  and target that square as [row, col], which the page marks with the scout's number, or null
  for the destination or the area around the scout itself), or an empty list in a round where
  the scouts propose nothing; ``"ask"`` what the round asks (``asks()``): "rating" (the
  explanation-satisfaction score 1-5, explanation formats only), "value" (the participant's
  estimate of the scouts' value function, 4 non-negative numbers summing to 1 within
  ``VALUE_SUM_TOLERANCE``) or "behavior"
  (one predicted next sub-goal per scout: destination, device, frontier or resource).
- ``apply(feedback)``: ``{"accept": [K bools] (null or [] when nothing is proposed),
  "rating": 1-5 or null, "answer": the value list, the behaviour list, a record's answer
  object, or null}``. A bad value raises ValueError naming the key; nothing changes then.
  Returns the round's record (``ROUND_KEYS``).
- ``feedback_log()`` / ``replay(log, ...)``: the feedback of every round so far, and a new
  game rebuilt from it with the same arguments (the driver is deterministic given its seeds).
- The stages ``view()``, ``give_feedback``, ``rate``, ``act``, ``close_round`` are what
  ``apply`` runs in this order; ``play_game`` calls them with a commander in between.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from howwhy.inference.hmm import ExplanationChooser
from howwhy.inference.tom import (
    GridPosterior,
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
    Explanation,
    FluentClause,
    Proposal,
    UtilityHMM,
    explanation_cost,
    full_forms,
    render,
    ritualized_forms,
)
from howwhy.sims.scout import GameConfig, GameState, execute_round, new_game
from howwhy.sims.scout.forecast import HORIZON_ROUNDS, joint_plans, plan_fluents, sample_world
from howwhy.sims.scout.names import (
    DEVICE,
    FLUENTS,
    OBSTACLE,
    RESOURCE,
    SUBGOALS,
    UNKNOWN,
)
from howwhy.sims.scout.paths import subgoal_target
from howwhy.studies.scout.names import GROUPS, QUESTIONS, SOURCES, UPDATES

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
# A value answer's sum may be off 1 by this much (percentages rounded to whole numbers).
VALUE_SUM_TOLERANCE = 0.01
# The behaviour question's answer names, as the browser offers them; "frontier" is the
# sub-goal ``SUBGOALS`` calls "explore".
ANSWER_SUBGOALS = {
    "destination": "destination",
    "device": "device",
    "frontier": "explore",
    "explore": "explore",
    "resource": "resource",
}


@dataclass(frozen=True)
class TeamSettings:
    """The scouts' constants, identical in every group.

    Attributes
    ----------
    n_samples : int
        N_S, the state samples of the forward simulation.
    horizon : int or "end"
        Rounds of the forward simulation of eq. 4.1, or "end" for a receding horizon to the
        game's end (every plan followed until a scout reaches the destination or the round
        limit; the dissertation's f(tau, s) is the fluent "when the game terminates").
    tom : ToMConfig
        The theory-of-mind update's constants.
    cost_weight : float
        The explanation cost weight lambda_c of eq. 4.7.
    explainer : UtilityHMM
        The explainer's HMM.
    update : str
        "gradient" (the projected-gradient BU of eq. 4.4 / 4.6) or "posterior" (the exact
        posterior over theta from all feedback so far, ``GridPosterior`` with
        ``posterior_resolution``).
    posterior_resolution : int
        The grid resolution of the exact posterior.

    Raises
    ------
    ValueError
        When ``horizon`` or ``update`` is invalid.
    """

    n_samples: int = 4
    horizon: int | str = HORIZON_ROUNDS
    tom: ToMConfig = field(default_factory=ToMConfig)
    cost_weight: float = 0.02
    explainer: UtilityHMM = DEFAULT_EXPLAINER
    update: str = "gradient"
    posterior_resolution: int = 30

    def __post_init__(self):
        """Refuse an invalid horizon or update (see the class's Raises)."""
        if self.horizon != "end" and not (
            isinstance(self.horizon, int)
            and not isinstance(self.horizon, bool)
            and self.horizon >= 1
        ):
            raise ValueError(
                f"TeamSettings.horizon must be a positive number of rounds or 'end', got"
                f" {self.horizon!r}"
            )
        if self.update not in UPDATES:
            raise ValueError(
                f"TeamSettings.update must be one of {', '.join(UPDATES)}, got {self.update!r}"
            )

    def horizon_rounds(self, state: GameState) -> int:
        """Return the forward simulation's rounds from ``state`` (eq. 4.1).

        Parameters
        ----------
        state : GameState
            The game now.

        Returns
        -------
        int
            ``horizon``, or the rounds left (at least 1) for "end".
        """
        if self.horizon == "end":
            return max(state.config.max_rounds - state.round, 1)
        return int(self.horizon)


@dataclass
class RoundView:
    """What one round puts in front of the commander (and what a synthetic one may use).

    Attributes
    ----------
    state : GameState
        The game.
    round : int
        The round, 1-based.
    group : str
        The explanation format.
    plans : numpy.ndarray
        The joint plans, one sub-goal index per scout each.
    fbar : numpy.ndarray
        The scouts' forecast, (P, 4); a synthetic commander sees it with noise.
    theta_bar : numpy.ndarray
        The scouts' belief thetabar.
    proposal : numpy.ndarray or None
        The proposed sub-goal index per scout; None: nothing proposed.
    explanations : list of Explanation or None
        Structured; ``render`` gives the words shown.
    attributes : numpy.ndarray or None
        The explanations' attribute vector a^E.
    common_mind : float
        o_t.
    explained_counts : numpy.ndarray
        The rounds each fluent attribute was explained so far.
    feedback : list of int or None
        The commander's accept (1) / reject (0) per scout, once given.
    places : list of Proposal or None
        Where each proposal leads on the map, every format.
    """

    state: GameState
    round: int
    group: str
    plans: np.ndarray
    fbar: np.ndarray  # the scouts' forecast, (P, 4); a synthetic commander sees it with noise
    theta_bar: np.ndarray
    proposal: np.ndarray | None  # sub-goal index per scout
    explanations: list[Explanation] | None  # structured; ``render`` gives the words shown
    attributes: np.ndarray | None
    common_mind: float
    explained_counts: np.ndarray  # rounds each fluent attribute was explained so far
    feedback: list[int] | None = None
    places: list[Proposal] | None = None  # where each proposal leads on the map, every format


class Commander(Protocol):
    """A commander: gives feedback and, in explanation groups, a satisfaction score."""

    def feedback(self, view: RoundView) -> list[int]:
        """Accept (1) or reject (0) each scout's proposal.

        Parameters
        ----------
        view : RoundView
            The round.

        Returns
        -------
        list of int
            One 0/1 per scout.
        """
        ...

    def satisfaction(self, view: RoundView) -> int:
        """Score the round's explanations.

        Parameters
        ----------
        view : RoundView
            The round.

        Returns
        -------
        int
            The satisfaction score ss, 1-5.
        """
        ...

    def answer(self, view: RoundView, executed: np.ndarray) -> dict | None:
        """Answer the round's question.

        Parameters
        ----------
        view : RoundView
            The round.
        executed : numpy.ndarray
            The sub-goals the scouts executed.

        Returns
        -------
        dict or None
            The answer (as ``ScoutGame.close_round`` takes it).
        """
        ...


def common_mind_level(explained_counts: np.ndarray) -> float:
    """Return o_t: how far each fluent's consequences have become common ground, averaged.

    Parameters
    ----------
    explained_counts : numpy.ndarray
        The rounds each fluent attribute was explained so far.

    Returns
    -------
    float
        o_t in [0, 1].
    """
    return float(np.mean(np.minimum(explained_counts / COMMON_MIND_ROUNDS, 1.0)))


# Decimals each fluent clause states its amount with (rounds, devices, tiles, resources).
CLAUSE_DECIMALS = {"time": 0, "devices": 1, "explored": 0, "resources": 1}


def proposal_places(state: GameState, proposal) -> list[Proposal]:
    """Place each scout's proposal as the commander's map shows it.

    Parameters
    ----------
    state : GameState
        The game now.
    proposal : array_like of int
        The proposed sub-goal index per scout.

    Returns
    -------
    list of Proposal
        Per scout, the target square it heads for under its sub-goal (``subgoal_target``)
        and what the map shows there.
    """
    view = state.observed_tiles()
    size, destination = state.config.size, state.config.destination
    places = []
    for scout, subgoal in enumerate(proposal):
        name = SUBGOALS[int(subgoal)]
        tile = subgoal_target(state, scout, int(subgoal))
        if (tile is None and name == "destination") or tile == destination:
            heading, target = "destination", None
        else:
            kind = None if tile is None else view[tile]
            wanted = {"device": DEVICE, "resource": RESOURCE}.get(name)
            heading = name if wanted is not None and kind == wanted else "frontier"
            target = None if tile is None else divmod(int(tile), size)
        places.append(Proposal(scout + 1, name, heading, target))
    return places


def explain_proposals(
    state: GameState, theta, fbar, plans, places: list[Proposal], attributes
) -> list[Explanation]:
    """Fill algorithm 2: one explanation per scout with the clauses ``attributes`` select.

    The fluent clauses state each scout's gain (its sub-goal's expected fluents against the
    other sub-goals', eq. 4.4's conditional fluents under thetabar) in the clause units; the
    observation counts the devices and resources the scouts have seen; the belief is thetabar.

    Parameters
    ----------
    state : GameState
        The game now.
    theta : array_like
        thetabar.
    fbar : numpy.ndarray
        The forecast, (P, 4).
    plans : numpy.ndarray
        The joint plans.
    places : list of Proposal
        Each scout's proposal (``proposal_places``).
    attributes : array_like
        a^E: which slots to fill.

    Returns
    -------
    list of Explanation
        One per scout.
    """
    used = dict(zip(ATTRIBUTES, np.asarray(attributes) > 0, strict=True))
    _, inside, outside, _ = conditional_fluents(theta, fbar, plans)
    c = state.config
    units = (c.max_rounds, c.n_devices, c.n_tiles, c.n_resources)
    seen = state.known
    observation = None
    if used["observation"]:
        observation = (
            int(((state.tiles == DEVICE) & seen).sum()),
            int((((state.tiles == RESOURCE) | state.collected) & seen).sum()),
        )
    belief = tuple(float(w) for w in theta) if used["belief"] else None
    out = []
    for place in places:
        scout, subgoal = place.scout - 1, SUBGOALS.index(place.subgoal)
        gain = inside[scout, subgoal] - outside[scout, subgoal]
        clauses = tuple(
            FluentClause(name, gain[f] * units[f], CLAUSE_DECIMALS[name])
            for f, name in enumerate(FLUENTS)
            if used[name]
        )
        out.append(Explanation(place, clauses, observation, belief))
    return out


class ScoutTeam:
    """The robot scouts' mental state x^R = (b(s) via samples, thetabar, alpha over v).

    Parameters
    ----------
    group : str
        The explanation format, one of ``GROUPS``.
    settings : TeamSettings
        The scouts' constants.
    n_scouts : int
        The number of scouts.
    seed : int
        The seed of the state samples.

    Raises
    ------
    ValueError
        When ``group`` is unknown.
    """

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
        self.posterior = None
        if settings.update == "posterior":
            self.posterior = GridPosterior(
                len(FLUENTS), settings.posterior_resolution, settings.tom.beta1
            )
            self.theta = self.posterior.mean()
        if group != "proposal":
            forms = full_forms() if group == "explanation" else ritualized_forms()
            costs = [explanation_cost(a) for a in forms]
            self.chooser = ExplanationChooser(
                settings.explainer, forms, costs, settings.cost_weight
            )

    def forecast(self, state: GameState) -> np.ndarray:
        """Forecast fbar(tau) of eq. 4.1 for every joint plan.

        Parameters
        ----------
        state : GameState
            The game now.

        Returns
        -------
        numpy.ndarray
            fbar, (P, 4).
        """
        return monte_carlo_fluents(
            lambda: plan_fluents(
                state,
                sample_world(state, self.rng),
                self.plans,
                self.settings.horizon_rounds(state),
            ),
            self.settings.n_samples,
        )

    def propose(self, fbar: np.ndarray, t: int) -> np.ndarray | None:
        """Choose the joint plan to propose (section 4.2.2.3).

        Parameters
        ----------
        fbar : numpy.ndarray
            The forecast, (P, 4).
        t : int
            The round.

        Returns
        -------
        numpy.ndarray or None
            The plan, or None when no plan's expected belief change passes the threshold.
        """
        if self.posterior is None:
            best, _ = choose_proposal(self.theta, fbar, self.plans, t, self.settings.tom)
        else:
            delta = self.posterior.expected_change(fbar, self.plans)
            best = int(np.argmax(delta))
            best = best if delta[best] > self.settings.tom.threshold else None
        return None if best is None else self.plans[best]

    def update(self, fbar: np.ndarray, proposal, feedback, t: int) -> None:
        """Update thetabar after the commander's feedback (BU: eq. 4.4 / 4.6, or the posterior).

        Parameters
        ----------
        fbar : numpy.ndarray
            The forecast, (P, 4).
        proposal : numpy.ndarray
            The proposed plan.
        feedback : list of int
            Accept (1) / reject (0) per scout.
        t : int
            The round.
        """
        if self.posterior is None:
            self.theta = belief_update(
                self.theta, fbar, self.plans, proposal, feedback, t, self.settings.tom
            )
        else:
            self.posterior.observe(fbar, self.plans, proposal, feedback)
            self.theta = self.posterior.mean()

    def explain(self, state: GameState, fbar: np.ndarray, places: list[Proposal]):
        """Pick the attribute form (eq. 4.7) and fill one explanation per scout (algorithm 2).

        Parameters
        ----------
        state : GameState
            The game now.
        fbar : numpy.ndarray
            The forecast, (P, 4).
        places : list of Proposal
            Each scout's proposal.

        Returns
        -------
        index : int
            The chosen candidate form.
        attributes : numpy.ndarray
            Its attribute vector a^E.
        explanations : list of Explanation
            One per scout.
        """
        if self.chooser is None:
            raise ValueError(f"the {self.group!r} format gives no explanations")
        index = self.chooser.choose(common_mind_level(self.explained))
        attributes = self.chooser.candidates[index]
        explanations = explain_proposals(state, self.theta, fbar, self.plans, places, attributes)
        return index, attributes, explanations

    def act(self, fbar: np.ndarray, proposal, feedback) -> np.ndarray:
        """Choose the best plan under thetabar among those the feedback allows (pi of algorithm 1).

        Parameters
        ----------
        fbar : numpy.ndarray
            The forecast, (P, 4).
        proposal : numpy.ndarray or None
            The proposed plan.
        feedback : list of int or None
            Accept (1) / reject (0) per scout.

        Returns
        -------
        numpy.ndarray
            The plan: a sub-goal index per scout.
        """
        p = plan_probabilities(self.theta, fbar, self.settings.tom.beta1)
        if proposal is not None:
            allowed = np.all(
                np.where(np.asarray(feedback) == 1, self.plans == proposal, self.plans != proposal),
                axis=1,
            )
            p = np.where(allowed, p, -1.0)
        return self.plans[int(np.argmax(p))]


def map_json(state: GameState) -> dict:
    """Return the map as the commander sees it (the scouts' revealed tiles), JSON-able.

    Parameters
    ----------
    state : GameState
        The game now.

    Returns
    -------
    dict
        ``size``, ``tiles`` (row-major, -1 unknown), ``legend``, ``scouts``, ``base``,
        ``destination``, ``investigated``, ``collected``, ``round`` and ``max_rounds``.
    """
    size = state.config.size

    def cells(mask) -> list[list[int]]:
        return [list(divmod(int(t), size)) for t in np.flatnonzero(mask)]

    return {
        "size": size,
        "tiles": state.observed_tiles().reshape(size, size).tolist(),
        "legend": {
            "unknown": UNKNOWN,
            "free": 0,
            "obstacle": OBSTACLE,
            "device": DEVICE,
            "resource": RESOURCE,
        },
        "scouts": [list(divmod(int(p), size)) for p in state.positions],
        "base": list(divmod(state.config.base, size)),
        "destination": list(divmod(state.config.destination, size)),
        "investigated": cells(state.investigated),
        "collected": cells(state.collected),
        "round": state.round,
        "max_rounds": state.config.max_rounds,
    }


class ScoutGame:
    """One game of algorithm 1 played round by round (see the module docstring for the API).

    The scouts' side (forecast, proposal, explanation, belief update, action) runs here; the
    commander's side comes in through ``give_feedback`` / ``rate`` / ``close_round`` or
    ``apply``. Deterministic given ``map_seed`` and ``team_seed``.

    Parameters
    ----------
    group : str
        The explanation format, one of ``GROUPS``.
    theta_star : array_like
        The commander's true values theta*, for the score.
    map_seed : int
        The seed of the map.
    team_seed : int
        The seed of the scouts' state samples.
    participant : str
        The commander's id, in the records.
    question : str, optional
        The question each round asks (one of ``QUESTIONS``); None: none.
    config : GameConfig, optional
        The game's configuration; None: the default.
    settings : TeamSettings, optional
        The scouts' constants; None: the default.
    synthetic : bool
        The records' "synthetic" flag.
    source : str
        The records' "source" key, one of ``SOURCES``.
    include_forecast : bool
        Add each round's fbar to its record as "forecast".

    Raises
    ------
    ValueError
        When ``group``, ``question`` or ``source`` is unknown.
    """

    def __init__(
        self,
        group: str,
        theta_star,
        map_seed: int,
        team_seed: int,
        participant: str = "p0",
        question: str | None = None,
        config: GameConfig | None = None,
        settings: TeamSettings | None = None,
        synthetic: bool = False,
        source: str = "human",
        include_forecast: bool = False,
    ):
        if question is not None and question not in QUESTIONS:
            raise ValueError(f"unknown question type {question!r} (known: {QUESTIONS})")
        if source not in SOURCES:
            raise ValueError(f"unknown record source {source!r} (known: {SOURCES})")
        self.config = config or GameConfig()
        self.settings = settings or TeamSettings()
        self.group = group
        self.question = question
        self.participant = participant
        self.synthetic = synthetic
        self.source = source
        self.include_forecast = include_forecast
        self.theta_star = np.asarray(theta_star, dtype=float)
        self.state = new_game(self.config, map_seed)
        self.team = ScoutTeam(group, self.settings, self.config.n_scouts, team_seed)
        self.records: list[dict] = []
        self._log: list[dict] = []
        # the open round's stages fill these in order (feedback, rating, act; see _expect)
        self._view: RoundView | None = None
        self._index: int | None = None
        self._satisfaction: int | None = None
        self._executed: np.ndarray | None = None
        self._open_round()

    @property
    def finished(self) -> bool:
        """Whether the game is over."""
        return self.state.done

    @property
    def round(self) -> int:
        """The round now waiting for the commander (1-based)."""
        return len(self.records) + 1

    def _open_round(self) -> None:
        """Observe, forecast, propose and explain: the round as the commander will see it."""
        self._stage = "feedback"
        self._view = self._index = self._satisfaction = self._executed = None
        if self.state.done:
            return
        t = self.round
        team = self.team
        fbar = team.forecast(self.state)
        self._before = team.theta.copy()
        proposal = team.propose(fbar, t)
        view = RoundView(
            self.state,
            t,
            self.group,
            team.plans,
            fbar,
            self._before,
            proposal,
            None,
            None,
            common_mind_level(team.explained),
            team.explained.copy(),
        )
        if proposal is not None:
            view.places = places = proposal_places(self.state, proposal)
            if team.chooser is not None:
                self._index, view.attributes, view.explanations = team.explain(
                    self.state, fbar, places
                )
        self._view = view

    def view(self) -> RoundView:
        """Return the current round's ``RoundView``.

        Returns
        -------
        RoundView
            The round waiting for the commander.

        Raises
        ------
        ValueError
            Once the game is over.
        """
        if self._view is None:
            raise ValueError(f"participant {self.participant}: the game is over")
        return self._view

    def asks(self) -> list[str]:
        """List what the current round asks of the commander besides accept/reject.

        Returns
        -------
        list of str
            "rating" when explanations are shown, and the question if any.
        """
        view = self.view()
        ask = []
        if view.proposal is not None and self.team.chooser is not None:
            ask.append("rating")
        if self.question is not None:
            ask.append(self.question)
        return ask

    def round_json(self) -> dict:
        """Return the current round for a browser.

        Returns
        -------
        dict
            ``{"round", "map", "proposals", "ask", "finished"}`` (module docstring); once the
            game is over only ``round`` (the rounds played) and ``finished``.
        """
        if self.finished:
            return {"round": len(self.records), "finished": True}
        view = self.view()
        proposals = []
        if view.places is not None:  # places are set whenever something is proposed
            texts = self.explanation_texts()
            proposals = [
                {
                    "scout": place.scout,
                    "plan": place.subgoal,
                    "explanation": None if texts is None else texts[scout],
                    "heading": place.heading,
                    "target": None if place.target is None else list(place.target),
                }
                for scout, place in enumerate(view.places)
            ]
        return {
            "round": view.round,
            "map": map_json(self.state),
            "proposals": proposals,
            "ask": self.asks(),
            "finished": False,
        }

    def explanation_texts(self) -> list[str] | None:
        """Word the current round's explanations as the commander reads them (``render``).

        Returns
        -------
        list of str or None
            One text per scout; None when the round shows none.
        """
        view = self.view()
        return None if view.explanations is None else [render(e) for e in view.explanations]

    def _expect(self, stage: str) -> RoundView:
        view = self.view()
        if self._stage != stage:
            raise ValueError(
                f"participant {self.participant} round {view.round}: {stage} comes after"
                f" {self._stage} (order: feedback, rating, act, answer)"
            )
        return view

    def give_feedback(self, accept) -> None:
        """Take the commander's accept/reject per scout, then update the belief (eq. 4.4 / 4.6).

        Parameters
        ----------
        accept : list of bool or int, or None
            Accept/reject per scout; None (or []) when nothing was proposed.

        Raises
        ------
        ValueError
            When the round is not waiting for feedback or ``accept`` does not fit it.
        """
        view = self._expect("feedback")
        if view.proposal is None:
            if accept not in (None, []):
                raise ValueError(
                    f"round {view.round}: accept must be null, nothing was proposed, got {accept!r}"
                )
            feedback = None
        else:
            feedback = _check_accept(accept, len(view.proposal), view.round)
            view.feedback = feedback
            self.team.update(view.fbar, view.proposal, feedback, view.round)
        self._stage = "rating" if "rating" in self.asks() else "act"

    def rate(self, score) -> None:
        """Fold the explanation-satisfaction score ss into alpha (eq. 4.10).

        Parameters
        ----------
        score : int
            ss, a whole number 1-5.

        Raises
        ------
        ValueError
            When the round is not waiting for a rating or ``score`` is not 1-5.
        """
        view = self._expect("rating")
        if isinstance(score, bool) or score not in (1, 2, 3, 4, 5):
            raise ValueError(
                f"round {view.round}: rating must be a whole number 1-5, got {score!r}"
            )
        score = int(score)
        chooser = self.team.chooser
        # a rating is asked only of the explanation formats, whose rounds chose a form
        assert chooser is not None and self._index is not None and view.attributes is not None
        chooser.observe(self._index, score, view.common_mind)
        self.team.explained += view.attributes[:N_FLUENT_ATTRIBUTES]
        self._satisfaction = score
        self._stage = "act"

    def act(self) -> np.ndarray:
        """Act (pi of algorithm 1) and make the transition: the scouts move.

        Returns
        -------
        numpy.ndarray
            The sub-goal index each scout executed.

        Raises
        ------
        ValueError
            When the round is not waiting for the action.
        """
        view = self._expect("act")
        executed = self.team.act(view.fbar, view.proposal, view.feedback)
        execute_round(self.state, executed)
        view.theta_bar = self.team.theta.copy()
        self._executed = executed
        self._stage = "answer"
        return executed

    def close_round(self, answer) -> dict:
        """Take the answer to the round's question, record the round and open the next one.

        Parameters
        ----------
        answer : dict or list or None
            The answer (None when no question is asked): for "value" four non-negative
            numbers summing to 1, for "behavior" one sub-goal per scout, either bare or as
            ``{question: ...}``.

        Returns
        -------
        dict
            The round's record (``ROUND_KEYS``, plus "source" and, if asked, "forecast").

        Raises
        ------
        ValueError
            When the round is not waiting for the answer or the answer does not fit.
        """
        view = self._expect("answer")
        answer = _check_answer(answer, self.question, self.config.n_scouts, view.round)
        assert self._executed is not None  # the answer stage comes after act
        record = {
            "participant": self.participant,
            "group": self.group,
            "question": self.question,
            "round": view.round,
            "theta_star": self.theta_star.tolist(),
            "theta_bar_before": self._before.tolist(),
            "theta_bar": self.team.theta.tolist(),
            "proposal": None if view.proposal is None else [SUBGOALS[g] for g in view.proposal],
            "explanation": self.explanation_texts(),
            "attributes": None
            if view.attributes is None
            else [a for a, used in zip(ATTRIBUTES, view.attributes, strict=True) if used],
            "common_mind": view.common_mind,
            "feedback": view.feedback,
            "satisfaction": self._satisfaction,
            "executed": [SUBGOALS[g] for g in self._executed],
            "answer": answer,
            "fluents": self.state.fluents().tolist(),
            "score": self.state.score(self.theta_star),
            "done": self.state.done,
            "synthetic": self.synthetic,
            "source": self.source,
        }
        if self.include_forecast:
            record["forecast"] = np.round(view.fbar, 6).tolist()
        self.records.append(record)
        self._log.append(
            {
                "round": view.round,
                "accept": view.feedback,
                "rating": self._satisfaction,
                "answer": answer,
            }
        )
        self._open_round()
        return record

    def apply(self, feedback: dict) -> dict:
        """Play one whole round from ``{"accept", "rating", "answer"}``.

        Everything is checked before anything changes, so a refused round leaves the game as
        it was (a server can answer 4xx and wait for a corrected one).

        Parameters
        ----------
        feedback : dict
            "accept", "rating" and "answer" as ``give_feedback``, ``rate`` and
            ``close_round`` take them; an optional "round" must be the current one.

        Returns
        -------
        dict
            The round's record.

        Raises
        ------
        ValueError
            Naming the round and the key, when the feedback does not fit the round.
        """
        view = self.view()
        if not isinstance(feedback, dict):
            raise ValueError(f"round {view.round}: feedback must be an object, got {feedback!r}")
        unknown = set(feedback) - {"round", "accept", "rating", "answer"}
        if unknown:
            raise ValueError(f"round {view.round}: unknown feedback key {sorted(unknown)[0]!r}")
        if "round" in feedback and feedback["round"] != view.round:
            raise ValueError(f"round {feedback['round']!r} is not the current round {view.round}")
        ask = self.asks()
        accept, rating, answer = (feedback.get(k) for k in ("accept", "rating", "answer"))
        if view.proposal is not None:
            _check_accept(accept, len(view.proposal), view.round)
        elif accept not in (None, []):
            raise ValueError(
                f"round {view.round}: accept must be null, nothing was proposed, got {accept!r}"
            )
        if "rating" in ask:
            if isinstance(rating, bool) or rating not in (1, 2, 3, 4, 5):
                raise ValueError(
                    f"round {view.round}: rating must be a whole number 1-5, got {rating!r}"
                )
        elif rating is not None:
            raise ValueError(f"round {view.round}: rating must be null (not asked), got {rating!r}")
        _check_answer(answer, self.question, self.config.n_scouts, view.round)
        self.give_feedback(accept)
        if "rating" in ask:
            self.rate(rating)
        self.act()
        return self.close_round(answer)

    def feedback_log(self) -> list[dict]:
        """Return every round's ``{"round", "accept", "rating", "answer"}`` so far (for ``replay``).

        Returns
        -------
        list of dict
            One copy per round played.
        """
        return [dict(entry) for entry in self._log]

    @classmethod
    def replay(cls, log, *args, **kwargs) -> ScoutGame:
        """Rebuild a game: ``ScoutGame(*args, **kwargs)`` with every logged round applied again.

        The rebuilt state, records and beliefs equal the original.

        Parameters
        ----------
        log : iterable of dict
            ``feedback_log()``'s list or a game's round records (their "feedback",
            "satisfaction" and "answer").
        *args
            ``ScoutGame``'s arguments.
        **kwargs
            ``ScoutGame``'s keyword arguments.

        Returns
        -------
        ScoutGame
            The game after the logged rounds.

        Raises
        ------
        ValueError
            When a logged round does not fit the game.
        """
        game = cls(*args, **kwargs)
        for entry in log:
            if "feedback" in entry and "accept" not in entry:
                entry = {
                    "round": entry["round"],
                    "accept": entry["feedback"],
                    "rating": entry.get("satisfaction"),
                    "answer": entry.get("answer"),
                }
            game.apply(entry)
        return game


def _check_accept(accept, n_scouts: int, round_: int) -> list[int]:
    """Check accept/reject per scout: 0/1 (bools or 0/1 integers), or a ValueError."""
    if (
        not isinstance(accept, list | tuple)
        or len(accept) != n_scouts
        or any(a not in (0, 1) or isinstance(a, float) for a in accept)
    ):
        raise ValueError(
            f"round {round_}: accept must be {n_scouts} booleans, one per scout, got {accept!r}"
        )
    return [int(a) for a in accept]


def _check_answer(answer, question: str | None, n_scouts: int, round_: int) -> dict | None:
    """Make the record's answer object from what a commander gave, or raise a ValueError."""
    if question is None:
        if answer is not None:
            raise ValueError(f"round {round_}: answer must be null (no question), got {answer!r}")
        return None
    if isinstance(answer, dict):
        if set(answer) != {question}:
            raise ValueError(
                f"round {round_}: answer must have the key {question!r}, got {answer!r}"
            )
        answer = answer[question]
    if question == "value":
        ok = (
            isinstance(answer, list | tuple)
            and len(answer) == len(FLUENTS)
            and all(
                isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) and v >= 0
                for v in answer
            )
        )
        if not ok or abs(sum(answer) - 1.0) > VALUE_SUM_TOLERANCE:
            raise ValueError(
                f"round {round_}: answer must be {len(FLUENTS)} non-negative numbers summing to 1"
                f" (time, devices, explored, resources), got {answer!r}"
            )
        return {"value": [float(v) for v in answer]}
    if (
        not isinstance(answer, list | tuple)
        or len(answer) != n_scouts
        or any(a not in ANSWER_SUBGOALS for a in answer)
    ):
        raise ValueError(
            f"round {round_}: answer must be {n_scouts} sub-goals, one per scout, each one of"
            f" destination, device, frontier, resource; got {answer!r}"
        )
    return {"behavior": [ANSWER_SUBGOALS[a] for a in answer]}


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
    source: str | None = None,
) -> list[dict]:
    """Play one game to the end against ``commander``.

    Parameters
    ----------
    commander : Commander
        Gives the feedback, ratings and answers.
    group : str
        The explanation format.
    theta_star : array_like
        The commander's true values theta*.
    map_seed : int
        The seed of the map.
    team_seed : int
        The seed of the scouts' state samples.
    participant : str
        The commander's id, in the records.
    question : str, optional
        The question each round asks; None: none.
    config : GameConfig, optional
        The game's configuration.
    settings : TeamSettings, optional
        The scouts' constants.
    synthetic : bool
        The records' "synthetic" flag.
    on_round : callable, optional
        ``on_round(record, state)`` is called after every round (the play command prints
        there).
    include_forecast : bool
        Add the round's fbar (P, 4) as "forecast", which the NUTS posterior over theta needs.
    source : str, optional
        The records' optional "source" key (``SOURCES``); None: "synthetic" when
        ``synthetic``, else "terminal".

    Returns
    -------
    list of dict
        One record per round.
    """
    game = ScoutGame(
        group,
        theta_star,
        map_seed,
        team_seed,
        participant=participant,
        question=question,
        config=config,
        settings=settings,
        synthetic=synthetic,
        source=source or ("synthetic" if synthetic else "terminal"),
        include_forecast=include_forecast,
    )
    while not game.finished:
        view = game.view()
        game.give_feedback(None if view.proposal is None else commander.feedback(view))
        if "rating" in game.asks():
            game.rate(commander.satisfaction(view))
        executed = game.act()
        record = game.close_round(commander.answer(view, executed) if question else None)
        if on_round is not None:
            on_round(record, game.state)
    return game.records
