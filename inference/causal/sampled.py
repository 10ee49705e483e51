"""The causal learner beyond enumeration: g^I sampled within abstract schemas (section 3.5.1).

The dissertation leaves rooms whose instantiated schemas cannot be enumerated to future work
(section 3.5.1). A 5-lever room (4 solutions) after its first solution has 3 free chain slots
per g^I: about 27,000^3 candidate fillings per abstract schema, against 13.5 million g^I in
all for a 4-lever room. This learner keeps the exact learner's every other piece
(`faithful.FaithfulCausalAgent`: bottom-up likelihood, pruning, planner, both top-down
semantics) and replaces the enumerated g^I by a Monte Carlo estimate of the two quantities the
chain marginal of eq. 3.12 needs per abstract schema g^A:

- ``alive[a]``: the number of g^I of g^A consistent with the solutions found and with nothing
  pruned (eq. 3.11's do(q));
- ``goal_mass[a, s]``: the number of (g^I, goal slot) pairs whose chain has action sequence s.

Eq. 3.11-3.12 then read p(s) = sum_a p(g^A = a) goal_mass[a, s] / alive[a] (``--top-down
text``) or sum_a p(a) goal_mass[a, s] (``--top-down authors``), as in the exact learner.

**Sequential importance sampling** (Knuth's estimator). For each abstract schema and each
placement of the found solutions in its chain slots (REF's mappings), a sample fills the free
slots in the exact learner's slot order: each slot's chain is drawn uniformly from the
unpruned chains whose atoms agree with the nodes it shares with filled slots (one sorted-key
lookup), and the sample's weight is the product of those candidate counts, set to 0 when
the draw breaks REF's exclusion constraint (a relation reused) or a shared node disagrees.
The weight is an unbiased estimate of the number of completions, and weight x (goal slots with
sequence s) of goal_mass: both unbiased, with a standard error from the sample
(`estimate_schemas(..., belief=...)`); the text semantics' ratio goal_mass / alive is
consistent (bias O(1/samples)). The estimate is redrawn when pruning changed since the last
one, so two decisions of one attempt share it. Samples are vectorised over every abstract
schema and placement at once.

**Guided by p(g^A)**: the draws are shared out over the abstract schemas in proportion to
the agent's current p(g^A) (eq. 3.9-3.10, or the authors' rule), at least one per placement:
the schemas that carry the chain marginal get the draws; the allocation changes only the
variance of each schema's estimate, not its expectation. The abstract schemas are
`abstract_schemas(N)`: REF's for 3- and 4-lever rooms, this toolkit's growth of the same
classes for 5 levers.

``samples`` (``--samples N``, default `DEFAULT_SAMPLES`): draws per abstract schema per
estimate on average (so samples x the number of instantiable abstract schemas in all), each
schema's share split evenly over the placements of the solutions found.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from numbers import Integral

import numpy as np

from howwhy.inference.causal import hypothesis_space as hs
from howwhy.inference.causal.faithful import FaithfulCausalAgent

DEFAULT_SAMPLES = 256
_KEY_BASE = len(hs.ATOMS)  # an atom index is < 60: keys over shared positions in base 60


@dataclass(frozen=True)
class SamplingPlans:
    """Every (abstract schema with N chains, placement of F found solutions) to sample.

    A sample's chains are held in fill order: columns 0..F-1 the found solutions (column f is
    found solution ``solution[p, f]``), then the free slots in the exact learner's order.

    Attributes
    ----------
    num_solutions : int
        N.
    num_found : int
        F.
    abstract : numpy.ndarray
        (P,) abstract schema of each plan.
    solution : numpy.ndarray
        (P, F) found-solution index per filled column.
    source_column : numpy.ndarray
        (T, P, 3, K): the column of the k-th filled (column, node position) that free column
        F + t shares at its node position j (-1: none).
    source_position : numpy.ndarray
        (T, P, 3, K): that filled chain's node position.
    placements : numpy.ndarray
        (A,) plans per abstract schema.
    """

    num_solutions: int
    num_found: int
    abstract: np.ndarray  # (P,) abstract schema of each plan
    solution: np.ndarray  # (P, F) found-solution index per filled column
    source_column: np.ndarray  # (T, P, 3, K)
    source_position: np.ndarray  # (T, P, 3, K)
    placements: np.ndarray  # (A,) plans per abstract schema

    def __len__(self) -> int:
        """Return the number of plans."""
        return len(self.abstract)


@lru_cache(maxsize=8)
def sampling_plans(num_solutions: int, num_found: int) -> SamplingPlans:
    """Return the sampling plans for a room's abstract schemas after some of its solutions.

    Parameters
    ----------
    num_solutions : int
        N, the room's number of solutions.
    num_found : int
        F, the solutions found so far, 1..N-1.

    Returns
    -------
    SamplingPlans
        The plans, cached.

    Raises
    ------
    ValueError
        When ``num_found`` is outside 1..N-1.
    """
    if not 1 <= num_found < num_solutions:
        raise ValueError(
            f"num_found: g^I are sampled after 1 to {num_solutions - 1} solutions, got {num_found}"
        )
    schemas = hs.abstract_schemas(num_solutions)
    abstract, solution, sources = [], [], []
    for index, chains in enumerate(schemas.chains):
        if len(chains) != num_solutions:  # REF skips these, as the exact learner does
            continue
        for placement in hs.placements(num_solutions, num_found):
            placed = [k for k, s in enumerate(placement) if s >= 0]
            free = [k for k in range(num_solutions) if placement[k] < 0]
            column = {slot: c for c, slot in enumerate(placed + free)}
            filled, steps = list(placed), []
            for slot in free:
                steps.append(
                    [
                        [
                            (column[g], i)
                            for g in filled
                            for i in range(hs.CHAIN_LENGTH)
                            if chains[slot][j] == chains[g][i]
                        ]
                        for j in range(hs.CHAIN_LENGTH)
                    ]
                )
                filled.append(slot)
            abstract.append(index)
            solution.append([placement[k] for k in placed])
            sources.append(steps)
    width = max(
        1, max(len(c) for steps in sources for step in steps for c in step) if sources else 1
    )
    shape = (num_solutions - num_found, len(abstract), hs.CHAIN_LENGTH, width)
    source_column = np.full(shape, -1, dtype=np.int32)
    source_position = np.full(shape, -1, dtype=np.int32)
    for p, steps in enumerate(sources):
        for t, step in enumerate(steps):
            for j, pairs in enumerate(step):
                for k, (c, i) in enumerate(pairs):
                    source_column[t, p, j, k], source_position[t, p, j, k] = c, i
    abstract = np.array(abstract, dtype=np.int64)
    return SamplingPlans(
        num_solutions,
        num_found,
        abstract,
        np.array(solution, dtype=np.int64).reshape(len(abstract), num_found),
        source_column,
        source_position,
        np.bincount(abstract, minlength=len(schemas)),
    )


@dataclass(frozen=True)
class SchemaEstimate:
    """Monte Carlo estimates over abstract schemas (A) and action sequences (NUM_SEQUENCES).

    Attributes
    ----------
    alive : numpy.ndarray
        (A,) estimated g^I of each abstract schema consistent with the solutions and the pruning.
    alive_se : numpy.ndarray
        (A,) their standard errors.
    goal_mass : numpy.ndarray
        (A, NUM_SEQUENCES) estimated (g^I, goal slot) pairs per action sequence.
    samples : int
        The rows drawn.
    marginal : numpy.ndarray or None
        sum_a belief[a] goal_mass[a, s], when a ``belief`` was given (the authors' top-down
        marginal; unbiased).
    marginal_se : numpy.ndarray or None
        Its standard error.
    """

    alive: np.ndarray  # (A,)
    alive_se: np.ndarray  # (A,)
    goal_mass: np.ndarray  # (A, NUM_SEQUENCES)
    samples: int  # rows drawn
    marginal: np.ndarray | None = None
    marginal_se: np.ndarray | None = None


class _CandidateIndex:
    """The unpruned chains of a room, sorted by their atoms at each set of node positions."""

    def __init__(self, room: hs.RoomChains, unpruned: np.ndarray):
        self.candidates = np.flatnonzero(unpruned).astype(np.int64)
        self.atoms = room.atoms[self.candidates].astype(np.int64)
        self._by_pattern: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def lookup(self, pattern: int, required: np.ndarray):
        """Return (start, count, order) of the candidates with ``required`` atoms on ``pattern``."""
        if pattern not in self._by_pattern:
            keys = _keys(self.atoms, pattern)
            order = np.argsort(keys, kind="stable")
            self._by_pattern[pattern] = (keys[order], order)
        sorted_keys, order = self._by_pattern[pattern]
        wanted = _keys(required, pattern)
        start = np.searchsorted(sorted_keys, wanted, side="left")
        return start, np.searchsorted(sorted_keys, wanted, side="right") - start, order


def _keys(atoms: np.ndarray, pattern: int) -> np.ndarray:
    key = np.zeros(len(atoms), dtype=np.int64)
    for j in range(hs.CHAIN_LENGTH):
        if pattern >> j & 1:
            key = key * _KEY_BASE + atoms[:, j]
    return key


def estimate_schemas(
    room: hs.RoomChains,
    solutions,
    num_solutions: int,
    unpruned: np.ndarray,
    samples: int,
    rng: np.random.Generator,
    belief: np.ndarray | None = None,
    guide: np.ndarray | None = None,
) -> SchemaEstimate:
    """Sample g^I of every abstract schema of a room after its found solutions.

    Parameters
    ----------
    room : RoomChains
        The room's chains.
    solutions : array_like of int
        The found solutions, as chain rows of ``room``.
    num_solutions : int
        N, the room's number of solutions.
    unpruned : numpy.ndarray
        (len(room),) mask of the chains a free slot may take.
    samples : int
        Draws per abstract schema on average.
    rng : numpy.random.Generator
        The draws' generator.
    belief : numpy.ndarray, optional
        p(g^A): also estimate the marginal sum_a belief[a] goal_mass[a, s].
    guide : numpy.ndarray, optional
        p(g^A): share the draws out in proportion to it, at least one per placement, so that the
        schemas that carry the marginal get the draws (uniform without it). The allocation changes
        only the variance: every schema's estimate stays unbiased.

    Returns
    -------
    SchemaEstimate
        The estimates and their standard errors.

    Raises
    ------
    ValueError
        When ``unpruned`` is not a (len(room),) mask, or ``solutions`` number outside 1..N-1.
    """
    solutions = np.asarray(solutions, dtype=np.int64)
    plans = sampling_plans(num_solutions, len(solutions))
    unpruned = np.asarray(unpruned, dtype=bool)
    if unpruned.shape != (len(room),):
        raise ValueError(f"unpruned: expected a ({len(room)},) mask, got shape {unpruned.shape}")
    draws = np.full(len(plans.placements), float(samples))
    if guide is not None:
        guide = np.where(plans.placements > 0, np.asarray(guide, dtype=float), 0.0)
        if guide.sum() > 0:
            draws = samples * (plans.placements > 0).sum() * guide / guide.sum()
    placements = plans.placements[plans.abstract]
    per_plan = np.maximum(1, np.ceil(draws[plans.abstract] / placements)).astype(np.int64)
    plan_of_row = np.repeat(np.arange(len(plans)), per_plan)
    rows = len(plan_of_row)
    table = np.empty((rows, num_solutions), dtype=np.int64)
    table[:, : plans.num_found] = solutions[plans.solution[plan_of_row]]
    weight = np.ones(rows)
    index = _CandidateIndex(room, unpruned)
    atoms, relations = room.atoms, room.relations
    every_row = np.arange(rows)[:, None, None]
    for t in range(num_solutions - plans.num_found):
        column = plans.num_found + t
        source = plans.source_column[t][plan_of_row]  # (R, 3, K)
        valid = source >= 0
        shared_chain = table[every_row, np.maximum(source, 0)]
        position = np.maximum(plans.source_position[t][plan_of_row], 0)
        values = np.where(valid, atoms[shared_chain, position], -1)
        required = values[:, :, 0]
        weight[(valid & (values != required[:, :, None])).any(axis=(1, 2))] = 0.0
        pattern = valid[:, :, 0] @ (1 << np.arange(hs.CHAIN_LENGTH))
        draw = rng.random(rows)
        pick = np.zeros(rows, dtype=np.int64)
        for value in np.unique(pattern):
            these = np.flatnonzero(pattern == value)
            if value == 0:
                count = np.full(len(these), len(index.candidates))
                chosen = np.minimum((draw[these] * count).astype(np.int64), count - 1)
            else:
                start, count, order = index.lookup(int(value), required[these])
                offset = np.minimum((draw[these] * count).astype(np.int64), count - 1)
                chosen = order[np.where(count > 0, start + np.maximum(offset, 0), 0)]
            weight[these] *= count
            pick[these] = index.candidates[chosen] if len(index.candidates) else 0
        # REF's exclusion: no relation of a filled chain again, except at the shared nodes
        own = relations[pick]
        used = relations[table[:, :column]].reshape(rows, -1)
        shared = np.where(valid, relations[shared_chain, position], -1).reshape(rows, -1)
        for j in range(hs.CHAIN_LENGTH):
            reused = (own[:, j, None] == used).any(axis=1)
            spared = (own[:, j, None] == shared).any(axis=1)
            weight[reused & ~spared] = 0.0
        table[:, column] = pick
    num_abstract = len(plans.placements)
    share = 1.0 / per_plan[plan_of_row]  # each plan's estimate is the mean of its rows
    abstract = plans.abstract[plan_of_row]
    alive = np.bincount(abstract, weights=weight * share, minlength=num_abstract)
    # the plans of an abstract schema are independent: their variances add
    plan_mean = np.bincount(plan_of_row, weights=weight, minlength=len(plans)) / per_plan
    plan_square = np.bincount(plan_of_row, weights=weight**2, minlength=len(plans)) / per_plan
    plan_var = _mean_variance(plan_mean, plan_square, per_plan)
    alive_se = np.sqrt(np.bincount(plans.abstract, weights=plan_var, minlength=num_abstract))
    goal = room.goal[table]
    cell = abstract[:, None] * hs.NUM_SEQUENCES + room.sequence[table]
    goal_mass = np.bincount(
        cell[goal], weights=np.broadcast_to((weight * share)[:, None], goal.shape)[goal],
        minlength=num_abstract * hs.NUM_SEQUENCES,
    ).reshape(num_abstract, hs.NUM_SEQUENCES)  # fmt: skip
    estimate = SchemaEstimate(alive, alive_se, goal_mass, rows)
    if belief is None:
        return estimate
    return _with_marginal(estimate, room, table, goal, weight, plan_of_row, per_plan, plans, belief)


def _mean_variance(mean, mean_square, n):
    """Variance of a sample mean from the mean and mean square of n draws (ddof 1)."""
    n = np.asarray(n, dtype=float)
    spread = np.maximum(mean_square - mean**2, 0.0) * n / np.maximum(n - 1, 1)
    return np.where(n > 1, spread / n, np.inf)


def _with_marginal(estimate, room, table, goal, weight, plan_of_row, per_plan, plans, belief):
    """Add sum_a belief[a] goal_mass[a, s] and its standard error (plans are independent)."""
    belief = np.asarray(belief, dtype=float)
    rows, slots = table.shape
    # one value per (row, sequence): a row may hold a sequence in several goal slots
    key = (np.arange(rows)[:, None] * hs.NUM_SEQUENCES + room.sequence[table])[goal]
    unique, count = np.unique(key, return_counts=True)
    row, sequence = unique // hs.NUM_SEQUENCES, unique % hs.NUM_SEQUENCES
    value = belief[plans.abstract[plan_of_row[row]]] * weight[row] * count
    cell = plan_of_row[row] * hs.NUM_SEQUENCES + sequence
    size = len(plans) * hs.NUM_SEQUENCES
    n = np.repeat(per_plan, hs.NUM_SEQUENCES)
    mean = np.bincount(cell, weights=value, minlength=size) / n
    square = np.bincount(cell, weights=value**2, minlength=size) / n
    variance = _mean_variance(mean, square, n).reshape(len(plans), hs.NUM_SEQUENCES)
    marginal = mean.reshape(len(plans), hs.NUM_SEQUENCES).sum(axis=0)
    return SchemaEstimate(
        estimate.alive,
        estimate.alive_se,
        estimate.goal_mass,
        estimate.samples,
        marginal,
        np.sqrt(variance.sum(axis=0)),
    )


def check_samples(samples, source: str = "samples") -> int:
    """Check a number of samples.

    Parameters
    ----------
    samples : int
        The value given.
    source : str
        Where it came from, for the error.

    Returns
    -------
    int
        ``samples``.

    Raises
    ------
    ValueError
        Naming ``source``, when ``samples`` is not a whole number >= 2.
    """
    if isinstance(samples, bool) or not isinstance(samples, Integral) or samples < 2:
        raise ValueError(f"{source}: {samples!r} is not a whole number of samples >= 2")
    return int(samples)


class SampledCausalAgent(FaithfulCausalAgent):
    """`FaithfulCausalAgent` with g^I sampled instead of enumerated (``--space sampled``).

    Parameters
    ----------
    ablation : str
        As for `FaithfulCausalAgent`.
    seed : int
        Seeds the agent's generator, which also draws the samples.
    samples : int
        Draws per abstract schema per estimate on average (>= 2).
    **options
        ``top_down``, ``likelihood``, ``scoring``, ``low`` and ``high``, as for
        `FaithfulCausalAgent`.
    """

    MAX_ENUMERATED_SOLUTIONS = 4  # nothing is enumerated: as far as the abstract schemas go

    def __init__(self, ablation: str = "none", seed: int = 0, samples: int = DEFAULT_SAMPLES,
                 **options):  # fmt: skip
        super().__init__(ablation, seed=seed, **options)
        self.samples = check_samples(samples)

    def _instantiate(self) -> None:
        """Record the solutions' chain rows; the estimate is drawn when it is next needed."""
        self.solution_rows = [hs.solution_chain(self.room, a) for a in self.found]
        self.schemas = sampling_plans(self.num_solutions, len(self.found))
        self.to_canonical = np.arange(hs.NUM_SEQUENCES)  # estimates are in room sequence ids
        self._stale = True

    def _kill(self, sequences: np.ndarray) -> None:
        """Mark the estimate stale: pruning changed since it was drawn."""
        if self.schemas is not None and len(sequences):
            self._stale = True

    def sequence_top_down(self) -> np.ndarray:
        """Return eq. 3.11-3.12 as for the exact learner, on the sampled estimate.

        The estimate is redrawn, guided by p(g^A), when pruning changed since the last one.

        Returns
        -------
        numpy.ndarray
            (NUM_SEQUENCES,) unnormalised weights in the room's sequence ids.
        """
        ablated = self.ablation in ("top-down", "no-learning")
        if self.schemas is not None and self._stale and not ablated:
            estimate = estimate_schemas(
                self.room,
                self.solution_rows,
                self.num_solutions,
                ~self.pruned[self.room.sequence],
                self.samples,
                self.rng,
                guide=self.abstract_belief(),
            )
            self.goal_mass, self.alive_per_abstract = estimate.goal_mass, estimate.alive
            self._stale = False
        return super().sequence_top_down()
