"""Sum tree and prioritized replay: sampling follows priorities, IS weights, SB3 DQN-PE runs."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from howwhy.inference.rl.per import PrioritizedDQN, PrioritizedReplayBuffer
from howwhy.inference.rl.sumtree import SumTree


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.0, 100.0), min_size=1, max_size=40), st.data())
def test_sum_tree_total_and_find_match_a_cumulative_sum(priorities, data):
    tree = SumTree(len(priorities))
    tree.update(np.arange(len(priorities)), priorities)
    assert tree.total == pytest.approx(sum(priorities))
    if tree.total > 0:
        mass = data.draw(st.floats(0.0, tree.total, exclude_max=True))
        cumulative = np.cumsum(priorities)
        expected = int(np.searchsorted(cumulative, mass, side="right"))
        leaf = int(tree.find([mass])[0])
        assert priorities[leaf] > 0
        # round-off may pick a neighbour only when the mass sits on a boundary
        assert leaf == expected or np.isclose(cumulative[min(leaf, expected)], mass)


def test_sum_tree_sampling_frequencies_follow_priorities():
    priorities = np.array([1.0, 0.0, 3.0, 6.0, 10.0])
    tree = SumTree(len(priorities))
    tree.update(np.arange(5), priorities)
    draws = np.concatenate([tree.sample(64, np.random.default_rng(k)) for k in range(500)])
    frequencies = np.bincount(draws, minlength=5) / draws.size
    np.testing.assert_allclose(frequencies, priorities / priorities.sum(), atol=0.01)


def test_sum_tree_update_propagates_and_rejects_bad_values():
    tree = SumTree(6)
    tree.update([0, 5, 5], [2.0, 1.0, 4.0])  # the last write wins
    assert tree.total == pytest.approx(6.0)
    tree.update([0], [0.5])
    assert tree.total == pytest.approx(4.5)
    with pytest.raises(IndexError, match="leaf index 6"):
        tree.update([6], [1.0])
    with pytest.raises(ValueError, match="priority -1"):
        tree.update([1], [-1.0])
    with pytest.raises(ValueError, match="all zero"):
        SumTree(3).sample(4, np.random.default_rng(0))


@settings(max_examples=30, deadline=None)
@given(
    st.integers(1, 37), st.lists(st.lists(st.integers(0, 36), max_size=12), max_size=8), st.data()
)
def test_sum_tree_nodes_stay_the_sums_of_their_children(capacity, batches, data):
    """Single-leaf and batched updates (repeated leaves included) keep every parent exact."""
    tree = SumTree(capacity)
    expected = np.zeros(capacity)
    for batch in batches:
        leaves = [leaf % capacity for leaf in batch]
        values = data.draw(
            st.lists(st.floats(0.0, 50.0), min_size=len(leaves), max_size=len(leaves))
        )
        tree.update(leaves, values)
        for leaf, value in zip(leaves, values, strict=True):
            expected[leaf] = value  # the last write wins
        np.testing.assert_array_equal(tree.leaves, expected)
        parents = np.arange(1, tree.first_leaf)
        np.testing.assert_allclose(
            tree.nodes[parents], tree.nodes[2 * parents] + tree.nodes[2 * parents + 1], rtol=1e-12
        )
        assert tree.total == pytest.approx(expected.sum())


def _buffer(size=8, **kwargs):
    obs_space = gym.spaces.Box(-10, 10, (1,), np.float32)
    return PrioritizedReplayBuffer(size, obs_space, gym.spaces.Discrete(2), "cpu", seed=0, **kwargs)


def _fill(buffer, n):
    for i in range(n):
        obs = np.array([[float(i)]], np.float32)
        buffer.add(obs, obs + 1, np.array([0]), np.array([float(i)]), np.array([0.0]), [{}])


def test_new_transitions_get_the_largest_priority_and_updates_reweight_sampling():
    buffer = _buffer(alpha=1.0)
    _fill(buffer, 4)
    np.testing.assert_allclose(buffer.tree.leaves[:4], 1.0)
    buffer.update_priorities(np.array([0, 1, 2, 3]), np.array([0.0, 1.0, 2.0, 7.0]))
    _fill(buffer, 1)  # the fifth transition enters at max priority |7| + eps
    assert buffer.tree.leaves[4] == pytest.approx(7.0 + 1e-6)
    counts = np.zeros(8)
    for _ in range(400):
        np.add.at(counts, buffer.sample(32).indices, 1)
    expected = np.array([1e-6, 1, 2, 7, 7, 0, 0, 0])
    np.testing.assert_allclose(counts / counts.sum(), expected / expected.sum(), atol=0.01)


def test_importance_weights_are_normalised_inverse_probabilities():
    buffer = _buffer(alpha=0.5, beta=0.7)
    _fill(buffer, 4)
    buffer.update_priorities(np.arange(4), np.array([1.0, 3.0, 8.0, 15.0]) - 1e-6)
    batch = buffer.sample(256)
    p = np.array([1.0, 3.0, 8.0, 15.0]) ** 0.5
    probabilities = p / p.sum()
    expected = (4 * probabilities) ** -0.7
    expected /= expected.max()
    np.testing.assert_allclose(batch.weights.numpy().ravel(), expected[batch.indices], rtol=1e-5)
    assert batch.weights.max() <= 1.0
    # each sample's data row is the stored transition at its index
    np.testing.assert_allclose(batch.observations.numpy().ravel(), batch.indices)


def test_uniform_priorities_give_unit_weights():
    buffer = _buffer(beta=1.0)
    _fill(buffer, 8)
    _fill(buffer, 3)  # wraps around: still 8 stored
    assert buffer.stored() == 8
    np.testing.assert_allclose(buffer.sample(16).weights.numpy(), 1.0)


def test_buffer_rejects_bad_settings():
    with pytest.raises(ValueError, match="alpha"):
        _buffer(alpha=-1)
    with pytest.raises(ValueError, match="beta"):
        _buffer(beta=2)
    with pytest.raises(ValueError, match="empty"):
        _buffer().sample(4)


class ChainEnv(gym.Env):
    """Two actions; action 1 ends the episode with reward 1, action 0 with reward 0."""

    observation_space = gym.spaces.Box(0, 1, (2,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.array([1.0, 0.0], np.float32), {}

    def step(self, action):
        return np.array([0.0, 1.0], np.float32), float(action), True, False, {}


def test_prioritized_dqn_learns_and_updates_priorities():
    torch.manual_seed(0)
    model = PrioritizedDQN(
        "MlpPolicy",
        ChainEnv(),
        learning_rate=1e-2,
        buffer_size=500,
        learning_starts=20,
        batch_size=16,
        train_freq=1,
        target_update_interval=20,
        seed=0,
        epsilon_start=0.9,
        epsilon_end=0.05,
        epsilon_interval=30,
    )
    model.learn(600)
    buffer = model.replay_buffer
    assert buffer.beta > model.per_beta_start
    assert len(np.unique(buffer.tree.leaves[: buffer.stored()])) > 2  # priorities were updated
    assert model.exploration_rate < 0.06
    q = model.q_net(torch.tensor([[1.0, 0.0]])).detach().numpy()[0]
    assert q[1] > q[0]
    assert model.predict(np.array([1.0, 0.0], np.float32), deterministic=True)[0] == 1


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 8), st.lists(st.floats(0.0, 50.0), min_size=8, max_size=8))
def test_partial_buffers_sample_only_stored_transitions_with_weights_at_most_one(n, errors):
    buffer = _buffer(alpha=0.7, beta=0.5)
    _fill(buffer, n)
    buffer.update_priorities(np.arange(n), np.asarray(errors[:n]))
    batch = buffer.sample(32)
    assert batch.indices.max() < n
    weights = batch.weights.numpy()
    assert np.all(weights > 0) and np.all(weights <= 1 + 1e-6)


def test_exponential_epsilon_follows_table_3_2():
    from howwhy.inference.rl.exploration import exponential_epsilon

    assert exponential_epsilon(0, 0.9, 0.05, 50) == pytest.approx(0.9)
    assert exponential_epsilon(50, 0.9, 0.05, 50) == pytest.approx(0.05 + 0.85 / np.e)
    assert exponential_epsilon(10_000, 0.9, 0.05, 50) == pytest.approx(0.05)
