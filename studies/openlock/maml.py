"""MAML on OpenLock (table 3.1): meta-learning over rooms as tasks, N-shot adaptation trials.

Each protocol iteration does one meta-step and one evaluation sweep:

- meta-step: every task room contributes a support set (N attempts in a fresh trial with the
  meta-parameters theta) and a query set (N attempts in another fresh trial with the adapted
  theta'); theta moves along the exact second-order MAML gradient (`howwhy.inference.rl.maml`).
  Transfer phase: tasks are the six 3-lever rooms of the source schema and the five 4-lever
  rooms of the target schema ("meta learning with 3 and 4-lever tasks"); baseline phase: the
  4-lever rooms only.
- evaluation ("N-shot adaptation on 4-lever task"): each 4-lever room is played as a trial of
  up to ``attempt_limit`` attempts starting from theta, taking one inner policy-gradient step
  on the last N attempts after every N attempts. These trials give the protocol's metrics.

The meta-optimiser is TRPO on the adapted policies (table 3.2: max KL 0.01, damping 0.01; see
`MAML.trpo_meta_step`); the meta-loss curve is the surrogate after each accepted step.
"""

from __future__ import annotations

import time
from dataclasses import asdict

import numpy as np
import torch

from howwhy.sims.openlock.names import FOUR_LEVER_ROOMS, SOURCE_SCHEMA, THREE_LEVER_ROOMS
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
    from howwhy.inference.rl.maml import sample_actions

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


def run_maml_protocol(config, env_factory, on_trial=None) -> dict:
    """Play ``config``'s protocol with MAML (a `trials.ProtocolConfig` with algo "maml")."""
    from howwhy.inference.rl.agents import Hyperparameters
    from howwhy.inference.rl.maml import MAML, episode_batch, mlp_policy, policy_gradient_loss

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    h = Hyperparameters().with_overrides(**config.hyperparameters)
    if h.maml_shots < 1:
        raise ValueError(f"maml_shots must be at least 1, got {h.maml_shots}")
    started = time.perf_counter()
    target_rooms = room_order(FOUR_LEVER_ROOMS, config.seed, "target")
    tasks = [(config.schema, room) for room in target_rooms]
    if config.phase == "transfer":
        source_rooms = room_order(THREE_LEVER_ROOMS, config.seed, "source")
        tasks = [(SOURCE_SCHEMA[config.schema], room) for room in source_rooms] + tasks
    env = env_factory(config.schema, target_rooms[0], config.attempt_limit, config.reward)
    env.reset(seed=config.seed)
    model = mlp_policy(env.observation_space.shape[0], env.action_space.n, h.hidden)
    maml = MAML(model, policy_gradient_loss, inner_lr=h.maml_inner_lr)

    def batch(steps):
        return episode_batch(steps[0], steps[1], steps[2], steps[3], h.gamma)

    records: list[TrialRecord] = []
    steps = 0
    meta_losses = []
    for iteration in range(config.iterations):
        task_batches = []
        theta = maml.params()
        for schema, room in tasks:
            options = _trial_options(schema, room, config.attempt_limit)
            support = play_attempts(env, model, theta, h.maml_shots, rng, options)
            adapted = maml.adapt(theta, batch(support))
            query = play_attempts(env, model, adapted, h.maml_shots, rng, options)
            task_batches.append((batch(support), batch(query)))
            steps += len(support[0]) + len(query[0])
        step = maml.trpo_meta_step(task_batches, max_kl=h.max_kl, damping=h.damping)
        meta_losses.append(round(step["loss_after"], 5))
        theta = maml.params()
        for room in target_rooms:
            record, played = adaptation_trial(env, maml, theta, config, room, h, rng)
            records.append(TrialRecord("target", iteration, config.schema, room, *record))
            steps += played
            if on_trial is not None:
                on_trial()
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
    }


def adaptation_trial(env, maml, theta, config, room, h, rng):
    """One N-shot adaptation trial; returns (attempts, solution fraction, reward/attempt)."""
    from howwhy.inference.rl.maml import episode_batch

    options = _trial_options(config.schema, room, config.attempt_limit)
    params = theta
    total_reward = 0.0
    played = 0
    while True:
        steps = play_attempts(env, maml.model, params, h.maml_shots, rng, options)
        options = None  # later chunks continue the same trial
        total_reward += float(steps[2].sum())
        played += len(steps[0])
        info = steps[4]
        if info["room_finished"] or info["attempts"] >= config.attempt_limit:
            break
        params = maml.adapt(params, episode_batch(*steps[:4], h.gamma))
        params = {name: p.detach() for name, p in params.items()}
    attempts = int(info["attempts"])
    return (
        attempts,
        found_count(info) / int(info["num_solutions"]),
        total_reward / attempts,
    ), played
