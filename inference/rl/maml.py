"""Model-agnostic meta-learning (Finn et al. 2017) with torch.func, and its policy-gradient use.

MAML learns initial parameters theta such that a few gradient steps on a new task's support
data give good parameters for that task (Finn et al. eq. 1-2):

    theta'_T = theta - inner_lr * grad_theta L_T(theta; support_T)          (inner step)
    theta   <- theta - outer_lr * grad_theta sum_T L_T(theta'_T; query_T)   (meta step)

The meta-gradient differentiates through the inner step (second order) with
``torch.func.grad`` over ``torch.func.functional_call``; ``first_order=True`` drops the
second-order term (FOMAML). In the dissertation (table 3.1-3.2) tasks are OpenLock rooms, the
loss is a policy-gradient surrogate, and the meta-optimiser is TRPO. Here the meta-optimiser is
Adam on the exact meta-gradient (documented deviation: a TRPO meta-step needs a conjugate-gradient
solve through second-order meta-gradients for every Fisher-vector product, which is beyond the
CPU budget of this project's sweeps).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.func import functional_call, grad

Params = dict[str, torch.Tensor]
LossFn = Callable[[nn.Module, Params, Any], torch.Tensor]


class MAML:
    """Meta-learns ``model``'s initial parameters for ``loss_fn(model, params, batch)``."""

    def __init__(
        self,
        model: nn.Module,
        loss_fn: LossFn,
        inner_lr: float = 0.1,
        inner_steps: int = 1,
        outer_lr: float = 3e-4,
        weight_decay: float = 0.0,
        first_order: bool = False,
    ):
        if inner_steps < 1:
            raise ValueError(f"MAML inner_steps must be at least 1, got {inner_steps}")
        if inner_lr <= 0 or outer_lr <= 0:
            raise ValueError(f"MAML learning rates must be > 0, got {inner_lr}, {outer_lr}")
        self.model = model
        self.loss_fn = loss_fn
        self.inner_lr = inner_lr
        self.inner_steps = inner_steps
        self.first_order = first_order
        self.optimizer = torch.optim.Adam(
            model.parameters(), lr=outer_lr, weight_decay=weight_decay
        )

    def params(self) -> Params:
        """The current meta-parameters theta, detached."""
        return {name: p.detach() for name, p in self.model.named_parameters()}

    def adapt(self, params: Params, support, steps: int | None = None) -> Params:
        """theta' after ``steps`` inner gradient steps on ``support`` (Finn et al. eq. 1)."""
        inner_grad = grad(lambda p: self.loss_fn(self.model, p, support))
        for _ in range(self.inner_steps if steps is None else steps):
            grads = inner_grad(params)
            if self.first_order:
                grads = {name: g.detach() for name, g in grads.items()}
            params = {name: params[name] - self.inner_lr * grads[name] for name in params}
        return params

    def meta_loss(self, params: Params, tasks: Sequence[tuple[Any, Any]]) -> torch.Tensor:
        """Mean post-adaptation query loss over ``tasks`` = [(support, query), ...] (eq. 2)."""
        losses = [self.loss_fn(self.model, self.adapt(params, s), q) for s, q in tasks]
        return torch.stack(losses).mean()

    def meta_gradient(self, tasks: Sequence[tuple[Any, Any]]) -> tuple[Params, float]:
        """grad_theta of `meta_loss` at the current theta, and the loss itself."""
        value_and_grad = torch.func.grad_and_value(self.meta_loss)
        grads, loss = value_and_grad(self.params(), tasks)
        return grads, float(loss)

    def meta_step(self, tasks: Sequence[tuple[Any, Any]]) -> float:
        """One outer update of theta (Adam on the meta-gradient); returns the meta loss."""
        grads, loss = self.meta_gradient(tasks)
        self.optimizer.zero_grad()
        for name, p in self.model.named_parameters():
            p.grad = grads[name].detach().clone()
        self.optimizer.step()
        return loss


def mlp_policy(observation_size: int, actions: int, hidden=(128, 128)) -> nn.Module:
    """The table 3.2 network: tanh MLP giving action logits."""
    layers: list[nn.Module] = []
    size = observation_size
    for width in hidden:
        layers += [nn.Linear(size, width), nn.Tanh()]
        size = width
    layers.append(nn.Linear(size, actions))
    return nn.Sequential(*layers)


def policy_gradient_loss(model: nn.Module, params: Params, batch) -> torch.Tensor:
    """REINFORCE surrogate -mean(log pi(a|s) * advantage) for a batch (obs, actions, adv)."""
    observations, actions, advantages = batch
    logits = functional_call(model, params, (observations,))
    log_probs = torch.log_softmax(logits, dim=-1).gather(1, actions[:, None]).squeeze(1)
    return -(log_probs * advantages).mean()


def sample_actions(model, params: Params, observations: np.ndarray, rng: np.random.Generator):
    """Draw actions from the categorical policy for a batch of observations."""
    with torch.no_grad():
        logits = functional_call(
            model, params, (torch.as_tensor(observations, dtype=torch.float32),)
        )
        probabilities = torch.softmax(logits, dim=-1).numpy().astype(np.float64)
    cumulative = probabilities.cumsum(axis=1)
    draws = rng.random((len(observations), 1)) * cumulative[:, -1:]
    return (draws > cumulative).sum(axis=1).clip(0, probabilities.shape[1] - 1)


def episode_batch(observations, actions, rewards, episode_ids, gamma: float):
    """Policy-gradient batch from flat step arrays: discounted return-to-go minus its mean.

    The mean-return baseline and unit scaling keep the inner step size meaningful across
    reward strategies whose magnitudes differ by 100x.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    episode_ids = np.asarray(episode_ids)
    returns = np.zeros_like(rewards)
    running = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        if t == len(rewards) - 1 or episode_ids[t + 1] != episode_ids[t]:
            running = 0.0
        running = rewards[t] + gamma * running
        returns[t] = running
    advantages = returns - returns.mean()
    scale = advantages.std()
    if scale > 1e-8:
        advantages = advantages / scale
    return (
        torch.as_tensor(np.asarray(observations), dtype=torch.float32),
        torch.as_tensor(np.asarray(actions), dtype=torch.int64),
        torch.as_tensor(advantages, dtype=torch.float32),
    )
