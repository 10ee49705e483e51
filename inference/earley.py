"""Earley-Stolcke probabilistic parser: prefix and sentence probabilities, next-symbol laws.

Stolcke (1995), "An efficient probabilistic context-free parsing algorithm that computes prefix
probabilities".  Each Earley state ``X -> lambda . mu`` (started at position i) carries a forward
probability alpha (the total probability of all derivations of the prefix read so far that pass
through the state) and an inner probability gamma (of the part between i and the dot).
Left recursion and unit-production cycles are summed in closed form by the left-corner and unit
closure matrices R_L = (I - P_L)^-1 and R_U = (I - P_U)^-1, so prediction and completion each
touch a state once.

The symbolic planner of section 2.2.2 sits on it: p(a_{t+1} | a_{0:t}, G) is the ratio of two
prefix probabilities; ``howwhy.inference.planners.SymbolicPlanner`` takes its argmax (eq. 2.5)
or samples it (eq. 2.6).

The chart for a prefix extends the chart of the prefix one symbol shorter, and every chart set
is cached by its prefix, so planners and the generalized Earley parser that walk a prefix tree
pay one Earley step per tree node.  Probabilities are plain floats (no rescaling): fine for
action sentences, which are tens of symbols long, not thousands.
"""

from __future__ import annotations

import heapq
from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from howwhy.models.grammar import END, Grammar

Key = tuple[int, int, int]  # (rule index, dot position, origin position)


class UngrammaticalPrefixError(ValueError):
    """A next-symbol distribution was asked for a prefix of probability 0."""


class _ChartSet:
    """Earley states at one position: alpha and gamma per state, indexed by next symbol."""

    __slots__ = ("alpha", "gamma", "waiting", "scanning", "prefix_probability", "end_probability")

    def __init__(self):
        self.alpha: dict[Key, float] = {}
        self.gamma: dict[Key, float] = {}
        self.waiting: dict[int, list[Key]] = defaultdict(list)  # next nonterminal -> states
        self.scanning: dict[int, list[Key]] = defaultdict(list)  # next terminal -> states
        self.prefix_probability = 0.0
        self.end_probability = 0.0  # the sentence probability of the prefix


class EarleyParser:
    """Stolcke's probabilistic Earley parser over a :class:`howwhy.models.grammar.Grammar`."""

    def __init__(self, grammar: Grammar):
        self.grammar = grammar
        self.terminals = grammar.terminals
        self._terminal_index = {t: i for i, t in enumerate(grammar.terminals)}
        nonterminals = len(grammar.nonterminals)
        rules = grammar.rules
        self._lhs = [grammar.index(r.lhs) for r in rules]
        # per rule and dot: +(terminal id + 1), -(nonterminal id + 1), or 0 when complete
        self._next: list[tuple[int, ...]] = []
        for rule in rules:
            codes = []
            for symbol, is_terminal in zip(rule.rhs, rule.terminal, strict=True):
                if is_terminal:
                    codes.append(self._terminal_index[symbol] + 1)
                else:
                    codes.append(-(grammar.index(symbol) + 1))
            self._next.append(tuple(codes) + (0,))
        self._unit = [r.is_unit for r in rules]
        self._probability = [r.probability for r in rules]
        # the dummy rule "-> start" that frames every parse
        self._dummy = len(rules)
        self._next.append((-(grammar.index(grammar.start) + 1), 0))
        self._unit.append(True)

        left_corner = np.zeros((nonterminals, nonterminals))
        unit = np.zeros((nonterminals, nonterminals))
        for index, rule in enumerate(rules):
            if not rule.terminal[0]:
                left_corner[self._lhs[index], grammar.index(rule.rhs[0])] += rule.probability
                if rule.is_unit:
                    unit[self._lhs[index], grammar.index(rule.rhs[0])] += rule.probability
        identity = np.eye(nonterminals)
        r_left = np.linalg.inv(identity - left_corner)
        r_unit = np.linalg.inv(identity - unit)
        # prediction from a state waiting on Z: every rule Y -> nu with R_L(Z, Y) > 0
        self._predict: list[list[tuple[int, float]]] = [
            [
                (index, float(r_left[z, self._lhs[index]]) * rule.probability)
                for index, rule in enumerate(rules)
                if r_left[z, self._lhs[index]] > 1e-300
            ]
            for z in range(nonterminals)
        ]
        # completion of a finished Y advances states waiting on Z with R_U(Z, Y) > 0
        self._complete_into: list[list[tuple[int, float]]] = [
            [(z, float(r_unit[z, y])) for z in range(nonterminals) if r_unit[z, y] > 1e-300]
            for y in range(nonterminals)
        ]
        self._sets: dict[tuple[int, ...], _ChartSet] = {}
        first = _ChartSet()
        first.prefix_probability = 1.0
        self._add(first, (self._dummy, 0, 0), 1.0, 1.0)
        self._predict_into(first, 0)
        self._sets[()] = first

    # ----- public API -------------------------------------------------------------------
    def encode(self, symbols: Sequence[str], what: str = "symbol") -> tuple[int, ...]:
        """Terminal ids of ``symbols``; an unknown one raises ValueError naming it."""
        if isinstance(symbols, str):
            symbols = symbols.split()
        codes = []
        for position, symbol in enumerate(symbols):
            code = self._terminal_index.get(symbol)
            if code is None:
                raise ValueError(
                    f"{what} {symbol!r} at position {position} is not a terminal of the "
                    f"grammar (terminals: {', '.join(self.terminals)})"
                )
            codes.append(code)
        return tuple(codes)

    def prefix_probability(self, symbols: Sequence[str]) -> float:
        """p(symbols ... | G): the probability that a sentence of G starts with ``symbols``."""
        return self._chart(self.encode(symbols)).prefix_probability

    def sentence_probability(self, symbols: Sequence[str]) -> float:
        """p(symbols | G): the probability that G generates exactly ``symbols``."""
        codes = self.encode(symbols)
        return self._chart(codes).end_probability if codes else 0.0

    def next_symbol_distribution(self, prefix: Sequence[str]) -> dict[str, float]:
        """p(next | prefix, G) over the terminals and END (the sentence ends); sums to 1."""
        return self.next_distribution_codes(self.encode(prefix), labelled=True)

    def next_distribution_codes(self, prefix: tuple[int, ...], labelled: bool = False):
        """The next-symbol law of an encoded prefix: an array (terminals..., END) or a dict."""
        chart = self._chart(prefix)
        if chart.prefix_probability <= 0.0:
            words = " ".join(self.terminals[c] for c in prefix)
            raise UngrammaticalPrefixError(f"prefix {words!r} has probability 0 under the grammar")
        law = np.zeros(len(self.terminals) + 1)
        for code, keys in chart.scanning.items():
            law[code] = sum(chart.alpha[k] for k in keys)
        law[-1] = chart.end_probability
        law /= chart.prefix_probability
        if not labelled:
            return law
        names = self.terminals + (END,)
        return {name: float(p) for name, p in zip(names, law, strict=True)}

    def chart_probabilities(self, prefix: tuple[int, ...]) -> tuple[float, float]:
        """(prefix probability, sentence probability) of an encoded prefix."""
        chart = self._chart(prefix)
        return chart.prefix_probability, chart.end_probability

    def clear_cache(self) -> None:
        """Forget every chart set except the empty prefix's (the next query reparses)."""
        self._sets = {(): self._sets[()]}

    # ----- the algorithm ----------------------------------------------------------------
    def _chart(self, prefix: tuple[int, ...]) -> _ChartSet:
        chart = self._sets.get(prefix)
        if chart is None:
            chart = self._step(self._chart(prefix[:-1]), prefix)
            self._sets[prefix] = chart
        return chart

    def _add(self, chart: _ChartSet, key: Key, alpha: float, gamma: float) -> bool:
        """Add alpha and gamma to a state; True when the state is new."""
        if key in chart.alpha:
            chart.alpha[key] += alpha
            chart.gamma[key] += gamma
            return False
        chart.alpha[key] = alpha
        chart.gamma[key] = gamma
        code = self._next[key[0]][key[1]]
        if code > 0:
            chart.scanning[code - 1].append(key)
        elif code < 0:
            chart.waiting[-code - 1].append(key)
        return True

    def _predict_into(self, chart: _ChartSet, position: int) -> None:
        # Only states that were scanned or completed here predict: R_L already folds in the
        # predictions that predicted states would make.
        sources = [(k, chart.alpha[k]) for keys in chart.waiting.values() for k in keys if k[1] > 0]
        if position == 0:
            sources = [((self._dummy, 0, 0), 1.0)]
        for (rule, dot, _), alpha in sources:
            z = -self._next[rule][dot] - 1
            for predicted, weight in self._predict[z]:
                key = (predicted, 0, position)
                if key in chart.alpha:
                    chart.alpha[key] += alpha * weight
                else:
                    self._add(chart, key, alpha * weight, self._probability[predicted])

    def _step(self, previous: _ChartSet, prefix: tuple[int, ...]) -> _ChartSet:
        """Scan prefix[-1] from ``previous``, then complete and predict (Stolcke 1995, sec. 4)."""
        position = len(prefix)
        chart = _ChartSet()
        if previous.prefix_probability <= 0.0:
            return chart
        agenda: list[tuple[int, Key]] = []
        for scanned in previous.scanning.get(prefix[-1], ()):
            rule, dot, origin = scanned
            key = (rule, dot + 1, origin)
            self._add(chart, key, previous.alpha[scanned], previous.gamma[scanned])
            if self._next[rule][dot + 1] == 0:
                heapq.heappush(agenda, (-origin, key))
        chart.prefix_probability = sum(chart.alpha.values())
        # Complete in decreasing origin: without empty rules, completing a state that started
        # at j only finishes non-unit states that started before j, so each is final when popped.
        while agenda:
            _, finished = heapq.heappop(agenda)
            rule, _, origin = finished
            inner = chart.gamma[finished]
            source = self._sets[prefix[:origin]]
            for z, closure in self._complete_into[self._lhs[rule]]:
                for waiting in source.waiting.get(z, ()):
                    w_rule, w_dot, w_origin = waiting
                    key = (w_rule, w_dot + 1, w_origin)
                    factor = closure * inner
                    new = self._add(
                        chart, key, source.alpha[waiting] * factor, source.gamma[waiting] * factor
                    )
                    if new and self._next[w_rule][w_dot + 1] == 0 and not self._unit[w_rule]:
                        heapq.heappush(agenda, (-w_origin, key))
        chart.end_probability = chart.gamma.get((self._dummy, 1, 0), 0.0)
        self._predict_into(chart, position)
        return chart
