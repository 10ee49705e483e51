"""Generalized Earley parser (GEP): grammar + per-frame label probabilities -> best sentence.

Qi, Jia and Zhu (ICML 2018), as used in section 2.2.3 and figure 2.8.  Input: a grammar G and
a T x K matrix y of per-frame label probabilities.  For a label prefix l = (l^-, k) with last
label k and grammar transition g(k | l^-) = p(l... | G) / p(l^-... | G) (Earley-Stolcke):

- parsing probability, frames 0..t are exactly the sentence l:
  P(l, t) = y[t, k] (P(l, t-1) + g(k | l^-) P(l^-, t-1)),  P(l, 0) = y[0, k] g(k | eps) if |l| = 1;
- prefix probability, l is a prefix of the labelling of frames 0..T-1:
  Pre(l) = g(k | eps) y[0, k] [|l| = 1] + sum_{t >= 1} g(k | l^-) y[t, k] P(l^-, t-1).

Best-first search over the grammar's prefix tree, ordered by Pre; since Pre(l) bounds the
parsing probability of every extension of l (when no label repeats back to back in the
language), the search stops once the best parsing probability found beats every open prefix.

Nothing underflows at 100,000 frames.  Per prefix, the recursion over t is a first-order
linear recurrence h_t = a_t h_{t-1} + b_t.  All children of a prefix are evaluated by one
compiled (numba) kernel, a single pass over t per child that computes P(l, t) and Pre(l)
together in scaled linear space: each block of 32 frames of a row shares one power-of-two
exponent, so a frame costs three products and two sums, with no exp or log, and every scaling
is exact.  A child whose values would leave float64's range within a block (rows sharper than
about 20 nats per frame) is recomputed by an exact log-space kernel, as is everything below it;
rows are turned into log P(l, t) only when looked up.  ``kernel="numpy"`` keeps the
vectorised log-space scans this module used before (``cumsum`` and a blocked log-space running
sum, or an associative scan when a frame has probability exactly 0): the reference the tests
and ``benchmarks/gep.py`` compare against.  Memory is one length-T array per evaluated prefix,
never K x T x T; the segmentation of the best sentence is a Viterbi pass of the same form
(max instead of sum).

The robot's online use (eq. 2.7) is :mod:`howwhy.inference.gep_online`.
"""

from __future__ import annotations

import heapq
import math
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numba
import numpy as np

from howwhy.inference.earley import EarleyParser
from howwhy.inference.prefix_tree import PrefixTree
from howwhy.models.grammar import END, Grammar

ROW_TOLERANCE = 1e-3  # rows within it of 1 (a softmax printed to 4 decimals) are rescaled
EXACT_ROW = 1e-6  # a row this close to 1 is used as it is and not reported
MISSING = ("error", "zero")
KERNELS = ("compiled", "numpy")


class ProbabilityMatrixError(ValueError):
    """A malformed probability matrix; the message names the row or column.

    ``detail`` is the message without a closing remedy that names a parameter of
    :func:`validate_probabilities` (empty when there is none), so that a command line can name
    its own option instead.
    """

    def __init__(self, message: str, detail: str = ""):
        super().__init__(message)
        self.detail = detail or message


class RowSumError(ProbabilityMatrixError):
    """A row does not sum to 1 within the tolerance (``renormalize=True`` rescales it)."""

    def __init__(self, detail: str, tolerance: float):
        super().__init__(
            f"{detail} (tolerance {tolerance:g}; renormalize=True rescales them)", detail
        )
        self.tolerance = tolerance


class MissingTerminalsError(ProbabilityMatrixError):
    """No column for some terminals of the grammar (``missing="zero"`` gives them 0)."""

    def __init__(self, detail: str, terminals: tuple[str, ...]):
        super().__init__(f"{detail} (missing='zero' gives them probability 0)", detail)
        self.terminals = terminals


class CheckedProbabilities(NamedTuple):
    """The outcome of :func:`validate_probabilities`."""

    # float64, rows rescaled where reported in ``renormalized``; the input array itself (not a
    # copy) when it is a float64 array that needs no rescaling, so treat it as read-only
    matrix: np.ndarray
    labels: tuple[str, ...]
    renormalized: tuple[int, ...]  # rows that were rescaled to sum to 1


def validate_probabilities(
    probs,
    labels: Sequence[str] | None,
    grammar: Grammar,
    source: str = "probs",
    *,
    tolerance: float = ROW_TOLERANCE,
    renormalize: bool = False,
    missing: str = "error",
    row_lines: Sequence[int] | None = None,
) -> CheckedProbabilities:
    """Check a T x K matrix and its column labels.

    Every row is non-negative and sums to 1: a row within ``tolerance`` of 1 (bounds
    included) is rescaled to sum to 1 exactly and listed in ``renormalized`` (a row within
    1e-6 is used as it is); a larger deviation is an error unless ``renormalize=True``, which
    rescales any row with a positive sum.  ``labels`` must name every terminal of the grammar
    (``missing="zero"``: a terminal without a column has probability 0 in every frame).
    ``row_lines`` (the file line of each row, for a matrix read from a file) makes the
    messages name ``source:line``.
    """
    tolerance = float(tolerance)
    if not (np.isfinite(tolerance) and 0 <= tolerance < 1):
        raise ValueError(f"tolerance must be a number in [0, 1), got {tolerance!r}")
    if missing not in MISSING:
        raise ValueError(f"missing must be 'error' or 'zero', got {missing!r}")
    try:
        matrix = np.asarray(probs, dtype=float)  # no copy of a float64 array: read only here
    except (TypeError, ValueError):
        raise ProbabilityMatrixError(f"{source}: not a numeric matrix") from None
    if matrix.ndim != 2 or matrix.shape[0] == 0 or matrix.shape[1] == 0:
        raise ProbabilityMatrixError(
            f"{source}: expected a non-empty T x K matrix, got shape {matrix.shape}"
        )
    if row_lines is not None and len(row_lines) != len(matrix):
        raise ValueError(f"row_lines has {len(row_lines)} lines for {len(matrix)} rows")

    def where(row: int) -> str:
        return (
            f"{source}: row {row}" if row_lines is None else f"{source}:{row_lines[row]}: row {row}"
        )

    labels = tuple(grammar.terminals if labels is None else labels)
    if len(labels) != matrix.shape[1]:
        raise ProbabilityMatrixError(
            f"{source}: {matrix.shape[1]} columns but {len(labels)} labels ({', '.join(labels)})"
        )
    known = set(grammar.terminals)
    for column, label in enumerate(labels):
        if label not in known:
            raise ProbabilityMatrixError(
                f"{source}: column {column} {label!r} is not a terminal of the grammar "
                f"(terminals: {', '.join(grammar.terminals)})"
            )
    if len(set(labels)) != len(labels):
        duplicate = next(x for x in labels if labels.count(x) > 1)
        raise ProbabilityMatrixError(f"{source}: column {duplicate!r} appears twice")
    absent = tuple(t for t in grammar.terminals if t not in set(labels))
    if absent and missing == "error":
        names = ", ".join(repr(t) for t in absent)
        raise MissingTerminalsError(
            f"{source}: no column for the terminal{'s' if len(absent) > 1 else ''} {names} "
            f"of the grammar (the columns must name all {len(grammar.terminals)})",
            absent,
        )
    sums = np.empty(len(matrix))
    row = _row_sums(matrix, sums)
    if row >= 0:
        raise ProbabilityMatrixError(
            f"{where(row)} has a negative or non-finite value: {matrix[row].tolist()}"
        )
    deviation = np.abs(sums - 1.0)
    if renormalize:
        empty = np.flatnonzero(sums <= 0)
        if len(empty):
            row = int(empty[0])
            raise ProbabilityMatrixError(f"{where(row)} sums to 0: cannot renormalise it")
    else:
        off = np.flatnonzero(deviation > tolerance + 1e-12)
        if len(off):
            row = int(off[0])
            raise RowSumError(f"{where(row)} sums to {sums[row]:.9g}, not 1", tolerance)
    rescale = np.flatnonzero(deviation > EXACT_ROW)
    if len(rescale):
        if isinstance(probs, np.ndarray) and np.may_share_memory(matrix, probs):
            matrix = matrix.copy()  # never rescale the caller's array in place
        matrix[rescale] /= sums[rescale, None]
    return CheckedProbabilities(matrix, labels, tuple(int(r) for r in rescale))


@numba.njit(cache=True, nogil=True)
def _row_sums(matrix, sums) -> int:  # pragma: no cover
    """``sums[r]`` = the sum of row r, in one pass; the first row with a negative or non-finite
    value, or -1 (numpy's isfinite / any / sum would take four passes and three temporaries)."""
    bad = -1
    for r in range(matrix.shape[0]):
        total = 0.0
        for c in range(matrix.shape[1]):
            value = matrix[r, c]
            if bad < 0 and not (0.0 <= value < math.inf):  # nan fails both comparisons
                bad = r
            total += value
        sums[r] = total
    return bad


# ----- scans over t ---------------------------------------------------------------------------
def _log(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.log(x)


def log_linear_scan(log_a: np.ndarray, log_b: np.ndarray) -> np.ndarray:
    """log h_t for h_t = a_t h_{t-1} + b_t, h_{-1} = 0, all t at once.

    h_t = sum_{s<=t} b_s exp(A_t - A_s) with A the cumulative sum of log a; a frame with
    a_t = 0 breaks that identity, so then an associative (Hillis-Steele) scan is used.
    """
    if np.isfinite(log_a).all():
        cumulative = np.cumsum(log_a)
        return cumulative + log_cumsum_exp(log_b - cumulative)
    a, b, step = log_a.copy(), log_b.copy(), 1
    while step < len(a):
        b = np.concatenate([b[:step], np.logaddexp(a[step:] + b[:-step], b[step:])])
        a = np.concatenate([a[:step], a[step:] + a[:-step]])
        step *= 2
    return b


# Block length for log_cumsum_exp: short enough that the terms of one block rarely span the
# ~700 nats of float64 range (a block where they do is redone exactly), long enough that the
# per-block work (one logaddexp per block) is small next to the per-frame exp / cumsum / log.
_BLOCK = 64
_TINY = 1e-290  # a scaled running sum below this may have lost digits to underflow: redo it


def log_cumsum_exp(x: np.ndarray) -> np.ndarray:
    """log sum_{s<=t} exp(x_s) for all t: ``np.logaddexp.accumulate(x)``, about 3x faster.

    logaddexp.accumulate costs an exp and a log1p per element, one element after another.
    Here the sum runs in linear space instead, per block of _BLOCK frames: each block is
    scaled by ref = max(its largest term, log-sum of all earlier blocks), so that every scaled
    term is at most 1 (no overflow) and one plain ``cumsum`` per row does the sum; the block
    totals are chained by a short logaddexp.accumulate.  A block whose scaled running sum falls
    below _TINY (terms more than ~650 nats under ref, which may underflow) is recomputed with
    logaddexp.accumulate, so the result stays exact to rounding for any input, T = 100,000
    included.  Runs of -inf (zero probability) give exact -inf.
    """
    n = len(x)
    if n <= _BLOCK:
        return np.logaddexp.accumulate(x)
    rows = -(-n // _BLOCK)
    blocks = np.full(rows * _BLOCK, -np.inf)
    blocks[:n] = x
    blocks = blocks.reshape(rows, _BLOCK)
    top = blocks.max(axis=1)
    live = top > -np.inf  # a block of only -inf contributes nothing
    top_safe = np.where(live, top, 0.0)
    with np.errstate(divide="ignore", invalid="ignore", under="ignore", over="ignore"):
        # running sums within each block, relative to the block's own maximum (largest term 1)
        sums = np.subtract(blocks, top_safe[:, None])
        np.exp(sums, out=sums)
        np.cumsum(sums, axis=1, out=sums)
        totals = np.where(live, top_safe + np.log(sums[:, -1]), -np.inf)
        # log-sum of every block before this one
        before = np.empty(rows)
        before[0] = -np.inf
        np.logaddexp.accumulate(totals[:-1], out=before[1:])
        ref = np.maximum(top, before)
        ref_safe = np.where(ref > -np.inf, ref, 0.0)
        scale = np.where(live, np.exp(top_safe - ref_safe), 0.0)  # <= 1
        carry = np.exp(before - ref_safe)  # <= 1, 0 for the first block
        sums *= scale[:, None]
        sums += carry[:, None]
        redo = np.flatnonzero(~(sums >= _TINY).all(axis=1))
        np.log(sums, out=sums)
    sums += ref_safe[:, None]
    for j in redo.tolist():  # exact, for the rare blocks that span too wide a range
        sums[j] = np.logaddexp(before[j], np.logaddexp.accumulate(blocks[j]))
    return sums.reshape(-1)[:n]


def log_max_scan(log_a: np.ndarray, log_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h_t = max(a_t + h_{t-1}, b_t) in log space, with the s that attains each h_t.

    h_t = max_{s<=t} (b_s + a_{s+1} + ... + a_t): s is where the segment ending at t starts.
    """
    n = len(log_a)
    if np.isfinite(log_a).all():
        cumulative = np.cumsum(log_a)
        offset = log_b - cumulative
        running = np.maximum.accumulate(offset)
        start = np.maximum.accumulate(np.where(offset >= running, np.arange(n), 0))
        return cumulative + running, start
    a, b, start, step = log_a.copy(), log_b.copy(), np.arange(n), 1
    while step < n:
        extend = a[step:] + b[:-step]
        take = extend > b[step:]
        b = np.concatenate([b[:step], np.where(take, extend, b[step:])])
        start = np.concatenate([start[:step], np.where(take, start[:-step], start[step:])])
        a = np.concatenate([a[:step], a[step:] + a[:-step]])
        step *= 2
    return b, start


# ----- the compiled per-prefix kernel ---------------------------------------------------------
# A log-sum-exp term more than this many nats below the larger one is dropped: log1p(e^-50)
# is 2e-22, below the rounding of any log probability whose magnitude exceeds 1e-5.
_NEGLIGIBLE = 50.0


@numba.njit(inline="always")
def _log_add(a: float, b: float) -> float:
    if a < b:
        a, b = b, a
    if b - a < -_NEGLIGIBLE:  # also b = -inf (and a = b = -inf: then b - a is nan, a is -inf)
        return a
    if a == -math.inf:
        return a
    small = math.exp(b - a)
    if small < 1e-16:  # log1p(small) is small to rounding: spare the log1p
        return a + small
    return a + math.log1p(small)


@numba.njit(cache=True, nogil=True)
def _expand_kernel(parent, log_y, children, log_g, parsing, bounds):  # pragma: no cover
    """log P(l, t) (into ``parsing[i]``) and log Pre(l) (into ``bounds[i]``) of every child
    l = parent + children[i], with log grammar transition log_g[i] (figure 2.8B), exactly in
    log space: the fallback of :func:`_linear_kernel` for rows too sharp for its blocks.

    x_t = log g + log y[t, k] + log P(l^-, t-1),  log P(l, t) = logaddexp(log P(l, t-1) +
    log y[t, k], x_t),  log Pre(l) = logsumexp_{t >= 1} x_t.

    An empty ``parent`` is the empty prefix: P(l, t) = g y[0..t, k] and Pre(l) = g y[0, k].
    """
    frames = log_y.shape[1]
    for i in range(children.shape[0]):
        row = log_y[children[i]]
        g = log_g[i]
        out = parsing[i]
        if parent.shape[0] == 0:
            h = g + row[0]
            out[0] = h
            for t in range(1, frames):
                h += row[t]
                out[t] = h
            bounds[i] = g + row[0]
            continue
        h = -math.inf
        total = -math.inf
        out[0] = h
        for t in range(1, frames):
            x = g + row[t] + parent[t - 1]
            h = _log_add(h + row[t], x)
            total = _log_add(total, x)
            out[t] = h
        bounds[i] = total


# The linear kernel's block length: each block of a row shares one power-of-two exponent.
# Short enough that a row decaying at a few nats per frame stays far above _TINY_MANTISSA
# within a block, long enough that the per-block work (a few table lookups) is small.
_LINEAR_BLOCK = 32
# A mantissa below this (in units of its block's exponent, where the largest lies in
# [2^-30, 2^30]) may turn subnormal and lose digits: the child is recomputed in log space.
_TINY_MANTISSA = 1e-290
_LOG2_TINY = math.log2(_TINY_MANTISSA) + 1.0  # bound, log2, on a block sum below _TINY_MANTISSA
_DOUBT_MARGIN = 40.0  # nats: such a block is negligible in Pre(l) if Pre exceeds it by e^40
_LN2 = math.log(2.0)


# Powers of two 2^-1074 .. 2^1023: x * _POW2[k + 1074] is x * 2^k exactly (one rounding only
# where the result is subnormal), without a call to ldexp.
_POW2 = np.ldexp(1.0, np.arange(-1074, 1024))
# A block's mantissas are rescaled by a power of two only when its largest leaves this range:
# within it no product or sum of the kernel can overflow or lose digits (see _linear_kernel).
_RESCALE_ABOVE = 2.0**30
_RESCALE_BELOW = 2.0**-30


@numba.njit(inline="always")
def _times_pow2(x: float, k: float) -> float:
    """x * 2^k for an integer-valued k <= 1023 (0 below 2^-1074: negligible where used)."""
    if k < -1074.0:
        return 0.0
    return x * _POW2[int(k) + 1074]


@numba.njit(cache=True, nogil=True)
def _linear_kernel(  # pragma: no cover
    parent_m, parent_e, y, children, g, out_m, out_e, bounds, finals, failed
):
    """The recursion of figure 2.8B in scaled linear space, every child of one prefix:

    P(l, t) = y[t, k] (P(l, t-1) + g(k | l^-) P(l^-, t-1)),  Pre(l) = sum_{t>=1} g y[t, k]
    P(l^-, t-1),  P(l, 0) = g y[0, k] and Pre(l) = g y[0, k] for the empty parent.

    Rows are :class:`_LinearRow` (mantissas ``out_m[i]``, block exponents ``out_e[i]``);
    ``parent_m`` / ``parent_e`` are the parent's (empty for the empty prefix).  A block's
    exponent is the largest of the carried value's and the parent's two blocks' (frame t reads
    parent frame t-1), so every factor is at most 1 and, with every stored mantissa below
    2^30, no value exceeds 2^36; a block whose largest mantissa leaves [2^-30, 2^30] is
    rescaled by a power of two.  All scalings are exact (powers of two); a frame costs three
    products and two sums, with no exp or log.  ``bounds`` gets log Pre(l), ``finals``
    log P(l, T-1); ``failed[i]`` is set when a nonzero value fell below _TINY_MANTISSA of its
    block (or underflowed to 0), where float64 could lose digits: the caller redoes that child
    in log space.
    """
    frames = y.shape[1]
    blocks = out_e.shape[1]
    size = _LINEAR_BLOCK
    root = parent_m.shape[0] == 0
    for i in range(children.shape[0]):
        row = y[children[i]]
        gi = g[i]
        m = out_m[i]
        e = out_e[i]
        ok = True
        h = 0.0  # the running P(l, t), in units of 2^ec
        ec = -math.inf
        pre_m = 0.0  # Pre(l) so far, in units of 2^pre_e, kept within [2^-100, 2^100]
        pre_e = 0.0
        doubt = -math.inf  # log2 bound on the blocks of Pre too small to sum exactly
        for b in range(blocks):
            if not ok:
                break  # the caller redoes this child in log space
            start = b * size
            end = min(start + size, frames)
            if root:
                new = 0.0 if b == 0 else ec
                ep_prev = ep_cur = -math.inf
            else:
                ep_prev = parent_e[b - 1] if b > 0 else -math.inf
                ep_cur = parent_e[b]
                new = max(ec, max(ep_prev, ep_cur))
            if new == -math.inf:
                new = 0.0  # nothing so far: h is 0
            if h != 0.0:
                h = _times_pow2(h, ec - new)
            top = 0.0
            first = start
            if b == 0:
                h = gi * row[0] if root else 0.0
                if 0.0 < h < _TINY_MANTISSA:
                    ok = False
                m[0] = h
                top = h
                first = 1
            if root:
                for t in range(first, end):
                    hp = h
                    h = row[t] * hp
                    if h < _TINY_MANTISSA and (h != 0.0 or (row[t] != 0.0 and hp != 0.0)):
                        ok = False
                    top = max(top, h)
                    m[t] = h
            else:
                f_prev = 0.0 if ep_prev == -math.inf else _times_pow2(gi, ep_prev - new)
                f_cur = 0.0 if ep_cur == -math.inf else _times_pow2(gi, ep_cur - new)
                f = f_prev if first == start else f_cur
                acc = 0.0
                for t in range(first, end):
                    hp = h
                    pm = parent_m[t - 1]
                    yt = row[t]
                    term = yt * (f * pm)
                    h = yt * hp + term
                    acc += term
                    if h < _TINY_MANTISSA and (
                        h != 0.0 or (yt != 0.0 and (hp != 0.0 or pm != 0.0))
                    ):
                        ok = False
                    top = max(top, h)
                    m[t] = h
                    f = f_cur
                if acc >= _TINY_MANTISSA:
                    if pre_m == 0.0:
                        pre_m, pre_e = acc, new
                    elif new > pre_e:
                        pre_m = _times_pow2(pre_m, pre_e - new) + acc
                        pre_e = new
                    else:
                        pre_m += _times_pow2(acc, new - pre_e)
                    if not 2.0**-100 <= pre_m <= 2.0**100:
                        fraction, k = math.frexp(pre_m)
                        pre_m, pre_e = fraction, pre_e + k
                elif ep_prev != -math.inf or ep_cur != -math.inf:
                    doubt = max(doubt, new + _LOG2_TINY)
            if top == 0.0:
                ec = -math.inf
                e[b] = -math.inf
                continue
            if ok and not _RESCALE_BELOW <= top <= _RESCALE_ABOVE:
                _, k = math.frexp(top)  # top >= _TINY_MANTISSA here: -962 <= k <= 41
                scale = _POW2[1074 - k]
                for t in range(start, end):
                    m[t] *= scale
                h *= scale
                new += k
            ec = new
            e[b] = ec
        if root:
            bounds[i] = math.log(gi) + (math.log(row[0]) if row[0] > 0.0 else -math.inf)
        else:
            total = math.log(pre_m) + pre_e * _LN2 if pre_m > 0.0 else -math.inf
            if doubt > -math.inf and doubt * _LN2 > total - _DOUBT_MARGIN:
                ok = False
            bounds[i] = total
        finals[i] = math.log(h) + ec * _LN2 if h > 0.0 else -math.inf
        failed[i] = not ok


@numba.njit(cache=True, nogil=True)
def _viterbi_kernel(y, previous, start_here, best, start):  # pragma: no cover
    """One label of the Viterbi segmentation (a label without zero probabilities):

    best[t] = A_t + max_{s<=t} (log b_s - A_s), A the cumulative log y, log b_s the segment
    starting at s (``start_here``: only s = 0, as the first label; else log y[s] + previous[s-1]);
    start[t] the first s that attains the max (numpy's argmax, the reference's tie rule).  log y
    and A are made here frame by frame, the same float64 operations as ``np.log`` and
    ``np.cumsum`` (bit for bit), so ties resolve as in the reference.
    """
    running = -math.inf
    where = 0
    cumulative = 0.0
    for t in range(y.shape[0]):
        log_y = math.log(y[t])
        cumulative += log_y
        if start_here:
            log_b = log_y if t == 0 else -math.inf
        else:
            log_b = -math.inf if t == 0 else log_y + previous[t - 1]
        offset = log_b - cumulative
        if offset > running:
            running = offset
            where = t
        best[t] = cumulative + running
        start[t] = where


# ----- offline parsing ------------------------------------------------------------------------
@dataclass
class GEPResult:
    """The outcome of :meth:`GeneralizedEarleyParser.parse` (log-space inside, floats outside).

    ``segmentation`` lists ``[label, start, end]`` with frames ``start .. end-1``.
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
        return float(np.exp(self.log_probability))

    @property
    def prefix_probability(self) -> dict[str, float]:
        return {k: float(np.exp(v)) for k, v in self.log_prefix_probability.items()}

    @property
    def parsing_probability(self) -> dict[str, list[float]]:
        return {k: np.exp(v).tolist() for k, v in self.log_parsing_probability.items()}

    def to_json(self) -> dict:
        return {
            "best": list(self.best),
            "probability": self.probability,
            "prefix_probability": self.prefix_probability,
            "parsing_probability": self.parsing_probability,
            # the log values stay finite where the linear ones underflow (long matrices)
            "log_probability": self.log_probability,
            "log_prefix_probability": dict(self.log_prefix_probability),
            "segmentation": self.segmentation,
            "renormalized_rows": list(self.renormalized_rows),
        }

    def prefix_tree(self) -> PrefixTree:
        """Figure 2.8C: evaluated prefixes with prefix probabilities; e leaves with P(l, T-1)."""
        tree = PrefixTree.empty(f"GEP prefix tree over {self.frames} frames")
        nodes = {(): tree.root}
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
    pass per child; ``kernel="numpy"`` is the earlier vectorised implementation, the reference
    that gives the same results to float rounding.  Between parses the compiled kernel keeps
    its temporaries (about 8 (K + 2 + n / 2) bytes per frame for K terminals and a best
    sentence of n labels) and, once a result is dropped, its rows (8 bytes per frame and
    evaluated prefix), each up to 64 MiB, so that parsing again at the same length writes
    into memory already mapped (a first touch of fresh memory costs about as much as the
    arithmetic on it).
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
        """Best label sentence of the frames in ``probs`` (T x K, columns named ``labels``).

        ``complete=False`` (the GEP's default, figure 2.8) lets the best sentence be a
        grammatical prefix, as for a video that is still running; ``complete=True`` multiplies
        in the probability that the sentence ends.  ``exhaustive=True`` evaluates every
        grammatical prefix with non-zero prefix probability (the whole table of figure 2.8B).
        At most ``max_prefixes`` prefixes are evaluated (each keeps a length-T array); when
        that stops the search, ``result.exhausted`` is False and ``best`` is the best so far.
        ``tolerance``, ``renormalize``, ``missing`` and ``row_lines`` are those of
        :func:`validate_probabilities`; ``result.renormalized_rows`` lists the rows rescaled.
        ``progress(evaluated)`` is called after each prefix is expanded with the number of
        prefixes evaluated so far (at most ``max_prefixes``), for a progress display.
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
        if self.kernel == "compiled":
            frames = _CompiledFrames(matrix, labels, terminals, scratch, self._spare_rows)
        else:
            frames = _Frames(matrix, labels, terminals)
        # each prefix's P(l, .) in the kernel's own form (None for the empty prefix, whose
        # P(eps, t) is 0 for every t) and its log P(l, T-1), the value of ending there
        parsing: dict[tuple[int, ...], object] = {(): None}
        final: dict[tuple[int, ...], float] = {(): -np.inf}
        prefix: dict[tuple[int, ...], float] = {(): 0.0}
        heap: list[tuple[float, int, tuple[int, ...]]] = [(-0.0, 0, ())]
        best, best_value, pushed, exhausted = (), -np.inf, 1, True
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


class _Frames:
    """One parse's probability matrix in the grammar's terminal order, with per-label sums.

    ``log_y[k]`` and its cumulative sum are computed once per parse and shared by every prefix
    ending in k.
    """

    def __init__(self, matrix: np.ndarray, labels: Sequence[str], terminals: Sequence[str]):
        self.count = len(matrix)
        column_of = {label: j for j, label in enumerate(labels)}
        self.y_by_label = np.zeros((len(terminals), self.count))
        for k, terminal in enumerate(terminals):
            if terminal in column_of:
                self.y_by_label[k] = matrix[:, column_of[terminal]]
        self.log_y = _log(self.y_by_label)
        self.finite = np.isfinite(self.log_y).all(axis=1)
        self.cumulative = np.cumsum(self.log_y, axis=1)

    def parsing_probabilities(self, parent: np.ndarray | None, k: int, log_g: float):
        """log P(l, t) for all t, l = parent's prefix + k (the recursion of figure 2.8B)."""
        log_y, cumulative = self.log_y[k], self.cumulative[k]
        if not self.finite[k]:
            log_b = np.full(self.count, -np.inf)
            if parent is None:
                log_b[0] = log_g + log_y[0]
            else:
                log_b[1:] = log_g + log_y[1:] + parent[:-1]
            return log_linear_scan(log_y, log_b)
        if parent is None:  # b = (g y[0, k], 0, 0, ...): P(l, t) = g(k | eps) y[0..t, k]
            return log_g + cumulative
        # log b_s - A_s with A the cumulative log y: the recursion's closed form (see scan)
        offset = np.full(self.count, -np.inf)
        offset[1:] = parent[:-1] - cumulative[:-1]
        offset[1:] += log_g
        offset = log_cumsum_exp(offset)
        offset += cumulative
        return offset

    def expand(self, parent: np.ndarray | None, children: np.ndarray, log_g: np.ndarray):
        """(log Pre(l), log P(l, T-1), log P(l, .)) of every child l = parent's prefix + k,
        k in ``children``."""
        bounds = self.prefix_probabilities(parent, children, log_g)
        rows = [
            self.parsing_probabilities(parent, k, g)
            if bound > -np.inf
            else np.full(self.count, -np.inf)  # Pre(l) = sum_t b_t = 0: every P(l, t) is 0
            for k, g, bound in zip(children.tolist(), log_g, bounds, strict=True)
        ]
        return bounds, np.array([row[-1] for row in rows]), rows

    def prefix_probabilities(self, parent: np.ndarray | None, children, log_g) -> np.ndarray:
        """log Pre(l) of every child l = parent + k, as one matrix-vector product over t."""
        if parent is None:
            return log_g + self.log_y[children, 0]
        top = float(np.max(parent[:-1])) if self.count > 1 else -np.inf
        if top == -np.inf:
            return np.full(len(children), -np.inf)
        weights = np.exp(parent[:-1] - top)
        # elementwise product and sum, not BLAS dot: no thread start-up on a busy machine
        sums = np.array([np.sum(self.y_by_label[k, 1:] * weights) for k in children])
        with np.errstate(divide="ignore"):
            return log_g + top + np.log(sums)

    def segment(self, sentence: tuple[int, ...], terminals) -> list[list]:
        """Viterbi frames -> labels of ``sentence`` (n length-T arrays, never K x T x T)."""
        backtrack = []
        previous = None
        for position, k in enumerate(sentence):
            log_b = np.full(self.count, -np.inf)
            if position == 0:
                log_b[0] = self.log_y[k, 0]
            else:
                log_b[1:] = self.log_y[k, 1:] + previous[:-1]
            if self.finite[k]:
                # h_t = A_t + max_{s<=t} (b_s - A_s): the segment ending at t starts at the argmax
                offset = log_b - self.cumulative[k]
                previous = self.cumulative[k] + np.maximum.accumulate(offset)
                backtrack.append(("offset", offset))
            else:
                previous, start = log_max_scan(self.log_y[k], log_b)
                backtrack.append(("start", start))
        segments, end = [], self.count
        for position in range(len(sentence) - 1, -1, -1):
            kind, values = backtrack[position]
            start = int(np.argmax(values[:end])) if kind == "offset" else int(values[end - 1])
            segments.append([terminals[sentence[position]], start, end])
            end = start
        return segments[::-1]


class _LinearRow(NamedTuple):
    """P(l, t) in scaled linear form: ``mantissa[t] * 2 ** exponent[t // _LINEAR_BLOCK]``.

    Each block of _LINEAR_BLOCK frames has its own power-of-two exponent (-inf for a block of
    zeros), chosen so that the block's largest mantissa lies in [2^-30, 2^30]: no overflow, no
    rounding from the scaling itself, and log P(l, t) = log mantissa + exponent * ln 2.
    """

    mantissa: np.ndarray
    exponent: np.ndarray


def _as_log(row, count: int) -> np.ndarray:
    """log P(l, .) of a row in any of the parser's forms (None: the empty prefix, all 0)."""
    if row is None:
        return np.full(count, -np.inf)
    if isinstance(row, _LinearRow):
        with np.errstate(divide="ignore"):
            out = np.log(row.mantissa)
        out += np.repeat(row.exponent * _LN2, _LINEAR_BLOCK)[:count]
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


class _CompiledFrames(_Frames):
    """:class:`_Frames` with every child of a prefix evaluated by :func:`_linear_kernel`.

    Keeps the probabilities y in linear space (T floats per label) and the rows in the scaled
    linear form of :class:`_LinearRow`.  A child that the linear kernel cannot represent to
    float64 rounding (a value below 1e-290 of its block's scale: rows sharper than about
    20 nats per frame) is recomputed by the exact log-space :func:`_expand_kernel`, and so is
    every prefix below it.  log y is made only where the log-space kernel needs it.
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
        self.blocks = -(-self.count // _LINEAR_BLOCK)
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
            self._log_y = _log(self.y_by_label)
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
        _linear_kernel(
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
        """An (n x T) block for the mantissas of n children: a dropped result's if one fits."""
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
        """The exact log-space kernel; ``parent`` is a log row (empty for the empty prefix)."""
        rows = np.empty((len(children), self.count))
        bounds = np.empty(len(children))
        _expand_kernel(parent, self.log_y, children, log_g, rows, bounds)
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
                _viterbi_kernel(self.y_by_label[k], previous, position == 0, best, start)
            else:
                log_y = _log(self.y_by_label[k])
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
    """The finaliser of a result's rows: its row blocks replace the parser's spare ones (up to
    _SCRATCH_KEPT bytes), so that parsing again at the same length writes into memory already
    mapped.  Nothing else refers to a block by then: a lookup in ``log_parsing_probability``
    returns a new array for every linear row."""
    if sum(block.nbytes for block in blocks) > _SCRATCH_KEPT:
        return
    spare_rows.clear()
    for block in blocks:
        spare_rows.setdefault(block.shape, []).append(block)


class _Scratch:
    """A parse's temporaries (the transposed y, the Viterbi rows), kept by its parser so that
    the next parse of the same length writes into memory already mapped: a first touch of
    fresh memory costs about as much as the kernel's arithmetic on it.  Nothing a result
    keeps lives here."""

    def __init__(self):
        self._arrays: dict[str, np.ndarray] = {}

    def rows(self, name: str, count: int, frames: int, dtype) -> np.ndarray:
        """A (count x frames) array (its old contents, if any, are garbage)."""
        array = self._arrays.get(name)
        if array is None or array.shape[1] != frames or len(array) < count or array.dtype != dtype:
            array = np.empty((count, frames), dtype=dtype)
            self._arrays[name] = array
        return array[:count]

    def nbytes(self) -> int:
        return sum(array.nbytes for array in self._arrays.values())
