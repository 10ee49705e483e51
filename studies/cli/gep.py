"""`howwhy gep`: the generalized Earley parser on a per-frame label probability matrix."""

from __future__ import annotations

import csv
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from howwhy.studies.cli import UsageError, integer, print_json
from howwhy.studies.cli.grammar import (
    add_progress_options,
    check_output,
    delayed_progress,
    load_grammar,
    save_figure,
)

if TYPE_CHECKING:  # numpy is imported where a matrix is read: `howwhy --help` loads this module
    import numpy as np

HELP = "generalized Earley parser: parse a grammar against per-frame label probabilities"
DESCRIPTION = (
    HELP + "\n\nsubcommands:"
    "\n  parse  best label sentence, prefix and parsing probabilities, segmentation (figure 2.8)"
    "\n\nP.csv has a header row naming every terminal of the grammar (--missing zero: an absent"
    "\nterminal has probability 0) and one row of probabilities per frame; blank lines are"
    "\nskipped. Every row must be non-negative and sum to 1: a row within 0.001 of 1 (a softmax"
    "\nprinted to 4 decimals) is rescaled to sum to 1, with a note on stderr; a larger deviation"
    "\nis an error unless --renormalize. Grammar files: see `howwhy grammar --help`."
)
# Each evaluated prefix keeps its Earley chart and one float per frame: about 4 KB at 100
# frames, and some 1.4 ms (measured on the bottle-sized grammars), so 1e6 is hours and GBs.
MAX_PREFIXES = integer(
    1, 1_000_000, why="each evaluated prefix keeps its Earley chart and one float per frame"
)


def configure(parser):
    commands = parser.add_subparsers(dest="gep_command", required=True, metavar="SUBCOMMAND")
    parse = commands.add_parser(
        "parse",
        help="parse a T x K probability matrix (CSV) with a grammar",
        description="Best-first search over the grammar prefix tree (Qi et al. 2018; "
        "dissertation section 2.2.3). Prints the best sentence, its probability, every "
        "evaluated prefix's prefix and parsing probabilities, and the segmentation "
        "[label, first frame, one past the last frame]. A row of P.csv within 0.001 of 1 and "
        "grammar alternatives within 0.01 of 1 are rescaled to sum to 1 (one note on stderr); "
        "larger deviations are errors unless --renormalize.",
    )
    parse.add_argument(
        "--grammar",
        type=Path,
        metavar="G.pcfg",
        help="grammar file (default: the shipped OpenBottle grammar)",
    )
    parse.add_argument(
        "--probs",
        type=Path,
        required=True,
        metavar="P.csv",
        help="header naming every terminal of the grammar, one row per frame (blank lines "
        "are skipped)",
    )
    parse.add_argument(
        "--json",
        action="store_true",
        help="print JSON (with frames_per_second: frames / seconds the parse took)",
    )
    parse.add_argument(
        "--frames",
        action="store_true",
        help="with --json: also the per-frame table parsing_probability (T values for every "
        "evaluated prefix; by default left out, as it dominates the output of long matrices)",
    )
    parse.add_argument(
        "--complete",
        action="store_true",
        help="frames hold whole sentences (default: a prefix may win)",
    )
    parse.add_argument(
        "--exhaustive",
        action="store_true",
        help="evaluate every grammatical prefix, not just best-first",
    )
    parse.add_argument(
        "--max-prefixes",
        type=MAX_PREFIXES,
        default=10_000,
        metavar="N",
        help="stop after evaluating N prefixes (default 10000, at most 1000000)",
    )
    parse.add_argument(
        "--tree-png",
        type=Path,
        metavar="PNG",
        help="draw the evaluated prefix tree (figure 2.8C); missing folders are created",
    )
    parse.add_argument(
        "--missing",
        choices=("error", "zero"),
        default="error",
        help="a grammar terminal that P.csv has no column for: an error (default), or "
        "probability 0 in every frame",
    )
    parse.add_argument(
        "--renormalize",
        action="store_true",
        help="rescale rows of P.csv and alternatives of the grammar file that do not sum to 1, "
        "whatever the deviation (default: only within the rounding tolerance)",
    )
    add_progress_options(parse, "prefixes evaluated (of at most --max-prefixes)")


def read_probability_csv(path: Path) -> tuple[list[str], np.ndarray, list[int]]:
    """Header of labels, the T x K matrix and each row's file line; errors name the file line.

    Blank lines (before the header too) are skipped.  The rows are parsed in one call to
    numpy's C reader; only a file it refuses is read again line by line, to name the line.
    """
    import numpy as np  # some 0.1-0.2 s, which `howwhy --help` need not pay

    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as error:
        raise UsageError(f"--probs {path}: cannot read ({error.strerror})") from None
    except UnicodeDecodeError as error:
        raise UsageError(f"--probs {path}: not a readable CSV file ({error})") from None
    # str.splitlines also breaks at form feeds and the like, which the csv module does not
    physical = text.split("\n")
    kept = [n for n, line in enumerate(physical) if line.replace(",", "").strip()]
    if not kept:
        raise UsageError(f"--probs {path}: empty file (expected a header of terminal names)")
    try:
        labels = [name.strip() for name in next(csv.reader([physical[kept[0]]]))]
    except csv.Error as error:
        raise UsageError(f"--probs {path}: not a readable CSV file ({error})") from None
    rows = [physical[n] for n in kept[1:]]
    lines = [n + 1 for n in kept[1:]]
    if not rows:
        raise UsageError(f"--probs {path}: no frames after the header")
    commas = len(labels) - 1
    for line, row in zip(lines, rows, strict=True):
        if row.count(",") != commas and '"' not in row:
            raise UsageError(
                f"--probs {path}:{line}: {row.count(',') + 1} values, header has "
                f"{len(labels)} columns"
            )
    try:
        matrix = np.loadtxt(rows, delimiter=",", dtype=float, ndmin=2)
    except ValueError:
        matrix = _read_rows_one_by_one(path, labels, rows, lines)
    if matrix.shape != (len(rows), len(labels)):
        matrix = _read_rows_one_by_one(path, labels, rows, lines)
    return labels, matrix, lines


def _read_rows_one_by_one(path: Path, labels, rows: list[str], lines: list[int]) -> np.ndarray:
    """The csv module's reading of rows numpy refused (quoted cells): the error names the line."""
    import numpy as np  # as in read_probability_csv

    matrix = []
    try:
        for line, row in zip(lines, csv.reader(rows), strict=True):
            if len(row) != len(labels):
                raise UsageError(
                    f"--probs {path}:{line}: {len(row)} values, header has {len(labels)} columns"
                )
            try:
                matrix.append([float(cell) for cell in row])
            except ValueError:
                raise UsageError(f"--probs {path}:{line}: non-numeric value in {row}") from None
    except csv.Error as error:
        raise UsageError(f"--probs {path}: not a readable CSV file ({error})") from None
    return np.array(matrix, dtype=float).reshape(len(rows), len(labels))


def line_ranges(lines: list[int]) -> str:
    """``[2, 3, 4, 7]`` -> ``"lines 2-4, 7"``."""
    runs: list[list[int]] = []
    for line in lines:
        if runs and line == runs[-1][1] + 1:
            runs[-1][1] = line
        else:
            runs.append([line, line])
    shown = [f"{a}-{b}" if b > a else f"{a}" for a, b in runs[:10]]
    more = f", and {len(runs) - 10} more" if len(runs) > 10 else ""
    return f"line{'s' if len(lines) > 1 else ''} {', '.join(shown)}{more}"


def _parse(args) -> int:
    # the checks (numpy): 0.15 s, which `howwhy --help` (it imports this module) need not pay;
    # a malformed matrix is refused before the parser's compiled kernels load (numba's
    # start-up, some 1 s)
    from howwhy.inference.gep_validation import (
        ROW_TOLERANCE,
        MissingTerminalsError,
        ProbabilityMatrixError,
        RowSumError,
        validate_probabilities,
    )

    if args.frames and not args.json:
        raise UsageError("--frames: the per-frame table is part of the JSON output: add --json")
    check_output(args.tree_png, "--tree-png")
    grammar = load_grammar(args.grammar, args.renormalize, command="gep")
    labels, matrix, lines = read_probability_csv(args.probs)
    checks = {
        "source": str(args.probs),
        "renormalize": args.renormalize,
        "missing": args.missing,
        "row_lines": lines,
    }
    try:
        validate_probabilities(matrix, labels, grammar, **checks)
    except RowSumError as error:
        raise UsageError(
            f"--probs {error.detail} (tolerance {error.tolerance:g}; --renormalize rescales them)"
        ) from None
    except MissingTerminalsError as error:
        raise UsageError(
            f"--probs {error.detail}; --missing zero gives them probability 0"
        ) from None
    except ProbabilityMatrixError as error:
        raise UsageError(f"--probs {error}") from None
    from howwhy.inference.gep import GeneralizedEarleyParser

    description = f"gep parse: prefixes evaluated, {len(matrix)} frames"
    gep = GeneralizedEarleyParser(grammar)
    with delayed_progress(args, description, args.max_prefixes) as update:
        started = time.perf_counter()
        # the parse checks the matrix again (a few ms at 100,000 frames) and rescales the
        # same rows, which its result lists
        result = gep.parse(
            matrix,
            labels,
            complete=args.complete,
            exhaustive=args.exhaustive,
            max_prefixes=args.max_prefixes,
            progress=update,
            **checks,
        )
        seconds = time.perf_counter() - started
    if result.renormalized_rows:
        rows = result.renormalized_rows
        sums = [math.fsum(matrix[r]) for r in rows]
        within = all(abs(total - 1) <= ROW_TOLERANCE + 1e-12 for total in sums)
        why = f"whose sums were within {ROW_TOLERANCE:g} of 1" if within else "with --renormalize"
        count = f"{len(rows)} row{'s' if len(rows) != 1 else ''}"
        print(
            f"howwhy gep: note: renormalised {count} of {args.probs} {why} "
            f"({line_ranges([lines[r] for r in rows])})",
            file=sys.stderr,
        )
    if not result.exhausted:
        print(
            f"howwhy gep: warning: stopped after {args.max_prefixes} prefixes; the best "
            "sentence is the best found so far",
            file=sys.stderr,
        )
    if args.tree_png:
        save_figure(result.prefix_tree().figure(highlight=result.best), args.tree_png, "--tree-png")
        print(f"wrote {args.tree_png}", file=sys.stderr)
    frames_per_second = result.frames / seconds if seconds > 0 else None
    if args.json:
        payload = result.to_json(frames=args.frames)
        print_json({**payload, "frames_per_second": frames_per_second})
        return 0
    print(
        f"best: {' '.join(result.best) or '(none)'}  probability {result.probability:.6g}"
        f"  (log {result.log_probability:.6g}; {result.frames} frames"
        f"{f', {frames_per_second:,.0f} frames/s' if frames_per_second else ''})"
    )
    for label, start, end in result.segmentation:
        print(f"  frames {start:>6d}-{end - 1:<6d} {label}")
    print(f"{len(result.prefix_probability)} prefixes evaluated:")
    for prefix, log_p in sorted(result.log_prefix_probability.items(), key=lambda kv: -kv[1]):
        final = result.log_parsing_probability[prefix][-1]
        print(
            f"  {prefix or 'ε':50s} prefix {math.exp(log_p):.3e}  parsing(T-1) "
            f"{math.exp(final):.3e}"
        )
    return 0


def run(args) -> int:
    return {"parse": _parse}[args.gep_command](args)
