"""Stimuli of the trust study (section 2.4.2, figure 2.12): the set of robot videos with each
group's panel, written into one folder, and that folder's management (old and new never mix).

The executions are filmed by ``howwhy.studies.bottle.filming`` (one success and one failure for
familiarisation, a second success for the prediction phase); the videos are encoded by
``howwhy.studies.bottle.video_encoding``. The folder holds:

- ``familiarisation/<group>/{success,failure}.gif``: the camera view with the group's panel on
  its right (baseline: camera only; symbolic, haptic, GEP: live panels from the planner's state
  at every frame; text: a blank panel during the run, then the generated summary, held). The
  symbolic and GEP panels show the planner's look-ahead (section 2.3): below the action being
  taken, the next ``look_ahead`` planning steps of the grammar's prefix tree along the most
  probable path, each with its path probability (0 turns it off);
- ``prediction/clip_NN.gif``: the new execution from its start up to its NN-th action boundary,
  camera only, and ``prediction/questions.csv`` with each clip's correct answer among the 8
  choices of figure 2.14 (clips before unpush / unpinch are left out: no choice names them);
- ``explanation_steps/``: the GEP panel beside the camera at the end of every action of the
  successful familiarisation run, for a report;
- ``responses_template.csv``: the header of the participant-response CSV;
- ``manifest.json``: bottle, planner, seeds, each execution's actions and outcome, every file.

Video formats (``video_format``): ``gif``, ``mp4`` or ``frames`` (``video_encoding``).

Manifest (``manifest.json``, format 1; keys are only ever added, so readers of older files keep
working): ``data`` (always simulated), ``bottle``, ``lock``, ``planner`` (the planner filmed:
"gep", "haptic" or "symbolic"; ``--planner auto`` records what it picked),
``planners_that_fell_short`` (one line per candidate ``auto`` tried first), ``max_force``,
``executions`` ({"success" | "failure" | "prediction": {seed, success, actions, distributions,
video_frames}}), ``text_summaries`` (per execution), ``questions`` (list of {question, clip,
shown_actions, correct_action}, as in ``prediction/questions.csv``), ``files`` ({path relative
to the folder: what it shows}), ``durations`` ({a video's ``files`` key: seconds it plays, its
held last frame included}; older format-1 folders lack it), ``steps`` (the step images), and
since format 1
``manifest_format`` (1), ``video_format`` ("gif", "mp4" or "frames") and ``look_ahead`` (the
panels' look-ahead depth). A video's path is the ``files`` key: ``familiarisation/gep/
success.mp4`` and the like.

The panels are drawn by ``howwhy.studies.bottle.panels`` from what the planner returns per step
(the distribution it chose from) and the sensors; no other planner internals are needed. The
study ``explanation-panels`` (``howwhy.studies.bottle.explanation_panels``) makes them
(`howwhy reproduce`, or `howwhy bottle stimuli` with its options).
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from howwhy.inference.earley import EarleyParser
from howwhy.inference.planners import look_ahead_tree
from howwhy.sims.bottle.demonstrations import assign_sentences
from howwhy.sims.bottle.gripper import FINGER_OPEN
from howwhy.sims.bottle.openbottle import load_sentences
from howwhy.sims.bottle.world import BottleWorld
from howwhy.studies.bottle import panels as ep
from howwhy.studies.bottle.filming import Execution, StimulusError, VideoFrame
from howwhy.studies.bottle.options import LOOK_AHEAD
from howwhy.studies.bottle.trust_responses import COLUMNS, GROUPS, prediction_questions
from howwhy.studies.bottle.video_encoding import (
    VIDEO_FORMATS,
    VIDEO_FPS,
    video_seconds,
    write_png,
    write_video,
)
from howwhy.studies.run import atomic
from howwhy.studies.run.seeds import derive_seed

MANIFEST_FORMAT = 1
TEXT_HOLD_SECONDS = 8  # how long the text group's summary stays up after the run
END_HOLD_SECONDS = 1


def demonstration_max_force(seed: int = 0, counts: Mapping[str, int] | None = None) -> float:
    """The largest gripper force magnitude while the robot replays the demonstration sentences.

    The palm colour map runs from 0 to this value (section 2.3). The demonstrations are the
    corpus sentences assigned to bottles 1-3 (``howwhy.sims.bottle.demonstrations``), replayed with
    the robot's own gains so that the forces are in the panel's units; SIMULATED.
    """
    plan = assign_sentences(load_sentences(), dict(counts) if counts else None)
    largest = 0.0
    for bottle, sentences in plan.items():
        for index, sentence in enumerate(sentences):
            with BottleWorld(bottle, seed=derive_seed(seed, "replay", bottle, index)) as world:
                for action in sentence:
                    for frame in world.frames(action):
                        largest = max(largest, float(np.linalg.norm(frame.force)))
                    if world.success:
                        break
    if largest <= 0:
        raise StimulusError("the demonstration replays recorded no force")
    return largest


# --- composing frames -------------------------------------------------------------------------


@dataclass(frozen=True)
class PanelStyle:
    """Sizes and the force scale shared by every panel of one set of stimuli."""

    max_force: float
    max_opening: float = 2 * FINGER_OPEN  # both fingers fully open (m)
    width: int = 320
    height: int = 300


class PanelRenderer:
    """Each group's panel for each frame of an execution; symbolic panels cached per step.

    With a ``grammar`` and ``look_ahead`` > 0 the tree panels also show the next
    ``look_ahead`` planning steps below the current action (path probabilities: the
    probability the planner gave the current action times the grammar's next-step law)."""

    def __init__(
        self, run: Execution, style: PanelStyle, grammar=None, look_ahead: int = LOOK_AHEAD
    ):
        if look_ahead < 0:
            raise StimulusError(f"look_ahead must be 0 or more, got {look_ahead}", "look_ahead")
        self.run, self.style = run, style
        self.look_ahead = look_ahead if grammar is not None else 0
        self._parser = None
        if self.look_ahead:
            self._parser = EarleyParser(grammar)
        self._symbolic: dict[tuple[int, int], np.ndarray] = {}

    def ahead(self, step: int) -> tuple:
        """The look-ahead rows below action ``step`` (none without a grammar)."""
        if not self.look_ahead or step < 0:
            return ()
        executed = tuple(self.run.actions[:step])
        chosen = self.run.actions[step]
        first = {chosen: self.run.distributions[step][chosen]}
        tree = look_ahead_tree(self._parser, executed, first, self.look_ahead + 1, "the")
        return ep.look_ahead_rows(tree, executed + (chosen,))

    def view(self, step: int) -> ep.PrefixTreeView:
        """During action ``step``: the path so far, the distribution it was chosen from and
        the look-ahead below it."""
        if step < 0:
            return ep.PrefixTreeView((), ())
        executed = tuple(self.run.actions[:step])
        return ep.prefix_tree_view(
            executed,
            self.run.distributions[: step + 1],
            chosen=self.run.actions[step],
            ahead=self.ahead(step),
        )

    def symbolic(self, step: int, height: int) -> np.ndarray:
        key = (step, height)
        if key not in self._symbolic:
            self._symbolic[key] = ep.symbolic_panel(self.view(step), self.style.width, height)
        return self._symbolic[key]

    def haptic(self, frame: VideoFrame, height: int) -> np.ndarray:
        s = self.style
        return ep.haptic_panel(
            frame.force, frame.opening, s.max_force, s.max_opening, s.width, height
        )

    def panel(self, group: str, frame: VideoFrame) -> np.ndarray | None:
        height = self.style.height
        if group == "baseline":
            return None
        if group == "symbolic":
            return self.symbolic(frame.step, height)
        if group == "haptic":
            return self.haptic(frame, height)
        if group == "gep":  # ep.gep_panel's layout, from the cached symbolic half
            split = int(height * ep.GEP_SPLIT)
            return np.concatenate(
                [self.symbolic(frame.step, split), self.haptic(frame, height - split)]
            )
        if group == "text":
            return np.full((height, self.style.width, 3), 255, np.uint8)
        raise ValueError(f"unknown group {group!r} (known: {', '.join(GROUPS)})")

    def summary_panel(self) -> np.ndarray:
        summary = ep.text_summary(self.run.actions, self.run.success, self.run.lock)
        return ep.text_panel(summary, self.style.width, self.style.height)


def _fit(image: np.ndarray, height: int) -> np.ndarray:
    """Pad ``image`` (white, at the bottom) to ``height`` rows so panels sit beside the camera."""
    if len(image) >= height:
        return image
    pad = np.full((height - len(image), *image.shape[1:]), 255, np.uint8)
    return np.concatenate([image, pad])


def beside(camera: np.ndarray, panel: np.ndarray | None) -> np.ndarray:
    """The camera view with the panel on its right (figure 2.12)."""
    if panel is None:
        return camera
    height = max(len(camera), len(panel))
    return np.concatenate([_fit(camera, height), _fit(panel, height)], axis=1)


def group_video(run: Execution, group: str, renderer: PanelRenderer) -> tuple[list, float]:
    """Every frame of ``run`` as the ``group`` sees it, and how long its last frame stays up.

    The text group's last frame is the final camera view beside the generated summary.
    """
    frames = [beside(f.camera, renderer.panel(group, f)) for f in run.frames]
    if group == "text":
        frames.append(beside(run.frames[-1].camera, renderer.summary_panel()))
        return frames, TEXT_HOLD_SECONDS
    return frames, END_HOLD_SECONDS


# --- the whole set ----------------------------------------------------------------------------

# What write_stimuli puts in its folder (top level): all of it, and nothing else, is replaced.
STIMULI_ENTRIES = (
    "familiarisation",
    "prediction",
    "explanation_steps",
    "responses_template.csv",
    "manifest.json",
)


def stimuli_entries(folder: Path) -> list[str]:
    """The names in ``folder`` (none when it does not exist)."""
    folder = Path(folder)
    return sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []


def _own(name: str) -> bool:
    """A stimuli entry, or a temporary file an interrupted atomic write left beside one."""
    return name in STIMULI_ENTRIES or (
        name.endswith(".tmp") and any(name.startswith(f".{entry}.") for entry in STIMULI_ENTRIES)
    )


def foreign_entries(folder: Path) -> list[str]:
    """The names in ``folder`` that write_stimuli does not write (never deleted)."""
    return [name for name in stimuli_entries(folder) if not _own(name)]


def foreign_message(folder: Path, foreign: Sequence[str]) -> str:
    return (
        f"{folder} holds {', '.join(foreign)}, which are not stimuli files; they are not deleted: "
        "move them, or choose another folder"
    )


def clear_stimuli(folder: Path, overwrite: bool) -> None:
    """Make ``folder`` ready for a new set of stimuli, so that old and new never mix.

    An empty or missing folder is used as it is. A folder with stimuli is refused
    (StimulusError, parameter ``overwrite``) unless ``overwrite``; then every entry of
    ``STIMULI_ENTRIES`` is deleted first; any other file makes it refuse even so.
    """
    folder = Path(folder)
    present = stimuli_entries(folder)
    if not present:
        return
    if not overwrite:
        raise StimulusError(
            f"{folder} already holds stimuli ({', '.join(present)}): pass overwrite=True to "
            "replace them, or choose another folder",
            "overwrite",
        )
    foreign = foreign_entries(folder)
    if foreign:
        raise StimulusError(foreign_message(folder, foreign), "overwrite")
    for name in present:
        path = folder / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()


def step_images(run: Execution, renderer: PanelRenderer) -> list[tuple[str, np.ndarray]]:
    """The GEP panel beside the camera at the end of every action of ``run``."""
    images = []
    for number, (action, boundary) in enumerate(zip(run.actions, run.boundaries, strict=True)):
        frame = run.frames[boundary - 1]
        image = beside(frame.camera, renderer.panel("gep", frame))
        images.append((f"step_{number + 1:02d}_{action}", image))
    return images


def write_stimuli(
    found: Mapping[str, Execution],
    out: Path,
    style: PanelStyle,
    video_format: str = "gif",
    fps: int = VIDEO_FPS,
    planner: str = "",
    shortfalls: Sequence[str] = (),
    groups: Sequence[str] = GROUPS,
    overwrite: bool = False,
    grammar=None,
    look_ahead: int = LOOK_AHEAD,
) -> dict:
    """Write every video, clip, step image and table of the module docstring into ``out``.

    ``out`` must be empty (or absent), or, with ``overwrite``, hold only stimuli, which are
    deleted first (``clear_stimuli``): old and new stimuli never mix. With ``grammar`` the
    tree panels show ``look_ahead`` planning steps ahead.
    """
    if video_format not in VIDEO_FORMATS:
        raise StimulusError(
            f"video format {video_format!r} is not one of {', '.join(VIDEO_FORMATS)}", "format"
        )
    out = Path(out)
    clear_stimuli(out, overwrite)
    files: dict[str, str] = {}
    durations: dict[str, float] = {}
    renderers = {
        slot: PanelRenderer(run, style, grammar, look_ahead) for slot, run in found.items()
    }
    for group in groups:
        for slot in ("success", "failure"):
            frames, hold = group_video(found[slot], group, renderers[slot])
            folder = out / "familiarisation" / group / slot
            name = write_video(frames, folder, video_format, fps, hold).relative_to(out).as_posix()
            files[name] = f"familiarisation, {group} group, {slot}"
            durations[name] = video_seconds(len(frames), video_format, fps, hold)
    prediction = found["prediction"]
    questions = []
    for question, answer in prediction_questions(prediction.actions):
        frames = [f.camera for f in prediction.frames[: prediction.boundaries[question - 1]]]
        folder = out / "prediction" / f"clip_{question:02d}"
        path = write_video(frames, folder, video_format, fps, END_HOLD_SECONDS)
        name = path.relative_to(out).as_posix()
        files[name] = f"prediction clip {question}: up to action {question}"
        durations[name] = video_seconds(len(frames), video_format, fps, END_HOLD_SECONDS)
        questions.append(
            {
                "question": question,
                "clip": name,
                "shown_actions": " ".join(prediction.actions[:question]),
                "correct_action": answer,
            }
        )
    atomic.write_csv(out / "prediction" / "questions.csv", questions)
    atomic.write_csv(out / "responses_template.csv", [], COLUMNS)
    steps = step_images(found["success"], renderers["success"])
    for name, image in steps:
        write_png(out / "explanation_steps" / f"{name}.png", image)
    manifest = {
        "manifest_format": MANIFEST_FORMAT,
        "data": "simulated robot executions (pybullet)",
        "bottle": found["success"].bottle,
        "lock": found["success"].lock,
        "planner": planner,
        "planners_that_fell_short": list(shortfalls),
        "max_force": style.max_force,
        "video_format": video_format,
        "look_ahead": renderers["success"].look_ahead,
        "executions": {slot: run.describe() for slot, run in found.items()},
        "text_summaries": {
            slot: ep.text_summary(run.actions, run.success, run.lock) for slot, run in found.items()
        },
        "questions": questions,
        "files": files,
        "durations": durations,
        "steps": [f"explanation_steps/{name}.png" for name, _ in steps],
    }
    atomic.write_json(out / "manifest.json", manifest)
    return manifest
