"""The RL protocol of section 3.3.4.1 for the SB3 learners, and `run_protocol` for every learner.

Baseline: ``iterations`` iterations over the five 4-lever rooms of the target schema from
scratch. Transfer: ``iterations`` over the six 3-lever rooms of the source schema (congruent:
CC3 for CC4, CE3 for CE4; incongruent: CE3 for CC4, CC3 for CE4), then ``iterations`` over the
4-lever rooms with the same network (fine-tuning). Attempts, trials, iterations and the metrics
are defined in `trials`. Every run returns its trained agent as bytes (``result["agent"]``: an
agent file of `howwhy.inference.rl.agent_file`), so that a result travels as a value from any
worker.

SB3 learners drive the env themselves, so the protocol lives in an env wrapper
(`TrialSchedule`) that moves to the next room when a trial ends and records it; a callback
stops learning when the schedule is exhausted. MAML has its own loop (`maml`).
"""

from __future__ import annotations

import base64
import functools
import json
import math
import time
import zipfile
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure

from howwhy.inference.rl.agent_file import (
    FORMAT,
    AgentFileError,
    LoadedAgent,
    agent_file_bytes,
    file_kind,
    hyperparameters_json,
    load_agent_file,
    one_line,
    sb3_agent_file,
    sb3_zip_to_agent_file,
)
from howwhy.inference.rl.agents import Hyperparameters, iteration_decay, make_agent
from howwhy.inference.rl.exploration import TrialUpdates
from howwhy.inference.rl.maml import sample_actions
from howwhy.inference.rl.names import resolve_backend
from howwhy.sims.openlock import NUM_ACTIONS, OBS_SIZE
from howwhy.sims.openlock.names import FOUR_LEVER_ROOMS, THREE_LEVER_ROOMS
from howwhy.studies.openlock.maml import run_maml_protocol
from howwhy.studies.openlock.trials import (
    EnvFactory,
    ProtocolConfig,
    TrialRecord,
    final_value,
    found_count,
    iteration_curves,
    openlock_env,
    room_order,
)


class TrialSchedule(gym.Wrapper):
    """Plays ``iterations`` loops over ``rooms`` of one schema through one env, recording trials.

    ``reset`` continues the current trial with a new attempt, or opens the next trial once
    the current one is finished; after the last trial ``done`` is True.

    Parameters
    ----------
    env : gymnasium.Env
        The OpenLock env (its ``reset`` takes the room in ``options``).
    part : str
        The protocol part, "source" or "target", recorded with each trial.
    schema : str
        The rooms' schema.
    rooms : sequence of int
        The rooms, in the agent's order.
    iterations : int
        Loops over the rooms.
    attempt_limit : int
        Attempts per trial at most.
    seed : int, optional
        Seeds the env's first reset.
    """

    def __init__(
        self,
        env: gym.Env,
        part: str,
        schema: str,
        rooms,
        iterations: int,
        attempt_limit: int,
        seed: int | None = None,
    ):
        super().__init__(env)
        self.part = part
        self.schema = schema
        self.trials = [(i, room) for i in range(iterations) for room in rooms]
        self.attempt_limit = attempt_limit
        self.records: list[TrialRecord] = []
        self.action_counts: list[list[int]] = []  # per recorded trial, actions played
        self.start_observations: list = []  # per opened trial, its first observation
        self._counts = [0] * int(env.action_space.n)
        self.steps = 0
        self._seed = seed
        self._next = 0
        self._in_trial = False
        self._reward = 0.0

    @property
    def iteration(self) -> int:
        """The iteration in play (0 before the first reset; after the last trial, the last)."""
        return self.trials[min(max(self._next - 1, 0), len(self.trials) - 1)][0]

    @property
    def done(self) -> bool:
        """Whether every trial has been recorded."""
        # not "no trial open": a vector env resets (opening a trial) before callbacks run
        return len(self.records) >= len(self.trials)

    def reset(self, *, seed=None, options=None):
        """Start the next attempt of the trial in play, or open the next trial.

        Parameters
        ----------
        seed : int, optional
            Ignored: the schedule seeds the env's first reset itself.
        options : dict, optional
            Ignored: the schedule sets the room.

        Returns
        -------
        observation : numpy.ndarray
            The attempt's first observation.
        info : dict
            The env's info.
        """
        if self._in_trial:
            return self.env.reset()
        # after the last trial the learner stops at its next step; replay the last room meanwhile
        _, room = self.trials[min(self._next, len(self.trials) - 1)]
        self._next += 1
        self._in_trial = True
        self._reward = 0.0
        self._counts = [0] * len(self._counts)
        options = {
            "schema": self.schema,
            "room": room,
            "attempt_limit": self.attempt_limit,
            "new_trial": True,
        }
        first_seed, self._seed = self._seed, None
        observation, info = self.env.reset(seed=first_seed, options=options)
        self.start_observations.append(observation)
        return observation, info

    def step(self, action):
        """Step the env; record the trial when its last attempt ends.

        Parameters
        ----------
        action : int
            The learner's action.

        Returns
        -------
        tuple
            The env's (observation, reward, terminated, truncated, info).
        """
        observation, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        self._counts[int(action)] += 1
        self._reward += float(reward)
        finished = info["room_finished"] or info["attempts"] >= self.attempt_limit
        if (terminated or truncated) and finished and self._in_trial:
            self._in_trial = False
            if self._next <= len(self.trials):
                iteration, room = self.trials[self._next - 1]
                self.records.append(
                    TrialRecord(
                        self.part,
                        iteration,
                        self.schema,
                        room,
                        int(info["attempts"]),
                        found_count(info) / int(info["num_solutions"]),
                        self._reward / max(int(info["attempts"]), 1),
                    )
                )
                self.action_counts.append(list(self._counts))
        return observation, reward, terminated, truncated, info


class StopWhenScheduleDone(BaseCallback):
    """Stops SB3's learn() once every trial of the schedule has been played.

    Parameters
    ----------
    schedule : TrialSchedule
        The schedule the learner plays.
    on_trial : callable, optional
        Called after every trial.
    trial_hooks : tuple of callable
        Run at each trial's end, before ``on_trial``.
    """

    def __init__(
        self,
        schedule: TrialSchedule,
        on_trial: Callable[[], None] | None = None,
        trial_hooks: tuple[Callable[[], None], ...] = (),
    ):
        super().__init__()
        self.schedule = schedule
        self.on_trial = on_trial
        self.trial_hooks = trial_hooks  # run at each trial's end, before `on_trial`
        self._seen = 0

    def _on_step(self) -> bool:
        while self._seen < len(self.schedule.records):
            self._seen += 1
            for hook in self.trial_hooks:
                hook()
            if self.on_trial is not None:
                self.on_trial()
        return not self.schedule.done


def run_protocol(
    config: ProtocolConfig,
    env_factory: EnvFactory = openlock_env,
    on_trial: Callable[[], None] | None = None,
    tensorboard: str | None = None,
    *,
    backend: str | None = None,
) -> dict:
    """Play ``config``'s protocol with one learner.

    Parameters
    ----------
    config : ProtocolConfig
        The learner, condition, seed and protocol.
    env_factory : callable
        Makes the env of a schema and room.
    on_trial : callable, optional
        Called after every trial.
    tensorboard : str, optional
        A folder for SB3's TensorBoard logs (needs the tensorboard package).
    backend : str, optional
        "sb3" or "jax" (the jitted learners, `run_protocol_jax`; OpenLock only, so
        ``env_factory`` must be the default); None: the learner's `names.DEFAULT_BACKEND`, or
        sb3 for another env or with ``tensorboard``.

    Returns
    -------
    dict
        The target-room curves (and the source ones), ``env_steps``, ``seconds``,
        ``backend`` and the agent file.

    Raises
    ------
    ValueError
        When the backend is unknown, or jax is asked for another env or TensorBoard logs.
    """
    if backend is None and (env_factory is not openlock_env or tensorboard):
        backend = "sb3"  # the jitted learners play OpenLock's JAX step only, and log nothing
    backend = resolve_backend(config.algo, backend)
    if backend == "jax":
        if env_factory is not openlock_env or tensorboard:
            raise ValueError("backend: jax runs OpenLock's JAX step, without TensorBoard logs")
        (result,) = run_protocol_jax([config], on_trial=on_trial)
        return result
    return {**_run_sb3(config, env_factory, on_trial, tensorboard), "backend": "sb3"}


def _run_sb3(config: ProtocolConfig, env_factory, on_trial, tensorboard) -> dict:
    torch.manual_seed(config.seed)
    # Long DQN runs drift into subnormal floats (weights and Adam moments that the L2 term
    # shrinks towards 0, tiny TD errors once rewards are rare), and CPU arithmetic on subnormals
    # is 20-40x slower (a 2048-batch step with subnormal gradients: 5 ms -> 120-200 ms), so the
    # step cost grew with the number of steps. Flushing to 0 changes values below 1.2e-38 only.
    flush_supported = torch.set_flush_denormal(True)
    try:
        if config.algo == "maml":
            return run_maml_protocol(config, env_factory, on_trial)
        return _run_learners(config, env_factory, on_trial, tensorboard)
    finally:
        if flush_supported:
            torch.set_flush_denormal(False)


def _run_learners(config: ProtocolConfig, env_factory: EnvFactory, on_trial, tensorboard) -> dict:
    hyper = Hyperparameters().with_overrides(**config.hyperparameters)
    hyperparameters_json(hyper)  # the agent file records them: fail now, not after training
    started = time.perf_counter()
    model = None
    results: dict = {}
    steps = 0
    trace: list[dict] = []
    for index, (part, schema, rooms) in enumerate(config.parts()):
        rooms = room_order(rooms, config.seed, part)
        env = env_factory(schema, rooms[0], config.attempt_limit, config.reward)
        schedule = TrialSchedule(
            env, part, schema, rooms, config.iterations, config.attempt_limit, config.seed
        )
        if model is None:
            model = make_agent(config.algo, schedule, config.seed, hyper)
            if tensorboard:
                _log_to_tensorboard(model, tensorboard, config)
            updates = (
                TrialUpdates(model, hyper.batch_size, hyper.dqn_target_update)
                if config.algo.startswith("dqn") and hyper.dqn_exploration == "authors"
                else None
            )
            decay = iteration_decay(model, hyper, config.iterations)
        else:
            model.set_env(schedule)  # fine-tune: same networks, optimiser state and replay
        hooks: list[Callable[[], None]] = [] if updates is None else [updates.trial_finished]
        if decay is not None:
            # each part is one run of the reference script, its iteration count from 0 again
            decay.iteration = 0
            # at a trial's end the vector env has already opened the next trial: its iteration
            hooks.append(functools.partial(_follow_iteration, decay, schedule))
        if config.algo.startswith("dqn"):
            hooks.append(functools.partial(_trace_dqn, trace, model, schedule, part))
        bound = len(schedule.trials) * config.attempt_limit * 3 + 2 * hyper.batch_size
        model.learn(
            bound,
            callback=StopWhenScheduleDone(schedule, on_trial, tuple(hooks)),
            reset_num_timesteps=index == 0,
            tb_log_name=f"{config.condition}_{part}",
        )
        curves = iteration_curves(schedule.records, config.iterations)
        results[part] = {**curves, "room_order": list(rooms), "schema": schema}
        steps += schedule.steps
    result = {
        **_protocol_result(config, results, steps, round(time.perf_counter() - started, 2)),
        "agent": agent_bytes(model, config, hyper),
    }
    if trace:
        result["dqn_trace"] = trace
    return result


def _protocol_result(config: ProtocolConfig, parts: dict, env_steps: int, seconds) -> dict:
    """Build a run's result on either backend, its agent file aside.

    The target part's curves, and the source part's (``parts``: part -> curves, room order).
    """
    target = parts["target"]
    return {
        **asdict(config),
        "attempts": target["attempts"],
        "solutions_found": target["solutions_found"],
        "reward_per_attempt": target["reward_per_attempt"],
        "final_attempts": final_value(target["attempts"]),
        "final_solutions_found": final_value(target["solutions_found"]),
        "room_order": target["room_order"],
        "source": parts.get("source"),
        "env_steps": env_steps,
        "seconds": seconds,
    }


AGENT_NOTE = "howwhy.json"  # inside the SB3 zips that runs wrote before agent files: the run


def _follow_iteration(decay, schedule: TrialSchedule) -> None:
    decay.iteration = schedule.iteration


def _trace_dqn(trace: list, model, schedule: TrialSchedule, part: str) -> None:
    trace.append(dqn_trace_point(model, schedule, part))


def agent_bytes(model, config: ProtocolConfig, hyper) -> dict:
    """Write an SB3 model as an agent file, base64, with the run's configuration.

    The agent file (`howwhy.inference.rl.agent_file`) holds the description and the policy
    weights; no optimiser state or replay buffer.

    Parameters
    ----------
    model : stable_baselines3.common.base_class.BaseAlgorithm
        The trained model.
    config : ProtocolConfig
        The run's configuration.
    hyper : Hyperparameters
        The model's hyper-parameters.

    Returns
    -------
    dict
        ``{"format", "base64"}``.
    """
    data = sb3_agent_file(model, config.algo, hyper, run=asdict(config))
    return {"format": FORMAT, "base64": base64.b64encode(data).decode("ascii")}


def load_agent(path, trust_pickle: bool = False) -> LoadedAgent:
    """Load the agent of a file saved by a run: an agent file, loaded as data.

    Older runs' files are converted on the way: MAML's ``agent.pt`` (a weights-only torch
    file) always, an SB3 ``.zip`` only with ``trust_pickle`` (SB3 unpickles it, which runs any
    code a crafted file holds).

    Parameters
    ----------
    path : str or pathlib.Path
        The file.
    trust_pickle : bool
        Convert an SB3 ``.zip`` (unpickling it).

    Returns
    -------
    LoadedAgent
        The learner.

    Raises
    ------
    ValueError
        "model: <path>: ..." on one line, for every error.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model: {path} is not a file")
    try:
        if file_kind(path) == FORMAT:
            return load_agent_file(path)
        return load_agent_file(convert_agent(path, trust_pickle), str(path))
    except (AgentFileError, OSError) as error:
        raise ValueError(f"model: {error}") from None


def convert_agent(path, trust_pickle: bool = False) -> bytes:
    """Convert an older run's agent file to an agent file.

    Parameters
    ----------
    path : str or pathlib.Path
        An SB3 ``.zip`` with its ``howwhy.json`` note (only with ``trust_pickle``: it is
        unpickled) or MAML's ``agent.pt`` state dict.
    trust_pickle : bool
        Allow the SB3 ``.zip``.

    Returns
    -------
    bytes
        The agent file.

    Raises
    ------
    AgentFileError
        When the file is of neither kind, or an SB3 zip without ``trust_pickle``.
    """
    kind = file_kind(path)
    if kind == "sb3-zip":
        if not trust_pickle:
            raise AgentFileError(
                f"{path} is a stable-baselines3 zip: loading it unpickles it, which runs any "
                "code it holds; for a file you trust pass --trust-pickle, or convert it once "
                f"(howwhy rl convert {path} --out NEW --trust-pickle)"
            )
        # the note is plain JSON: read it before SB3 unpickles anything, to know the learner
        with zipfile.ZipFile(path) as archive:
            if AGENT_NOTE not in archive.namelist():
                raise AgentFileError(f"{path}: {AGENT_NOTE}: missing (which learner is it?)")
            try:
                run = json.loads(archive.read(AGENT_NOTE))
                config = ProtocolConfig(**run)
                hyper = Hyperparameters().with_overrides(**config.hyperparameters)
            except (TypeError, ValueError) as error:
                raise AgentFileError(f"{path}: {AGENT_NOTE}: {one_line(error)}") from None
        return sb3_zip_to_agent_file(path, config.algo, hyper, run=asdict(config))
    if kind != "torch":
        raise AgentFileError(
            f"{path} is not an agent file (no agent.json), nor an SB3 zip or MAML agent.pt"
        )
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        size, actions = int(state["observation_size"]), int(state["actions"])
        hyper = Hyperparameters(hidden=tuple(state["hidden"]))
        if state["algo"] != "maml":
            raise ValueError(f"algo {state['algo']!r} is not 'maml'")
        weights = dict(state["state_dict"])
    except Exception as error:  # torch's reader and a foreign dict fail in many ways
        raise AgentFileError(f"{path}: not a MAML agent.pt ({one_line(error)})") from None
    # the MAML runs that wrote agent.pt played OpenLock: binary observations, discrete actions
    converted = agent_file_bytes(
        "maml", gym.spaces.MultiBinary(size), gym.spaces.Discrete(actions), hyper, weights
    )
    load_agent_file(converted, str(path))
    return converted


def evaluate_agent(
    path,
    schema: str,
    room: int,
    trials: int,
    attempt_limit: int = 700,
    reward: str = "U",
    seed: int = 0,
    env_factory: EnvFactory = openlock_env,
    trust_pickle: bool = False,
) -> dict:
    """Play ``trials`` trials of one room with a saved agent (`load_agent`), without learning.

    Actions are drawn as in training: the categorical policy of A2C / PPO / TRPO / MAML,
    epsilon-greedy with the saved epsilon for DQN (a greedy policy repeats one attempt for ever,
    and reward U pays only new solutions).

    Parameters
    ----------
    path : str or pathlib.Path
        The saved agent.
    schema : str
        The room's schema.
    room : int
        The room.
    trials : int
        Trials to play.
    attempt_limit : int
        Attempts per trial at most.
    reward : str
        The reward strategy.
    seed : int
        Seeds torch, the env and the action draws.
    env_factory : callable
        Makes the env of a schema and room.
    trust_pickle : bool
        As for ``load_agent``.

    Returns
    -------
    dict
        The model, room and settings played, each trial's ``attempts`` and
        ``solutions_found``, and their means.

    Raises
    ------
    ValueError
        When the agent cannot be loaded or its spaces differ from the room's.
    """
    torch.manual_seed(seed)
    agent = load_agent(path, trust_pickle)
    algo, policy = agent.algorithm, agent.policy
    env = env_factory(schema, room, attempt_limit, reward)
    for name in ("observation_space", "action_space"):
        if getattr(agent, name) != getattr(env, name):
            raise ValueError(
                f"model: {path}: the agent's {name.replace('_', ' ')} is "
                f"{getattr(agent, name)}, the room's {getattr(env, name)}"
            )
    rng = np.random.default_rng(seed)
    options = {"schema": schema, "room": room, "attempt_limit": attempt_limit, "new_trial": True}
    attempts, found = [], []
    for trial in range(trials):
        observation, info = env.reset(seed=seed if trial == 0 else None, options=options)
        while True:
            action = _act(algo, policy, observation, rng)
            observation, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                if info["room_finished"] or info["attempts"] >= attempt_limit:
                    break
                observation, _ = env.reset()
        attempts.append(int(info["attempts"]))
        found.append(found_count(info) / int(info["num_solutions"]))
    return {
        "model": str(path),
        "algo": algo,
        "schema": schema,
        "room": room,
        "trials": trials,
        "attempt_limit": attempt_limit,
        "attempts": attempts,
        "solutions_found": found,
        "mean_attempts": float(np.mean(attempts)),
        "mean_solutions_found": float(np.mean(found)),
    }


def _act(algo: str, policy, observation, rng) -> int:
    if algo == "maml":
        params = {name: p.detach() for name, p in policy.named_parameters()}
        return int(sample_actions(policy, params, np.asarray(observation)[None], rng)[0])
    action, _ = policy.predict(observation, deterministic=False)
    return int(action)


def dqn_trace_point(model, schedule: TrialSchedule, part: str) -> dict:
    """Trace what a DQN agent does after a trial.

    Measures why a DQN can do worse than random: a greedy policy that has collapsed onto one
    action (greedy entropy 0) plays it with probability 1 - epsilon + epsilon / 15.

    Parameters
    ----------
    model : stable_baselines3.DQN
        The agent.
    schedule : TrialSchedule
        The schedule it plays (its last recorded trial is traced).
    part : str
        The protocol part.

    Returns
    -------
    dict
        Its epsilon, Q-values at the room's start state, the entropy of the actions it
        played, its greedy choice, and the attempts and solutions found.
    """
    record = schedule.records[-1]
    counts = schedule.action_counts[-1]
    # the trial's first observation: by now the vector env has already opened the next trial
    start = np.asarray(schedule.start_observations[len(schedule.records) - 1], np.float32)
    with torch.no_grad():
        q = model.q_net(torch.as_tensor(start[None], dtype=torch.float32))[0].numpy()
    return {
        "part": part,
        "iteration": record.iteration,
        "room": record.room,
        "epsilon": float(model.exploration_rate),
        "q_max": float(q.max()),
        "q_spread": float(q.max() - q.min()),
        "greedy_action": int(q.argmax()),
        "played_entropy_bits": float(_entropy_bits(counts)),
        "attempts": record.attempts,
        "solutions_found": record.solutions_found,
    }


def _entropy_bits(counts) -> float:
    total = sum(counts)
    return -sum(c / total * math.log2(c / total) for c in counts if c) if total else 0.0


def _log_to_tensorboard(model, folder: str, config: ProtocolConfig) -> None:
    try:  # an optional package, looked for only when logs are asked for
        import tensorboard  # noqa: F401
    except ImportError:
        raise RuntimeError(
            f"--tensorboard {folder}: SB3 writes TensorBoard logs only with the tensorboard "
            "package installed (pip install tensorboard)"
        ) from None
    model.set_logger(configure(f"{folder}/{config.condition}_{config.algo}", ["tensorboard"]))


# ---- the jitted learners' env: every room of the protocol, stacked once (`jax_core`)

JAX_ROOMS = tuple((s, r) for s in ("CC3", "CE3") for r in THREE_LEVER_ROOMS) + tuple(
    (s, r) for s in ("CC4", "CE4") for r in FOUR_LEVER_ROOMS
)


@functools.cache
def openlock_jax_env():
    """Return OpenLock's pure JAX step as the protocol's env (`howwhy.inference.rl.jax_protocol`).

    Rooms are indices into `JAX_ROOMS`, an agent's env config is (attempt limit, reward
    strategy index). One object per process: the compiled learners are cached by it.

    Returns
    -------
    JaxEnv
        The env.
    """
    # JAX: 1 s; only the jax backend needs it, and each SB3 worker imports this module
    from howwhy.inference.rl.jax_protocol import JaxEnv
    from howwhy.sims.openlock import jax_core

    rooms = jax_core.stack_rooms(JAX_ROOMS)
    return JaxEnv(
        start_trial=lambda room, config: jax_core.start_trial(rooms, room, *config),
        step=lambda state, action: jax_core.step(rooms, state, action),
        observe=lambda state: jax_core.observe(rooms, state),
        num_solutions=lambda state: rooms.num_solutions[state.room],
    )


def jax_env_config(config: ProtocolConfig) -> tuple:
    """Return an agent's env config for `openlock_jax_env`.

    Parameters
    ----------
    config : ProtocolConfig
        The agent's configuration.

    Returns
    -------
    tuple
        (attempt limit, reward strategy index), numpy int32 scalars.
    """
    from howwhy.sims.openlock.jax_core import strategy_index  # JAX (see openlock_jax_env)

    return (np.int32(config.attempt_limit), np.int32(strategy_index(config.reward)))


def jax_parts(config: ProtocolConfig) -> list[list[int]]:
    """Return the agent's rooms per part as indices into `JAX_ROOMS`, in its order.

    The order is `room_order`'s, the same as the SB3 path's.

    Parameters
    ----------
    config : ProtocolConfig
        The agent's configuration.

    Returns
    -------
    list of list of int
        Per part, its rooms.
    """
    return [
        [JAX_ROOMS.index((schema, room)) for room in room_order(rooms, config.seed, part)]
        for part, schema, rooms in config.parts()
    ]


def run_protocol_jax(
    configs: list[ProtocolConfig], on_trial: Callable[[], None] | None = None
) -> list[dict]:
    """Play each of ``configs`` with the jitted learner, all agents in lockstep.

    Lockstep is `howwhy.inference.rl.jax_learners.run_lockstep`'s. Each agent's randomness
    comes from its own seed, so a result does not depend on which configs share the call.

    Parameters
    ----------
    configs : list of ProtocolConfig
        The agents: one learner, one set of hyper-parameters.
    on_trial : callable, optional
        Called after every trial of every agent.

    Returns
    -------
    list of dict
        One result per config, with the keys of the SB3 path's and its agent file;
        ``seconds`` is the agent's share of the batch's wall time (by its env steps),
        ``lockstep`` holds the batch's size, wall and CPU seconds.

    Raises
    ------
    ValueError
        When the configs do not share one learner and its hyper-parameters.
    """
    from howwhy.inference.rl.jax_learners import AgentSpec, Settings, run_lockstep  # JAX, 1 s

    first = configs[0]
    for config in configs:
        if (config.algo, config.hyperparameters) != (first.algo, first.hyperparameters):
            raise ValueError(
                "run_protocol_jax: one lockstep batch is one learner with one set of "
                f"hyper-parameters ({first.algo} vs {config.algo})"
            )
    hyper = Hyperparameters().with_overrides(**first.hyperparameters)
    hyperparameters_json(hyper)
    settings = Settings.from_hyperparameters(first.algo, hyper, OBS_SIZE, NUM_ACTIONS)
    specs = [AgentSpec(c.seed, jax_parts(c), c.iterations, jax_env_config(c)) for c in configs]
    started, cpu = time.perf_counter(), time.process_time()
    trials = [sum(len(rooms) for _, _, rooms in c.parts()) * c.iterations for c in configs]
    played = [0]

    def advance(states) -> None:  # the progress bar counts trials, as the SB3 path's does
        if on_trial is None:
            return
        done = int(sum(np.minimum(states, trials)))
        for _ in range(done - played[0]):
            on_trial()
        played[0] = done

    outcomes = run_lockstep(settings, openlock_jax_env(), specs, on_iteration=advance)
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    total_steps = max(sum(o["env_steps"] for o in outcomes), 1)
    results = []
    for config, spec, outcome in zip(configs, specs, outcomes, strict=True):
        parts: dict[str, dict[str, Any]] = {}
        for index, (part, schema, _) in enumerate(config.parts()):
            records = outcome["parts"][index]
            order = [JAX_ROOMS[i][1] for i in spec.parts[index]]
            columns = (records[k] for k in ("attempts", "solutions_found", "reward_per_attempt"))
            trial_records = [
                TrialRecord(
                    part, t // len(order), schema, order[t % len(order)], int(a), float(f), float(r)
                )
                for t, (a, f, r) in enumerate(zip(*columns, strict=True))
            ]
            curves = iteration_curves(trial_records, config.iterations)
            parts[part] = {**curves, "room_order": order, "schema": schema}
        seconds = round(wall * outcome["env_steps"] / total_steps, 2)
        results.append(
            {
                **_protocol_result(config, parts, outcome["env_steps"], seconds),
                "backend": "jax",
                "lockstep": {
                    "agents": len(configs),
                    "seconds": round(wall, 2),
                    "cpu_seconds": round(cpu, 2),
                },
                "agent": jax_agent_bytes(outcome["params"], config, hyper),
            }
        )
    return results


def jax_agent_bytes(params, config: ProtocolConfig, hyper) -> dict:
    """Write a jitted learner's networks as an agent file, under SB3's names.

    It loads as the SB3 learner of the same algorithm (`rl evaluate` plays it like any other).

    Parameters
    ----------
    params : dict
        The networks (`jax_learners.init_params`' layout).
    config : ProtocolConfig
        The run's configuration.
    hyper : Hyperparameters
        The learner's hyper-parameters.

    Returns
    -------
    dict
        ``{"format", "base64"}``.
    """
    from howwhy.inference.rl.jax_learners import sb3_state_dict  # JAX, 1 s

    weights = {name: torch.from_numpy(np.array(w)) for name, w in sb3_state_dict(params).items()}
    data = agent_file_bytes(
        config.algo,
        gym.spaces.MultiBinary(OBS_SIZE),
        gym.spaces.Discrete(NUM_ACTIONS),
        hyper,
        weights,
        run={**asdict(config), "backend": "jax"},
    )
    return {"format": FORMAT, "base64": base64.b64encode(data).decode("ascii")}


class Backend(Protocol):
    """An RL backend (one of `BACKEND_RUNNERS`): plays configs through their protocol.

    A result depends on its config alone (its seed included), not on which configs share the
    call.
    """

    def __call__(
        self, configs: list[ProtocolConfig], on_trial: Callable[[], None] | None = None
    ) -> list[dict]:
        """Play each of ``configs`` through its protocol.

        Parameters
        ----------
        configs : list of ProtocolConfig
            The agents.
        on_trial : callable, optional
            ``on_trial()`` is called after every trial of every agent.

        Returns
        -------
        list of dict
            One result per config, in order, with `run_protocol`'s keys (the curves,
            ``env_steps``, ``seconds``, ``backend`` and the agent file).
        """
        ...


def run_protocols_sb3(
    configs: list[ProtocolConfig], on_trial: Callable[[], None] | None = None
) -> list[dict]:
    """Run the SB3 backend: `run_protocol` on each config in turn.

    Parameters
    ----------
    configs : list of ProtocolConfig
        The agents.
    on_trial : callable, optional
        Called after every trial.

    Returns
    -------
    list of dict
        One result per config, in order.
    """
    return [run_protocol(config, on_trial=on_trial, backend="sb3") for config in configs]


# The backends of `howwhy.inference.rl.names.BACKENDS`, by name.
BACKEND_RUNNERS: dict[str, Backend] = {"sb3": run_protocols_sb3, "jax": run_protocol_jax}


# ---- the jitted learners validated against SB3's


def compare_backends(reference: dict, candidate: dict, every: int = 10) -> list[dict]:
    """Tell, per cell, whether ``candidate``'s learning agrees with ``reference``'s.

    A cell is (algorithm, reward, schema, phase) of two sweeps' unit results (key -> result,
    seeds pooled per cell).

    Checkpoints: every ``every``-th iteration and the last. A cell agrees when at no checkpoint
    the mean attempts differ by Welch's t-test at 5% / k (Bonferroni over its k checkpoints)
    and the final attempts (`final_value`) do not differ by Welch's test at 5%. Reported
    beside: the largest gap at a checkpoint in pooled sds (sqrt of the mean of the two
    variances over seeds), the final attempts' Mann-Whitney p. (A rule of "within one pooled
    sd at every checkpoint" alone would flag about a third of comparisons between identical
    learners at 5 seeds per side: the sd of that gap is sqrt(2 / 5) = 0.63 pooled sds.)
    Cells with fewer than 2 seeds on either side are left out.

    Parameters
    ----------
    reference : dict
        The reference sweep's unit results, key -> result.
    candidate : dict
        The candidate sweep's unit results, key -> result.
    every : int
        The checkpoints' spacing, in iterations.

    Returns
    -------
    list of dict
        One row per cell both sweeps hold: the checkpoints' means, the final attempts, the
        tests' p-values, ``worst_gap_in_pooled_sd`` and ``agree``.
    """
    from scipy import stats  # 0.4 s; each worker imports this module for its protocol runs

    def cells(results):
        grouped: dict[tuple, list[dict]] = {}
        for result in results.values():
            cell = (result["algo"], result["reward"], result["schema"], result["phase"])
            grouped.setdefault(cell, []).append(result)
        return grouped

    def welch(a, b) -> float:
        if np.array_equal(np.sort(a), np.sort(b)):
            return 1.0
        p = float(stats.ttest_ind(a, b, equal_var=False).pvalue)
        return 1.0 if math.isnan(p) else p  # no spread on either side: equal means

    ours, theirs = cells(candidate), cells(reference)
    rows = []
    for cell in sorted(set(ours) & set(theirs)):
        a = np.array([r["attempts"] for r in theirs[cell]], float)
        b = np.array([r["attempts"] for r in ours[cell]], float)
        if min(len(a), len(b)) < 2:  # no spread yet (a sweep still running): not compared
            continue
        iterations = a.shape[1]
        checkpoints = sorted({*range(0, iterations, every), iterations - 1})
        worst, lowest = 0.0, 1.0
        for i in checkpoints:
            pooled = math.sqrt((a[:, i].var(ddof=1) + b[:, i].var(ddof=1)) / 2)
            gap = abs(b[:, i].mean() - a[:, i].mean())
            worst = max(worst, gap / pooled if pooled else (0.0 if gap == 0 else math.inf))
            lowest = min(lowest, welch(a[:, i], b[:, i]))
        final_a = np.array([r["final_attempts"] for r in theirs[cell]])
        final_b = np.array([r["final_attempts"] for r in ours[cell]])
        final_p = welch(final_a, final_b)
        same = np.array_equal(np.sort(final_a), np.sort(final_b))
        rows.append(
            {
                "algo": cell[0],
                "reward": cell[1],
                "schema": cell[2],
                "phase": cell[3],
                "seeds": [len(a), len(b)],
                "checkpoints": [
                    (i, float(a[:, i].mean()), float(b[:, i].mean())) for i in checkpoints
                ],
                "final": [float(final_a.mean()), float(final_b.mean())],
                "final_sd": [float(final_a.std(ddof=1)), float(final_b.std(ddof=1))],
                "worst_gap_in_pooled_sd": float(worst),
                "lowest_checkpoint_p": float(lowest),
                "welch_p": float(final_p),
                "mann_whitney_p": 1.0
                if same
                else float(stats.mannwhitneyu(final_a, final_b).pvalue),
                "agree": bool(lowest >= 0.05 / len(checkpoints) and final_p >= 0.05),
            }
        )
    return rows
