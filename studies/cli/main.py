"""The `howwhy` command line: `howwhy reproduce` and one subcommand per system."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from importlib import metadata

from howwhy.studies.cli import UsageError

# name -> one line; each is implemented by studies/cli/<name>.py.
SUBCOMMANDS = {
    "reproduce": "run every registered study and write a run folder with an HTML report",
    "gep": "generalized Earley parser: parse a grammar against per-frame label probabilities",
    "grammar": "And-Or grammars: induce from a corpus, prefix probabilities, render",
    "bottle": "chapter 2: the pybullet bottle-opening robot, its explanations, the trust study",
    "openlock": "chapter 3: the OpenLock escape room and the causal theory induction learner",
    "rl": "chapter 3: model-free RL baselines on OpenLock (DQN, DQN-PER, A2C, TRPO, PPO, MAML)",
    "scout": "chapter 4: the robot scout game, value alignment and explanations",
    "serve": "the study server for human participants (OpenLock, trust survey)",
    "participants": "export the study server's data for the analyses",
}


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is a single line on stderr (exit status 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The `howwhy` parser; only the subcommand named in ``argv`` (all when None) gets its
    options, since configuring one imports its system's vocabulary (OpenLock's registers the
    gymnasium env) and `howwhy --help` should stay fast."""
    named = [a for a in argv if a in SUBCOMMANDS][:1] if argv is not None else list(SUBCOMMANDS)
    parser = OneLineParser(
        prog="howwhy",
        description="howwhy: causal learning and explanation"
        " (Edmonds 2021, 'Learning How and Why'). Each subcommand has its own --help.",
    )
    parser.add_argument(
        "--version", action="version", version=f"howwhy {metadata.version('howwhy')}"
    )
    subparsers = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser
    )
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"howwhy.studies.cli.{name}")
        sub = subparsers.add_parser(
            name,
            help=module.HELP,
            description=getattr(module, "DESCRIPTION", module.HELP),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        if name in named:
            module.configure(sub)
        sub.set_defaults(run=module.run)
    return parser


def explicit_options(argv: list[str]) -> set[str]:
    """The destinations of the options given on the command line (not left at their defaults):
    a resumed run takes its options from config.json, and refuses only what contradicts it."""
    parser = build_parser(argv)
    parsers = [parser]
    while parsers:
        for action in parsers.pop()._actions:
            action.default = argparse.SUPPRESS
            if isinstance(action, argparse._SubParsersAction):
                parsers.extend(action.choices.values())
    return set(vars(parser.parse_args(argv)))


def main(argv: list[str] | None = None) -> int:
    # The process-wide settings are made here, at the entry point, before JAX or torch load:
    # CPU JAX, and one thread per process (inherited by spawned study workers, read by torch
    # when it loads): the small nets here run several times faster so on 2 cores.
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # arviz 0.23 announces its 1.0 refactor on import; the toolkit pins the 0.x API.
    warnings.filterwarnings("ignore", category=FutureWarning, module="arviz")
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    args.explicit = explicit_options(argv)
    try:
        return int(args.run(args) or 0)
    except UsageError as error:
        print(f"howwhy {args.command}: error: {error}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `howwhy ... | head`: the reader left; not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"howwhy {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
