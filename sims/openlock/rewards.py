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
    """The values the reward strategies pay (the authors' code's, spec "Reward strategies").

    Attributes
    ----------
    unlock : float
        Paid when the door becomes unlocked.
    open : float
        Paid when the door opens (the largest).
    state_change : float
        Paid by strategy C for every action that moves something.
    no_change : float
        The penalty of the +N strategies for an action that moves nothing.
    partial_sequence : float
        Paid by N+M+P whenever the attempt so far is a proper prefix of a solution.
    solution_multiplier : float
        Multiplies the N+M strategies' ``open`` for a new solution (10 in the authors' code, 1.5
        in the earlier paper).

    Raises
    ------
    TypeError
        Naming the field, for a value that is not a number.
    ValueError
        Naming the field, for NaN or infinity (either would make every reward of a table NaN).
    """

    unlock: float = 10.0
    open: float = 50.0
    state_change: float = 0.5
    no_change: float = -0.5
    partial_sequence: float = 1.0
    solution_multiplier: float = 10.0

    def __post_init__(self):
        """Store each value as a finite float, or refuse it (see the class's Raises)."""
        for f in fields(self):  # NaN or infinity would make every reward of a table NaN
            object.__setattr__(
                self, f.name, finite_number(getattr(self, f.name), f"RewardValues.{f.name}")
            )


def reward_values(values, source: str = "reward_values") -> RewardValues:
    """Read reward values from None, a RewardValues, or a dict of some of its fields.

    Parameters
    ----------
    values : None, RewardValues or dict
        The values; a dict's missing fields keep their defaults.
    source : str
        Where they came from, for the error.

    Returns
    -------
    RewardValues
        The values.

    Raises
    ------
    ValueError
        Naming ``source`` and the key, for an unknown key or a non-finite number.
    TypeError
        Naming ``source`` (and the key), for a value of another type.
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
    """Check a reward strategy's name.

    Parameters
    ----------
    strategy : str
        One of `names.STRATEGIES`.
    source : str
        Where it came from, for the error.

    Returns
    -------
    str
        ``strategy``.

    Raises
    ------
    ValueError
        Naming ``source`` and the known strategies, for an unknown name.
    """
    if strategy not in STRATEGIES:
        raise ValueError(f"{source}: unknown reward strategy {strategy!r} (known: {STRATEGIES})")
    return strategy


def reward(
    strategy: str, values: RewardValues, changed, unlocked, opened, new_solution, prefix, prefix_new
):
    """Compute the reward of one action from its outcome flags.

    The flags are bools or bool arrays of one shape; `reward_table` evaluates every combination.

    Parameters
    ----------
    strategy : str
        The reward strategy (see the module's description).
    values : RewardValues
        The values it pays.
    changed : bool or numpy.ndarray
        The action moved a lever or the door.
    unlocked : bool or numpy.ndarray
        The door became unlocked.
    opened : bool or numpy.ndarray
        The door opened.
    new_solution : bool or numpy.ndarray
        It opened with a solution not found yet in the trial.
    prefix : bool or numpy.ndarray
        The attempt so far is a proper prefix of a solution.
    prefix_new : bool or numpy.ndarray
        ... of a solution not found yet.

    Returns
    -------
    float or numpy.ndarray
        The reward, the flags' shape.
    """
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
    """Return the index into `reward_table` of an outcome (bit k is ``FLAGS[k]``).

    Parameters
    ----------
    changed : bool or numpy.ndarray
        The action moved something (bit 0).
    unlocked : bool or numpy.ndarray
        The door became unlocked (bit 1).
    opened : bool or numpy.ndarray
        The door opened (bit 2).
    new_solution : bool or numpy.ndarray
        With a solution not found yet (bit 3).
    prefix : bool or numpy.ndarray
        The attempt so far is a proper prefix of a solution (bit 4).
    prefix_new : bool or numpy.ndarray
        ... of a solution not found yet (bit 5).

    Returns
    -------
    int or numpy.ndarray
        Indices 0-63; arrays of flags give an array of indices.
    """
    return (
        changed * 1 + unlocked * 2 + opened * 4 + new_solution * 8 + prefix * 16 + prefix_new * 32
    )


def reward_table(strategy: str, values: RewardValues | dict | None = None) -> np.ndarray:
    """Tabulate the reward of every outcome-flag combination.

    Parameters
    ----------
    strategy : str
        The reward strategy.
    values : RewardValues or dict, optional
        The values it pays (see `reward_values`).

    Returns
    -------
    numpy.ndarray
        (64,) float64 rewards, read-only, indexed by `flag_index`.

    Raises
    ------
    ValueError
        For an unknown strategy or a bad value.
    """
    check_strategy(strategy)
    values = reward_values(values)
    index = np.arange(1 << len(FLAGS))
    flags = [(index >> k & 1).astype(bool) for k in range(len(FLAGS))]
    table = np.asarray(reward(strategy, values, *flags), dtype=np.float64)
    table = np.broadcast_to(table, index.shape).copy()
    table.setflags(write=False)
    return table
