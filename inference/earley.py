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
pay one Earley step per tree node.  The cache is a trie of chart sets (one per prefix), walked
in a loop, so a sentence of any length costs neither recursion depth nor a tuple key per prefix.

Scaling: the alpha and gamma of chart set k are stored divided by a power of two
S_k = 2**e_k (gamma of a state from origin i by S_k / S_i), so completion and prediction, whose
products are scale-consistent, are unchanged, and only scanning multiplies by S_{k-1} / S_k.
e_k moves only when the scaled prefix probability drops below 2**-100, to a power of two, so
the arithmetic of ordinary sentences is bit-for-bit that of plain floats, while a 10,000-word
sentence keeps its next-symbol law exact and its log prefix / sentence probabilities finite
(``log_prefix_probability``; the linear values underflow to 0 there, as floats must).
"""

from __future__ import annotations

import heapq
import math
from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from howwhy.models.grammar import END, Grammar

Key = tuple[int, int, int]  # (rule index, dot position, origin position)


class UngrammaticalPrefixError(ValueError):
    """A next-symbol distribution was asked for a prefix of probability 0."""


class _ChartSet:
    """Earley states at one position: alpha and gamma per state, indexed by next symbol."""

    __slots__ = (
        "alpha",
        "gamma",
        "waiting",
        "scanning",
        "scaled_prefix",
        "scaled_end",
        "exponent",
        "children",
    )

    def __init__(self):
        self.alpha: dict[Key, float] = {}  # divided by 2**exponent
        self.gamma: dict[Key, float] = {}  # from origin i: divided by 2**(exponent - e_i)
        self.waiting: dict[int, list[Key]] = defaultdict(list)  # next nonterminal -> states
        self.scanning: dict[int, list[Key]] = defaultdict(list)  # next terminal -> states
        self.scaled_prefix = 0.0  # prefix probability / 2**exponent
        self.scaled_end = 0.0  # the sentence probability of the prefix / 2**exponent
        self.exponent = 0
        self.children: dict[int, _ChartSet] = {}  # next terminal -> chart set (the cache trie)

    @property
    def prefix_probability(self) -> float:
        return math.ldexp(self.scaled_prefix, self.exponent)

    @property
    def end_probability(self) -> float:
        return math.ldexp(self.scaled_end, self.exponent)

    @property
    def log_prefix_probability(self) -> float:
        return _log_scaled(self.scaled_prefix, self.exponent)

    @property
    def log_end_probability(self) -> float:
        return _log_scaled(self.scaled_end, self.exponent)


_LOG2 = math.log(2.0)
_MEMO_LENGTH = 64  # prefixes up to this long are memoised by tuple as well as in the trie
_RESCALE_BELOW = 2.0**-100  # rescale a chart set whose scaled prefix probability is this small


def _log_scaled(value: float, exponent: int) -> float:
    return math.log(value) + exponent * _LOG2 if value > 0.0 else -math.inf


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
        first = _ChartSet()
        first.scaled_prefix = 1.0
        self._add(first, (self._dummy, 0, 0), 1.0, 1.0)
        self._predict_into(first, 0)
        self._root = first
        self._memo: dict[tuple[int, ...], _ChartSet] = {(): first}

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

    def log_prefix_probability(self, symbols: Sequence[str]) -> float:
        """log p(symbols ... | G), finite however long the prefix (-inf when ungrammatical)."""
        return self._chart(self.encode(symbols)).log_prefix_probability

    def log_sentence_probability(self, symbols: Sequence[str]) -> float:
        """log p(symbols | G), finite however long the sentence (-inf when not in the language)."""
        codes = self.encode(symbols)
        return self._chart(codes).log_end_probability if codes else -math.inf

    def next_symbol_distribution(self, prefix: Sequence[str]) -> dict[str, float]:
        """p(next | prefix, G) over the terminals and END (the sentence ends); sums to 1."""
        return self.next_distribution_codes(self.encode(prefix), labelled=True)

    def next_distribution_codes(self, prefix: tuple[int, ...], labelled: bool = False):
        """The next-symbol law of an encoded prefix: an array (terminals..., END) or a dict."""
        chart = self._chart(prefix)
        if chart.scaled_prefix <= 0.0:
            words = " ".join(self.terminals[c] for c in prefix)
            raise UngrammaticalPrefixError(f"prefix {words!r} has probability 0 under the grammar")
        law = np.zeros(len(self.terminals) + 1)
        for code, keys in chart.scanning.items():
            law[code] = sum(chart.alpha[k] for k in keys)
        law[-1] = chart.scaled_end
        law /= chart.scaled_prefix
        if not labelled:
            return law
        names = self.terminals + (END,)
        return {name: float(p) for name, p in zip(names, law, strict=True)}

    def chart_probabilities(self, prefix: tuple[int, ...]) -> tuple[float, float]:
        """(prefix probability, sentence probability) of an encoded prefix."""
        chart = self._chart(prefix)
        return chart.prefix_probability, chart.end_probability

    def log_chart_probabilities(self, prefix: tuple[int, ...]) -> tuple[float, float]:
        """(log prefix probability, log sentence probability) of an encoded prefix."""
        chart = self._chart(prefix)
        return chart.log_prefix_probability, chart.log_end_probability

    def clear_cache(self) -> None:
        """Forget every chart set except the empty prefix's (the next query reparses)."""
        self._root.children = {}
        self._memo = {(): self._root}

    # ----- the algorithm ----------------------------------------------------------------
    def _chart(self, prefix: tuple[int, ...]) -> _ChartSet:
        """The chart set after ``prefix``: walk the cache trie, stepping where it ends.

        Short prefixes (the action sentences planners and GEP query) are also memoised by their
        tuple, one dict look-up instead of a walk; long ones are only in the trie.
        """
        chart = self._memo.get(prefix)
        if chart is None:
            chart = self._walk(prefix)
            if len(prefix) <= _MEMO_LENGTH:
                self._memo[prefix] = chart
        return chart

    def _walk(self, prefix: tuple[int, ...]) -> _ChartSet:
        chart = self._root
        path = [chart]  # the chart sets of the prefix so far, for completion
        for code in prefix:
            child = chart.children.get(code)
            if child is None:
                child = self._step(chart, code, path)
                chart.children[code] = child
            path.append(child)
            chart = child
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

    def _step(self, previous: _ChartSet, code: int, path: list[_ChartSet]) -> _ChartSet:
        """Scan ``code`` from ``previous`` (the last of ``path``, the chart sets of the prefix),
        then complete and predict (Stolcke 1995, sec. 4)."""
        position = len(path)
        chart = _ChartSet()
        chart.exponent = previous.exponent
        if previous.scaled_prefix <= 0.0:
            return chart
        agenda: list[tuple[int, Key]] = []
        for scanned in previous.scanning.get(code, ()):
            rule, dot, origin = scanned
            key = (rule, dot + 1, origin)
            self._add(chart, key, previous.alpha[scanned], previous.gamma[scanned])
            if self._next[rule][dot + 1] == 0:
                heapq.heappush(agenda, (-origin, key))
        scaled = sum(chart.alpha.values())
        if 0.0 < scaled < _RESCALE_BELOW:  # move the scale by a power of two (exact)
            shift = math.frexp(scaled)[1]
            chart.exponent += shift
            for key in chart.alpha:
                chart.alpha[key] = math.ldexp(chart.alpha[key], -shift)
                chart.gamma[key] = math.ldexp(chart.gamma[key], -shift)
            scaled = sum(chart.alpha.values())
        chart.scaled_prefix = scaled
        # Complete in decreasing origin: without empty rules, completing a state that started
        # at j only finishes non-unit states that started before j, so each is final when popped.
        while agenda:
            _, finished = heapq.heappop(agenda)
            rule, _, origin = finished
            inner = chart.gamma[finished]
            source = path[origin]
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
        chart.scaled_end = chart.gamma.get((self._dummy, 1, 0), 0.0)
        self._predict_into(chart, position)
        return chart
