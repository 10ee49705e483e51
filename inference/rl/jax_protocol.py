"""The RL protocol of section 3.3.4.1 as pure JAX functions, for learners jitted whole.

The same schedule as the SB3 path's gym wrapper (`studies.openlock.rl_protocol.TrialSchedule`),
restated over arrays so that it runs inside a compiled iteration and vmaps over agents, each
with its own rooms, sizes and progress: a run has one or two *parts* (transfer: the 3-lever
source rooms, then the 4-lever target rooms), a part plays ``iterations`` loops over its rooms
in the agent's order, one *trial* per room, and a trial ends when the env says the room is
finished (every solution found, or the attempt limit reached). Each trial's attempts, fraction
of solutions found and reward per attempt are recorded.

The env is passed in (`JaxEnv`: the study wires OpenLock's `sims.openlock.jax_core` into it),
so this module knows nothing of OpenLock. As in the SB3 path, the observation returned after
an attempt ends is already the next attempt's first (same-step reset), and after the trial
that ends a part nothing moves (`Schedule.part_over`) until `next_part`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class JaxEnv(NamedTuple):
    """An episodic env of trials as pure functions.

    ``config`` is the agent's env settings, a pytree; ``outcome`` any object with ``reward``,
    ``attempt_done``, ``room_finished``, ``attempts`` and ``solutions_found``.

    Attributes
    ----------
    start_trial : callable
        (room, config) -> env state.
    step : callable
        (env state, action) -> (state, outcome).
    observe : callable
        env state -> observation.
    num_solutions : callable
        env state -> the room's number of solutions.
    """

    start_trial: Callable[[jax.Array, Any], Any]  # (room, config) -> env state
    step: Callable[[Any, jax.Array], tuple[Any, Any]]  # (env state, action) -> (state, outcome)
    observe: Callable[[Any], jax.Array]  # env state -> observation
    num_solutions: Callable[[Any], jax.Array]  # env state -> the room's number of solutions


class Schedule(NamedTuple):
    """One agent's protocol: its rooms per part, where it is, and the trials recorded.

    Attributes
    ----------
    rooms : jax.Array
        (parts, max rooms) int32, the agent's order; padding unused.
    num_rooms : jax.Array
        (parts,) int32.
    num_parts : jax.Array
        int32: 1 (baseline) or 2 (transfer).
    iterations : jax.Array
        int32, per part.
    part : jax.Array
        int32, the part in play.
    trial : jax.Array
        int32, the trial in play within the part.
    trial_reward : jax.Array
        float32, the reward of the trial in play so far.
    attempts : jax.Array
        (parts, max trials) int32, per recorded trial.
    found : jax.Array
        (parts, max trials) int32, solutions found.
    solutions : jax.Array
        (parts, max trials) int32, the room's solutions.
    reward : jax.Array
        (parts, max trials) float32, the trial's total reward (exact: the rewards are
        multiples of 0.5 far below 2**23).
    part_over : jax.Array
        bool: every trial of the part is recorded.
    finished : jax.Array
        bool: every part is over.
    steps : jax.Array
        (parts,) int32, env steps played in each part.
    """

    rooms: jax.Array  # (parts, max rooms) int32, the agent's order; padding unused
    num_rooms: jax.Array  # (parts,) int32
    num_parts: jax.Array  # int32: 1 (baseline) or 2 (transfer)
    iterations: jax.Array  # int32, per part
    part: jax.Array  # int32, the part in play
    trial: jax.Array  # int32, the trial in play within the part
    trial_reward: jax.Array  # float32, reward of the trial in play so far
    attempts: jax.Array  # (parts, max trials) int32, per recorded trial
    found: jax.Array  # (parts, max trials) int32, solutions found
    solutions: jax.Array  # (parts, max trials) int32, the room's solutions
    reward: jax.Array  # (parts, max trials) float32, the trial's total reward (exact: the
    # rewards are multiples of 0.5 far below 2**23)
    part_over: jax.Array  # bool: every trial of the part is recorded
    finished: jax.Array  # bool: every part is over
    steps: jax.Array  # (parts,) int32, env steps played in each part


def new_schedule(
    parts: list[list[int]], iterations: int, max_parts: int, max_rooms: int, max_iterations: int
) -> Schedule:
    """Make a fresh schedule of ``parts``, padded so that schedules of different agents stack.

    Parameters
    ----------
    parts : list of list of int
        The room indices of the env per part, in play order.
    iterations : int
        Loops over its rooms per part.
    max_parts : int
        The parts every stacked schedule has room for.
    max_rooms : int
        The rooms per part every stacked schedule has room for.
    max_iterations : int
        The iterations every stacked schedule has room for.

    Returns
    -------
    Schedule
        The schedule at its first trial (numpy arrays).

    Raises
    ------
    ValueError
        When a count is outside 1 and its maximum.
    """
    if not 1 <= len(parts) <= max_parts:
        raise ValueError(f"schedule: {len(parts)} parts, expected 1 to {max_parts}")
    if not 1 <= iterations <= max_iterations:
        raise ValueError(f"schedule: {iterations} iterations, expected 1 to {max_iterations}")
    rooms = np.zeros((max_parts, max_rooms), np.int32)
    for index, part in enumerate(parts):
        if not 1 <= len(part) <= max_rooms:
            raise ValueError(f"schedule: part {index} has {len(part)} rooms (1 to {max_rooms})")
        rooms[index, : len(part)] = part
    trials = (max_parts, max_iterations * max_rooms)
    zero = np.zeros((), np.int32)
    return Schedule(
        rooms=rooms,
        num_rooms=np.array([len(p) for p in parts] + [1] * (max_parts - len(parts)), np.int32),
        num_parts=np.int32(len(parts)),
        iterations=np.int32(iterations),
        part=zero,
        trial=zero,
        trial_reward=np.float32(0),
        attempts=np.zeros(trials, np.int32),
        found=np.zeros(trials, np.int32),
        solutions=np.ones(trials, np.int32),
        reward=np.zeros(trials, np.float32),
        part_over=np.bool_(False),
        finished=np.bool_(False),
        steps=np.zeros(max_parts, np.int32),
    )


def current_room(schedule: Schedule) -> jax.Array:
    """Return the room of the trial in play.

    Parameters
    ----------
    schedule : Schedule
        The agent's schedule.

    Returns
    -------
    jax.Array
        The room index, int32.
    """
    part = schedule.part
    return schedule.rooms[part, schedule.trial % schedule.num_rooms[part]]


def iteration(schedule: Schedule) -> jax.Array:
    """Return the iteration (within its part) of the trial in play.

    Parameters
    ----------
    schedule : Schedule
        The agent's schedule.

    Returns
    -------
    jax.Array
        The iteration, int32.
    """
    return schedule.trial // schedule.num_rooms[schedule.part]


def begin(env: JaxEnv, config, schedule: Schedule):
    """Open the schedule's current trial.

    Parameters
    ----------
    env : JaxEnv
        The env.
    config : Any
        The agent's env settings.
    schedule : Schedule
        The agent's schedule.

    Returns
    -------
    Any
        The env state at the trial's start.
    """
    return env.start_trial(current_room(schedule), config)


def tree_where(condition, new, old):
    """Pick ``new`` where ``condition`` holds, else ``old``, leaf by leaf of two like pytrees."""
    return jax.tree.map(lambda a, b: jnp.where(condition, a, b), new, old)


class StepResult(NamedTuple):
    """What one step gives the learner.

    Attributes
    ----------
    observation : jax.Array
        The next observation (a new attempt's or trial's first after one ended).
    reward : jax.Array
        The step's reward (0 when the step was not played).
    terminated : jax.Array
        The attempt ended (an episode of the learner).
    live : jax.Array
        The step was played (False once the part is over: nothing moved).
    """

    observation: (
        jax.Array
    )  # the next observation (a new attempt's or trial's first after one ended)
    reward: jax.Array
    terminated: jax.Array  # the attempt ended (an episode of the learner)
    live: jax.Array  # the step was played (False once the part is over: nothing moved)


def schedule_step(env: JaxEnv, config, schedule: Schedule, env_state, action):
    """Play ``action``; record the trial it ends and open the next one (or mark the part over).

    Parameters
    ----------
    env : JaxEnv
        The env.
    config : Any
        The agent's env settings.
    schedule : Schedule
        The agent's schedule.
    env_state : Any
        The env state.
    action : jax.Array
        The learner's action.

    Returns
    -------
    schedule : Schedule
        The schedule after the step.
    env_state : Any
        The env state after it.
    result : StepResult
        What the learner sees.
    """
    live = ~(schedule.part_over | schedule.finished)
    stepped, outcome = env.step(env_state, action)
    trial_reward = schedule.trial_reward + outcome.reward
    trial_over = live & outcome.attempt_done & outcome.room_finished
    part, trial = schedule.part, schedule.trial

    def record(array, value):  # one element written (or rewritten as it was): no array copy
        return array.at[part, trial].set(jnp.where(trial_over, value, array[part, trial]))

    next_trial = trial + 1
    part_over = trial_over & (next_trial >= schedule.iterations * schedule.num_rooms[part])
    after = schedule._replace(
        attempts=record(schedule.attempts, outcome.attempts),
        found=record(schedule.found, outcome.solutions_found),
        solutions=record(schedule.solutions, env.num_solutions(stepped)),
        reward=record(schedule.reward, trial_reward),
        trial=jnp.where(trial_over & ~part_over, next_trial, trial),
        trial_reward=jnp.where(
            trial_over, 0.0, jnp.where(live, trial_reward, schedule.trial_reward)
        ),
        part_over=schedule.part_over | part_over,
        steps=schedule.steps.at[part].add(live),
    )
    opened = tree_where(trial_over & ~part_over, begin(env, config, after), stepped)
    env_state = tree_where(live, opened, env_state)
    result = StepResult(
        env.observe(env_state), outcome.reward * live, outcome.attempt_done & live, live
    )
    return after, env_state, result


def next_part(env: JaxEnv, config, schedule: Schedule, env_state):
    """Move on after a part is over: to the next part's first trial, or finish the schedule.

    Nothing changes while the part is not over.

    Parameters
    ----------
    env : JaxEnv
        The env.
    config : Any
        The agent's env settings.
    schedule : Schedule
        The agent's schedule.
    env_state : Any
        The env state.

    Returns
    -------
    schedule : Schedule
        The schedule after the move.
    env_state : Any
        The env state that opens the next part's first trial (or as it was).
    """
    more = schedule.part_over & (schedule.part + 1 < schedule.num_parts)
    moved = schedule._replace(
        part=schedule.part + 1, trial=jnp.int32(0), part_over=jnp.bool_(False)
    )
    after = tree_where(more, moved, schedule)
    after = after._replace(finished=schedule.finished | (schedule.part_over & ~more))
    env_state = tree_where(more, begin(env, config, after), env_state)
    return after, env_state


def part_records(schedule, part: int) -> dict[str, np.ndarray]:
    """Return one agent's recorded trials of ``part``.

    Parameters
    ----------
    schedule : Schedule
        A host-side schedule of numpy arrays.
    part : int
        The part.

    Returns
    -------
    dict
        ``attempts``, ``solutions_found`` (a fraction), ``reward_per_attempt`` per trial,
        and ``steps``.
    """
    count = int(schedule.iterations) * int(schedule.num_rooms[part])
    attempts = np.asarray(schedule.attempts[part, :count])
    found = np.asarray(schedule.found[part, :count]) / np.asarray(schedule.solutions[part, :count])
    reward = np.asarray(schedule.reward[part, :count], np.float64) / np.maximum(attempts, 1)
    return {
        "attempts": attempts,
        "solutions_found": found,
        "reward_per_attempt": reward,
        "steps": int(schedule.steps[part]),
    }
