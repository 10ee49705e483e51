"""`howwhy bottle`: chapter 2's bottle-opening robot, its explanations and the trust study.

One module per subcommand (``bottle_train``, ``bottle_study``, ``bottle_stimuli``,
``bottle_analyze``); this one lists them.
"""

from __future__ import annotations

from howwhy.studies.cli import bottle_analyze, bottle_stimuli, bottle_study, bottle_train

HELP = "chapter 2: the pybullet bottle-opening robot, its explanations, the trust study"
DESCRIPTION = HELP + "\n\nEach subcommand has its own --help."

# name -> (one-line help, configure(parser), run(args)); one entry per `howwhy bottle` subcommand.
SUBCOMMANDS = {
    "train": (
        "train the embodied haptic model (tables 2.1-2.4) on the real OpenBottle data and on "
        "simulated demonstrations",
        bottle_train.configure,
        bottle_train.run,
    ),
    "study": (
        "robot study: every bottle x planner (symbolic, haptic, GEP), success rates, chi-square",
        bottle_study.configure,
        bottle_study.run,
    ),
    "stimuli": (
        "render the trust study's stimuli: success/failure videos with each group's panel, "
        "prediction clips",
        bottle_stimuli.configure,
        bottle_stimuli.run,
    ),
    "analyze": (
        "trust-study statistics (ANOVA, t-tests, 95%% CIs, figure 2.15) from participant responses",
        bottle_analyze.configure,
        bottle_analyze.run,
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
