"""Scout movement: sub-goal targets, breadth-first paths, the round transition and rollouts.

A scout's plan tau_i is a sub-goal (``SUBGOALS``); the path planner turns it into moves. The
same rules drive the real transition T(s, a) (planning on the scouts' view, unknown tiles
assumed passable, replanned every step) and the forward simulation f(tau, s) on a sampled
full map (section 4.2.1; ``forecast``'s compiled rollouts follow these functions step for
step), so the planner predicts what the scouts will really do.
"""

from __future__ import annotations

from functools import lru_cache

import numba
import numpy as np

from howwhy.sims.scout.names import DEVICE, OBSTACLE, RESOURCE, SUBGOALS
from howwhy.sims.scout.world import (
    GameState,
    arrive,
    neighbour_table,
    neighbours,
    sense,
    sensing_windows,
)

# A tile is an exploration frontier when at least this many tiles in its window are unknown.
FRONTIER_MIN_UNKNOWN = 3


@lru_cache(maxsize=8)
def geometry(size: int, radius: int) -> tuple[list[tuple[int, ...]], np.ndarray, np.ndarray]:
    """Return a map's neighbour lists and sensing windows, boolean and float32 (cached).

    Parameters
    ----------
    size : int
        The map's side.
    radius : int
        The sensing radius.

    Returns
    -------
    near : list of tuple of int
        `world.neighbours`.
    windows : numpy.ndarray
        (n_tiles, n_tiles) bool, `world.sensing_windows`.
    windows_f : numpy.ndarray
        The same windows as float32, for the frontier counts' matrix products.
    """
    windows = sensing_windows(size, radius)
    return neighbours(size), windows, windows.astype(np.float32)


@lru_cache(maxsize=8)
def window_table(size: int, radius: int) -> np.ndarray:
    """Return every tile's sensing window as an array of tiles, for the compiled rollouts.

    Parameters
    ----------
    size : int
        The map's side.
    radius : int
        The sensing radius.

    Returns
    -------
    numpy.ndarray
        (n_tiles, width) int64 tiles in the order of the window mask, -1 padding; cached.
    """
    windows = sensing_windows(size, radius)
    table = np.full((size * size, int(windows.sum(1).max())), -1, dtype=np.int64)
    for tile in range(size * size):
        row = np.flatnonzero(windows[tile])
        table[tile, : len(row)] = row
    return table


def path_to_nearest(
    passable: np.ndarray, start: int, targets: np.ndarray, near: np.ndarray
) -> list[int]:
    """Return the tiles from ``start`` (exclusive) to the nearest target by breadth-first search.

    Parameters
    ----------
    passable : numpy.ndarray
        (n_tiles,) bool, which tiles may be crossed.
    start : int
        The flat tile to start from.
    targets : numpy.ndarray
        (n_tiles,) bool.
    near : numpy.ndarray
        `world.neighbour_table` of the map's size.

    Returns
    -------
    list of int
        The path, empty when ``start`` is a target or no target is reachable.
    """
    n_tiles = passable.shape[0]
    path = np.empty(n_tiles, dtype=np.int64)
    length = shortest_path_into(
        np.asarray(passable, dtype=np.bool_),
        int(start),
        np.asarray(targets, dtype=np.bool_),
        near,
        np.full(n_tiles, -2, dtype=np.int64),
        np.empty(n_tiles, dtype=np.int64),
        path,
    )
    return path[:length].tolist()


@numba.njit(cache=True, nogil=True)
def shortest_path_into(passable, start, targets, near, parent, queue, path):  # pragma: no cover
    """Compile `path_to_nearest`: write the path into ``path`` and return its length.

    Breadth-first from ``start``, neighbours in ``near``'s order, a target recognised when it is
    first reached and the path read back through first parents, so that ties between equally
    near targets and equally short paths go the same way in every caller.

    Parameters
    ----------
    passable : numpy.ndarray
        (n_tiles,) bool.
    start : int
        The flat tile to start from.
    targets : numpy.ndarray
        (n_tiles,) bool.
    near : numpy.ndarray
        `world.neighbour_table` of the map's size.
    parent : numpy.ndarray
        (n_tiles,) int64 scratch, -2 everywhere on entry, and so again on return.
    queue : numpy.ndarray
        (n_tiles,) int64 scratch.
    path : numpy.ndarray
        (n_tiles,) int64 output; its first ``length`` entries are the path.

    Returns
    -------
    int
        The path's length (0 when ``start`` is a target or no target is reachable).
    """
    if targets[start]:
        return 0
    parent[start] = -1
    queue[0], head, tail = start, 0, 1
    length = 0
    while head < tail and length == 0:
        tile = queue[head]
        head += 1
        for j in range(near.shape[1]):
            n = near[tile, j]
            if n < 0 or parent[n] != -2 or not passable[n]:
                continue
            parent[n] = tile
            if targets[n]:
                step = n
                while step != start:
                    length += 1
                    step = parent[step]
                step = n
                for i in range(length - 1, -1, -1):
                    path[i] = step
                    step = parent[step]
                parent[n] = -2
                break
            queue[tail] = n
            tail += 1
    for i in range(tail):
        parent[queue[i]] = -2
    return length


def subgoal_targets(
    subgoal: int,
    kinds: np.ndarray,
    investigated: np.ndarray,
    collected: np.ndarray,
    unknown: np.ndarray,
    windows_f: np.ndarray,
    destination: int,
) -> np.ndarray:
    """Return the target tiles of one sub-goal.

    Device and resource fall back to exploring, exploring to the destination, so that every
    sub-goal always moves the scout somewhere useful.

    Parameters
    ----------
    subgoal : int
        An index into `names.SUBGOALS`.
    kinds : numpy.ndarray
        (n_tiles,) the tiles the scout plans on (its view, or a sampled full map).
    investigated : numpy.ndarray
        (n_tiles,) bool, devices investigated.
    collected : numpy.ndarray
        (n_tiles,) bool, resources collected.
    unknown : numpy.ndarray
        (n_tiles,) bool, tiles not revealed yet.
    windows_f : numpy.ndarray
        The float32 sensing windows of `geometry`.
    destination : int
        The destination's tile.

    Returns
    -------
    numpy.ndarray
        (n_tiles,) bool, never all False.
    """
    name = SUBGOALS[subgoal]
    targets = np.zeros(kinds.shape[0], dtype=bool)
    if name == "device":
        targets = (kinds == DEVICE) & ~investigated
    elif name == "resource":
        targets = (kinds == RESOURCE) & ~collected
    if name in ("device", "resource", "explore") and not targets.any():
        targets = (windows_f @ unknown.astype(np.float32) >= FRONTIER_MIN_UNKNOWN) & (
            kinds != OBSTACLE
        )
    if not targets.any():
        targets = np.zeros(kinds.shape[0], dtype=bool)
        targets[destination] = True
    return targets


def execute_round(state: GameState, subgoals) -> None:
    """Play one round, the transition s_{t+1} ~ T(s_t, a_t).

    Every scout moves ``steps_per_round`` tiles toward its sub-goal, sensing after each step;
    the round counter advances once.

    Parameters
    ----------
    state : GameState
        Updated in place.
    subgoals : array_like of int
        One sub-goal index per scout.

    Raises
    ------
    ValueError
        When ``subgoals`` is not one valid index per scout.
    """
    config = state.config
    subgoals = check_subgoals(subgoals, config.n_scouts, "execute_round subgoals")
    _, windows, windows_f = geometry(config.size, config.sensing_radius)
    near = neighbour_table(config.size)
    for _ in range(config.steps_per_round):
        for scout, subgoal in enumerate(subgoals):
            if state.reached:
                break
            path = _path_toward(state, scout, subgoal, near, windows_f)
            if path:
                arrive(state, scout, path[0])
                sense(state, windows)
        state.history.append(state.positions.tolist())
    state.round += 1


def check_subgoals(subgoals, n_scouts: int, source: str) -> np.ndarray:
    """Check the sub-goals of a joint plan.

    Parameters
    ----------
    subgoals : array_like of int
        One index into `names.SUBGOALS` per scout.
    n_scouts : int
        The number of scouts.
    source : str
        Where they came from, for the error.

    Returns
    -------
    numpy.ndarray
        (n_scouts,) int.

    Raises
    ------
    ValueError
        Naming ``source`` and the bad value.
    """
    values = np.asarray(subgoals)
    if values.shape != (n_scouts,) or not np.issubdtype(values.dtype, np.integer):
        raise ValueError(f"{source}: need {n_scouts} integer sub-goals, got {subgoals!r}")
    for scout, value in enumerate(values):
        if not 0 <= value < len(SUBGOALS):
            raise ValueError(
                f"{source}: scout {scout + 1} sub-goal {value} is not one of 0..{len(SUBGOALS) - 1}"
            )
    return values.astype(int)


def subgoal_target(state: GameState, scout: int, subgoal: int) -> int | None:
    """Return the tile a scout is heading for under a sub-goal.

    Parameters
    ----------
    state : GameState
        The game.
    scout : int
        The scout's index.
    subgoal : int
        An index into `names.SUBGOALS`.

    Returns
    -------
    int or None
        The flat tile, or None when the scout cannot move.
    """
    config = state.config
    _, _, windows_f = geometry(config.size, config.sensing_radius)
    path = _path_toward(state, scout, subgoal, neighbour_table(config.size), windows_f)
    return path[-1] if path else None


def _path_toward(state: GameState, scout: int, subgoal: int, near, windows_f) -> list[int]:
    """Shortest path over the scouts' view from scout ``scout`` to its sub-goal's nearest tile."""
    view = state.observed_tiles()
    targets = subgoal_targets(
        subgoal,
        view,
        state.investigated,
        state.collected,
        ~state.known,
        windows_f,
        state.config.destination,
    )
    passable = view != OBSTACLE  # unknown tiles are assumed passable
    return path_to_nearest(passable, int(state.positions[scout]), targets, near)
