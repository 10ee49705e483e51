"""Stochastic And-Or grammar (T-AOG) as a PCFG: file format, validation, size, eq. 2.4 posterior.

A T-AOG is a probabilistic context-free grammar read as an And-Or graph: a nonterminal with one
rule is an And-node (its right side is a sequence), a nonterminal with several rules is an
Or-node (branch probabilities on the rules), and terminals are actions.  Files use NLTK's PCFG
text format, one left side per line, alternatives separated by ``|``::

    S -> 'grasp' X [1.0]
    X -> 'push' 'twist' 'pull' [0.6] | 'pinch' 'twist' 'pull' [0.4]

The first rule's left side is the start symbol (NLTK's ``%start X`` line names another one);
a line ending in a backslash continues on the next, and so does a line that starts with ``|``.
Empty right sides are not supported (the dissertation's action grammars have none, and the
parsers rely on it).  Terminals must not contain whitespace: sentences, corpora and the GEP's
prefix keys separate symbols by spaces, so a terminal ``'a b'`` would read as two.

Each nonterminal's alternatives must sum to 1.  Sums within ``SUM_TOLERANCE`` of 1 (0.01,
NLTK's own ``PCFG.EPSILON``, bounds included, so every grammar NLTK's PCFG accepts loads) are
rescaled to sum to 1 exactly and listed in ``Grammar.renormalized``, so files written with
rounded probabilities (NLTK writes ``%g``: three equal alternatives sum to 0.999999) load.
Larger deviations are an error unless ``renormalize=True``, which rescales any positive sum.
Sums within 1e-9 of 1 are float rounding: kept as they are and not listed.

The grammar posterior (eq. 2.4), p(G|X) = exp(-alpha |G|) prod_i p(x_i|G) / Z, is declared in
numpyro in ``howwhy.models.grammar_posterior`` (re-exported here), with Dirichlet priors on
each Or-node's branch probabilities, beside its conjugate closed form.  Its log score
for the structure search, -alpha |G| + log p(X|G), is ``howwhy.inference.induction``'s
(``log_posterior``, ``corpus_log_likelihood``), with p(x|G) from the Earley-Stolcke parser.
"""

from __future__ import annotations

import math
import re
from collections import defaultdict
from dataclasses import dataclass, replace
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from howwhy.models.grammar_posterior import (
    BranchCounts,
    exact_branch_posterior,
    grammar_posterior_model,
)

__all__ = [  # the grammar, and eq. 2.4's numpyro model (its own module) for its callers
    "AND_COST",
    "END",
    "EXACT_SUM",
    "OR_COST",
    "SUM_TOLERANCE",
    "BranchCounts",
    "Grammar",
    "GrammarError",
    "ProbabilitySumError",
    "Rule",
    "branch_counts",
    "count_sentences",
    "exact_branch_posterior",
    "grammar_posterior_model",
    "load_bottle_grammar",
    "read_text_file",
]

END = "<end>"  # reserved: the sentence-end symbol of next-symbol distributions
SUM_TOLERANCE = 0.01  # NLTK's PCFG.EPSILON: sums within it of 1 are rescaled to 1
EXACT_SUM = 1e-9  # a sum this close to 1 is float rounding: kept as it is, not reported
AND_COST = 1.0  # description length of one And-child (a symbol in a sequence)
OR_COST = 1.0  # description length of one Or-branch

_TOKEN = re.compile(
    r"\s*(?:(?P<arrow>->)|(?P<bar>\|)|\[(?P<prob>[^\]]*)\]|'(?P<sq>[^']*)'|\"(?P<dq>[^\"]*)\""
    r"|(?P<name>[\w/][\w/^.<>\-]*)|(?P<comment>#.*))"
)


class GrammarError(ValueError):
    """A malformed or invalid grammar; the message names the source and line."""


class ProbabilitySumError(GrammarError):
    """A nonterminal's alternatives do not sum to 1 within the tolerance.

    ``detail`` is the message without the closing remedy (which names the ``renormalize``
    parameter), so that a command line can name its own option instead.

    Parameters
    ----------
    detail : str
        What is wrong, naming the source, line and nonterminal.
    tolerance : float
        The tolerance the sum was checked against.
    """

    def __init__(self, detail: str, tolerance: float):
        super().__init__(f"{detail} (tolerance {tolerance:g}; renormalize=True rescales them)")
        self.detail = detail
        self.tolerance = tolerance


def read_text_file(path: Path, what: str, error: type[ValueError]) -> str:
    """Read the text of ``path``, raising ``error`` naming the file when it is unreadable or binary.

    Parameters
    ----------
    path : pathlib.Path
        The file to read.
    what : str
        What the file holds, for the message ("grammar").
    error : type of ValueError
        The exception class to raise.

    Returns
    -------
    str
        The file's text.

    Raises
    ------
    ValueError
        ``error``, when the file cannot be read or is not text.
    """
    try:
        return Path(path).read_text()
    except OSError as failure:
        raise error(f"{path}: cannot read {what} ({failure.strerror})") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a text file") from None


@dataclass(frozen=True)
class Rule:
    """One production ``lhs -> rhs [probability]``; ``line`` is where it was read (0: built)."""

    lhs: str
    rhs: tuple[str, ...]
    terminal: tuple[bool, ...]  # per rhs symbol: True for a terminal (quoted in the file)
    probability: float
    line: int = 0

    def __str__(self) -> str:
        """Return the rule in the file format, ``lhs -> rhs [probability]``."""
        body = " ".join(f"'{s}'" if t else s for s, t in zip(self.rhs, self.terminal, strict=True))
        return f"{self.lhs} -> {body} [{float(self.probability)!r}]"

    @property
    def is_unit(self) -> bool:
        """A unit production rewrites a nonterminal to a single nonterminal."""
        return len(self.rhs) == 1 and not self.terminal[0]


def _tokenize(text: str, where: str) -> list[tuple[str, str]]:
    tokens, position = [], 0
    text = text.rstrip()
    while position < len(text):
        match = _TOKEN.match(text, position)
        if match is None or match.end() == position:
            raise GrammarError(f"{where}: cannot read {text[position:].strip()[:30]!r}")
        kind = match.lastgroup
        if kind == "comment":
            break
        value = match.group(kind)
        tokens.append(("terminal" if kind in ("sq", "dq") else kind, value))
        position = match.end()
    return tokens


def _parse_probability(value: str, where: str) -> float:
    try:
        probability = float(value)
    except ValueError:
        raise GrammarError(f"{where}: probability [{value}] is not a number") from None
    if not np.isfinite(probability) or probability < 0 or probability > 1:
        raise GrammarError(f"{where}: probability [{value}] must be in [0, 1]")
    return probability


def _logical_lines(text: str):
    """(first file line, text) per rule line: a line ending in a backslash joins the next."""
    pending, first = "", 0
    for number, raw in enumerate(text.splitlines(), start=1):
        if not pending:
            first = number
        stripped = raw.strip()
        if stripped.endswith("\\") and not stripped.startswith("#"):
            pending += stripped[:-1].rstrip() + " "
            continue
        yield first, pending + raw
        pending = ""
    if pending:
        yield first, pending


def _parse_rules(text: str, source: str) -> tuple[list[Rule], tuple[str, int] | None]:
    """Parse the rules of ``text`` and the ``%start`` directive (symbol, line) if there is one."""
    rules: list[Rule] = []
    lhs = None
    start = None
    for number, raw in _logical_lines(text):
        where = f"{source}:{number}"
        if raw.strip().startswith("%"):
            text_part = raw.split("#", 1)[0].strip()
            directive = text_part[1:].split()
            if len(directive) != 2 or directive[0] != "start":
                raise GrammarError(f"{where}: unknown directive {text_part!r} (only %start X)")
            if start is not None:
                raise GrammarError(f"{where}: a second %start directive")
            start = (directive[1], number)
            continue
        tokens = _tokenize(raw, where)
        if not tokens:
            continue
        line = raw
        if tokens[0][0] == "bar":  # a continuation line adds alternatives to the previous rule
            if lhs is None:
                raise GrammarError(f"{where}: '|' continuation before any rule")
            body = tokens
        else:
            if len(tokens) < 2 or tokens[0][0] != "name" or tokens[1][0] != "arrow":
                raise GrammarError(f"{where}: expected 'Nonterminal -> ...', got {line.strip()!r}")
            lhs = tokens[0][1]
            if lhs == END:
                raise GrammarError(f"{where}: {END!r} is reserved for the sentence end")
            body = [("bar", "|")] + tokens[2:]
        alternatives: list[list[tuple[str, str]]] = []
        for kind, value in body:
            if kind == "bar":
                alternatives.append([])
            elif kind == "arrow":
                raise GrammarError(f"{where}: a second '->' (one rule per line)")
            else:
                alternatives[-1].append((kind, value))
        for alternative in alternatives:
            if not alternative or alternative[-1][0] != "prob":
                raise GrammarError(f"{where}: alternative of {lhs} has no [probability]")
            probability = _parse_probability(alternative[-1][1], where)
            symbols = alternative[:-1]
            if any(kind == "prob" for kind, _ in symbols):
                raise GrammarError(f"{where}: a [probability] inside the right side of {lhs}")
            if not symbols:
                raise GrammarError(f"{where}: empty right side of {lhs} (not supported)")
            for kind, value in symbols:
                if kind == "terminal" and (value == END or not value.strip()):
                    raise GrammarError(f"{where}: terminal {value!r} is not allowed")
                if kind == "terminal" and _has_whitespace(value):
                    raise GrammarError(_whitespace_message(where, value))
            rhs = tuple(value for _, value in symbols)
            terminal = tuple(kind == "terminal" for kind, _ in symbols)
            rules.append(Rule(lhs, rhs, terminal, probability, number))
    if not rules:
        raise GrammarError(f"{source}: no rules")
    if start is not None and start[0] not in {rule.lhs for rule in rules}:
        raise GrammarError(f"{source}:{start[1]}: %start names no rule's left side ({start[0]!r})")
    return rules, start


def _has_whitespace(symbol: str) -> bool:
    return any(character.isspace() for character in symbol)


def _whitespace_message(where: str, symbol: str) -> str:
    return (
        f"{where}: terminal {symbol!r} contains whitespace (sentences and GEP prefixes "
        "separate symbols by spaces; use '_' or '-' instead)"
    )


class Grammar:
    """A validated stochastic context-free grammar (T-AOG); immutable.

    ``rules`` keep file order; ``start`` is the first rule's left side unless given;
    ``terminals`` are the quoted symbols in order of first appearance.  Alternatives whose
    probabilities sum to within ``tolerance`` of 1 (default ``SUM_TOLERANCE``) are
    rescaled to sum to 1, and so is any positive sum with ``renormalize=True``;
    ``renormalized`` lists (nonterminal, sum as given) for each one rescaled.

    Parameters
    ----------
    rules : iterable of Rule
        The productions, in file order.
    source : str
        Where the rules came from (a file name), for error messages.
    start : str, optional
        The start symbol; None: the first rule's left side.
    tolerance : float
        How far from 1 a nonterminal's probabilities may sum and still be rescaled, in [0, 1).
    renormalize : bool
        Rescale any positive sum to 1.

    Raises
    ------
    GrammarError
        When the rules are empty, the start symbol has no rule, or a rule is invalid
        (``ProbabilitySumError`` for a sum outside the tolerance).
    ValueError
        When ``tolerance`` is not in [0, 1).
    """

    def __init__(
        self,
        rules,
        source: str = "<rules>",
        *,
        start: str | None = None,
        tolerance: float = SUM_TOLERANCE,
        renormalize: bool = False,
    ):
        tolerance = float(tolerance)
        if not (np.isfinite(tolerance) and 0 <= tolerance < 1):
            raise ValueError(f"tolerance must be a number in [0, 1), got {tolerance!r}")
        self.rules: tuple[Rule, ...] = tuple(rules)
        self.source = source
        if not self.rules:
            raise GrammarError(f"{source}: no rules")
        self.start = self.rules[0].lhs if start is None else start
        self.nonterminals: tuple[str, ...] = tuple(dict.fromkeys(r.lhs for r in self.rules))
        seen: dict[str, None] = {}
        for rule in self.rules:
            for symbol, is_terminal in zip(rule.rhs, rule.terminal, strict=True):
                if is_terminal:
                    seen.setdefault(symbol)
        self.terminals: tuple[str, ...] = tuple(seen)
        self._by_lhs: dict[str, list[int]] = defaultdict(list)
        for index, rule in enumerate(self.rules):
            self._by_lhs[rule.lhs].append(index)
        if self.start not in self._by_lhs:
            raise GrammarError(f"{source}: the start symbol {self.start!r} has no rule")
        self.renormalized: tuple[tuple[str, float], ...] = self._normalise(tolerance, renormalize)
        self._validate()

    # ----- construction -------------------------------------------------------------------
    @classmethod
    def from_string(
        cls,
        text: str,
        source: str = "<string>",
        *,
        tolerance: float = SUM_TOLERANCE,
        renormalize: bool = False,
    ) -> Grammar:
        """Read a grammar from NLTK PCFG text.

        Parameters
        ----------
        text : str
            The grammar text (module docstring: the format).
        source : str
            Where the text came from, for error messages.
        tolerance : float
            As for ``Grammar``.
        renormalize : bool
            As for ``Grammar``.

        Returns
        -------
        Grammar
            The validated grammar.

        Raises
        ------
        GrammarError
            When the text is malformed or the grammar invalid; the message names the line.
        """
        rules, start = _parse_rules(text, source)
        return cls(
            rules,
            source,
            start=None if start is None else start[0],
            tolerance=tolerance,
            renormalize=renormalize,
        )

    @classmethod
    def from_file(
        cls, path, *, tolerance: float = SUM_TOLERANCE, renormalize: bool = False
    ) -> Grammar:
        """Read a grammar from a PCFG file.

        Parameters
        ----------
        path : str or pathlib.Path
            The grammar file.
        tolerance : float
            As for ``Grammar``.
        renormalize : bool
            As for ``Grammar``.

        Returns
        -------
        Grammar
            The validated grammar.

        Raises
        ------
        GrammarError
            When the file is unreadable, malformed or the grammar invalid.
        """
        path = Path(path)
        return cls.from_string(
            read_text_file(path, "grammar", GrammarError),
            source=str(path),
            tolerance=tolerance,
            renormalize=renormalize,
        )

    def to_string(self) -> str:
        """Write the grammar as NLTK PCFG text.

        Returns
        -------
        str
            The text; ``Grammar.from_string(g.to_string())`` gives the same grammar.
        """
        lines = [] if self.start == self.nonterminals[0] else [f"%start {self.start}"]
        for lhs in self.nonterminals:
            bodies = []
            for index in self._by_lhs[lhs]:
                rule = self.rules[index]
                body = " ".join(
                    f"'{s}'" if t else s for s, t in zip(rule.rhs, rule.terminal, strict=True)
                )
                bodies.append(f"{body} [{float(rule.probability)!r}]")
            lines.append(f"{lhs} -> " + " | ".join(bodies))
        return "\n".join(lines) + "\n"

    def __eq__(self, other) -> bool:
        """Compare grammars by their text (same rules, probabilities and start)."""
        return isinstance(other, Grammar) and self.to_string() == other.to_string()

    def __hash__(self) -> int:
        """Hash the grammar's text, consistent with ``__eq__``."""
        return hash(self.to_string())

    def __repr__(self) -> str:
        """Return a one-line summary: start symbol, rule and terminal counts, size."""
        return (
            f"Grammar(start={self.start!r}, {len(self.rules)} rules, "
            f"{len(self.terminals)} terminals, size {self.size:g})"
        )

    # ----- validation ---------------------------------------------------------------------
    def _where(self, rule: Rule) -> str:
        return f"{self.source}:{rule.line}" if rule.line else f"{self.source}: rule {rule}"

    def _normalise(self, tolerance: float, renormalize: bool) -> tuple[tuple[str, float], ...]:
        """Rescale the alternatives of each nonterminal whose sum is near 1 (or any, if asked)."""
        rescaled = []
        rules = list(self.rules)
        for lhs in self.nonterminals:
            indices = self._by_lhs[lhs]
            total = math.fsum(rules[i].probability for i in indices)
            deviation = abs(total - 1.0)
            if deviation <= EXACT_SUM:
                continue
            first = rules[indices[0]]
            detail = (
                f"{self._where(first)}: probabilities of {lhs}'s alternatives sum to "
                f"{total:.9g}, not 1"
            )
            if total <= 0:
                raise GrammarError(f"{detail}: they sum to 0, cannot renormalise")
            if deviation > tolerance + EXACT_SUM and not renormalize:
                raise ProbabilitySumError(detail, tolerance)
            for i in indices:
                rules[i] = replace(rules[i], probability=rules[i].probability / total)
            rescaled.append((lhs, total))
        self.rules = tuple(rules)
        return tuple(rescaled)

    def _validate(self) -> None:
        defined = set(self.nonterminals)
        for rule in self.rules:
            for symbol, is_terminal in zip(rule.rhs, rule.terminal, strict=True):
                if is_terminal and _has_whitespace(symbol):
                    raise GrammarError(_whitespace_message(self._where(rule), symbol))
                if not is_terminal and symbol not in defined:
                    raise GrammarError(
                        f"{self._where(rule)}: unknown symbol {symbol!r} in a rule of "
                        f"{rule.lhs} (no rule defines it; quote terminals: '{symbol}')"
                    )
        reachable = {self.start}
        frontier = [self.start]
        while frontier:
            for index in self._by_lhs[frontier.pop()]:
                rule = self.rules[index]
                for symbol, is_terminal in zip(rule.rhs, rule.terminal, strict=True):
                    if not is_terminal and symbol not in reachable:
                        reachable.add(symbol)
                        frontier.append(symbol)
        for lhs in self.nonterminals:
            if lhs not in reachable:
                rule = self.rules[self._by_lhs[lhs][0]]
                raise GrammarError(
                    f"{self._where(rule)}: {lhs} is unreachable from the start symbol {self.start}"
                )
        generating: set[str] = set()
        changed = True
        while changed:
            changed = False
            for rule in self.rules:
                if (
                    rule.lhs not in generating
                    and rule.probability > 0
                    and all(
                        t or s in generating for s, t in zip(rule.rhs, rule.terminal, strict=True)
                    )
                ):
                    generating.add(rule.lhs)
                    changed = True
        for lhs in self.nonterminals:
            if lhs not in generating:
                rule = self.rules[self._by_lhs[lhs][0]]
                raise GrammarError(
                    f"{self._where(rule)}: {lhs} generates no finite sentence (non-generating)"
                )
        # A PCFG is consistent (its sentences' probabilities sum to 1) when the expected
        # number of children per nonterminal has spectral radius at most 1 (Booth & Thompson).
        radius = float(np.max(np.abs(np.linalg.eigvals(self.mean_matrix))))
        if radius > 1 + 1e-9:
            raise GrammarError(
                f"{self.source}: inconsistent grammar (expected offspring matrix has spectral "
                f"radius {radius:.4g} > 1; probability leaks to infinite derivations)"
            )

    # ----- structure ----------------------------------------------------------------------
    def index(self, nonterminal: str) -> int:
        """Return the position of ``nonterminal`` in ``nonterminals``.

        Parameters
        ----------
        nonterminal : str
            A left-side symbol of the grammar.

        Returns
        -------
        int
            Its index (rows and columns of ``mean_matrix``).
        """
        return self._nonterminal_index[nonterminal]

    @cached_property
    def _nonterminal_index(self) -> dict[str, int]:
        return {name: i for i, name in enumerate(self.nonterminals)}

    def rules_for(self, lhs: str) -> list[Rule]:
        """Return the alternatives of ``lhs``, in file order.

        Parameters
        ----------
        lhs : str
            A nonterminal.

        Returns
        -------
        list of Rule
            Its rules; empty for a symbol with no rule.
        """
        return [self.rules[i] for i in self._by_lhs[lhs]]

    def rule_indices(self, lhs: str) -> list[int]:
        """Return the indices in ``rules`` of the alternatives of ``lhs``.

        Parameters
        ----------
        lhs : str
            A nonterminal.

        Returns
        -------
        list of int
            Positions in ``rules``, in file order.
        """
        return list(self._by_lhs[lhs])

    @cached_property
    def mean_matrix(self) -> np.ndarray:
        """M[A, B] = expected number of B's among the children of A."""
        m = np.zeros((len(self.nonterminals),) * 2)
        for rule in self.rules:
            for symbol, is_terminal in zip(rule.rhs, rule.terminal, strict=True):
                if not is_terminal:
                    m[self.index(rule.lhs), self.index(symbol)] += rule.probability
        return m

    @property
    def or_nodes(self) -> tuple[str, ...]:
        """Nonterminals with more than one alternative (their rules are the branches)."""
        return tuple(n for n in self.nonterminals if len(self._by_lhs[n]) > 1)

    def node_counts(self) -> dict[str, int]:
        """Count the And-nodes, Or-nodes and terminals of the grammar read as an And-Or graph.

        An And-node is a sequence of two or more symbols: a single-rule nonterminal with such
        a right side, or one such branch of an Or-node.

        Returns
        -------
        dict of str to int
            The count of each kind of node.
        """
        and_nodes = sum(1 for r in self.rules if len(r.rhs) > 1)
        return {
            "and_nodes": and_nodes,
            "or_nodes": len(self.or_nodes),
            "terminals": len(self.terminals),
            "rules": len(self.rules),
        }

    def description_length(self, and_cost: float = AND_COST, or_cost: float = OR_COST) -> float:
        """Return |G| of eq. 2.4: ``and_cost`` per And-child plus ``or_cost`` per Or-branch.

        Every right-side symbol is a child of an And-node (or the single child of a one-symbol
        branch), and every alternative of an Or-node is one branch.

        Parameters
        ----------
        and_cost : float
            The length of one And-child.
        or_cost : float
            The length of one Or-branch.

        Returns
        -------
        float
            The description length.
        """
        children = sum(len(r.rhs) for r in self.rules)
        branches = sum(len(self._by_lhs[n]) for n in self.or_nodes)
        return and_cost * children + or_cost * branches

    @property
    def size(self) -> float:
        """The description length |G| with the default costs (1 per And-child and Or-branch)."""
        return self.description_length()

    # ----- Viterbi parses (the parse counts of eq. 2.4's numpyro model) ---------------------
    def _chart(self, sentence):
        """Fill the Viterbi chart[i][j][A], with back-pointers.

        chart[i][j][A] is the probability of the most probable derivation of sentence[i:j]
        from A.  p(x | G) itself (all derivations summed) is the Earley-Stolcke parser's
        (``howwhy.inference.earley``; ``howwhy.inference.induction.corpus_log_likelihood``).
        """
        n, names = len(sentence), self.nonterminals
        count = len(names)
        chart = [[np.zeros(count) for _ in range(n + 1)] for _ in range(n + 1)]
        back: dict[tuple[int, int, int], tuple] = {}

        def symbol_value(symbol, is_terminal, i, j):
            if is_terminal:
                return 1.0 if j == i + 1 and sentence[i] == symbol else 0.0
            return chart[i][j][self.index(symbol)]

        for length in range(1, n + 1):
            for i in range(n - length + 1):
                j = i + length
                direct = np.zeros(count)
                for index, rule in enumerate(self.rules):
                    if rule.is_unit or len(rule.rhs) > length:
                        continue
                    # paths[q] = the best way for rhs[:p] to derive sentence[i:q], with splits
                    paths = {i: (1.0, ())}
                    for p, (symbol, is_terminal) in enumerate(
                        zip(rule.rhs, rule.terminal, strict=True)
                    ):
                        remaining = len(rule.rhs) - p - 1
                        nxt: dict[int, tuple[float, tuple]] = {}
                        for q, (value, splits) in paths.items():
                            for r in range(q + 1, j - remaining + 1):
                                if p == len(rule.rhs) - 1 and r != j:
                                    continue
                                v = symbol_value(symbol, is_terminal, q, r)
                                if v == 0.0:
                                    continue
                                total = value * v
                                if total > nxt.get(r, (0.0,))[0]:
                                    nxt[r] = (total, splits + (r,))
                        paths = nxt
                    if j in paths:
                        value = paths[j][0] * rule.probability
                        a = self.index(rule.lhs)
                        if value > direct[a]:
                            direct[a] = value
                            back[(i, j, a)] = (index, paths[j][1])
                # max-product unit closure: a cycle never raises a derivation's probability,
                # so relaxing len(nonterminals) times reaches the optimum.
                best = direct.copy()
                for _ in range(count):
                    changed = False
                    for index, rule in enumerate(self.rules):
                        if rule.is_unit:
                            a, b = self.index(rule.lhs), self.index(rule.rhs[0])
                            value = rule.probability * best[b]
                            if value > best[a]:
                                best[a] = value
                                back[(i, j, a)] = (index, (j,))
                                changed = True
                    if not changed:
                        break
                chart[i][j] = best
        return chart, back

    def posterior_model(self, corpus, alpha: float, concentration: float = 1.0):
        """Build the numpyro model of eq. 2.4 for this structure and ``corpus``.

        ``howwhy.inference.mcmc.run_nuts(grammar.posterior_model(X, alpha))`` samples the Or-node
        branch probabilities; see ``grammar_posterior_model``.

        Parameters
        ----------
        corpus : iterable of str or of sequence of str
            The sentences X (a string is split on whitespace).
        alpha : float
            The weight of the size prior exp(-alpha |G|).
        concentration : float
            The Dirichlet concentration of each Or-node's branch probabilities.

        Returns
        -------
        callable
            The model, a function of no arguments.
        """
        counts = branch_counts(self, corpus)
        size = self.size

        def model():
            grammar_posterior_model(counts, size, alpha, concentration)

        return model

    def viterbi_derivation(self, sentence) -> tuple[list[int], list[tuple[int, int]]]:
        """Find the most probable derivation of ``sentence``.

        Parameters
        ----------
        sentence : sequence of str
            The terminals.

        Returns
        -------
        used : list of int
            The rules used, in pre-order.
        leaves : list of tuple of (int, int)
            ``leaves[t]`` is the (rule index, right-side position) that produced sentence[t].

        Raises
        ------
        GrammarError
            When the sentence is empty or ungrammatical.
        """
        sentence = tuple(sentence)
        chart, back = self._chart(sentence)
        start = self.index(self.start)
        if not sentence or chart[0][len(sentence)][start] <= 0.0:
            raise GrammarError(f"{self.source}: sentence {' '.join(sentence)!r} is ungrammatical")
        used: list[int] = []
        leaves: list[tuple[int, int]] = []

        def visit(i: int, j: int, a: int) -> None:
            index, splits = back[(i, j, a)]
            used.append(index)
            rule = self.rules[index]
            bounds = (i,) + tuple(splits)
            for p, (symbol, is_terminal) in enumerate(zip(rule.rhs, rule.terminal, strict=True)):
                if is_terminal:
                    leaves.append((index, p))
                else:
                    visit(bounds[p], bounds[p + 1], self.index(symbol))

        visit(0, len(sentence), start)
        return used, leaves

    def viterbi_rule_counts(self, sentence) -> np.ndarray:
        """Count how often each rule is used in the most probable derivation of ``sentence``.

        Parameters
        ----------
        sentence : sequence of str
            The terminals.

        Returns
        -------
        numpy.ndarray
            One count per rule, shape (len(rules),).

        Raises
        ------
        GrammarError
            When the sentence is ungrammatical.
        """
        used, _ = self.viterbi_derivation(sentence)
        return np.bincount(used, minlength=len(self.rules)).astype(float)

    def rule_counts(self, corpus) -> np.ndarray:
        """Sum rule usage over the Viterbi derivations of a corpus (the parse counts).

        Parameters
        ----------
        corpus : iterable of str or of sequence of str
            The sentences (a string is split on whitespace).

        Returns
        -------
        numpy.ndarray
            One count per rule, shape (len(rules),).

        Raises
        ------
        GrammarError
            When a sentence is ungrammatical.
        """
        total = np.zeros(len(self.rules))
        for sentence, count in count_sentences(corpus).items():
            total += count * self.viterbi_rule_counts(sentence)
        return total


def count_sentences(corpus) -> dict[tuple[str, ...], int]:
    """Count the distinct sentences of a corpus.

    Parameters
    ----------
    corpus : iterable of str or of sequence of str
        The sentences (a string is split on whitespace).

    Returns
    -------
    dict of tuple of str to int
        How often each sentence occurs.
    """
    counts: dict[tuple[str, ...], int] = defaultdict(int)
    for sentence in corpus:
        counts[tuple(sentence.split() if isinstance(sentence, str) else sentence)] += 1
    return dict(counts)


def load_bottle_grammar() -> Grammar:
    """Load the T-AOG induced from the 65 real OpenBottle demonstrations (data/openbottle.pcfg).

    Returns
    -------
    Grammar
        The shipped grammar.
    """
    text = resources.files("howwhy.models").joinpath("data/openbottle.pcfg").read_text()
    return Grammar.from_string(text, source="models/data/openbottle.pcfg")


def branch_counts(grammar: Grammar, corpus) -> BranchCounts:
    """Count, by Viterbi parses, how often ``corpus`` takes each Or-node's branches.

    Parameters
    ----------
    grammar : Grammar
        The grammar whose Or-nodes are counted.
    corpus : iterable of str or of sequence of str
        The sentences.

    Returns
    -------
    BranchCounts
        The Or-nodes, their rule indices and each branch's count.

    Raises
    ------
    GrammarError
        When a sentence is ungrammatical.
    """
    used = grammar.rule_counts(corpus)
    indices = tuple(tuple(grammar.rule_indices(n)) for n in grammar.or_nodes)
    return BranchCounts(grammar.or_nodes, indices, tuple(used[list(i)] for i in indices))
