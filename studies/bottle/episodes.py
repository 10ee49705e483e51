"""One SIMULATED robot run in the pybullet bottle world: the loop every chapter-2 study uses.

The robot study scores runs (:func:`run_episode`); the trust study's stimuli film them (a
:class:`Recorder` that keeps camera frames). Both go through :func:`rollout`: a planner, as a
seeded chooser, picks actions until it stops, the cap is off or ``max_actions`` is reached.
:func:`load_planner` is the studies' loader: it reads the shipped grammar and the trained haptic
model and hands them to ``howwhy.inference.planners.make_planner``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from howwhy.inference.planners import Chooser, as_chooser, make_planner
from howwhy.models.grammar import load_bottle_grammar
from howwhy.sims.bottle.world import BottleWorld, Variation
from howwhy.studies.bottle.haptic_training import load_haptic_model
from howwhy.studies.bottle.options import MAX_ACTIONS
from howwhy.studies.run.seeds import derive_seed


class Recorder:
    """What a rollout reports while it runs; every hook is a no-op here."""

    def start(self, world) -> None:
        """The world is built and settled; no action has run yet."""

    def frame(self, world, frame, step: int, index: int) -> None:
        """Physics frame ``index`` (0-based, within the action) of action number ``step``."""

    def action_done(self, world, step: int) -> None:
        """Action number ``step`` finished (its record is ``world.history[-1]``)."""


@dataclass
class Rollout:
    """What one run did: each action, the distribution it came from, its post-condition and
    peak force magnitude (N), and the outcome."""

    bottle: str
    lock: str
    seed: int
    actions: list[str] = field(default_factory=list)
    distributions: list[dict[str, float]] = field(default_factory=list)
    post_conditions: list[np.ndarray] = field(default_factory=list)
    peak_force: list[float] = field(default_factory=list)
    stopped_by_planner: bool = False
    success: bool = False


def rollout(
    bottle: str,
    choose: Chooser,
    seed: int,
    max_actions: int = MAX_ACTIONS,
    variation=None,
    recorder: Recorder | None = None,
) -> Rollout:
    """Run ``choose`` on ``bottle`` in a world seeded with ``seed`` (the bottle's pose, friction
    and sensor noise); ``recorder`` sees the run frame by frame."""
    recorder = recorder or Recorder()
    with BottleWorld(bottle, variation or Variation(), seed=seed) as world:
        run = Rollout(str(bottle), world.bottle.lock, int(seed))
        recorder.start(world)
        condition = world.rest_condition()
        while len(run.actions) < max_actions and not world.success:
            action, distribution = choose(tuple(run.actions), condition)
            if action is None:
                run.stopped_by_planner = True
                break
            run.actions.append(action)
            run.distributions.append({a: float(p) for a, p in distribution.items()})
            step = len(run.actions) - 1
            for index, frame in enumerate(world.frames(action)):
                recorder.frame(world, frame, step, index)
            record = world.history[-1]
            condition = record.post_condition
            run.post_conditions.append(condition)
            run.peak_force.append(float(np.linalg.norm(record.force, axis=1).max()))
            recorder.action_done(world, step)
        run.success = bool(world.success)
    return run


def run_episode(
    bottle: str, planner, seed: int, max_actions: int = MAX_ACTIONS, variation=None
) -> dict[str, Any]:
    """One SIMULATED run of ``planner`` (a ``howwhy.inference.planners`` object) as a JSON-able
    dict: the world is seeded with ``seed``, the planner's draws with its "planner" stream."""
    choose = as_chooser(planner, derive_seed(seed, "planner"))
    run = rollout(bottle, choose, seed, max_actions, variation)
    return {
        "bottle": run.bottle,
        "planner": planner.name,
        "seed": run.seed,
        "success": run.success,
        "actions": run.actions,
        "distributions": run.distributions,
        "post_conditions": [[float(x) for x in post] for post in run.post_conditions],
        "peak_force": run.peak_force,
        "stopped_by_planner": run.stopped_by_planner,
        # steps where the planner departed from its rule (GEP: haptic row below the floor)
        "planner_notes": list(getattr(planner, "notes", [])),
        "data": "simulated",
    }


def load_planner(name: str, haptic=None):
    """Planner ``name`` (``howwhy.inference.planners.make_planner``) on the shipped bottle
    grammar: the one loader of the chapter-2 studies.

    The haptic and GEP planners also take the trained haptic model ``haptic``: a
    ``HapticModel``, or the path of a weights file (None: ``default_haptic_weights()``;
    FileNotFoundError when there is none). The symbolic planner needs no model.
    """
    if name == "symbolic":
        haptic = None
    elif haptic is None or isinstance(haptic, (str, Path)):
        haptic = load_haptic_model(haptic)
    grammar = load_bottle_grammar() if name != "haptic" else None
    return make_planner(name, grammar, haptic)
