"""The Robot Scout Exploration Game world (section 4.1): seeded map, scouts, sensing, fluents.

The true map is a 20 x 20 integer grid; the scouts see a tile once one of them comes within the
sensing radius (Chebyshev distance). Positions are flat tile indices (``row * size + col``) so
that every mask over the map is a flat boolean array.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numba
import numpy as np

from howwhy.sims.scout.names import DEVICE, FLUENTS, FREE, OBSTACLE, RESOURCE, UNKNOWN


@dataclass(frozen=True)
class GameConfig:
    """Constants the dissertation leaves open (section 4.1); every one is a choice.

    Attributes
    ----------
    size : int
        The map's side, in tiles (at least 6).
    n_scouts : int
        The number of scouts, K (at most 5).
    sensing_radius : int
        2: a scout reveals the 5 x 5 tiles around it.
    obstacle_density : float
        The chance that a tile is an obstacle, in [0, 0.5).
    n_devices : int
        The devices to investigate.
    n_resources : int
        The resources to collect.
    steps_per_round : int
        3: the tiles a scout moves per round, so the shortest base-to-destination trip takes 13
        rounds and a game has enough rounds for the 10%, ..., 100% measures of figure 4.6.
    max_rounds : int
        The rounds a game lasts at most.

    Raises
    ------
    ValueError
        Naming the field, for a value out of range or more devices and resources than fit.
    """

    size: int = 20
    n_scouts: int = 3
    sensing_radius: int = 2
    obstacle_density: float = 0.15
    n_devices: int = 8
    n_resources: int = 8
    steps_per_round: int = 3
    max_rounds: int = 60

    def __post_init__(self):
        """Refuse a configuration no map could be drawn for (see the class's Raises)."""
        if self.size < 6:
            raise ValueError(f"GameConfig.size must be at least 6, got {self.size}")
        if not 0.0 <= self.obstacle_density < 0.5:
            raise ValueError(
                f"GameConfig.obstacle_density must be in [0, 0.5), got {self.obstacle_density}"
            )
        for name in ("n_scouts", "sensing_radius", "steps_per_round", "max_rounds"):
            if getattr(self, name) < 1:
                raise ValueError(f"GameConfig.{name} must be at least 1, got {getattr(self, name)}")
        free_cells = self.size * self.size - 18
        if self.n_devices + self.n_resources > free_cells // 2:
            raise ValueError(
                f"GameConfig: {self.n_devices} devices + {self.n_resources} resources do not fit"
                f" on a {self.size} x {self.size} map"
            )

    @property
    def n_tiles(self) -> int:
        """The number of tiles, ``size * size``."""
        return self.size * self.size

    @property
    def base(self) -> int:
        """The base's tile, where the scouts start: the bottom-right corner."""
        return self.n_tiles - 1  # bottom-right corner

    @property
    def destination(self) -> int:
        """The destination's tile: the upper-left corner."""
        return 0  # upper-left corner


def neighbours(size: int) -> list[tuple[int, ...]]:
    """Return the 4-connected neighbours of every flat tile index.

    Parameters
    ----------
    size : int
        The map's side.

    Returns
    -------
    list of tuple of int
        Per tile, its neighbours in the order up, down, left, right.
    """
    result = []
    for index in range(size * size):
        row, col = divmod(index, size)
        near = []
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            r, c = row + dr, col + dc
            if 0 <= r < size and 0 <= c < size:
                near.append(r * size + c)
        result.append(tuple(near))
    return result


def sensing_windows(size: int, radius: int) -> np.ndarray:
    """Return which tiles a scout on each tile senses.

    Parameters
    ----------
    size : int
        The map's side.
    radius : int
        The sensing radius (Chebyshev distance).

    Returns
    -------
    numpy.ndarray
        (n_tiles, n_tiles) bool: ``W[c, d]`` is True when tile d lies within ``radius`` of tile c.
    """
    rows, cols = np.divmod(np.arange(size * size), size)
    return (np.abs(rows[:, None] - rows[None, :]) <= radius) & (
        np.abs(cols[:, None] - cols[None, :]) <= radius
    )


@lru_cache(maxsize=8)
def neighbour_table(size: int) -> np.ndarray:
    """Return `neighbours` as an array, for the compiled searches.

    The searches visit neighbours in the same order as `neighbours` lists them.

    Parameters
    ----------
    size : int
        The map's side.

    Returns
    -------
    numpy.ndarray
        (n_tiles, 4) int64, -1 padding the border tiles' rows; cached.
    """
    table = np.full((size * size, 4), -1, dtype=np.int64)
    for tile, near in enumerate(neighbours(size)):
        table[tile, : len(near)] = near
    return table


def reachable(passable: np.ndarray, start: int, near: np.ndarray) -> np.ndarray:
    """Return the tiles reachable from ``start`` through passable tiles.

    Parameters
    ----------
    passable : array_like of bool
        (n_tiles,) which tiles may be crossed.
    start : int
        The flat tile to start from.
    near : numpy.ndarray
        `neighbour_table` of the map's size.

    Returns
    -------
    numpy.ndarray
        (n_tiles,) bool.
    """
    return _flood_fill(np.asarray(passable, dtype=np.bool_), int(start), near)


@numba.njit(cache=True, nogil=True)
def _flood_fill(passable, start, near):  # pragma: no cover
    seen = np.zeros(passable.shape[0], dtype=np.bool_)
    stack = np.empty(passable.shape[0], dtype=np.int64)
    seen[start] = True
    stack[0], top = start, 1
    while top > 0:
        top -= 1
        tile = stack[top]
        for j in range(near.shape[1]):
            n = near[tile, j]
            if n >= 0 and passable[n] and not seen[n]:
                seen[n] = True
                stack[top] = n
                top += 1
    return seen


def corner_tiles(config: GameConfig) -> np.ndarray:
    """Return the tiles kept free: 3 x 3 around the base (where scouts start) and the destination.

    Parameters
    ----------
    config : GameConfig
        The game's constants.

    Returns
    -------
    numpy.ndarray
        (n_tiles,) bool.
    """
    keep = np.zeros((config.size, config.size), dtype=bool)
    keep[:3, :3] = True
    keep[-3:, -3:] = True
    return keep.ravel()


def generate_map(config: GameConfig, seed: int) -> np.ndarray:
    """Draw a seeded true map where the destination is reachable from the base.

    Obstacles are independent per tile with ``obstacle_density``; devices and resources are
    placed on distinct free tiles reachable from the base. Draws are repeated until the
    destination is reachable (the generator's only rejection step).

    Parameters
    ----------
    config : GameConfig
        The game's constants.
    seed : int
        Seeds the map.

    Returns
    -------
    numpy.ndarray
        (n_tiles,) int8 tiles (see `names`: FREE, OBSTACLE, DEVICE, RESOURCE).

    Raises
    ------
    RuntimeError
        When 1000 draws give no connected map.
    """
    rng = np.random.default_rng(seed)
    near = neighbour_table(config.size)
    keep = corner_tiles(config)
    for _ in range(1000):
        tiles = np.where(rng.random(config.n_tiles) < config.obstacle_density, OBSTACLE, FREE)
        tiles[keep] = FREE
        open_tiles = reachable(tiles != OBSTACLE, config.base, near)
        if not open_tiles[config.destination]:
            continue
        candidates = np.flatnonzero(open_tiles & ~keep)
        chosen = rng.choice(candidates, config.n_devices + config.n_resources, replace=False)
        tiles[chosen[: config.n_devices]] = DEVICE
        tiles[chosen[config.n_devices :]] = RESOURCE
        return tiles.astype(np.int8)
    raise RuntimeError(f"generate_map: no connected map in 1000 draws (seed {seed}, {config})")


@dataclass
class GameState:
    """The true state s: map, scouts, what has been seen, investigated and collected.

    Attributes
    ----------
    config : GameConfig
        The game's constants.
    tiles : numpy.ndarray
        The true tiles (flat int8); collected resources become FREE.
    positions : numpy.ndarray
        (K,) the flat tile of each scout.
    known : numpy.ndarray
        (n_tiles,) bool: revealed to the scouts.
    investigated : numpy.ndarray
        (n_tiles,) bool: devices investigated.
    collected : numpy.ndarray
        (n_tiles,) bool: resources collected.
    round : int
        The rounds played.
    reached : bool
        A scout reached the destination.
    history : list of list of int
        The scouts' positions after every move.
    """

    config: GameConfig
    tiles: np.ndarray  # true tiles (flat int8); collected resources become FREE
    positions: np.ndarray  # (K,) flat tile index per scout
    known: np.ndarray  # (n_tiles,) bool: revealed to the scouts
    investigated: np.ndarray  # (n_tiles,) bool: devices investigated
    collected: np.ndarray  # (n_tiles,) bool: resources collected
    round: int = 0
    reached: bool = False
    history: list[list[int]] = field(default_factory=list)  # positions after every move

    def observed_tiles(self) -> np.ndarray:
        """Return the map as the scouts see it: UNKNOWN where nothing was revealed yet.

        Returns
        -------
        numpy.ndarray
            (n_tiles,) int8, a copy.
        """
        view = self.tiles.astype(np.int8).copy()
        view[~self.known] = UNKNOWN
        return view

    @property
    def done(self) -> bool:
        """Whether the game is over: the destination reached, or ``max_rounds`` played."""
        return self.reached or self.round >= self.config.max_rounds

    def fluents(self) -> np.ndarray:
        """Return the fluent vector f in [0, 1]^4 (section 4.1), each normalised by its maximum.

        Returns
        -------
        numpy.ndarray
            (4,) in the order of `names.FLUENTS`: rounds left, devices investigated, map explored,
            resources collected.
        """
        c = self.config
        return np.array(
            [
                1.0 - self.round / c.max_rounds,
                self.investigated.sum() / c.n_devices,
                self.known.sum() / c.n_tiles,
                self.collected.sum() / c.n_resources,
            ]
        )

    def score(self, theta) -> float:
        """Return the team's score: 100 x the theta-weighted sum of normalised fluents.

        Parameters
        ----------
        theta : array_like of float
            A value function on the 4-simplex.

        Returns
        -------
        float
            The score, 0-100.

        Raises
        ------
        ValueError
            When ``theta`` is not on the simplex.
        """
        theta = check_value_function(theta, "score theta")
        return float(100.0 * theta @ self.fluents())


def check_value_function(theta, source: str) -> np.ndarray:
    """Check a value function theta.

    Parameters
    ----------
    theta : array_like of float
        Four weights, >= 0, summing to 1.
    source : str
        Where it came from, for the error.

    Returns
    -------
    numpy.ndarray
        (4,) float.

    Raises
    ------
    ValueError
        Naming ``source``, for the wrong number of weights or weights off the simplex.
    """
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (len(FLUENTS),):
        raise ValueError(f"{source}: a value function has {len(FLUENTS)} weights, got {theta}")
    if np.any(~np.isfinite(theta)) or np.any(theta < 0) or abs(theta.sum() - 1.0) > 1e-6:
        raise ValueError(f"{source}: weights must be >= 0 and sum to 1, got {theta.tolist()}")
    return theta


def new_game(config: GameConfig, seed: int) -> GameState:
    """Start a game on the seeded map, the scouts at the base with their first observation.

    Parameters
    ----------
    config : GameConfig
        The game's constants.
    seed : int
        Seeds the map.

    Returns
    -------
    GameState
        Round 0.

    Raises
    ------
    ValueError
        When ``config.n_scouts`` is above 5.
    """
    tiles = generate_map(config, seed)
    c = config.size
    starts = [config.base, config.base - 1, config.base - c, config.base - c - 1, config.base - 2]
    if config.n_scouts > len(starts):
        raise ValueError(
            f"GameConfig.n_scouts: at most {len(starts)} scouts, got {config.n_scouts}"
        )
    state = GameState(
        config=config,
        tiles=tiles,
        positions=np.array(starts[: config.n_scouts]),
        known=np.zeros(config.n_tiles, dtype=bool),
        investigated=np.zeros(config.n_tiles, dtype=bool),
        collected=np.zeros(config.n_tiles, dtype=bool),
    )
    sense(state, sensing_windows(c, config.sensing_radius))
    return state


def sense(state: GameState, windows: np.ndarray) -> None:
    """Apply the observation o_t ~ O(s_t): reveal every tile within sensing range of a scout.

    Parameters
    ----------
    state : GameState
        Updated in place.
    windows : numpy.ndarray
        `sensing_windows` of the game's size and radius.
    """
    state.known |= windows[state.positions].any(axis=0)


def arrive(state: GameState, scout: int, tile: int) -> None:
    """Move one scout onto ``tile`` and apply what happens there.

    A device is investigated, a resource collected, the destination reached.

    Parameters
    ----------
    state : GameState
        Updated in place.
    scout : int
        The scout's index.
    tile : int
        The flat tile it arrives on.
    """
    state.positions[scout] = tile
    kind = state.tiles[tile]
    if kind == DEVICE:
        state.investigated[tile] = True
    elif kind == RESOURCE and not state.collected[tile]:
        state.collected[tile] = True
        state.tiles[tile] = FREE
    if tile == state.config.destination:
        state.reached = True
