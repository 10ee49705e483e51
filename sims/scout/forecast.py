"""Forward simulation of plans: the fluents f(tau, s) of every joint plan on one sampled state.

The joint plan space T is every assignment of a sub-goal to each scout (4^K plans, 64 for
K = 3). A state sample s ~ b(s) keeps what the scouts have seen and fills unknown tiles from the
map generator's densities. Rolling each scout's sub-goal out once (4 K rollouts) and combining
them with array operations gives f(tau, s) for all 64 plans at the cost of 12 rollouts.
"""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np

from howwhy.sims.scout.names import DEVICE, FREE, OBSTACLE, RESOURCE, SUBGOALS
from howwhy.sims.scout.paths import geometry, rollout
from howwhy.sims.scout.world import GameConfig, GameState, reachable

# Rounds a plan is committed to in the forward simulation (the planning horizon).
HORIZON_ROUNDS = 4


def joint_plans(n_scouts: int) -> np.ndarray:
    """The joint plan space T as a (4^K, K) array of sub-goal indices."""
    return np.array(list(itertools.product(range(len(SUBGOALS)), repeat=n_scouts)), dtype=np.intp)


def sample_world(state: GameState, rng: np.random.Generator, max_draws: int = 50) -> np.ndarray:
    """One state sample s ~ b(s): seen tiles as seen, unknown tiles drawn from the generator.

    Unknown tiles are obstacles with the generator's density, redrawn until the destination is
    reachable from the first scout (the generator only makes connected maps); after
    ``max_draws`` failures the unknown tiles are left obstacle-free. The devices and resources
    not yet seen (the generator places a known number of each) go to random unknown free tiles.
    """
    config = state.config
    near, _, _ = geometry(config.size, config.sensing_radius)
    kinds = state.tiles.astype(np.int8).copy()
    unknown = np.flatnonzero(~state.known)
    if unknown.size == 0:
        return kinds
    for _ in range(max_draws):
        kinds[unknown] = np.where(
            rng.random(unknown.size) < config.obstacle_density, OBSTACLE, FREE
        )
        if reachable(kinds != OBSTACLE, int(state.positions[0]), near)[config.destination]:
            break
    else:
        kinds[unknown] = FREE
    open_unknown = unknown[kinds[unknown] == FREE]
    seen = state.known
    missing_devices = max(config.n_devices - int(((state.tiles == DEVICE) & seen).sum()), 0)
    seen_resources = ((state.tiles == RESOURCE) | state.collected) & seen
    missing_resources = max(config.n_resources - int(seen_resources.sum()), 0)
    chosen = rng.permutation(open_unknown)[: missing_devices + missing_resources]
    kinds[chosen[:missing_devices]] = DEVICE
    kinds[chosen[missing_devices:]] = RESOURCE
    return kinds


def distance_field(passable: np.ndarray, source: int, near) -> np.ndarray:
    """Breadth-first distance from ``source`` to every tile (a large number where unreachable)."""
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


def plan_fluents(
    state: GameState, kinds: np.ndarray, plans: np.ndarray, horizon: int = HORIZON_ROUNDS
) -> np.ndarray:
    """f(tau, s) for every plan in ``plans`` (P, K) on the sampled full map ``kinds``: (P, 4).

    Each plan is followed for ``horizon`` rounds; the fluents are those of the game at that
    point, with time estimated as the rounds used plus the team's remaining shortest distance
    to the destination. A scout reaching the destination ends the game for all scouts.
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


def sampled_plan_fluents(
    state: GameState,
    plans: np.ndarray,
    rng: np.random.Generator,
    n_samples: int,
    horizon: int = HORIZON_ROUNDS,
) -> np.ndarray:
    """f(tau, s_n) for ``n_samples`` state samples s_n ~ b(s): (n_samples, P, 4)."""
    if n_samples < 1:
        raise ValueError(f"n_samples must be at least 1, got {n_samples}")
    return np.stack(
        [plan_fluents(state, sample_world(state, rng), plans, horizon) for _ in range(n_samples)]
    )
