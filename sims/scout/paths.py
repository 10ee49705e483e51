"""Scout movement: sub-goal targets, breadth-first paths, the round transition and rollouts.

A scout's plan tau_i is a sub-goal (``SUBGOALS``); the path planner turns it into moves. The
same rules drive the real transition T(s, a) (planning on the scouts' view, unknown tiles
assumed passable, replanned every step) and the forward simulation f(tau, s) on a sampled
full map (section 4.2.1), so the planner predicts what the scouts will really do.
"""

from __future__ import annotations

from collections import deque
from functools import lru_cache

import numpy as np

from howwhy.sims.scout.names import DEVICE, OBSTACLE, RESOURCE, SUBGOALS
from howwhy.sims.scout.world import (
    GameConfig,
    GameState,
    arrive,
    neighbours,
    sense,
    sensing_windows,
)

# A tile is an exploration frontier when at least this many tiles in its window are unknown.
FRONTIER_MIN_UNKNOWN = 3


@lru_cache(maxsize=8)
def geometry(size: int, radius: int) -> tuple[list[tuple[int, ...]], np.ndarray, np.ndarray]:
    """Neighbour lists, boolean sensing windows and the same windows as float32 (cached)."""
    windows = sensing_windows(size, radius)
    return neighbours(size), windows, windows.astype(np.float32)


def path_to_nearest(passable: np.ndarray, start: int, targets: np.ndarray, near) -> list[int]:
    """Tiles from ``start`` (exclusive) to the nearest target by breadth-first search.

    Empty when ``start`` is a target or no target is reachable.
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


def subgoal_targets(
    subgoal: int,
    kinds: np.ndarray,
    investigated: np.ndarray,
    collected: np.ndarray,
    unknown: np.ndarray,
    windows_f: np.ndarray,
    destination: int,
) -> np.ndarray:
    """Target tiles of one sub-goal; device/resource fall back to exploring, exploring to
    the destination, so that every sub-goal always moves the scout somewhere useful."""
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
    """The transition s_{t+1} ~ T(s_t, a_t): every scout moves ``steps_per_round`` tiles toward
    its sub-goal, sensing after each step; the round counter advances once."""
    config = state.config
    subgoals = check_subgoals(subgoals, config.n_scouts, "execute_round subgoals")
    near, windows, windows_f = geometry(config.size, config.sensing_radius)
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
    """Sub-goal indices, one per scout, or a ValueError naming ``source`` and the bad value."""
    values = np.asarray(subgoals)
    if values.shape != (n_scouts,) or not np.issubdtype(values.dtype, np.integer):
        raise ValueError(f"{source}: need {n_scouts} integer sub-goals, got {subgoals!r}")
    for scout, value in enumerate(values):
        if not 0 <= value < len(SUBGOALS):
            raise ValueError(
                f"{source}: scout {scout + 1} sub-goal {value} is not one of 0..{len(SUBGOALS) - 1}"
            )
    return values.astype(int)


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
    """The ``n_steps`` tiles one scout visits pursuing ``subgoal`` on a full (sampled) map."""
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


def subgoal_target(state: GameState, scout: int, subgoal: int) -> int | None:
    """The tile scout ``scout`` is heading for under ``subgoal`` (None when it cannot move)."""
    config = state.config
    near, _, windows_f = geometry(config.size, config.sensing_radius)
    path = _path_toward(state, scout, subgoal, near, windows_f)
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
