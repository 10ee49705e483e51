"""Exact finite-state machine of an OpenLock room over integer state, compiled to lookup tables.

State is one integer: bit i (0-6) is 1 when the lever at position i is pushed, bit 7 when the
door is open. The door's lock and every lever's lock are functions of the lever bits given by
the schema, so the whole room is ``2**8`` states x 15 actions: `compile_room` tabulates the
transition once, and both the single core here and the batched core step by table lookup.

Actions: 0-6 push the lever at position i, 7-13 pull the lever at position i - 7, 14 push the
door. An attempt is at most ``schema.attempt_length`` actions (3) and ends early when the door
opens; then levers return to pulled and the door to locked. A room ("trial") is finished when
every solution has been found or ``attempt_limit`` attempts were made.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache
from numbers import Integral
from typing import NamedTuple

import numpy as np

from howwhy.sims.openlock.checks import whole_number
from howwhy.sims.openlock.names import NUM_ACTIONS, NUM_POSITIONS, PUSH_DOOR
from howwhy.sims.openlock.rooms import Room, get_room
from howwhy.sims.openlock.schemas import DOOR, Schema, get_schema

OPEN_BIT = 1 << NUM_POSITIONS  # bit 7
NUM_STATES = 1 << (NUM_POSITIONS + 1)  # 256
OBS_SIZE = 2 * NUM_POSITIONS + 2  # 16
SLOT_EMPTY = 15  # an attempt's action sequence is coded in base 16, empty slots are 15


def check_action(action, source: str = "action") -> int:
    """Check an action index.

    Parameters
    ----------
    action : int, numpy.integer or 0-d integer array
        The action, 0-14 (what SB3 and ``action_space.sample()`` give passes too).
    source : str
        Where it came from, for the error.

    Returns
    -------
    int
        The action as a Python int in 0..14.

    Raises
    ------
    ValueError
        Naming ``source``, for anything else (a float, even 3.0; a string; a bool) or an index
        out of range.
    """
    if type(action) is not int:  # the common case costs one type() call
        action = _action_index(action, source)
    if 0 <= action < NUM_ACTIONS:
        return action
    raise ValueError(f"{source}: {action!r} is out of range (actions are 0-{NUM_ACTIONS - 1})")


def _action_index(action, source: str) -> int:
    if isinstance(action, np.integer):  # what SB3 and action_space.sample() give
        return int(action)
    if isinstance(action, np.ndarray) and action.ndim == 0:
        action = action[()]
    if isinstance(action, Integral) and not isinstance(action, bool):
        return int(action)
    raise ValueError(
        f"{source}: {action!r} is a {type(action).__name__}, not an action index "
        f"(an integer 0-{NUM_ACTIONS - 1})"
    )


def sequence_code(actions, length: int) -> int:
    """Return the base-16 code of an action sequence (slot k holds action k, empty slots 15).

    Parameters
    ----------
    actions : sequence of int
        Up to ``length`` actions.
    length : int
        The attempt length (the code's number of slots).

    Returns
    -------
    int
        The code, an index into `RoomTables.solution_index` and `RoomTables.prefix_mask`.
    """
    code = 16**length - 1
    for k, action in enumerate(actions):
        code += (action - SLOT_EMPTY) * 16**k
    return code


@dataclass(frozen=True)
class RoomTables:
    """Everything about one (schema, room) pair, tabulated for constant-time stepping.

    Attributes
    ----------
    schema : Schema
        The room's causal schema.
    room : Room
        The room configuration.
    next_state : numpy.ndarray
        (256, 15) int16: the state after each action.
    changed : numpy.ndarray
        (256, 15) bool: the action moved something.
    door_unlocked : numpy.ndarray
        (256,) bool.
    observation : numpy.ndarray
        (256, 16) int8 observation of each state (see `OpenLockCore.observe`).
    solutions : tuple of tuple of int
        The solutions as action-index sequences, in canonical order.
    solution_index : numpy.ndarray
        (16**L,) int16: the solution number of a sequence code, or -1.
    prefix_mask : numpy.ndarray
        (16**L,) int32: bit j set when the code is a proper prefix of solution j.
    """

    schema: Schema
    room: Room
    next_state: np.ndarray  # (256, 15) int16: the state after each action
    changed: np.ndarray  # (256, 15) bool: the action moved something
    door_unlocked: np.ndarray  # (256,) bool
    observation: np.ndarray  # (256, 16) int8, see `observe`
    solutions: tuple[tuple[int, ...], ...]  # action-index sequences, in canonical order
    solution_index: np.ndarray  # (16**L,) int16: solution number of a sequence code, or -1
    prefix_mask: np.ndarray  # (16**L,) int32: bit j set when code is a proper prefix of solution j

    @property
    def attempt_length(self) -> int:
        """The most actions an attempt takes (the schema's)."""
        return self.schema.attempt_length

    @property
    def num_solutions(self) -> int:
        """The number of solutions the room has."""
        return len(self.solutions)


def _lever_free(schema: Schema, role: str, pushed_roles: set[str]) -> bool:
    node = schema.nodes[role]
    if not node.parents:
        return True
    hits = [p in pushed_roles for p in node.parents]
    return any(hits) if node.gate == "any" else all(hits)


def _transition(schema: Schema, room: Room, state: int, action: int) -> int:
    if state & OPEN_BIT:
        return state  # an open door ends the attempt: nothing moves any more
    pushed_roles = {r for i, r in enumerate(room.roles) if r is not None and state >> i & 1}
    if action == PUSH_DOOR:
        return state | OPEN_BIT if _lever_free(schema, DOOR, pushed_roles) else state
    position = action % NUM_POSITIONS
    role = room.roles[position]
    if role is None or not _lever_free(schema, role, pushed_roles):
        return state  # inactive and locked levers never move
    bit = 1 << position
    return state | bit if action < NUM_POSITIONS else state & ~bit


def _opens(schema: Schema, room: Room, actions) -> bool:
    state = 0
    for action in actions:
        state = _transition(schema, room, state, action)
    return bool(state & OPEN_BIT)


def _enumerate_solutions(schema: Schema, room: Room) -> tuple[tuple[int, ...], ...]:
    """Minimal push sequences that open the door: every action moves something, none is spare."""
    pushes = [i for i, r in enumerate(room.roles) if r is not None] + [PUSH_DOOR]
    found = []
    for length in range(1, schema.attempt_length + 1):
        for actions in itertools.product(pushes, repeat=length):
            if actions[-1] != PUSH_DOOR or not _opens(schema, room, actions):
                continue
            shorter = (actions[:k] + actions[k + 1 :] for k in range(length - 1))
            if not any(_opens(schema, room, s) for s in shorter):
                found.append(actions)
    return tuple(found)


@lru_cache(maxsize=256)
def _compile(schema: Schema, room: Room) -> RoomTables:
    room_roles = {r for r in room.roles if r is not None}
    if room_roles != set(schema.roles):
        raise ValueError(
            f"schema {schema.name} has lever roles {sorted(schema.roles)} but room {room.name} "
            f"assigns {sorted(room_roles)}"
        )
    next_state = np.zeros((NUM_STATES, NUM_ACTIONS), dtype=np.int16)
    for state in range(NUM_STATES):
        for action in range(NUM_ACTIONS):
            next_state[state, action] = _transition(schema, room, state, action)
    states = np.arange(NUM_STATES)
    door_unlocked = next_state[:, PUSH_DOOR] != states
    door_unlocked |= (states & OPEN_BIT) > 0
    observation = np.zeros((NUM_STATES, OBS_SIZE), dtype=np.int8)
    observation[:, :NUM_POSITIONS] = (states[:, None] >> np.arange(NUM_POSITIONS)) & 1
    observation[:, NUM_POSITIONS : 2 * NUM_POSITIONS] = np.array(room.active, dtype=np.int8)
    observation[:, 2 * NUM_POSITIONS] = door_unlocked
    observation[:, 2 * NUM_POSITIONS + 1] = (states & OPEN_BIT) > 0
    solutions = _enumerate_solutions(schema, room)
    length = schema.attempt_length
    solution_index = np.full(16**length, -1, dtype=np.int16)
    prefix_mask = np.zeros(16**length, dtype=np.int32)
    for number, solution in enumerate(solutions):
        solution_index[sequence_code(solution, length)] = number
        for k in range(1, len(solution)):
            prefix_mask[sequence_code(solution[:k], length)] |= 1 << number
    for array in (next_state, observation, solution_index, prefix_mask):
        array.setflags(write=False)
    changed = next_state != states[:, None]
    changed.setflags(write=False)
    door_unlocked.setflags(write=False)
    return RoomTables(
        schema,
        room,
        next_state,
        changed,
        door_unlocked,
        observation,
        solutions,
        solution_index,
        prefix_mask,
    )


def compile_room(schema: str | Schema = "CE4", room: int | Room = 7) -> RoomTables:
    """Tabulate ``schema`` in ``room`` (cached).

    Parameters
    ----------
    schema : str or Schema
        A built-in schema's name (see `schemas.get_schema`) or a Schema.
    room : int or Room
        A room number 1-16 or a Room.

    Returns
    -------
    RoomTables
        The room's lookup tables, read-only.

    Raises
    ------
    ValueError
        For an unknown name or number, or a room whose lever roles are not the schema's.
    """
    return _compile(get_schema(schema), get_room(room))


class Outcome(NamedTuple):
    """What one action did.

    Attributes
    ----------
    changed : bool
        The action moved a lever or the door.
    unlocked : bool
        The door went from locked to unlocked.
    opened : bool
        The door opened.
    prefix : bool
        The attempt so far is a proper prefix of a solution of the room.
    prefix_new : bool
        ... of a solution not found yet in this trial.
    solution : int
        The index of the solution the attempt completed, or -1.
    new_solution : bool
        ... and it had not been found before in this trial.
    attempt_done : bool
        The attempt ended with this action (the room's state was reset).
    room_finished : bool
        All solutions found, or the attempt limit reached.
    state : int
        The state the action reached (before the reset that ends an attempt).
    """

    changed: bool  # the action moved a lever or the door
    unlocked: bool  # the door went from locked to unlocked
    opened: bool  # the door opened
    prefix: bool  # the attempt so far is a proper prefix of a solution of the room
    prefix_new: bool  # ... of a solution not found yet in this trial
    solution: int  # index of the solution the attempt completed, or -1
    new_solution: bool  # ... and it had not been found before in this trial
    attempt_done: bool  # the attempt ended with this action (room state reset)
    room_finished: bool  # all solutions found, or the attempt limit reached
    state: int  # the state the action reached (before the reset that ends an attempt)


_new_outcome = tuple.__new__  # builds an Outcome without NamedTuple's keyword handling


class Attempt(NamedTuple):
    """The record of one finished attempt.

    Attributes
    ----------
    actions : tuple of int
        The attempt's actions.
    changed : tuple of bool
        Whether each moved something.
    solution : int
        The solution the attempt completed, or -1 when the door did not open with one.
    """

    actions: tuple[int, ...]
    changed: tuple[bool, ...]
    solution: int  # -1 when the door did not open with a solution


class OpenLockCore:
    """One OpenLock trial: state, attempts, solutions found. No rewards, no rendering.

    Parameters
    ----------
    schema : str or Schema
        The room's causal schema (see `compile_room`).
    room : int or Room
        The room configuration.
    attempt_limit : int
        The attempts the trial allows.
    """

    def __init__(self, schema: str | Schema = "CE4", room: int | Room = 7, attempt_limit: int = 30):
        self.configure(schema, room, attempt_limit)

    def configure(self, schema, room, attempt_limit: int) -> None:
        """Switch to ``schema`` in ``room`` and start a fresh trial.

        Parameters
        ----------
        schema : str or Schema
            The room's causal schema (see `compile_room`).
        room : int or Room
            The room configuration.
        attempt_limit : int
            The attempts the trial allows.

        Raises
        ------
        ValueError
            For an unknown schema or room, or an attempt limit that is not a whole number.
        """
        attempt_limit = whole_number(attempt_limit, "attempt_limit")
        self.tables = compile_room(schema, room)
        self.attempt_limit = attempt_limit
        # one tuple per (state, action), Python ints and bools: the fastest lookup there is
        next_state = self.tables.next_state.ravel().tolist()
        unlocked = self.tables.door_unlocked.tolist()
        self._transitions = [
            (
                after,
                after != before,
                bool(after & OPEN_BIT > before & OPEN_BIT),
                unlocked[after] > unlocked[before],
            )
            for before, after in zip(
                np.repeat(np.arange(NUM_STATES), NUM_ACTIONS).tolist(), next_state, strict=True
            )
        ]
        self._num_solutions = self.tables.num_solutions
        self._solution_index = self.tables.solution_index.tolist()
        self._prefix_mask = self.tables.prefix_mask.tolist()
        self._unlocked = self.tables.door_unlocked.tolist()
        self._length = self.tables.attempt_length
        self._weights = [16**k for k in range(self._length)]
        self.start_trial()

    def start_trial(self) -> None:
        """Start a fresh trial: no attempts, no solutions found."""
        self.attempts: list[Attempt] = []
        self.found: list[int] = []  # solution indices in the order they were found
        self._found_mask = 0
        self._finished = False
        self.start_attempt()

    def start_attempt(self) -> None:
        """Levers pulled, door locked; a partial attempt is dropped without being counted."""
        self.state = 0
        self.actions: list[int] = []
        self._changed: list[bool] = []
        self._code = 16**self._length - 1

    @property
    def room_finished(self) -> bool:
        """Every solution found, or ``attempt_limit`` attempts made."""
        return self._finished

    @property
    def solutions_found(self) -> list[tuple[int, ...]]:
        """The solutions found in this trial, as action sequences, in the order found."""
        return [self.tables.solutions[i] for i in self.found]

    @property
    def door_unlocked(self) -> bool:
        """Whether the door is unlocked in the current state."""
        return self._unlocked[self.state]

    def observe(self) -> np.ndarray:
        """Return the 16-bit observation: pushed levers, active colours, door unlocked, door open.

        Returns
        -------
        numpy.ndarray
            (16,) int8, a copy.
        """
        return self.tables.observation[self.state].copy()

    def step(self, action: int) -> Outcome:
        """Apply one action of the attempt.

        Parameters
        ----------
        action : int
            The action, an int 0-14 (checked by the caller: `check_action`).

        Returns
        -------
        Outcome
            What the action did.

        Raises
        ------
        RuntimeError
            When the trial is finished.
        """
        if self._finished:
            raise RuntimeError("the trial is finished; call start_trial() or configure()")
        after, changed, opened, unlocked = self._transitions[self.state * NUM_ACTIONS + action]
        self.state = after
        actions = self.actions
        code = self._code + (action - SLOT_EMPTY) * self._weights[len(actions)]
        self._code = code
        actions.append(action)
        self._changed.append(changed)
        prefix = self._prefix_mask[code]
        found_mask = self._found_mask
        solution, new = -1, False
        if opened:
            solution = self._solution_index[code]
            new = solution >= 0 and not found_mask >> solution & 1
            if new:
                self.found.append(solution)
                self._found_mask = found_mask | 1 << solution
        done = opened or len(actions) == self._length
        if done:
            self.attempts.append(Attempt(tuple(actions), tuple(self._changed), solution))
            self._finished = (
                len(self.found) == self._num_solutions or len(self.attempts) >= self.attempt_limit
            )
            self.start_attempt()
        return _new_outcome(
            Outcome,
            (
                changed,
                unlocked,
                opened,
                prefix != 0,
                prefix & ~found_mask != 0,
                solution,
                new,
                done,
                self._finished,
                after,
            ),
        )
