"""Earley-Stolcke probabilistic parser: prefix and sentence probabilities, next-symbol laws.

Stolcke (1995), "An efficient probabilistic context-free parsing algorithm that computes prefix
probabilities".  Each Earley state ``X -> lambda . mu`` (started at position i) carries a forward
probability alpha (the total probability of all derivations of the prefix read so far that pass
through the state) and an inner probability gamma (of the part between i and the dot).
Left recursion and unit-production cycles are summed in closed form by the left-corner and unit
closure matrices R_L = (I - P_L)^-1 and R_U = (I - P_U)^-1, so prediction and completion each
touch a state once.

Predicted states are not stored one by one: every state ``Y -> . nu`` predicted at position i
has forward probability v_i(Y) p(Y -> nu) with v_i = w_i R_L, w_i(Z) the forward mass of the
states at i waiting on Z, and inner probability p(Y -> nu).  A chart set keeps only w_i, and a
predicted state is made when it is scanned or completed: a step costs what the scanned
terminal and the completions touch, not the size of the grammar's prediction closure (a
5,000-rule grammar predicts thousands of states per position, of which one terminal scans a
few).  The next-symbol law adds the predicted states' share as v_i F, F(Y, a) the
probability that Y's rule starts with terminal a; it is computed once per chart set and kept.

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
        "sources",
        "source_alpha",
        "law",
        "made",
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
        # w_i of the predicted states: nonterminals waited on and their forward mass
        self.sources: np.ndarray | None = None
        self.source_alpha: np.ndarray | None = None
        self.law: np.ndarray | None = None  # the next-symbol law, once asked for
        self.made: dict[tuple[bool, int], list] = {}  # predicted states made, by first symbol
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
    """Stolcke's probabilistic Earley parser over a ``howwhy.models.grammar.Grammar``.

    Parameters
    ----------
    grammar : Grammar
        The grammar G to parse with.
    """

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
        # R_L(Z, Y) at rounding level (or below 0) is no left-corner path: Y is not predicted
        r_left[r_left <= 1e-300] = 0.0
        self._r_left = r_left
        # rules by their first symbol (terminal id or nonterminal id): index, lhs, probability
        first_terminal: list[list[int]] = [[] for _ in grammar.terminals]
        first_nonterminal: list[list[int]] = [[] for _ in range(nonterminals)]
        self._starts_with = np.zeros((nonterminals, len(grammar.terminals)))  # F(Y, a)
        for index, rule in enumerate(rules):
            code = self._next[index][0]
            if code > 0:
                first_terminal[code - 1].append(index)
                self._starts_with[self._lhs[index], code - 1] += rule.probability
            else:
                first_nonterminal[-code - 1].append(index)
        lhs = np.array(self._lhs, dtype=np.int64)
        probability = np.array(self._probability, dtype=float)

        def table(indices):
            indices = np.array(indices, dtype=np.int64)
            return indices, lhs[indices], probability[indices], indices.tolist()

        self._first_terminal = [table(indices) for indices in first_terminal]
        self._first_nonterminal = [table(indices) for indices in first_nonterminal]
        # completion of a finished Y advances states waiting on Z with R_U(Z, Y) > 0
        self._complete_into: list[list[tuple[int, float]]] = []
        for y in range(nonterminals):
            into = np.flatnonzero(r_unit[:, y] > 1e-300)
            self._complete_into.append(
                list(zip(into.tolist(), r_unit[into, y].tolist(), strict=True))
            )
        first = _ChartSet()
        first.scaled_prefix = 1.0
        self._add(first, (self._dummy, 0, 0), 1.0, 1.0)
        first.sources = np.array([grammar.index(grammar.start)], dtype=np.int64)
        first.source_alpha = np.array([1.0])
        self._root = first
        self._memo: dict[tuple[int, ...], _ChartSet] = {(): first}

    # ----- public API -------------------------------------------------------------------
    def encode(self, symbols: Sequence[str], what: str = "symbol") -> tuple[int, ...]:
        """Return the terminal ids of ``symbols``.

        Parameters
        ----------
        symbols : sequence of str or str
            Terminals (a string is split on whitespace).
        what : str
            What a symbol is called in the error message.

        Returns
        -------
        tuple of int
            One id per symbol, indices into ``terminals``.

        Raises
        ------
        ValueError
            Naming the first symbol that is not a terminal of the grammar, and its position.
        """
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
        """Return p(symbols ... | G): the probability that a sentence of G starts with ``symbols``.

        Parameters
        ----------
        symbols : sequence of str or str
            The prefix's terminals.

        Returns
        -------
        float
            The prefix probability.

        Raises
        ------
        ValueError
            When a symbol is not a terminal of the grammar.
        """
        return self._chart(self.encode(symbols)).prefix_probability

    def sentence_probability(self, symbols: Sequence[str]) -> float:
        """Return p(symbols | G): the probability that G generates exactly ``symbols``.

        Parameters
        ----------
        symbols : sequence of str or str
            The sentence's terminals.

        Returns
        -------
        float
            The sentence probability (0 for the empty sentence).

        Raises
        ------
        ValueError
            When a symbol is not a terminal of the grammar.
        """
        codes = self.encode(symbols)
        return self._chart(codes).end_probability if codes else 0.0

    def log_prefix_probability(self, symbols: Sequence[str]) -> float:
        """Return log p(symbols ... | G), finite however long the prefix.

        Parameters
        ----------
        symbols : sequence of str or str
            The prefix's terminals.

        Returns
        -------
        float
            The log prefix probability; -inf when the prefix is ungrammatical.

        Raises
        ------
        ValueError
            When a symbol is not a terminal of the grammar.
        """
        return self._chart(self.encode(symbols)).log_prefix_probability

    def log_sentence_probability(self, symbols: Sequence[str]) -> float:
        """Return log p(symbols | G), finite however long the sentence.

        Parameters
        ----------
        symbols : sequence of str or str
            The sentence's terminals.

        Returns
        -------
        float
            The log sentence probability; -inf when the sentence is not in the language.

        Raises
        ------
        ValueError
            When a symbol is not a terminal of the grammar.
        """
        codes = self.encode(symbols)
        return self._chart(codes).log_end_probability if codes else -math.inf

    def next_symbol_distribution(self, prefix: Sequence[str]) -> dict[str, float]:
        """Return p(next | prefix, G) over the terminals and END (the sentence ends).

        Parameters
        ----------
        prefix : sequence of str or str
            The terminals read so far.

        Returns
        -------
        dict of str to float
            One probability per terminal and ``END``; they sum to 1.

        Raises
        ------
        ValueError
            When a symbol is not a terminal of the grammar.
        UngrammaticalPrefixError
            When the prefix has probability 0.
        """
        return self.next_distribution_codes(self.encode(prefix), labelled=True)

    def next_distribution_codes(self, prefix: tuple[int, ...], labelled: bool = False):
        """Return the next-symbol law of an encoded prefix.

        Parameters
        ----------
        prefix : tuple of int
            Terminal ids (``encode``).
        labelled : bool
            Return a dict keyed by symbol instead of an array.

        Returns
        -------
        numpy.ndarray or dict of str to float
            p(next | prefix, G) over (terminals..., END), a fresh array or a dict.

        Raises
        ------
        UngrammaticalPrefixError
            When the prefix has probability 0.
        """
        chart = self._chart(prefix)
        if chart.scaled_prefix <= 0.0:
            words = " ".join(self.terminals[c] for c in prefix)
            raise UngrammaticalPrefixError(f"prefix {words!r} has probability 0 under the grammar")
        if chart.law is None:
            law = np.zeros(len(self.terminals) + 1)
            for code, keys in chart.scanning.items():
                law[code] = sum(chart.alpha[k] for k in keys)
            predicted = self._predicted(chart)
            if predicted is not None:
                law[:-1] += predicted @ self._starts_with
            law[-1] = chart.scaled_end
            law /= chart.scaled_prefix
            chart.law = law
        law = chart.law.copy()
        if not labelled:
            return law
        names = self.terminals + (END,)
        return {name: float(p) for name, p in zip(names, law, strict=True)}

    def chart_probabilities(self, prefix: tuple[int, ...]) -> tuple[float, float]:
        """Return the prefix and sentence probabilities of an encoded prefix.

        Parameters
        ----------
        prefix : tuple of int
            Terminal ids (``encode``).

        Returns
        -------
        prefix_probability : float
            p(prefix ... | G).
        sentence_probability : float
            p(prefix | G).
        """
        chart = self._chart(prefix)
        return chart.prefix_probability, chart.end_probability

    def log_chart_probabilities(self, prefix: tuple[int, ...]) -> tuple[float, float]:
        """Return the log prefix and log sentence probabilities of an encoded prefix.

        Parameters
        ----------
        prefix : tuple of int
            Terminal ids (``encode``).

        Returns
        -------
        log_prefix_probability : float
            log p(prefix ... | G).
        log_sentence_probability : float
            log p(prefix | G).
        """
        chart = self._chart(prefix)
        return chart.log_prefix_probability, chart.log_end_probability

    def clear_cache(self) -> None:
        """Forget every chart set except the empty prefix's (the next query reparses)."""
        self._root.children = {}
        self._memo = {(): self._root}

    # ----- the algorithm ----------------------------------------------------------------
    def _chart(self, prefix: tuple[int, ...]) -> _ChartSet:
        """Return the chart set after ``prefix``: walk the cache trie, stepping where it ends.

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

    def _predict_into(self, chart: _ChartSet) -> None:
        """Record w_i: the forward mass of the states here waiting on each nonterminal.

        Only states that were scanned or completed here predict (all stored states have a dot
        past 0): R_L already folds in the predictions that predicted states would make.
        """
        mass: dict[int, float] = {}
        for z, keys in chart.waiting.items():
            total = sum(chart.alpha[k] for k in keys)
            if total > 0.0:
                mass[z] = total
        if mass:
            chart.sources = np.fromiter(mass.keys(), dtype=np.int64, count=len(mass))
            chart.source_alpha = np.fromiter(mass.values(), dtype=float, count=len(mass))

    def _predicted(self, chart: _ChartSet) -> np.ndarray | None:
        """v_i = w_i R_L: the forward mass of each nonterminal predicted at this position."""
        if chart.sources is None:
            return None
        return chart.source_alpha @ self._r_left[chart.sources]

    def _predicted_states(self, chart: _ChartSet, terminal: bool, code: int, origin: int):
        """Make the states predicted at ``chart`` whose rule starts with ``code``.

        They are the (key, alpha, gamma) of the states predicted at ``chart`` (position
        ``origin``) whose rule starts with terminal / nonterminal ``code``, with forward mass,
        their dot moved past that symbol; made once per chart set and symbol.
        """
        made = chart.made.get((terminal, code))
        if made is not None:
            return made
        table = (self._first_terminal if terminal else self._first_nonterminal)[code]
        indices, lhs, probability, index_list = table
        made = []
        if chart.sources is not None and len(indices):
            # only the entries of v_i that these rules need: w_i R_L(., lhs)
            predicted = chart.source_alpha @ self._r_left[chart.sources[:, None], lhs]
            alphas = (predicted * probability).tolist()
            made = [
                ((index, 1, origin), alpha, p)
                for index, alpha, p in zip(index_list, alphas, probability.tolist(), strict=True)
                if alpha > 0.0
            ]
        chart.made[(terminal, code)] = made
        return made

    def _step(self, previous: _ChartSet, code: int, path: list[_ChartSet]) -> _ChartSet:
        """Scan ``code`` from ``previous``, then complete and predict (Stolcke 1995, sec. 4).

        ``previous`` is the last of ``path``, the chart sets of the prefix.
        """
        position = len(path)
        chart = _ChartSet()
        chart.exponent = previous.exponent
        if previous.scaled_prefix <= 0.0:
            return chart
        agenda: list[tuple[int, Key]] = []
        scanned_states = [
            ((rule, dot + 1, origin), previous.alpha[state], previous.gamma[state])
            for state in previous.scanning.get(code, ())
            for rule, dot, origin in (state,)
        ]
        scanned_states += self._predicted_states(previous, True, code, position - 1)
        for key, alpha, gamma in scanned_states:
            self._add(chart, key, alpha, gamma)
            if self._next[key[0]][key[1]] == 0:
                heapq.heappush(agenda, (-key[2], key))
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
                waiting = [
                    ((w_rule, w_dot + 1, w_origin), source.alpha[state], source.gamma[state])
                    for state in source.waiting.get(z, ())
                    for w_rule, w_dot, w_origin in (state,)
                ]
                waiting += self._predicted_states(source, False, z, origin)
                factor = closure * inner
                for key, alpha, gamma in waiting:
                    new = self._add(chart, key, alpha * factor, gamma * factor)
                    w_rule = key[0]
                    if new and self._next[w_rule][key[1]] == 0 and not self._unit[w_rule]:
                        heapq.heappush(agenda, (-key[2], key))
        chart.scaled_end = chart.gamma.get((self._dummy, 1, 0), 0.0)
        self._predict_into(chart)
        return chart
