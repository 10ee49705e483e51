"""Model-agnostic meta-learning (Finn et al. 2017) with torch.func, and its policy-gradient use.

MAML learns initial parameters theta such that a few gradient steps on a new task's support
data give good parameters for that task (Finn et al. eq. 1-2):

    theta'_T = theta - inner_lr * grad_theta L_T(theta; support_T)          (inner step)
    theta   <- theta - outer_lr * grad_theta sum_T L_T(theta'_T; query_T)   (meta step)

The meta-gradient differentiates through the inner step (second order) with
``torch.func.grad`` over ``torch.func.functional_call``; ``first_order=True`` drops the
second-order term (FOMAML). In the dissertation (table 3.1-3.2) tasks are OpenLock rooms, the
loss is a policy-gradient surrogate, and the meta-optimiser is TRPO (max KL 0.01, damping 0.01):
`MAML.trpo_meta_step` is that step for categorical policies, as in Finn et al.'s RL experiments:
the surrogate and the KL are both taken of the *adapted* policies theta'_T(theta) on the query
sets, so every Fisher-vector product differentiates through the inner step (third order, by
forward-over-reverse ``torch.func.jvp`` of ``grad``). `MAML.meta_step` (Adam on the meta-gradient)
serves losses that are not policies, such as the sine-regression check.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.func import functional_call, grad, jvp

Params = dict[str, torch.Tensor]
LossFn = Callable[[nn.Module, Params, Any], torch.Tensor]


class MAML:
    """Meta-learns ``model``'s initial parameters for ``loss_fn(model, params, batch)``.

    Parameters
    ----------
    model : torch.nn.Module
        The model whose parameters are theta.
    loss_fn : callable
        ``loss_fn(model, params, batch)``, the task loss L_T.
    inner_lr : float
        The inner step size, above 0.
    inner_steps : int
        Inner gradient steps per adaptation, at least 1.
    outer_lr : float
        Adam's learning rate for the meta step, above 0.
    weight_decay : float
        Adam's weight decay for the meta step.
    first_order : bool
        Drop the second-order term (FOMAML).

    Raises
    ------
    ValueError
        When ``inner_steps`` or a learning rate is out of range.
    """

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
        """Return the current meta-parameters theta, detached.

        Returns
        -------
        dict of str to torch.Tensor
            theta by parameter name.
        """
        return {name: p.detach() for name, p in self.model.named_parameters()}

    def adapt(self, params: Params, support, steps: int | None = None) -> Params:
        """Adapt: theta' after ``steps`` inner gradient steps on ``support`` (Finn et al. eq. 1).

        Parameters
        ----------
        params : dict of str to torch.Tensor
            theta.
        support : Any
            The task's support batch, as ``loss_fn`` takes it.
        steps : int, optional
            Inner steps; None: ``inner_steps``.

        Returns
        -------
        dict of str to torch.Tensor
            theta'.
        """
        inner_grad = grad(lambda p: self.loss_fn(self.model, p, support))
        for _ in range(self.inner_steps if steps is None else steps):
            grads = inner_grad(params)
            if self.first_order:
                grads = {name: g.detach() for name, g in grads.items()}
            params = {name: params[name] - self.inner_lr * grads[name] for name in params}
        return params

    def meta_loss(self, params: Params, tasks: Sequence[tuple[Any, Any]]) -> torch.Tensor:
        """Compute the mean post-adaptation query loss over ``tasks`` (Finn et al. eq. 2).

        Parameters
        ----------
        params : dict of str to torch.Tensor
            theta.
        tasks : sequence of tuple
            [(support, query), ...].

        Returns
        -------
        torch.Tensor
            The meta loss, a scalar.
        """
        losses = [self.loss_fn(self.model, self.adapt(params, s), q) for s, q in tasks]
        return torch.stack(losses).mean()

    def meta_gradient(self, tasks: Sequence[tuple[Any, Any]]) -> tuple[Params, float]:
        """Compute grad_theta of `meta_loss` at the current theta, and the loss itself.

        Parameters
        ----------
        tasks : sequence of tuple
            [(support, query), ...].

        Returns
        -------
        grads : dict of str to torch.Tensor
            The meta-gradient by parameter name.
        loss : float
            The meta loss.
        """
        value_and_grad = torch.func.grad_and_value(self.meta_loss)
        grads, loss = value_and_grad(self.params(), tasks)
        return grads, float(loss)

    def meta_step(self, tasks: Sequence[tuple[Any, Any]]) -> float:
        """Make one outer update of theta (Adam on the meta-gradient).

        Parameters
        ----------
        tasks : sequence of tuple
            [(support, query), ...].

        Returns
        -------
        float
            The meta loss before the update.
        """
        grads, loss = self.meta_gradient(tasks)
        self.optimizer.zero_grad()
        for name, p in self.model.named_parameters():
            p.grad = grads[name].detach().clone()
        self.optimizer.step()
        return loss

    def trpo_meta_step(
        self,
        tasks: Sequence[tuple[Any, Any]],
        max_kl: float = 0.01,
        damping: float = 0.01,
        cg_iterations: int = 10,
        backtracks: int = 10,
        shrink: float = 0.8,
    ) -> dict:
        """Make one TRPO update of theta on the MAML objective (Schulman 2015, Finn 2017).

        ``model`` gives action logits. Maximises the importance-weighted query advantage of the
        adapted policies subject to mean KL(pi_old' || pi') <= ``max_kl``: direction
        x = (F + damping I)^-1 g by conjugate gradients, step sqrt(2 max_kl / x'Fx) x, then a
        backtracking line search (steps shrink**k) that needs an improvement and the KL bound.

        Parameters
        ----------
        tasks : sequence of tuple
            (support, query) policy batches, each (observations, actions, advantages).
        max_kl : float
            The KL bound.
        damping : float
            The damping added to the Fisher matrix F.
        cg_iterations : int
            Conjugate-gradient iterations.
        backtracks : int
            Line-search steps at most.
        shrink : float
            The line search's step factor.

        Returns
        -------
        dict
            ``loss_before`` / ``loss_after`` (the surrogate loss), ``kl`` (the KL reached),
            ``step`` (whether a step was taken) and ``fraction`` (of the full step used).
        """
        theta = self.params()
        names = list(theta)

        def adapted_log_probs(params):  # per task: log pi_theta'(.|s) on its query states
            return [self._query_log_probs(self.adapt(params, s), q) for s, q in tasks]

        old = [log_probs.detach() for log_probs in adapted_log_probs(theta)]

        def surrogate_of(log_probs_per_task):  # minus the mean importance-weighted advantage
            losses = []
            for (_, query), log_probs, old_log_probs in zip(
                tasks, log_probs_per_task, old, strict=True
            ):
                actions, advantages = query[1], query[2]
                ratio = torch.exp(log_probs - old_log_probs).gather(1, actions[:, None])[:, 0]
                losses.append(-(ratio * advantages).mean())
            return torch.stack(losses).mean()

        def kl_of(log_probs_per_task):
            kls = [
                (o.exp() * (o - lp)).sum(1).mean()
                for lp, o in zip(log_probs_per_task, old, strict=True)
            ]
            return torch.stack(kls).mean()

        def flat(tree):
            return torch.cat([tree[name].reshape(-1) for name in names])

        def unflat(vector):
            parts = torch.split(vector, [theta[name].numel() for name in names])
            return {
                name: part.view_as(theta[name]) for name, part in zip(names, parts, strict=True)
            }

        kl_grad = grad(lambda params: kl_of(adapted_log_probs(params)))

        def fisher_vector(vector):
            return flat(jvp(kl_grad, (theta,), (unflat(vector),))[1]) + damping * vector

        gradient, loss = torch.func.grad_and_value(
            lambda params: surrogate_of(adapted_log_probs(params))
        )(theta)
        loss_before, gradient = float(loss), flat(gradient)
        direction = conjugate_gradient(fisher_vector, -gradient, cg_iterations)
        curvature = float(direction @ fisher_vector(direction))
        result = {
            "loss_before": loss_before,
            "loss_after": loss_before,
            "kl": 0.0,
            "step": False,
            "fraction": 0.0,
        }
        if not np.isfinite(curvature) or curvature <= 0:
            return result
        full_step = direction * np.sqrt(2 * max_kl / curvature)
        start = flat(theta)
        for k in range(backtracks):
            candidate = unflat((start + shrink**k * full_step).detach())
            log_probs = adapted_log_probs(candidate)  # one inner step per task per candidate
            loss, kl = float(surrogate_of(log_probs)), float(kl_of(log_probs))
            if np.isfinite(loss) and loss < loss_before and kl <= max_kl:
                with torch.no_grad():
                    for name, p in self.model.named_parameters():
                        p.copy_(candidate[name])
                return {
                    "loss_before": loss_before,
                    "loss_after": loss,
                    "kl": kl,
                    "step": True,
                    "fraction": shrink**k,
                }
        return result

    def _query_log_probs(self, params: Params, query) -> torch.Tensor:
        return torch.log_softmax(functional_call(self.model, params, (query[0],)), dim=-1)


def conjugate_gradient(matvec, b: torch.Tensor, iterations: int = 10, tolerance=1e-10):
    """Solve A x = b approximately for symmetric positive-definite A given as matvec.

    Parameters
    ----------
    matvec : callable
        x -> A x.
    b : torch.Tensor
        The right side.
    iterations : int
        Conjugate-gradient iterations at most.
    tolerance : float
        Stop once the squared residual is below it.

    Returns
    -------
    torch.Tensor
        x.
    """
    x = torch.zeros_like(b)
    residual = b.clone()
    direction = b.clone()
    rr = residual @ residual
    for _ in range(iterations):
        if rr < tolerance:
            break
        a_direction = matvec(direction)
        alpha = rr / (direction @ a_direction)
        x = x + alpha * direction
        residual = residual - alpha * a_direction
        rr_new = residual @ residual
        direction = residual + (rr_new / rr) * direction
        rr = rr_new
    return x


def mlp_policy(observation_size: int, actions: int, hidden=(128, 128)) -> nn.Module:
    """Build the table 3.2 network: a tanh MLP giving action logits.

    Parameters
    ----------
    observation_size : int
        The observation's length.
    actions : int
        The number of actions.
    hidden : tuple of int
        The hidden widths.

    Returns
    -------
    torch.nn.Module
        The network.
    """
    layers: list[nn.Module] = []
    size = observation_size
    for width in hidden:
        layers += [nn.Linear(size, width), nn.Tanh()]
        size = width
    layers.append(nn.Linear(size, actions))
    return nn.Sequential(*layers)


def policy_gradient_loss(model: nn.Module, params: Params, batch) -> torch.Tensor:
    """Compute the REINFORCE surrogate -mean(log pi(a|s) * advantage) for a batch.

    Parameters
    ----------
    model : torch.nn.Module
        The policy network.
    params : dict of str to torch.Tensor
        Its parameters.
    batch : tuple
        (observations, actions, advantages).

    Returns
    -------
    torch.Tensor
        The loss, a scalar.
    """
    observations, actions, advantages = batch
    logits = functional_call(model, params, (observations,))
    log_probs = torch.log_softmax(logits, dim=-1).gather(1, actions[:, None]).squeeze(1)
    return -(log_probs * advantages).mean()


def sample_actions(model, params: Params, observations: np.ndarray, rng: np.random.Generator):
    """Draw actions from the categorical policy for a batch of observations.

    Parameters
    ----------
    model : torch.nn.Module
        The policy network.
    params : dict of str to torch.Tensor
        Its parameters.
    observations : numpy.ndarray
        The observations, one per row.
    rng : numpy.random.Generator
        The generator to draw with.

    Returns
    -------
    numpy.ndarray
        One action per observation.
    """
    with torch.no_grad():
        logits = functional_call(
            model, params, (torch.as_tensor(observations, dtype=torch.float32),)
        )
        probabilities = torch.softmax(logits, dim=-1).numpy().astype(np.float64)
    cumulative = probabilities.cumsum(axis=1)
    draws = rng.random((len(observations), 1)) * cumulative[:, -1:]
    return (draws > cumulative).sum(axis=1).clip(0, probabilities.shape[1] - 1)


def episode_batch(observations, actions, rewards, episode_ids, gamma: float):
    """Build a policy-gradient batch from flat step arrays: discounted return-to-go minus its mean.

    The mean-return baseline and unit scaling keep the inner step size meaningful across
    reward strategies whose magnitudes differ by 100x.

    Parameters
    ----------
    observations : array_like
        One observation per step.
    actions : array_like
        One action per step.
    rewards : array_like
        One reward per step.
    episode_ids : array_like
        The episode of each step (consecutive steps of one episode share it).
    gamma : float
        The discount factor.

    Returns
    -------
    tuple of torch.Tensor
        (observations, actions, advantages), advantages scaled to unit std.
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
