"""`howwhy openlock`: play an OpenLock room in the terminal, or run the causal-learner study."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from studies.commands import UsageError

HELP = "OpenLock (chapter 3): play a room in the terminal, or run the causal learner's study"
DESCRIPTION = (
    HELP + "\n\n  howwhy openlock play --schema CE3 --room 1     numbered choices, state after each"
    "\n                                                 action, every action logged (JSON Lines)"
)


def configure(parser):
    commands = parser.add_subparsers(dest="openlock_command", metavar="COMMAND", required=True)
    play = commands.add_parser("play", help="play a room in the terminal", description=(
        "Escape the OpenLock room: find every way to open the door. Each attempt is at most 3 "
        "actions; pick an action by its number. Type q to stop."))  # fmt: skip
    play.add_argument("--schema", default="CE3", help="CC3, CE3, CC4, CE4, ... (default CE3)")
    play.add_argument("--room", default="1", help="room configuration 1-11 (default 1)")
    play.add_argument("--attempt-limit", type=int, default=30, help="attempts (default 30)")
    play.add_argument("--physics", action="store_true", help="drive the pymunk world too")
    play.add_argument(
        "--log", type=Path, help="JSON Lines action log (default openlock-play-<time>.jsonl)"
    )
    play.add_argument("--player", default="human", help="name written to the log")


class TerminalPlayer:
    """A person at the terminal as a `sims.openlock.protocol` agent."""

    def __init__(self, env_tables, read=input, write=print):
        self.read, self.write = read, write
        self._tables = env_tables

    def begin_room(self, observation, info) -> None:
        self.write(f"Room {info['room']} ({info['num_solutions']} solutions to find).")
        self._show(observation, info)

    def _show(self, observation, info) -> None:
        from sims.openlock.core import NUM_ACTIONS, action_name
        from sims.openlock.rooms import POSITIONS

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
        from sims.openlock.core import check_action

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


def run(args) -> int:
    from sims.openlock.core import compile_room
    from sims.openlock.protocol import ActionLog, run_rooms

    try:
        room = int(args.room)
        tables = compile_room(args.schema, room)
    except ValueError as error:
        raise UsageError(f"--schema/--room: {error}") from None
    if args.attempt_limit < 1:
        raise UsageError(f"--attempt-limit must be at least 1, got {args.attempt_limit}")
    path = args.log or Path(f"openlock-play-{time.strftime('%Y%m%d-%H%M%S')}.jsonl")
    try:
        log = ActionLog(path, args.player)
    except OSError as error:
        raise UsageError(f"--log {path}: cannot write ({error.strerror})") from None
    player = TerminalPlayer(tables)
    try:
        [result] = run_rooms(player, [(args.schema, room)], args.attempt_limit,
                             physics=args.physics, log=log)  # fmt: skip
    except KeyboardInterrupt:
        print("\nstopped.", file=sys.stderr)
        return 0
    finally:
        log.close()
    print(f"Room finished after {result.attempts} attempts: "
          f"{result.solutions_found}/{result.num_solutions} solutions. Log: {path}")  # fmt: skip
    return 0
