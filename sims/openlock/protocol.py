"""Room sequences for OpenLock agents: the human protocol's conditions, a runner and its action log.

`run_rooms` plays an agent through rooms in order (one trial each) and returns the attempts per
room; it is the same loop for a person at the terminal (`howwhy openlock play`), the causal
learner and any other agent. Every action can be logged as one JSON line (`ActionLog`).

An agent is any object with ``act(observation, info) -> action``; it may also define
``begin_room(observation, info)``, ``update(action, observation, reward, terminated, info)``
and ``end_room(info)``. It sees what the env shows (observations incl. lever colours, rewards,
``info``), never the room's solutions.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from howwhy.sims.openlock.env import OpenLockEnv
from howwhy.sims.openlock.names import (
    CONDITIONS,
    FOUR_LEVER_ROOMS,
    HUMAN_ATTEMPT_LIMIT,
    HUMAN_TRANSFER_ROOM,
    THREE_LEVER_ROOMS,
    action_name,
)


def condition_rooms(condition: str, rng: np.random.Generator) -> list[tuple[str, int]]:
    """Return the (schema, room) sequence of an agent in a human-protocol condition (section 3.3.1).

    Baselines: the five 4-lever rooms of the schema in random order. Transfer ``A-B``: the six
    3-lever rooms of schema A in random order, then room 7 with schema B.

    Parameters
    ----------
    condition : str
        One of `names.CONDITIONS`, for example "CE4" or "CC3-CE4".
    rng : numpy.random.Generator
        Draws the room order.

    Returns
    -------
    list of (str, int)
        The rooms in the order the agent plays them.

    Raises
    ------
    ValueError
        Naming the known conditions, for an unknown one.
    """
    if condition not in CONDITIONS:
        raise ValueError(f"condition: unknown {condition!r} (known: {', '.join(CONDITIONS)})")
    if "-" not in condition:
        return [(condition, int(r)) for r in rng.permutation(FOUR_LEVER_ROOMS)]
    train, test = condition.split("-")
    return [(train, int(r)) for r in rng.permutation(THREE_LEVER_ROOMS)] + [
        (test, HUMAN_TRANSFER_ROOM)
    ]


class ActionLog:
    """Writes one JSON object per action to a JSON Lines file (the agents' and people's logs).

    Keys: time (ISO-8601 UTC), elapsed_s, agent, room_index, schema, room, attempt, step,
    action, action_name, reward, state_changed, terminated, solution, new_solution,
    solutions_found, room_finished.

    Parameters
    ----------
    path : str or pathlib.Path
        The file; lines are appended to what it holds.
    agent : str
        The agent's name, written on every line.
    """

    def __init__(self, path: str | Path, agent: str):
        self.path = Path(path)
        self.agent = agent
        self._file = self.path.open("a", encoding="utf-8")
        self._started = time.perf_counter()

    def write(
        self, room_index: int, step: int, action: int, reward, terminated, info: dict
    ) -> None:
        """Append one action's line and flush it, so that an interrupted run keeps every line.

        Parameters
        ----------
        room_index : int
            The room's place in the agent's sequence.
        step : int
            The action's step within the attempt.
        action : int
            The action.
        reward : float
            What it paid.
        terminated : bool
            Whether it ended the attempt.
        info : dict
            The env's ``info`` after the action.
        """
        record = {
            "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "elapsed_s": round(time.perf_counter() - self._started, 4),
            "agent": self.agent,
            "room_index": room_index,
            "schema": info["schema"],
            "room": info["room"],
            "attempt": info["attempts"] - (1 if terminated else 0),
            "step": step,
            "action": int(action),
            "action_name": action_name(int(action)),
            "reward": float(reward),
            "state_changed": info["state_changed"],
            "terminated": bool(terminated),
            "solution": info.get("solution", -1),
            "new_solution": info.get("new_solution", False),
            "solutions_found": [list(s) for s in info["solutions_found"]],
            "room_finished": info["room_finished"],
        }
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()

    def close(self) -> None:
        """Close the file."""
        self._file.close()


@dataclass
class RoomResult:
    """How one agent did in one room (one trial).

    Attributes
    ----------
    schema : str
        The room's causal schema.
    room : int
        The room number.
    attempts : int
        The attempts the trial took.
    solutions_found : int
        The solutions found.
    num_solutions : int
        The solutions the room has.
    """

    schema: str
    room: int
    attempts: int
    solutions_found: int
    num_solutions: int

    @property
    def solved(self) -> bool:
        """Whether every solution of the room was found."""
        return self.solutions_found == self.num_solutions


def run_rooms(
    agent,
    rooms,
    attempt_limit: int = HUMAN_ATTEMPT_LIMIT,
    reward_strategy: str = "U",
    physics: bool = False,
    log: ActionLog | None = None,
    seed: int | None = None,
) -> list[RoomResult]:
    """Play an agent through rooms, one trial per room, in order.

    Parameters
    ----------
    agent : object
        Has ``act(observation, info) -> action``, and may have ``begin_room``, ``update`` and
        ``end_room`` (see the module's description).
    rooms : sequence of (str, int)
        The (schema, room) pairs.
    attempt_limit : int
        The attempts each trial allows.
    reward_strategy : str
        The rewards the agent sees (see `rewards`).
    physics : bool
        Run every action in the pymunk world too (see `OpenLockEnv`).
    log : ActionLog, optional
        Where to write every action.
    seed : int, optional
        Seeds the env at the first room.

    Returns
    -------
    list of RoomResult
        One per room, in order.
    """
    env = OpenLockEnv(
        rooms[0][0],
        rooms[0][1],
        physics=physics,
        attempt_limit=attempt_limit,
        reward_strategy=reward_strategy,
    )
    results = []
    for index, (schema, room) in enumerate(rooms):
        options = {"schema": schema, "room": room, "attempt_limit": attempt_limit}
        observation, info = env.reset(seed=seed if index == 0 else None, options=options)
        if hasattr(agent, "begin_room"):
            agent.begin_room(observation, info)
        step = 0
        while True:
            action = agent.act(observation, info)
            observation, reward, terminated, _, info = env.step(action)
            if log is not None:
                log.write(index, step, action, reward, terminated, info)
            if hasattr(agent, "update"):
                agent.update(action, observation, reward, terminated, info)
            step = 0 if terminated else step + 1
            if terminated:
                if info["room_finished"]:
                    break
                observation, info = env.reset()
        if hasattr(agent, "end_room"):
            agent.end_room(info)
        results.append(
            RoomResult(
                schema,
                int(room),
                info["attempts"],
                len(info["solutions_found"]),
                info["num_solutions"],
            )
        )
    env.close()
    return results
