"""The compact causal learner: a teaching simplification on a 42-chain space (section 3.2).

Not the dissertation's model (that is `faithful.FaithfulCausalAgent` on the authors' space): the
same theory on a space small enough to print. A causal chain is one attempt: push the lever at
position ``p1`` (it moves and frees the next), push the lever at ``p2`` (it moves and unlocks the
door), push the door. Chains are indexed ``p1 * 7 + p2`` (49 slots, the diagonal unused): only
pushes, since every lever starts pulled and the instructions say two lever movements then the
door.

- An instantiated schema g^I is a set of N distinct chains (N = the room's number of
  solutions): 861 for N = 2 and 11,480 for N = 3, held as an (I, N) array of chain indices.
- An abstract schema g^A is an isomorphism class of instantiated schemas (the graph
  p1 -> p2 -> door of their chains, positions unlabelled, the door a node of its own kind).
  `canonical_codes` labels nodes by first appearance over every order of the chains, which is
  exact for these graphs and agrees with networkx isomorphism (tested): 5 classes for N = 2
  and 17 for N = 3 (the authors' richer chain space has 6 and 21).
- Atomic schemas g^M (CC, CE, chain) and D(g^A, g^M) of eq. 3.10 are `graphs`' (typed door).

After each action the agent prunes (the environment is deterministic): a push that moved
nothing removes every chain with that prefix, a door push that failed after two moves removes
that chain, and every instantiated schema containing a removed chain; a found solution keeps
only schemas containing it (do(q), eq. 3.11). Decisions combine the bottom-up likelihood
(eq. 3.8) with the top-down subchain prior (eq. 3.9-3.13) into the subchain posterior
(eq. 3.14), marginalise to actions (eq. 3.15; each subchain here has one action) and take the
best action among those in chains that can still reach the goal (eq. 3.16), ties broken by
the agent's seeded generator. Found solutions are excluded: repeating one gains nothing.

Ablations (section 3.4.1.1) set the ablated term to 1: ``"top-down"`` removes the top-down
prior (instance-level learning only), ``"bottom-up"`` removes the likelihood, ``"no-learning"``
removes both (pruning only). ``likelihood``: ``"mean"`` (this learner's default) uses each
Dirichlet's predictive mean in eq. 3.8; ``"sample"`` draws each multinomial from its
Dirichlet, redrawn whenever the Dirichlet is updated, as the text does.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from howwhy.inference.causal import graphs
from howwhy.inference.causal.bottom_up import NUM_POSITIONS, PULL_LEVER, PUSH_LEVER, BottomUpBelief
from howwhy.inference.causal.bottom_up import PUSH_DOOR as PUSH_DOOR_KIND
from howwhy.inference.causal.names import ABLATIONS, LIKELIHOODS, check_choice
from howwhy.models import causal

NUM_CHAINS = NUM_POSITIONS * NUM_POSITIONS
PUSH_DOOR = 2 * NUM_POSITIONS
CHAIN_PAIRS = tuple((a, b) for a in range(NUM_POSITIONS) for b in range(NUM_POSITIONS) if a != b)


def _first_appearance_codes(flat: np.ndarray) -> np.ndarray:
    """Relabel each row by first appearance (3, 5, 3, 1 -> 0, 1, 0, 2) and encode in base W."""
    width = flat.shape[1]
    first = (flat[:, :, None] == flat[:, None, :]).argmax(axis=2)  # first index of each value
    rank = np.cumsum(first == np.arange(width), axis=1) - 1
    labels = np.take_along_axis(rank, first, axis=1)
    return labels @ (width ** np.arange(width - 1, -1, -1, dtype=np.int64))


def canonical_codes(pairs: np.ndarray) -> np.ndarray:
    """Return label-free codes of chain sets: equal exactly when the sets are isomorphic.

    For every order of a set's chains, positions are relabelled by first appearance in the
    flattened sequence p1, p2, p1', p2', ...; the code is the smallest such sequence (as a
    base-2N integer). Two sets are isomorphic iff some relabelling maps one onto the other,
    i.e. iff their smallest sequences agree. The minimum depends only on the set's pattern of
    equal positions, so it is taken once per distinct pattern.

    Parameters
    ----------
    pairs : array_like of int
        (S, N, 2) the (p1, p2) positions of each set's N chains.

    Returns
    -------
    numpy.ndarray
        (S,) int64 codes.
    """
    pairs = np.asarray(pairs)
    count, chains = pairs.shape[:2]
    patterns, first, inverse = np.unique(
        _first_appearance_codes(pairs.reshape(count, 2 * chains)),
        return_index=True,
        return_inverse=True,
    )
    distinct = pairs[first]
    best = np.full(len(patterns), np.iinfo(np.int64).max)
    for order in itertools.permutations(range(chains)):
        flat = distinct[:, list(order), :].reshape(len(distinct), 2 * chains)
        best = np.minimum(best, _first_appearance_codes(flat))
    return best[inverse.ravel()]


@dataclass(frozen=True)
class SchemaSpace:
    """Instantiated and abstract schemas for rooms with ``num_solutions`` solutions.

    Attributes
    ----------
    num_solutions : int
        N, the chains of each instantiated schema.
    schema_chains : numpy.ndarray
        (I, N) chain indices ``p1 * 7 + p2`` of each g^I.
    abstract_of : numpy.ndarray
        (I,) abstract schema of each g^I.
    representatives : tuple
        One chain-pair set per abstract schema.
    distances : numpy.ndarray
        (A, 3) graph edit distance to CC, CE, chain (eq. 3.10).
    """

    num_solutions: int
    schema_chains: np.ndarray  # (I, N) chain indices
    abstract_of: np.ndarray  # (I,) abstract schema of each instantiated one
    representatives: tuple  # one chain-pair set per abstract schema
    distances: np.ndarray  # (A, 3) graph edit distance to CC, CE, chain (eq. 3.10)

    @property
    def num_abstract(self) -> int:
        """The number of abstract schemas g^A."""
        return len(self.representatives)


def combinations(n: int, k: int) -> np.ndarray:
    """Return all k-subsets of range(n) as rows, in itertools.combinations order, built with numpy.

    Parameters
    ----------
    n : int
        The size of the set.
    k : int
        The size of each subset (>= 1).

    Returns
    -------
    numpy.ndarray
        (n choose k, k) ascending rows.
    """
    rows = np.arange(n)[:, None]
    for _ in range(k - 1):
        last = rows[:, -1]
        counts = n - 1 - last  # values left above each row's last element
        starts = np.repeat(np.cumsum(counts) - counts, counts)
        following = np.repeat(last, counts) + 1 + np.arange(counts.sum()) - starts
        rows = np.hstack([np.repeat(rows, counts, axis=0), following[:, None]])
    return rows


@lru_cache(maxsize=8)
def schema_space(num_solutions: int) -> SchemaSpace:
    """Enumerate g^I and group them into g^A (cached per process).

    Parameters
    ----------
    num_solutions : int
        N, 1-4 for a 7-position room.

    Returns
    -------
    SchemaSpace
        The instantiated schemas, their classes and the classes' distances to the atomic schemas.

    Raises
    ------
    ValueError
        When ``num_solutions`` is outside 1-4.
    """
    if not 1 <= num_solutions <= 4:
        raise ValueError(f"num_solutions must be 1-4 for a 7-position room, got {num_solutions}")
    pairs = np.array(CHAIN_PAIRS, dtype=np.int32)[combinations(len(CHAIN_PAIRS), num_solutions)]
    _, first, abstract_of = np.unique(
        canonical_codes(pairs), return_index=True, return_inverse=True
    )
    representatives = [tuple(map(tuple, pairs[i].tolist())) for i in first]
    chains = pairs[:, :, 0] * NUM_POSITIONS + pairs[:, :, 1]
    atomic = [
        graphs.chains_graph(graphs.atomic_pairs(m, num_solutions)) for m in causal.ATOMIC_SCHEMAS
    ]
    distances = np.array(
        [
            [graphs.graph_edit_distance(graphs.chains_graph(r), m) for m in atomic]
            for r in representatives
        ],
        dtype=float,
    )
    return SchemaSpace(
        num_solutions,
        chains.astype(np.int32),
        abstract_of.astype(np.int32).ravel(),
        tuple(representatives),
        distances,
    )


class CompactCausalAgent:
    """The compact learner (a `learners.Learner`): the causal theory on 42 push-push-door chains.

    Parameters
    ----------
    ablation : str
        One of `names.ABLATIONS`: "none", "top-down", "bottom-up" or "no-learning".
    seed : int
        Seeds the agent's generator (likelihood draws and ties).
    low : float
        The floor of a room's local Dirichlet parameters (`models.causal.local_from_global`).
    high : float
        The value the largest global parameter maps to in a room's local Dirichlet.
    atomic_alpha : sequence of float
        The gamma Dirichlet's starting parameters over CC, CE, chain.
    likelihood : {"mean", "sample"}
        Eq. 3.8 from the Dirichlets' means (this learner's default), or multinomials drawn from
        them as the text does.

    Raises
    ------
    ValueError
        Naming the option, when a choice is not one of those allowed.
    """

    MAX_SOLUTIONS = 3  # its g^I are enumerated and tested for the 3- and 4-lever rooms

    def __init__(
        self,
        ablation: str = "none",
        seed: int = 0,
        low: float = 1.0,
        high: float = 10.0,
        atomic_alpha=(1.0, 1.0, 1.0),
        likelihood: str = "mean",
    ):
        check_choice("ablation", ablation, ABLATIONS)
        check_choice("likelihood", likelihood, LIKELIHOODS)
        self.ablation = ablation
        self.likelihood = likelihood
        self.rng = np.random.default_rng(seed)
        self.beta = BottomUpBelief(low, high)
        self.atomic_alpha = np.array(atomic_alpha, dtype=float)  # the gamma Dirichlet

    # -- room and attempt bookkeeping -------------------------------------------------------
    def begin_room(self, observation, info) -> None:
        """Enter a room: its schema space, a fresh pruning and the room's local Dirichlets.

        Parameters
        ----------
        observation : numpy.ndarray
            The env's first observation (its lever colours are read).
        info : dict
            The env's ``info``; ``num_solutions`` is read.

        Raises
        ------
        ValueError
            When the room's number of solutions is outside 1-4.
        """
        self.space = schema_space(int(info["num_solutions"]))
        self.colours = np.asarray(observation[NUM_POSITIONS : 2 * NUM_POSITIONS], dtype=int)
        self.chain_ok = np.ones(NUM_CHAINS, dtype=bool)  # not pruned
        self.chain_ok[np.arange(NUM_POSITIONS) * (NUM_POSITIONS + 1)] = False  # p1 == p2
        self.schema_ok = np.ones(len(self.space.schema_chains), dtype=bool)
        self.found: list[tuple[int, int]] = []
        self.abstract_prior = causal.abstract_schema_prior(self.space.distances, self.atomic_alpha)
        self.beta.start_room()
        self._draw()
        self._chain_prior = None
        self._start_attempt()

    def _draw(self) -> None:
        """Eq. 3.8's multinomials: drawn from their Dirichlets, or their means."""
        self.theta = self.beta.draw(self.rng if self.likelihood == "sample" else None)

    def lever_likelihood(self) -> np.ndarray:
        """Return eq. 3.8 for pushing each of the 7 levers (with its observed colour).

        Returns
        -------
        numpy.ndarray
            (7,) likelihoods.
        """
        position, colour, action = self.theta
        return position * colour[self.colours] * action[PUSH_LEVER]

    def _start_attempt(self) -> None:
        self.moved: list[int] = []  # levers pushed with a state change in this attempt

    def end_room(self, info) -> None:
        """Move the gamma Dirichlet toward the atomic schema nearest the solutions found.

        Parameters
        ----------
        info : dict
            The env's last ``info`` (unused: the agent kept the solutions itself).
        """
        if len(self.found) >= 2:  # one path matches every atomic schema equally: no evidence
            self.atomic_alpha = self.atomic_alpha + graphs.nearest_atomic(self.found)

    # -- beliefs -------------------------------------------------------------------------
    def chain_prior(self) -> np.ndarray:
        """Return eq. 3.9-3.12: p(c | do(q); gamma) over the 49 chain slots.

        Returns
        -------
        numpy.ndarray
            (49,) probabilities, 0 for a pruned or found chain; cached until the next update.
        """
        if self._chain_prior is None:
            schema_prior = causal.instantiated_schema_prior(
                self.space.abstract_of, self.schema_ok, self.abstract_prior
            )
            prior = causal.chain_prior(self.space.schema_chains, schema_prior, NUM_CHAINS)
            self._chain_prior = np.where(self._open_chains(), prior, 0.0)
        return self._chain_prior

    def _open_chains(self) -> np.ndarray:
        open_chains = self.chain_ok.copy()
        for first, second in self.found:
            open_chains[first * NUM_POSITIONS + second] = False
        return open_chains

    def subchain_prior(self) -> np.ndarray:
        """Return eq. 3.13: the top-down belief in pushing each lever next, given the attempt.

        Returns
        -------
        numpy.ndarray
            (7,) unnormalised weights; with the top-down term ablated (or no schema left), each
            chain still possible counts 1.
        """
        if self.ablation in ("top-down", "no-learning"):
            chains = self._open_chains().astype(float)  # the ablated term is 1 where plausible
        else:
            chains = self.chain_prior()
            if chains.sum() == 0:  # no schema left: fall back to the plausible chains
                chains = self._open_chains().astype(float)
        table = chains.reshape(NUM_POSITIONS, NUM_POSITIONS)
        if not self.moved:
            return table.sum(axis=1)
        return table[self.moved[0]].copy()

    def action_posterior(self) -> np.ndarray:
        """Return eq. 3.14-3.15 over the 15 actions.

        Returns
        -------
        numpy.ndarray
            (15,) posterior; only lever pushes until two levers moved, then only the door.
        """
        posterior = np.zeros(PUSH_DOOR + 1)
        if len(self.moved) >= 2:
            posterior[PUSH_DOOR] = 1.0
            return posterior
        prior = self.subchain_prior()
        likelihood = (
            np.ones(NUM_POSITIONS)
            if self.ablation in ("bottom-up", "no-learning")
            else self.lever_likelihood()
        )
        posterior[:NUM_POSITIONS] = causal.subchain_posterior(likelihood, prior)
        return posterior

    def act(self, observation, info) -> int:
        """Choose eq. 3.16's best action among those in chains that can still reach the goal.

        Where none can, the likeliest unpushed lever; ties are broken by the agent's generator.

        Parameters
        ----------
        observation : numpy.ndarray
            The env's current observation (its lever states are read in that case).
        info : dict
            The env's ``info`` (unused).

        Returns
        -------
        int
            The environment action, 0-14.
        """
        posterior = self.action_posterior()
        if posterior.max() <= 0:  # nothing plausible left: explore the unpushed levers
            likelihood = self.lever_likelihood()
            posterior[:NUM_POSITIONS] = np.where(observation[:NUM_POSITIONS], 0, likelihood)
        best = np.flatnonzero(np.isclose(posterior, posterior.max()))
        return int(self.rng.choice(best))

    def update(self, action, observation, reward, terminated, info) -> None:
        """Learn from one outcome: bottom-up counts, pruning, found solutions.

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
            The env's ``info``; ``state_changed`` is read.
        """
        changed = bool(info["state_changed"])
        if action == PUSH_DOOR:
            if changed:
                self.beta.add_event(PUSH_DOOR_KIND, None, None)
                if len(self.moved) == 2:
                    self.found.append((self.moved[0], self.moved[1]))
                    keep = (self.space.schema_chains == self._chain_index(*self.moved)).any(axis=1)
                    self.schema_ok &= keep
            elif len(self.moved) == 2:
                self._prune(self._chain_index(*self.moved))
        elif action < NUM_POSITIONS:
            if changed:
                self.beta.add_event(PUSH_LEVER, action, int(self.colours[action]))
                self.moved.append(int(action))
            elif not self.moved:
                self._prune(np.arange(NUM_POSITIONS) + action * NUM_POSITIONS)
            elif len(self.moved) == 1:
                self._prune(self._chain_index(self.moved[0], action))
        elif changed:  # a pull that moved a lever
            position = action - NUM_POSITIONS
            self.beta.add_event(PULL_LEVER, position, int(self.colours[position]))
        self._chain_prior = None
        if changed:  # a causal event updated the Dirichlets: redraw their multinomials
            self._draw()
        if terminated:
            self._start_attempt()

    @staticmethod
    def _chain_index(first: int, second: int) -> int:
        return first * NUM_POSITIONS + second

    def _prune(self, chains) -> None:
        """Remove chains that produced no causal event and every schema containing one."""
        chains = np.atleast_1d(chains)
        self.chain_ok[chains] = False
        removed = ~self.chain_ok
        self.schema_ok &= ~removed[self.space.schema_chains].any(axis=1)
