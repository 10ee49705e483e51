"""Stimuli of the trust study (section 2.4.2, figure 2.12): robot videos with each group's panel.

For one bottle the robot is run (seeds ``seed, seed + 1, ...``) until there is one successful
and one failed execution for familiarisation and a second, new successful execution for the
prediction phase. Then:

- ``familiarisation/<group>/{success,failure}.gif``: the camera view with the group's panel on
  its right (baseline: camera only; symbolic, haptic, GEP: live panels from the planner's state
  at every frame; text: a blank panel during the run, then the generated summary, held);
- ``prediction/clip_NN.gif``: the new execution from its start up to its NN-th action boundary,
  camera only, and ``prediction/questions.csv`` with each clip's correct answer among the 8
  choices of figure 2.14 (clips before unpush / unpinch are left out: no choice names them);
- ``explanation_steps/``: the GEP panel beside the camera at the end of every action of the
  successful familiarisation run, for a report;
- ``responses_template.csv``: the header of the participant-response CSV;
- ``manifest.json``: bottle, planner, seeds, each execution's actions and outcome, every file.

The panels are drawn by ``howwhy.studies.bottle.panels`` from what the planner returns per step
(the distribution it chose from) and the sensors; no other planner internals are needed.
"""

from __future__ import annotations

import csv
import functools
import io
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from howwhy.sims.bottle.gripper import FINGER_OPEN
from howwhy.studies.bottle import panels as ep
from howwhy.studies.bottle.synthetic_participants import prediction_questions
from howwhy.studies.bottle.trust_study import COLUMNS, GROUPS
from howwhy.studies.run import atomic
from howwhy.studies.run.registry import study

# A planner as the stimuli see it: (actions executed so far, the last action's 4-d robot
# post-condition) -> (next action, or None to stop; the distribution it was chosen from).
Chooser = Callable[[tuple[str, ...], np.ndarray], tuple[str | None, Mapping[str, float]]]

VIDEO_FPS = 30
TEXT_HOLD_SECONDS = 8  # how long the text group's summary stays up after the run
END_HOLD_SECONDS = 1
CAMERA_DISTANCE = 0.27  # m from the bottle: closer than the world's default, the cap fills more


class StimulusError(RuntimeError):
    """Stimuli could not be made (no success or no failure within the tries, bad option)."""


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

    def describe(self) -> dict:
        return {
            "seed": self.seed,
            "success": self.success,
            "actions": self.actions,
            "distributions": self.distributions,
            "video_frames": len(self.frames),
        }


def record_execution(
    bottle: str,
    seed: int,
    choose: Chooser,
    every: int = 8,
    max_actions: int = 20,
    camera_size: tuple[int, int] = (400, 300),
) -> Execution:
    """Run the robot on ``bottle`` with ``choose`` picking each action; keep every N-th frame."""
    from howwhy.sims.bottle.world import BottleWorld

    width, height = camera_size
    with BottleWorld(bottle, seed=seed) as world:
        run = Execution(str(bottle), world.bottle.lock, seed)
        opening, *_ = world.rest_condition()
        camera = world.camera_image(width, height, distance=CAMERA_DISTANCE)
        run.frames.append(VideoFrame(camera, np.zeros(3), float(opening), -1))
        condition = world.rest_condition()
        while len(run.actions) < max_actions and not world.success:
            action, distribution = choose(tuple(run.actions), condition)
            if action is None:
                break
            run.actions.append(action)
            run.distributions.append({a: float(p) for a, p in distribution.items()})
            for index, frame in enumerate(world.frames(action)):
                if index % every == every - 1:
                    camera = world.camera_image(width, height, distance=CAMERA_DISTANCE)
                    step = len(run.actions) - 1
                    run.frames.append(VideoFrame(camera, frame.force.copy(), frame.opening, step))
            run.boundaries.append(len(run.frames))
            condition = world.history[-1].post_condition
        run.success = bool(world.success)
    return run


def demonstration_max_force(seed: int = 0, counts: Mapping[str, int] | None = None) -> float:
    """The largest gripper force magnitude while the robot replays the demonstration sentences.

    The palm colour map runs from 0 to this value (section 2.3). The demonstrations are the
    corpus sentences assigned to bottles 1-3 (``howwhy.sims.bottle.demonstrations``), replayed with
    the robot's own gains so that the forces are in the panel's units; SIMULATED.
    """
    from howwhy.sims.bottle.demonstrations import assign_sentences
    from howwhy.sims.bottle.openbottle import load_sentences
    from howwhy.sims.bottle.world import BottleWorld

    plan = assign_sentences(load_sentences(), dict(counts) if counts else None)
    largest = 0.0
    run = 0
    for bottle, sentences in plan.items():
        for sentence in sentences:
            with BottleWorld(bottle, seed=seed + run) as world:
                for action in sentence:
                    for frame in world.frames(action):
                        largest = max(largest, float(np.linalg.norm(frame.force)))
                    if world.success:
                        break
            run += 1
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
    """Each group's panel for each frame of an execution; symbolic panels cached per step."""

    def __init__(self, run: Execution, style: PanelStyle):
        self.run, self.style = run, style
        self._symbolic: dict[tuple[int, int], np.ndarray] = {}

    def view(self, step: int) -> ep.PrefixTreeView:
        """During action ``step``: the path so far and the distribution it was chosen from."""
        if step < 0:
            return ep.PrefixTreeView((), ())
        executed = tuple(self.run.actions[:step])
        return ep.prefix_tree_view(
            executed, self.run.distributions[: step + 1], chosen=self.run.actions[step]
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


def _write_png(path: Path, image: np.ndarray) -> None:
    from PIL import Image

    atomic.write_atomically(path, lambda tmp: Image.fromarray(image).save(tmp, "PNG"))


def write_video(
    frames: Sequence[np.ndarray], path: Path, video_format: str, fps: int, hold: float
) -> Path:
    """An animated GIF ``path``.gif, or a folder ``path`` of PNG frames plus ``durations.csv``.

    Every frame shows for 1/fps s, the last for ``hold`` s.
    """
    from PIL import Image

    durations = [round(1000 / fps)] * (len(frames) - 1) + [round(1000 * hold)]
    if video_format == "frames":
        rows = []
        for index, (frame, duration) in enumerate(zip(frames, durations, strict=True)):
            _write_png(path / f"frame_{index:04d}.png", frame)
            rows.append({"frame": f"frame_{index:04d}.png", "milliseconds": duration})
        atomic.write_text(path / "durations.csv", _csv(rows, ["frame", "milliseconds"]))
        return path
    if video_format != "gif":
        raise ValueError(f"video format {video_format!r} is not gif or frames")
    # Fast octree quantisation: the default median cut takes most of the stimuli's time.
    images = [
        Image.fromarray(f).quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
        for f in frames
    ]
    target = path.with_suffix(".gif")
    atomic.write_atomically(
        target,
        lambda tmp: images[0].save(
            tmp, "GIF", save_all=True, append_images=images[1:], duration=durations, loop=0
        ),
    )
    return target


# --- the whole set ----------------------------------------------------------------------------


def scripted_chooser(actions: Sequence[str]) -> Chooser:
    """A planner stand-in that replays ``actions`` with one-hot distributions (for tests)."""
    actions = tuple(actions)

    def choose(executed: tuple[str, ...], condition: np.ndarray):
        if len(executed) >= len(actions):
            return None, {}
        return actions[len(executed)], {actions[len(executed)]: 1.0}

    return choose


PLANNERS = ("auto", "symbolic", "haptic", "gep")


def candidate_planners(name: str) -> list[str]:
    """The planners to try in order: ``auto`` is GEP when a trained haptic model is on disk
    (`howwhy bottle train`), then the symbolic planner, which needs only the shipped grammar."""
    if name not in PLANNERS:
        raise StimulusError(f"--planner {name!r} is not one of {', '.join(PLANNERS)}")
    if name != "auto":
        return [name]
    from howwhy.inference.planners import default_haptic_weights

    return ["gep", "symbolic"] if default_haptic_weights().exists() else ["symbolic"]


def planner_chooser(name: str, bottle: str, seed: int) -> Chooser:
    """One of chapter 2's planners (``howwhy.inference.planners``) as a seeded ``Chooser``."""
    from howwhy.inference import planners

    try:
        return planners.stimulus_chooser(name, bottle, seed)
    except FileNotFoundError as error:
        raise StimulusError(f"--planner {name}: {error}") from None


def find_executions(
    bottle: str,
    seed: int,
    new_chooser: Callable[[int], Chooser],
    max_tries: int,
    every: int,
    camera_size: tuple[int, int] = (400, 300),
    progress: Callable[[], None] = lambda: None,
) -> dict[str, Execution]:
    """Run seeds ``seed, seed + 1, ...`` until one failure and two successes are recorded."""
    found: dict[str, Execution] = {}
    for run_seed in range(seed, seed + max_tries):
        run = record_execution(
            bottle, run_seed, new_chooser(run_seed), every, camera_size=camera_size
        )
        progress()
        if run.success:
            slot = "success" if "success" not in found else "prediction"
        else:
            slot = "failure"
        found.setdefault(slot, run)
        if len(found) == 3:
            return found
    missing = [s for s in ("success", "failure", "prediction") if s not in found]
    outcomes = {"success": "success", "failure": "failure", "prediction": "second success"}
    raise StimulusError(
        f"bottle {bottle}: no {' and no '.join(outcomes[m] for m in missing)} in {max_tries} robot "
        f"runs (seeds {seed}-{seed + max_tries - 1}); raise --max-tries or pick another bottle"
    )


def find_planned_executions(
    bottle: str,
    seed: int,
    planner: str,
    max_tries: int,
    every: int,
    progress: Callable[[], None] = lambda: None,
) -> tuple[str, dict[str, Execution], list[str]]:
    """``find_executions`` with a named planner, or under ``auto`` with the first candidate
    that yields a success, a failure and a second success.

    Under ``auto`` every candidate but the last gets a quarter of ``max_tries`` (GEP picks the
    argmax, so its runs differ only by the physics' noise). Returns the planner used, the
    executions and one line per candidate that fell short.
    """
    candidates = candidate_planners(planner)
    shortfalls = []
    for position, name in enumerate(candidates):
        last = position == len(candidates) - 1
        tries = max_tries if last else max(2, max_tries // 4)
        planner_chooser(name, bottle, seed)  # fail on a missing model before any robot runs
        new_chooser = functools.partial(planner_chooser, name, bottle)
        try:
            return (
                name,
                find_executions(bottle, seed, new_chooser, tries, every, progress=progress),
                shortfalls,
            )
        except StimulusError as error:
            if last:
                raise StimulusError(f"{name} planner: {error}") from None
            shortfalls.append(f"{name} planner: {error}")
    raise AssertionError("unreachable: the last candidate returns or raises")


def step_images(run: Execution, renderer: PanelRenderer) -> list[tuple[str, np.ndarray]]:
    """The GEP panel beside the camera at the end of every action of ``run``."""
    images = []
    for number, (action, boundary) in enumerate(zip(run.actions, run.boundaries, strict=True)):
        frame = run.frames[boundary - 1]
        image = beside(frame.camera, renderer.panel("gep", frame))
        images.append((f"step_{number + 1:02d}_{action}", image))
    return images


def step_sheet(images: Sequence[tuple[str, np.ndarray]], title: str, columns: int = 3):
    """A matplotlib figure of the step images in a grid, for the report."""
    from matplotlib.figure import Figure

    rows = -(-len(images) // columns)
    height, width = images[0][1].shape[:2]
    fig = Figure(figsize=(4.6 * columns, 4.6 * rows * height / width + 0.5))
    for index, (name, image) in enumerate(images):
        ax = fig.add_subplot(rows, columns, index + 1)
        ax.imshow(image)
        ax.set_axis_off()
        ax.set_title(name.replace("_", " "), fontsize=9)
    fig.suptitle(title, fontsize=10, color="firebrick")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def _csv(rows: list[dict], fieldnames: Sequence[str]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(fieldnames), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def write_stimuli(
    found: Mapping[str, Execution],
    out: Path,
    style: PanelStyle,
    video_format: str = "gif",
    fps: int = VIDEO_FPS,
    planner: str = "",
    shortfalls: Sequence[str] = (),
    groups: Sequence[str] = GROUPS,
) -> dict:
    """Write every video, clip, step image and table of the module docstring into ``out``."""
    out = Path(out)
    files: dict[str, str] = {}
    renderers = {slot: PanelRenderer(run, style) for slot, run in found.items()}
    for group in groups:
        for slot in ("success", "failure"):
            frames, hold = group_video(found[slot], group, renderers[slot])
            folder = out / "familiarisation" / group / slot
            path = write_video(frames, folder, video_format, fps, hold)
            files[str(path.relative_to(out))] = f"familiarisation, {group} group, {slot}"
    prediction = found["prediction"]
    questions = []
    for question, answer in prediction_questions(prediction.actions):
        frames = [f.camera for f in prediction.frames[: prediction.boundaries[question - 1]]]
        folder = out / "prediction" / f"clip_{question:02d}"
        path = write_video(frames, folder, video_format, fps, END_HOLD_SECONDS)
        files[str(path.relative_to(out))] = f"prediction clip {question}: up to action {question}"
        questions.append(
            {
                "question": question,
                "clip": str(path.relative_to(out)),
                "shown_actions": " ".join(prediction.actions[:question]),
                "correct_action": answer,
            }
        )
    atomic.write_text(out / "prediction" / "questions.csv", _csv(questions, list(questions[0])))
    atomic.write_text(out / "responses_template.csv", _csv([], COLUMNS))
    steps = step_images(found["success"], renderers["success"])
    for name, image in steps:
        _write_png(out / "explanation_steps" / f"{name}.png", image)
    manifest = {
        "data": "simulated robot executions (pybullet)",
        "bottle": found["success"].bottle,
        "lock": found["success"].lock,
        "planner": planner,
        "planners_that_fell_short": list(shortfalls),
        "max_force": style.max_force,
        "executions": {slot: run.describe() for slot, run in found.items()},
        "text_summaries": {
            slot: ep.text_summary(run.actions, run.success, run.lock) for slot, run in found.items()
        },
        "questions": questions,
        "files": files,
        "steps": [f"explanation_steps/{name}.png" for name, _ in steps],
    }
    atomic.write_json(out / "manifest.json", manifest)
    return manifest


def make_stimuli(
    bottle: str = "2",
    out: Path = Path("stimuli"),
    seed: int = 0,
    planner: str = "gep",
    video_format: str = "gif",
    every: int = 8,
    max_tries: int = 40,
    max_force: float | None = None,
    new_chooser: Callable[[int], Chooser] | None = None,
) -> dict:
    """`howwhy bottle stimuli`: find the executions and write the stimuli (module docstring)."""
    from howwhy.sims.bottle.bottles import get_bottle

    try:
        get_bottle(bottle)
    except KeyError as error:
        raise StimulusError(f"--bottle: {error.args[0]}") from None
    if new_chooser is None:
        planner, found, shortfalls = find_planned_executions(
            bottle, seed, planner, max_tries, every
        )
    else:
        found, shortfalls = find_executions(bottle, seed, new_chooser, max_tries, every), []
    style = PanelStyle(max_force if max_force is not None else demonstration_max_force(seed))
    from howwhy.sims.bottle.world import TIME_STEP

    fps = max(1, round(1 / (TIME_STEP * every)))
    manifest = write_stimuli(found, Path(out), style, video_format, fps, planner, shortfalls)
    manifest["manifest"] = str(Path(out) / "manifest.json")
    return manifest


# --- the report's step-by-step explanation ------------------------------------------------------


@study(
    "explanation-panels",
    title="Explanation panels of one simulated execution, step by step (section 2.3, fig. 2.9)",
    chapter="chapter 2",
    synthetic=True,
)
def explanation_panels_study(ctx):
    bottle = "2"
    tries = 40
    first_seed = ctx.seed_for("runs") % 1_000_000
    with ctx.bar(tries, f"robot runs on bottle {bottle}") as advance:
        # The symbolic planner needs only the shipped grammar: "auto" would depend on whether
        # this machine happens to hold a trained haptic model, and the run would not reproduce.
        planner, found, shortfalls = find_planned_executions(
            bottle, first_seed, "symbolic", tries, every=8, progress=advance
        )
    # Quick scale replays 5 demonstrations per bottle for the force scale, paper scale all 64.
    counts = {"1": 5, "2": 5, "3": 5} if ctx.quick else None
    style = PanelStyle(demonstration_max_force(first_seed, counts))
    manifest = write_stimuli(
        found, ctx.folder / "stimuli", style, "gif", planner=planner, shortfalls=shortfalls
    )
    for line in shortfalls:
        ctx.note(f"not filmed: {line}")
    renderer = PanelRenderer(found["success"], style)
    steps = step_images(found["success"], renderer)
    ctx.figure(
        "success_steps",
        step_sheet(steps, f"SIMULATED robot run on bottle {bottle}: success"),
        f"the GEP group's panel beside the camera at the end of each of the {len(steps)} actions "
        f"of a successful run on bottle {bottle} (seed {found['success'].seed}, {planner} "
        "planner): prefix tree with the planner's probabilities, executed path in blue, the "
        "current action in orange; palm green (no force) to red (demonstrations' max "
        f"{style.max_force:.0f} N)",
    )
    failure = found["failure"]
    ctx.figure(
        "failure_steps",
        step_sheet(
            step_images(failure, PanelRenderer(failure, style)),
            f"SIMULATED robot run on bottle {bottle}: failure",
        ),
        f"the same panels for the failed run (seed {failure.seed}): {' '.join(failure.actions)}",
    )
    rows = []
    run = found["success"]
    for number, (action, distribution, boundary) in enumerate(
        zip(run.actions, run.distributions, run.boundaries, strict=True), start=1
    ):
        ranked = sorted((i for i in distribution.items() if i[1] > 0), key=lambda i: -i[1])[:3]
        force = float(np.linalg.norm(run.frames[boundary - 1].force))
        rows.append(
            {
                "action": number,
                "executed": action,
                "p_executed": round(distribution[action], 4),
                "top_choices": ", ".join(f"{a} {p:.2f}" for a, p in ranked),
                "force_at_end_N": round(force, 2),
                "palm_red_level": round(min(force / style.max_force, 1.0), 3),
            }
        )
    ctx.table(
        "success_steps",
        rows,
        "per action of the successful run: the planner's "
        "distribution it chose from and the force the palm colour shows",
    )
    for slot in ("success", "failure"):
        ctx.note(f"text panel ({slot}): {manifest['text_summaries'][slot]}")
    ctx.note(
        f"stimuli/ holds the full trust-study stimuli of these runs: {len(manifest['files'])} "
        "videos (familiarisation per group, prediction clips), questions.csv, manifest.json"
    )
    return {
        "headline": (
            f"simulated bottle {bottle}, {planner} planner: success in {len(run.actions)} actions "
            f"(seed {run.seed}), failure (seed {failure.seed}); "
            f"{len(manifest['files'])} stimulus videos"
        ),
        "planner": planner,
        "bottle": bottle,
        "success_actions": run.actions,
        "failure_actions": failure.actions,
        "prediction_actions": found["prediction"].actions,
        "max_force": style.max_force,
        "stimulus_files": len(manifest["files"]),
    }
