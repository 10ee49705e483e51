"""Grammar prefix trees with probabilities: the data behind the mechanistic explanation panel.

A path from the root (the empty prefix, epsilon) to a node is a prefix of an action sentence.
An action node carries a prefix probability (figure 2.7B, 2.8C) or, in the robot's online
panel, the planner's probability of taking that action next (figure 2.9); an END leaf (the
parsing terminal e) carries the parsing probability of the sentence ending there.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

from howwhy.models.grammar import END

KINDS = ("root", "prefix", "executed", "candidate", "lookahead", "end")


@dataclass
class PrefixNode:
    """One node of a prefix tree.

    Attributes
    ----------
    prefix : tuple of str
        The path from the root.
    symbol : str
        Its last action (or END).
    probability : float
        The node's probability (what it is, the tree's ``title`` says).
    kind : str
        One of ``KINDS``, which colours the node in a figure.
    children : list of PrefixNode
        The nodes below it, in order.
    """

    prefix: tuple[str, ...]
    symbol: str
    probability: float
    kind: str = "prefix"
    children: list[PrefixNode] = field(default_factory=list)

    def add(self, symbol: str, probability: float, kind: str = "prefix") -> PrefixNode:
        """Add a child below this node.

        Parameters
        ----------
        symbol : str
            The child's action, or END for a parsing leaf (its prefix stays this node's).
        probability : float
            The child's probability.
        kind : str
            One of ``KINDS``.

        Returns
        -------
        PrefixNode
            The new child.

        Raises
        ------
        ValueError
            When ``kind`` is not one of ``KINDS``.
        """
        if kind not in KINDS:
            raise ValueError(f"node kind {kind!r} is not one of {KINDS}")
        prefix = self.prefix if symbol == END else self.prefix + (symbol,)
        child = PrefixNode(prefix, symbol, float(probability), kind)
        self.children.append(child)
        return child

    def to_dict(self) -> dict:
        """Return the node and everything below it as JSON values.

        Returns
        -------
        dict
            ``prefix`` (space-separated), ``symbol``, ``probability``, ``kind`` and
            ``children``.
        """
        return {
            "prefix": " ".join(self.prefix),
            "symbol": self.symbol,
            "probability": self.probability,
            "kind": self.kind,
            "children": [c.to_dict() for c in self.children],
        }


@dataclass
class PrefixTree:
    """A rooted prefix tree.

    Attributes
    ----------
    root : PrefixNode
        The empty prefix.
    title : str
        What the probabilities are.
    """

    root: PrefixNode
    title: str = ""

    @classmethod
    def empty(cls, title: str = "") -> PrefixTree:
        """Make a tree of the root alone (epsilon, probability 1).

        Parameters
        ----------
        title : str
            What the probabilities will be.

        Returns
        -------
        PrefixTree
            The new tree.
        """
        return cls(PrefixNode((), "ε", 1.0, "root"), title)

    def nodes(self) -> Iterator[PrefixNode]:
        """Iterate over the nodes depth first, in pre-order, the root first.

        Yields
        ------
        PrefixNode
            Each node of the tree.
        """
        stack = [self.root]
        while stack:
            node = stack.pop()
            yield node
            stack.extend(reversed(node.children))

    def find(self, prefix: tuple[str, ...]) -> PrefixNode | None:
        """Find the action node whose path is ``prefix``.

        Parameters
        ----------
        prefix : tuple of str
            The path from the root.

        Returns
        -------
        PrefixNode or None
            The first such node in pre-order (END leaves excluded), or None.
        """
        for node in self.nodes():
            if node.prefix == tuple(prefix) and node.symbol != END:
                return node
        return None

    def to_dict(self) -> dict:
        """Return the tree as JSON values.

        Returns
        -------
        dict
            ``title`` and ``root`` (``PrefixNode.to_dict``).
        """
        return {"title": self.title, "root": self.root.to_dict()}

    def figure(self, highlight: tuple[str, ...] | None = None):
        """Draw the tree as a matplotlib figure, edges labelled with probabilities.

        Parameters
        ----------
        highlight : tuple of str, optional
            A sentence whose path (and END leaf) is drawn bold.

        Returns
        -------
        matplotlib.figure.Figure
            The figure.
        """
        import matplotlib.pyplot as plt  # 0.25 s; `import howwhy.inference.gep` reads this module

        positions: dict[int, tuple[float, float]] = {}
        leaves = [0]

        def place(node: PrefixNode, depth: int) -> float:
            if not node.children:
                x = float(leaves[0])
                leaves[0] += 1
            else:
                xs = [place(child, depth + 1) for child in node.children]
                x = sum(xs) / len(xs)
            positions[id(node)] = (x, -depth)
            return x

        place(self.root, 0)
        depth = max(-y for _, y in positions.values()) + 1
        fig, ax = plt.subplots(figsize=(max(6, 1.1 * leaves[0]), max(3, 1.2 * depth)))
        colours = {
            "root": "#dddddd",
            "prefix": "#9ecae1",
            "executed": "#74c476",
            "candidate": "#fdd0a2",
            "lookahead": "#eeeeee",
            "end": "#fcbba1",
        }
        on_path = set()
        if highlight is not None:
            on_path = {tuple(highlight[:i]) for i in range(len(highlight) + 1)}
        for node in self.nodes():
            x0, y0 = positions[id(node)]
            for child in node.children:
                x1, y1 = positions[id(child)]
                if child.symbol == END:
                    bold = highlight is not None and child.prefix == tuple(highlight)
                else:
                    bold = child.prefix in on_path
                ax.plot(
                    [x0, x1],
                    [y0, y1],
                    color="firebrick" if bold else "0.5",
                    lw=2 if bold else 1,
                    zorder=1,
                )
                ax.text(
                    (x0 + x1) / 2,
                    (y0 + y1) / 2,
                    format_probability(child.probability),
                    fontsize=7,
                    ha="center",
                    va="center",
                    bbox={"fc": "white", "ec": "none", "pad": 0.5},
                )
            label = "e" if node.symbol == END else node.symbol
            ax.text(
                x0,
                y0,
                label,
                ha="center",
                va="center",
                fontsize=8,
                zorder=2,
                bbox={"boxstyle": "round", "fc": colours[node.kind], "ec": "0.3"},
            )
        ax.set_axis_off()
        ax.set_xlim(-0.7, leaves[0] - 0.3)
        ax.set_ylim(-depth + 0.5, 0.5)
        if self.title:
            ax.set_title(self.title, fontsize=9)
        fig.tight_layout()
        return fig


def format_probability(p: float) -> str:
    """Format a probability with three decimals, or scientific notation below 1e-3 (figure 2.8).

    Parameters
    ----------
    p : float
        The probability.

    Returns
    -------
    str
        The label.
    """
    return f"{p:.3f}" if p >= 1e-3 or p == 0 else f"{p:.1e}"
