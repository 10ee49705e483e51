"""MAML on OpenLock (table 3.1) as the reference script sets it up: scenarios as tasks.

OpenLockLearner-AAAI20 ``maml_open_lock.py`` meta-learns over *scenario-level* tasks: each task
is one schema's environment (the 3-lever and the 4-lever one, "meta learning with 3 and 4-lever
tasks"), and each iteration

- plays every room of every task as a full trial (up to ``attempt_limit`` attempts) with the
  meta-parameters theta, keeping each task's steps in its own memory; the 4-lever trials are
  the protocol's metrics (`trials`);
- once a task's memory holds more than support + query steps (``maml_support_steps`` and
  ``maml_query_steps``, 2,048 each: their ``pre_batch_size`` / ``meta_batch_size``), draws a
  support and a query batch from it at random (disjoint here) and empties it;
- takes one meta-step on the tasks that had batches: an inner REINFORCE step of size
  ``maml_inner_lr`` (1e-3, their ``lr_pre_update``) on the support batch, then TRPO on the
  adapted policies' query surrogate (table 3.2: max KL 0.01, damping 0.01;
  `MAML.trpo_meta_step`, second order through the inner step).

Baseline phase: the 4-lever task alone; transfer phases: the 3-lever task of the source schema
(congruent or incongruent) and the 4-lever task. Differences from their script, each because
theirs loses information: advantages are discounted returns-to-go computed on whole attempts
before sampling (theirs estimates GAE over the shuffled sample); every task with a batch enters
the meta-step (theirs re-creates its batch lists inside the task loop, so only the last task's
batch reached the update); and the meta-step is the exact MAML-TRPO step of Finn et al. where
theirs sums per-task TRPO steps (a first-order mixture).
"""

from __future__ import annotations

import base64
import time
from dataclasses import asdict

import numpy as np
import torch

from howwhy.inference.rl.agent_file import FORMAT, agent_file_bytes, hyperparameters_json
from howwhy.inference.rl.agents import Hyperparameters
from howwhy.inference.rl.maml import (
    MAML,
    episode_batch,
    mlp_policy,
    policy_gradient_loss,
    sample_actions,
)
from howwhy.sims.openlock.names import FOUR_LEVER_ROOMS, THREE_LEVER_ROOMS
from howwhy.studies.openlock.trials import (
    TrialRecord,
    final_value,
    found_count,
    iteration_curves,
    room_order,
)


def play_attempts(env, model, params, attempts: int, rng, options=None):
    """Play up to ``attempts`` attempts with the policy at ``params``; stop if the trial ends.

    Returns the flat step arrays (observations, actions, rewards, attempt ids) and the last info.
    """
    observation, info = env.reset(options=options)
    observations, actions, rewards, ids = [], [], [], []
    for attempt in range(attempts):
        if attempt:
            observation, _ = env.reset()
        terminated = truncated = False
        while not (terminated or truncated):
            action = int(sample_actions(model, params, observation[None], rng)[0])
            observations.append(observation)
            actions.append(action)
            observation, reward, terminated, truncated, info = env.step(action)
            rewards.append(float(reward))
            ids.append(attempt)
        if info["room_finished"]:
            break
    return (
        np.asarray(observations, np.float32),
        np.asarray(actions),
        np.asarray(rewards),
        np.asarray(ids),
        info,
    )


def _trial_options(schema, room, attempt_limit):
    return {"schema": schema, "room": room, "attempt_limit": attempt_limit, "new_trial": True}


class TaskMemory:
    """One task's steps since its last meta-step, with attempt ids unique across trials."""

    def __init__(self):
        self.parts: list[tuple] = []
        self.attempts = 0

    def add(self, observations, actions, rewards, attempt_ids) -> None:
        self.parts.append((observations, actions, rewards, attempt_ids + self.attempts))
        self.attempts += int(attempt_ids.max()) + 1 if len(attempt_ids) else 0

    def __len__(self) -> int:
        return sum(len(part[0]) for part in self.parts)

    def draw(self, support: int, query: int, gamma: float, rng) -> tuple:
        """Disjoint random (support, query) policy batches; empties the memory."""
        observations, actions, rewards, ids = (
            np.concatenate(x) for x in zip(*self.parts, strict=True)
        )
        batch = episode_batch(observations, actions, rewards, ids, gamma)
        order = rng.permutation(len(observations))
        chosen = (order[:support], order[support : support + query])
        self.parts, self.attempts = [], 0
        return tuple(tuple(tensor[index] for tensor in batch) for index in chosen)


def run_maml_protocol(config, env_factory, on_trial=None) -> dict:
    """Play ``config``'s protocol with MAML (a `trials.ProtocolConfig` with algo "maml")."""
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    h = Hyperparameters().with_overrides(**config.hyperparameters)  # checks types and ranges
    hyperparameters_json(h)  # the agent file records them: fail now, not after training
    started = time.perf_counter()
    target_rooms = room_order(FOUR_LEVER_ROOMS, config.seed, "target")
    tasks = [("target", config.schema, target_rooms)]
    if config.source_schema is not None:
        source_rooms = room_order(THREE_LEVER_ROOMS, config.seed, "source")
        tasks.insert(0, ("source", config.source_schema, source_rooms))
    env = env_factory(config.schema, target_rooms[0], config.attempt_limit, config.reward)
    env.reset(seed=config.seed)
    model = mlp_policy(int(env.observation_space.shape[0]), int(env.action_space.n), h.hidden)
    maml = MAML(model, policy_gradient_loss, inner_lr=h.maml_inner_lr)
    memories = {part: TaskMemory() for part, _, _ in tasks}
    records: list[TrialRecord] = []
    steps = 0
    meta_losses: list[float | None] = []
    for iteration in range(config.iterations):
        theta = maml.params()
        for part, schema, rooms in tasks:
            for room in rooms:
                options = _trial_options(schema, room, config.attempt_limit)
                *played, info = play_attempts(env, model, theta, config.attempt_limit, rng, options)
                memories[part].add(*played)
                steps += len(played[0])
                attempts = int(info["attempts"])
                if part == "target":
                    records.append(
                        TrialRecord(
                            "target",
                            iteration,
                            schema,
                            room,
                            attempts,
                            found_count(info) / int(info["num_solutions"]),
                            float(played[2].sum()) / max(attempts, 1),
                        )
                    )
                    if on_trial is not None:
                        on_trial()
        batches = [
            memory.draw(h.maml_support_steps, h.maml_query_steps, h.gamma, rng)
            for memory in memories.values()
            if len(memory) > h.maml_support_steps + h.maml_query_steps
        ]
        if batches:
            step = maml.trpo_meta_step(batches, max_kl=h.max_kl, damping=h.damping)
            meta_losses.append(float(step["loss_after"]))
        else:
            meta_losses.append(None)  # no task has a full batch yet: no meta-step
    curves = iteration_curves(records, config.iterations)
    return {
        **asdict(config),
        **curves,
        "final_attempts": final_value(curves["attempts"]),
        "final_solutions_found": final_value(curves["solutions_found"]),
        "room_order": list(target_rooms),
        "source": None,
        "meta_loss": meta_losses,
        "env_steps": steps,
        "seconds": round(time.perf_counter() - started, 2),
        "agent": maml_agent_bytes(model, h, env, config),
    }


def maml_agent_bytes(model, h, env, config) -> dict:
    """The meta-parameters theta as an agent file (`howwhy.inference.rl.agent_file`), base64."""
    data = agent_file_bytes(
        "maml", env.observation_space, env.action_space, h, model.state_dict(), run=asdict(config)
    )
    return {"format": FORMAT, "base64": base64.b64encode(data).decode("ascii")}
