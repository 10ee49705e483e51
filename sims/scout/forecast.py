"""Forward simulation of plans: the fluents f(tau, s) of every joint plan on one sampled state.

The joint plan space T is every assignment of a sub-goal to each scout (4^K plans, 64 for
K = 3). A state sample s ~ b(s) keeps what the scouts have seen and fills unknown tiles from the
map generator's densities. Rolling each scout's sub-goal out once (4 K rollouts) and combining
them gives f(tau, s) for all 64 plans at the cost of 12 rollouts. The rollouts and the
combination are compiled (numba); ``reference`` keeps the same simulation in plain Python as
the tests' oracle.
"""

from __future__ import annotations

import itertools

import numba
import numpy as np

from howwhy.sims.scout.names import DEVICE, FREE, OBSTACLE, RESOURCE, SUBGOALS
from howwhy.sims.scout.paths import FRONTIER_MIN_UNKNOWN, shortest_path_into, window_table
from howwhy.sims.scout.world import GameConfig, GameState, neighbour_table, reachable

# Rounds a plan is committed to in the forward simulation (the planning horizon).
HORIZON_ROUNDS = 4


def joint_plans(n_scouts: int) -> np.ndarray:
    """Return the joint plan space T: every sub-goal for every scout.

    Parameters
    ----------
    n_scouts : int
        K.

    Returns
    -------
    numpy.ndarray
        (4^K, K) sub-goal indices into `names.SUBGOALS`.
    """
    return np.array(list(itertools.product(range(len(SUBGOALS)), repeat=n_scouts)), dtype=np.intp)


def sample_world(state: GameState, rng: np.random.Generator, max_draws: int = 50) -> np.ndarray:
    """Draw one state sample s ~ b(s): seen tiles as seen, unknown tiles drawn from the generator.

    Unknown tiles are obstacles with the generator's density, redrawn until the destination is
    reachable from the first scout (the generator only makes connected maps); after
    ``max_draws`` failures the unknown tiles are left obstacle-free. The devices and resources
    not yet seen (the generator places a known number of each) go to random unknown free tiles.

    Parameters
    ----------
    state : GameState
        The game now.
    rng : numpy.random.Generator
        The draws' generator.
    max_draws : int
        The obstacle draws tried before giving up on them.

    Returns
    -------
    numpy.ndarray
        (n_tiles,) int8, a full map.
    """
    config = state.config
    near = neighbour_table(config.size)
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


def plan_fluents(
    state: GameState, kinds: np.ndarray, plans: np.ndarray, horizon: int = HORIZON_ROUNDS
) -> np.ndarray:
    """Return f(tau, s) for every plan on a sampled full map.

    Each plan is followed for ``horizon`` rounds; the fluents are those of the game at that
    point, with time estimated as the rounds used plus the team's remaining shortest distance
    to the destination. A scout reaching the destination ends the game for all scouts.
    Compiled (numba): the 4 K rollouts and the combination into the P plans run in one call,
    the same arithmetic as the step-by-step oracle `howwhy.sims.scout.reference`.

    Parameters
    ----------
    state : GameState
        The game now.
    kinds : numpy.ndarray
        (n_tiles,) the sampled full map (`sample_world`).
    plans : numpy.ndarray
        (P, K) sub-goal index per scout of each joint plan.
    horizon : int
        The rounds each plan is followed.

    Returns
    -------
    numpy.ndarray
        (P, 4) fluents per plan, in the order of `names.FLUENTS`.
    """
    config: GameConfig = state.config
    out = np.empty((len(plans), 4))
    _plan_fluents(
        np.asarray(kinds, dtype=np.int8),
        state.positions.astype(np.int64),
        state.investigated,
        state.collected,
        state.known,
        np.asarray(plans, dtype=np.int64),
        horizon,
        config.steps_per_round,
        config.destination,
        state.round,
        config.max_rounds,
        config.n_devices,
        config.n_resources,
        len(SUBGOALS),
        neighbour_table(config.size),
        window_table(config.size, config.sensing_radius),
        out,
    )
    return out


# ----- compiled kernels (numba) ---------------------------------------------------------------
# Sub-goal indices of ``SUBGOALS``, as the kernels' compile-time constants.
_DESTINATION, _DEVICE_GOAL, _RESOURCE_GOAL = (
    SUBGOALS.index(name) for name in ("destination", "device", "resource")
)


@numba.njit(cache=True, nogil=True)
def _distance_field(passable, source, near):  # pragma: no cover
    n_tiles = passable.shape[0]
    far = n_tiles * 4
    distance = np.full(n_tiles, far, dtype=np.int64)
    queue = np.empty(n_tiles, dtype=np.int64)
    distance[source] = 0
    queue[0], head, tail = source, 0, 1
    while head < tail:
        tile = queue[head]
        head += 1
        for j in range(near.shape[1]):
            n = near[tile, j]
            if n >= 0 and passable[n] and distance[n] == far:
                distance[n] = distance[tile] + 1
                queue[tail] = n
                tail += 1
    return distance


# What a rollout's current targets are (``paths.subgoal_targets``' three cases).
_SUBGOAL_TILES, _FRONTIER, _HOME = 0, 1, 2


@numba.njit(cache=True, nogil=True)
def _count_unknown_near(unknown, passable, windows, unknown_near):  # pragma: no cover
    """Count the unknown tiles in every tile's window (the frontier test's ``windows @ unknown``).

    ``unknown_near[c]`` receives tile c's count; the return value is the number of frontier
    tiles.
    """
    frontier = 0
    for centre in range(unknown.shape[0]):
        unknown_near[centre] = 0
        for j in range(windows.shape[1]):
            tile = windows[centre, j]
            if tile >= 0 and unknown[tile]:
                unknown_near[centre] += 1
        frontier += unknown_near[centre] >= FRONTIER_MIN_UNKNOWN and passable[centre]
    return frontier


@numba.njit(cache=True, nogil=True)
def _rollout(
    kinds,
    start,
    subgoal,
    investigated,
    collected,
    unknown,
    n_steps,
    destination,
    near,
    windows,
    tiles,
):  # pragma: no cover
    """Run `reference.rollout` into ``tiles`` (n_steps), compiled.

    ``investigated``, ``collected`` and ``unknown`` are this rollout's own copies, updated as
    the scout moves. The target set of `paths.subgoal_targets` is kept up to date as tiles leave
    it (a device investigated, a frontier seen) instead of being recomputed at every replan, and
    rebuilt only when it falls back to the next case (sub-goal tiles, frontier, destination).
    The unknown tiles around each tile are counted only from the first replan where the frontier
    can matter (never for the destination; for a device or resource once none is left).
    """
    n_tiles = kinds.shape[0]
    passable = kinds != OBSTACLE
    parent = np.full(n_tiles, -2, dtype=np.int64)
    queue = np.empty(n_tiles, dtype=np.int64)
    path = np.empty(n_tiles, dtype=np.int64)
    targets = np.zeros(n_tiles, dtype=np.bool_)
    unknown_near = np.empty(n_tiles, dtype=np.int64)
    wanted = DEVICE if subgoal == _DEVICE_GOAL else RESOURCE
    done = investigated if subgoal == _DEVICE_GOAL else collected
    left = 0  # sub-goal tiles not yet reached
    if subgoal == _DEVICE_GOAL or subgoal == _RESOURCE_GOAL:
        for t in range(n_tiles):
            left += kinds[t] == wanted and not done[t]
    counting, frontier = False, 0  # whether unknown_near is kept; frontier tiles there are
    mode = -1
    count, position, length, taken = 0, start, 0, 0
    while count < n_steps and position != destination:
        if taken == length:
            if left == 0 and subgoal != _DESTINATION and not counting:
                frontier = _count_unknown_near(unknown, passable, windows, unknown_near)
                counting = True
            if left > 0:
                case = _SUBGOAL_TILES
            elif subgoal != _DESTINATION and frontier > 0:
                case = _FRONTIER
            else:
                case = _HOME
            if case != mode:
                mode = case
                for t in range(n_tiles):
                    if mode == _SUBGOAL_TILES:
                        targets[t] = kinds[t] == wanted and not done[t]
                    elif mode == _FRONTIER:
                        targets[t] = unknown_near[t] >= FRONTIER_MIN_UNKNOWN and passable[t]
                    else:
                        targets[t] = t == destination
            length = shortest_path_into(passable, position, targets, near, parent, queue, path)
            taken = 0
            if length == 0:
                break
        position = path[taken]
        taken += 1
        tiles[count] = position
        count += 1
        if kinds[position] == wanted and not done[position] and left > 0:
            left -= 1
            if mode == _SUBGOAL_TILES:
                targets[position] = False
        if kinds[position] == DEVICE:
            investigated[position] = True
        if kinds[position] == RESOURCE:
            collected[position] = True
        for i in range(windows.shape[1]):
            seen = windows[position, i]
            if seen >= 0 and unknown[seen]:
                unknown[seen] = False
                if not counting:
                    continue
                for j in range(windows.shape[1]):
                    centre = windows[seen, j]
                    if centre >= 0:
                        unknown_near[centre] -= 1
                        if unknown_near[centre] == FRONTIER_MIN_UNKNOWN - 1 and passable[centre]:
                            frontier -= 1
                            if mode == _FRONTIER:
                                targets[centre] = False
    tiles[count:] = position  # a stuck or arrived scout stays put


# Tile sets of the combination step are bitsets of 64-bit words (one bit per tile).
_ZERO, _ONE, _SIX, _LOW6 = np.uint64(0), np.uint64(1), np.int64(6), np.int64(63)
_M1, _M2, _M4, _H01 = (
    np.uint64(m)
    for m in (0x5555555555555555, 0x3333333333333333, 0x0F0F0F0F0F0F0F0F, 0x0101010101010101)
)


@numba.njit(inline="always")
def _add(words, tile):  # pragma: no cover
    words[tile >> _SIX] |= _ONE << np.uint64(tile & _LOW6)


@numba.njit(inline="always")
def _popcount(x):  # pragma: no cover
    """Tiles in one word of a bitset (a SWAR population count)."""
    x = x - ((x >> np.uint64(1)) & _M1)
    x = (x & _M2) + ((x >> np.uint64(2)) & _M2)
    x = (x + (x >> np.uint64(4))) & _M4
    return int((x * _H01) >> np.uint64(56))


@numba.njit(cache=True, nogil=True)
def _bitset(mask, n_words):  # pragma: no cover
    words = np.zeros(n_words, dtype=np.uint64)
    for tile in range(mask.shape[0]):
        if mask[tile]:
            _add(words, tile)
    return words


@numba.njit(cache=True, nogil=True)
def _plan_fluents(
    kinds,
    positions,
    investigated,
    collected,
    known,
    plans,
    horizon,
    steps_per_round,
    destination,
    round_now,
    max_rounds,
    n_devices,
    n_resources,
    n_subgoals,
    near,
    windows,
    out,
):  # pragma: no cover
    """Run the 4 K rollouts, then every plan's fluents from its scouts' rollouts, into ``out``.

    A plan's fluents count the tiles its scouts visited and saw up to the step the first of them
    arrives (or the horizon's end), as unions of per-step cumulative bitsets.
    """
    n_tiles, k = kinds.shape[0], positions.shape[0]
    n_steps = horizon * steps_per_round
    never = n_steps + 1
    n_words = (n_tiles + 63) // 64
    unknown = ~known
    visited_by = np.zeros((k, n_subgoals, n_steps, n_words), dtype=np.uint64)
    seen_by = np.zeros((k, n_subgoals, n_steps, n_words), dtype=np.uint64)
    arrival_of = np.full((k, n_subgoals), never, dtype=np.int64)
    end_tile = np.empty((k, n_subgoals), dtype=np.int64)
    tiles = np.empty(n_steps, dtype=np.int64)
    visited = np.zeros(n_words, dtype=np.uint64)
    seen = np.zeros(n_words, dtype=np.uint64)
    for scout in range(k):
        for subgoal in range(n_subgoals):
            _rollout(
                kinds,
                positions[scout],
                subgoal,
                investigated.copy(),
                collected.copy(),
                unknown.copy(),
                n_steps,
                destination,
                near,
                windows,
                tiles,
            )
            visited[:] = 0
            seen[:] = 0
            for step in range(n_steps):
                tile = tiles[step]
                if tile == destination and arrival_of[scout, subgoal] == never:
                    arrival_of[scout, subgoal] = step
                _add(visited, tile)
                for j in range(windows.shape[1]):
                    other = windows[tile, j]
                    if other >= 0:
                        _add(seen, other)
                for w in range(n_words):
                    visited_by[scout, subgoal, step, w] = visited[w]
                    seen_by[scout, subgoal, step, w] = seen[w]
            end_tile[scout, subgoal] = tiles[n_steps - 1]
    to_go = _distance_field(kinds != OBSTACLE, destination, near)
    devices_at = _bitset(kinds == DEVICE, n_words)
    resources_at = _bitset(kinds == RESOURCE, n_words)
    investigated_at = _bitset(investigated, n_words)
    collected_at = _bitset(collected, n_words)
    known_at = _bitset(known, n_words)
    for p in range(plans.shape[0]):
        arrival, remaining = never, to_go[end_tile[0, plans[p, 0]]]
        for scout in range(k):
            arrival = min(arrival, arrival_of[scout, plans[p, scout]])
            remaining = min(remaining, to_go[end_tile[scout, plans[p, scout]]])
        last_step = min(arrival, n_steps - 1)
        devices, explored, resources = 0, 0, 0
        for w in range(n_words):
            went, saw = _ZERO, known_at[w]
            for scout in range(k):
                went |= visited_by[scout, plans[p, scout], last_step, w]
                saw |= seen_by[scout, plans[p, scout], last_step, w]
            devices += _popcount((went & devices_at[w]) | investigated_at[w])
            explored += _popcount(saw)
            resources += _popcount((went & resources_at[w]) | collected_at[w])
        if arrival < never:
            rounds = round_now + np.ceil((arrival + 1) / steps_per_round)
        else:
            rounds = round_now + horizon + np.ceil(remaining / steps_per_round)
        out[p, 0] = min(max(1.0 - rounds / max_rounds, 0.0), 1.0)
        out[p, 1] = devices / n_devices
        out[p, 2] = explored / n_tiles
        out[p, 3] = resources / n_resources


def sampled_plan_fluents(
    state: GameState,
    plans: np.ndarray,
    rng: np.random.Generator,
    n_samples: int,
    horizon: int = HORIZON_ROUNDS,
) -> np.ndarray:
    """Return f(tau, s_n) for state samples s_n ~ b(s).

    Parameters
    ----------
    state : GameState
        The game now.
    plans : numpy.ndarray
        (P, K) sub-goal index per scout of each joint plan.
    rng : numpy.random.Generator
        Draws the samples.
    n_samples : int
        The number of samples (at least 1).
    horizon : int
        The rounds each plan is followed.

    Returns
    -------
    numpy.ndarray
        (n_samples, P, 4) fluents.

    Raises
    ------
    ValueError
        When ``n_samples`` is below 1.
    """
    if n_samples < 1:
        raise ValueError(f"n_samples must be at least 1, got {n_samples}")
    return np.stack(
        [plan_fluents(state, sample_world(state, rng), plans, horizon) for _ in range(n_samples)]
    )
