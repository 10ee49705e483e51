"""Filming the robot for the trust study's stimuli (section 2.4.2): SIMULATED runs with the
camera view and the gripper's sensors kept, found until there is a success, a failure and a
second success.

For one bottle the robot is run (run ``k`` seeded ``derive_seed(seed, "stimulus run", bottle,
k)``) until there is one successful and one failed execution for familiarisation and a second,
new successful execution for the prediction phase (:func:`find_executions`);
:func:`find_planned_executions` does it with a named planner, or tries the candidates of
``auto`` in turn. ``howwhy.studies.bottle.stimuli`` turns the executions into videos.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from howwhy.inference.planner_names import STIMULUS_PLANNERS
from howwhy.inference.planners import Chooser, as_chooser
from howwhy.sims.bottle.bottles import get_bottle
from howwhy.sims.bottle.world import TIME_STEP
from howwhy.studies.bottle.episodes import Recorder, load_planner, rollout
from howwhy.studies.bottle.haptic_training import default_haptic_weights, load_haptic_model
from howwhy.studies.bottle.options import MAX_ACTIONS
from howwhy.studies.run.seeds import derive_seed

CAMERA_DISTANCE = 0.27  # m from the bottle: closer than the world's default, the cap fills more


class StimulusError(RuntimeError):
    """Stimuli could not be made (no success or no failure within the tries, a bad parameter).

    ``parameter`` names the argument at fault (``bottle``, ``planner``, ``max_tries``), so that
    a caller can point at its own spelling of it (the CLI's flag).
    """

    def __init__(self, message: str, parameter: str | None = None):
        super().__init__(message)
        self.parameter = parameter


@dataclass
class VideoFrame:
    camera: np.ndarray  # (H, W, 3) uint8
    force: np.ndarray  # (3,) gripper force (N)
    opening: float  # gripper opening (m)
    step: int  # index of the action being executed (-1 before the first)


@dataclass
class Execution:
    """One recorded robot run: actions, the distribution each came from, video frames."""

    bottle: str
    lock: str
    seed: int
    actions: list[str] = field(default_factory=list)
    distributions: list[dict[str, float]] = field(default_factory=list)
    frames: list[VideoFrame] = field(default_factory=list)
    boundaries: list[int] = field(default_factory=list)  # frame count at each action's end
    success: bool = False
    planner: str = ""  # the planner that ran it (set by find_planned_executions)

    def describe(self) -> dict:
        return {
            "planner": self.planner,
            "seed": self.seed,
            "success": self.success,
            "actions": self.actions,
            "distributions": self.distributions,
            "video_frames": len(self.frames),
        }


class FrameRecorder(Recorder):
    """Keeps the camera view and the gripper's sensors every ``every`` physics frames."""

    def __init__(self, every: int, camera_size: tuple[int, int]):
        self.every, self.camera_size = every, camera_size
        self.frames: list[VideoFrame] = []
        self.boundaries: list[int] = []

    def _camera(self, world) -> np.ndarray:
        width, height = self.camera_size
        return world.camera_image(width, height, distance=CAMERA_DISTANCE)

    def start(self, world) -> None:
        opening, *_ = world.rest_condition()
        self.frames.append(VideoFrame(self._camera(world), np.zeros(3), float(opening), -1))

    def frame(self, world, frame, step: int, index: int) -> None:
        if index % self.every == self.every - 1:
            camera = self._camera(world)
            self.frames.append(VideoFrame(camera, frame.force.copy(), frame.opening, step))

    def action_done(self, world, step: int) -> None:
        self.boundaries.append(len(self.frames))


def record_execution(
    bottle: str,
    seed: int,
    choose: Chooser,
    every: int = 8,
    max_actions: int = MAX_ACTIONS,
    camera_size: tuple[int, int] = (400, 300),
) -> Execution:
    """Run the robot on ``bottle`` (``episodes.rollout``, the world seeded ``seed``) with
    ``choose`` picking each action; keep every ``every``-th frame."""
    recorder = FrameRecorder(every, camera_size)
    run = rollout(bottle, choose, seed, max_actions, recorder=recorder)
    return Execution(
        run.bottle,
        run.lock,
        run.seed,
        run.actions,
        run.distributions,
        recorder.frames,
        recorder.boundaries,
        run.success,
    )


def load_haptic(planner: str):
    """The trained haptic model the ``planner`` option needs: None for ``symbolic``, and for
    ``auto`` when none was trained (then ``auto`` films the symbolic planner)."""
    if planner == "symbolic" or (planner == "auto" and not default_haptic_weights().exists()):
        return None
    try:
        return load_haptic_model()
    except FileNotFoundError as error:
        raise StimulusError(f"planner {planner!r}: {error}", "planner") from None


def check_parameters(bottle: str, planner: str) -> None:
    """StimulusError (naming the parameter) for an unknown bottle or planner."""
    try:
        get_bottle(bottle)
    except KeyError as error:
        raise StimulusError(error.args[0], "bottle") from None
    if planner not in STIMULUS_PLANNERS:
        raise StimulusError(
            f"planner {planner!r} is not one of {', '.join(STIMULUS_PLANNERS)}", "planner"
        )


def candidate_planners(name: str, haptic_available: bool) -> list[str]:
    """The planners to try in order: ``auto`` is GEP when a trained haptic model is available
    (`howwhy bottle train`), then the symbolic planner, which needs only the grammar."""
    check_parameters("1", name)
    if name != "auto":
        return [name]
    return ["gep", "symbolic"] if haptic_available else ["symbolic"]


def planner_choosers(name: str, haptic=None) -> Callable[[int], Chooser]:
    """One of chapter 2's planners (``episodes.load_planner``): run seed -> ``Chooser``.

    The planner is built once, with ``haptic`` (a trained ``HapticModel``, needed by the
    haptic and GEP planners); each run resets it and seeds its own generator.
    """
    if name != "symbolic" and haptic is None:
        raise StimulusError(
            f"planner {name!r} needs a trained haptic model (`howwhy bottle train`)", "planner"
        )
    return functools.partial(as_chooser, load_planner(name, haptic))


def find_executions(
    bottle: str,
    seed: int,
    new_chooser: Callable[[int], Chooser],
    max_tries: int,
    every: int,
    camera_size: tuple[int, int] = (400, 300),
    progress: Callable[[], None] = lambda: None,
    slots: Sequence[str] = ("success", "failure", "prediction"),
    partial: bool = False,
) -> dict[str, Execution]:
    """Robot runs ``k = 0, 1, ...`` until one failure and two successes are recorded (only
    the ``slots`` asked for; ``partial``: return what was found instead of raising).

    Run ``k``'s world is seeded ``derive_seed(seed, "stimulus run", bottle, k)`` and its chooser
    (``new_chooser``) that seed's "planner" stream, as in ``episodes.run_episode``.
    """
    found: dict[str, Execution] = {}
    for k in range(max_tries):
        run_seed = derive_seed(seed, "stimulus run", bottle, k)
        choose = new_chooser(derive_seed(run_seed, "planner"))
        run = record_execution(bottle, run_seed, choose, every, camera_size=camera_size)
        progress()
        if run.success:
            slot = "success" if "success" not in found else "prediction"
        else:
            slot = "failure"
        if slot in slots:
            found.setdefault(slot, run)
        if len(found) == len(slots):
            return found
    if partial:
        return found
    missing = [s for s in slots if s not in found]
    outcomes = {"success": "success", "failure": "failure", "prediction": "second success"}
    raise StimulusError(
        f"bottle {bottle}: no {' and no '.join(outcomes[m] for m in missing)} in {max_tries} robot "
        f"runs (seed {seed}); raise max_tries or pick another bottle",
        "max_tries",
    )


def find_planned_executions(
    bottle: str,
    seed: int,
    planner: str,
    max_tries: int,
    every: int,
    haptic=None,
    progress: Callable[[], None] = lambda: None,
) -> tuple[str, dict[str, Execution], list[str]]:
    """``find_executions`` with a named planner, or under ``auto`` with the first candidate
    that yields a success, a failure and a second success.

    Under ``auto`` every candidate but the last gets a quarter of ``max_tries`` (GEP picks the
    argmax, so its runs differ only by the physics' noise). A candidate that opens the bottle
    in every one of its runs is still filmed (its success and prediction runs): the failure
    video then comes from the next candidate, and says so (``Execution.planner``, the
    manifest's ``executions.failure.planner`` and a shortfall line). Returns the planner used,
    the executions and one line per candidate that fell short.
    """
    candidates = candidate_planners(planner, haptic is not None)
    shortfalls = []
    for position, name in enumerate(candidates):
        last = position == len(candidates) - 1
        tries = max_tries if last else max(3, max_tries // 4)
        new_chooser = planner_choosers(name, haptic)
        try:
            found = find_executions(
                bottle, seed, new_chooser, tries, every, progress=progress, partial=not last
            )
        except StimulusError as error:  # the last candidate: nothing else to try
            raise StimulusError(f"{name} planner: {error}", error.parameter) from None
        for run in found.values():
            run.planner = name
        if len(found) == 3:
            return name, found, shortfalls
        if {"success", "prediction"} <= set(found):  # it never failed: borrow the failure
            fallback = candidates[position + 1]
            other = find_executions(
                bottle,
                seed,
                planner_choosers(fallback, haptic),
                max_tries,
                every,
                progress=progress,
                slots=("failure",),
            )
            other["failure"].planner = fallback
            shortfalls.append(
                f"{name} planner: opened bottle {bottle} in all {tries} runs, so the failure "
                f"video is the {fallback} planner's (seed {other['failure'].seed})"
            )
            return name, {**found, "failure": other["failure"]}, shortfalls
        missing = [s for s in ("success", "failure", "prediction") if s not in found]
        shortfalls.append(
            f"{name} planner: bottle {bottle}: no {' and no '.join(missing)} in {tries} robot "
            f"runs (seed {seed})"
        )
    raise AssertionError("unreachable: the last candidate returns or raises")


def frames_per_second(every: int) -> int:
    """The video rate when one frame is kept per ``every`` physics frames."""
    return max(1, round(1 / (TIME_STEP * every)))
