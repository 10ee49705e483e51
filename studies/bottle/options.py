"""The options of chapter 2's studies: one frozen dataclass per study, the home of its defaults.

Each is a ``howwhy.studies.run.options.StudyOptions``.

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
    """Refuse, naming it, the first option that is not a whole number >= 1.

    Before any work: ``epochs`` 0 would train nothing and hand that model to the planners.
    """
    for name, value in counts.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{study} option {name} must be a whole number >= 1, got {value!r}")


@dataclass(frozen=True)
class RobotOptions(StudyOptions):
    """Options of ``bottle-robot`` (section 2.4.1).

    Quick scale: 4 runs, one training seed, at most 150 epochs.

    Attributes
    ----------
    bottles : tuple of str
        The bottles run.
    planners : tuple of str
        The planners run.
    runs : int
        Runs per bottle and planner.
    epochs : int
        The most epochs of a simulated-data training.
    training_seeds : int
        Haptic trainings, each running the whole matrix.
    max_actions : int
        Actions per run at most.
    prediction_loss : str
        The reading of eq. 2.3 of the main models ("both" or "human").
    ablation : bool
        Also train the other reading and run the haptic and GEP planners with it.
    weights : str or None
        A trained haptic model's file: no simulated training, one replicate, no ablation.
    real_haptic : bool
        False: skip the real-data evaluation.

    Raises
    ------
    ValueError
        Naming the option, when a count is not a whole number >= 1 or the prediction loss
        is unknown.
    """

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
        """Return the quick scale's runs, epochs and training seeds (nothing at paper scale).

        Parameters
        ----------
        scale : str
            quick or paper.

        Returns
        -------
        dict of str to Any
            The defaults that differ at ``scale``.
        """
        if scale == "quick":
            return {
                "runs": QUICK_RUNS,
                "epochs": SIM_QUICK_EPOCHS,
                "training_seeds": QUICK_TRAINING_SEEDS,
            }
        return {}

    def __post_init__(self):
        """Store the bottles and planners as tuples; refuse bad counts or loss."""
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
    """Options of ``explanation-panels`` (section 2.3).

    Attributes
    ----------
    bottle : str
        The bottle filmed.
    planner : str
        The planner ("symbolic" needs only the shipped grammar; "auto" is GEP when a trained
        haptic model exists).
    format : str
        The video format.
    look_ahead : int
        The panels' look-ahead: planning steps shown below the current action.
    every : int
        Physics frames per video frame.
    max_tries : int
        Robot runs tried for a success, a failure and a second success.
    max_force : float or None
        The force shown pure red (None: the demonstrations' largest, replaying
        ``QUICK_REPLAYS`` sentences per bottle at quick scale and all of them at paper scale).

    Raises
    ------
    ValueError
        Naming the option, when a value is out of range or the format unknown.
    """

    study: ClassVar[str] = "explanation-panels"

    bottle: str = "2"
    planner: str = "symbolic"
    format: str = "gif"
    look_ahead: int = LOOK_AHEAD
    every: int = 8
    max_tries: int = 40
    max_force: float | None = None

    def __post_init__(self):
        """Store the bottle as a string; refuse values out of range."""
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
    """Options of ``trust-study-synthetic``, named like `howwhy bottle analyze`'s flags.

    Attributes
    ----------
    synthetic : int
        Participants per group (30, the dissertation's group size, cheap at either scale),
        at least 2.
    questions : str or None
        The path of a stimuli's ``prediction/questions.csv`` for them to answer (None: the
        clips of ``synthetic_participants.DEFAULT_EXECUTION``).

    Raises
    ------
    ValueError
        When ``synthetic`` is not a whole number of at least 2.
    """

    study: ClassVar[str] = SYNTHETIC_STUDY

    synthetic: int = 30
    questions: str | None = None

    def __post_init__(self):
        """Refuse fewer than 2 participants per group."""
        if isinstance(self.synthetic, bool) or not isinstance(self.synthetic, int):
            raise ValueError(f"synthetic: a whole number of participants, got {self.synthetic!r}")
        if self.synthetic < 2:
            raise ValueError(f"synthetic: at least 2 participants per group, got {self.synthetic}")


@dataclass(frozen=True)
class AnalysisOptions(StudyOptions):
    """Options of ``trust-analysis``.

    Attributes
    ----------
    responses : str
        The participant-response CSV's path (required).
    questions : str or None
        The stimuli's ``questions.csv`` to check it against (None: not checked).

    Raises
    ------
    ValueError
        When ``responses`` is empty.
    """

    study: ClassVar[str] = "trust-analysis"

    responses: str = ""
    questions: str | None = None

    def __post_init__(self):
        """Refuse an empty response path."""
        if not self.responses:
            raise ValueError("responses: the trust analysis needs a response CSV path")
