"""The causal theory induction learner on the authors' hypothesis space (section 3.2, eq. 3.8-3.16).

The space is `hypothesis_space`'s: 27,000 chains per room after the room-entry colour pruning,
2,611 of them goal chains in 631 action sequences, and the instantiated schemas g^I built after
each solution the room yields. Every belief is an array operation.

**Exact collapse by action sequence.** The environment tells the agent only whether an action
changed something, so pruning removes chains by action sequence (a prefix that produced no
causal event removes every chain with that prefix, as the authors' ChainPruner does); the
bottom-up likelihood (eq. 3.8) scores a chain's actions and the attributes they bind, which the
room fixes for each action; the planner needs of a chain only its action sequence and whether
it opens the door. So the agent works over the 3,375 action sequences, each with the number
of goal chains behind it (its multiplicity), and over g^I collapsed the same way
(`hypothesis_space.CollapsedSchemas`). With the chain-level rule p(c) proportional to
bottom-up x top-down, summing chains with the same action sequence is exact (tested against
the uncollapsed space on a 3-lever room).

**Top-down semantics** (``top_down``):

- ``"text"`` (default): p(g^A) = sum_M p(g^A | g^M) p(g^M) with p(g^A | g^M) = exp(-D) / Z
  (eq. 3.9-3.10), D the graph edit distance to the atomic schemas CC, CE and chain drawn at the
  room's size (`graphs.text_distances`); p(g^I | do(q)) = p(g^A) / |consistent g^I of g^A|
  (eq. 3.11); chains and subchains by eq. 3.12-3.13.
- ``"authors"``: each abstract schema takes the belief of its nearest atomic schema (CC or CE
  as three-node graphs, the first on ties; `graphs.authors_nearest`), renormalised; every g^I
  the belief of its abstract schema with no division by class size; then eq. 3.12.

In both, the top-down term is uniform over chains until the room's first solution: g^I are
instantiated then (as the authors build them); before it, eq. 3.11 would need every
instantiation of every abstract schema with no chain fixed, which is not enumerated here. The
text has top-down active from the first action; this is a documented deviation.

**Scoring** (``scoring``), the decision rule of eq. 3.14-3.16. ``"chain"`` (default) scores as
the authors' code that produced the published curves: ``ModelBasedRLAgent.greedy_action_policy``
(OpenLockLearner-AAAI20, ``openlockagents/OpenLockLearner/learner/ModelBasedRL.py``) gives each
goal chain that continues the attempt and is not a found solution or an executed sequence the
score ``compute_chain_transition_probability`` = exp(-energy), energy = -log(bottom-up) -
lambda log(top-down), lambda = 1: the chain's whole bottom-up likelihood (the product over its
subchains, eq. 3.1) times its top-down belief (eq. 3.12);
``marginalize_node_transition_probability`` sums those scores by the chain's action at the
current step, and the best action is the maximum. ``"subchain"`` (the text's reading of
eq. 3.13-3.15): the next action's likelihood alone times its top-down subchain prior (the chain
marginal summed over the chains that continue the attempt with that action). The two rules
agree only where every chain behind a candidate action has the same likelihood for its later
steps. Eq. 3.16: the best action; ties broken by the agent's seeded generator (the authors'
code takes the first of equal actions in an order it reshuffles per room).

**Likelihood** (``likelihood``): ``"sample"`` (default, as the text and the authors' code):
each factor of eq. 3.8 is a multinomial drawn from its Dirichlet, redrawn whenever that
Dirichlet is updated; ``"mean"``: the Dirichlet's predictive mean.

Ablations set the ablated term to 1 per chain: ``"top-down"``, ``"bottom-up"``, and
``"no-learning"`` (both: pruning only, uniform over the goal chains still possible).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from howwhy.inference.causal import graphs
from howwhy.inference.causal import hypothesis_space as hs
from howwhy.inference.causal.bottom_up import PULL_LEVER, PUSH_DOOR, PUSH_LEVER, BottomUpBelief
from howwhy.inference.causal.names import ABLATIONS, LIKELIHOODS, SCORING, TOP_DOWN, check_choice
from howwhy.models import causal


@dataclass
class SchemaIndex:
    """Collapsed g^I of a room in canonical sequence ids, with an inverted index by sequence.

    The index lets pruning remove rows without scanning them all.

    Attributes
    ----------
    collapsed : CollapsedSchemas
        The collapsed g^I.
    order : numpy.ndarray
        Flattened (row, slot) cells sorted by sequence id.
    starts : numpy.ndarray
        (NUM_SEQUENCES + 1,) CSR boundaries into ``order``.
    goal_mass : numpy.ndarray
        (A, NUM_SEQUENCES) sum of the counts of goal slots, every row alive.
    rows_per_abstract : numpy.ndarray
        (A,) instantiations of each abstract schema.
    """

    collapsed: hs.CollapsedSchemas
    order: np.ndarray  # flattened (row, slot) cells sorted by sequence id
    starts: np.ndarray  # (NUM_SEQUENCES + 1,) CSR boundaries into order
    goal_mass: np.ndarray  # (A, NUM_SEQUENCES) sum of counts of goal slots, all rows alive
    rows_per_abstract: np.ndarray  # (A,) instantiations of each abstract schema


@lru_cache(maxsize=16)
def schema_index(colours: tuple, solutions: tuple, num_solutions: int) -> SchemaIndex:
    """Build the index of a canonical room's g^I, cached.

    Parameters
    ----------
    colours : tuple of int
        The canonical room's colours.
    solutions : tuple of int
        The found solutions, as chain rows of the canonical room.
    num_solutions : int
        The room's number of solutions.

    Returns
    -------
    SchemaIndex
        The collapsed g^I and their index.
    """
    collapsed = hs.collapsed_instantiation(colours, solutions, num_solutions)
    flat = collapsed.sequences.ravel()
    order = np.argsort(flat, kind="stable").astype(np.int64)
    starts = np.searchsorted(flat[order], np.arange(hs.NUM_SEQUENCES + 1))
    num_abstract = len(hs.abstract_schemas(num_solutions))
    goal_mass = np.zeros(num_abstract * hs.NUM_SEQUENCES)
    for slot in range(collapsed.sequences.shape[1]):
        goal_mass += np.bincount(
            collapsed.abstract.astype(np.int64) * hs.NUM_SEQUENCES + collapsed.sequences[:, slot],
            weights=collapsed.count * collapsed.goal[:, slot],
            minlength=goal_mass.size,
        )
    rows_per_abstract = np.bincount(
        collapsed.abstract, weights=collapsed.count, minlength=num_abstract
    )
    return SchemaIndex(
        collapsed,
        order,
        starts,
        goal_mass.reshape(num_abstract, hs.NUM_SEQUENCES),
        rows_per_abstract,
    )


class FaithfulCausalAgent:
    """An OpenLock agent (the `Learner` protocol) on the authors' hypothesis space.

    Parameters
    ----------
    ablation : str
        One of `names.ABLATIONS`: "none", "top-down", "bottom-up" or "no-learning".
    seed : int
        Seeds the agent's generator (likelihood draws and ties).
    top_down : {"text", "authors"}
        The top-down semantics (see the module's description).
    likelihood : {"sample", "mean"}
        Eq. 3.8's multinomials drawn from their Dirichlets, or their means.
    scoring : {"chain", "subchain"}
        The decision rule of eq. 3.14-3.16.
    low : float
        The floor of a room's local Dirichlet parameters (`models.causal.local_from_global`).
    high : float
        The value the largest global parameter maps to in a room's local Dirichlet.

    Raises
    ------
    ValueError
        Naming the option, when a choice is not one of those allowed.
    """

    # the most solutions a room may have for its g^I to be enumerated (3: 13.5 million g^I
    # after a 4-lever room's first solution; a 5-lever room's would be ~10^4 times more)
    MAX_ENUMERATED_SOLUTIONS = 3

    def __init__(
        self,
        ablation: str = "none",
        seed: int = 0,
        top_down: str = "text",
        likelihood: str = "sample",
        scoring: str = "chain",
        low: float = 1.0,
        high: float = 10.0,
    ):
        for name, value, allowed in (
            ("ablation", ablation, ABLATIONS),
            ("top_down", top_down, TOP_DOWN),
            ("likelihood", likelihood, LIKELIHOODS),
            ("scoring", scoring, SCORING),
        ):
            check_choice(name, value, allowed)
        self.ablation, self.top_down = ablation, top_down
        self.likelihood, self.scoring = likelihood, scoring
        self.rng = np.random.default_rng(seed)
        self.beta = BottomUpBelief(low, high)
        atomic = causal.ATOMIC_SCHEMAS if top_down == "text" else graphs.AUTHORS_ATOMIC
        self.atomic_alpha = np.ones(len(atomic))  # the gamma Dirichlet

    # -- room and attempt bookkeeping ------------------------------------------------------
    def begin_room(self, observation, info) -> None:
        """Enter a room: prune its chains by the colours it shows and reset the room's beliefs.

        Parameters
        ----------
        observation : numpy.ndarray
            The env's first observation (its lever colours are read).
        info : dict
            The env's ``info``; ``num_solutions`` is read.

        Raises
        ------
        ValueError
            When the room has more solutions than `MAX_ENUMERATED_SOLUTIONS`.
        """
        grey = np.asarray(observation[hs.NUM_LEVERS : 2 * hs.NUM_LEVERS], dtype=bool)
        self.lever_colours = (~grey).astype(int)  # 0 grey, 1 white: BottomUpBelief's indices
        self.room = hs.room_chains(grey)
        self.colours = self.room.colours
        self.num_solutions = int(info["num_solutions"])
        if self.num_solutions > self.MAX_ENUMERATED_SOLUTIONS:
            raise ValueError(
                f"room {info.get('room')!r} ({info.get('schema')}): {self.num_solutions} "
                "solutions; the exact learner enumerates g^I for rooms with up to "
                f"{self.MAX_ENUMERATED_SOLUTIONS}: use the sampled learner (--space sampled)"
            )
        self.multiplicity = np.bincount(
            self.room.sequence[self.room.goal], minlength=hs.NUM_SEQUENCES
        ).astype(float)
        self.pruned = np.zeros(hs.NUM_SEQUENCES, dtype=bool)
        self.executed = np.zeros(hs.NUM_SEQUENCES, dtype=bool)
        self.found: list[tuple[int, int, int]] = []
        self.schemas = None
        self.beta.start_room()
        self._draw()
        self._start_attempt()

    def _start_attempt(self) -> None:
        self.actions: list[int] = []
        self.causal: list[int] = []  # actions of this attempt that changed something
        self._scores = None

    def end_room(self, info) -> None:
        """Move the gamma Dirichlet toward the atomic schema nearest the solutions found.

        Parameters
        ----------
        info : dict
            The env's last ``info`` (unused: the agent kept the solutions itself).
        """
        if len(self.found) < 2:  # one path matches every atomic schema equally: no evidence
            return
        pairs = [(a, b) for a, b, _ in self.found]
        if self.top_down == "text":
            self.atomic_alpha = self.atomic_alpha + graphs.nearest_atomic(pairs)
        else:
            self.atomic_alpha[graphs.authors_solution_atomic(pairs)] += 1.0

    # -- beliefs ---------------------------------------------------------------------------
    def _draw(self) -> None:
        """Eq. 3.8's multinomials: drawn from their Dirichlets, or their means."""
        self._theta = self.beta.draw(self.rng if self.likelihood == "sample" else None)

    def action_likelihood(self) -> np.ndarray:
        """Return eq. 3.8 for each of the 15 actions: p(action kind) p(position) p(colour).

        Returns
        -------
        numpy.ndarray
            (15,) likelihoods, pushes 0-6, pulls 7-13, the door push 14.
        """
        position, colour, kind = self._theta
        lever = position * colour[self.lever_colours]
        return np.concatenate(
            [kind[PUSH_LEVER] * lever, kind[PULL_LEVER] * lever, [kind[PUSH_DOOR]]]
        )

    def abstract_belief(self) -> np.ndarray:
        """Return the top-down weight of each abstract schema (eq. 3.9-3.10, or the authors' rule).

        Returns
        -------
        numpy.ndarray
            (A,) weights summing to 1.
        """
        gamma = causal.dirichlet_mean(self.atomic_alpha)
        if self.top_down == "text":
            return causal.abstract_schema_prior(graphs.text_distances(self.num_solutions), gamma)
        belief = gamma[graphs.authors_nearest(self.num_solutions)]
        return belief / belief.sum()

    def sequence_top_down(self) -> np.ndarray:
        """Return eq. 3.11-3.12 summed over each action sequence's goal chains (unnormalised).

        Returns
        -------
        numpy.ndarray
            (NUM_SEQUENCES,) weights in the room's sequence ids; each goal chain counts 1 before the
            room's first solution or when the top-down term is ablated.
        """
        if self.schemas is None or self.ablation in ("top-down", "no-learning"):
            return self.multiplicity  # uniform over chains: each goal chain counts 1
        if self.top_down == "text":
            weight = np.divide(
                self.abstract_belief(),
                self.alive_per_abstract,
                out=np.zeros(len(self.alive_per_abstract)),
                where=self.alive_per_abstract > 0,
            )
        else:
            weight = self.abstract_belief()
        canonical = weight @ self.goal_mass
        if canonical.sum() <= 0:  # every schema pruned away: fall back to uniform over chains
            return self.multiplicity
        return canonical[self.to_canonical]

    def action_scores(self) -> np.ndarray:
        """Return eq. 3.13-3.15 over the 15 actions for the attempt so far.

        Returns
        -------
        numpy.ndarray
            (15,) scores, 0 for an action that cannot reach the goal; cached until the next update.
        """
        if self._scores is not None:
            return self._scores
        step = len(self.causal)
        possible = ~self.pruned & ~self.executed & (self.multiplicity > 0)
        if step:
            possible &= (hs.SEQUENCE_ACTIONS[:, :step] == self.causal).all(axis=1)
        top_down = np.where(possible, self.sequence_top_down(), 0.0)
        likelihood = (
            np.ones(hs.NUM_ACTIONS)
            if self.ablation in ("bottom-up", "no-learning")
            else self.action_likelihood()
        )
        next_action = hs.SEQUENCE_ACTIONS[:, step]
        if self.scoring == "chain":
            whole = likelihood[hs.SEQUENCE_ACTIONS].prod(axis=1)
            scores = np.bincount(next_action, weights=top_down * whole, minlength=hs.NUM_ACTIONS)
        else:
            prior = np.bincount(next_action, weights=top_down, minlength=hs.NUM_ACTIONS)
            scores = likelihood * prior
        self._scores = scores
        return scores

    def act(self, observation, info) -> int:
        """Choose eq. 3.16's best action among those in chains that can still reach the goal.

        Where none can, any unpruned action; ties are broken by the agent's generator.

        Parameters
        ----------
        observation : numpy.ndarray
            The env's current observation (unused: the agent tracks the attempt itself).
        info : dict
            The env's ``info`` (unused).

        Returns
        -------
        int
            The environment action, 0-14.
        """
        scores = self.action_scores()
        if scores.max() <= 0:  # nothing can reach the goal from here: any unpruned action
            step = len(self.causal)
            open_ = ~self.pruned
            if step:
                open_ &= (hs.SEQUENCE_ACTIONS[:, :step] == self.causal).all(axis=1)
            scores = np.bincount(
                hs.SEQUENCE_ACTIONS[:, step], weights=open_, minlength=hs.NUM_ACTIONS
            )
            if scores.max() <= 0:
                scores = np.ones(hs.NUM_ACTIONS)
        best = np.flatnonzero(np.isclose(scores, scores.max(), rtol=1e-12, atol=0.0))
        return int(self.rng.choice(best))

    # -- learning from outcomes --------------------------------------------------------------
    def update(self, action, observation, reward, terminated, info) -> None:
        """Learn from an action: bottom-up counts, pruning by prefix, solutions and their g^I.

        Parameters
        ----------
        action : int
            The action taken.
        observation : numpy.ndarray
            The env's observation after it (unused).
        reward : float
            Its reward (unused).
        terminated : bool
            Whether the attempt ended.
        info : dict
            The env's ``info``; ``state_changed`` and ``new_solution`` are read.
        """
        action = int(action)
        self.actions.append(action)
        if info["state_changed"]:
            if action == hs.PUSH_DOOR_ACTION:
                self.beta.add_event(PUSH_DOOR, None, None)
            else:
                position = action % hs.NUM_LEVERS
                kind = PUSH_LEVER if action < hs.NUM_LEVERS else PULL_LEVER
                self.beta.add_event(kind, position, int(self.lever_colours[position]))
            self.causal.append(action)
            self._draw()
            if info.get("new_solution"):
                self.found.append(tuple(self.causal))
                if len(self.found) < self.num_solutions:
                    self._instantiate()
        else:
            prefix = [*self.causal, action]
            newly = (hs.SEQUENCE_ACTIONS[:, : len(prefix)] == prefix).all(axis=1) & ~self.pruned
            self.pruned |= newly
            self._kill(np.flatnonzero(newly))
        if terminated:
            if len(self.actions) == hs.CHAIN_LENGTH:
                self.executed[hs.sequence_ids(np.array(self.actions))] = True
            self._start_attempt()
        self._scores = None

    def _instantiate(self) -> None:
        """g^I for the solutions found so far (REF re-instantiates after each solution)."""
        relabelling = hs.canonical_relabelling(self.colours, self.found)
        index = schema_index(relabelling.colours, relabelling.solutions, self.num_solutions)
        self.schemas_index = index
        self.to_canonical = relabelling.room_to_canonical
        self.alive = np.ones(len(index.collapsed.count), dtype=bool)
        self.goal_mass = index.goal_mass.copy()
        self.alive_per_abstract = index.rows_per_abstract.copy()
        self.schemas = index.collapsed
        self._kill(np.flatnonzero(self.pruned))

    def _kill(self, sequences: np.ndarray) -> None:
        """Remove the g^I that contain a pruned action sequence (eq. 3.11's do(q))."""
        if self.schemas is None or len(sequences) == 0:
            return
        index = self.schemas_index
        canonical = self.to_canonical[sequences]
        starts, stops = index.starts[canonical], index.starts[canonical + 1]
        counts = stops - starts
        if counts.sum() == 0:
            return
        cells = index.order[
            np.repeat(starts, counts)
            + np.arange(counts.sum())
            - np.repeat(np.cumsum(counts) - counts, counts)
        ]
        hit = np.zeros(len(self.alive), dtype=bool)
        hit[cells // self.schemas.sequences.shape[1]] = True
        rows = np.flatnonzero(hit & self.alive)
        if len(rows) == 0:
            return
        self.alive[rows] = False
        schemas = self.schemas
        abstract = schemas.abstract[rows].astype(np.int64)
        count = schemas.count[rows]
        size = self.goal_mass.size
        for slot in range(schemas.sequences.shape[1]):
            cell = abstract * hs.NUM_SEQUENCES + schemas.sequences[rows, slot]
            weights = count * schemas.goal[rows, slot]
            self.goal_mass -= np.bincount(cell, weights=weights, minlength=size).reshape(
                self.goal_mass.shape
            )
        self.alive_per_abstract -= np.bincount(
            abstract, weights=count, minlength=len(self.alive_per_abstract)
        )
