"""ASCII and PNG pictures of the scout map, as the scouts see it and as it truly is."""

from __future__ import annotations

import numpy as np

from howwhy.sims.scout.names import DEVICE, FREE, OBSTACLE, RESOURCE, UNKNOWN
from howwhy.sims.scout.world import GameState

SYMBOLS = {UNKNOWN: "?", FREE: ".", OBSTACLE: "#", DEVICE: "!", RESOURCE: "$"}
# The scouts start on and around the base (the bottom-right corner), so while scout 1 stands
# there the base shows as "1": the legend says so rather than promise a B that is not drawn.
LEGEND = (
    "? unknown  . free  # obstacle  ! suspicious device  x investigated device  $ resource  "
    "B base (bottom-right corner, drawn once no scout stands on it)  D destination  1-3 scouts"
)


def _grid(state: GameState, tiles: np.ndarray) -> list[list[str]]:
    c = state.config
    cells = [SYMBOLS[int(t)] for t in tiles]
    for tile in np.flatnonzero(state.investigated):
        if tiles[tile] != UNKNOWN:
            cells[tile] = "x"
    cells[c.base] = "B" if tiles[c.base] != UNKNOWN else "?"
    cells[c.destination] = "D"
    for scout, tile in enumerate(state.positions):
        cells[int(tile)] = str(scout + 1)
    return [cells[r * c.size : (r + 1) * c.size] for r in range(c.size)]


def ascii_map(state: GameState, truth: bool = False) -> str:
    """Draw the map as text, as the scouts see it and, with ``truth``, beside it the true map.

    Parameters
    ----------
    state : GameState
        The game.
    truth : bool
        Also draw the true map, to the right.

    Returns
    -------
    str
        One line per map row (unknown tiles as '?'; `LEGEND` names the symbols).
    """
    seen = _grid(state, state.observed_tiles())
    rows = [" ".join(row) for row in seen]
    if truth:
        true = _grid(state, state.tiles)
        width = len(rows[0])
        header = f"{'scouts see':<{width}}   {'true map'}"
        rows = [header] + [f"{a}   {' '.join(b)}" for a, b in zip(rows, true, strict=True)]
    return "\n".join(rows)


def plot_map(state: GameState, title: str = ""):
    """Draw a matplotlib figure with two panels: the scouts' view and the true map.

    Parameters
    ----------
    state : GameState
        The game.
    title : str
        The figure's title (default: the round).

    Returns
    -------
    matplotlib.figure.Figure
        The figure, with its legend below the panels.
    """
    # pyplot: 0.28 s, which the ASCII map (`howwhy scout play`, each round) need not pay
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    colours = ListedColormap(["#bbbbbb", "#f4f1e8", "#333333", "#d62728", "#2ca02c"])
    c = state.config
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.6))
    for ax, tiles, name in (
        (axes[0], state.observed_tiles(), "as the scouts see it"),
        (axes[1], state.tiles, "true map"),
    ):
        ax.imshow((tiles.reshape(c.size, c.size) + 1), cmap=colours, vmin=0, vmax=4)
        rows, cols = np.divmod(np.flatnonzero(state.investigated), c.size)
        ax.scatter(cols, rows, marker="x", color="white", s=30, label="investigated")
        for step in np.asarray(state.history).reshape(-1, c.n_scouts).T if state.history else []:
            r, col = np.divmod(step, c.size)
            ax.plot(col, r, lw=1, alpha=0.7)
        r, col = np.divmod(state.positions, c.size)
        ax.scatter(col, r, marker="o", color="royalblue", s=50, zorder=3)
        ax.text(c.size - 1, c.size - 1, "B", ha="center", va="center", color="navy")
        ax.text(0, 0, "D", ha="center", va="center", color="navy")
        ax.set(title=name, xticks=[], yticks=[])
    fig.suptitle(title or f"round {state.round}", fontsize=10)
    fig.legend(handles=_map_legend(colours.colors), loc="lower center", ncol=5, fontsize=8)
    fig.tight_layout(rect=(0, 0.12, 1, 1))  # the legend's two rows below the panels
    return fig


def _map_legend(colours):
    """Legend handles of ``plot_map``: the tile colours, the markers, the letters."""
    from matplotlib.lines import Line2D  # loaded by plot_map (see there)
    from matplotlib.patches import Patch

    tiles = ("unknown", "free", "obstacle", "suspicious device", "resource")
    handles = [
        Patch(facecolor=c, edgecolor="0.5", label=n) for c, n in zip(colours, tiles, strict=True)
    ]
    marker = {"linestyle": "none", "markersize": 7}
    return handles + [
        Line2D([], [], marker="x", color="0.4", label="investigated (white x)", **marker),
        Line2D([], [], marker="o", color="royalblue", label="scouts", **marker),
        Line2D([], [], color="0.4", lw=1, label="scout paths"),
        Line2D([], [], marker="$B$", color="navy", label="base", **marker),
        Line2D([], [], marker="$D$", color="navy", label="destination", **marker),
    ]
