"""`OpenLockEnv`: the gymnasium API over the exact core, optionally driving the pymunk world.

One gymnasium episode is one *attempt* (at most 3 actions): ``terminated`` is True when the
attempt ends. The trial (room) persists across episodes: ``reset()`` starts the next attempt in
the same room, and a fresh trial when the room is finished (every solution found or the attempt
limit reached) or when ``options`` change the schema, room or limit (or say ``new_trial``).
A reset in the middle of an attempt abandons it without counting it.

Observation convention (MultiBinary(16)): 0-6 lever pushed (1) / pulled (0) per position,
7-13 lever colour grey/active (1) / white (0), 14 door unlocked, 15 door open.

Bad arguments raise an error naming them, never a silent conversion: ValueError for a room
(7.5 is not room 7), an action (a Python or numpy integer 0-14; not "3", not 3.0), a count or a
reward value (NaN and infinities refused); TypeError for reset ``options`` that are not a dict
and for flags (``physics``, ``new_trial``) that are not bools.
"""

from __future__ import annotations

from collections.abc import Mapping

import gymnasium
from gymnasium import spaces

from howwhy.sims.openlock.checks import flag, whole_number
from howwhy.sims.openlock.core import OBS_SIZE, OpenLockCore, check_action, compile_room
from howwhy.sims.openlock.names import NUM_ACTIONS, action_name
from howwhy.sims.openlock.rewards import (
    RewardValues,
    check_strategy,
    flag_index,
    reward_table,
)
from howwhy.sims.openlock.rewards import reward_values as check_reward_values
from howwhy.sims.openlock.rooms import get_room
from howwhy.sims.openlock.schemas import get_schema

RESET_OPTIONS = ("schema", "room", "physics", "attempt_limit", "reward_strategy", "new_trial")


class OpenLockEnv(gymnasium.Env):
    """The OpenLock escape room (dissertation section 3.1, 3.3.3) as a gymnasium environment.

    Parameters
    ----------
    schema : str or Schema
        The causal schema of the room's locks: "CC3", "CE3", "CC4", "CE4" (or any of
        `howwhy.sims.openlock.schemas`).
    room : int or Room
        The room configuration, 1-16 (1-11 are the dissertation's).
    physics : bool
        Run every action in the pymunk world too, and raise if it disagrees with the FSM.
    attempt_limit : int
        The attempts a trial allows before the room is finished.
    reward_strategy : str
        One of the reward strategies of section 3.3.3.1 ("B", "U", "B+N", "U+N", "N+M",
        "N+M+P"; "C" is the authors' code's extra one).
    render_mode : {None, "rgb_array", "ansi"}
        What `render` returns.
    reward_values : RewardValues or dict, optional
        The rewards' values (default: `RewardValues()`).
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}

    def __init__(
        self,
        schema="CE4",
        room=7,
        physics: bool = False,
        attempt_limit: int = 30,
        reward_strategy: str = "U",
        render_mode: str | None = None,
        reward_values: RewardValues | dict | None = None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: {render_mode!r} is not one of {self.metadata['render_modes']}"
            )
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = spaces.MultiBinary(OBS_SIZE)
        self.reward_values = check_reward_values(reward_values)
        self.core = OpenLockCore(schema, room, attempt_limit)
        self._set_strategy(reward_strategy)
        self.physics = flag(physics, "physics")
        self._world = None
        self._needs_reset = True

    def _set_strategy(self, strategy: str) -> None:
        self.reward_strategy = check_strategy(strategy)
        self._rewards = reward_table(strategy, self.reward_values).tolist()

    @property
    def world(self):
        """The pymunk world of the current room (built on first use)."""
        if self._world is None or self._world.tables is not self.core.tables:
            # pymunk: 12-16 ms of `import howwhy.sims.openlock`'s 0.14 s; a core-only env never
            # builds a world
            from howwhy.sims.openlock.physics import PhysicsWorld

            self._world = PhysicsWorld(self.core.tables)
        return self._world

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start the next attempt, or a fresh trial (see the module's description).

        Parameters
        ----------
        seed : int, optional
            Seeds ``np_random`` and starts a fresh trial.
        options : dict, optional
            Any of ``schema``, ``room``, ``attempt_limit`` (each starts a fresh trial),
            ``physics``, ``reward_strategy`` and ``new_trial`` (a bool).

        Returns
        -------
        observation : numpy.ndarray
            MultiBinary(16), as described for the module.
        info : dict
            ``attempts``, ``solutions_found``, ``num_solutions``, ``room_finished``,
            ``state_changed``, ``schema`` and ``room``.
        """
        options = self._check_options(options)
        super().reset(seed=seed)
        if "reward_strategy" in options:
            self._set_strategy(options["reward_strategy"])
        if "physics" in options:
            self.physics = options["physics"]
        core = self.core
        if {"schema", "room", "attempt_limit"} & set(options):
            core.configure(
                options.get("schema", core.tables.schema),
                options.get("room", core.tables.room),
                options.get("attempt_limit", core.attempt_limit),
            )
        elif options.get("new_trial") or core.room_finished or seed is not None:
            core.start_trial()
        else:
            core.start_attempt()  # abandons a partial attempt, keeps the trial
        if self.physics:
            self.world.reset()
        self._needs_reset = False
        return core.observe(), self._info(changed=False)

    def _check_options(self, options) -> dict:
        """Return the reset options as a dict, each value checked (nothing changes on an error)."""
        if options is None:
            return {}
        if not isinstance(options, Mapping):
            raise TypeError(f"options: {options!r} is not a dict (or None)")
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(
                f"reset options: unknown keys {sorted(map(str, unknown))} (known: {RESET_OPTIONS})"
            )
        options = dict(options)
        for key in ("physics", "new_trial"):
            if key in options:
                options[key] = flag(options[key], f"options[{key!r}]")
        if "attempt_limit" in options:
            options["attempt_limit"] = whole_number(
                options["attempt_limit"], "options['attempt_limit']"
            )
        if "room" in options:
            options["room"] = get_room(options["room"], "options['room']")
        if "schema" in options:
            options["schema"] = get_schema(options["schema"], "options['schema']")
        if "schema" in options or "room" in options:  # the pair must fit (cached tables)
            compile_room(
                options.get("schema", self.core.tables.schema),
                options.get("room", self.core.tables.room),
            )
        if "reward_strategy" in options:
            check_strategy(options["reward_strategy"], "options['reward_strategy']")
        return options

    def step(self, action):
        """Take one action of the attempt.

        Parameters
        ----------
        action : int
            0-6 push the lever at that position, 7-13 pull it, 14 push the door.

        Returns
        -------
        observation : numpy.ndarray
            MultiBinary(16).
        reward : float
            The reward strategy's value for what the action did.
        terminated : bool
            Whether the attempt has ended (call `reset` for the next one).
        truncated : bool
            Always False.
        info : dict
            As for `reset`, plus ``solution`` and ``new_solution``.
        """
        if self._needs_reset:
            raise RuntimeError("OpenLockEnv: call reset() before step() (the attempt has ended)")
        action = check_action(action, "OpenLockEnv.step action")
        core = self.core
        before = core.state
        outcome = core.step(action)
        if self.physics:
            self._check_physics(before, action, outcome)
        reward = self._rewards[
            flag_index(
                outcome.changed,
                outcome.unlocked,
                outcome.opened,
                outcome.new_solution,
                outcome.prefix,
                outcome.prefix_new,
            )
        ]
        self._needs_reset = outcome.attempt_done
        observation = core.tables.observation[outcome.state].copy()
        return (
            observation,
            reward,
            outcome.attempt_done,
            False,
            self._info(outcome.changed, outcome),
        )

    def _check_physics(self, before: int, action: int, outcome) -> None:
        """Run the action in pymunk and insist that the world ends where the FSM says."""
        expected = int(self.core.tables.next_state[before, action])
        reached = self.world.act(before, action)
        if reached != expected:
            raise RuntimeError(
                f"physics disagrees with the FSM on {action_name(action)} (action {action}) "
                f"from state {before:#010b}: physics {reached:#010b}, FSM {expected:#010b}"
            )
        if outcome.attempt_done:
            self.world.reset()

    def _info(self, changed: bool, outcome=None) -> dict:
        core = self.core
        info = {
            "attempts": len(core.attempts),
            "solutions_found": core.solutions_found,
            "num_solutions": core.tables.num_solutions,
            "room_finished": core.room_finished,
            "state_changed": bool(changed),
            "schema": core.tables.schema.name,
            "room": core.tables.room.name,
        }
        if outcome is not None:
            info["solution"] = outcome.solution
            info["new_solution"] = outcome.new_solution
        return info

    def render(self):
        """Draw the room: an RGB array ("rgb_array"), a text view ("ansi"), or None."""
        if self.render_mode is None:
            return None
        if self.render_mode == "ansi":
            # the renderer (pymunk): 12-14 ms of `import howwhy.sims.openlock`'s 0.14 s
            from howwhy.sims.openlock.render import describe_state

            return describe_state(self.core.tables, self.core.state)
        from howwhy.sims.openlock.render import render_rgb

        if self.physics:
            return render_rgb(self.core.tables, self.world.scene())
        from howwhy.sims.openlock.physics import resting_scene

        return render_rgb(self.core.tables, resting_scene(self.core.tables, self.core.state))

    def close(self):
        """Drop the pymunk world."""
        self._world = None
