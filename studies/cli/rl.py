"""`howwhy rl`: model-free RL baselines on OpenLock (dissertation section 3.3.3-3.4.2)."""

from __future__ import annotations

import sys

from howwhy.studies.cli import (
    SEED,
    UsageError,
    add_run_options,
    integer,
    print_json,
    run_options,
    run_study_command,
)
from howwhy.studies.openlock.names import ALGORITHMS, PHASES

HELP = "chapter 3: model-free RL baselines on OpenLock (DQN, DQN-PER, A2C, TRPO, PPO, MAML)"
DESCRIPTION = (
    HELP + "\n\n  howwhy rl run    one agent through the baseline or transfer protocol"
    "\n  howwhy rl sweep  the algorithm x reward x schema x phase matrix, through the executor,"
    "\n                   resumable, into a run folder with tables, figure 3.6 and report.html"
    "\n\nPaper scale is 200 iterations x up to 700 attempts per room with table 3.2 settings;"
    "\none PPO run takes tens of minutes on one core (see README and benchmarks/rl.py)."
)
STUDY = "openlock-rl"  # the registered study that `howwhy rl sweep` runs


# Upper bounds: a paper-scale iteration (5 rooms x up to 700 attempts, table 3.2 batches) took
# 37 s (PPO) to 90 s (DQN) on one core in the first iterations, so 2,000 iterations (10x the
# dissertation's 200) is already days per run; the schedule of every trial is built up front.
MAX_ITERATIONS = 2000
MAX_ATTEMPT_LIMIT = 10_000  # 14x the dissertation's 700; an iteration's time grows with it


def _size_options(parser):
    parser.add_argument(
        "--iterations",
        type=integer(
            1,
            MAX_ITERATIONS,
            why="iterations per phase; the dissertation's is 200 and one paper-scale iteration "
            "takes 40-90 s on one core",
        ),
        help=f"iterations per phase (paper 200, quick 4; at most {MAX_ITERATIONS})",
    )
    parser.add_argument(
        "--attempt-limit",
        type=integer(
            1,
            MAX_ATTEMPT_LIMIT,
            why="attempts per room; the dissertation's is 700 and an iteration's time grows "
            "with it",
        ),
        help=f"attempts per room (paper 700, quick 80; at most {MAX_ATTEMPT_LIMIT})",
    )


def sweep_subsets() -> dict[str, tuple[str, ...]]:
    """The sweep's --algos/--rewards/--schemas/--phases and their names."""
    # imported here, not at module level: importing the sim package registers its gymnasium
    # env, which `howwhy --help` should not pay for when it only lists subcommands
    from howwhy.sims.openlock.names import REWARD_STRATEGIES, TARGET_SCHEMAS

    return {
        "algos": ALGORITHMS,
        "rewards": REWARD_STRATEGIES,
        "schemas": TARGET_SCHEMAS,
        "phases": PHASES,
    }


def configure(parser):
    subsets = sweep_subsets()
    sub = parser.add_subparsers(dest="rl_command", required=True, metavar="ACTION")
    run = sub.add_parser("run", help="run one agent through the protocol and print its curves")
    run.add_argument("--algo", choices=ALGORITHMS, default="ppo", help="learner (default ppo)")
    run.add_argument(
        "--reward", choices=subsets["rewards"], default="U", help="reward strategy (default U)"
    )
    run.add_argument(
        "--schema",
        choices=subsets["schemas"],
        default="CE4",
        help="4-lever target schema (default CE4)",
    )
    run.add_argument(
        "--phase",
        choices=PHASES,
        default="baseline",
        help="baseline: 4-lever rooms from scratch; transfer: 3-lever rooms then 4-lever rooms",
    )
    run.add_argument(
        "--scale",
        choices=("quick", "paper"),
        default="quick",
        help="protocol size and batch sizes (default quick, as for sweep and reproduce)",
    )
    _size_options(run)
    run.add_argument("--seed", type=SEED, default=0, help="seed (default 0)")
    run.add_argument(
        "--json",
        action="store_true",
        help='print {"attempts": [...], "solutions_found": [...], "final_attempts": x}',
    )
    run.set_defaults(rl_run=_run)

    sweep = sub.add_parser(
        "sweep",
        help="run the algorithm x reward x schema x phase matrix",
        description=f"The registered study {STUDY} with a matrix of your choice. Quick: ppo,a2c "
        "x reward U x both schemas and phases, 4 iterations x 80 attempts; paper: all 6 "
        "algorithms x 6 rewards (MAML with U only), 200 iterations x 700 attempts.",
    )
    add_run_options(sweep, default_scale=None)
    _size_options(sweep)
    for name, choices in subsets.items():
        sweep.add_argument(
            f"--{name}", metavar="LIST", help=f"comma-separated subset of {','.join(choices)}"
        )
    sweep.set_defaults(rl_run=_sweep)


def run(args) -> int:
    return args.rl_run(args)


def _sizes(args) -> dict:
    """The protocol sizes given on the command line (the scale gives the others)."""
    sizes = {"iterations": args.iterations, "attempt_limit": args.attempt_limit}
    return {key: value for key, value in sizes.items() if value}


def _config_error(error: ValueError) -> UsageError:
    """A ProtocolConfig error ("attempt_limit: ...") as the option that set it."""
    parameter, _, detail = str(error).partition(": ")
    return UsageError(f"--{parameter.replace('_', '-')}: {detail}")


def _run(args) -> int:
    """One protocol run, printed (it writes no files, so it needs no run folder)."""
    from howwhy.studies.openlock.rl import matrix_for
    from howwhy.studies.openlock.rl_protocol import ProtocolConfig, run_protocol

    matrix = matrix_for(args.scale, _sizes(args))
    try:
        config = ProtocolConfig(
            algo=args.algo,
            reward=args.reward,
            schema=args.schema,
            phase=args.phase,
            iterations=matrix.iterations,
            attempt_limit=matrix.attempt_limit,
            seed=args.seed,
            hyperparameters=matrix.hyperparameters,
        )
    except ValueError as error:
        raise _config_error(error) from None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    # MAML reports only its 4-lever adaptation trials (its meta-steps are not trials)
    parts = config.parts()[-1:] if config.algo == "maml" else config.parts()
    rooms = sum(len(rooms) for _, _, rooms in parts)
    columns = ("{task.description}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as progress:
        task = progress.add_task("trials", total=rooms * config.iterations)
        result = run_protocol(config, on_trial=lambda: progress.advance(task))
    if args.json:
        keys = ("attempts", "solutions_found", "final_attempts")
        print_json({key: result[key] for key in keys})
        return 0
    print(
        f"{args.algo} reward {args.reward} {args.schema} {args.phase}: "
        f"{config.iterations} iterations, <= {config.attempt_limit} attempts per room"
    )
    print("iteration  attempts  solutions_found  reward_per_attempt")
    for i, row in enumerate(
        zip(
            result["attempts"], result["solutions_found"], result["reward_per_attempt"], strict=True
        )
    ):
        print(f"{i:9d}  {row[0]:8.1f}  {row[1]:15.3f}  {row[2]:18.3f}")
    print(
        f"final attempts {result['final_attempts']:.1f} ({result['env_steps']} env steps, "
        f"{result['seconds']:.1f} s)"
    )
    return 0


def _subset(text: str | None, allowed: tuple[str, ...], option: str, default):
    if text is None:
        return tuple(default)
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise UsageError(f"--{option} {text!r} selects nothing (choose from {','.join(allowed)})")
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise UsageError(f"--{option}: {', '.join(unknown)} not in {','.join(allowed)}")
    return names


def _sweep(args) -> int:
    from howwhy.studies.openlock.rl import matrix_for
    from howwhy.studies.run.registry import all_studies

    def matrix_options(scale: str) -> dict:
        defaults = matrix_for(scale, {})
        chosen = {
            name: list(_subset(getattr(args, name), choices, name, getattr(defaults, name)))
            for name, choices in sweep_subsets().items()
        }
        chosen |= {"iterations": defaults.iterations, "attempt_limit": defaults.attempt_limit}
        chosen |= _sizes(args)
        try:
            matrix_for(scale, chosen)  # combinations the protocol does not define (MAML with B)
        except ValueError as error:
            raise _config_error(error) from None
        return chosen

    options = run_options(args, matrix_options, prefix="rl-")
    run_study_command(options, [all_studies()[STUDY]], quiet=args.quiet, progress=args.progress)
    print(f"tables and figure: {options.out / STUDY}", file=sys.stderr)
    return 0
