"""MAML with torch.func: exact second-order meta-gradients, and meta-learning a toy task family."""

import numpy as np
import pytest
import torch
from torch import nn
from torch.func import functional_call

from howwhy.inference.rl.maml import (
    MAML,
    conjugate_gradient,
    episode_batch,
    policy_gradient_loss,
    sample_actions,
)


class Scalar(nn.Module):
    def __init__(self, value):
        super().__init__()
        self.p = nn.Parameter(torch.tensor(value))

    def forward(self, x):
        return self.p * x


def _quadratic(model, params, target):
    return 0.5 * (functional_call(model, params, (torch.tensor(1.0),)) - target) ** 2


@pytest.mark.parametrize("first_order", [False, True])
def test_meta_gradient_of_a_quadratic_matches_the_closed_form(first_order):
    # L_T(p) = (p - c)^2 / 2; p' = p - a (p - c_s); dL(p')/dp = (p' - c_q)(1 - a) exactly
    maml = MAML(Scalar(2.0), _quadratic, inner_lr=0.3, first_order=first_order)
    tasks = [(torch.tensor(1.0), torch.tensor(-1.0)), (torch.tensor(4.0), torch.tensor(0.5))]
    grads, loss = maml.meta_gradient(tasks)
    expected_grad, expected_loss = 0.0, 0.0
    for support, query in tasks:
        adapted = 2.0 - 0.3 * (2.0 - float(support))
        expected_grad += (adapted - float(query)) * (1.0 if first_order else 0.7) / 2
        expected_loss += 0.5 * (adapted - float(query)) ** 2 / 2
    assert float(grads["p"]) == pytest.approx(expected_grad, rel=1e-6)
    assert loss == pytest.approx(expected_loss, rel=1e-6)


def _regression_loss(model, params, batch):
    x, y = batch
    return ((functional_call(model, params, (x,)) - y) ** 2).mean()


def _sine_task(rng):
    amplitude, phase = rng.uniform(0.5, 2.0), rng.uniform(0, np.pi)

    def draw(n):
        x = rng.uniform(-3, 3, (n, 1))
        return torch.tensor(x, dtype=torch.float32), torch.tensor(
            amplitude * np.sin(x + phase), dtype=torch.float32
        )

    return draw(10), draw(10)


def test_meta_training_lowers_the_post_adaptation_loss_on_new_tasks():
    torch.manual_seed(0)
    model = nn.Sequential(
        nn.Linear(1, 32), nn.Tanh(), nn.Linear(32, 32), nn.Tanh(), nn.Linear(32, 1)
    )
    maml = MAML(model, _regression_loss, inner_lr=0.05, inner_steps=1, outer_lr=3e-3)
    held_out = [_sine_task(np.random.default_rng(1000 + k)) for k in range(20)]
    before = float(maml.meta_loss(maml.params(), held_out))
    rng = np.random.default_rng(0)
    for _ in range(300):
        maml.meta_step([_sine_task(rng) for _ in range(4)])
    after = float(maml.meta_loss(maml.params(), held_out))
    assert after < 0.6 * before
    # adaptation helps: one inner step lowers the query loss relative to theta itself
    unadapted = np.mean([float(_regression_loss(model, maml.params(), q)) for _, q in held_out])
    assert after < unadapted


def test_policy_gradient_inner_step_raises_the_probability_of_rewarded_actions():
    torch.manual_seed(0)
    model = nn.Linear(2, 3)
    maml = MAML(model, policy_gradient_loss, inner_lr=1.0)
    rng = np.random.default_rng(0)
    observations = np.tile([[1.0, 0.0]], (60, 1))
    actions = sample_actions(model, maml.params(), observations, rng)
    rewards = (actions == 2).astype(float)
    batch = episode_batch(observations, actions, rewards, np.arange(60), gamma=0.99)
    adapted = maml.adapt(maml.params(), batch)

    def p2(params):
        logits = functional_call(model, params, (torch.tensor([[1.0, 0.0]]),))
        return float(torch.softmax(logits, -1)[0, 2])

    assert p2(adapted) > p2(maml.params()) + 0.05


def test_episode_batch_discounts_within_episodes_only():
    obs, actions, adv = episode_batch(
        np.zeros((4, 1)), [0, 1, 0, 1], [0.0, 1.0, 0.0, 0.0], [0, 0, 1, 1], gamma=0.5
    )
    returns = np.array([0.5, 1.0, 0.0, 0.0])
    expected = (returns - returns.mean()) / returns.std()
    np.testing.assert_allclose(adv.numpy(), expected, rtol=1e-6)
    assert actions.dtype == torch.int64


def test_bad_settings_are_rejected():
    with pytest.raises(ValueError, match="inner_steps"):
        MAML(nn.Linear(1, 1), _regression_loss, inner_steps=0)


def test_conjugate_gradient_solves_a_positive_definite_system():
    rng = np.random.default_rng(0)
    m = rng.normal(size=(6, 6))
    a = torch.tensor(m @ m.T + 6 * np.eye(6))
    b = torch.tensor(rng.normal(size=6))
    x = conjugate_gradient(lambda v: a @ v, b, iterations=20)
    np.testing.assert_allclose(x.numpy(), np.linalg.solve(a.numpy(), b.numpy()), rtol=1e-6)


def _bandit_tasks(model, maml, rng, rewarded=(2, 1)):
    """(support, query) pairs of a 3-armed bandit per task; task k rewards arm rewarded[k]."""
    tasks = []
    for k, arm in enumerate(rewarded):
        observation = np.tile(np.eye(2)[k], (40, 1))
        batches = []
        for _ in range(2):
            actions = sample_actions(model, maml.params(), observation, rng)
            rewards = (actions == arm).astype(float)
            batches.append(episode_batch(observation, actions, rewards, np.arange(40), 0.99))
        tasks.append(tuple(batches))
    return tasks


def test_trpo_meta_step_moves_the_adapted_policies_by_the_kl_bound():
    """Natural-gradient step of the adapted policies: its KL matches the bound (so the
    third-order Fisher-vector products are right) and the surrogate improves."""
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(2, 8), nn.Tanh(), nn.Linear(8, 3))
    maml = MAML(model, policy_gradient_loss, inner_lr=0.5)
    tasks = _bandit_tasks(model, maml, np.random.default_rng(0))
    before = {name: p.clone() for name, p in maml.params().items()}
    result = maml.trpo_meta_step(tasks, max_kl=1e-4, damping=1e-5, cg_iterations=30)
    assert result["step"] and result["loss_after"] < result["loss_before"]
    # the full step has 0.5 s'Fs = max_kl, so the KL of the step taken is max_kl * fraction^2
    assert result["kl"] <= 1e-4
    assert result["kl"] == pytest.approx(1e-4 * result["fraction"] ** 2, rel=0.25)
    assert any(not torch.equal(before[n], p) for n, p in maml.params().items())


def test_trpo_meta_training_raises_the_adapted_probability_of_each_tasks_arm():
    torch.manual_seed(1)
    model = nn.Sequential(nn.Linear(2, 8), nn.Tanh(), nn.Linear(8, 3))
    maml = MAML(model, policy_gradient_loss, inner_lr=0.5)
    rng = np.random.default_rng(1)

    def adapted_arm_probability():
        total = 0.0
        for (support, _), arm in zip(_bandit_tasks(model, maml, rng), (2, 1), strict=True):
            logits = functional_call(model, maml.adapt(maml.params(), support), (support[0],))
            total += float(torch.softmax(logits, -1)[:, arm].mean()) / 2
        return total

    start = adapted_arm_probability()
    for _ in range(30):
        maml.trpo_meta_step(_bandit_tasks(model, maml, rng), max_kl=0.01, damping=0.01)
    assert adapted_arm_probability() > start + 0.2
