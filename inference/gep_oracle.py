"""The generalized Earley parser's numpy reference kernel, kept as an oracle.

``GeneralizedEarleyParser(grammar, kernel="numpy")`` runs it: vectorised log-space scans over t
(``cumsum`` and a blocked log-space running sum, or an associative scan when a frame has
probability exactly 0), the implementation before the compiled kernels of
``howwhy.inference.gep_kernels``.  The tests and ``benchmarks/gep.py`` compare the compiled
parse against it.  ``log_max_scan`` also serves the compiled parse, for the Viterbi
segmentation of a label with zero-probability frames.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def safe_log(x: np.ndarray) -> np.ndarray:
    """Take np.log with log 0 = -inf and no warning.

    Parameters
    ----------
    x : numpy.ndarray
        Non-negative values.

    Returns
    -------
    numpy.ndarray
        log x.
    """
    with np.errstate(divide="ignore"):
        return np.log(x)


def log_linear_scan(log_a: np.ndarray, log_b: np.ndarray) -> np.ndarray:
    """Compute log h_t for h_t = a_t h_{t-1} + b_t, h_{-1} = 0, all t at once.

    h_t = sum_{s<=t} b_s exp(A_t - A_s) with A the cumulative sum of log a; a frame with
    a_t = 0 breaks that identity, so then an associative (Hillis-Steele) scan is used.

    Parameters
    ----------
    log_a : numpy.ndarray
        log a_t, length T.
    log_b : numpy.ndarray
        log b_t, length T.

    Returns
    -------
    numpy.ndarray
        log h_t, length T.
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
    """Compute log sum_{s<=t} exp(x_s) for all t: ``np.logaddexp.accumulate(x)``, about 3x faster.

    logaddexp.accumulate costs an exp and a log1p per element, one element after another.
    Here the sum runs in linear space instead, per block of _BLOCK frames: each block is
    scaled by ref = max(its largest term, log-sum of all earlier blocks), so that every scaled
    term is at most 1 (no overflow) and one plain ``cumsum`` per row does the sum; the block
    totals are chained by a short logaddexp.accumulate.  A block whose scaled running sum falls
    below _TINY (terms more than ~650 nats under ref, which may underflow) is recomputed with
    logaddexp.accumulate, so the result stays exact to rounding for any input, T = 100,000
    included.  Runs of -inf (zero probability) give exact -inf.

    Parameters
    ----------
    x : numpy.ndarray
        The log terms, length T.

    Returns
    -------
    numpy.ndarray
        The running log-sum-exp, length T.
    """
    n = len(x)
    if n <= _BLOCK:
        return np.logaddexp.accumulate(x)
    rows = -(-n // _BLOCK)
    padded = np.full(rows * _BLOCK, -np.inf)
    padded[:n] = x
    blocks = padded.reshape(rows, _BLOCK)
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
    """Compute h_t = max(a_t + h_{t-1}, b_t) in log space, with the s that attains each h_t.

    h_t = max_{s<=t} (b_s + a_{s+1} + ... + a_t): s is where the segment ending at t starts.

    Parameters
    ----------
    log_a : numpy.ndarray
        log a_t, length T.
    log_b : numpy.ndarray
        log b_t, length T.

    Returns
    -------
    h : numpy.ndarray
        h_t, length T.
    start : numpy.ndarray
        The s that attains each h_t.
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


class NumpyFrames:
    """The numpy reference kernel (an oracle): one parse's matrix, with per-label sums.

    The matrix is held in the grammar's terminal order; ``log_y[k]`` and its cumulative sum
    are computed once per parse and shared by every prefix ending in k.

    Parameters
    ----------
    matrix : numpy.ndarray
        The checked T x K matrix y.
    labels : sequence of str
        Its column labels.
    terminals : sequence of str
        The grammar's terminals (a terminal without a column has probability 0).
    """

    def __init__(self, matrix: np.ndarray, labels: Sequence[str], terminals: Sequence[str]):
        self.count = len(matrix)
        column_of = {label: j for j, label in enumerate(labels)}
        self.y_by_label = np.zeros((len(terminals), self.count))
        for k, terminal in enumerate(terminals):
            if terminal in column_of:
                self.y_by_label[k] = matrix[:, column_of[terminal]]
        self.log_y = safe_log(self.y_by_label)
        self.finite = np.isfinite(self.log_y).all(axis=1)
        self.cumulative = np.cumsum(self.log_y, axis=1)

    def parsing_probabilities(self, parent: np.ndarray | None, k: int, log_g: float):
        """Compute log P(l, t) for all t, l = parent's prefix + k (the recursion of figure 2.8B).

        Parameters
        ----------
        parent : numpy.ndarray or None
            log P(l^-, .) of the parent; None for the empty prefix.
        k : int
            The child's last label.
        log_g : float
            log g(k | l^-).

        Returns
        -------
        numpy.ndarray
            log P(l, .), length T.
        """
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
        """Evaluate every child l = parent's prefix + k, k in ``children``.

        Parameters
        ----------
        parent : numpy.ndarray or None
            log P(l^-, .) of the parent; None for the empty prefix.
        children : numpy.ndarray
            The children's last labels.
        log_g : numpy.ndarray
            log g(k | l^-) of each child.

        Returns
        -------
        bounds : numpy.ndarray
            log Pre(l) of each child.
        finals : numpy.ndarray
            log P(l, T-1) of each child.
        rows : list of numpy.ndarray
            log P(l, .) of each child.
        """
        bounds = self.prefix_probabilities(parent, children, log_g)
        rows = [
            self.parsing_probabilities(parent, k, g)
            if bound > -np.inf
            else np.full(self.count, -np.inf)  # Pre(l) = sum_t b_t = 0: every P(l, t) is 0
            for k, g, bound in zip(children.tolist(), log_g, bounds, strict=True)
        ]
        return bounds, np.array([row[-1] for row in rows]), rows

    def prefix_probabilities(self, parent: np.ndarray | None, children, log_g) -> np.ndarray:
        """Compute log Pre(l) of every child l = parent + k, as one matrix-vector product over t.

        Parameters
        ----------
        parent : numpy.ndarray or None
            log P(l^-, .) of the parent; None for the empty prefix.
        children : numpy.ndarray
            The children's last labels.
        log_g : numpy.ndarray
            log g(k | l^-) of each child.

        Returns
        -------
        numpy.ndarray
            log Pre(l) of each child.
        """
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
        """Segment the frames into the labels of ``sentence`` by Viterbi.

        Memory is n length-T arrays, never K x T x T.

        Parameters
        ----------
        sentence : tuple of int
            The labels, as terminal indices.
        terminals : sequence of str
            The grammar's terminals, to name the labels.

        Returns
        -------
        list of list
            ``[label, start, end]`` per label, with frames ``start .. end-1``.
        """
        backtrack = []
        previous = np.empty(0)  # read only from the second label on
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
            first = int(np.argmax(values[:end])) if kind == "offset" else int(values[end - 1])
            segments.append([terminals[sentence[position]], first, end])
            end = first
        return segments[::-1]
