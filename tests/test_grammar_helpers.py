"""Helpers for the grammar, Earley and GEP tests: random finite PCFGs, brute-force languages."""

from __future__ import annotations

from collections import defaultdict

from hypothesis import strategies as st

from howwhy.models.grammar import Grammar

FIGURE_2_8 = """
S -> 'grasp' X [1.0]
X -> 'push' 'twist' 'pull' [0.6] | 'pinch' 'twist' 'pull' [0.4]
"""


@st.composite
def finite_grammars(draw, terminals=("a", "b", "c"), levels=3, max_rules=3, max_length=3):
    """A random PCFG whose nonterminal N_i only uses N_j with j > i: a finite language."""
    lines = []
    for level in range(levels):
        count = draw(st.integers(1, max_rules))
        weights = [draw(st.integers(1, 9)) for _ in range(count)]
        total = sum(weights)
        bodies = []
        for weight in weights:
            length = draw(st.integers(1, max_length))
            symbols = []
            for _ in range(length):
                deeper = [f"N{j}" for j in range(level + 1, levels)]
                choices = [f"'{t}'" for t in terminals] + deeper
                symbols.append(draw(st.sampled_from(choices)))
            bodies.append(f"{' '.join(symbols)} [{weight / total!r}]")
        lines.append(f"N{level} -> " + " | ".join(bodies))
    # Unused deeper levels would be unreachable: keep only what N0 reaches.
    reachable = {"N0"}
    changed = True
    while changed:
        changed = False
        for level in range(levels):
            if f"N{level}" in reachable:
                for j in range(level + 1, levels):
                    if f"N{j}" in lines[level] and f"N{j}" not in reachable:
                        reachable.add(f"N{j}")
                        changed = True
    text = "\n".join(line for line in lines if line.split()[0] in reachable)
    return Grammar.from_string(text)


def language(grammar: Grammar) -> dict[tuple[str, ...], float]:
    """Every sentence of a finite grammar with its probability (derivations summed)."""
    memo: dict[str, dict] = {}

    def expand(symbol: str) -> dict[tuple[str, ...], float]:
        if symbol in memo:
            return memo[symbol]
        out: dict[tuple[str, ...], float] = defaultdict(float)
        for rule in grammar.rules_for(symbol):
            partial = {(): rule.probability}
            for s, is_terminal in zip(rule.rhs, rule.terminal, strict=True):
                options = {(s,): 1.0} if is_terminal else expand(s)
                partial = _combine(partial, options)
            for sentence, p in partial.items():
                out[sentence] += p
        memo[symbol] = dict(out)
        return memo[symbol]

    return expand(grammar.start)


def _combine(partial, options):
    out: dict[tuple[str, ...], float] = defaultdict(float)
    for left, p in partial.items():
        for right, q in options.items():
            out[left + right] += p * q
    return dict(out)
