"""The generalized Earley parser's compiled (numba) kernels: figure 2.8B's recursions per frame.

``linear_kernel`` evaluates every child of one prefix in scaled linear space (blocks of
LINEAR_BLOCK frames sharing a power-of-two exponent: three products and two sums a frame, no
exp or log); ``expand_kernel`` is its exact log-space fallback for rows too sharp for the
blocks; ``viterbi_kernel`` is one label of the best sentence's segmentation.  The driver
that calls them is ``howwhy.inference.gep.GeneralizedEarleyParser``.  Importing this
module imports numba (some 0.4 s) and the first call loads the cached machine code (0.5 s
more, numba's own start-up): nothing else in the parser's package needs it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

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
def expand_kernel(parent, log_y, children, log_g, parsing, bounds):  # pragma: no cover
    """Compute log P(l, t) and log Pre(l) of every child l = parent + children[i] exactly.

    Figure 2.8B's recursion in log space, with log grammar transition log_g[i]: the fallback
    of ``linear_kernel`` for rows too sharp for its blocks.

    x_t = log g + log y[t, k] + log P(l^-, t-1),  log P(l, t) = logaddexp(log P(l, t-1) +
    log y[t, k], x_t),  log Pre(l) = logsumexp_{t >= 1} x_t.

    An empty ``parent`` is the empty prefix: P(l, t) = g y[0..t, k] and Pre(l) = g y[0, k].

    Parameters
    ----------
    parent : numpy.ndarray
        log P(l^-, .) of the parent, length T; empty for the empty prefix.
    log_y : numpy.ndarray
        log y by label, shape (K, T).
    children : numpy.ndarray
        The children's last labels k, int64.
    log_g : numpy.ndarray
        log g(k | l^-) of each child.
    parsing : numpy.ndarray
        Output: log P(l, t) of child i in row i, shape (n, T).
    bounds : numpy.ndarray
        Output: log Pre(l) of each child.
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
LINEAR_BLOCK = 32
# A mantissa below this (in units of its block's exponent, where the largest lies in
# [2^-30, 2^30]) may turn subnormal and lose digits: the child is recomputed in log space.
_TINY_MANTISSA = 1e-290
_LOG2_TINY = math.log2(_TINY_MANTISSA) + 1.0  # bound, log2, on a block sum below _TINY_MANTISSA
_DOUBT_MARGIN = 40.0  # nats: such a block is negligible in Pre(l) if Pre exceeds it by e^40
LN2 = math.log(2.0)


# Powers of two 2^-1074 .. 2^1023: x * _POW2[k + 1074] is x * 2^k exactly (one rounding only
# where the result is subnormal), without a call to ldexp.
_POW2 = np.ldexp(1.0, np.arange(-1074, 1024))
# A block's mantissas are rescaled by a power of two only when its largest leaves this range:
# within it no product or sum of the kernel can overflow or lose digits (see linear_kernel).
_RESCALE_ABOVE = 2.0**30
_RESCALE_BELOW = 2.0**-30


@numba.njit(inline="always")
def _times_pow2(x: float, k: float) -> float:
    """Return x * 2^k for an integer-valued k <= 1023 (0 below 2^-1074: negligible where used)."""
    if k < -1074.0:
        return 0.0
    return x * _POW2[int(k) + 1074]


@numba.njit(cache=True, nogil=True)
def linear_kernel(  # pragma: no cover
    parent_m, parent_e, y, children, g, out_m, out_e, bounds, finals, failed
):
    """Run the recursion of figure 2.8B in scaled linear space for every child of one prefix.

    P(l, t) = y[t, k] (P(l, t-1) + g(k | l^-) P(l^-, t-1)),  Pre(l) = sum_{t>=1} g y[t, k]
    P(l^-, t-1),  P(l, 0) = g y[0, k] and Pre(l) = g y[0, k] for the empty parent.

    Rows are ``_LinearRow`` (mantissas ``out_m[i]``, block exponents ``out_e[i]``);
    ``parent_m`` / ``parent_e`` are the parent's (empty for the empty prefix).  A block's
    exponent is the largest of the carried value's and the parent's two blocks' (frame t reads
    parent frame t-1), so every factor is at most 1 and, with every stored mantissa below
    2^30, no value exceeds 2^36; a block whose largest mantissa leaves [2^-30, 2^30] is
    rescaled by a power of two.  All scalings are exact (powers of two); a frame costs three
    products and two sums, with no exp or log.  ``bounds`` gets log Pre(l), ``finals``
    log P(l, T-1); ``failed[i]`` is set when a nonzero value fell below _TINY_MANTISSA of its
    block (or underflowed to 0), where float64 could lose digits: the caller redoes that child
    in log space.

    Parameters
    ----------
    parent_m : numpy.ndarray
        The parent's mantissas, length T; empty for the empty prefix.
    parent_e : numpy.ndarray
        The parent's block exponents; empty for the empty prefix.
    y : numpy.ndarray
        y by label, shape (K, T).
    children : numpy.ndarray
        The children's last labels k, int64.
    g : numpy.ndarray
        g(k | l^-) of each child.
    out_m : numpy.ndarray
        Output: the children's mantissas, shape (n, T).
    out_e : numpy.ndarray
        Output: their block exponents, shape (n, blocks).
    bounds : numpy.ndarray
        Output: log Pre(l) of each child.
    finals : numpy.ndarray
        Output: log P(l, T-1) of each child.
    failed : numpy.ndarray
        Output, bool: the children to redo in log space.
    """
    frames = y.shape[1]
    blocks = out_e.shape[1]
    size = LINEAR_BLOCK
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
            total = math.log(pre_m) + pre_e * LN2 if pre_m > 0.0 else -math.inf
            if doubt > -math.inf and doubt * LN2 > total - _DOUBT_MARGIN:
                ok = False
            bounds[i] = total
        finals[i] = math.log(h) + ec * LN2 if h > 0.0 else -math.inf
        failed[i] = not ok


@numba.njit(cache=True, nogil=True)
def viterbi_kernel(y, previous, start_here, best, start):  # pragma: no cover
    """Run one label of the Viterbi segmentation (a label without zero probabilities).

    best[t] = A_t + max_{s<=t} (log b_s - A_s), A the cumulative log y, log b_s the segment
    starting at s (``start_here``: only s = 0, as the first label; else log y[s] + previous[s-1]);
    start[t] the first s that attains the max (numpy's argmax, the reference's tie rule).  log y
    and A are made here frame by frame, the same float64 operations as ``np.log`` and
    ``np.cumsum`` (bit for bit), so ties resolve as in the reference.

    Parameters
    ----------
    y : numpy.ndarray
        The label's probabilities, length T.
    previous : numpy.ndarray
        The previous label's ``best`` row; ignored for the first label.
    start_here : bool
        This is the first label (its segment starts at frame 0).
    best : numpy.ndarray
        Output: the best log probability of a segmentation ending at each frame.
    start : numpy.ndarray
        Output, int32: the segment's first frame s attaining ``best[t]``.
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
