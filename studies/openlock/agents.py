"""One simulated agent of the human protocol: the unit the `openlock-transfer` study runs.

Its own module because a unit is reused on resume only while this file's source is unchanged
(`StudyContext.units`): the study's statistics and tables can change without rerunning agents.
"""

from __future__ import annotations

import numpy as np

from howwhy.inference.causal.learners import make_learner, registration
from howwhy.sims.openlock.names import FIVE_LEVER_CONDITIONS, FIVE_LEVER_ROOMS, HUMAN_ATTEMPT_LIMIT
from howwhy.sims.openlock.protocol import condition_rooms, run_rooms


def learner_options(space: str, likelihood: str, top_down: str, scoring: str, samples) -> dict:
    """The study's learner options that learner ``space`` takes (`learners.LEARNERS`)."""
    given = {"likelihood": likelihood, "top_down": top_down, "scoring": scoring}
    if samples is not None:
        given["samples"] = samples
    return {k: v for k, v in given.items() if k in registration(space).options}


def run_agent(
    condition: str,
    index: int,
    ablation: str,
    seed: int,
    space: str = "faithful",
    likelihood: str = "sample",
    top_down: str = "text",
    scoring: str = "chain",
    samples: int | None = None,
) -> dict:
    """One agent through its condition's rooms; JSON-able attempts per room."""
    rng = np.random.default_rng(seed)
    rooms = study_rooms(condition, rng)
    options = learner_options(space, likelihood, top_down, scoring, samples)
    agent = make_learner(space, ablation, int(rng.integers(2**31)), **options)
    results = run_rooms(agent, rooms, attempt_limit=HUMAN_ATTEMPT_LIMIT)
    return {
        "condition": condition,
        "agent": index,
        "ablation": ablation,
        "space": space,
        **options,
        "seed": seed,
        "rooms": [
            {
                "schema": r.schema,
                "room": r.room,
                "attempts": r.attempts,
                "solutions_found": r.solutions_found,
                "num_solutions": r.num_solutions,
            }
            for r in results
        ],
    }


def study_rooms(condition: str, rng: np.random.Generator) -> list[tuple[str, int]]:
    """The (schema, room) sequence of one agent: the human protocol's (`condition_rooms`), or
    for CC5 / CE5 the five 5-lever rooms 12-16 in random order (this toolkit's baselines)."""
    if condition in FIVE_LEVER_CONDITIONS:
        return [(condition, int(r)) for r in rng.permutation(FIVE_LEVER_ROOMS)]
    return condition_rooms(condition, rng)
