"""Prioritized experience replay (Schaul et al. 2016) plugged into stable-baselines3's DQN.

The dissertation's DQN-PE baseline (section 3.3.3.1, table 3.1). Proportional prioritisation:
transition ``i`` is replayed with probability ``P(i) = p_i^alpha / sum_k p_k^alpha`` where
``p_i = |delta_i| + eps`` is its last TD error; new transitions enter with the largest priority
seen so far so that each is replayed at least once. The bias of non-uniform replay is corrected
with importance-sampling weights ``w_i = (N * P(i))^-beta / max_k w_k``, with beta annealed
linearly from ``beta_start`` to 1 over training. The max is taken over the whole buffer (via the
smallest stored priority), as in the paper, so weights never exceed 1.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer

from howwhy.inference.rl.exploration import ExponentialEpsilonMixin
from howwhy.inference.rl.sumtree import SumTree


class PrioritizedSamples(NamedTuple):
    """SB3's ReplayBufferSamples plus the IS weights and the flat indices to re-prioritise."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None
    weights: th.Tensor
    indices: np.ndarray


class PrioritizedReplayBuffer(ReplayBuffer):
    """SB3 ReplayBuffer whose ``sample`` draws by priority; leaf = ``slot * n_envs + env``."""

    def __init__(
        self,
        buffer_size: int,
        observation_space,
        action_space,
        device="auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        alpha: float = 0.6,
        beta: float = 0.4,
        epsilon: float = 1e-6,
        seed: int | None = None,
    ):
        if optimize_memory_usage:
            raise ValueError("PrioritizedReplayBuffer does not support optimize_memory_usage=True")
        if alpha < 0:
            raise ValueError(f"PER alpha must be >= 0, got {alpha}")
        if not 0 <= beta <= 1:
            raise ValueError(f"PER beta must be in [0, 1], got {beta}")
        if epsilon <= 0:
            raise ValueError(f"PER epsilon must be > 0, got {epsilon}")
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device,
            n_envs,
            optimize_memory_usage,
            handle_timeout_termination,
        )
        self.alpha = alpha
        self.beta = beta
        self.epsilon = epsilon
        self.tree = SumTree(self.buffer_size * self.n_envs)
        self.max_priority = 1.0  # raw |delta| + eps, before the alpha power
        self.rng = np.random.default_rng(seed)

    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:
        slot = self.pos
        super().add(obs, next_obs, action, reward, done, infos)
        leaves = slot * self.n_envs + np.arange(self.n_envs)
        self.tree.update(leaves, np.full(self.n_envs, self.max_priority**self.alpha))

    def stored(self) -> int:
        return (self.buffer_size if self.full else self.pos) * self.n_envs

    def sample(self, batch_size: int, env=None) -> PrioritizedSamples:
        stored = self.stored()
        if stored == 0:
            raise ValueError("cannot sample from an empty PrioritizedReplayBuffer")
        leaves = self.tree.sample(batch_size, self.rng)
        probabilities = self.tree.leaves[leaves] / self.tree.total
        smallest = self.tree.leaves[:stored].min() / self.tree.total
        weights = (probabilities / smallest) ** (-self.beta)  # = w_i / max_k w_k
        slots, envs = np.divmod(leaves, self.n_envs)
        data = (
            self._normalize_obs(self.observations[slots, envs, :], env),
            self.actions[slots, envs, :],
            self._normalize_obs(self.next_observations[slots, envs, :], env),
            (self.dones[slots, envs] * (1 - self.timeouts[slots, envs])).reshape(-1, 1),
            self._normalize_reward(self.rewards[slots, envs].reshape(-1, 1), env),
        )
        tensors = tuple(map(self.to_torch, data))
        weight_tensor = self.to_torch(weights.astype(np.float32).reshape(-1, 1))
        return PrioritizedSamples(*tensors, None, weight_tensor, leaves)

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray) -> None:
        """Set ``p_i = |delta_i| + eps`` for the replayed transitions ``indices``."""
        td_errors = np.asarray(td_errors, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(td_errors)):
            raise ValueError("TD errors must be finite to become priorities")
        priorities = np.abs(td_errors) + self.epsilon
        self.max_priority = max(self.max_priority, float(priorities.max(initial=0.0)))
        self.tree.update(indices, priorities**self.alpha)


class PrioritizedDQN(ExponentialEpsilonMixin, DQN):
    """DQN-PE: SB3's DQN with a PrioritizedReplayBuffer, IS-weighted Huber loss and re-priority.

    ``per_alpha``, ``per_beta_start`` and ``per_epsilon`` are Schaul et al.'s alpha, beta_0 and
    epsilon (0.6, 0.4, 1e-6 there; the dissertation does not give them).
    """

    def __init__(self, *args, per_alpha=0.6, per_beta_start=0.4, per_epsilon=1e-6, **kwargs):
        kwargs["replay_buffer_class"] = PrioritizedReplayBuffer
        buffer_kwargs = dict(kwargs.pop("replay_buffer_kwargs", None) or {})
        buffer_kwargs.update(alpha=per_alpha, beta=per_beta_start, epsilon=per_epsilon)
        buffer_kwargs.setdefault("seed", kwargs.get("seed"))
        kwargs["replay_buffer_kwargs"] = buffer_kwargs
        self.per_beta_start = per_beta_start
        super().__init__(*args, **kwargs)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        buffer: PrioritizedReplayBuffer = self.replay_buffer  # type: ignore[assignment]
        # beta anneals linearly to 1 as training progresses (Schaul et al. section 3.4)
        progress = 1.0 - self._current_progress_remaining
        buffer.beta = self.per_beta_start + (1.0 - self.per_beta_start) * progress
        losses = []
        for _ in range(gradient_steps):
            batch = buffer.sample(batch_size, env=self._vec_normalize_env)
            with th.no_grad():
                next_q = self.q_net_target(batch.next_observations).max(dim=1).values
                target = batch.rewards + (1 - batch.dones) * self.gamma * next_q.reshape(-1, 1)
            current = th.gather(self.q_net(batch.observations), dim=1, index=batch.actions.long())
            elementwise = F.smooth_l1_loss(current, target, reduction="none")
            loss = (batch.weights * elementwise).mean()
            losses.append(loss.item())
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            buffer.update_priorities(batch.indices, (target - current).detach().cpu().numpy())
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))
        self.logger.record("train/per_beta", buffer.beta)
