"""OpenLock reward strategies of section 3.3.3.1 (B, U, B+N, U+N, N+M, N+M+P).

`reward` is the one formula; `reward_table` evaluates it on every combination of an action's
six outcome flags, so that the single env and the batched core both pay one table lookup:

- B: ``unlock`` when the door becomes unlocked, ``open`` (the largest) when it opens.
- U: like B, but only for a solution not yet found in this trial (unlocking counts when the
  attempt so far leads to an unfound solution).
- +N: ``no_change`` (a penalty) for an action that moves nothing (an immovable lever).
- N+M: B + N, and opening with a new solution is multiplied by ``solution_multiplier``.
- N+M+P: N+M plus ``partial_sequence`` whenever the attempt so far is a proper prefix of a
  solution of the room, found or not.
- C: B plus ``state_change`` for every action that moves something (the authors' code's
  "change state" reward; not one of the dissertation's six, kept because the spec lists it).

Values are the authors' code's (spec, "Reward strategies"); the multiplier is 10 there and
1.5 in the earlier paper, hence a parameter.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from howwhy.sims.openlock.checks import finite_number
from howwhy.sims.openlock.names import STRATEGIES


@dataclass(frozen=True)
class RewardValues:
    unlock: float = 10.0
    open: float = 50.0
    state_change: float = 0.5
    no_change: float = -0.5
    partial_sequence: float = 1.0
    solution_multiplier: float = 10.0

    def __post_init__(self):
        for f in fields(self):  # NaN or infinity would make every reward of a table NaN
            object.__setattr__(
                self, f.name, finite_number(getattr(self, f.name), f"RewardValues.{f.name}")
            )


def reward_values(values, source: str = "reward_values") -> RewardValues:
    """``values`` (None, a RewardValues, or a dict of some of its fields) as a RewardValues.

    Unknown keys and non-finite numbers raise ValueError, other types TypeError, naming
    ``source`` and the key.
    """
    if values is None:
        return RewardValues()
    if isinstance(values, RewardValues):
        return values
    if not isinstance(values, Mapping):
        raise TypeError(f"{source}: {values!r} is not a dict or RewardValues")
    known = [f.name for f in fields(RewardValues)]
    unknown = set(values) - set(known)
    if unknown:
        raise ValueError(
            f"{source}: unknown keys {sorted(map(str, unknown))} (known: {sorted(known)})"
        )
    return RewardValues(
        **{key: finite_number(value, f"{source}[{key!r}]") for key, value in values.items()}
    )


def check_strategy(strategy: str, source: str = "reward_strategy") -> str:
    if strategy not in STRATEGIES:
        raise ValueError(f"{source}: unknown reward strategy {strategy!r} (known: {STRATEGIES})")
    return strategy


def reward(
    strategy: str, values: RewardValues, changed, unlocked, opened, new_solution, prefix, prefix_new
):
    """The reward of one action from its outcome flags (bools or same-shape bool arrays)."""
    unique = strategy in ("U", "U+N")
    open_gate = new_solution if unique else True
    unlock_gate = prefix_new if unique else True
    multiplier = 1.0
    if strategy in ("N+M", "N+M+P"):
        multiplier = np.where(new_solution, values.solution_multiplier, 1.0)
    total = values.open * (opened & open_gate) * multiplier + values.unlock * (
        unlocked & ~np.asarray(opened) & unlock_gate
    )
    if strategy in ("B+N", "U+N", "N+M", "N+M+P"):
        total = total + values.no_change * ~np.asarray(changed)
    if strategy == "N+M+P":
        total = total + values.partial_sequence * np.asarray(prefix)
    if strategy == "C":
        total = total + values.state_change * np.asarray(changed)
    return total


FLAGS = ("changed", "unlocked", "opened", "new_solution", "prefix", "prefix_new")


def flag_index(changed, unlocked, opened, new_solution, prefix, prefix_new):
    """Index into `reward_table` of an outcome (bit k is ``FLAGS[k]``; works on arrays too)."""
    return (
        changed * 1 + unlocked * 2 + opened * 4 + new_solution * 8 + prefix * 16 + prefix_new * 32
    )


def reward_table(strategy: str, values: RewardValues | dict | None = None) -> np.ndarray:
    """The reward of every outcome-flag combination, shape (64,), indexed by `flag_index`."""
    check_strategy(strategy)
    values = reward_values(values)
    index = np.arange(1 << len(FLAGS))
    flags = [(index >> k & 1).astype(bool) for k in range(len(FLAGS))]
    table = np.asarray(reward(strategy, values, *flags), dtype=np.float64)
    table = np.broadcast_to(table, index.shape).copy()
    table.setflags(write=False)
    return table
