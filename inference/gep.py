"""Generalized Earley parser (GEP): grammar + per-frame label probabilities -> best sentence.

Qi, Jia and Zhu (ICML 2018), as used in section 2.2.3 and figure 2.8.  Input: a grammar G and
a T x K matrix y of per-frame label probabilities.  For a label prefix l = (l^-, k) with last
label k and grammar transition g(k | l^-) = p(l... | G) / p(l^-... | G) (Earley-Stolcke):

- parsing probability, frames 0..t are exactly the sentence l:
  P(l, t) = y[t, k] (P(l, t-1) + g(k | l^-) P(l^-, t-1)),  P(l, 0) = y[0, k] g(k | eps) if |l| = 1;
- prefix probability, l is a prefix of the labelling of frames 0..T-1:
  Pre(l) = g(k | eps) y[0, k] 1(|l| = 1) + sum_{t >= 1} g(k | l^-) y[t, k] P(l^-, t-1).

Best-first search over the grammar's prefix tree, ordered by Pre; since Pre(l) bounds the
parsing probability of every extension of l (when no label repeats back to back in the
language), the search stops once the best parsing probability found beats every open prefix.

Nothing underflows at 100,000 frames.  Per prefix, the recursion over t is a first-order
linear recurrence h_t = a_t h_{t-1} + b_t.  All children of a prefix are evaluated by one
compiled (numba) kernel of ``howwhy.inference.gep_kernels``, a single pass over t per
child that computes P(l, t) and Pre(l) together in scaled linear space: each block of 32
frames of a row shares one power-of-two exponent, so a frame costs three products and two
sums, with no exp or log, and every scaling is exact.  A child whose values would leave
float64's range within a block (rows sharper than about 20 nats per frame) is recomputed by
an exact log-space kernel, as is everything below it; rows are turned into log P(l, t) only
when looked up.  ``kernel="numpy"`` runs the oracle of
``howwhy.inference.gep_oracle`` (vectorised log-space scans), the reference the tests and
``benchmarks/gep.py`` compare against.  The input is checked by
``howwhy.inference.gep_validation`` (numpy only).  Memory is one length-T array per
evaluated prefix, never K x T x T; the segmentation of the best sentence is a Viterbi pass of
the same form (max instead of sum).

The robot's online use (eq. 2.7) is ``howwhy.inference.gep_online``.
"""

from __future__ import annotations

import heapq
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from howwhy.inference.earley import EarleyParser
from howwhy.inference.gep_kernels import (
    LINEAR_BLOCK,
    LN2,
    expand_kernel,
    linear_kernel,
    viterbi_kernel,
)
from howwhy.inference.gep_oracle import (
    NumpyFrames,
    log_cumsum_exp,
    log_linear_scan,
    log_max_scan,
    safe_log,
)
from howwhy.inference.gep_validation import (
    EXACT_ROW,
    MISSING,
    ROW_TOLERANCE,
    CheckedProbabilities,
    MissingTerminalsError,
    ProbabilityMatrixError,
    RowSumError,
    validate_probabilities,
)
from howwhy.inference.prefix_tree import PrefixNode, PrefixTree
from howwhy.models.grammar import END, Grammar

__all__ = [  # the parser, and what its callers catch and pass (from gep_validation, gep_oracle)
    "EXACT_ROW",
    "KERNELS",
    "MISSING",
    "ROW_TOLERANCE",
    "CheckedProbabilities",
    "GEPResult",
    "GeneralizedEarleyParser",
    "MissingTerminalsError",
    "ProbabilityMatrixError",
    "RowSumError",
    "log_cumsum_exp",
    "log_linear_scan",
    "log_max_scan",
    "validate_probabilities",
]

KERNELS = ("compiled", "numpy")


# ----- offline parsing ------------------------------------------------------------------------
@dataclass
class GEPResult:
    """The outcome of ``GeneralizedEarleyParser.parse`` (log-space inside, floats outside).

    Attributes
    ----------
    best : tuple of str
        The best label sentence.
    log_probability : float
        Its log parsing probability.
    log_prefix_probability : dict of str to float
        log Pre(l) of every evaluated prefix, keyed by its labels joined by spaces.
    log_parsing_probability : Mapping of str to numpy.ndarray
        log P(l, t) of every evaluated prefix, a length-T array per key.
    segmentation : list of list
        ``[label, start, end]`` per label of ``best``, with frames ``start .. end-1``.
    frames : int
        T, the number of frames.
    exhausted : bool
        False when ``max_prefixes`` stopped the search early.
    renormalized_rows : tuple of int
        The rows of the input rescaled to sum to 1.
    """

    best: tuple[str, ...]
    log_probability: float
    log_prefix_probability: dict[str, float]
    # log P(l, t) of every evaluated prefix, a length-T array per key (made on access from
    # the parser's own form of the row, so a parse need not take T logs per prefix)
    log_parsing_probability: Mapping[str, np.ndarray] = field(repr=False)
    segmentation: list[list]
    frames: int
    exhausted: bool  # False when max_prefixes stopped the search early
    renormalized_rows: tuple[int, ...] = ()  # rows of the input rescaled to sum to 1

    @property
    def probability(self) -> float:
        """The parsing probability of ``best`` (underflows to 0 for long matrices)."""
        return float(np.exp(self.log_probability))

    @property
    def prefix_probability(self) -> dict[str, float]:
        """Pre(l) of every evaluated prefix."""
        return {k: float(np.exp(v)) for k, v in self.log_prefix_probability.items()}

    @property
    def parsing_probability(self) -> dict[str, list[float]]:
        """P(l, t) of every evaluated prefix, T values each."""
        return {k: np.exp(v).tolist() for k, v in self.log_parsing_probability.items()}

    def to_json(self, frames: bool = True) -> dict:
        """Return the result as JSON values.

        Parameters
        ----------
        frames : bool
            Include the per-frame table ``parsing_probability``; False leaves it out (T values
            per evaluated prefix: most of a long matrix's output and of the time spent
            writing it).

        Returns
        -------
        dict
            ``best``, ``probability``, ``prefix_probability``, ``parsing_probability`` (if
            ``frames``), ``log_probability``, ``log_prefix_probability``, ``segmentation``
            and ``renormalized_rows``.
        """
        payload = {
            "best": list(self.best),
            "probability": self.probability,
            "prefix_probability": self.prefix_probability,
        }
        if frames:
            payload["parsing_probability"] = self.parsing_probability
        payload.update(
            # the log values stay finite where the linear ones underflow (long matrices)
            log_probability=self.log_probability,
            log_prefix_probability=dict(self.log_prefix_probability),
            segmentation=self.segmentation,
            renormalized_rows=list(self.renormalized_rows),
        )
        return payload

    def prefix_tree(self) -> PrefixTree:
        """Build figure 2.8C's tree: evaluated prefixes with prefix probabilities.

        Returns
        -------
        PrefixTree
            One node per evaluated prefix, with its Pre(l), and an END leaf with P(l, T-1).
        """
        tree = PrefixTree.empty(f"GEP prefix tree over {self.frames} frames")
        nodes: dict[tuple[str, ...], PrefixNode] = {(): tree.root}
        for key in sorted(self.log_prefix_probability, key=lambda k: (len(k.split()), k)):
            if not key:
                continue
            prefix = tuple(key.split())
            parent = nodes.get(prefix[:-1])
            if parent is None:
                continue
            nodes[prefix] = parent.add(prefix[-1], np.exp(self.log_prefix_probability[key]))
        for prefix, node in nodes.items():
            if prefix:
                final = float(np.exp(self.log_parsing_probability[" ".join(prefix)][-1]))
                node.add(END, final, "end")
        return tree


class GeneralizedEarleyParser:
    """Offline GEP over a grammar; grammar transitions come from a cached Earley parser.

    ``kernel="compiled"`` (the default) evaluates all children of a prefix in one compiled
    pass per child; ``kernel="numpy"`` runs the oracle (``howwhy.inference.gep_oracle``,
    the earlier vectorised implementation) that gives the same results to float rounding.
    Between parses the compiled kernel keeps its temporaries (about 8 (K + 2 + n / 2) bytes
    per frame for K terminals and a best sentence of n labels) and, once a result is dropped,
    its rows (8 bytes per frame and evaluated prefix), each up to 64 MiB, so that parsing
    again at the same length writes into memory already mapped (a first touch of fresh
    memory costs about as much as the arithmetic on it).

    Parameters
    ----------
    grammar : Grammar
        The grammar G.
    parser : EarleyParser, optional
        The Earley parser whose cache gives the grammar transitions; None: a new one.
    kernel : {"compiled", "numpy"}
        Which kernel evaluates the prefixes.

    Raises
    ------
    ValueError
        When ``kernel`` is not one of ``KERNELS``.
    """

    def __init__(
        self, grammar: Grammar, parser: EarleyParser | None = None, *, kernel: str = "compiled"
    ):
        if kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {', '.join(KERNELS)}, got {kernel!r}")
        self.grammar = grammar
        self.parser = parser or EarleyParser(grammar)
        self.kernel = kernel
        # one _Scratch kept between parses (a list: pop and append are atomic, so two threads
        # parsing at once each get their own)
        self._scratch: list[_Scratch] = []
        # row blocks of a dropped result, by shape, for the next parse (see _give_back)
        self._spare_rows: dict[tuple[int, int], list[np.ndarray]] = {}

    def parse(
        self,
        probs,
        labels: Sequence[str] | None = None,
        *,
        complete: bool = False,
        exhaustive: bool = False,
        max_prefixes: int = 10_000,
        source: str = "probs",
        tolerance: float = ROW_TOLERANCE,
        renormalize: bool = False,
        missing: str = "error",
        row_lines: Sequence[int] | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> GEPResult:
        """Find the best label sentence of the frames in ``probs``.

        Parameters
        ----------
        probs : array_like
            The T x K matrix y of per-frame label probabilities.
        labels : sequence of str, optional
            The label of each column; None: the grammar's terminals, in order.
        complete : bool
            False (the GEP's default, figure 2.8) lets the best sentence be a grammatical
            prefix, as for a video that is still running; True multiplies in the probability
            that the sentence ends.
        exhaustive : bool
            Evaluate every grammatical prefix with non-zero prefix probability (the whole
            table of figure 2.8B).
        max_prefixes : int
            At most this many prefixes are evaluated (each keeps a length-T array); when that
            stops the search, ``result.exhausted`` is False and ``best`` is the best so far.
        source : str
            Where the matrix came from, for error messages.
        tolerance : float
            As for ``validate_probabilities``.
        renormalize : bool
            As for ``validate_probabilities``; ``result.renormalized_rows`` lists the rows
            rescaled.
        missing : {"error", "zero"}
            As for ``validate_probabilities``.
        row_lines : sequence of int, optional
            As for ``validate_probabilities``.
        progress : callable, optional
            ``progress(evaluated)`` is called after each prefix is expanded with the number of
            prefixes evaluated so far (at most ``max_prefixes``), for a progress display.

        Returns
        -------
        GEPResult
            The best sentence, its probability and segmentation, and every evaluated prefix.

        Raises
        ------
        ProbabilityMatrixError
            When the matrix or its labels are malformed (``validate_probabilities``).
        ValueError
            When ``max_prefixes`` is below 1.
        """
        if max_prefixes < 1:
            raise ValueError(f"max_prefixes must be at least 1, got {max_prefixes}")
        matrix, labels, renormalized = validate_probabilities(
            probs,
            labels,
            self.grammar,
            source,
            tolerance=tolerance,
            renormalize=renormalize,
            missing=missing,
            row_lines=row_lines,
        )
        scratch = self._scratch.pop() if self._scratch else _Scratch()
        try:
            return self._parse(
                matrix, labels, renormalized, scratch, complete, exhaustive, max_prefixes, progress
            )
        finally:
            if not self._scratch and scratch.nbytes() <= _SCRATCH_KEPT:
                self._scratch.append(scratch)

    def _parse(
        self, matrix, labels, renormalized, scratch, complete, exhaustive, max_prefixes, progress
    ) -> GEPResult:
        terminals = self.grammar.terminals
        frames: _CompiledFrames | NumpyFrames
        if self.kernel == "compiled":
            frames = _CompiledFrames(matrix, labels, terminals, scratch, self._spare_rows)
        else:
            frames = NumpyFrames(matrix, labels, terminals)
        # each prefix's P(l, .) in the kernel's own form (None for the empty prefix, whose
        # P(eps, t) is 0 for every t) and its log P(l, T-1), the value of ending there
        parsing: dict[tuple[int, ...], Any] = {(): None}
        final: dict[tuple[int, ...], float] = {(): -np.inf}
        prefix: dict[tuple[int, ...], float] = {(): 0.0}
        heap: list[tuple[float, int, tuple[int, ...]]] = [(-0.0, 0, ())]
        best: tuple[int, ...] = ()
        best_value, pushed, exhausted = -np.inf, 1, True
        while heap:
            negative_bound, _, node = heapq.heappop(heap)
            if not exhaustive and -negative_bound <= best_value:
                break
            law = self.parser.next_distribution_codes(node)
            if node:
                value = final[node]
                if complete:
                    value = value + np.log(law[-1]) if law[-1] > 0 else -np.inf
                if value > best_value:
                    best, best_value = node, value
            children = np.flatnonzero(law[:-1] > 0)
            if pushed + len(children) > max_prefixes:
                children = children[: max(0, max_prefixes - pushed)]
                exhausted = False
            if not len(children):
                continue
            log_g = np.log(law[children])
            bounds, finals, rows = frames.expand(parsing[node], children, log_g)
            for k, bound, last, row in zip(
                children.tolist(), bounds.tolist(), finals.tolist(), rows, strict=True
            ):
                child = node + (k,)
                prefix[child] = bound
                parsing[child] = row
                final[child] = last
                if bound > -np.inf:
                    heapq.heappush(heap, (-bound, pushed, child))
                pushed += 1
            if progress is not None:
                progress(pushed)
        words = {n: " ".join(terminals[c] for c in n) for n in prefix}
        rows = _LogRows({words[n]: parsing[n] for n in prefix}, frames.count)
        if isinstance(frames, _CompiledFrames):
            # once the result's rows are dropped, their memory serves the next parse
            weakref.finalize(rows, _give_back, self._spare_rows, frames.used).atexit = False
        return GEPResult(
            best=tuple(terminals[c] for c in best),
            log_probability=float(best_value),
            log_prefix_probability={words[n]: v for n, v in prefix.items()},
            log_parsing_probability=rows,
            segmentation=frames.segment(best, terminals) if best_value > -np.inf else [],
            frames=frames.count,
            exhausted=exhausted,
            renormalized_rows=renormalized,
        )


class _LinearRow(NamedTuple):
    """P(l, t) in scaled linear form: ``mantissa[t] * 2 ** exponent[t // LINEAR_BLOCK]``.

    Each block of LINEAR_BLOCK frames has its own power-of-two exponent (-inf for a block of
    zeros), chosen so that the block's largest mantissa lies in [2^-30, 2^30]: no overflow, no
    rounding from the scaling itself, and log P(l, t) = log mantissa + exponent * ln 2.
    """

    mantissa: np.ndarray
    exponent: np.ndarray


def _as_log(row, count: int) -> np.ndarray:
    """Return log P(l, .) of a row in any of the parser's forms (None: the empty prefix, all 0)."""
    if row is None:
        return np.full(count, -np.inf)
    if isinstance(row, _LinearRow):
        with np.errstate(divide="ignore"):
            out = np.log(row.mantissa)
        out += np.repeat(row.exponent * LN2, LINEAR_BLOCK)[:count]
        return out
    return row


class _LogRows(Mapping):
    """``{prefix: log P(l, .)}``, each row converted to log space when it is looked up."""

    def __init__(self, rows: dict, count: int):
        self._rows = rows
        self._count = count

    def __getitem__(self, key: str) -> np.ndarray:
        return _as_log(self._rows[key], self._count)

    def __iter__(self):
        return iter(self._rows)

    def __len__(self) -> int:
        return len(self._rows)


class _CompiledFrames:
    """One parse's matrix in the grammar's terminal order (as the oracle's ``NumpyFrames``).

    Every child of a prefix is evaluated by the compiled ``linear_kernel``.  Keeps the
    probabilities y in linear space (T floats per label) and the rows in the scaled linear
    form of ``_LinearRow``.  A child that the linear kernel cannot represent to float64
    rounding (a value below 1e-290 of its block's scale: rows sharper than about 20 nats per
    frame) is recomputed by the exact log-space ``expand_kernel``, and so is every prefix
    below it.  log y is made only where the log-space kernel needs it.
    """

    def __init__(
        self,
        matrix: np.ndarray,
        labels: Sequence[str],
        terminals: Sequence[str],
        scratch: _Scratch | None = None,
        spare_rows: dict[tuple[int, int], list[np.ndarray]] | None = None,
    ):
        self.count = len(matrix)
        self.blocks = -(-self.count // LINEAR_BLOCK)
        self.scratch = scratch or _Scratch()
        self.spare_rows = {} if spare_rows is None else spare_rows
        self.used: list[np.ndarray] = []  # the row blocks this parse wrote
        column_of = {label: j for j, label in enumerate(labels)}
        self.y_by_label = self.scratch.rows("y", len(terminals), self.count, np.float64)
        if tuple(labels) == tuple(terminals):
            np.copyto(self.y_by_label, matrix.T)  # one transposing copy
        else:
            self.y_by_label.fill(0.0)
            for k, terminal in enumerate(terminals):
                if terminal in column_of:
                    self.y_by_label[k] = matrix[:, column_of[terminal]]
        self.finite = self.y_by_label.min(axis=1) > 0
        self._log_y: np.ndarray | None = None

    @property
    def log_y(self) -> np.ndarray:
        if self._log_y is None:
            self._log_y = safe_log(self.y_by_label)
        return self._log_y

    def expand(self, parent, children: np.ndarray, log_g: np.ndarray):
        children = children.astype(np.int64)
        log_g = np.ascontiguousarray(log_g, dtype=np.float64)
        if parent is not None and not isinstance(parent, _LinearRow):
            return self._expand_log(parent, children, log_g)  # below a child that needed it
        n = len(children)
        mantissa = self._new_rows(n)
        exponent = np.empty((n, self.blocks))
        bounds, finals = np.empty(n), np.empty(n)
        failed = np.zeros(n, dtype=np.bool_)
        linear_kernel(
            _NO_PARENT if parent is None else parent.mantissa,
            _NO_PARENT if parent is None else parent.exponent,
            self.y_by_label,
            children,
            np.exp(log_g),
            mantissa,
            exponent,
            bounds,
            finals,
            failed,
        )
        rows: list = [_LinearRow(mantissa[i], exponent[i]) for i in range(n)]
        redo = np.flatnonzero(failed)
        if len(redo):
            log_parent = _NO_PARENT if parent is None else _as_log(parent, self.count)
            again, finals_again, exact = self._expand_log(log_parent, children[redo], log_g[redo])
            bounds[redo], finals[redo] = again, finals_again
            for i, row in zip(redo.tolist(), exact, strict=True):
                rows[i] = row
        return bounds, finals, rows

    def _new_rows(self, n: int) -> np.ndarray:
        """Return an (n x T) block for n children's mantissas: a dropped result's if one fits."""
        rows = None
        spare = self.spare_rows.get((n, self.count))
        if spare:
            try:
                rows = spare.pop()
            except IndexError:  # another thread took the last one
                rows = None
        if rows is None:
            rows = np.empty((n, self.count))
        self.used.append(rows)
        return rows

    def _expand_log(self, parent: np.ndarray, children: np.ndarray, log_g: np.ndarray):
        """Run the exact log-space kernel; ``parent`` is a log row (empty for the empty prefix)."""
        rows = np.empty((len(children), self.count))
        bounds = np.empty(len(children))
        expand_kernel(parent, self.log_y, children, log_g, rows, bounds)
        return bounds, rows[:, -1].copy(), list(rows)

    def segment(self, sentence: tuple[int, ...], terminals) -> list[list]:
        # two length-T buffers for the running Viterbi row, one int32 start row per label
        buffers = self.scratch.rows("viterbi", 2, self.count, np.float64)
        start_rows = self.scratch.rows("starts", len(sentence), self.count, np.int32)
        starts = []
        previous = _NO_PARENT
        for position, k in enumerate(sentence):
            if self.finite[k]:
                best = buffers[position % 2]
                start = start_rows[position]
                viterbi_kernel(self.y_by_label[k], previous, position == 0, best, start)
            else:
                log_y = safe_log(self.y_by_label[k])
                log_b = np.full(self.count, -np.inf)
                if position == 0:
                    log_b[0] = log_y[0]
                else:
                    log_b[1:] = log_y[1:] + previous[:-1]
                best, start = log_max_scan(log_y, log_b)
            starts.append(start)
            previous = best
        segments, end = [], self.count
        for position in range(len(sentence) - 1, -1, -1):
            start = int(starts[position][end - 1])
            segments.append([terminals[sentence[position]], start, end])
            end = start
        return segments[::-1]


_NO_PARENT = np.empty(0)
_SCRATCH_KEPT = 64 * 2**20  # bytes: a parser keeps its scratch between parses up to this size


def _give_back(spare_rows: dict, blocks: list[np.ndarray]) -> None:
    """Finalise a result's rows: its row blocks replace the parser's spare ones.

    Up to _SCRATCH_KEPT bytes, so that parsing again at the same length writes into memory
    already mapped.  Nothing else refers to a block by then: a lookup in
    ``log_parsing_probability`` returns a new array for every linear row.
    """
    if sum(block.nbytes for block in blocks) > _SCRATCH_KEPT:
        return
    spare_rows.clear()
    for block in blocks:
        spare_rows.setdefault(block.shape, []).append(block)


class _Scratch:
    """A parse's temporaries (the transposed y, the Viterbi rows), kept by its parser.

    So the next parse of the same length writes into memory already mapped: a first touch of
    fresh memory costs about as much as the kernel's arithmetic on it.  Nothing a result
    keeps lives here.
    """

    def __init__(self):
        self._arrays: dict[str, np.ndarray] = {}

    def rows(self, name: str, count: int, frames: int, dtype) -> np.ndarray:
        """Return a (count x frames) array (its old contents, if any, are garbage)."""
        array = self._arrays.get(name)
        if array is None or array.shape[1] != frames or len(array) < count or array.dtype != dtype:
            array = np.empty((count, frames), dtype=dtype)
            self._arrays[name] = array
        return array[:count]

    def nbytes(self) -> int:
        return sum(array.nbytes for array in self._arrays.values())
