"""The pure-Python searches and forward simulation: ORACLES for tests and benchmarks only.

``reference_plan_fluents`` is f(tau, s) written step by step (a Python breadth-first search
per replan, numpy masks per rollout), ``path_to_nearest`` and ``reachable`` the Python
searches; the game uses the compiled ``forecast.plan_fluents``, ``paths.path_to_nearest`` and
``world.reachable``, and the tests check that both give the same results bit for bit.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from howwhy.sims.scout.names import DEVICE, OBSTACLE, RESOURCE, SUBGOALS
from howwhy.sims.scout.paths import geometry, subgoal_targets
from howwhy.sims.scout.world import GameConfig, GameState


def path_to_nearest(passable: np.ndarray, start: int, targets: np.ndarray, near) -> list[int]:
    """Return the tiles from ``start`` (exclusive) to the nearest target by breadth-first search.

    Parameters
    ----------
    passable : numpy.ndarray
        (n_tiles,) bool, which tiles may be crossed.
    start : int
        The flat tile to start from.
    targets : numpy.ndarray
        (n_tiles,) bool.
    near : sequence of sequence of int
        The neighbours of each tile (`world.neighbours`).

    Returns
    -------
    list of int
        The path, empty when ``start`` is a target or no target is reachable.
    """
    if targets[start]:
        return []
    parent = {start: -1}
    queue = deque([start])
    while queue:
        tile = queue.popleft()
        for n in near[tile]:
            if n in parent or not passable[n]:
                continue
            parent[n] = tile
            if targets[n]:
                path = [n]
                while parent[path[-1]] != start:
                    path.append(parent[path[-1]])
                return path[::-1]
            queue.append(n)
    return []


def reachable(passable: np.ndarray, start: int, near) -> np.ndarray:
    """Return the tiles reachable from ``start`` through passable tiles.

    Parameters
    ----------
    passable : numpy.ndarray
        (n_tiles,) bool.
    start : int
        The flat tile to start from.
    near : sequence of sequence of int
        The neighbours of each tile.

    Returns
    -------
    numpy.ndarray
        (n_tiles,) bool.
    """
    seen = np.zeros(passable.shape[0], dtype=bool)
    seen[start] = True
    stack = [start]
    while stack:
        tile = stack.pop()
        for n in near[tile]:
            if passable[n] and not seen[n]:
                seen[n] = True
                stack.append(n)
    return seen


def rollout(
    kinds: np.ndarray,
    start: int,
    subgoal: int,
    investigated: np.ndarray,
    collected: np.ndarray,
    unknown: np.ndarray,
    n_steps: int,
    config: GameConfig,
) -> np.ndarray:
    """Return the tiles one scout visits pursuing ``subgoal`` on a full (sampled) map.

    Parameters
    ----------
    kinds : numpy.ndarray
        (n_tiles,) the map's tiles, unknown ones sampled.
    start : int
        The scout's tile.
    subgoal : int
        An index into `names.SUBGOALS`.
    investigated : numpy.ndarray
        (n_tiles,) bool, devices investigated so far.
    collected : numpy.ndarray
        (n_tiles,) bool, resources collected so far.
    unknown : numpy.ndarray
        (n_tiles,) bool, tiles not revealed yet.
    n_steps : int
        The steps to simulate.
    config : GameConfig
        The game's constants.

    Returns
    -------
    numpy.ndarray
        (n_steps,) the tile after each step; a stuck or arrived scout stays put.
    """
    near, windows, windows_f = geometry(config.size, config.sensing_radius)
    passable = kinds != OBSTACLE
    investigated, collected, unknown = investigated.copy(), collected.copy(), unknown.copy()
    tiles, position, path = [], start, []
    while len(tiles) < n_steps and position != config.destination:
        if not path:
            targets = subgoal_targets(
                subgoal, kinds, investigated, collected, unknown, windows_f, config.destination
            )
            path = path_to_nearest(passable, position, targets, near)
            if not path:
                break
        position = path.pop(0)
        tiles.append(position)
        investigated[position] |= kinds[position] == DEVICE
        collected[position] |= kinds[position] == RESOURCE
        unknown &= ~windows[position]
    tiles += [position] * (n_steps - len(tiles))  # a stuck or arrived scout stays put
    return np.asarray(tiles, dtype=np.intp)


def distance_field(passable: np.ndarray, source: int, near) -> np.ndarray:
    """Return the breadth-first distance from ``source`` to every tile.

    Parameters
    ----------
    passable : numpy.ndarray
        (n_tiles,) bool.
    source : int
        The flat tile distances are measured from.
    near : sequence of sequence of int
        The neighbours of each tile.

    Returns
    -------
    numpy.ndarray
        (n_tiles,) int64 steps, ``4 * n_tiles`` where unreachable.
    """
    far = passable.shape[0] * 4
    distance = np.full(passable.shape[0], far, dtype=np.int64)
    distance[source] = 0
    queue = deque([source])
    while queue:
        tile = queue.popleft()
        for n in near[tile]:
            if passable[n] and distance[n] == far:
                distance[n] = distance[tile] + 1
                queue.append(n)
    return distance


def reference_plan_fluents(
    state: GameState, kinds: np.ndarray, plans: np.ndarray, horizon: int
) -> np.ndarray:
    """Return f(tau, s) of every plan, as `forecast.plan_fluents` defines it (the oracle).

    Parameters
    ----------
    state : GameState
        The game now.
    kinds : numpy.ndarray
        (n_tiles,) the map's tiles, unknown ones sampled.
    plans : numpy.ndarray
        (P, K) sub-goal index per scout of each joint plan.
    horizon : int
        The rounds forecast.

    Returns
    -------
    numpy.ndarray
        (P, 4) fluents per plan, in the order of `names.FLUENTS`.
    """
    config: GameConfig = state.config
    near, windows, _ = geometry(config.size, config.sensing_radius)
    n_steps = horizon * config.steps_per_round
    never = n_steps + 1
    n_subgoals, k = len(SUBGOALS), config.n_scouts
    first_visit = np.full((k, n_subgoals, config.n_tiles), never, dtype=np.int64)
    first_seen = np.full((k, n_subgoals, config.n_tiles), never, dtype=np.int64)
    end_tile = np.zeros((k, n_subgoals), dtype=np.intp)
    steps = np.arange(n_steps)
    for scout in range(k):
        for subgoal in range(n_subgoals):
            tiles = rollout(
                kinds,
                int(state.positions[scout]),
                subgoal,
                state.investigated,
                state.collected,
                ~state.known,
                n_steps,
                config,
            )
            np.minimum.at(first_visit[scout, subgoal], tiles, steps)
            first_seen[scout, subgoal] = np.where(windows[tiles], steps[:, None], never).min(0)
            end_tile[scout, subgoal] = tiles[-1]
    scouts = np.arange(k)
    visit = first_visit[scouts, plans]  # (P, K, n_tiles)
    seen = first_seen[scouts, plans]
    arrival = visit[:, :, config.destination].min(axis=1)  # (P,) step a scout arrives, or never
    last_step = np.minimum(arrival, n_steps - 1)[:, None, None]
    visited = (visit <= last_step).any(axis=1)
    revealed = (seen <= last_step).any(axis=1) | state.known
    devices = ((visited & (kinds == DEVICE)) | state.investigated).sum(1) / config.n_devices
    resources = ((visited & (kinds == RESOURCE)) | state.collected).sum(1) / config.n_resources
    explored = revealed.sum(1) / config.n_tiles
    to_go = distance_field(kinds != OBSTACLE, config.destination, near)[end_tile]  # (K, 4)
    remaining = to_go[scouts, plans].min(axis=1)
    rounds = np.where(
        arrival < never,
        state.round + np.ceil((arrival + 1) / config.steps_per_round),
        state.round + horizon + np.ceil(remaining / config.steps_per_round),
    )
    time = np.clip(1.0 - rounds / config.max_rounds, 0.0, 1.0)
    return np.stack([time, devices, explored, resources], axis=1)
