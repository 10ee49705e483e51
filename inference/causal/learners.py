"""The causal learners behind one contract: the `Learner` protocol and their registry.

`howwhy.sims.openlock.protocol.run_rooms` plays any agent through rooms; a causal learner is such
an agent, built from an ablation (`names.ABLATIONS`), a seed and the options its entry lists.
`LEARNERS` names them as `howwhy openlock study --space` does; `make_learner` builds one and
refuses an option the learner does not take, so a study never passes one silently unused.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from howwhy.inference.causal.compact import CompactCausalAgent
from howwhy.inference.causal.faithful import FaithfulCausalAgent
from howwhy.inference.causal.sampled import SampledCausalAgent


@runtime_checkable
class Learner(Protocol):
    """What `run_rooms` calls, room by room.

    The learner sees what the env shows (observations with the lever colours, rewards,
    ``info``: the room's number of solutions and whether an action changed something), never
    the room's solutions.
    """

    ablation: str

    def begin_room(self, observation, info) -> None:
        """Start a room (trial) from the env's first observation and ``info``."""
        ...

    def act(self, observation, info) -> int:
        """Return the next action (0-14) for the current observation."""
        ...

    def update(self, action, observation, reward, terminated, info) -> None:
        """Learn from what ``action`` did (the env's step return values)."""
        ...

    def end_room(self, info) -> None:
        """Fold the finished room into what carries over to the next one."""
        ...


@dataclass(frozen=True)
class Registration:
    """One learner of the registry.

    Attributes
    ----------
    name : str
        Its name, as ``--space`` gives it.
    build : callable
        ``build(ablation, seed=..., **options)`` returns a `Learner`.
    options : tuple of str
        The options it takes besides ``ablation`` and ``seed``.
    max_solutions : int
        The most solutions a room may have for it.
    summary : str
        One line for ``--help``.
    """

    name: str
    build: Callable[..., Learner]
    options: tuple[str, ...]
    max_solutions: int
    summary: str


LEARNERS = {
    entry.name: entry
    for entry in (
        Registration(
            "faithful",
            FaithfulCausalAgent,
            ("likelihood", "top_down", "scoring"),
            FaithfulCausalAgent.MAX_ENUMERATED_SOLUTIONS,
            "the authors' hypothesis space (1,980 relations, 216,000 chains, abstract schemas "
            "from their generator, g^I enumerated after each solution)",
        ),
        Registration(
            "sampled",
            SampledCausalAgent,
            ("likelihood", "top_down", "scoring", "samples"),
            SampledCausalAgent.MAX_ENUMERATED_SOLUTIONS,
            "the faithful learner with g^I sampled within each abstract schema instead of "
            "enumerated (section 3.5.1's future work)",
        ),
        Registration(
            "compact",
            CompactCausalAgent,
            ("likelihood",),
            CompactCausalAgent.MAX_SOLUTIONS,
            "a teaching simplification, not the dissertation's model: the same theory on 42 "
            "push-push-door chains, with the text's top-down and subchain scoring only",
        ),
    )
}


def registration(name: str) -> Registration:
    """Return the registry entry ``name``.

    Parameters
    ----------
    name : str
        A key of `LEARNERS`.

    Returns
    -------
    Registration
        The entry.

    Raises
    ------
    ValueError
        Naming the known learners, when ``name`` is not one.
    """
    if name not in LEARNERS:
        raise ValueError(f"space: unknown {name!r} (known: {', '.join(LEARNERS)})")
    return LEARNERS[name]


def make_learner(name: str, ablation: str = "none", seed: int = 0, **options) -> Learner:
    """Build a new learner.

    Parameters
    ----------
    name : str
        A key of `LEARNERS`.
    ablation : str
        One of `howwhy.inference.causal.names.ABLATIONS`.
    seed : int
        The learner's seed.
    **options
        The options its entry lists (``likelihood``, ``top_down``, ``scoring``, ``samples``).

    Returns
    -------
    Learner
        The new learner.

    Raises
    ------
    ValueError
        For an unknown learner or an option it does not take.
    """
    entry = registration(name)
    unused = sorted(set(options) - set(entry.options))
    if unused:
        takes = ", ".join(entry.options) or "none"
        raise ValueError(f"space {name}: takes no {', '.join(unused)} (its options: {takes})")
    return entry.build(ablation, seed=seed, **options)
