"""`howwhy bottle analyze`: the trust study's statistics from participant responses."""

from __future__ import annotations

from pathlib import Path

from howwhy.studies.cli import (
    UsageError,
    add_run_options,
    integer,
    print_json,
    run_options,
    run_study_command,
)
from howwhy.studies.cli.bottle_arguments import MAX_SYNTHETIC


def configure(parser):
    # without --out (or --resume) nothing is written
    add_run_options(
        parser, out_help="run folder to write the tables and figure 2.15 into (default: none)"
    )
    parser.add_argument(
        "responses",
        nargs="?",
        type=Path,
        help="participant-response CSV"
        " (format: README, or `pydoc howwhy.studies.bottle.trust_responses`)",
    )
    parser.add_argument("--json", action="store_true", help="print the analysis as JSON")
    parser.add_argument(
        "--synthetic",
        type=integer(
            2,
            MAX_SYNTHETIC,
            why="participants per group; each takes ~45 KB and ~1.5 ms, 10,000 ~0.5 GB",
        ),
        metavar="N",
        help="instead of a CSV, analyse N synthetic participants per group (2-"
        f"{MAX_SYNTHETIC:,}; labelled synthetic; drawn from --seed)",
    )
    parser.add_argument(
        "--questions",
        type=Path,
        metavar="CSV",
        help="the stimuli's prediction/questions.csv: check every row's question and "
        "correct_action against the clips shown (with --synthetic: answer these questions)",
    )


def run(args) -> int:
    """With --out (or --resume): the study ``trust-analysis`` (a CSV) or
    ``trust-study-synthetic`` (--synthetic N), files in RUN/<study>/; without: print only."""
    # the trust study's modules (scipy.stats): 0.5 s; `howwhy --help` imports this module
    from howwhy.studies.bottle import trust_responses, trust_study
    from howwhy.studies.bottle.trust_analysis import analyze, headline
    from howwhy.studies.run.registry import all_studies

    if (args.responses is None) == (args.synthetic is None):
        raise UsageError("give a responses CSV or --synthetic N (one of them)")
    try:  # check the files before any run folder is made
        answers = trust_responses.load_answers(args.questions) if args.questions else None
        if args.responses is not None:
            responses = trust_responses.load_responses(args.responses, answers)
    except trust_responses.ResponseFormatError as error:
        raise UsageError(str(error)) from None
    if args.out is None and args.resume is None:
        if args.synthetic is not None:
            seed = trust_study.participants_seed(args.seed)
            _, responses = trust_study.synthetic_responses(seed, args.synthetic, answers)
        analysis = analyze(responses)
    else:
        if args.synthetic is not None:
            study = all_studies()[trust_study.SYNTHETIC_STUDY]
            study_options = {"synthetic": args.synthetic}
        else:
            study = trust_study.TRUST_ANALYSIS
            study_options = {"responses": str(args.responses)}
        if args.questions:
            study_options["questions"] = str(args.questions)
        options = run_options(args, study_options, prefix="trust-")
        run_study_command(options, [study], quiet=args.quiet, progress=args.progress)
        folder = options.out / study.name
        analysis = trust_study.read_analysis(folder)
    if args.json:
        print_json(analysis, indent=2)
    else:
        print(headline(analysis))
        if args.out or args.resume:
            print(f"tables and figure 2.15 in {folder}")
    return 0
