"""Exponentially decaying epsilon-greedy exploration for DQN agents (table 3.2).

Table 3.2 gives epsilon 0.9 decaying exponentially to 0.05 with "decay interval 50". We read
the interval as the time constant of ``eps(t) = end + (start - end) * exp(-t / interval)`` with
``t`` counted in finished episodes (OpenLock attempts); SB3's own schedule is linear in steps.
"""

from __future__ import annotations

import math

from stable_baselines3 import DQN


def exponential_epsilon(episode: int, start: float, end: float, interval: float) -> float:
    """Epsilon after ``episode`` finished episodes."""
    return end + (start - end) * math.exp(-episode / interval)


class ExponentialEpsilonMixin:
    """Replaces SB3 DQN's linear exploration schedule by `exponential_epsilon` in episodes."""

    def __init__(self, *args, epsilon_start=0.9, epsilon_end=0.05, epsilon_interval=50.0, **kwargs):
        if not 0 <= epsilon_end <= epsilon_start <= 1:
            raise ValueError(
                f"need 0 <= epsilon_end <= epsilon_start <= 1, got {epsilon_end}, {epsilon_start}"
            )
        if epsilon_interval <= 0:
            raise ValueError(f"epsilon_interval must be > 0, got {epsilon_interval}")
        self.epsilon_start = epsilon_start
        self.epsilon_end = epsilon_end
        self.epsilon_interval = epsilon_interval
        super().__init__(*args, **kwargs)
        self.exploration_rate = epsilon_start

    def _on_step(self) -> None:
        super()._on_step()
        self.exploration_rate = exponential_epsilon(
            self._episode_num, self.epsilon_start, self.epsilon_end, self.epsilon_interval
        )
        self.logger.record("rollout/exploration_rate", self.exploration_rate)


class EpsilonDQN(ExponentialEpsilonMixin, DQN):
    """SB3's DQN with the table 3.2 exponential epsilon schedule."""


class TrialUpdates:
    """The reference DQN script's learning schedule, driven by the protocol at each trial's end.

    OpenLockLearner-AAAI20 ``dqn_open_lock.py`` acts epsilon-greedily with epsilon fixed at its
    start value (``QDiscretePolicy.iter`` is never advanced, so the exponential decay never
    starts), and after each *trial* (up to 700 attempts) takes one gradient step on a
    ``batch_size`` replay sample once the memory holds more than that, then copies the Q-network
    into the target network whenever ``(updates + 1) % target_update`` is non-zero: 9 of every
    10 updates, where the parameter's name suggests every 10th.
    """

    def __init__(self, model, batch_size: int, target_update: int = 10):
        self.model = model
        self.batch_size = batch_size
        self.target_update = target_update
        self.updates = 0

    def trial_finished(self) -> None:
        model = self.model
        if model.replay_buffer.size() <= self.batch_size:
            return
        model.train(gradient_steps=1, batch_size=self.batch_size)
        self.updates += 1
        if (self.updates + 1) % self.target_update:
            model.q_net_target.load_state_dict(model.q_net.state_dict())
