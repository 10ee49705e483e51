"""`howwhy gep`: the generalized Earley parser on a per-frame label probability matrix."""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

from howwhy.studies.cli import UsageError

HELP = "generalized Earley parser: parse a grammar against per-frame label probabilities"
DESCRIPTION = (
    HELP + "\n\nsubcommands:"
    "\n  parse  best label sentence, prefix and parsing probabilities, segmentation (figure 2.8)"
    "\n\nP.csv has a header row of terminal names and one row of probabilities per frame; every"
    "\nrow must be non-negative and sum to 1 (within 1e-6)."
)


def configure(parser):
    commands = parser.add_subparsers(dest="gep_command", required=True, metavar="SUBCOMMAND")
    parse = commands.add_parser(
        "parse",
        help="parse a T x K probability matrix (CSV) with a grammar",
        description="Best-first search over the grammar prefix tree (Qi et al. 2018; "
        "dissertation section 2.2.3). Prints the best sentence, its probability, every "
        "evaluated prefix's prefix and parsing probabilities, and the segmentation "
        "[label, first frame, one past the last frame].",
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
        help="header of terminal names, one row per frame",
    )
    parse.add_argument("--json", action="store_true", help="print JSON")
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
        type=int,
        default=10_000,
        metavar="N",
        help="stop after evaluating N prefixes (default 10000)",
    )
    parse.add_argument(
        "--tree-png", type=Path, metavar="PNG", help="draw the evaluated prefix tree (figure 2.8C)"
    )


def read_probability_csv(path: Path) -> tuple[list[str], list[list[float]]]:
    """Header of labels and rows of floats; errors name the file line."""
    try:
        handle = path.open(newline="", encoding="utf-8-sig")
    except OSError as error:
        raise UsageError(f"--probs {path}: cannot read ({error.strerror})") from None
    with handle:
        try:
            rows = list(csv.reader(handle))
        except (UnicodeDecodeError, csv.Error) as error:
            raise UsageError(f"--probs {path}: not a readable CSV file ({error})") from None
    if not rows:
        raise UsageError(f"--probs {path}: empty file (expected a header of terminal names)")
    labels = [name.strip() for name in rows[0]]
    matrix = []
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != len(labels):
            raise UsageError(
                f"--probs {path}:{line}: {len(row)} values, header has {len(labels)} columns"
            )
        try:
            matrix.append([float(cell) for cell in row])
        except ValueError:
            raise UsageError(f"--probs {path}:{line}: non-numeric value in {row}") from None
    if not matrix:
        raise UsageError(f"--probs {path}: no frames after the header")
    return labels, matrix


def _parse(args) -> int:
    from howwhy.inference.gep import GeneralizedEarleyParser, ProbabilityMatrixError
    from howwhy.studies.cli.grammar import load_grammar, save_figure

    if args.max_prefixes < 1:
        raise UsageError(f"--max-prefixes must be at least 1, got {args.max_prefixes}")
    grammar = load_grammar(args.grammar)
    labels, matrix = read_probability_csv(args.probs)
    try:
        result = GeneralizedEarleyParser(grammar).parse(
            matrix,
            labels,
            complete=args.complete,
            exhaustive=args.exhaustive,
            max_prefixes=args.max_prefixes,
            source=str(args.probs),
        )
    except ProbabilityMatrixError as error:
        where = " (row 0 is file line 2)" if ": row " in str(error) else ""
        raise UsageError(f"--probs {error}{where}") from None
    if not result.exhausted:
        print(
            f"howwhy gep: warning: stopped after {args.max_prefixes} prefixes; the best "
            "sentence is the best found so far",
            file=sys.stderr,
        )
    if args.tree_png:
        save_figure(result.prefix_tree().figure(highlight=result.best), args.tree_png)
    if args.json:
        print(json.dumps(result.to_json()))
        return 0
    print(
        f"best: {' '.join(result.best) or '(none)'}  probability {result.probability:.6g}"
        f"  (log {result.log_probability:.6g}; {result.frames} frames)"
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
