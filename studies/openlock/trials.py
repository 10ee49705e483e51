"""The RL protocol's shared pieces: its configuration, room order, trial records and curves.

Both learners of the protocol use them: the SB3 learners (`rl_protocol`) and MAML (`maml`).
An *attempt* is one gymnasium episode (at most 3 actions); a *trial* is one room, which ends
when every solution is found or after ``attempt_limit`` attempts (700 in the dissertation); an
*iteration* loops once over the rooms of a phase, in an order drawn once per agent and kept for
the whole experiment. Metrics per iteration (section 3.3.4.1): attempts per room, fraction of
solutions found, reward per attempt, each averaged over the iteration's rooms.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from howwhy.inference.rl.names import ALGORITHMS
from howwhy.sims.openlock import OpenLockEnv
from howwhy.sims.openlock.names import (
    FOUR_LEVER_ROOMS,
    REWARD_STRATEGIES,
    SOURCE_SCHEMA,
    TARGET_SCHEMAS,
    THREE_LEVER_ROOMS,
)
from howwhy.studies.openlock.names import (
    INCONGRUENT_SOURCE,
    MAML_DEFINED,
    MAML_REWARD,
    PHASES,
)
from howwhy.studies.run.seeds import derive_seed

EnvFactory = Callable[..., gym.Env]


def openlock_env(schema: str, room: int, attempt_limit: int, reward_strategy: str) -> gym.Env:
    """The symbolic OpenLock env for one protocol run."""
    return OpenLockEnv(
        schema=schema,
        room=room,
        physics=False,
        attempt_limit=attempt_limit,
        reward_strategy=reward_strategy,
    )


@dataclass(frozen=True)
class ProtocolConfig:
    """One cell of the algorithm x reward x schema x phase matrix.

    Invalid values raise ValueError with a message that starts with the parameter's name.
    """

    algo: str = "ppo"
    reward: str = "U"
    schema: str = "CE4"
    phase: str = "baseline"
    iterations: int = 200
    attempt_limit: int = 700
    seed: int = 0
    hyperparameters: dict = field(default_factory=dict)  # overrides of table 3.2

    def __post_init__(self):
        for name, value, allowed in (
            ("algo", self.algo, ALGORITHMS),
            ("reward", self.reward, REWARD_STRATEGIES),
            ("schema", self.schema, TARGET_SCHEMAS),
            ("phase", self.phase, PHASES),
        ):
            if value not in allowed:
                raise ValueError(f"{name}: {value!r} is not one of {', '.join(allowed)}")
        for name in ("iterations", "attempt_limit"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be at least 1, got {getattr(self, name)}")
        if self.algo == "maml" and self.reward != MAML_REWARD:
            raise ValueError(f"reward: {MAML_DEFINED}, got {self.reward!r}")

    @property
    def source_schema(self) -> str | None:
        """The 3-lever schema trained on first: congruent for "transfer", the other for
        "incongruent", None for "baseline"."""
        if self.phase == "transfer":
            return SOURCE_SCHEMA[self.schema]
        if self.phase == "incongruent":
            return INCONGRUENT_SOURCE[self.schema]
        return None

    @property
    def condition(self) -> str:
        """The human protocol's name of this run's condition: "CC4", "CE3-CC4", ..."""
        source = self.source_schema
        return self.schema if source is None else f"{source}-{self.schema}"

    def parts(self) -> list[tuple[str, str, tuple[int, ...]]]:
        """(part name, schema, rooms) of each stage: "source" (transfers only), then "target"."""
        target = ("target", self.schema, FOUR_LEVER_ROOMS)
        source = self.source_schema
        if source is not None:
            return [("source", source, THREE_LEVER_ROOMS), target]
        return [target]


def parse_condition(text: str) -> tuple[str, str]:
    """(schema, phase) of a condition "CC4" or "SOURCE-TARGET" ("CE3-CC4": incongruent)."""
    source, _, target = text.partition("-")
    if not target:
        source, target = None, source
    if target not in TARGET_SCHEMAS:
        raise ValueError(
            f"transfer: target {target!r} of {text!r} is not one of {', '.join(TARGET_SCHEMAS)}"
        )
    if source is None:
        return target, "baseline"
    for phase, table in (("transfer", SOURCE_SCHEMA), ("incongruent", INCONGRUENT_SOURCE)):
        if table[target] == source:
            return target, phase
    sources = (SOURCE_SCHEMA[target], INCONGRUENT_SOURCE[target])
    raise ValueError(
        f"transfer: source {source!r} of {text!r} is not a 3-lever schema ({' or '.join(sources)})"
    )


def room_order(rooms: tuple[int, ...], seed: int, part: str) -> tuple[int, ...]:
    """The agent's fixed room order of ``part`` (randomised per agent, section 3.3.4.1).

    Its stream is ("room order", part) of the run's ``seed``: every learner, MAML included,
    plays the same rooms in the same order for the same seed and part.
    """
    rng = np.random.default_rng(derive_seed(seed, "room order", part))
    return tuple(int(r) for r in rng.permutation(rooms))


@dataclass
class TrialRecord:
    part: str
    iteration: int
    schema: str
    room: int
    attempts: int
    solutions_found: float  # fraction of the room's solutions
    reward_per_attempt: float


def found_count(info: dict) -> int:
    found = info["solutions_found"]
    return len(found) if isinstance(found, list | tuple) else int(found)


def iteration_curves(records: list[TrialRecord], iterations: int) -> dict[str, list[float]]:
    """Per-iteration means over rooms of the three section 3.3.4.1 metrics."""
    curves = {"attempts": [], "solutions_found": [], "reward_per_attempt": []}
    for iteration in range(iterations):
        trials = [r for r in records if r.iteration == iteration]
        if not trials:
            raise RuntimeError(f"protocol ended before iteration {iteration} was played")
        for key in curves:
            curves[key].append(float(np.mean([getattr(r, key) for r in trials])))
    return curves


def final_value(curve: list[float]) -> float:
    """Mean over the last 10% of iterations (at least one): the 'end of training' level."""
    tail = max(1, len(curve) // 10)
    return float(np.mean(curve[-tail:]))
