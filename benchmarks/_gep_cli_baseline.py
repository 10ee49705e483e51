"""The baseline of ``python benchmarks/gep.py cli``: `howwhy gep parse --json` as it was.

``python benchmarks/_gep_cli_baseline.py P.csv`` runs the command (its argument parsing
included) with its former code path in place of today's: the csv module's reader building
lists of floats, the parser imported up front, the row-sum check compiled with numba (whose
start-up also imports scipy.linalg), and the JSON with every per-frame table (the parse's
own check, numpy now, runs too: some 10 ms at 100,000 frames).  Kept only to time against;
it prints what the command printed.
"""

from __future__ import annotations

import csv
import math
import sys

import harness  # noqa: F401  (puts the checkout on sys.path)
import numba
import numpy as np

from howwhy.inference.gep import GeneralizedEarleyParser
from howwhy.models.grammar import load_bottle_grammar
from howwhy.studies.cli import gep, print_json
from howwhy.studies.cli.main import main


@numba.njit(cache=True, nogil=True)
def row_sums(matrix, sums) -> int:  # pragma: no cover
    """The former check: each row's sum and the first row with a bad value, or -1."""
    bad = -1
    for r in range(matrix.shape[0]):
        total = 0.0
        for c in range(matrix.shape[1]):
            value = matrix[r, c]
            if bad < 0 and not (0.0 <= value < math.inf):
                bad = r
            total += value
        sums[r] = total
    return bad


def read_rows(path) -> tuple[list[str], list[list[float]], list[int]]:
    """The former reader: one csv row at a time, a Python float per cell."""
    labels = None
    matrix, lines = [], []
    with path.open(newline="", encoding="utf-8-sig") as handle:
        reader = csv.reader(handle)
        for row in reader:
            if not row or all(not cell.strip() for cell in row):
                continue
            if labels is None:
                labels = [name.strip() for name in row]
                continue
            matrix.append([float(cell) for cell in row])
            lines.append(reader.line_num)
    assert labels is not None
    return labels, matrix, lines


def former_parse(args) -> int:
    """What `howwhy gep parse --json` ran before, on the shipped grammar."""
    labels, matrix, lines = read_rows(args.probs)
    checked = np.asarray(matrix, dtype=float)
    if row_sums(checked, np.empty(len(checked))) >= 0:
        return 2
    try:
        result = GeneralizedEarleyParser(load_bottle_grammar()).parse(
            matrix, labels, source=str(args.probs), row_lines=lines
        )
    except ValueError:
        return 2
    print_json({**result.to_json(), "frames_per_second": None})
    return 0


if __name__ == "__main__":
    gep._parse = former_parse  # the command's own start-up, its former work
    sys.exit(main(["gep", "parse", "--probs", sys.argv[1], "--json"]))
