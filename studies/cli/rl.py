"""`howwhy rl`: model-free RL baselines on OpenLock (dissertation section 3.3.3-3.4.2)."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from howwhy.inference.rl.names import ALGORITHMS, BACKENDS
from howwhy.studies.cli import (
    SEED,
    UsageError,
    add_run_options,
    integer,
    print_json,
    run_options,
    run_study_command,
)
from howwhy.studies.openlock.names import PHASES
from howwhy.studies.run.atomic import write_atomically
from howwhy.studies.run.summary import run_summary

MAX_SEEDS = 100

HELP = "chapter 3: model-free RL baselines on OpenLock (DQN, DQN-PER, A2C, TRPO, PPO, MAML)"
DESCRIPTION = (
    HELP
    + "\n\n  howwhy rl run       agents (--seeds K) through the baseline or a transfer protocol"
    "\n  howwhy rl sweep     the algorithm x reward x schema x phase x seed matrix, through the"
    "\n                      executor, resumable, into a run folder with tables, figure 3.6,"
    "\n                      report.html and every trained agent"
    "\n  howwhy rl evaluate  play a saved agent file (agent.zip) without training"
    "\n  howwhy rl convert   make an agent file of an older run's SB3 zip or MAML agent.pt"
    "\n\nAgent files are data (a JSON description and weights-only torch tensors): loading one"
    "\nruns no code from it. Older SB3 zips hold pickles, which can run any code when loaded:"
    "\nthey load only with --trust-pickle."
    "\n\nPaper scale is 200 iterations x up to 700 attempts per room with table 3.2 settings;"
    "\none SB3 PPO run takes tens of minutes on one core; --backend jax runs PPO, A2C and TRPO"
    "\njitted, several agents in lockstep, 6-30x more env steps per CPU-second (see README and"
    "\nbenchmarks/rl.py)."
)
STUDY = "openlock-rl"  # the registered study that `howwhy rl sweep` runs


# Upper bounds: a paper-scale iteration (5 rooms x up to 700 attempts, table 3.2 batches) took
# 37 s (PPO) to 90 s (DQN) on one core in the first iterations, so 2,000 iterations (10x the
# dissertation's 200) is already days per run; the schedule of every trial is built up front.
MAX_ITERATIONS = 2000
MAX_ATTEMPT_LIMIT = 10_000  # 14x the dissertation's 700; an iteration's time grows with it


def _size_options(parser):
    # the RL study (the sim, numpy): 0.28 s; `howwhy --help` imports this module
    from howwhy.studies.openlock.rl import MATRICES

    def default(name: str) -> str:  # the study's own defaults (`Matrix`), by scale
        return ", ".join(f"{scale} {getattr(MATRICES[scale], name)}" for scale in MATRICES)

    parser.add_argument(
        "--iterations",
        type=integer(
            1,
            MAX_ITERATIONS,
            why="iterations per phase; the dissertation's is 200 and one paper-scale iteration "
            "takes 40-90 s on one core",
        ),
        help=f"iterations per phase ({default('iterations')}; at most {MAX_ITERATIONS})",
    )
    parser.add_argument(
        "--attempt-limit",
        type=integer(
            1,
            MAX_ATTEMPT_LIMIT,
            why="attempts per room; the dissertation's is 700 and an iteration's time grows "
            "with it",
        ),
        help=f"attempts per room ({default('attempt_limit')}; at most {MAX_ATTEMPT_LIMIT})",
    )
    parser.add_argument(
        "--seeds",
        type=integer(1, MAX_SEEDS, why="agents per cell"),
        help=f"agents per cell, each with its own seed ({default('seeds')})",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        dest="overrides",
        help="override a hyper-parameter (repeatable): a field of Hyperparameters "
        "(ppo_minibatch=64, maml_inner_lr=0.01) or ALGO.ARGUMENT for an SB3 constructor "
        "argument (ppo.batch_size=64 ppo.n_epochs=10: SB3's PPO defaults); VALUE is read as "
        "JSON, else as text. Recorded in the run folder (config.json) and in every unit",
    )
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        help="jax: the jitted PPO / A2C / TRPO, many agents in lockstep (several times faster); "
        "sb3: stable-baselines3 (every learner). Default: each learner's own (see README); "
        "recorded in the run",
    )
    parser.add_argument(
        "--dqn-exploration",
        choices=("table", "authors"),
        help="DQN / DQN-PE: table = table 3.2's epsilon 0.9 -> 0.05 (default); authors = the "
        "reference script as it runs: epsilon stays 0.9, one update per trial",
    )


def sweep_subsets() -> dict[str, tuple[str, ...]]:
    """The sweep's --algos/--rewards/--schemas/--phases and their names."""
    # the sim (it registers its gymnasium env): 0.25 s, which `howwhy --help` (it imports this
    # module) need not pay when it only lists subcommands
    from howwhy.sims.openlock.names import REWARD_STRATEGIES, TARGET_SCHEMAS

    return {
        "algos": ALGORITHMS,
        "rewards": REWARD_STRATEGIES,
        "schemas": TARGET_SCHEMAS,
        "phases": PHASES,
    }


def configure(parser):
    from howwhy.studies.openlock.trials import (
        ProtocolConfig,
    )  # the sim: 0.25 s; `howwhy --help` imports this module

    cell = ProtocolConfig  # a protocol run's defaults: its cell
    subsets = sweep_subsets()
    sub = parser.add_subparsers(dest="rl_command", required=True, metavar="ACTION")
    run = sub.add_parser("run", help="run one agent through the protocol and print its curves")
    run.add_argument(
        "--algo", choices=ALGORITHMS, default=cell.algo, help=f"learner (default {cell.algo})"
    )
    run.add_argument(
        "--reward",
        choices=subsets["rewards"],
        default=cell.reward,
        help=f"reward strategy (default {cell.reward})",
    )
    run.add_argument(
        "--schema",
        choices=subsets["schemas"],
        default=cell.schema,
        help=f"4-lever target schema (default {cell.schema})",
    )
    run.add_argument(
        "--phase",
        choices=PHASES,
        default=cell.phase,
        help="baseline: 4-lever rooms from scratch; transfer: the congruent 3-lever rooms then "
        f"the 4-lever rooms; incongruent: the other 3-lever schema's rooms first (default "
        f"{cell.phase})",
    )
    run.add_argument(
        "--transfer",
        metavar="SOURCE-TARGET",
        help="a condition by name instead of --schema/--phase: CC3-CC4, CE3-CE4 (congruent), "
        "CE3-CC4, CC3-CE4 (incongruent), or CC4 / CE4 (baseline)",
    )
    run.add_argument(
        "--save",
        type=Path,
        metavar="DIR",
        help="write each seed's trained agent file to DIR/seed<S>/agent.zip (checked writable "
        "before training)",
    )
    run.add_argument(
        "--tensorboard",
        metavar="DIR",
        help="SB3 TensorBoard logs into DIR (needs the tensorboard package)",
    )
    run.add_argument(
        "--scale",
        choices=("quick", "paper"),
        default="quick",
        help="protocol size and batch sizes (default quick, as for sweep and reproduce)",
    )
    _size_options(run)
    run.add_argument(
        "--seed",
        type=SEED,
        default=0,
        help="run seed (default 0): agent k (k = 0, 1, ...) is seeded by the one seed rule "
        "with the names of `rl sweep`'s units (derive_seed(SEED, 'openlock-rl', algo, reward, "
        "schema, k)), so it is the agent of `rl sweep --seed SEED` for the same cell, scale "
        "and options; before this rule agent k got SEED + k, whose numbers differ",
    )
    run.add_argument(
        "--json",
        action="store_true",
        help='print {"seeds": [{"seed", "attempts": [...], "solutions_found": [...], '
        '"final_attempts"}, ...], "mean": {the same keys, averaged over seeds}}',
    )
    run.set_defaults(rl_run=_run)

    evaluate = sub.add_parser(
        "evaluate",
        help="play a saved agent without training",
        description="Play --trials trials of one room with an agent saved by `rl run --save` or "
        "`rl sweep` (units/<unit>/agent.zip); nothing is learnt. An agent file is data, loaded "
        "without running code from it; an older run's MAML agent.pt loads too, and an older "
        "SB3 zip only with --trust-pickle.",
    )
    evaluate.add_argument("--model", type=Path, required=True, help="an agent file (agent.zip)")
    evaluate.add_argument("--schema", choices=subsets["schemas"], default="CE4")
    evaluate.add_argument(
        "--room", type=integer(1, 11, why="rooms 1-11"), default=7, help="room (default 7)"
    )
    evaluate.add_argument(
        "--trials", type=integer(1, 10_000, why="trials"), default=10, help="default 10"
    )
    evaluate.add_argument(
        "--attempt-limit",
        type=integer(1, MAX_ATTEMPT_LIMIT, why="attempts per room"),
        default=700,
        help="attempts per trial (default 700)",
    )
    evaluate.add_argument("--reward", choices=subsets["rewards"], default="U")
    evaluate.add_argument("--seed", type=SEED, default=0, help="seed (default 0)")
    evaluate.add_argument("--json", action="store_true", help="print the result as JSON")
    _trust_pickle_option(evaluate)
    evaluate.set_defaults(rl_run=_evaluate)

    convert = sub.add_parser(
        "convert",
        help="make an agent file of an older run's SB3 zip or MAML agent.pt",
        description="Write OLD (an SB3 zip saved by an older howwhy, with its howwhy.json note, "
        "or a MAML agent.pt) as an agent file at --out, checked by loading it back. An SB3 zip "
        "needs --trust-pickle.",
    )
    convert.add_argument("old", type=Path, metavar="OLD", help="the older agent file")
    convert.add_argument(
        "--out", type=Path, required=True, metavar="NEW", help="the agent file to write (new)"
    )
    _trust_pickle_option(convert)
    convert.set_defaults(rl_run=_convert)

    sweep = sub.add_parser(
        "sweep",
        help="run the algorithm x reward x schema x phase x seed matrix",
        description=f"The registered study {STUDY} with a matrix of your choice. Quick: ppo,a2c "
        "x reward U x both schemas x baseline and congruent transfer, 1 seed, 4 iterations x 80 "
        "attempts; paper: all 6 algorithms x 6 rewards (MAML with U only) x both schemas x "
        "baseline, congruent and incongruent transfer x 3 seeds, 200 iterations x 700 "
        "attempts. Every unit's trained agent is saved in units/<unit>/. With --executor ray "
        "the code is shipped to the nodes (HOWWHY_RAY_SHIP=installed: it is installed there);"
        " HOWWHY_RAY_NODE_IP sets the driver's address (127.0.0.1 for a loopback cluster).",
    )
    add_run_options(sweep, default_scale=None)
    _size_options(sweep)
    for name, choices in subsets.items():
        sweep.add_argument(
            f"--{name}", metavar="LIST", help=f"comma-separated subset of {','.join(choices)}"
        )
    sweep.add_argument(
        "--json",
        action="store_true",
        help="print a summary of what was written on stdout: the run folder's files (as "
        "`howwhy reproduce --json`) and agents: [every trained agent file]",
    )
    sweep.set_defaults(rl_run=_sweep)


def _trust_pickle_option(parser) -> None:
    parser.add_argument(
        "--trust-pickle",
        action="store_true",
        help="also load an SB3 zip, which UNPICKLES it: a crafted file runs any code it holds "
        "with your permissions. Only for a file you made or trust; without this flag such a "
        "file is refused and nothing from it runs",
    )


def run(args) -> int:
    return args.rl_run(args)


def _writable_folder(folder: Path, option: str) -> None:
    """Create ``folder`` and a file in it now, so that an unwritable one fails before training."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".howwhy-write-check-"):
            pass
    except OSError as error:
        raise UsageError(
            f"{option} {folder}: cannot write there ({error.strerror or error})"
        ) from None


def _sizes(args) -> dict:
    """The protocol sizes and overrides given on the command line (the scale gives the rest)."""
    sizes = {
        "iterations": args.iterations,
        "attempt_limit": args.attempt_limit,
        "seeds": args.seeds,
    }
    sizes = {key: value for key, value in sizes.items() if value}
    overrides = _overrides(args)
    if overrides:
        sizes["set"] = overrides
    if args.backend:
        sizes["backend"] = args.backend
    return sizes


def _overrides(args) -> dict:
    """``--set KEY=VALUE`` (VALUE as JSON, else text) and ``--dqn-exploration``."""
    overrides = {}
    for item in args.overrides or ():
        key, equals, text = item.partition("=")
        if not equals or not key.strip():
            raise UsageError(f"--set {item!r}: expected KEY=VALUE, e.g. ppo.batch_size=64")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        overrides[key.strip()] = value
    if args.dqn_exploration:
        if args.backend == "jax":
            raise UsageError(
                "--dqn-exploration: no meaning for the jax backend (its learners are PPO, A2C "
                "and TRPO; DQN runs on --backend sb3)"
            )
        overrides["dqn_exploration"] = args.dqn_exploration
    return overrides


def _config_error(error: ValueError) -> UsageError:
    """A ProtocolConfig error ("attempt_limit: ...") as the option that set it."""
    parameter, _, detail = str(error).partition(": ")
    return UsageError(f"--{parameter.replace('_', '-')}: {detail}")


def _run(args) -> int:
    """Agents of one cell, one per seed, printed (files only with --save)."""
    # the RL protocol (SB3, torch, JAX): 2 s, the run driver (rich) 0.17 s; `howwhy --help`
    # imports this module
    from howwhy.studies.openlock.rl import Matrix
    from howwhy.studies.openlock.rl_protocol import BACKEND_RUNNERS, ProtocolConfig, run_protocol
    from howwhy.studies.openlock.trials import parse_condition
    from howwhy.studies.run.seeds import derive_seed

    schema, phase = args.schema, args.phase
    if args.transfer:
        try:
            schema, phase = parse_condition(args.transfer)
        except ValueError as error:
            raise _config_error(error) from None
    try:
        # the learner built with any --set values before anything trains
        matrix = Matrix.from_options(args.scale, {**_sizes(args), "algos": [args.algo]})
        configs = [
            ProtocolConfig(
                algo=args.algo,
                reward=args.reward,
                schema=schema,
                phase=phase,
                iterations=matrix.iterations,
                attempt_limit=matrix.attempt_limit,
                # the seed of `rl sweep`'s unit of this cell (`rl.run_matrix`)
                seed=derive_seed(args.seed, STUDY, args.algo, args.reward, schema, index),
                hyperparameters=matrix.hyperparameters,
            )
            for index in range(matrix.seeds)
        ]
    except ValueError as error:
        raise _config_error(error) from None
    backend = matrix.backends()[args.algo]
    if args.tensorboard and not args.backend:
        backend = "sb3"  # TensorBoard logs are SB3's
    if backend == "jax" and args.tensorboard:
        raise UsageError(
            "--tensorboard: SB3 writes those logs, and this run is on the jax backend (use "
            "--backend sb3)"
        )
    if args.save:
        _writable_folder(args.save, "--save")
    from howwhy.studies.run.driver import announce_command, progress_display

    config = configs[0]
    # MAML reports only its 4-lever trials
    parts = config.parts()[-1:] if config.algo == "maml" else config.parts()
    rooms = sum(len(rooms) for _, _, rooms in parts)
    announce_command("rl run", f"{args.algo}, {len(configs)} seed(s) on {backend}", args.scale)
    results = []
    with progress_display() as progress:
        task = progress.add_task("trials", total=rooms * config.iterations * len(configs))
        if not args.tensorboard:  # jax: every seed in one lockstep batch
            results = BACKEND_RUNNERS[backend](configs, on_trial=lambda: progress.advance(task))
        for each in configs if args.tensorboard else ():  # SB3's logs, run by run
            try:
                result = run_protocol(
                    each,
                    on_trial=lambda: progress.advance(task),
                    tensorboard=args.tensorboard,
                    backend="sb3",
                )
            except RuntimeError as error:
                if "--tensorboard" in str(error):
                    raise UsageError(str(error)) from None
                raise
            results.append(result)
    for result in results if args.save else ():
        _save_agent(args.save / f"seed{result['seed']}", result)
    if args.json:
        keys = ("attempts", "solutions_found", "final_attempts")
        seeds = [{"seed": r["seed"], **{key: r[key] for key in keys}} for r in results]
        mean = {
            "attempts": _mean_curve([r["attempts"] for r in results]),
            "solutions_found": _mean_curve([r["solutions_found"] for r in results]),
            "final_attempts": sum(r["final_attempts"] for r in results) / len(results),
        }
        print_json({"seeds": seeds, "mean": mean})
        return 0
    for result in results:
        _print_run(args, config.condition, result)
    if len(results) > 1:
        finals = [r["final_attempts"] for r in results]
        print(
            f"final attempts over {len(finals)} seeds: mean {sum(finals) / len(finals):.1f}, "
            f"min {min(finals):.1f}, max {max(finals):.1f}"
        )
    return 0


def _mean_curve(curves: list[list[float]]) -> list[float]:
    return [sum(values) / len(values) for values in zip(*curves, strict=True)]


def _save_agent(folder: Path, result: dict) -> None:
    from howwhy.studies.openlock.rl import save_agents  # 0.28 s (see _size_options)

    save_agents(folder.parent, {folder.name: result})
    print(f"agent written to {folder}", file=sys.stderr)


def _print_run(args, condition: str, result: dict) -> None:
    print(
        f"{args.algo} ({result.get('backend', 'sb3')}) reward {args.reward} {condition} "
        f"({result['phase']}), seed {result['seed']}: {result['iterations']} iterations, "
        f"<= {result['attempt_limit']} attempts per room"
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


def _evaluate(args) -> int:
    # the RL protocol (SB3, torch, JAX): 2 s (see _run)
    from howwhy.studies.openlock.rl_protocol import evaluate_agent

    try:
        result = evaluate_agent(
            args.model,
            args.schema,
            args.room,
            args.trials,
            attempt_limit=args.attempt_limit,
            reward=args.reward,
            seed=args.seed,
            trust_pickle=args.trust_pickle,
        )
    except ValueError as error:
        raise UsageError(f"--{error}") from None
    if args.json:
        print_json(result)
        return 0
    print(
        f"{result['algo']} agent {args.model} on {args.schema} room {args.room}: "
        f"{args.trials} trials, mean attempts {result['mean_attempts']:.1f} (limit "
        f"{args.attempt_limit}), mean solutions found {result['mean_solutions_found']:.2f}"
    )
    return 0


def _convert(args) -> int:
    # agent files (gymnasium) 0.22 s, the RL protocol (SB3, torch, JAX) 2 s (see _run)
    from howwhy.inference.rl.agent_file import FORMAT, file_kind, read_agent_file
    from howwhy.studies.openlock.rl_protocol import convert_agent

    if not args.old.is_file():
        raise UsageError(f"OLD {args.old}: not a file")
    if args.out.exists():
        raise UsageError(f"--out {args.out}: already exists (choose a new path)")
    _writable_folder(args.out.parent, "--out")
    try:
        if file_kind(args.old) == FORMAT:
            raise ValueError(f"{args.old} is an agent file already")
        data = convert_agent(args.old, trust_pickle=args.trust_pickle)
    except (ValueError, OSError) as error:
        raise UsageError(str(error)) from None
    write_atomically(args.out, lambda tmp: tmp.write_bytes(data))
    description, _ = read_agent_file(data, str(args.out))
    print(f"{description['algorithm']} agent file written to {args.out}")
    return 0


def _subset(text: str, allowed: tuple[str, ...], option: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise UsageError(f"--{option} {text!r} selects nothing (choose from {','.join(allowed)})")
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise UsageError(f"--{option}: {', '.join(unknown)} not in {','.join(allowed)}")
    return names


def _sweep(args) -> int:
    # the RL study 0.28 s (see _size_options); the registry and the executor: 20 ms of
    # `howwhy --help`'s 60
    from howwhy.studies.openlock.rl import AGENT_FILE, Matrix
    from howwhy.studies.run.registry import all_studies

    def matrix_options(scale: str) -> dict:
        """The options given on the command line only; the study's `Matrix` holds the rest."""
        chosen = {
            name: list(_subset(getattr(args, name), choices, name))
            for name, choices in sweep_subsets().items()
            if getattr(args, name) is not None
        }
        chosen |= _sizes(args)
        try:
            Matrix.from_options(scale, chosen)  # cells the protocol does not define (MAML, B)
        except ValueError as error:
            raise _config_error(error) from None
        return chosen

    from howwhy.studies.run.executor import UnitsFailed

    options = run_options(args, matrix_options, prefix="rl-")
    try:
        results = run_study_command(
            options, [all_studies()[STUDY]], quiet=args.quiet, progress=args.progress
        )
    except UnitsFailed as error:
        print(f"howwhy rl: {error}; resume with --resume {options.out}", file=sys.stderr)
        return 1
    print(f"tables, figure and agents: {options.out / STUDY}", file=sys.stderr)
    if args.json:
        summary = run_summary(options.out, results)
        units = options.out / STUDY / "units"
        summary["agents"] = sorted(str(path) for path in units.glob(f"*/{AGENT_FILE}"))
        print_json(summary, indent=2)
    return 0
