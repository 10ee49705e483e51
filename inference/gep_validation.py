"""Checks of a GEP input: a T x K matrix of per-frame label probabilities and its column labels.

numpy only (no numba, no scipy): a command line can refuse a malformed matrix before it loads
the parser's compiled kernels.  ``validate_probabilities`` is what
``howwhy.inference.gep.GeneralizedEarleyParser.parse`` runs first.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from howwhy.models.grammar import Grammar

ROW_TOLERANCE = 1e-3  # rows within it of 1 (a softmax printed to 4 decimals) are rescaled
EXACT_ROW = 1e-6  # a row this close to 1 is used as it is and not reported
MISSING = ("error", "zero")


class ProbabilityMatrixError(ValueError):
    """A malformed probability matrix; the message names the row or column.

    ``detail`` is the message without a closing remedy that names a parameter of
    ``validate_probabilities`` (empty when there is none), so that a command line can name
    its own option instead.

    Parameters
    ----------
    message : str
        The full message.
    detail : str
        The message without its remedy; empty: the same as ``message``.
    """

    def __init__(self, message: str, detail: str = ""):
        super().__init__(message)
        self.detail = detail or message


class RowSumError(ProbabilityMatrixError):
    """A row does not sum to 1 within the tolerance (``renormalize=True`` rescales it).

    Parameters
    ----------
    detail : str
        What is wrong, naming the row and its sum.
    tolerance : float
        The tolerance the sum was checked against.
    """

    def __init__(self, detail: str, tolerance: float):
        super().__init__(
            f"{detail} (tolerance {tolerance:g}; renormalize=True rescales them)", detail
        )
        self.tolerance = tolerance


class MissingTerminalsError(ProbabilityMatrixError):
    """No column for some terminals of the grammar (``missing="zero"`` gives them 0).

    Parameters
    ----------
    detail : str
        What is wrong, naming the terminals.
    terminals : tuple of str
        The terminals without a column.
    """

    def __init__(self, detail: str, terminals: tuple[str, ...]):
        super().__init__(f"{detail} (missing='zero' gives them probability 0)", detail)
        self.terminals = terminals


class CheckedProbabilities(NamedTuple):
    """The outcome of ``validate_probabilities``.

    Attributes
    ----------
    matrix : numpy.ndarray
        float64, rows rescaled where reported in ``renormalized``.
    labels : tuple of str
        The column labels.
    renormalized : tuple of int
        The rows that were rescaled to sum to 1.
    """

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

    Parameters
    ----------
    probs : array_like
        The T x K matrix y of per-frame label probabilities.
    labels : sequence of str or None
        The label of each column; None: the grammar's terminals, in order.
    grammar : Grammar
        The grammar whose terminals the labels must be.
    source : str
        Where the matrix came from, for the messages.
    tolerance : float
        How far from 1 a row may sum and still be rescaled, in [0, 1).
    renormalize : bool
        Rescale any row with a positive sum.
    missing : {"error", "zero"}
        What a terminal without a column is: an error, or probability 0 in every frame.
    row_lines : sequence of int, optional
        The file line of each row.

    Returns
    -------
    CheckedProbabilities
        The matrix (the input array itself, not a copy, when it is a float64 array that
        needs no rescaling: treat it as read-only), its labels and the rows rescaled.

    Raises
    ------
    ProbabilityMatrixError
        Naming the row or column, when the matrix is malformed (``RowSumError``: a row's
        sum outside the tolerance; ``MissingTerminalsError``: terminals without a column).
    ValueError
        When ``tolerance``, ``missing`` or ``row_lines`` is invalid.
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
    bad = np.flatnonzero(~((matrix >= 0) & (matrix < np.inf)).all(axis=1))  # nan fails both
    if len(bad):
        row = int(bad[0])
        raise ProbabilityMatrixError(
            f"{where(row)} has a negative or non-finite value: {matrix[row].tolist()}"
        )
    sums = _row_sums(matrix)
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


def _row_sums(matrix: np.ndarray) -> np.ndarray:
    """Sum each row, its values added left to right (one vectorised pass per column).

    That is the order of a plain loop, so that a rescaled row is the same to the last bit
    whatever the matrix's size (numpy's pairwise ``sum`` groups the terms differently).
    """
    sums = matrix[:, 0].copy()
    for column in range(1, matrix.shape[1]):
        sums += matrix[:, column]
    return sums
