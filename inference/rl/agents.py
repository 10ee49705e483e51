"""The table 3.2 model-free agents: SB3 DQN, DQN-PE, A2C, PPO and sb3-contrib TRPO.

Shared (table 3.2): Adam, learning rate 3e-4, gamma 0.99, policy and value networks (128, 128)
with tanh, batch 2048, L2 0.001. L2 is the loss term 0.001 * sum(w^2) on the *value* network
(for DQN the Q-network) only, as in the dissertation's reference agents (OpenLockLearner-AAAI20,
`update_params` of A2C / PPO / TRPO / DQN), i.e. Adam weight decay 2 * 0.001 on those parameters
and none on the policy. (Decaying the policy too stops PPO from learning at all: with sparse
rewards its 320 Adam steps per batch are then driven by the decay term; see the README.)
"Batch 2048" is read as the environment steps collected per policy update for A2C, PPO and
TRPO (``n_steps``) and as the replay minibatch for DQN; PPO splits its batch into SB3's default
minibatches of 64 for 10 epochs.
DQN / DQN-PE: replay 10000, epsilon 0.9 -> 0.05 exponentially with interval 50 (see
`howwhy.inference.rl.exploration`). TRPO: max KL 0.01, damping 0.01.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import torch
from torch import nn

ALGORITHMS = ("dqn", "dqn-per", "a2c", "trpo", "ppo")  # MAML: howwhy.inference.rl.maml


@dataclass(frozen=True)
class Hyperparameters:
    """Table 3.2 values as defaults; a quick scale overrides the batch-like sizes only."""

    learning_rate: float = 3e-4
    gamma: float = 0.99
    hidden: tuple[int, ...] = (128, 128)
    batch_size: int = 2048
    l2: float = 0.001
    replay_size: int = 10_000
    epsilon_start: float = 0.9
    epsilon_end: float = 0.05
    epsilon_interval: float = 50.0
    learning_starts: int = 1000  # DQN steps of random play before training (not in table 3.2)
    max_kl: float = 0.01
    damping: float = 0.01
    ppo_minibatch: int = 64  # SB3 default; table 3.2 gives only the batch
    maml_inner_lr: float = 0.1  # MAML inner step size (not in table 3.2)
    maml_shots: int = 10  # N of "N-shot adaptation": attempts per support / query set

    def with_overrides(self, **overrides: Any) -> Hyperparameters:
        unknown = set(overrides) - set(asdict(self))
        if unknown:
            raise ValueError(f"unknown hyper-parameter(s) {sorted(unknown)}")
        return replace(self, **overrides)


def _policy_kwargs(h: Hyperparameters, on_policy: bool) -> dict:
    arch = list(h.hidden)
    return {
        "net_arch": {"pi": arch, "vf": arch} if on_policy else arch,
        "activation_fn": nn.Tanh,
        "optimizer_class": torch.optim.Adam,
        # d/dw of l2 * sum(w^2); actor-critic policies get value-only groups in `_value_only_l2`
        "optimizer_kwargs": {"weight_decay": 0.0 if on_policy else 2 * h.l2},
    }


def value_parameters(policy) -> list[nn.Parameter]:
    """The value head's parameters of an SB3 actor-critic policy (separate pi / vf networks)."""
    return [*policy.mlp_extractor.value_net.parameters(), *policy.value_net.parameters()]


def _value_only_l2(model, h: Hyperparameters) -> None:
    """Replace the actor-critic optimiser by Adam with L2 on the value network only."""
    policy = model.policy
    value_ids = {id(p) for p in value_parameters(policy)}
    groups = [
        {
            "params": [p for p in policy.parameters() if id(p) in value_ids],
            "weight_decay": 2 * h.l2,
        },
        {"params": [p for p in policy.parameters() if id(p) not in value_ids], "weight_decay": 0.0},
    ]
    policy.optimizer = torch.optim.Adam(groups, lr=h.learning_rate)


def make_agent(algo: str, env, seed: int, h: Hyperparameters = Hyperparameters()):
    """A fresh SB3 model of ``algo`` on ``env`` with table 3.2 hyper-parameters.

    The model logs nowhere: left to itself SB3 creates an empty ``SB3-<time>`` folder in the
    temp directory at every ``learn()`` call, even with verbose 0.
    """
    from stable_baselines3.common.logger import Logger

    model = _build(algo, env, seed, h)
    if algo in ("a2c", "ppo", "trpo"):
        _value_only_l2(model, h)
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def _build(algo: str, env, seed: int, h: Hyperparameters):
    common = {"learning_rate": h.learning_rate, "gamma": h.gamma, "seed": seed, "verbose": 0}
    if algo in ("dqn", "dqn-per"):
        from howwhy.inference.rl.exploration import EpsilonDQN
        from howwhy.inference.rl.per import PrioritizedDQN

        cls = PrioritizedDQN if algo == "dqn-per" else EpsilonDQN
        return cls(
            "MlpPolicy",
            env,
            buffer_size=h.replay_size,
            batch_size=h.batch_size,
            learning_starts=h.learning_starts,
            epsilon_start=h.epsilon_start,
            epsilon_end=h.epsilon_end,
            epsilon_interval=h.epsilon_interval,
            policy_kwargs=_policy_kwargs(h, on_policy=False),
            **common,
        )
    kwargs = {"n_steps": h.batch_size, "policy_kwargs": _policy_kwargs(h, on_policy=True)}
    if algo == "a2c":
        from stable_baselines3 import A2C

        return A2C("MlpPolicy", env, **kwargs, **common)
    if algo == "ppo":
        from stable_baselines3 import PPO

        minibatch = min(h.ppo_minibatch, h.batch_size)
        return PPO("MlpPolicy", env, batch_size=minibatch, **kwargs, **common)
    if algo == "trpo":
        from sb3_contrib import TRPO

        critic_minibatch = min(128, h.batch_size)  # sb3-contrib's default, within the batch
        return TRPO(
            "MlpPolicy",
            env,
            target_kl=h.max_kl,
            cg_damping=h.damping,
            batch_size=critic_minibatch,
            **kwargs,
            **common,
        )
    raise ValueError(f"unknown algorithm {algo!r} (choose from {', '.join(ALGORITHMS)})")
