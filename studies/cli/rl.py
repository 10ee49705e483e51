"""`howwhy rl`: model-free RL baselines on OpenLock (dissertation section 3.3.3-3.4.2)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from howwhy.studies.cli import UsageError

HELP = "chapter 3: model-free RL baselines on OpenLock (DQN, DQN-PER, A2C, TRPO, PPO, MAML)"
DESCRIPTION = (
    HELP + "\n\n  howwhy rl run    one agent through the baseline or transfer protocol"
    "\n  howwhy rl sweep  the algorithm x reward x schema x phase matrix, through the executor,"
    "\n                   resumable, into a run folder with tables, figure 3.6 and report.html"
    "\n\nPaper scale is 200 iterations x up to 700 attempts per room with table 3.2 settings;"
    "\none PPO run takes tens of minutes on one core (see README and benchmarks/rl.py)."
)

# The same names as studies.openlock.rl_protocol (a test checks), kept here for a fast --help.
ALGORITHMS = ("dqn", "dqn-per", "a2c", "trpo", "ppo", "maml")
REWARDS = ("B", "U", "B+N", "U+N", "N+M", "N+M+P")
SCHEMAS = ("CC4", "CE4")
PHASES = ("baseline", "transfer")


def _positive(text: str) -> int:
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _protocol_options(parser, defaults_note: str):
    parser.add_argument(
        "--scale",
        choices=("quick", "paper"),
        default=None,
        help=f"protocol size and batch sizes ({defaults_note})",
    )
    parser.add_argument(
        "--iterations", type=_positive, help="iterations per phase (paper 200, quick 4)"
    )
    parser.add_argument(
        "--attempt-limit", type=_positive, help="attempts per room (paper 700, quick 80)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")


def configure(parser):
    sub = parser.add_subparsers(dest="rl_command", required=True, metavar="ACTION")
    run = sub.add_parser("run", help="run one agent through the protocol and print its curves")
    run.add_argument("--algo", choices=ALGORITHMS, default="ppo", help="learner (default ppo)")
    run.add_argument("--reward", choices=REWARDS, default="U", help="reward strategy (default U)")
    run.add_argument(
        "--schema", choices=SCHEMAS, default="CE4", help="4-lever target schema (default CE4)"
    )
    run.add_argument(
        "--phase",
        choices=PHASES,
        default="baseline",
        help="baseline: 4-lever rooms from scratch; transfer: 3-lever rooms then 4-lever rooms",
    )
    _protocol_options(run, "default paper")
    run.add_argument(
        "--json",
        action="store_true",
        help='print {"attempts": [...], "solutions_found": [...], "final_attempts": x}',
    )
    run.set_defaults(rl_run=_run)

    sweep = sub.add_parser("sweep", help="run the algorithm x reward x schema x phase matrix")
    _protocol_options(sweep, "default quick: ppo,a2c x U; paper: all 6 algorithms x 6 rewards")
    for name, choices in (
        ("algos", ALGORITHMS),
        ("rewards", REWARDS),
        ("schemas", SCHEMAS),
        ("phases", PHASES),
    ):
        sweep.add_argument(
            f"--{name}", metavar="LIST", help=f"comma-separated subset of {','.join(choices)}"
        )
    sweep.add_argument("--out", type=Path, metavar="DIR", help="run folder (default runs/rl-...)")
    sweep.add_argument("--resume", type=Path, metavar="DIR", help="continue the sweep in DIR")
    sweep.add_argument("--executor", choices=("local", "ray"), default="local")
    sweep.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    sweep.add_argument("--address", help="Ray cluster address (with --executor ray)")
    sweep.add_argument("--quiet", action="store_true", help="no progress bars")
    sweep.set_defaults(rl_run=_sweep)


def run(args) -> int:
    return args.rl_run(args)


def _matrix(args, scale: str):
    from dataclasses import replace

    from howwhy.studies.openlock.rl import MATRICES

    matrix = MATRICES[scale]
    overrides = {}
    if args.iterations:
        overrides["iterations"] = args.iterations
    if args.attempt_limit:
        overrides["attempt_limit"] = args.attempt_limit
    return replace(matrix, **overrides)


def _run(args) -> int:
    import torch
    from howwhy.studies.openlock.rl_protocol import ProtocolConfig, run_protocol

    matrix = _matrix(args, args.scale or "paper")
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
        raise UsageError(str(error)) from None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    torch.set_num_threads(1)
    # MAML reports only its 4-lever adaptation trials (its meta-steps are not trials)
    parts = config.parts()[-1:] if config.algo == "maml" else config.parts()
    rooms = sum(len(rooms) for _, _, rooms in parts)
    columns = ("{task.description}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as progress:
        task = progress.add_task("trials", total=rooms * config.iterations)
        result = run_protocol(config, on_trial=lambda: progress.advance(task))
    if args.json:
        keys = ("attempts", "solutions_found", "final_attempts")
        print(json.dumps({key: result[key] for key in keys}))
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
    if not text:
        return tuple(default)
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in allowed]
    if unknown or not names:
        raise UsageError(
            f"--{option}: {', '.join(unknown) or repr(text)} not in {','.join(allowed)}"
        )
    return names


def _sweep(args) -> int:
    import time
    from dataclasses import replace
    from functools import partial

    from howwhy.studies.cli import run_study_command
    from howwhy.studies.openlock.rl import run_matrix
    from howwhy.studies.run.folder import RunOptions, check_resume_config
    from howwhy.studies.run.registry import Study

    if args.resume and args.out and args.resume != args.out:
        raise UsageError("give either --out or --resume, not both")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    folder = args.resume or args.out or Path("runs") / time.strftime("rl-%Y%m%d-%H%M%S")
    scale = args.scale
    if args.resume and scale is None and (folder / "config.json").exists():
        scale = json.loads((folder / "config.json").read_text())["options"]["scale"]
    scale = scale or "quick"
    matrix = _matrix(args, scale)
    matrix = replace(
        matrix,
        algos=_subset(args.algos, ALGORITHMS, "algos", matrix.algos),
        rewards=_subset(args.rewards, REWARDS, "rewards", matrix.rewards),
        schemas=_subset(args.schemas, SCHEMAS, "schemas", matrix.schemas),
        phases=_subset(args.phases, PHASES, "phases", matrix.phases),
    )
    options = RunOptions(
        scale=scale,
        seed=args.seed,
        out=folder,
        executor=args.executor,
        workers=args.workers,
        address=args.address,
        resume=args.resume is not None,
    )
    sweep_file = folder / "sweep.json"
    if options.resume:
        try:
            check_resume_config(folder, options)
        except ValueError as error:
            raise UsageError(str(error)) from None
        if sweep_file.exists() and json.loads(sweep_file.read_text()) != matrix.as_dict():
            raise UsageError(
                f"--resume {folder}: the sweep there ran a different matrix "
                f"({sweep_file}); give the same --algos/--rewards/... options"
            )
    from howwhy.studies.run import atomic

    atomic.write_json(sweep_file, matrix.as_dict())
    registered = "openlock-rl"
    study = Study(
        registered,
        "Model-free RL sweep on simulated OpenLock",
        "3",
        partial(run_matrix, matrix=matrix),
        synthetic=True,
    )
    run_study_command(options, [study], quiet=args.quiet)
    print(f"tables and figure: {folder / registered}", file=sys.stderr)
    return 0
