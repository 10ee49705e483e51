"""`howwhy openlock`: play an OpenLock room in the terminal, or run the causal-learner study."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from howwhy.studies.cli import UsageError

HELP = "OpenLock (chapter 3): play a room in the terminal, or run the causal learner's study"
DESCRIPTION = (
    HELP + "\n\n  howwhy openlock play --schema CE3 --room 1     numbered choices, state after each"
    "\n                                                 action, every action logged (JSON Lines)"
)


CONDITIONS = ("CC4", "CE4", "CC3-CC4", "CC3-CE4", "CE3-CC4", "CE3-CE4")
STUDY_DESCRIPTION = (
    "Run the causal theory induction learner through the human protocol (section 3.3.2): "
    "baselines CC4, CE4 (five 4-lever rooms) and transfers CC3-CC4, CC3-CE4, CE3-CC4, CE3-CE4 "
    "(six 3-lever rooms, then room 7), 30 attempts per room. Writes attempts.csv, figures "
    "3.4 / 3.5, results.json; --json prints {baseline, transfer, ttests}. Agents are written "
    "as they finish; --resume continues an interrupted run. Simulated agents, simulated room."
)


def configure(parser):
    commands = parser.add_subparsers(dest="openlock_command", metavar="COMMAND", required=True)
    play = commands.add_parser(
        "play",
        help="play a room in the terminal",
        description=(
            "Escape the OpenLock room: find every way to open the door. Each attempt is at most 3 "
            "actions; pick an action by its number. Type q to stop."
        ),
    )
    play.add_argument("--schema", default="CE3", help="CC3, CE3, CC4, CE4, ... (default CE3)")
    play.add_argument("--room", default="1", help="room configuration 1-11 (default 1)")
    play.add_argument("--attempt-limit", type=int, default=30, help="attempts (default 30)")
    play.add_argument("--physics", action="store_true", help="drive the pymunk world too")
    play.add_argument(
        "--log", type=Path, help="JSON Lines action log (default openlock-play-<time>.jsonl)"
    )
    play.add_argument("--player", default="human", help="name written to the log")
    study = commands.add_parser(
        "study", help="run the causal learner on the human protocol", description=STUDY_DESCRIPTION
    )
    study.add_argument("--agents", type=int, default=40, help="agents per condition (default 40)")
    study.add_argument(
        "--conditions",
        default=",".join(CONDITIONS),
        help=f"comma-separated conditions (default all: {','.join(CONDITIONS)})",
    )
    study.add_argument(
        "--ablation",
        choices=("none", "top-down", "bottom-up"),
        default="none",
        help="none: full model; top-down: no top-down prior (instance learning "
        "only); bottom-up: no bottom-up likelihood (default none)",
    )
    study.add_argument("--json", action="store_true", help="print the summary as JSON")
    study.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    study.add_argument("--out", type=Path, help="run folder (default runs/openlock-study-<time>)")
    study.add_argument("--resume", type=Path, help="continue the study in this folder")
    study.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="where agents run (default local process pool)",
    )
    study.add_argument("--workers", type=int, help="local worker processes (default: cores)")
    study.add_argument("--address", help="Ray cluster address (with --executor ray)")
    study.add_argument("--quiet", action="store_true", help="no progress bar")


class TerminalPlayer:
    """A person at the terminal as a `howwhy.sims.openlock.protocol` agent."""

    def __init__(self, read=None, write=print):
        # looked up at construction, not definition, so a test (or a GUI) can replace input()
        self.read, self.write = read or input, write

    def begin_room(self, observation, info) -> None:
        self.write(f"Room {info['room']} ({info['num_solutions']} solutions to find).")
        self._show(observation, info)

    def _show(self, observation, info) -> None:
        from howwhy.sims.openlock.core import NUM_ACTIONS, action_name
        from howwhy.sims.openlock.rooms import POSITIONS

        lines = []
        for i, name in enumerate(POSITIONS):
            colour = "grey " if observation[7 + i] else "white"
            lines.append(f"  {name:<10s} {colour} {'pushed' if observation[i] else 'pulled'}")
        door = ("unlocked" if observation[14] else "locked") + (", open" if observation[15] else "")
        lines.append(f"  door {door}")
        found = len(info["solutions_found"])
        lines.append(
            f"attempts {info['attempts']}, solutions found {found}/{info['num_solutions']}"
        )
        choices = "  ".join(f"{a}:{action_name(a)}" for a in range(NUM_ACTIONS))
        self.write("\n".join(lines) + "\n" + choices)

    def act(self, observation, info) -> int:
        from howwhy.sims.openlock.core import check_action

        while True:
            try:
                text = self.read("action> ").strip()
            except EOFError:
                raise KeyboardInterrupt from None
            if text.lower() in ("q", "quit", "exit"):
                raise KeyboardInterrupt
            try:
                return check_action(int(text) if text.isdigit() else text, "your choice")
            except ValueError as error:
                self.write(str(error))

    def update(self, action, observation, reward, terminated, info) -> None:
        if info.get("new_solution"):
            self.write("You found a new solution!")
        if terminated:
            self.write("The attempt is over; the room resets.")
        self._show(observation, info)


def run_study(args) -> int:
    import json

    from howwhy.studies.openlock.transfer import transfer_study

    conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
    unknown = [c for c in conditions if c not in CONDITIONS]
    if unknown or not conditions:
        raise UsageError(f"--conditions: unknown {unknown or conditions} (known: {CONDITIONS})")
    if args.agents < 1:
        raise UsageError(f"--agents must be at least 1, got {args.agents}")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.out and args.resume and args.out != args.resume:
        raise UsageError("give either --out or --resume, not both")
    folder = args.resume or args.out or Path("runs") / time.strftime("openlock-study-%Y%m%d-%H%M%S")
    options = {
        "agents": args.agents,
        "conditions": conditions,
        "ablation": args.ablation,
        "seed": args.seed,
    }
    config = folder / "study-options.json"
    if args.resume:
        if not config.exists():
            raise UsageError(f"--resume {folder}: no study-options.json, not a study folder")
        previous = json.loads(config.read_text())
        if previous != options:
            raise UsageError(f"--resume {folder}: it was started with {previous}, not {options}")
    from howwhy.studies.run import atomic
    from howwhy.studies.run.executor import make_executor
    from howwhy.studies.run.folder import StudyContext
    from howwhy.studies.run.registry import all_studies

    try:
        folder.mkdir(parents=True, exist_ok=True)
        atomic.write_json(config, options)
    except OSError as error:
        raise UsageError(f"--out {folder}: not writable ({error.strerror})") from None
    try:
        executor = make_executor(args.executor, args.workers, args.address)
    except (RuntimeError, ValueError) as error:
        raise UsageError(str(error)) from None
    study = all_studies()["openlock-transfer"]
    from rich.progress import Progress

    try:
        with Progress(disable=args.quiet or args.json, transient=True) as progress:
            ctx = StudyContext(study, folder, "paper", args.seed, executor, progress)
            results = transfer_study(ctx, args.agents, conditions, (args.ablation,))
    finally:
        executor.close()
    summary = results["summaries"][args.ablation]
    atomic.write_json(folder / "results.json", {"options": options, **results})
    atomic.write_json(
        folder / "manifest.json",
        {"study": study.name, "synthetic": True, "artifacts": [vars(a) for a in ctx.artifacts]},
    )
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"simulated agents, ablation {args.ablation}; folder {folder}")
    for condition, means in summary["baseline"].items():
        print(f"baseline {condition}: attempts per room {means}")
    for condition, mean in summary["transfer"].items():
        print(f"transfer {condition}: {mean} attempts in the transfer room")
    for target, test in summary["ttests"].items():
        print(f"t-test transfer to {target}: t({test['df']}) = {test['t']}, p = {test['p']}")
    for claim, check in results["findings"].items():
        print(f"{claim}: {'holds' if check['holds'] else 'does not hold'} ({check['detail']})")
    return 0


def run(args) -> int:
    if args.openlock_command == "study":
        return run_study(args)
    from howwhy.sims.openlock.core import compile_room
    from howwhy.sims.openlock.protocol import ActionLog, run_rooms

    try:
        room = int(args.room)
        compile_room(args.schema, room)  # validates both before the game starts
    except ValueError as error:
        raise UsageError(f"--schema/--room: {error}") from None
    if args.attempt_limit < 1:
        raise UsageError(f"--attempt-limit must be at least 1, got {args.attempt_limit}")
    path = args.log or Path(f"openlock-play-{time.strftime('%Y%m%d-%H%M%S')}.jsonl")
    try:
        log = ActionLog(path, args.player)
    except OSError as error:
        raise UsageError(f"--log {path}: cannot write ({error.strerror})") from None
    player = TerminalPlayer()
    try:
        [result] = run_rooms(
            player, [(args.schema, room)], args.attempt_limit, physics=args.physics, log=log
        )
    except KeyboardInterrupt:
        print("\nstopped.", file=sys.stderr)
        return 0
    finally:
        log.close()
    print(
        f"Room finished after {result.attempts} attempts: "
        f"{result.solutions_found}/{result.num_solutions} solutions. Log: {path}"
    )
    return 0
