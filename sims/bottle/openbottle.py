"""Loaders for the real OpenBottle recordings shipped in ``sims/bottle/data/openbottle``.

Three kinds of data (see that folder's README.md; MIT licence, copyright 2017 Yixin Zhu):
- ``sentences_labeled.txt``: 65 human demonstrations as action sentences (the T-AOG corpus);
- ``glove_windows/*.mat``: tactile-glove pre/post-condition windows per action;
- ``robot_ft/*.csv``: Baxter wrist force/torque runs, segmented here by action label.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from howwhy.sims.bottle.names import ACTIONS

DATA_DIR = Path(__file__).parent / "data" / "openbottle"

# Glove/robot label indices (glove_windows/annotation_mapping.txt); 0 means "end of sequence".
GLOVE_LABELS = (
    "end",
    "approach",
    "move",
    "grasp_left",
    "grasp_right",
    "ungrasp_left",
    "ungrasp_right",
    "twist",
    "push",
    "neutral",
    "pull",
    "pinch",
    "unpinch",
)
GLOVE_FILES = (
    "approach",
    "grasp_right",
    "move",
    "neutral",
    "pinch",
    "pull",
    "push",
    "twist",
    "ungrasp_right",
    "unpinch",
)
GLOVE_TIME_COLUMNS = 3  # unix seconds, nanoseconds, frame index
POSE_WIDTH = 133
FORCE_WIDTH = 26
ROBOT_COLUMNS = 10
ROBOT_POST_CONDITION_FRAMES = 10  # the dissertation's N for the robot (section 2.2.1)


class OpenBottleDataError(ValueError):
    """A missing or malformed OpenBottle file or sentence file.

    The message names the file (and line).
    """


def _require(path: Path) -> Path:
    if not path.is_file():
        raise OpenBottleDataError(f"OpenBottle data file missing: {path}")
    return path


# Words a sentence cannot hold: the sentence end "<end>" of the grammar's next-symbol laws, and
# the PCFG text format's arrow and bar (induced grammars are written in that format).
RESERVED_WORDS = ("<end>", "->", "|")


def read_sentences(path: Path, actions: Sequence[str] | None = None) -> list[tuple[str, ...]]:
    """Read action sentences from a text file.

    One sentence per non-empty line, symbols separated by whitespace, '#' starts a comment.
    The one reader of sentence files: the OpenBottle corpus (`load_sentences`) and the corpora
    of ``howwhy grammar induce``.

    Parameters
    ----------
    path : Path
        The sentence file.
    actions : sequence of str, optional
        When given, every symbol must be one of them.

    Returns
    -------
    list of tuple of str
        The sentences.

    Raises
    ------
    OpenBottleDataError
        Naming the file and line: an unreadable file, a reserved or unknown symbol, no
        sentences.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as failure:
        raise OpenBottleDataError(f"{path}: cannot read ({failure.strerror})") from None
    except UnicodeDecodeError:
        raise OpenBottleDataError(f"{path}: not a text file") from None
    known = None if actions is None else set(actions)
    sentences = []
    for number, line in enumerate(text.splitlines(), start=1):
        words = tuple(line.split("#", 1)[0].split())
        for word in words:
            if word in RESERVED_WORDS or "'" in word or '"' in word:
                raise OpenBottleDataError(f"{path}:{number}: {word!r} cannot be an action symbol")
            if known is not None and word not in known:
                raise OpenBottleDataError(
                    f"{path}:{number}: unknown action {word!r} (known: {', '.join(actions)})"
                )
        if words:
            sentences.append(words)
    if not sentences:
        raise OpenBottleDataError(f"{path}: no sentences")
    return sentences


def load_sentences(path: Path | None = None) -> list[tuple[str, ...]]:
    """Load the human demonstration corpus (65 sentences): one tuple of bottle actions per line.

    Parameters
    ----------
    path : Path, optional
        Another sentence file (default: the shipped ``sentences_labeled.txt``).

    Returns
    -------
    list of tuple of str
        The sentences.
    """
    return read_sentences(
        _require(Path(path) if path else DATA_DIR / "sentences_labeled.txt"), ACTIONS
    )


@dataclass(frozen=True)
class GloveWindows:
    """Pre/post-condition glove readings of every recorded instance of one action.

    ``pre`` / ``post`` are (n, 133 + 26): pose then force, the haptic model's input.
    ``next_action`` holds GLOVE_LABELS indices (0 = the demonstration ended).
    """

    action: str
    pre: np.ndarray
    post: np.ndarray
    next_action: np.ndarray
    time: np.ndarray  # unix seconds (float) of each pre-condition window

    def __len__(self) -> int:
        """Return the number of recorded instances."""
        return len(self.pre)


def load_glove_windows(action: str, data_dir: Path | None = None) -> GloveWindows:
    """Read the glove windows of one action, ``glove_windows/<action>_windows.mat``.

    Parameters
    ----------
    action : str
        One of the recorded actions, ``GLOVE_FILES``.
    data_dir : Path, optional
        Another OpenBottle folder (default: the shipped one).

    Returns
    -------
    GloveWindows
        Its pre- and post-condition windows (the file's rows alternate pre, post).

    Raises
    ------
    OpenBottleDataError
        For an unknown action or a missing or malformed file.
    """
    from scipy.io import loadmat  # 0.15 s; `howwhy bottle --help` reads this module

    if action not in GLOVE_FILES:
        raise OpenBottleDataError(
            f"no glove windows for {action!r} (have: {', '.join(GLOVE_FILES)})"
        )
    path = _require(Path(data_dir or DATA_DIR) / "glove_windows" / f"{action}_windows.mat")
    try:
        contents = loadmat(path)
    except Exception as error:  # scipy raises several types for corrupt files
        raise OpenBottleDataError(f"{path}: not a readable MATLAB file ({error})") from None
    if "windows" not in contents:
        raise OpenBottleDataError(f"{path}: no 'windows' matrix")
    windows = np.asarray(contents["windows"], dtype=float)
    width = GLOVE_TIME_COLUMNS + POSE_WIDTH + FORCE_WIDTH + 1
    if windows.ndim != 2 or windows.shape[1] != width:
        raise OpenBottleDataError(
            f"{path}: windows has shape {windows.shape}, expected (n, {width})"
        )
    if len(windows) % 2:
        raise OpenBottleDataError(f"{path}: odd number of rows {len(windows)} (pre/post pairs)")
    if not np.isfinite(windows).all():
        raise OpenBottleDataError(f"{path}: non-finite values in windows")
    features = windows[:, GLOVE_TIME_COLUMNS:-1]
    next_action = windows[0::2, -1].astype(int)
    next_action[next_action < 0] = 0
    if next_action.max(initial=0) >= len(GLOVE_LABELS):
        raise OpenBottleDataError(f"{path}: next-action label {next_action.max()} out of range")
    time = windows[0::2, 0] + windows[0::2, 1] * 1e-9
    return GloveWindows(action, features[0::2], features[1::2], next_action, time)


def load_all_glove_windows(data_dir: Path | None = None) -> dict[str, GloveWindows]:
    """Read the glove windows of every recorded action, by action (see `load_glove_windows`)."""
    return {action: load_glove_windows(action, data_dir) for action in GLOVE_FILES}


@dataclass(frozen=True)
class RobotSegment:
    """One action of a robot run: contiguous frames with the same label."""

    action: str
    start: int  # first frame index in the run
    stop: int  # one past the last frame
    force: np.ndarray  # (n, 3)
    torque: np.ndarray  # (n, 3)
    gripper: np.ndarray  # (n,)

    def post_condition(self, frames: int = ROBOT_POST_CONDITION_FRAMES) -> np.ndarray:
        """Return the robot's 4-d post-condition: [gripper, fx, fy, fz] over the last frames.

        Parameters
        ----------
        frames : int
            How many of the segment's last frames to average.

        Returns
        -------
        numpy.ndarray
            Shape (4,).
        """
        tail = slice(max(0, len(self.gripper) - frames), None)
        return np.concatenate([[self.gripper[tail].mean()], self.force[tail].mean(axis=0)])


@dataclass(frozen=True)
class RobotRun:
    """A real Baxter run (``bottle<id>_<n>_success.csv``), about 100 Hz."""

    bottle: str
    index: int
    time: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    gripper: np.ndarray
    labels: np.ndarray  # action label string per frame

    def segments(self) -> list[RobotSegment]:
        """Split the run into its actions: runs of frames with the same label."""
        change = np.flatnonzero(self.labels[1:] != self.labels[:-1]) + 1
        bounds = np.concatenate([[0], change, [len(self.labels)]])
        return [
            RobotSegment(
                str(self.labels[a]),
                int(a),
                int(b),
                self.force[a:b],
                self.torque[a:b],
                self.gripper[a:b],
            )
            for a, b in zip(bounds[:-1], bounds[1:], strict=True)
        ]


def load_robot_run(path: Path) -> RobotRun:
    """Read one robot run, ``bottle<id>_<n>_success.csv``.

    Parameters
    ----------
    path : Path
        The run's CSV file.

    Returns
    -------
    RobotRun
        Its frames.

    Raises
    ------
    OpenBottleDataError
        For a missing file, a name of another form, or a malformed row (named by line).
    """
    path = _require(Path(path))
    stem = path.stem.split("_")
    if len(stem) < 2 or not stem[0].startswith("bottle") or not stem[1].isdigit():
        raise OpenBottleDataError(f"{path}: name must look like bottle<id>_<n>_success.csv")
    numbers, labels = [], []
    with path.open(newline="") as handle:
        for number, row in enumerate(csv.reader(handle), start=1):
            if len(row) != ROBOT_COLUMNS:
                raise OpenBottleDataError(
                    f"{path}:{number}: {len(row)} columns, expected {ROBOT_COLUMNS}"
                )
            try:
                numbers.append([float(v) for v in row[:-1]])
            except ValueError:
                raise OpenBottleDataError(f"{path}:{number}: non-numeric value in {row}") from None
            labels.append(row[-1])
    if not numbers:
        raise OpenBottleDataError(f"{path}: empty")
    values = np.asarray(numbers)
    return RobotRun(
        bottle=stem[0].removeprefix("bottle"),
        index=int(stem[1]),
        time=values[:, 0] + values[:, 1] * 1e-9,
        force=values[:, 2:5],
        torque=values[:, 5:8],
        gripper=values[:, 8],
        labels=np.asarray(labels),
    )


def load_robot_runs(data_dir: Path | None = None) -> list[RobotRun]:
    """Read all nine real robot runs, sorted by bottle and run number.

    Parameters
    ----------
    data_dir : Path, optional
        Another OpenBottle folder (default: the shipped one).

    Returns
    -------
    list of RobotRun
        The runs.
    """
    folder = Path(data_dir or DATA_DIR) / "robot_ft"
    paths = sorted(folder.glob("bottle*_*.csv"))
    if not paths:
        raise OpenBottleDataError(f"no robot runs (bottle*_*.csv) in {folder}")
    return [load_robot_run(p) for p in paths]
