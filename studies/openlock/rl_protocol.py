"""The RL protocol of section 3.3.4.1 for the SB3 learners, and `run_protocol` for every learner.

Baseline: ``iterations`` iterations over the five 4-lever rooms of the target schema from
scratch. Transfer: ``iterations`` over the six 3-lever rooms of the congruent source schema
(CC3 for CC4, CE3 for CE4), then ``iterations`` over the 4-lever rooms with the same network
(fine-tuning). Attempts, trials, iterations and the metrics are defined in `trials`.

SB3 learners drive the env themselves, so the protocol lives in an env wrapper
(`TrialSchedule`) that moves to the next room when a trial ends and records it; a callback
stops learning when the schedule is exhausted. MAML has its own loop (`maml`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback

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
        self.steps = 0
        self._seed = seed
        self._next = 0
        self._in_trial = False
        self._reward = 0.0

    @property
    def done(self) -> bool:
        # not "no trial open": a vector env resets (opening a trial) before callbacks run
        return len(self.records) >= len(self.trials)

    def reset(self, *, seed=None, options=None):
        if self._in_trial:
            return self.env.reset()
        # after the last trial the learner stops at its next step; replay the last room meanwhile
        _, room = self.trials[min(self._next, len(self.trials) - 1)]
        self._next += 1
        self._in_trial = True
        self._reward = 0.0
        options = {
            "schema": self.schema,
            "room": room,
            "attempt_limit": self.attempt_limit,
            "new_trial": True,
        }
        first_seed, self._seed = self._seed, None
        return self.env.reset(seed=first_seed, options=options)

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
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
        return observation, reward, terminated, truncated, info


class StopWhenScheduleDone(BaseCallback):
    """Stops SB3's learn() once every trial of the schedule has been played."""

    def __init__(self, schedule: TrialSchedule, on_trial: Callable[[], None] | None = None):
        super().__init__()
        self.schedule = schedule
        self.on_trial = on_trial
        self._seen = 0

    def _on_step(self) -> bool:
        if self.on_trial is not None:
            while self._seen < len(self.schedule.records):
                self._seen += 1
                self.on_trial()
        return not self.schedule.done


def run_protocol(
    config: ProtocolConfig,
    env_factory: EnvFactory = openlock_env,
    on_trial: Callable[[], None] | None = None,
) -> dict:
    """Play ``config``'s protocol; returns the target-room curves (and the source ones)."""
    import torch

    torch.manual_seed(config.seed)
    # Long DQN runs drift into subnormal floats (weights and Adam moments that the L2 term
    # shrinks towards 0, tiny TD errors once rewards are rare), and CPU arithmetic on subnormals
    # is 20-40x slower (a 2048-batch step with subnormal gradients: 5 ms -> 120-200 ms), so the
    # step cost grew with the number of steps. Flushing to 0 changes values below 1.2e-38 only.
    flush_supported = torch.set_flush_denormal(True)
    try:
        if config.algo == "maml":
            return run_maml_protocol(config, env_factory, on_trial)
        return _run_learners(config, env_factory, on_trial)
    finally:
        if flush_supported:
            torch.set_flush_denormal(False)


def _run_learners(config: ProtocolConfig, env_factory: EnvFactory, on_trial) -> dict:
    from howwhy.inference.rl.agents import Hyperparameters, make_agent

    hyper = Hyperparameters().with_overrides(**config.hyperparameters)
    started = time.perf_counter()
    model = None
    results: dict = {}
    steps = 0
    for index, (part, schema, rooms) in enumerate(config.parts()):
        rooms = room_order(rooms, config.seed, part)
        env = env_factory(schema, rooms[0], config.attempt_limit, config.reward)
        schedule = TrialSchedule(
            env, part, schema, rooms, config.iterations, config.attempt_limit, config.seed
        )
        if model is None:
            model = make_agent(config.algo, schedule, config.seed, hyper)
        else:
            model.set_env(schedule)  # fine-tune: same networks, optimiser state and replay
        bound = len(schedule.trials) * config.attempt_limit * 3 + 2 * hyper.batch_size
        model.learn(
            bound, callback=StopWhenScheduleDone(schedule, on_trial), reset_num_timesteps=index == 0
        )
        curves = iteration_curves(schedule.records, config.iterations)
        results[part] = {**curves, "room_order": list(rooms), "schema": schema}
        steps += schedule.steps
    target = results.pop("target")
    return {
        **asdict(config),
        "attempts": target["attempts"],
        "solutions_found": target["solutions_found"],
        "reward_per_attempt": target["reward_per_attempt"],
        "final_attempts": final_value(target["attempts"]),
        "final_solutions_found": final_value(target["solutions_found"]),
        "room_order": target["room_order"],
        "source": results.get("source"),
        "env_steps": steps,
        "seconds": round(time.perf_counter() - started, 2),
    }
