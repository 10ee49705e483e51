"""Figure 2.6: a T-AOG drawn as an And-Or graph, with one parse graph highlighted.

Plotting only: the grammar itself (format, parsing, posterior) is ``howwhy.models.grammar``.
"""

from __future__ import annotations

from collections import defaultdict

import matplotlib.pyplot as plt

from howwhy.models.grammar import Grammar, GrammarError

MAX_DRAWN_RULES = 200  # grammar_figure refuses larger grammars: the picture would be unreadable


class GrammarTooLargeError(GrammarError):
    """A grammar with too many rules to draw readably (``grammar_figure``).

    Parameters
    ----------
    rules : int
        The grammar's number of rules (more than ``MAX_DRAWN_RULES``).
    """

    def __init__(self, rules: int):
        self.rules = rules
        self.limit = MAX_DRAWN_RULES
        super().__init__(
            f"the grammar has {rules} rules, too many to draw readably (the limit is "
            f"{MAX_DRAWN_RULES} rules)"
        )


def grammar_figure(grammar: Grammar, title: str = "", highlight=None):
    """Draw the grammar as an And-Or graph (figure 2.6): And-nodes green, Or-nodes blue.

    Or-edges are labelled with branch probabilities.  The graph is drawn as its spanning
    tree from the start symbol: a nonterminal is expanded where it first appears, and later
    uses are drawn as a dashed reference to it.

    Parameters
    ----------
    grammar : Grammar
        The grammar, at most ``MAX_DRAWN_RULES`` rules.
    title : str
        The figure's title.
    highlight : sequence of str, optional
        A sentence whose most probable parse graph is drawn in red, with red numbers giving
        the order of its actions (2.6C).

    Returns
    -------
    matplotlib.figure.Figure
        The figure.

    Raises
    ------
    GrammarTooLargeError
        When the grammar has more than ``MAX_DRAWN_RULES`` rules.
    GrammarError
        When ``highlight`` is ungrammatical.
    """
    if len(grammar.rules) > MAX_DRAWN_RULES:
        raise GrammarTooLargeError(len(grammar.rules))
    used: set[int] = set()
    order: dict[tuple[int, int], list[int]] = defaultdict(list)
    if highlight is not None:
        rules_used, parse_leaves = grammar.viterbi_derivation(highlight)
        used = set(rules_used)
        for time, position in enumerate(parse_leaves, start=1):
            order[position].append(time)
    expanded: set[str] = set()

    # Built and placed with explicit stacks (no recursion), in the order a recursive
    # depth-first build would take: a nonterminal is expanded where it first appears.
    pending: list[dict] = []  # nonterminal nodes still to expand, the next one last

    def leaf(symbol, is_terminal, index, position) -> dict:
        if is_terminal:
            times = order.get((index, position), [])
            return {"label": symbol, "kind": "terminal", "children": [], "times": times}
        return {"label": symbol, "kind": None, "children": []}

    def expand(node: dict) -> list[dict]:
        """Fill a nonterminal node; its nonterminal leaves, left to right."""
        symbol = node["label"]
        if symbol in expanded:
            node["kind"] = "reference"
            return []
        expanded.add(symbol)
        indices = grammar.rule_indices(symbol)
        if len(indices) == 1 and len(grammar.rules[indices[0]].rhs) > 1:
            index = indices[0]
            rule = grammar.rules[index]
            node["kind"] = "and"
            node["children"] = [
                (leaf(s, t, index, p), "", index in used)
                for p, (s, t) in enumerate(zip(rule.rhs, rule.terminal, strict=True))
            ]
            return [c for c, _, _ in node["children"] if c["kind"] is None]
        branches = []
        opened = []
        for index in indices:
            rule = grammar.rules[index]
            pairs = list(zip(rule.rhs, rule.terminal, strict=True))
            if len(pairs) == 1:
                child = leaf(*pairs[0], index, 0)
                if child["kind"] is None:
                    opened.append(child)
            else:
                child = {
                    "label": "",
                    "kind": "and",
                    "children": [
                        (leaf(s, t, index, p), "", index in used) for p, (s, t) in enumerate(pairs)
                    ],
                }
                opened.extend(c for c, _, _ in child["children"] if c["kind"] is None)
            branches.append((child, f"{rule.probability:.2f}", index in used))
        node["kind"] = "or"
        node["children"] = branches
        return opened

    root: dict = {"label": grammar.start, "kind": None, "children": []}
    pending.append(root)
    while pending:
        pending.extend(reversed(expand(pending.pop())))
    columns = 0  # the next free column for a leaf
    placed: list[tuple[dict, float, int]] = []
    # post-order: a leaf takes the next column, a parent the mean of its children's
    stack: list[tuple[dict, int, bool]] = [(root, 0, False)]
    while stack:
        node, depth, done = stack.pop()
        if node["children"] and not done:
            stack.append((node, depth, True))
            stack.extend((child, depth + 1, False) for child, _, _ in reversed(node["children"]))
            continue
        if node["children"]:
            xs = [child["xy"][0] for child, _, _ in node["children"]]
            x = sum(xs) / len(xs)
        else:
            x = float(columns)
            columns += 1
        node["xy"] = (x, -depth)
        placed.append((node, x, depth))
    depth = max(d for _, _, d in placed) + 1
    # 0.34 in per leaf column holds a rotated 6 pt terminal: the induced grammars' 35 leaves
    # fit the report's width (about 1,300 px at the run folder's 110 dpi)
    fig, ax = plt.subplots(figsize=(max(8.0, 0.34 * columns), max(3.0, 0.9 * depth)))
    colours = {"and": "#74c476", "or": "#6baed6", "terminal": "#f0f0f0", "reference": "#ffffff"}
    for node, x, d in placed:
        for child, label, on_parse in node["children"]:
            cx, cy = child["xy"]
            ax.plot(
                [x, cx],
                [-d, cy],
                color="red" if on_parse else "0.45",
                lw=1.8 if on_parse else 0.8,
                zorder=1,
            )
            if label:
                ax.text(  # 3/4 of the way down: neighbouring branches' labels do not touch
                    x + 0.75 * (cx - x),
                    -d + 0.75 * (cy + d),
                    label,
                    fontsize=6,
                    ha="center",
                    va="center",
                    color="navy",
                    bbox={"fc": "white", "ec": "none", "pad": 0.3},
                )
        if node.get("times"):
            ax.text(
                x,
                -d - 0.42,
                ",".join(map(str, node["times"])),
                color="red",
                fontsize=6,
                ha="center",
                va="top",
            )
        style = "dashed" if node["kind"] == "reference" else "solid"
        ax.text(
            x,
            -d,
            node["label"] or "·",
            ha="center",
            va="center",
            fontsize=6,
            rotation=90 if node["kind"] == "terminal" else 0,
            zorder=2,
            bbox={"boxstyle": "round", "fc": colours[node["kind"]], "ec": "0.3", "ls": style},
        )
    ax.set_axis_off()
    ax.set_xlim(-1, columns)
    ax.set_ylim(-depth + 0.3, 0.7)
    counts = grammar.node_counts()
    ax.set_title(
        f"{title}  |G| = {grammar.size:g}, {counts['and_nodes']} And-nodes (green), "
        f"{counts['or_nodes']} Or-nodes (blue)".strip(),
        fontsize=9,
    )
    fig.tight_layout()
    return fig
