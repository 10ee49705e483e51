"""`howwhy grammar`: induce a T-AOG from a corpus, query prefix probabilities, render grammars."""

from __future__ import annotations

import math
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from howwhy.studies.cli import UsageError, integer, print_json, real
from howwhy.studies.run.atomic import write_figure, write_text

HELP = "And-Or grammars: induce from a corpus, prefix probabilities, render"
DESCRIPTION = (
    HELP + "\n\nsubcommands:"
    "\n  induce  greedy And-Or fragment pursuit (eq. 2.4) from one sentence per line"
    "\n  prefix  Earley-Stolcke prefix / sentence probability and next-symbol law of a prefix"
    "\n  render  draw a grammar as an And-Or graph PNG (figure 2.6)"
    "\n\nGrammars use NLTK's PCFG text format; without --grammar the shipped OpenBottle grammar"
    "\n(induced from the 65 real demonstrations) is used. Terminals must not contain whitespace."
    "\nA nonterminal whose alternatives sum to within 0.01 of 1 (NLTK's own tolerance, which"
    "\ncovers rounded probabilities) is rescaled to sum to 1, with a note on stderr; a larger"
    "\ndeviation is an error unless --renormalize."
)


# A parse or an induction that ends within this many seconds draws no bar at all.
PROGRESS_AFTER_S = 3.0


def add_progress_options(parser, what: str) -> None:
    """--quiet / --progress, as on every command with progress bars (studies/run/driver.py)."""
    parser.add_argument("--quiet", action="store_true", help="no progress")
    parser.add_argument(
        "--progress",
        action="store_true",
        help=f"a bar of {what} on stderr once the work has run {PROGRESS_AFTER_S:g} s, even when "
        "stderr is not a terminal (default: a bar at a terminal, else plain lines; --quiet "
        "wins)",
    )


@contextmanager
def delayed_progress(args, description: str, total: int | None):
    """``update(completed, **fields)``: progress on stderr that appears only once the work has
    run PROGRESS_AFTER_S seconds (short runs print nothing), as
    :func:`howwhy.studies.run.driver.progress_display` shows it; an interrupted one says so."""
    # the run driver (numpy, rich): 0.17 s; `howwhy --help` imports this module
    from howwhy.studies.run.driver import progress_display

    if args.quiet:
        yield lambda completed, **fields: None
        return
    progress = progress_display(args.quiet, args.progress)
    started = time.monotonic()
    task = None

    def update(completed: int, **fields) -> None:
        nonlocal task
        if task is None:
            if time.monotonic() - started < PROGRESS_AFTER_S:
                return
            progress.start()
            task = progress.add_task(description, total=total)
        progress.update(task, completed=completed, **fields)

    try:
        yield update
    except BaseException:
        if task is not None:
            progress.update(task, description=f"{description} (interrupted)")
        raise
    finally:
        if task is not None:
            progress.stop()


def add_renormalize_option(parser, what: str = "grammar file") -> None:
    parser.add_argument(
        "--renormalize",
        action="store_true",
        help=f"rescale probabilities of the {what} that do not sum to 1 whatever the deviation "
        "(default: only within the rounding tolerance; a larger deviation is an error)",
    )


def configure(parser):
    commands = parser.add_subparsers(dest="grammar_command", required=True, metavar="SUBCOMMAND")
    induce = commands.add_parser(
        "induce",
        help="induce a grammar from a corpus (one sentence per line)",
        description="Greedy And-Or fragment pursuit maximising exp(-alpha |G|) prod p(x|G) "
        "(eq. 2.4). Prints |G| and the log posterior before (sentence-list grammar) and after.",
    )
    induce.add_argument(
        "--corpus",
        type=Path,
        required=True,
        metavar="FILE",
        help="one sentence per line, actions separated by spaces",
    )
    induce.add_argument(
        "--alpha",
        type=real(0),
        default=1.0,
        help="size penalty per unit of description length (default 1)",
    )
    induce.add_argument("--out", type=Path, metavar="G.pcfg", help="write the grammar here")
    induce.add_argument("--png", type=Path, metavar="G.png", help="also render it (figure 2.6)")
    induce.add_argument("--json", action="store_true", help="print a JSON summary")
    induce.add_argument(
        "--max-iterations",
        type=integer(0, 100_000),
        default=200,
        metavar="N",
        help="add at most N fragments (one per iteration; default 200): the search then ends "
        "with the best grammar so far and says so (JSON: converged false, stopped "
        '"max_iterations")',
    )
    induce.add_argument(
        "--time-budget",
        type=real(0),
        metavar="SECONDS",
        help="stop adding fragments after this long (default: no limit), abandoning the "
        "fragment search under way; the grammar after the last fragment added is the result, "
        'said so (JSON: stopped "time_budget")',
    )
    add_progress_options(induce, "the current iteration's seed bigrams")
    prefix = commands.add_parser(
        "prefix",
        help="prefix probability, sentence probability and next-symbol distribution",
        description="Earley-Stolcke: p(prefix...|G), p(prefix|G) and p(next|prefix, G) over the "
        "terminals and <end>.",
    )
    prefix.add_argument(
        "--grammar",
        type=Path,
        metavar="G.pcfg",
        help="grammar file (default: the shipped OpenBottle grammar)",
    )
    prefix.add_argument(
        "--sentence",
        required=True,
        metavar="WORDS",
        help='space-separated prefix ("grasp push"; "" for empty)',
    )
    prefix.add_argument("--json", action="store_true", help="print JSON")
    add_renormalize_option(prefix)
    render = commands.add_parser("render", help="draw a grammar as an And-Or graph PNG")
    render.add_argument(
        "--grammar",
        type=Path,
        metavar="G.pcfg",
        help="grammar file (default: the shipped OpenBottle grammar)",
    )
    render.add_argument("--out", type=Path, required=True, metavar="G.png")
    render.add_argument(
        "--highlight", metavar="WORDS", help="draw this sentence's most probable parse graph in red"
    )
    add_renormalize_option(render)


def load_grammar(path: Path | None, renormalize: bool = False, command: str = "grammar"):
    """The grammar in ``path`` (or the shipped bottle grammar); bad files are UsageErrors.

    A grammar whose probabilities were rescaled gets one note on stderr saying which.
    """
    # the grammar model (numpy): 0.14 s; `howwhy --help` imports this module
    from howwhy.models.grammar import (
        SUM_TOLERANCE,
        Grammar,
        GrammarError,
        ProbabilitySumError,
        load_bottle_grammar,
    )

    try:
        grammar = (
            load_bottle_grammar()
            if path is None
            else Grammar.from_file(path, renormalize=renormalize)
        )
    except ProbabilitySumError as error:
        raise UsageError(
            f"--grammar: {error.detail} (tolerance {error.tolerance:g}; --renormalize rescales "
            "them)"
        ) from None
    except GrammarError as error:
        raise UsageError(f"--grammar: {error}") from None
    if grammar.renormalized:
        items = grammar.renormalized
        within = all(abs(total - 1) <= SUM_TOLERANCE + 1e-9 for _, total in items)
        why = (
            f"whose alternatives summed to within {SUM_TOLERANCE:g} of 1"
            if within
            else "with --renormalize"
        )
        listing = ", ".join(f"{name} (sum {total:.6g})" for name, total in items[:8])
        more = f", and {len(items) - 8} more" if len(items) > 8 else ""
        count = f"{len(items)} nonterminal{'s' if len(items) != 1 else ''}"
        print(
            f"howwhy {command}: note: renormalised {count} of {grammar.source} {why}: "
            f"{listing}{more}",
            file=sys.stderr,
        )
    return grammar


def check_output(path: Path | None, flag: str) -> None:
    """Refuse an output path that cannot be written, before any work is done (folders that
    do not exist yet are created when the file is written)."""
    if path is None:
        return
    if path.is_dir():
        raise UsageError(f"{flag} {path}: is a folder (give a file name)")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise UsageError(f"{flag} {path}: {parent} is a file, not a folder")


def save_figure(fig, path: Path, flag: str = "--out") -> None:
    """Write ``fig`` as a PNG (atomically) and close it; an unwritable path is a UsageError."""
    import matplotlib.pyplot as plt  # 0.57 s; `howwhy --help` imports this module

    try:
        write_figure(path, fig)
    except OSError as error:
        raise UsageError(f"{flag} {path}: cannot write ({error.strerror or error})") from None
    finally:
        plt.close(fig)


def write_output(path: Path, text: str, flag: str = "--out") -> None:
    """Write ``text`` (atomically); an unwritable path is a UsageError."""
    try:
        write_text(path, text)
    except OSError as error:
        raise UsageError(f"{flag} {path}: cannot write ({error.strerror or error})") from None


STOP_REASONS = {
    "max_fragments": "--max-iterations reached",
    "time_budget": "--time-budget ran out",
}


def _induce(args) -> int:
    # induction and the OpenBottle reader (numpy, scipy.io): 0.15 s, the figure (pyplot) 0.6 s;
    # `howwhy --help` imports this module
    from howwhy.inference.induction import induce_grammar
    from howwhy.sims.bottle.openbottle import OpenBottleDataError, read_sentences

    check_output(args.out, "--out")
    check_output(args.png, "--png")
    try:
        corpus = read_sentences(args.corpus)
    except OpenBottleDataError as error:
        raise UsageError(f"--corpus: {error}") from None
    if args.time_budget is not None and args.time_budget <= 0:
        raise UsageError(f"--time-budget {args.time_budget:g}: must be more than 0 seconds")
    with delayed_progress(args, "induce: fragment 1, seed bigrams", None) as update:
        result = induce_grammar(
            corpus,
            args.alpha,
            max_fragments=args.max_iterations,
            time_budget=args.time_budget,
            progress=lambda added, done, seeds: update(
                done,
                total=seeds,
                description=f"induce: fragment {added + 1}, seed bigrams",
            ),
            source=str(args.out or "<induced>"),
        )
    stopped = STOP_REASONS.get(result.stopped)
    added = f"{len(result.steps)} fragment{'s' if len(result.steps) != 1 else ''}"
    if stopped:
        print(
            f"howwhy grammar: warning: {stopped} after {added}; the grammar is the best "
            "found so far (the search had not converged)",
            file=sys.stderr,
        )
    summary = result.summary(corpus)
    if args.out:
        write_output(args.out, result.grammar.to_string(), "--out")
    if args.png:
        from howwhy.studies.bottle.grammar_figure import GrammarTooLargeError, grammar_figure

        try:
            fig = grammar_figure(
                result.grammar, title=f"induced from {args.corpus.name} (alpha {args.alpha})"
            )
        except GrammarTooLargeError as error:
            raise UsageError(f"--png {args.png}: {error}; nothing drawn") from None
        save_figure(fig, args.png, "--png")
    if args.json:
        payload = {
            "sentences": len(corpus),
            "alpha": args.alpha,
            "converged": result.converged,
            # the bound that ended the search first, by its option: null when it converged
            "stopped": {"max_fragments": "max_iterations"}.get(result.stopped, result.stopped),
            **summary,
            "steps": [vars(s) for s in result.steps],
        }
        print_json(payload, indent=2)
        return 0
    print(f"corpus: {len(corpus)} sentences ({len(set(corpus))} distinct); alpha {args.alpha:g}")
    for name in ("initial", "induced"):
        row = summary[name]
        label = (
            "before (sentence list)"
            if name == "initial"
            else f"after {len(result.steps)} fragments"
        )
        print(
            f"{label:26s} |G| = {row['size']:g}  log p(X|G) = {row['log_likelihood']:.3f}"
            f"  log posterior = {row['log_posterior']:.3f}"
            f"  ({row['and_nodes']} And-nodes, {row['or_nodes']} Or-nodes)"
        )
    if stopped:
        print(f"not converged: {stopped} after {added} (the best grammar so far)")
    if args.out:
        print(f"grammar written to {args.out}")
    if not args.out and not args.png:
        sys.stdout.write(result.grammar.to_string())
    return 0


def _prefix(args) -> int:
    # the Earley parser (numpy): 0.15 s; `howwhy --help` imports this module
    from howwhy.inference.earley import EarleyParser

    grammar = load_grammar(args.grammar, args.renormalize)
    parser = EarleyParser(grammar)
    words = args.sentence.split()
    try:
        prefix_probability = parser.prefix_probability(words)
    except ValueError as error:
        raise UsageError(f"--sentence: {error}") from None
    sentence_probability = parser.sentence_probability(words)
    # the log values stay finite where the linear ones underflow (long sentences)
    log_prefix = parser.log_prefix_probability(words)
    log_sentence = parser.log_sentence_probability(words)
    law = parser.next_symbol_distribution(words) if log_prefix > -math.inf else None
    if args.json:
        print_json(
            {
                "prefix_probability": prefix_probability,
                "sentence_probability": sentence_probability,
                "log_prefix_probability": log_prefix,
                "log_sentence_probability": log_sentence,
                "next": law,
            }
        )
        return 0
    shown = (
        args.sentence if len(words) <= 12 else " ".join(words[:6]) + f" ... ({len(words)} words)"
    )
    print(
        f"prefix probability   p({shown or 'ε'} ... | G) = {prefix_probability:.6g}"
        f"{_log_note(prefix_probability, log_prefix)}"
    )
    print(
        f"sentence probability p({shown or 'ε'} | G) = {sentence_probability:.6g}"
        f"{_log_note(sentence_probability, log_sentence)}"
    )
    if law is None:
        print("next: undefined (the prefix is ungrammatical)")
    else:
        for name, p in sorted(law.items(), key=lambda kv: -kv[1]):
            if p > 0:
                print(f"  next {name:12s} {p:.6g}")
    return 0


def _log_note(linear: float, log: float) -> str:
    """`` (log -1234.5)`` where the linear value underflowed to 0 but the log is finite."""
    return f"  (log {log:.6g})" if linear == 0.0 and log > -math.inf else ""


def _render(args) -> int:
    # the grammar figure (pyplot): 0.6 s; `howwhy --help` imports this module
    from howwhy.models.grammar import GrammarError
    from howwhy.studies.bottle.grammar_figure import GrammarTooLargeError, grammar_figure

    check_output(args.out, "--out")
    grammar = load_grammar(args.grammar, args.renormalize)
    highlight = args.highlight.split() if args.highlight else None
    try:
        title = str(args.grammar or "OpenBottle grammar")
        fig = grammar_figure(grammar, title=title, highlight=highlight)
    except GrammarTooLargeError as error:
        raise UsageError(f"--grammar {args.grammar}: {error}; nothing drawn") from None
    except GrammarError as error:
        raise UsageError(f"--highlight: {error}") from None
    save_figure(fig, args.out, "--out")
    print(f"wrote {args.out}")
    return 0


def run(args) -> int:
    return {"induce": _induce, "prefix": _prefix, "render": _render}[args.grammar_command](args)
