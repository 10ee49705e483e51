"""`howwhy bottle`: chapter 2's bottle-opening robot, its explanations and the trust study."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from studies.commands import UsageError

HELP = "chapter 2: the pybullet bottle-opening robot, its explanations, the trust study"
DESCRIPTION = HELP + "\n\nEach subcommand has its own --help."


# --- stimuli: familiarisation videos with each group's panel, prediction clips ----------------


def configure_stimuli(parser):
    parser.add_argument("--bottle", default="2", help="bottle to film (1-7; default 2)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder to write")
    parser.add_argument("--seed", type=int, default=0, help="seed of the robot runs (default 0)")
    parser.add_argument(
        "--planner",
        choices=("auto", "symbolic", "haptic", "gep"),
        default="auto",
        help="planner whose executions are filmed; auto (default): gep when a trained haptic "
        "model exists (`howwhy bottle train`), else symbolic",
    )
    parser.add_argument(
        "--format",
        choices=("gif", "frames"),
        default="gif",
        help="animated GIF per video (default) or a folder of PNG frames per video",
    )
    parser.add_argument(
        "--every",
        type=int,
        default=8,
        metavar="N",
        help="keep one video frame per N physics frames (240 Hz; default 8 = 30 fps)",
    )
    parser.add_argument(
        "--max-tries",
        type=int,
        default=40,
        metavar="N",
        help="robot runs to try while looking for one success and one failure (default 40)",
    )


def run_stimuli(args) -> int:
    from studies import stimuli

    if args.every < 1:
        raise UsageError(f"--every must be at least 1, got {args.every}")
    if args.max_tries < 2:
        raise UsageError(f"--max-tries must be at least 2, got {args.max_tries}")
    try:
        written = stimuli.make_stimuli(
            bottle=args.bottle, out=args.out, seed=args.seed, planner=args.planner,
            video_format=args.format, every=args.every, max_tries=args.max_tries,
        )  # fmt: skip
    except stimuli.StimulusError as error:
        raise UsageError(str(error)) from None
    runs = written["executions"]
    print(
        f"stimuli for bottle {args.bottle} ({written['planner']} planner; runs: success seed "
        f"{runs['success']['seed']}, failure seed {runs['failure']['seed']}, prediction seed "
        f"{runs['prediction']['seed']}) in {args.out}; files listed in {written['manifest']}"
    )
    return 0


# --- analyze: the trust study's statistics from participant responses -------------------------


def configure_analyze(parser):
    parser.add_argument(
        "responses",
        nargs="?",
        type=Path,
        help="participant-response CSV (format: README, or `pydoc studies.trust_study`)",
    )
    parser.add_argument("--out", type=Path, metavar="DIR", help="write tables and figure 2.15 here")
    parser.add_argument("--json", action="store_true", help="print the analysis as JSON")
    parser.add_argument(
        "--synthetic",
        type=int,
        metavar="N",
        help="instead of a CSV, analyse N synthetic participants per group (labelled synthetic)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of --synthetic (default 0)")


def run_analyze(args) -> int:
    from studies import trust_study

    if (args.responses is None) == (args.synthetic is None):
        raise UsageError("give a responses CSV or --synthetic N (one of them)")
    if args.synthetic is not None:
        from studies import synthetic_participants

        if args.synthetic < 2:
            raise UsageError(f"--synthetic needs at least 2 per group, got {args.synthetic}")
        text = synthetic_participants.synthetic_csv(args.seed, args.synthetic)
        responses = trust_study.parse_responses(text, "responses_synthetic.csv")
    else:
        try:
            responses = trust_study.load_responses(args.responses)
        except trust_study.ResponseFormatError as error:
            raise UsageError(str(error)) from None
    try:
        if args.out and args.synthetic is not None:
            from studies import atomic

            atomic.write_text(args.out / "responses_synthetic.csv", text)
        if args.out:
            analysis = trust_study.write_analysis(responses, args.out)
        else:
            analysis = trust_study.analyze(responses)
    except OSError as error:
        raise UsageError(f"--out {args.out}: cannot write ({error.strerror})") from None
    if args.json:
        json.dump(analysis, sys.stdout, indent=2, allow_nan=False)
        print()
    else:
        print(trust_study.headline(analysis))
        if args.out:
            print(f"tables and figure 2.15 in {args.out}")
    return 0


# name -> (one-line help, configure(parser), run(args)); one entry per `howwhy bottle` subcommand.
SUBCOMMANDS = {
    "stimuli": (
        "render the trust study's stimuli: success/failure videos with each group's panel, "
        "prediction clips",
        configure_stimuli,
        run_stimuli,
    ),
    "analyze": (
        "trust-study statistics (ANOVA, t-tests, 95%% CIs, figure 2.15) from participant responses",
        configure_analyze,
        run_analyze,
    ),
}


def configure(parser):
    subparsers = parser.add_subparsers(dest="bottle_command", required=True, metavar="SUBCOMMAND")
    for name, (summary, configure_one, run_one) in SUBCOMMANDS.items():
        sub = subparsers.add_parser(name, help=summary, description=summary.replace("%%", "%"))
        configure_one(sub)
        sub.set_defaults(bottle_run=run_one)


def run(args) -> int:
    return args.bottle_run(args)
