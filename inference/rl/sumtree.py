"""A sum tree over non-negative priorities: O(log n) updates and proportional sampling.

Used by prioritized experience replay (Schaul et al. 2016, "proportional" variant): leaf ``i``
holds ``p_i ** alpha`` and a draw picks leaf ``i`` with probability ``p_i ** alpha / sum``.
Updates and draws are vectorised over a batch of leaves (one numpy pass per tree level).
"""

from __future__ import annotations

import numpy as np


class SumTree:
    """A complete binary tree stored in one array; node ``k`` has children ``2k`` and ``2k+1``."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"SumTree capacity must be at least 1, got {capacity}")
        self.capacity = capacity
        self.depth = max(int(np.ceil(np.log2(capacity))), 0)
        self.first_leaf = 1 << self.depth
        self.nodes = np.zeros(2 * self.first_leaf, dtype=np.float64)  # node 0 is unused

    @property
    def total(self) -> float:
        return float(self.nodes[1])

    @property
    def leaves(self) -> np.ndarray:
        return self.nodes[self.first_leaf : self.first_leaf + self.capacity]

    def update(self, indices, values) -> None:
        """Set leaves ``indices`` to ``values`` (the last write wins for a repeated index)."""
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        if indices.shape != values.shape:
            raise ValueError(f"{indices.size} indices but {values.size} values")
        if indices.size == 0:
            return
        if indices.min() < 0 or indices.max() >= self.capacity:
            bad = indices[(indices < 0) | (indices >= self.capacity)][0]
            raise IndexError(f"leaf index {bad} outside the tree's capacity {self.capacity}")
        if not np.all(np.isfinite(values)) or values.min() < 0:
            bad = values[~np.isfinite(values) | (values < 0)][0]
            raise ValueError(f"priority {bad} is not a finite non-negative number")
        if indices.size == 1:  # one new transition per env step: a plain walk up the tree
            tree = self.nodes
            node = int(indices[0]) + self.first_leaf
            tree[node] = values[0]
            while node > 1:
                node >>= 1
                tree[node] = tree[2 * node] + tree[2 * node + 1]
            return
        nodes = indices + self.first_leaf
        self.nodes[nodes] = values
        # Recompute each touched parent from its two children, one level at a time. A parent
        # listed twice gets the same sum twice (its children are final by then), so no
        # np.unique per level: that sort cost about two thirds of a 2048-leaf update.
        for _ in range(self.depth):
            nodes >>= 1
            self.nodes[nodes] = self.nodes[2 * nodes] + self.nodes[2 * nodes + 1]

    def find(self, masses) -> np.ndarray:
        """The leaf whose cumulative-priority interval holds each mass in ``[0, total)``."""
        masses = np.array(masses, dtype=np.float64).reshape(-1)
        nodes = np.ones(masses.shape, dtype=np.int64)
        for _ in range(self.depth):
            left = self.nodes[2 * nodes]
            right = masses >= left
            masses -= left * right
            nodes = 2 * nodes + right
        # Float round-off can step past the last non-empty leaf: clamp back onto a positive one.
        leaves = np.minimum(nodes - self.first_leaf, self.capacity - 1)
        empty = self.nodes[leaves + self.first_leaf] <= 0
        if np.any(empty):
            positive = np.flatnonzero(self.leaves > 0)
            if positive.size == 0:
                raise ValueError("cannot sample from a sum tree whose priorities are all zero")
            leaves[empty] = positive[
                np.searchsorted(positive, leaves[empty]).clip(0, positive.size - 1)
            ]
        return leaves

    def sample(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """Stratified proportional draw: one leaf from each of ``batch_size`` equal mass bands."""
        if self.total <= 0:
            raise ValueError("cannot sample from a sum tree whose priorities are all zero")
        edges = np.arange(batch_size, dtype=np.float64) / batch_size
        masses = (edges + rng.random(batch_size) / batch_size) * self.total
        return self.find(masses)
