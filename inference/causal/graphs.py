"""Schema graphs of the causal learners: the atomic schemas and the graph edit distance of eq. 3.10.

One builder and one distance serve every learner and both top-down semantics:

- `atomic_pairs` gives an atomic schema g^M (CC, CE, chain) as the lever pairs of its chains:
  CC ``(l0, li)``, CE ``(li, l0)``, chain ``(l0, l1)``. `chains_graph` draws a set of pairs as
  the graph p1 -> p2 -> door of each chain (the text's atomic schemas at the room's size, and
  the compact learner's schemas); `levers_graph` keeps the lever edges only, as the authors'
  code draws both its atomic schemas (three nodes) and a room's solutions (door push dropped).
- `graph_edit_distance` is networkx's ``graph_edit_distance`` with unit costs (a node
  substitution costs 1 when the nodes' kinds differ, edge substitution free), found exactly by
  a vectorised search over every partial injection of one graph's nodes into the other's
  (tested against networkx): milliseconds where networkx takes up to a second per pair.

A graph is a pair (kinds, adjacency): one integer kind per node (door or lever in the compact
learner's graphs, all equal in the authors' unlabelled ones) and a 0/1 adjacency matrix.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from howwhy.inference.causal import hypothesis_space as hs
from howwhy.models import causal

DOOR = "door"  # the door's node in `chains_graph`
AUTHORS_ATOMIC = ("CC", "CE")  # the authors' atomic schemas (their code has no plain chain)

Graph = tuple[np.ndarray, np.ndarray]


def atomic_pairs(name: str, num_solutions: int) -> list[tuple[str, str]]:
    """Return the chains of an atomic schema g^M as lever pairs.

    Parameters
    ----------
    name : str
        The atomic schema: "CC", "CE" or "chain".
    num_solutions : int
        Its number of paths (the room's number of solutions).

    Returns
    -------
    list of tuple of str
        The ``(first, second)`` lever of each chain, levers named "l0", "l1", ...

    Raises
    ------
    ValueError
        Naming the known atomic schemas, when ``name`` is not one.
    """
    if name == "CC":
        return [("l0", f"l{i}") for i in range(1, num_solutions + 1)]
    if name == "CE":
        return [(f"l{i}", "l0") for i in range(1, num_solutions + 1)]
    if name == "chain":
        return [("l0", "l1")]
    raise ValueError(f"unknown atomic schema {name!r} (known: {causal.ATOMIC_SCHEMAS})")


def graph(edges, kinds: dict | None = None) -> Graph:
    """Build a graph from its directed edges.

    Parameters
    ----------
    edges : iterable of (hashable, hashable)
        The directed edges, over any hashable node ids.
    kinds : dict, optional
        Maps a node to its kind (0 for nodes not named).

    Returns
    -------
    Graph
        (kinds, adjacency), nodes sorted by their ids' strings.
    """
    nodes = sorted({v for edge in edges for v in edge}, key=str)
    index = {v: i for i, v in enumerate(nodes)}
    adjacency = np.zeros((len(nodes), len(nodes)), dtype=np.int8)
    for a, b in edges:
        adjacency[index[a], index[b]] = 1
    kinds = kinds or {}
    return np.array([kinds.get(v, 0) for v in nodes], dtype=np.int8), adjacency


def chains_graph(pairs, typed_door: bool = True) -> Graph:
    """Draw each chain ``(p1, p2)`` as the path p1 -> p2 -> door.

    Parameters
    ----------
    pairs : iterable of (str, str)
        The chains' lever pairs (as `atomic_pairs` gives them).
    typed_door : bool
        Give the door a kind of its own, so that substituting it for a lever costs 1.

    Returns
    -------
    Graph
        The chains' union.
    """
    edges = {e for first, second in pairs for e in ((first, second), (second, DOOR))}
    return graph(sorted(edges, key=str), {DOOR: 1} if typed_door else None)


def levers_graph(pairs) -> Graph:
    """Draw the lever edges p1 -> p2 of each chain, no door: the authors' schema and solution graph.

    Parameters
    ----------
    pairs : iterable of (str, str)
        The chains' lever pairs.

    Returns
    -------
    Graph
        The edges' graph, all nodes of one kind.
    """
    return graph(sorted(set(map(tuple, pairs)), key=str))


def abstract_graph(schemas: hs.AbstractSchemas, index: int) -> Graph:
    """Return an abstract schema's unlabelled graph (node ids as `hypothesis_space` builds them).

    Parameters
    ----------
    schemas : AbstractSchemas
        The abstract schemas.
    index : int
        The schema's index in ``schemas``.

    Returns
    -------
    Graph
        Its adjacency, all nodes of one kind.
    """
    return graph([tuple(e) for e in np.argwhere(schemas.adjacency[index])])


@lru_cache(maxsize=64)
def partial_injections(n1: int, n2: int) -> np.ndarray:
    """Return every map of n1 nodes into n2 nodes that is one-to-one where defined.

    Parameters
    ----------
    n1 : int
        The source graph's nodes.
    n2 : int
        The target graph's nodes.

    Returns
    -------
    numpy.ndarray
        (maps, n1) target node per source node (-1: deleted), cached.
    """
    maps = np.zeros((1, 0), dtype=np.int64)
    for _ in range(n1):  # extend every map by one source node: deleted, or an unused target
        grown = [np.hstack([maps, np.full((len(maps), 1), -1)])]
        for target in range(n2):
            free = maps[~(maps == target).any(axis=1)]
            grown.append(np.hstack([free, np.full((len(free), 1), target)]))
        maps = np.vstack(grown)
    return maps


def graph_edit_distance(first: Graph, second: Graph) -> int:
    """Return the exact graph edit distance of two graphs (unit costs, see the module docstring).

    With 0/1 adjacency and no self-loops the edge cost of a node map is |E1| + |E2| - 2 x (edges of
    the first graph whose image is an edge of the second), so each map needs one lookup per edge,
    not its whole image: what keeps the 9-node graphs of 5-lever rooms (124 x 3 distances) to
    seconds.

    Parameters
    ----------
    first : Graph
        (kinds, adjacency).
    second : Graph
        (kinds, adjacency).

    Returns
    -------
    int
        The least cost of node and edge edits that turn ``first`` into ``second``.
    """
    (kinds1, a1), (kinds2, a2) = first, second
    maps = partial_injections(len(kinds1), len(kinds2))
    mapped = maps >= 0
    target = np.where(mapped, maps, len(kinds2))  # deleted nodes point at a padding node
    relabelled = (np.asarray(kinds1)[None, :] != np.append(kinds2, -1)[target]) & mapped
    node_cost = relabelled.sum(axis=1) + (~mapped).sum(axis=1) + len(kinds2) - mapped.sum(axis=1)
    padded = np.zeros((len(kinds2) + 1,) * 2, dtype=np.int8)
    padded[:-1, :-1] = a2
    overlap = np.zeros(len(maps), dtype=np.int64)
    for u, v in np.argwhere(a1):
        overlap += padded[target[:, u], target[:, v]]
    return int((node_cost + int(a1.sum()) + int(a2.sum()) - 2 * overlap).min())


def nearest_atomic(pairs) -> np.ndarray:
    """Return the count the text's top-down Dirichlet gains after a room.

    The atomic schema (CC, CE, chain) nearest the room's solution structure by graph edit
    distance gets 1, split evenly on ties; the schemas are drawn at the solutions' size with a
    typed door.

    Parameters
    ----------
    pairs : sequence of (str, str)
        The room's solutions as lever pairs.

    Returns
    -------
    numpy.ndarray
        (3,) weights over CC, CE, chain, summing to 1.
    """
    solutions = chains_graph(pairs)
    distances = np.array(
        [
            graph_edit_distance(solutions, chains_graph(atomic_pairs(m, len(pairs))))
            for m in causal.ATOMIC_SCHEMAS
        ]
    )
    nearest = distances == distances.min()
    return nearest / nearest.sum()


@lru_cache(maxsize=4)
def text_distances(num_solutions: int) -> np.ndarray:
    """Return D(g^A, g^M) of eq. 3.10 for every abstract schema and atomic schema.

    Each abstract schema of the authors' space is compared with the atomic schemas drawn at the
    room's size, unlabelled.

    Parameters
    ----------
    num_solutions : int
        The room's number of solutions.

    Returns
    -------
    numpy.ndarray
        (abstract, 3) float distances, columns CC, CE, chain; cached.
    """
    schemas = hs.abstract_schemas(num_solutions)
    atomic = [
        chains_graph(atomic_pairs(m, num_solutions), typed_door=False)
        for m in causal.ATOMIC_SCHEMAS
    ]
    return np.array(
        [
            [graph_edit_distance(abstract_graph(schemas, a), m) for m in atomic]
            for a in range(len(schemas))
        ],
        dtype=float,
    )


def _authors_atomic() -> list[Graph]:
    return [levers_graph(atomic_pairs(m, 2)) for m in AUTHORS_ATOMIC]


@lru_cache(maxsize=4)
def authors_nearest(num_solutions: int) -> np.ndarray:
    """Return the authors' nearest atomic schema of each abstract schema.

    The abstract schemas are compared with the authors' three-node CC and CE graphs.

    Parameters
    ----------
    num_solutions : int
        The room's number of solutions.

    Returns
    -------
    numpy.ndarray
        (abstract,) index into `AUTHORS_ATOMIC`, the first on ties; cached.
    """
    schemas = hs.abstract_schemas(num_solutions)
    atomic = _authors_atomic()
    return np.array(
        [
            int(np.argmin([graph_edit_distance(abstract_graph(schemas, a), m) for m in atomic]))
            for a in range(len(schemas))
        ]
    )


def authors_solution_atomic(pairs) -> int:
    """Return the authors' room-end update: the atomic schema nearest a room's solutions.

    The solutions are drawn by their lever edges (their door pushes dropped, as the authors'
    code truncates them) and compared with CC and CE.

    Parameters
    ----------
    pairs : sequence of (str, str)
        The room's solutions as lever pairs.

    Returns
    -------
    int
        Index into `AUTHORS_ATOMIC`, the first on ties.
    """
    solutions = levers_graph(pairs)
    return int(np.argmin([graph_edit_distance(solutions, m) for m in _authors_atomic()]))
