"""The authors' causal hypothesis space (section 3.2), built by vectorised joins over arrays.

Every table here is a numpy array; nothing recurses over Python objects.

- **Causal relations** (eq. 3.2-3.4): (precondition, action, attribute, fluent transition).
  Attributes are position (the seven lever positions and the door) x colour (grey, white);
  actions push and pull (the door is never pulled); transitions 1->0 and 0->1; the
  precondition is none or one of the 16 attributes in state 0 or 1. 60 *atoms* (attribute,
  action, transition) x 33 preconditions = 1,980 relations (the authors' code, REF).
- **Causal chains** (eq. 3.5): three relations joined by precondition (relation k+1's
  precondition is relation k's attribute in the state relation k leaves it in; the first has
  none): 60^3 = 216,000 chains, held as a (216000, 3) table of relation indices.
- **Room-entry colour pruning** (REF): a chain that binds a position to a colour the room does
  not show is removed; 30^3 = 27,000 chains survive in every room (each position shows one
  colour; the door is taken to be grey: either choice leaves the same count).
- **Goal chains**: chains with a subchain that opens the door (door, push, 0->1): 2,611 of the
  27,000 (REF's planner counts a chain when the door opens in it; a chain that opens the door
  twice counts too), in 15^3 - 14^3 = 631 distinct action sequences.
- **Abstract schemas** g^A (REF's generator): graphs made of N three-node chains over
  2N + 1 node ids, one of them the base chain 0 -> 1 -> 2, kept when connected, acyclic,
  with node ids 0..k-1, every root-to-leaf path of exactly three nodes and at least N such
  paths, then reduced up to isomorphism: 6 for N = 2, 21 for N = 3. As in REF, the extra
  chains number 1..N-1, so one N = 3 class (the "bow tie" a, c -> m -> b, d) is represented by
  two chains and never instantiated.
- **Instantiated schemas** g^I (REF's constraint rules): for each abstract schema and each
  placement of the solutions found in its chain slots, the free slots are filled in slot order
  by joining the chain table on the columns of the nodes they share with filled slots (equal
  atoms), under REF's exclusion constraint: a free chain may not reuse a relation (precondition
  included) of an already-filled chain, except the relations at the nodes it shares.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

NUM_LEVERS = 7
DOOR = NUM_LEVERS  # position index of the door among the attribute positions
NUM_ATTRIBUTE_POSITIONS = NUM_LEVERS + 1
GREY, WHITE = 0, 1
PUSH, PULL = 0, 1
ONE_TO_ZERO, ZERO_TO_ONE = 0, 1  # a transition's index is also the state it leaves behind
CHAIN_LENGTH = 3
PUSH_DOOR_ACTION = 2 * NUM_LEVERS  # the environment's action 14
NUM_ACTIONS = 2 * NUM_LEVERS + 1
NUM_SEQUENCES = NUM_ACTIONS**CHAIN_LENGTH


def _atoms() -> np.ndarray:
    """(60, 4) table of (position, colour, action, transition); door pulls are excluded."""
    rows = [
        (p, c, a, t)
        for p, c, a, t in itertools.product(
            range(NUM_ATTRIBUTE_POSITIONS), (GREY, WHITE), (PUSH, PULL), (ONE_TO_ZERO, ZERO_TO_ONE)
        )
        if not (p == DOOR and a == PULL)
    ]
    return np.array(rows, dtype=np.int16)


ATOMS = _atoms()
ATOM_POSITION, ATOM_COLOUR, ATOM_ACTION, ATOM_TRANSITION = ATOMS.T
ATOM_ATTRIBUTE = ATOM_POSITION * 2 + ATOM_COLOUR  # 16 attributes
# the environment's action for each atom: push p -> p, pull p -> 7 + p, push door -> 14
ATOM_ENV_ACTION = np.where(
    ATOM_POSITION == DOOR, PUSH_DOOR_ACTION, ATOM_POSITION + NUM_LEVERS * ATOM_ACTION
).astype(np.int16)
# state the atom leaves its attribute in, as a precondition code attribute * 2 + state
ATOM_POSTCONDITION = (ATOM_ATTRIBUTE * 2 + ATOM_TRANSITION).astype(np.int16)
OPENS_DOOR = (ATOM_POSITION == DOOR) & (ATOM_TRANSITION == ZERO_TO_ONE)
NO_PRECONDITION = -1


@dataclass(frozen=True)
class RelationTable:
    """The 1,980 causal relations (eq. 3.2-3.4), one row each.

    Attributes
    ----------
    precondition : numpy.ndarray
        (1980,) int16 precondition code, attribute * 2 + state (-1: none).
    atom : numpy.ndarray
        (1980,) int16 row of `ATOMS`: the relation's (position, colour, action, transition).
    """

    precondition: np.ndarray
    atom: np.ndarray

    def __len__(self) -> int:
        """Return the number of relations."""
        return len(self.atom)


@lru_cache(maxsize=1)
def causal_relations() -> RelationTable:
    """Return every (precondition, atom) pair: 33 preconditions x 60 atoms (eq. 3.2-3.4).

    Returns
    -------
    RelationTable
        The 1,980 relations, cached: built once per process.
    """
    preconditions = np.arange(NO_PRECONDITION, 2 * len(np.unique(ATOM_ATTRIBUTE)))
    pre, atom = np.meshgrid(preconditions, np.arange(len(ATOMS)), indexing="ij")
    return RelationTable(pre.ravel().astype(np.int16), atom.ravel().astype(np.int16))


def _join_by_precondition(prefix_last_atom: np.ndarray, relations: RelationTable):
    """For each chain prefix, every relation whose precondition is the prefix's postcondition.

    Returns (prefix row, relation index) pairs: a sort-merge join on the precondition code.
    """
    order = np.argsort(relations.precondition, kind="stable")
    keys = relations.precondition[order]
    wanted = ATOM_POSTCONDITION[prefix_last_atom]
    start = np.searchsorted(keys, wanted, side="left")
    stop = np.searchsorted(keys, wanted, side="right")
    counts = stop - start
    rows = np.repeat(np.arange(len(wanted)), counts)
    offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return rows, order[np.repeat(start, counts) + offsets]


@lru_cache(maxsize=1)
def causal_chains() -> np.ndarray:
    """Return every three-step chain, its relations joined by precondition (eq. 3.5).

    Returns
    -------
    numpy.ndarray
        (216000, 3) int16 relation indices into `causal_relations()`, cached.
    """
    relations = causal_relations()
    chains = np.flatnonzero(relations.precondition == NO_PRECONDITION)[:, None]
    for _ in range(CHAIN_LENGTH - 1):
        rows, extension = _join_by_precondition(relations.atom[chains[:, -1]], relations)
        chains = np.hstack([chains[rows], extension[:, None]])
    return chains.astype(np.int16)


def observed_colours(lever_colours, door_colour: int = GREY) -> np.ndarray:
    """Return the colour of each attribute position (7 levers + door) as the room shows it.

    Parameters
    ----------
    lever_colours : array_like of bool
        The observation's 7 grey flags, one per lever position.
    door_colour : int
        `GREY` or `WHITE`; the learner takes the door to be grey.

    Returns
    -------
    numpy.ndarray
        (8,) int16 colours, `GREY` or `WHITE`.

    Raises
    ------
    ValueError
        When ``lever_colours`` does not hold 7 flags.
    """
    grey = np.asarray(lever_colours, dtype=bool)
    if grey.shape != (NUM_LEVERS,):
        raise ValueError(f"lever_colours: expected {NUM_LEVERS} flags, got shape {grey.shape}")
    return np.append(np.where(grey, GREY, WHITE), door_colour).astype(np.int16)


@dataclass(frozen=True)
class RoomChains:
    """The chains that survive one room's colour pruning, with their derived columns.

    Attributes
    ----------
    colours : tuple of int
        The room's colour per attribute position (see `observed_colours`).
    chain_ids : numpy.ndarray
        (C,) indices into `causal_chains()`.
    relations : numpy.ndarray
        (C, 3) relation indices of each chain.
    atoms : numpy.ndarray
        (C, 3) atom rows of each chain.
    sequence : numpy.ndarray
        (C,) action-sequence id a0 * 225 + a1 * 15 + a2 of each chain.
    goal : numpy.ndarray
        (C,) whether the chain opens the door.
    """

    colours: tuple
    chain_ids: np.ndarray
    relations: np.ndarray
    atoms: np.ndarray
    sequence: np.ndarray
    goal: np.ndarray

    def __len__(self) -> int:
        """Return the number of chains kept."""
        return len(self.chain_ids)

    @property
    def nbytes(self) -> int:
        """Bytes held by the tables (what `howwhy openlock space` reports)."""
        return sum(
            a.nbytes for a in (self.chain_ids, self.relations, self.atoms, self.sequence, self.goal)
        )


def sequence_ids(actions: np.ndarray) -> np.ndarray:
    """Return the action-sequence ids of environment action triples.

    Parameters
    ----------
    actions : array_like of int
        (..., 3) environment actions (0-14).

    Returns
    -------
    numpy.ndarray
        (...) ids a0 * 225 + a1 * 15 + a2, the index into `SEQUENCE_ACTIONS`.
    """
    actions = np.asarray(actions, dtype=np.int32)
    return (actions[..., 0] * NUM_ACTIONS + actions[..., 1]) * NUM_ACTIONS + actions[..., 2]


SEQUENCE_ACTIONS = np.stack(
    np.unravel_index(np.arange(NUM_SEQUENCES), (NUM_ACTIONS,) * CHAIN_LENGTH), axis=1
).astype(np.int16)


@lru_cache(maxsize=32)
def _room_chains(colours: tuple) -> RoomChains:
    chains = causal_chains()
    atoms = causal_relations().atom[chains]
    colour = np.asarray(colours, dtype=np.int16)
    keep = (ATOM_COLOUR[atoms] == colour[ATOM_POSITION[atoms]]).all(axis=1)
    ids = np.flatnonzero(keep).astype(np.int32)
    kept_atoms = atoms[ids]
    return RoomChains(
        colours,
        ids,
        chains[ids],
        kept_atoms,
        sequence_ids(ATOM_ENV_ACTION[kept_atoms]).astype(np.int32),
        OPENS_DOOR[kept_atoms].any(axis=1),
    )


def room_chains(lever_colours, door_colour: int = GREY) -> RoomChains:
    """Apply the room-entry colour pruning (REF): keep chains whose bound colours the room shows.

    Parameters
    ----------
    lever_colours : array_like of bool
        The observation's 7 grey flags.
    door_colour : int
        The colour the door is taken to have (either leaves the same count).

    Returns
    -------
    RoomChains
        The 27,000 chains kept, cached per colour pattern.
    """
    return _room_chains(tuple(int(c) for c in observed_colours(lever_colours, door_colour)))


def solution_chain(room: RoomChains, actions) -> int:
    """Return the row in ``room`` of the chain that a found solution executes.

    Levers go 1 -> 0 when pushed (REF's convention: pulled = 1), the door 0 -> 1 when it opens,
    so one chain matches the actions.

    Parameters
    ----------
    room : RoomChains
        The room's chains.
    actions : array_like of int
        The solution's three environment actions.

    Returns
    -------
    int
        The chain's row in ``room``.

    Raises
    ------
    ValueError
        Naming the actions, when not exactly one chain matches them.
    """
    actions = np.asarray(actions)
    transitions = np.where(actions == PUSH_DOOR_ACTION, ZERO_TO_ONE, ONE_TO_ZERO)
    match = (ATOM_ENV_ACTION[room.atoms] == actions).all(axis=1) & (
        ATOM_TRANSITION[room.atoms] == transitions
    ).all(axis=1)
    rows = np.flatnonzero(match)
    if len(rows) != 1:
        raise ValueError(f"solution actions {actions.tolist()}: {len(rows)} chains match, not 1")
    return int(rows[0])


# ---------------------------------------------------------------------------------------------
# abstract schemas (REF's generator, vectorised over candidate graphs)


@dataclass(frozen=True)
class AbstractSchemas:
    """The abstract schemas g^A for rooms with N solutions.

    Attributes
    ----------
    num_solutions : int
        N.
    chains : tuple of numpy.ndarray
        Per schema, (k, 3) node ids of its three-node chains, the base chain first.
    adjacency : tuple of numpy.ndarray
        Per schema, its (nodes, nodes) int8 adjacency matrix.
    """

    num_solutions: int
    chains: tuple
    adjacency: tuple  # (nodes, nodes) int8 per schema

    def __len__(self) -> int:
        """Return the number of abstract schemas."""
        return len(self.chains)


def _candidate_chains(num_nodes: int) -> np.ndarray:
    """Every three-node chain a -> b -> c over the node ids (a may equal c), base chain first."""
    rows = [
        (a, b, c)
        for a, b, c in itertools.product(range(num_nodes), repeat=3)
        if a != b and b != c and (a, b, c) != (0, 1, 2)
    ]
    return np.array([(0, 1, 2), *rows], dtype=np.int8)


def _valid_graphs(adjacency: np.ndarray, present: np.ndarray, num_solutions: int) -> np.ndarray:
    """REF's checks on a batch of graphs: ids 0..k-1, connected, acyclic, equal depth, paths."""
    count, nodes, _ = adjacency.shape
    ids_ok = (present.sum(axis=1) - 1) == np.where(
        present.any(axis=1), nodes - 1 - np.argmax(present[:, ::-1], axis=1), -1
    )
    # batched matmul in float32 (exact: path counts of these small graphs stay far below 2**24)
    a = adjacency.astype(np.float32)
    reach = ((a + a.transpose(0, 2, 1)) > 0).astype(np.float32) + np.eye(nodes, dtype=np.float32)
    for _ in range(int(np.ceil(np.log2(nodes))) + 1):  # squaring: walks of length >= nodes
        reach = ((reach @ reach) > 0).astype(np.float32)
    first = np.argmax(present, axis=1)
    from_first = reach[np.arange(count), first]
    connected = ((from_first > 0) | ~present).all(axis=1)
    powers = [a]
    for _ in range(nodes):
        powers.append(powers[-1] @ a)
    acyclic = ~np.any(np.stack([np.trace(p, axis1=1, axis2=2) for p in powers]), axis=0)
    roots = present & (a.sum(axis=1) == 0)
    leaves = present & (a.sum(axis=2) == 0)
    pair = roots[:, :, None] & leaves[:, None, :]
    other_lengths = sum((p * pair).sum(axis=(1, 2)) for k, p in enumerate(powers) if k != 1)
    paths = (powers[1] * pair).sum(axis=(1, 2))
    return ids_ok & connected & acyclic & (other_lengths == 0) & (paths >= num_solutions)


def grown_schemas(num_solutions: int) -> AbstractSchemas:
    """Generate the abstract schemas for N = 4 (5-lever rooms), this toolkit's generator.

    Neither the dissertation nor REF defines N = 4. REF's generator tries every combination of
    N - 1 extra chains over 2N + 1 node ids, which is 31.6 million combinations for N = 4. The
    same classes come from growing graphs one chain at a time, deduplicated up to isomorphism
    after each step: a graph first reached with k chains is kept with those k chains (REF: fewer
    chains first), and a graph that is cyclic or has a four-node path is dropped as it appears
    (adding chains never removes either). The final checks are REF's. For N = 2 and 3 this gives
    REF's 6 and 21 classes in REF's order with REF's chain counts (tested); for N = 4 it gives 124
    classes, 117 of them represented by four chains. Where a graph has more root-to-leaf paths
    than chains, the chains kept are the first found by this growth, not necessarily REF's
    choice.

    Parameters
    ----------
    num_solutions : int
        N, the room's number of solutions.

    Returns
    -------
    AbstractSchemas
        The classes, fewer chains first.
    """
    # networkx: 85 ms, which `howwhy openlock --help` (it reads this module) need not pay; the
    # generator runs once per process
    import networkx as nx

    max_nodes = 2 * num_solutions + 1
    seen: dict = {}

    def invariant(graph) -> tuple:
        return tuple(sorted((graph.in_degree(v), graph.out_degree(v)) for v in graph))

    def is_new(graph) -> bool:
        same = seen.setdefault(invariant(graph), [])
        if any(nx.is_isomorphic(graph, other) for other in same):
            return False
        same.append(graph)
        return True

    base = nx.DiGraph([(0, 1), (1, 2)])
    is_new(base)
    layers = [[(base, ((0, 1, 2),))]]
    for _ in range(1, num_solutions):
        grown = []
        for graph, chains in layers[-1]:
            nodes = graph.number_of_nodes()
            for chain in itertools.product(range(nodes + 3), repeat=3):
                fresh = [v for i, v in enumerate(chain) if v >= nodes and v not in chain[:i]]
                if fresh != list(range(nodes, nodes + len(fresh))):
                    continue  # new nodes take the next ids in order of appearance: one labelling
                a, b, c = chain
                if a == b or b == c or chain in chains or nodes + len(fresh) > max_nodes:
                    continue
                candidate = graph.copy()
                candidate.add_edges_from([(a, b), (b, c)])
                if not nx.is_directed_acyclic_graph(candidate):
                    continue
                if nx.dag_longest_path_length(candidate) > CHAIN_LENGTH - 1:
                    continue
                if is_new(candidate):
                    grown.append((candidate, (*chains, chain)))
        layers.append(grown)
    kept_chains, kept_adjacency = [], []
    for graph, chains in (entry for layer in layers for entry in layer):
        adjacency = np.zeros((1, max_nodes, max_nodes), dtype=np.int8)
        for u, v in graph.edges:
            adjacency[0, u, v] = 1
        present = (adjacency.sum(axis=1) + adjacency.sum(axis=2)) > 0
        if _valid_graphs(adjacency, present, num_solutions)[0]:
            kept_chains.append(np.array(chains, dtype=np.int8))
            kept_adjacency.append(adjacency[0])
    return AbstractSchemas(num_solutions, tuple(kept_chains), tuple(kept_adjacency))


@lru_cache(maxsize=4)
def abstract_schemas(num_solutions: int) -> AbstractSchemas:
    """Generate the abstract schemas g^A as REF does.

    REF's generator keeps connected, acyclic, equal-depth graphs up to isomorphism (6 for N = 2,
    21 for N = 3); for N = 4 (5-lever rooms) this toolkit's equivalent growth, `grown_schemas`,
    gives 124.

    Parameters
    ----------
    num_solutions : int
        N: 2, 3 or 4.

    Returns
    -------
    AbstractSchemas
        The classes in REF's order, cached.

    Raises
    ------
    ValueError
        When ``num_solutions`` is not 2, 3 or 4.
    """
    import networkx as nx  # 85 ms (see grown_schemas)

    if num_solutions == 4:
        return grown_schemas(num_solutions)
    if not 2 <= num_solutions <= 3:
        raise ValueError(
            f"num_solutions: the generator is defined for 2, 3 or 4 solutions, got {num_solutions}"
        )
    nodes = 2 * num_solutions + 1
    candidates = _candidate_chains(nodes)
    base, others = candidates[0], np.arange(1, len(candidates))
    kept_chains, kept_adjacency, kept_graphs, seen = [], [], {}, set()
    for extra in range(1, num_solutions):  # REF: 1..N-1 extra chains, fewer first
        combos = np.array(list(itertools.combinations(others, extra)), dtype=np.int32)
        chains = np.concatenate(
            [np.broadcast_to(base, (len(combos), 1, 3)), candidates[combos]], axis=1
        )
        adjacency = np.zeros((len(combos), nodes, nodes), dtype=np.int8)
        rows = np.repeat(np.arange(len(combos)), chains.shape[1] * 2)
        heads = chains[:, :, :2].reshape(len(combos), -1).ravel()
        tails = chains[:, :, 1:].reshape(len(combos), -1).ravel()
        adjacency[rows, heads, tails] = 1
        present = (adjacency.sum(axis=1) + adjacency.sum(axis=2)) > 0
        valid = np.flatnonzero(_valid_graphs(adjacency, present, num_solutions))
        # an isomorphism invariant (sorted in/out degrees) narrows the exact checks
        degrees = np.stack([adjacency[valid].sum(axis=1), adjacency[valid].sum(axis=2)], axis=2)
        for row, index in enumerate(valid):
            labelled = adjacency[index].tobytes()
            if labelled in seen:  # the same labelled graph again: isomorphic to one seen
                continue
            seen.add(labelled)
            invariant = tuple(sorted(map(tuple, degrees[row].tolist())))
            graph = nx.DiGraph([tuple(e) for e in np.argwhere(adjacency[index])])
            same = kept_graphs.setdefault(invariant, [])
            if any(nx.is_isomorphic(graph, other) for other in same):
                continue
            same.append(graph)
            kept_chains.append(chains[index].astype(np.int8))
            kept_adjacency.append(adjacency[index])
    return AbstractSchemas(num_solutions, tuple(kept_chains), tuple(kept_adjacency))


# ---------------------------------------------------------------------------------------------
# instantiated schemas: one vectorised join per free chain slot


def placements(num_slots: int, num_found: int) -> list[tuple[int, ...]]:
    """Return REF's mappings: every way to put the found solutions into a schema's chain slots.

    Parameters
    ----------
    num_slots : int
        The schema's chain slots (N).
    num_found : int
        The solutions found so far (F).

    Returns
    -------
    list of tuple of int
        Sorted; per slot, the found solution (0..F-1) it holds, or -1 for a free slot.
    """
    seen = set()
    for order in itertools.permutations(range(num_slots)):
        seen.add(tuple(s if s < num_found else -1 for s in order))
    return sorted(seen)


_DIRECT_EXCLUSION_PAIRS = 200_000  # below this many (row, candidate) pairs no index is built


def _expand(counts: np.ndarray):
    """(parent row, offset within the parent's range) of every pair, as int32 where it fits."""
    total = int(counts.sum())
    dtype = np.int32 if total < 2**31 and len(counts) < 2**31 else np.int64
    rows = np.repeat(np.arange(len(counts), dtype=dtype), counts)
    first = (np.cumsum(counts) - counts).astype(dtype)
    return rows, np.arange(total, dtype=dtype) - first[rows], first


def _candidate_order(room: RoomChains, candidates, positions: tuple, cache: dict):
    """Return the candidates sorted by their atoms at ``positions``, with the sorted keys.

    Cached per build: a few position sets recur. The inverted index (relation * C + place in
    that order) is built separately, by `_relation_index`, only for joins large enough to need
    it (see `_fill_slot`).
    """
    if positions not in cache:
        if positions:
            columns = room.atoms[candidates][:, list(positions)].astype(np.int64)
            keys = (columns * len(ATOMS) ** np.arange(len(positions))).sum(axis=1)
            order = np.argsort(keys, kind="stable")
            sorted_keys = keys[order]
        else:
            order, sorted_keys = np.arange(len(candidates)), None
        cache[positions] = (order, sorted_keys)
    return cache[positions]


def _relation_index(room: RoomChains, candidates, order, positions: tuple, cache: dict):
    """Sorted codes relation * C + place in ``order`` of every relation each candidate holds."""
    key = ("index", positions)
    if key not in cache:
        held = room.relations[candidates[order]].astype(np.int64)
        size = len(candidates)
        cache[key] = np.sort((held * size + np.arange(size)[:, None]).ravel())  # repeats: harmless
    return cache[key]


def _fill_slot(table, slot, filled, schema_chains, room: RoomChains, candidates, cache=None):
    """Extend every row of ``table`` by the candidate chains allowed in ``slot``.

    A sort-merge join: candidates sorted by their atoms at the nodes the slot shares, each row
    a range of them. REF's exclusion (no relation of a filled chain again, except those at
    the shared nodes) is applied through an inverted index from relation to the sorted
    candidates that hold it: per row, only the few excluded relations are looked up, so no
    (row x candidate) table of relations is built (joins under `_DIRECT_EXCLUSION_PAIRS`
    pairs compare each pair directly: there the index would cost more than it saves).
    """
    cache = {} if cache is None else cache
    constraints = [
        (j, g, i)
        for j in range(CHAIN_LENGTH)
        for g in filled
        for i in range(CHAIN_LENGTH)
        if schema_chains[slot][j] == schema_chains[g][i]
    ]
    atoms = room.atoms
    if constraints:
        positions = sorted({j for j, _, _ in constraints})
        required = np.full((len(table), len(positions)), -1, dtype=np.int32)
        consistent = np.ones(len(table), dtype=bool)
        for j, g, i in constraints:
            column = positions.index(j)
            value = atoms[table[:, g], i]
            clash = (required[:, column] >= 0) & (required[:, column] != value)
            consistent &= ~clash
            required[:, column] = value
        table, required = table[consistent], required[consistent]
        order, sorted_keys = _candidate_order(room, candidates, tuple(positions), cache)
        wanted = (required.astype(np.int64) * len(ATOMS) ** np.arange(len(positions))).sum(axis=1)
        start = np.searchsorted(sorted_keys, wanted, side="left")
        counts = np.searchsorted(sorted_keys, wanted, side="right") - start
    else:
        positions = []
        order, _ = _candidate_order(room, candidates, (), cache)
        start = np.zeros(len(table), dtype=np.int64)
        counts = np.full(len(table), len(candidates), dtype=np.int64)
    if len(table) == 0 or counts.sum() == 0:
        return table[:0]
    # each row's excluded relations: those of its filled chains, less the shared nodes' ones
    used = room.relations[table[:, filled]].reshape(len(table), -1).astype(np.int64)
    if constraints:
        shared = np.stack([room.relations[table[:, g], i] for _, g, i in constraints], axis=1)
        used[(used[:, :, None] == shared[:, None, :]).any(axis=2)] = -1
    size = len(candidates)
    rows, offsets, first = _expand(counts)
    if len(rows) <= _DIRECT_EXCLUSION_PAIRS:  # small join: compare each pair directly
        own = room.relations[candidates[order[start[rows] + offsets]]]
        excluded = used[rows]
        keep = ~(own[:, :, None] == excluded[:, None, :]).any(axis=(1, 2))
    else:
        index = _relation_index(room, candidates, order, tuple(positions), cache)
        parent, column = np.nonzero(used >= 0)
        relation = used[parent, column]
        low = np.searchsorted(index, relation * size + start[parent], side="left")
        high = np.searchsorted(index, relation * size + start[parent] + counts[parent])
        hit_parent, hit_offset, _ = _expand(high - low)
        hit_position = index[low[hit_parent] + hit_offset] % size
        keep = np.ones(len(rows), dtype=bool)
        parent = parent[hit_parent]
        keep[first[parent] + (hit_position - start[parent])] = False
    rows, offsets = rows[keep], offsets[keep]
    out = table[rows]
    out[:, slot] = candidates[order[start[rows] + offsets]]
    return out


def instantiation_tables(schemas: AbstractSchemas, room: RoomChains, solutions, excluded):
    """Yield the instantiated schemas g^I, one table per abstract schema and placement.

    Parameters
    ----------
    schemas : AbstractSchemas
        The room's abstract schemas.
    room : RoomChains
        The room's chains.
    solutions : sequence of int
        The found solutions, as rows of ``room``.
    excluded : array_like of bool or None
        Mask of pruned chains, never used in a free slot.

    Yields
    ------
    index : int
        The abstract schema's id.
    table : numpy.ndarray
        (M, N) chain rows of ``room``, one g^I per row.
    """
    solutions = [int(s) for s in solutions]
    allowed = np.ones(len(room), dtype=bool) if excluded is None else ~np.asarray(excluded)
    candidates = np.flatnonzero(allowed).astype(np.int32)
    cache: dict = {}  # the candidates' sort orders, shared by every slot of this build
    for index, chains in enumerate(schemas.chains):
        if len(chains) != schemas.num_solutions:  # REF skips these (see the module docstring)
            continue
        for placement in placements(len(chains), len(solutions)):
            table = np.full((1, len(chains)), -1, dtype=np.int32)
            filled = [k for k, s in enumerate(placement) if s >= 0]
            for k in filled:
                table[:, k] = solutions[placement[k]]
            for slot in range(len(chains)):
                if placement[slot] >= 0 or len(table) == 0:
                    continue
                table = _fill_slot(table, slot, filled, chains, room, candidates, cache)
                filled = [*filled, slot]
            yield index, table


def instantiate(schemas: AbstractSchemas, room: RoomChains, solutions, excluded=None):
    """Return every g^I consistent with the found ``solutions``, as in REF.

    Abstract schemas represented by fewer than N chains are skipped, as REF does; a g^I reached
    through two placements is listed twice, as REF lists it.

    Parameters
    ----------
    schemas : AbstractSchemas
        The room's abstract schemas.
    room : RoomChains
        The room's chains.
    solutions : sequence of int
        The found solutions, as rows of ``room``.
    excluded : array_like of bool, optional
        Mask of pruned chains, never used in a free slot (REF excludes the trial's pruned
        chains).

    Returns
    -------
    rows : numpy.ndarray
        (M, N) int32 chain rows of ``room``.
    owners : numpy.ndarray
        (M,) int16 abstract schema id of each row.
    """
    tables, owners = [], []
    for index, table in instantiation_tables(schemas, room, solutions, excluded):
        tables.append(table)
        owners.append(np.full(len(table), index, dtype=np.int16))
    if not tables:
        return np.empty((0, schemas.num_solutions), dtype=np.int32), np.empty(0, dtype=np.int16)
    return np.concatenate(tables), np.concatenate(owners)


def count_instantiated(schemas: AbstractSchemas, room: RoomChains, solutions, excluded=None):
    """Count ``len(instantiate(...)[0])`` without holding every table at once.

    Parameters
    ----------
    schemas : AbstractSchemas
        The room's abstract schemas.
    room : RoomChains
        The room's chains.
    solutions : sequence of int
        The found solutions, as rows of ``room``.
    excluded : array_like of bool, optional
        Mask of pruned chains, as for `instantiate`.

    Returns
    -------
    int
        The number of g^I.
    """
    return sum(len(t) for _, t in instantiation_tables(schemas, room, solutions, excluded))


@dataclass(frozen=True)
class CollapsedSchemas:
    """Instantiated schemas collapsed by what the learner can see of them, with multiplicity.

    Rows group g^I by abstract schema and, per slot, action sequence and goal flag: exact for the
    learner, whose pruning, bottom-up likelihood and planner see a chain only through its action
    sequence and whether it opens the door.

    Attributes
    ----------
    abstract : numpy.ndarray
        (R,) abstract schema id.
    sequences : numpy.ndarray
        (R, N) action-sequence id per slot.
    goal : numpy.ndarray
        (R, N) bool, whether the slot's chain opens the door.
    count : numpy.ndarray
        (R,) instantiated schemas behind each row.
    total : int
        The number of g^I, ``count.sum()``.
    """

    abstract: np.ndarray  # (R,) abstract schema id
    sequences: np.ndarray  # (R, N) action-sequence id per slot
    goal: np.ndarray  # (R, N) bool
    count: np.ndarray  # (R,) instantiated schemas behind each row
    total: int

    @property
    def nbytes(self) -> int:
        """Bytes held by the tables."""
        return sum(a.nbytes for a in (self.abstract, self.sequences, self.goal, self.count))


_CODES = 2 * NUM_SEQUENCES  # sequence * 2 + goal flag


def _collapse_keys(code: np.ndarray, index: int, table: np.ndarray) -> np.ndarray:
    """Key (abstract id, code of each slot) of each row; ``code``: sequence * 2 + goal per chain."""
    key = np.full(len(table), index, dtype=np.int64)
    for column in range(table.shape[1]):
        key *= _CODES
        key += code[table[:, column]]
    return key


def collapse_tables(room: RoomChains, tables, num_slots: int) -> CollapsedSchemas:
    """Group instantiated schemas that no decision of the learner can tell apart.

    Each table is reduced to unique keys with counts as it comes, so the full list of g^I is
    never held at once.

    Parameters
    ----------
    room : RoomChains
        The room the tables' chain rows refer to.
    tables : iterable of (int, numpy.ndarray)
        (abstract id, rows) pairs, as `instantiation_tables` yields them.
    num_slots : int
        N, the chain slots per row.

    Returns
    -------
    CollapsedSchemas
        The groups and their counts.
    """
    keys, counts, total = [], [], 0
    code = room.sequence.astype(np.int64) * 2 + room.goal
    for index, table in tables:
        total += len(table)
        unique, count = np.unique(_collapse_keys(code, index, table), return_counts=True)
        keys.append(unique)
        counts.append(count)
    if not keys:
        empty = np.empty((0, num_slots))
        return CollapsedSchemas(
            np.empty(0, np.int16), empty.astype(np.int32), empty.astype(bool),
            np.empty(0, np.int64), 0,
        )  # fmt: skip
    unique, inverse = np.unique(np.concatenate(keys), return_inverse=True)
    count = np.bincount(inverse.ravel(), weights=np.concatenate(counts)).astype(np.int64)
    codes = np.empty((len(unique), num_slots), dtype=np.int64)
    rest = unique
    for column in range(num_slots - 1, -1, -1):
        codes[:, column] = rest % _CODES
        rest = rest // _CODES
    return CollapsedSchemas(
        rest.astype(np.int16),
        (codes // 2).astype(np.int32),
        (codes % 2).astype(bool),
        count,
        total,
    )


@lru_cache(maxsize=16)
def collapsed_instantiation(colours: tuple, solutions: tuple, num_solutions: int):
    """Return the collapsed g^I of a room's colours after its found solutions, cached.

    Every agent that finds the same solutions in the same room shares the build. Chains pruned
    before a solution are applied afterwards, by masking rows: the same rows as excluding them.

    Parameters
    ----------
    colours : tuple of int
        The room's colours (see `observed_colours`).
    solutions : tuple of int
        The found solutions, as chain rows of that room.
    num_solutions : int
        N, the room's number of solutions.

    Returns
    -------
    CollapsedSchemas
        The collapsed g^I, sequence ids in that room's labelling.
    """
    room = _room_chains(colours)
    tables = instantiation_tables(abstract_schemas(num_solutions), room, solutions, None)
    return collapse_tables(room, tables, num_solutions)


def _action_map(position_map: np.ndarray) -> np.ndarray:
    """Environment action -> action under a map of lever positions (the door stays)."""
    levers = position_map[:NUM_LEVERS]
    return np.concatenate([levers, levers + NUM_LEVERS, [PUSH_DOOR_ACTION]]).astype(np.int32)


@dataclass(frozen=True)
class Relabelling:
    """A room mapped onto its canonical room (see `canonical_relabelling`).

    Attributes
    ----------
    colours : tuple of int
        The canonical room's colours.
    solutions : tuple of int
        The found solutions as chain rows of the canonical room.
    room_to_canonical : numpy.ndarray
        (NUM_SEQUENCES,) the canonical sequence id of each of the room's sequence ids.
    """

    colours: tuple  # the canonical room's colours
    solutions: tuple  # the found solutions as chain rows of the canonical room
    room_to_canonical: np.ndarray  # (NUM_SEQUENCES,) room sequence id -> canonical id


def canonical_relabelling(colours, solutions) -> Relabelling:
    """Relabel lever positions so that rooms with the same pattern share one g^I build.

    Rooms differ only in which positions are grey; relabelling positions (solution levers first
    in order of appearance, then the other grey ones, then the white ones) maps the room's chain
    space onto a canonical room's.

    Parameters
    ----------
    colours : array_like of int
        The room's colour per attribute position.
    solutions : sequence of sequence of int
        The found solutions' environment action triples.

    Returns
    -------
    Relabelling
        The canonical room and the map onto it.
    """
    colours = np.asarray(colours, dtype=np.int16)
    order: list[int] = []
    for actions in solutions:
        for action in actions:
            if action != PUSH_DOOR_ACTION and action % NUM_LEVERS not in order:
                order.append(int(action % NUM_LEVERS))
    order += [p for p in range(NUM_LEVERS) if colours[p] == GREY and p not in order]
    order += [p for p in range(NUM_LEVERS) if colours[p] != GREY and p not in order]
    to_canonical = np.empty(NUM_ATTRIBUTE_POSITIONS, dtype=np.int32)
    to_canonical[order] = np.arange(NUM_LEVERS)
    to_canonical[DOOR] = DOOR
    canonical_colours = tuple(int(c) for c in colours[np.argsort(to_canonical)])
    forward = _action_map(to_canonical)
    canonical_room = _room_chains(canonical_colours)
    rows = tuple(
        solution_chain(canonical_room, forward[np.asarray(actions)]) for actions in solutions
    )
    return Relabelling(
        canonical_colours, rows, sequence_ids(forward[SEQUENCE_ACTIONS]).astype(np.int64)
    )


def room_instantiation(colours, solutions, num_solutions: int) -> CollapsedSchemas:
    """Return `collapsed_instantiation` for a room, built on its canonical room.

    Parameters
    ----------
    colours : array_like of int
        The room's colour per attribute position.
    solutions : sequence of sequence of int
        The found solutions' environment action triples.
    num_solutions : int
        N, the room's number of solutions.

    Returns
    -------
    CollapsedSchemas
        The collapsed g^I, sequence ids in the room's own labelling.
    """
    relabelling = canonical_relabelling(colours, solutions)
    canonical = collapsed_instantiation(relabelling.colours, relabelling.solutions, num_solutions)
    back = np.empty(NUM_SEQUENCES, dtype=np.int32)
    back[relabelling.room_to_canonical] = np.arange(NUM_SEQUENCES)
    return CollapsedSchemas(
        canonical.abstract,
        back[canonical.sequences],
        canonical.goal,
        canonical.count,
        canonical.total,
    )


def clear_caches() -> None:
    """Forget the cached relations, chains, rooms and schemas (a benchmark times a cold build)."""
    for cached in (causal_relations, causal_chains, _room_chains, abstract_schemas):
        cached.cache_clear()


def space_sizes(lever_colours, num_solutions: int, first_solution) -> dict:
    """Return the sizes that `howwhy openlock space` prints.

    g^I is counted after the room's first solution, with only the room-entry colour pruning
    applied before it.

    Parameters
    ----------
    lever_colours : array_like of bool
        The room's 7 grey flags.
    num_solutions : int
        N, the room's number of solutions.
    first_solution : sequence of int
        The first solution's three environment actions.

    Returns
    -------
    dict
        ``relations``, ``chains``, ``chains_after_colour_pruning``, ``goal_chains``,
        ``goal_action_sequences``, ``abstract_schemas``, ``instantiated_schemas``, ``seconds``
        (the build's wall time, cold caches included) and ``bytes`` (the tables held).
    """
    started = time.perf_counter()
    relations = causal_relations()
    chains = causal_chains()
    room = room_chains(lever_colours)
    schemas = abstract_schemas(num_solutions)
    solution = solution_chain(room, first_solution)
    collapsed = collapse_tables(
        room, instantiation_tables(schemas, room, [solution], None), num_solutions
    )
    seconds = time.perf_counter() - started
    nbytes = (
        relations.atom.nbytes
        + relations.precondition.nbytes
        + chains.nbytes
        + room.nbytes
        + collapsed.nbytes
    )
    return {
        "relations": len(relations),
        "chains": len(chains),
        "chains_after_colour_pruning": len(room),
        "goal_chains": int(room.goal.sum()),
        "goal_action_sequences": len(np.unique(room.sequence[room.goal])),
        "abstract_schemas": len(schemas),
        "instantiated_schemas": collapsed.total,
        "seconds": round(seconds, 3),
        "bytes": int(nbytes),
    }
