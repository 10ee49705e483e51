"""T-AOG induction from action sentences by greedy And-Or fragment pursuit (eq. 2.4).

After Tu, Pavlovskaia and Zhu (NeurIPS 2013), in its simplest form.  The search starts from
the grammar that lists every distinct sentence (S -> sentence_1 | sentence_2 | ...), then
repeatedly adds the And-Or fragment with the largest gain in the log posterior

    log p(G | X) = -alpha |G| + sum_i log p(x_i | G) + const               (eq. 2.4)

and reduces the corpus with it, until no fragment has a positive gain (or a bound on the
number of fragments or on the time spent ends the search: the result is then the best grammar
found so far, and says why it stopped).  A fragment is a new
And-node over two Or-nodes, ``F -> (a_1 | ... | a_m) (b_1 | ... | b_n)``: a bicluster of the
corpus' symbol bigrams, grown greedily from one bigram by adding the row or column that raises
the gain most.  Reducing replaces every occurrence of a bigram (a_i, b_j), left to right, by
F; sentences that become equal merge, which is where generalisation and compression come from.
An Or-node with a single branch is the symbol itself.

The likelihood used in the search is the probability of each sentence's reduction derivation
with maximum-likelihood branch probabilities (counts / totals).  It is exact for the
derivations the search builds and a lower bound when the final grammar is ambiguous; the
reported likelihoods of induced grammars come from the parser (all derivations summed).
"""

from __future__ import annotations

import functools
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from howwhy.inference.earley import EarleyParser
from howwhy.models.grammar import AND_COST, OR_COST, Grammar, Rule, count_sentences

Symbol = str | int  # a terminal (str) or a fragment index (int)


class CorpusError(ValueError):
    """An unusable corpus.

    Sentence files are read by ``howwhy.sims.bottle.openbottle.read_sentences``.
    """


@dataclass(frozen=True)
class Fragment:
    """F -> (left Or-node) (right Or-node); branch counts from the reduction.

    Attributes
    ----------
    left : tuple of tuple of (Symbol, int)
        The left Or-node's branches, each a symbol and its count.
    right : tuple of tuple of (Symbol, int)
        The right Or-node's branches, each a symbol and its count.
    """

    left: tuple[tuple[Symbol, int], ...]
    right: tuple[tuple[Symbol, int], ...]

    @property
    def uses(self) -> int:
        """How often the fragment occurs in the reduced corpus."""
        return sum(c for _, c in self.left)

    def size(self, and_cost: float, or_cost: float) -> float:
        """Return the fragment's share of |G| (eq. 2.4).

        Parameters
        ----------
        and_cost : float
            The length of one And-child.
        or_cost : float
            The length of one Or-branch.

        Returns
        -------
        float
            Two And-children, plus an And-child and an Or-branch per branch of an Or-node
            with more than one.
        """
        size = 2 * and_cost
        for side in (self.left, self.right):
            if len(side) > 1:
                size += len(side) * (and_cost + or_cost)
        return size

    def log_likelihood(self) -> float:
        """Return the log-likelihood of the fragment's branch counts at their ML probabilities.

        Returns
        -------
        float
            sum_b n_b log(n_b / N) over both Or-nodes.
        """
        total = 0.0
        for side in (self.left, self.right):
            counts = np.array([c for _, c in side], dtype=float)
            total += float(np.sum(counts * np.log(counts / counts.sum())))
        return total


@dataclass(frozen=True)
class _State:
    corpus: tuple[tuple[tuple[Symbol, ...], int], ...]  # distinct reduced sentences, counts
    fragments: tuple[Fragment, ...]

    def size(self, and_cost: float, or_cost: float) -> float:
        lengths = [len(s) for s, _ in self.corpus]
        top = sum(lengths) * and_cost + (len(lengths) * or_cost if len(lengths) > 1 else 0.0)
        return top + sum(f.size(and_cost, or_cost) for f in self.fragments)

    def log_likelihood(self) -> float:
        counts = np.array([c for _, c in self.corpus], dtype=float)
        top = float(np.sum(counts * np.log(counts / counts.sum())))
        return top + sum(f.log_likelihood() for f in self.fragments)


@dataclass
class InductionStep:
    """One fragment added by the search, and the grammar's scores after it.

    Attributes
    ----------
    fragment : str
        The fragment, written ``F<n> -> (a | ...) (b | ...)``.
    gain : float
        Its gain in the log posterior (eq. 2.4).
    size : float
        |G| after it.
    log_likelihood : float
        log p(X | G) after it, from the reduction derivations.
    log_posterior : float
        The unnormalised log p(G | X) after it.
    """

    fragment: str
    gain: float
    size: float
    log_likelihood: float
    log_posterior: float


STOPPED = ("max_fragments", "time_budget")


@dataclass
class InductionResult:
    """The induced grammar, the sentence-list grammar it started from, and every step.

    Attributes
    ----------
    grammar : Grammar
        The induced grammar.
    initial : Grammar
        The sentence-list grammar the search started from.
    alpha : float
        The weight of the size prior.
    steps : list of InductionStep
        The fragments added, in order.
    stopped : str or None
        None when the search ended because no fragment had a positive gain (a local optimum
        of eq. 2.4); "max_fragments" or "time_budget" when that bound ended it first, so that
        ``grammar`` is the best found so far.
    """

    grammar: Grammar
    initial: Grammar
    alpha: float
    steps: list[InductionStep] = field(default_factory=list)
    stopped: str | None = None

    @property
    def converged(self) -> bool:
        """Whether the search reached a local optimum (no bound stopped it)."""
        return self.stopped is None

    def summary(self, corpus) -> dict:
        """Score the initial and induced grammars: |G|, log p(X|G) and the log posterior (eq. 2.4).

        The likelihoods come from the Earley-Stolcke parser (all derivations summed, in time
        linear in a sentence's length for these grammars), so 1,500-word sentences are cheap.

        Parameters
        ----------
        corpus : iterable of str or of sequence of str
            The sentences X.

        Returns
        -------
        dict
            ``{"initial": row, "induced": row}``, each row with ``size``, ``log_likelihood``,
            ``log_posterior`` and the grammar's node counts.
        """
        rows = {}
        for name, grammar in (("initial", self.initial), ("induced", self.grammar)):
            log_likelihood = corpus_log_likelihood(grammar, corpus)
            rows[name] = {
                "size": grammar.size,
                "log_likelihood": log_likelihood,
                "log_posterior": log_posterior(grammar.size, log_likelihood, self.alpha),
                **grammar.node_counts(),
            }
        return rows


def sentence_log_probability(parser: EarleyParser, sentence) -> float:
    """Return log p(x | G) from the Earley-Stolcke parser (all derivations summed, in log space).

    Parameters
    ----------
    parser : EarleyParser
        The parser of G.
    sentence : sequence of str
        The sentence x.

    Returns
    -------
    float
        log p(x | G); -inf for a sentence the grammar cannot generate, one with a symbol it
        lacks included.
    """
    sentence = tuple(sentence)
    if not sentence or not set(sentence) <= set(parser.grammar.terminals):
        return float("-inf")
    return parser.log_sentence_probability(sentence)


def corpus_log_likelihood(grammar: Grammar, corpus, parser: EarleyParser | None = None) -> float:
    """Return log p(X | G) = sum_i log p(x_i | G), the likelihood of eq. 2.4.

    Parameters
    ----------
    grammar : Grammar
        The grammar G.
    corpus : iterable of str or of sequence of str
        The sentences: tuples of symbols or space-separated strings.
    parser : EarleyParser, optional
        A parser of G to reuse; None: a new one.

    Returns
    -------
    float
        The log-likelihood; -inf if a sentence is ungrammatical.
    """
    parser = parser or EarleyParser(grammar)
    total = 0.0
    for sentence, count in count_sentences(corpus).items():
        log_p = sentence_log_probability(parser, sentence)
        if log_p == float("-inf"):
            return log_p
        total += count * log_p
    return float(total)


def log_posterior(size: float, log_likelihood: float, alpha: float) -> float:
    """Return the unnormalised log p(G | X) = -alpha |G| + sum_i log p(x_i | G) (eq. 2.4).

    Without log Z: the score the search climbs.

    Parameters
    ----------
    size : float
        |G|.
    log_likelihood : float
        log p(X | G) (``corpus_log_likelihood``).
    alpha : float
        The weight of the size prior.

    Returns
    -------
    float
        -alpha |G| + log p(X | G).
    """
    return -alpha * size + log_likelihood


def _start_state(corpus) -> _State:
    counts = Counter(tuple(s) for s in corpus)
    if not counts:
        raise CorpusError("empty corpus")
    return _State(tuple(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))), ())


def _reduce(state: _State, left: frozenset, right: frozenset) -> _State | None:
    """Replace bigrams in left x right by a new fragment; None if none occurs."""
    symbol = len(state.fragments)
    left_counts: Counter = Counter()
    right_counts: Counter = Counter()
    merged: Counter = Counter()
    for sentence, count in state.corpus:
        out, i = [], 0
        while i < len(sentence):
            if i + 1 < len(sentence) and sentence[i] in left and sentence[i + 1] in right:
                left_counts[sentence[i]] += count
                right_counts[sentence[i + 1]] += count
                out.append(symbol)
                i += 2
            else:
                out.append(sentence[i])
                i += 1
        merged[tuple(out)] += count
    if not left_counts:
        return None
    fragment = Fragment(
        tuple(sorted(left_counts.items(), key=str)), tuple(sorted(right_counts.items(), key=str))
    )
    corpus = tuple(sorted(merged.items(), key=lambda kv: (-kv[1], str(kv[0]))))
    return _State(corpus, state.fragments + (fragment,))


def _score(state: _State, alpha: float, and_cost: float, or_cost: float) -> float:
    return log_posterior(state.size(and_cost, or_cost), state.log_likelihood(), alpha)


class _OutOfTime(Exception):
    """The time budget ran out in the middle of a fragment search."""


def _best_fragment(
    state: _State,
    alpha: float,
    and_cost: float,
    or_cost: float,
    deadline: float = float("inf"),
    progress: Callable[[int, int], None] | None = None,
):
    """Find the bicluster with the largest posterior gain, grown greedily from each bigram.

    Raises _OutOfTime once ``time.monotonic()`` passes ``deadline`` (checked per seed bigram);
    ``progress(seeds done, seeds)`` follows the search.
    """
    bigrams: Counter = Counter()
    for sentence, count in state.corpus:
        for a, b in zip(sentence, sentence[1:], strict=False):
            bigrams[(a, b)] += count
    followers: dict = {}
    leaders: dict = {}
    for a, b in bigrams:
        followers.setdefault(a, set()).add(b)
        leaders.setdefault(b, set()).add(a)
    base = _score(state, alpha, and_cost, or_cost)
    cache: dict = {}

    def evaluate(left: frozenset, right: frozenset):
        key = (left, right)
        if key not in cache:
            reduced = _reduce(state, left, right)
            gain = -np.inf if reduced is None else _score(reduced, alpha, and_cost, or_cost) - base
            cache[key] = (gain, reduced)
        return cache[key]

    best = (-np.inf, None, None)
    seeds = sorted(bigrams, key=str)
    for done, (a, b) in enumerate(seeds):
        if time.monotonic() > deadline:
            raise _OutOfTime
        if progress is not None:
            progress(done, len(seeds))
        left, right = frozenset([a]), frozenset([b])
        gain, reduced = evaluate(left, right)
        while True:
            options = [(left | {x}, right) for r in right for x in leaders[r] if x not in left]
            options += [(left, right | {x}) for l_ in left for x in followers[l_] if x not in right]
            scored = [
                (evaluate(l_, r)[0], sorted(map(str, l_)), sorted(map(str, r)), l_, r)
                for l_, r in set(options)
            ]
            if not scored:
                break
            top = max(scored, key=lambda s: (s[0], s[1], s[2]))
            if top[0] <= gain:
                break
            gain, left, right = top[0], top[3], top[4]
            reduced = evaluate(left, right)[1]
        if gain > best[0]:
            best = (gain, reduced, (left, right))
    return best


def _name(symbol: Symbol) -> str:
    return f"F{symbol + 1}" if isinstance(symbol, int) else symbol


def _grammar(state: _State, source: str) -> Grammar:
    """Build the grammar of a search state: S over the reduced sentences, then the fragments."""
    rules: list[Rule] = []
    total = sum(c for _, c in state.corpus)

    def rule(lhs, symbols, probability):
        rhs = tuple(_name(s) for s in symbols)
        terminal = tuple(isinstance(s, str) for s in symbols)
        rules.append(Rule(lhs, rhs, terminal, probability))

    for sentence, count in state.corpus:
        rule("S", sentence, count / total)
    for index, fragment in enumerate(state.fragments):
        name = _name(index)
        rhs, terminal, or_nodes = [], [], []
        for side, tag in ((fragment.left, "a"), (fragment.right, "b")):
            if len(side) == 1:
                rhs.append(_name(side[0][0]))
                terminal.append(isinstance(side[0][0], str))
            else:
                rhs.append(name + tag)
                terminal.append(False)
                or_nodes.append((name + tag, side))
        rules.append(Rule(name, tuple(rhs), tuple(terminal), 1.0))
        for or_name, side in or_nodes:
            uses = sum(c for _, c in side)
            for symbol, count in side:
                rule(or_name, (symbol,), count / uses)
    return Grammar(rules, source)


def sentence_list_grammar(corpus, source: str = "<sentence list>") -> Grammar:
    """Build S -> one alternative per distinct sentence, probability = its relative frequency.

    Parameters
    ----------
    corpus : iterable of sequence of str
        The sentences.
    source : str
        The grammar's source name.

    Returns
    -------
    Grammar
        The sentence-list grammar.

    Raises
    ------
    CorpusError
        When the corpus is empty.
    """
    return _grammar(_start_state(corpus), source)


def induce_grammar(
    corpus,
    alpha: float = 1.0,
    *,
    and_cost: float = AND_COST,
    or_cost: float = OR_COST,
    max_fragments: int = 200,
    time_budget: float | None = None,
    progress: Callable[[int, int, int], None] | None = None,
    source: str = "<induced>",
) -> InductionResult:
    """Greedy And-Or fragment pursuit maximising eq. 2.4; alpha trades size against fit.

    The search adds at most ``max_fragments`` fragments and, with ``time_budget`` (seconds),
    stops adding once that much time has passed, abandoning a fragment search still under way;
    either way the result is the grammar after the last fragment added, and
    ``result.stopped`` names the bound that ended the search (None: it converged).

    Parameters
    ----------
    corpus : iterable of sequence of str
        The sentences X.
    alpha : float
        The weight of the size prior exp(-alpha |G|), non-negative.
    and_cost : float
        The length of one And-child in |G|.
    or_cost : float
        The length of one Or-branch in |G|.
    max_fragments : int
        At most this many fragments are added.
    time_budget : float, optional
        Seconds after which no fragment is added; None: no limit.
    progress : callable, optional
        ``progress(fragments added, seed bigrams searched, seed bigrams)`` follows the search.
    source : str
        The induced grammar's source name.

    Returns
    -------
    InductionResult
        The induced grammar, the initial one and every step.

    Raises
    ------
    ValueError
        When ``alpha``, ``max_fragments`` or ``time_budget`` is invalid.
    CorpusError
        When the corpus is empty.
    """
    if not np.isfinite(alpha) or alpha < 0:
        raise ValueError(f"alpha must be a non-negative number, got {alpha!r}")
    if max_fragments < 0:
        raise ValueError(f"max_fragments must be a non-negative integer, got {max_fragments!r}")
    if time_budget is not None and not (np.isfinite(time_budget) and time_budget > 0):
        raise ValueError(f"time_budget must be a positive number of seconds, got {time_budget!r}")
    deadline = float("inf") if time_budget is None else time.monotonic() + time_budget
    state = _start_state(corpus)
    initial = _grammar(state, "<sentence list>")
    steps = []
    stopped = "max_fragments"
    for _ in range(max_fragments):
        follow = None if progress is None else functools.partial(progress, len(steps))
        try:
            gain, reduced, bicluster = _best_fragment(
                state, alpha, and_cost, or_cost, deadline, follow
            )
        except _OutOfTime:
            stopped = "time_budget"
            break
        if reduced is None or gain <= 1e-9:
            stopped = None
            break
        state = reduced
        left, right = bicluster
        described = (
            f"F{len(state.fragments)} -> ({' | '.join(sorted(map(_name, left)))}) "
            f"({' | '.join(sorted(map(_name, right)))})"
        )
        log_likelihood = state.log_likelihood()
        size = state.size(and_cost, or_cost)
        steps.append(
            InductionStep(
                described,
                float(gain),
                size,
                log_likelihood,
                log_posterior(size, log_likelihood, alpha),
            )
        )
    return InductionResult(_grammar(state, source), initial, alpha, steps, stopped)


def leave_one_out(corpus, alpha: float = 1.0, *, learn=None, **options) -> dict:
    """Compute held-out log p(x_i | G_{-i}) with G_{-i} induced without sentence i, for every i.

    Identical sentences share one grammar.

    Parameters
    ----------
    corpus : iterable of sequence of str
        The sentences.
    alpha : float
        As for ``induce_grammar``.
    learn : callable, optional
        ``learn(rest) -> Grammar`` replaces the induction (for example
        ``sentence_list_grammar`` as a baseline).
    **options
        Passed on to ``induce_grammar``.

    Returns
    -------
    dict
        ``per_sentence`` (``-inf`` where the held-out grammar cannot generate the sentence),
        and the summaries ``total``, ``mean``, ``zero_probability``, ``mean_over_generated``
        and ``sentences``.

    Raises
    ------
    ValueError
        When the corpus has fewer than two sentences.
    """
    if learn is None:

        def learn(rest):
            return induce_grammar(rest, alpha, **options).grammar

    corpus = [tuple(s) for s in corpus]
    counts = Counter(corpus)
    per_type = {}
    for sentence in counts:
        rest = list(corpus)
        rest.remove(sentence)
        if not rest:
            raise ValueError("leave-one-out needs at least two sentences")
        per_type[sentence] = sentence_log_probability(EarleyParser(learn(rest)), sentence)
    values = np.array([per_type[s] for s in corpus])
    finite = values[np.isfinite(values)]
    return {
        "per_sentence": values.tolist(),
        "total": float(values.sum()),
        "mean": float(values.mean()),
        "zero_probability": int((~np.isfinite(values)).sum()),
        "mean_over_generated": float(finite.mean()) if len(finite) else float("-inf"),
        "sentences": len(values),
    }
