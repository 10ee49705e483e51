"""The options of chapter 2's studies: one frozen dataclass per study, the one home of its
defaults (``howwhy.studies.run.options``).

This module imports no study, so that `howwhy bottle --help` shows the defaults quickly; each
study registers its class (``@study(..., options=...)``) and reads ``ctx.options`` as one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from howwhy.inference.planner_names import PLANNERS
from howwhy.sims.bottle.names import BOTTLES
from howwhy.studies.bottle.haptic_training import SIM_PAPER_EPOCHS, SIM_QUICK_EPOCHS
from howwhy.studies.bottle.video_encoding import VIDEO_FORMATS
from howwhy.studies.run.options import StudyOptions

MAX_ACTIONS = 20  # actions a robot run may take before it counts as a failure
PAPER_RUNS, QUICK_RUNS = 31, 4
PAPER_TRAINING_SEEDS, QUICK_TRAINING_SEEDS = 3, 1
PREDICTION_LOSSES = ("both", "human")  # models.haptic.PREDICTION_LOSSES (no torch import here)
LOOK_AHEAD = 2  # planning steps the symbolic and GEP panels show beyond the current action
QUICK_REPLAYS = 5  # demonstration sentences per bottle replayed for the force scale at quick
SYNTHETIC_STUDY = "trust-study-synthetic"
# `howwhy bottle stimuli` films "auto" unless told otherwise: stimuli for people should show the
# GEP planner once a haptic model is trained. The study itself films "symbolic" (PanelsOptions),
# so that `howwhy reproduce` does not depend on what this machine's cache holds.
COMMAND_PLANNER = "auto"


def _check_counts(study: str, **counts) -> None:
    """ValueError naming the first option that is not a whole number >= 1 (before any work:
    ``epochs`` 0 would train nothing and hand that model to the planners)."""
    for name, value in counts.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{study} option {name} must be a whole number >= 1, got {value!r}")


@dataclass(frozen=True)
class RobotOptions(StudyOptions):
    """Options of ``bottle-robot`` (section 2.4.1): the bottles and planners run, ``runs`` per
    bottle and planner, ``epochs`` (most epochs of a simulated-data training),
    ``training_seeds`` (haptic trainings, each running the whole matrix), ``max_actions`` per
    run, ``prediction_loss`` (the reading of eq. 2.3 of the main models), ``ablation`` (also
    train the other reading and run the haptic and GEP planners with it), ``weights`` (a
    trained haptic model's file: no simulated training, one replicate, no ablation) and
    ``real_haptic`` (False: skip the real-data evaluation). Quick scale: 4 runs, one training
    seed, at most 150 epochs."""

    study: ClassVar[str] = "bottle-robot"

    bottles: tuple[str, ...] = BOTTLES
    planners: tuple[str, ...] = PLANNERS
    runs: int = PAPER_RUNS
    epochs: int = SIM_PAPER_EPOCHS
    training_seeds: int = PAPER_TRAINING_SEEDS
    max_actions: int = MAX_ACTIONS
    prediction_loss: str = "both"
    ablation: bool = True
    weights: str | None = None
    real_haptic: bool = True

    @classmethod
    def scale_defaults(cls, scale: str) -> dict[str, Any]:
        if scale == "quick":
            return {
                "runs": QUICK_RUNS,
                "epochs": SIM_QUICK_EPOCHS,
                "training_seeds": QUICK_TRAINING_SEEDS,
            }
        return {}

    def __post_init__(self):
        object.__setattr__(self, "bottles", tuple(self.bottles))
        object.__setattr__(self, "planners", tuple(self.planners))
        _check_counts(
            self.study,
            runs=self.runs,
            epochs=self.epochs,
            max_actions=self.max_actions,
            training_seeds=self.training_seeds,
        )
        if self.prediction_loss not in PREDICTION_LOSSES:
            raise ValueError(
                f"{self.study} option prediction_loss must be one of "
                f"{', '.join(PREDICTION_LOSSES)}, got {self.prediction_loss!r}"
            )


@dataclass(frozen=True)
class PanelsOptions(StudyOptions):
    """Options of ``explanation-panels`` (section 2.3): the bottle filmed, the planner
    ("symbolic" needs only the shipped grammar; "auto" is GEP when a trained haptic model
    exists), the video format, the panels' look-ahead (planning steps shown below the current
    action), physics frames per video frame, robot runs tried for a success, a failure and a
    second success, and the force shown pure red (None: the demonstrations' largest, replaying
    ``QUICK_REPLAYS`` sentences per bottle at quick scale and all of them at paper scale)."""

    study: ClassVar[str] = "explanation-panels"

    bottle: str = "2"
    planner: str = "symbolic"
    format: str = "gif"
    look_ahead: int = LOOK_AHEAD
    every: int = 8
    max_tries: int = 40
    max_force: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "bottle", str(self.bottle))
        if self.format not in VIDEO_FORMATS:
            raise ValueError(f"format: {self.format!r} is not one of {', '.join(VIDEO_FORMATS)}")
        _check_counts(self.study, every=self.every, max_tries=self.max_tries)
        if self.look_ahead < 0:
            raise ValueError(f"look_ahead: must be 0 or more, got {self.look_ahead}")
        if self.max_force is not None and not self.max_force > 0:
            raise ValueError(f"max_force: must be positive, got {self.max_force}")


@dataclass(frozen=True)
class SyntheticOptions(StudyOptions):
    """Options of ``trust-study-synthetic``, named like `howwhy bottle analyze`'s flags:
    ``synthetic``, participants per group (30, the dissertation's group size, cheap at either
    scale), and ``questions``, the path of a stimuli's ``prediction/questions.csv`` for them to
    answer (None: the clips of ``synthetic_participants.DEFAULT_EXECUTION``)."""

    study: ClassVar[str] = SYNTHETIC_STUDY

    synthetic: int = 30
    questions: str | None = None

    def __post_init__(self):
        if isinstance(self.synthetic, bool) or not isinstance(self.synthetic, int):
            raise ValueError(f"synthetic: a whole number of participants, got {self.synthetic!r}")
        if self.synthetic < 2:
            raise ValueError(f"synthetic: at least 2 participants per group, got {self.synthetic}")


@dataclass(frozen=True)
class AnalysisOptions(StudyOptions):
    """Options of ``trust-analysis``: ``responses``, the participant-response CSV's path, and
    ``questions``, the stimuli's ``questions.csv`` to check it against (None: not checked)."""

    study: ClassVar[str] = "trust-analysis"

    responses: str = ""
    questions: str | None = None

    def __post_init__(self):
        if not self.responses:
            raise ValueError("responses: the trust analysis needs a response CSV path")
