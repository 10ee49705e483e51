"""Batched OpenLock: many independent trials stepped at once with numpy, and a gymnasium VectorEnv.

Every env ``i`` plays room ``room_of[i]`` out of a stack of compiled (schema, room) tables, so a
batch may mix rooms and schemas (they must share the attempt length). One `step` is a handful
of fancy-indexing operations over the whole batch: transition, sequence code, solution lookup,
reward table, and the resets of attempts and trials that ended.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from howwhy.sims.openlock.checks import whole_number
from howwhy.sims.openlock.core import OBS_SIZE, OPEN_BIT, SLOT_EMPTY, compile_room
from howwhy.sims.openlock.names import NUM_ACTIONS
from howwhy.sims.openlock.rewards import RewardValues, check_strategy, flag_index, reward_table


class BatchedOpenLock:
    """``num_envs`` independent OpenLock trials, stepped together.

    Parameters
    ----------
    configs : sequence of (str or Schema, int or Room)
        The rooms an env may play, as (schema, room) pairs (see `core.compile_room`); they must
        share the attempt length.
    num_envs : int
        The number of trials.
    attempt_limit : int
        The attempts each trial allows.
    reward_strategy : str
        One of the reward strategies of section 3.3.3.1 (see `rewards.STRATEGIES`).
    reward_values : RewardValues or dict, optional
        The rewards' values (default: `RewardValues()`).
    room_of : array_like of int, optional
        (num_envs,) the index into ``configs`` each env plays (default: all the first).

    Raises
    ------
    ValueError
        For an empty ``configs``, rooms of different attempt lengths, an unknown strategy, a
        count that is not a whole number, or ``room_of`` out of range.
    """

    def __init__(
        self,
        configs=(("CE4", 7),),
        num_envs: int = 1,
        attempt_limit: int = 30,
        reward_strategy: str = "U",
        reward_values: RewardValues | dict | None = None,
        room_of=None,
    ):
        tables = [compile_room(schema, room) for schema, room in configs]
        if not tables:
            raise ValueError("BatchedOpenLock: configs is empty")
        lengths = {t.attempt_length for t in tables}
        if len(lengths) > 1:
            raise ValueError(f"BatchedOpenLock: rooms with different attempt lengths {lengths}")
        self.tables = tables
        self.num_envs = whole_number(num_envs, "num_envs")
        self.attempt_limit = whole_number(attempt_limit, "attempt_limit")
        self.length = lengths.pop()
        self._next = np.stack([t.next_state for t in tables]).astype(np.int32)
        self._unlocked = np.stack([t.door_unlocked for t in tables])
        self._observation = np.stack([t.observation for t in tables])
        self._solution_index = np.stack([t.solution_index for t in tables]).astype(np.int32)
        self._prefix_mask = np.stack([t.prefix_mask for t in tables])
        self._all_found = np.array([(1 << t.num_solutions) - 1 for t in tables], dtype=np.int32)
        self._weights = (16 ** np.arange(self.length)).astype(np.int32)
        self.reward_strategy = check_strategy(reward_strategy)
        self._rewards = reward_table(reward_strategy, reward_values)
        room_of = np.zeros(self.num_envs, dtype=np.int32) if room_of is None else room_of
        self.room_of = np.asarray(room_of, dtype=np.int32).copy()
        if self.room_of.shape != (self.num_envs,) or not (
            (self.room_of >= 0).all() and (self.room_of < len(tables)).all()
        ):
            raise ValueError(
                f"room_of must be {self.num_envs} indices into configs (0-{len(tables) - 1})"
            )
        self.reset()

    def reset(self, mask=None) -> np.ndarray:
        """Start fresh trials: levers pulled, door locked, no attempts, no solutions found.

        Parameters
        ----------
        mask : array_like of bool, optional
            (num_envs,) the envs to reset (default: all).

        Returns
        -------
        numpy.ndarray
            (num_envs, 16) int8 observations of every env.
        """
        mask = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        if not hasattr(self, "state"):
            n = self.num_envs
            self.state = np.zeros(n, dtype=np.int32)
            self.step_in_attempt = np.zeros(n, dtype=np.int32)
            self.code = np.zeros(n, dtype=np.int32)
            self.found = np.zeros(n, dtype=np.int32)  # bit j: solution j found in this trial
            self.attempts = np.zeros(n, dtype=np.int32)
        self.state[mask] = 0
        self.step_in_attempt[mask] = 0
        self.code[mask] = 16**self.length - 1
        self.found[mask] = 0
        self.attempts[mask] = 0
        return self.observe()

    def observe(self) -> np.ndarray:
        """Return every env's current observation.

        Returns
        -------
        numpy.ndarray
            (num_envs, 16) int8, as `core.OpenLockCore.observe` gives for one.
        """
        return self._observation[self.room_of, self.state]

    def step(self, actions: np.ndarray):
        """Step every env by one action.

        Envs whose attempt ended are reset (and start a new trial when their room finished), so
        `observe` afterwards gives the next attempt's first observation.

        Parameters
        ----------
        actions : numpy.ndarray
            (num_envs,) integer actions, 0-14.

        Returns
        -------
        final_obs : numpy.ndarray
            (num_envs, 16) each env's observation right after its action.
        reward : numpy.ndarray
            (num_envs,) the reward strategy's values.
        attempt_done : numpy.ndarray
            (num_envs,) bool, the attempt ended.
        room_finished : numpy.ndarray
            (num_envs,) bool, the trial ended (every solution found or the attempt limit reached).
        solution : numpy.ndarray
            (num_envs,) the solution the attempt completed, or -1.

        Raises
        ------
        ValueError
            For actions of the wrong shape or dtype (floats, even 1.0; bools), or out of range.
        """
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"actions: shape {actions.shape}, expected ({self.num_envs},)")
        if actions.dtype.kind != "i":
            if actions.dtype.kind != "u":  # floats (even 1.0), bools, strings
                raise ValueError(
                    f"actions: dtype {actions.dtype}, expected integers (0-{NUM_ACTIONS - 1})"
                )
            actions = actions.astype(np.int64)  # unsigned would turn the sequence code float
        bad = (actions < 0) | (actions >= NUM_ACTIONS)
        if bad.any():
            index = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"actions[{index}] = {actions[index]} is out of range (0-{NUM_ACTIONS - 1})"
            )
        room, before = self.room_of, self.state
        after = self._next[room, before, actions]
        code = self.code + (actions - SLOT_EMPTY) * self._weights[self.step_in_attempt]
        changed = after != before
        opened = (after & OPEN_BIT) > (before & OPEN_BIT)
        unlocked = self._unlocked[room, after] > self._unlocked[room, before]
        solution = np.where(opened, self._solution_index[room, code], -1)
        solved_bit = np.where(solution >= 0, np.left_shift(1, solution.clip(0)), 0)
        new = (solved_bit & ~self.found) != 0
        prefix_mask = self._prefix_mask[room, code]
        prefix_new = (prefix_mask & ~self.found) != 0
        reward = self._rewards[
            flag_index(changed, unlocked, opened, new, prefix_mask != 0, prefix_new)
        ]
        final_obs = self._observation[room, after]
        self.found |= solved_bit
        done = opened | (self.step_in_attempt + 1 == self.length)
        self.attempts += done
        finished = (self.found == self._all_found[room]) | (self.attempts >= self.attempt_limit)
        self.state = np.where(done, 0, after)
        self.step_in_attempt = np.where(done, 0, self.step_in_attempt + 1)
        self.code = np.where(done, 16**self.length - 1, code)
        if finished.any():
            self.found[finished] = 0
            self.attempts[finished] = 0
        return final_obs, reward, done, finished, solution


class OpenLockVectorEnv(VectorEnv):
    """`BatchedOpenLock` as a gymnasium VectorEnv (same-step autoreset of attempts and trials).

    An episode is an attempt, as in `OpenLockEnv`. When an attempt ends, the returned
    observation is already the next attempt's first one and ``info["final_obs"]`` holds the
    observation the action reached; ``info["room_finished"]`` says the trial ended too.

    Parameters
    ----------
    num_envs : int
        The number of trials.
    configs : sequence of (str or Schema, int or Room), optional
        The rooms, as for `BatchedOpenLock` (default: ``[(schema, room)]``).
    room_of : array_like of int, optional
        The index into ``configs`` each env plays.
    schema : str or Schema
        The one schema when ``configs`` is not given (as `gymnasium.make_vec` passes it).
    room : int or Room
        The one room when ``configs`` is not given.
    **kwargs
        ``attempt_limit``, ``reward_strategy`` and ``reward_values``, as for `BatchedOpenLock`.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self, num_envs: int = 8, configs=None, room_of=None, schema="CE4", room=7, **kwargs
    ):
        configs = configs or [(schema, room)]  # one room for all, as `gymnasium.make_vec` passes
        self.core = BatchedOpenLock(configs, num_envs, room_of=room_of, **kwargs)
        num_envs = self.num_envs = self.core.num_envs  # checked there
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.single_observation_space = spaces.MultiBinary(OBS_SIZE)
        self.action_space = spaces.MultiDiscrete(np.full(num_envs, NUM_ACTIONS))
        self.observation_space = spaces.MultiBinary((num_envs, OBS_SIZE))

    def reset(self, *, seed=None, options=None):
        """Start fresh trials in every env.

        Parameters
        ----------
        seed : int, optional
            Seeds ``np_random`` (the rooms themselves are deterministic).
        options : dict, optional
            Must be empty: this env takes no reset options.

        Returns
        -------
        observation : numpy.ndarray
            (num_envs, 16).
        info : dict
            Empty.

        Raises
        ------
        ValueError
            When ``options`` is not empty.
        """
        if seed is not None:
            self._np_random, self._np_random_seed = np.random.default_rng(seed), seed
        if options is not None and options != {}:
            raise ValueError(f"options: OpenLockVectorEnv.reset takes no options, got {options!r}")
        return self.core.reset(), {}

    def step(self, actions):
        """Take one action in every env.

        Parameters
        ----------
        actions : numpy.ndarray
            (num_envs,) integer actions, 0-14.

        Returns
        -------
        observation : numpy.ndarray
            (num_envs, 16), the next attempt's first observation where an attempt ended.
        reward : numpy.ndarray
            (num_envs,).
        terminated : numpy.ndarray
            (num_envs,) bool, the attempt ended.
        truncated : numpy.ndarray
            (num_envs,) bool, always False.
        info : dict
            ``final_obs``, ``room_finished``, ``solution`` and ``attempts`` (per env).
        """
        final_obs, reward, done, finished, solution = self.core.step(actions)
        info = {
            "final_obs": final_obs,
            "room_finished": finished,
            "solution": solution,
            "attempts": self.core.attempts.copy(),
        }
        truncated = np.zeros(self.num_envs, dtype=bool)
        return self.core.observe(), reward, done, truncated, info
