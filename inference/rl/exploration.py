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
