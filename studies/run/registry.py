"""The study registry: adding a study is one decorated function and one line in STUDY_MODULES."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, Self

# One line per study module; each module registers its studies with @study on import.
STUDY_MODULES: tuple[str, ...] = (
    "howwhy.studies.bottle.diagnostics_demo",
    "howwhy.studies.bottle.grammar_induction",
    "howwhy.studies.bottle.robot",
    "howwhy.studies.scout.alignment",
    "howwhy.studies.bottle.trust_study",
    "howwhy.studies.bottle.explanation_panels",
    "howwhy.studies.openlock.rl",
    "howwhy.studies.openlock.transfer",
)

SCALES = ("quick", "paper")

MINUTE, HOUR = 60, 3600
# How long each study runs with its scale's defaults on a 2-core machine: (low, high) wall
# seconds, announced before a run starts (driver.announce_run); a study missing here is
# announced as not measured. quick: two `howwhy reproduce --scale quick` runs, 3.1 min at
# load average 3-7 and 9.9 min at 8-12 (the low and high ends). paper: `reproduce --scale
# paper --only` runs at load 3 and 7-11 for the four short studies; for the others the
# manual's measured runs on the loaded machine: bottle-robot 16 min with an ablation's extra
# training that the default leaves out, scout-alignment 5-6 min (load 6-14), openlock-transfer
# 18-23 min (load 4-10); openlock-rl's full matrix is the manual's CPU-time bound of 259 h,
# its low end that bound scaled by the share of it a measured part used (33 of 84 CPU-min).
STUDY_SECONDS: dict[str, dict[str, tuple[float, float]]] = {
    "diagnostics-demo": {"quick": (8, 65), "paper": (9, 65)},
    "grammar-induction": {"quick": (10, 60), "paper": (10, 60)},
    "bottle-robot": {"quick": (35, 180), "paper": (10 * MINUTE, 16 * MINUTE)},
    "scout-alignment": {"quick": (40, 90), "paper": (4 * MINUTE, 6 * MINUTE)},
    "trust-study-synthetic": {"quick": (0, 1), "paper": (1, 5)},
    "explanation-panels": {"quick": (10, 25), "paper": (15, 80)},
    "openlock-rl": {"quick": (10, 35), "paper": (100 * HOUR, 259 * HOUR)},
    "openlock-transfer": {"quick": (65, 125), "paper": (18 * MINUTE, 23 * MINUTE)},
    # `bottle analyze` on responses: the analysis part of trust-study-synthetic
    "trust-analysis": {"quick": (0, 1), "paper": (1, 5)},
}
# The same for commands whose work is not their studies at the defaults (a study run with
# options of the command's own, or no study at all), by command name, for
# `run_study_command(..., command=...)` and `driver.announce_command`; "default" is a
# command without --scale. Each measured twice, at load 2-4 and at 9-11.
COMMAND_SECONDS: dict[str, dict[str, tuple[float, float]]] = {
    "bottle stimuli": {"quick": (10, 40), "paper": (15, 90)},
    "bottle train": {"default": (25, 160)},
    "rl run": {"quick": (10, 45)},  # paper: not measured (minutes to hours, by learner)
}


class OptionsType(Protocol):
    """What a study's options class offers the run.

    `options.StudyOptions` offers it, and so does `openlock.rl.Matrix`: its options at a
    scale from those the user gave, and their record (JSON-able, for config.json and the
    units' identities).
    """

    @classmethod
    def from_options(cls, scale: str, given: Mapping[str, Any]) -> Self:
        """Resolve the options at ``scale`` from those the user gave.

        Parameters
        ----------
        scale : str
            One of ``SCALES``.
        given : Mapping of str to Any
            The options the user gave.

        Returns
        -------
        Self
            The options.
        """
        ...

    def record(self) -> dict[str, Any]:
        """Return the options' record, JSON-able (config.json, the units' identities)."""
        ...


@dataclass(frozen=True)
class Study:
    """A registered study.

    Attributes
    ----------
    name : str
        The study's name (``howwhy reproduce --only``).
    title : str
        Its title, for the report.
    chapter : str
        The dissertation's chapter it belongs to.
    run : callable
        ``run(ctx: folder.StudyContext) -> results``.
    synthetic : bool
        True when the study's data are simulated / synthetic.
    options : type or None
        Its options class; None: ``ctx.options`` is the dict of the options given.
    """

    name: str
    title: str
    chapter: str
    run: Callable[..., dict[str, Any]]  # run(ctx: folder.StudyContext) -> results
    synthetic: bool = False  # True when the study's data are simulated / synthetic
    # its options class; None: ``ctx.options`` is the dict of the options given
    options: type[OptionsType] | None = None


_STUDIES: dict[str, Study] = {}


def study(
    name: str,
    title: str,
    chapter: str,
    synthetic: bool = False,
    options: type[OptionsType] | None = None,
):
    """Register ``fn(ctx) -> results dict`` as the study ``name`` for `howwhy reproduce`.

    Parameters
    ----------
    name : str
        The study's name.
    title : str
        Its title.
    chapter : str
        Its chapter.
    synthetic : bool
        True when its data are simulated / synthetic.
    options : type, optional
        Its options dataclass (`howwhy.studies.run.options`), resolved from what the user
        gave and handed to ``fn`` as ``ctx.options``.

    Returns
    -------
    callable
        The decorator; it returns ``fn`` unchanged.

    Raises
    ------
    ValueError
        When another function is already registered under ``name``.
    """

    def register(fn):
        if name in _STUDIES and _STUDIES[name].run is not fn:
            raise ValueError(f"study {name!r} registered twice")
        _STUDIES[name] = Study(name, title, chapter, fn, synthetic, options)
        return fn

    return register


def all_studies() -> dict[str, Study]:
    """Import the study modules and return every registered study, in STUDY_MODULES order.

    Returns
    -------
    dict of str to Study
        The studies by name.
    """
    for module in STUDY_MODULES:
        importlib.import_module(module)
    return dict(_STUDIES)


def select_studies(only: list[str] | None) -> list[Study]:
    """Select the studies named in ``only``.

    Parameters
    ----------
    only : list of str or None
        Study names; None or empty: all.

    Returns
    -------
    list of Study
        The studies, in the order named.

    Raises
    ------
    ValueError
        Naming the unknown studies.
    """
    studies = all_studies()
    if not only:
        return list(studies.values())
    unknown = [name for name in only if name not in studies]
    if unknown:
        raise ValueError(
            f"unknown study {', '.join(map(repr, unknown))} (known: {', '.join(studies)})"
        )
    return [studies[name] for name in only]


def study_estimate(name: str, scale: str) -> tuple[float, float] | None:
    """Return the study's measured (low, high) wall seconds at ``scale``.

    Parameters
    ----------
    name : str
        The study.
    scale : str
        One of ``SCALES``.

    Returns
    -------
    tuple of (float, float) or None
        ``STUDY_SECONDS``' range; None when not measured.
    """
    return STUDY_SECONDS.get(name, {}).get(scale)


def command_estimate(command: str, scale: str | None) -> tuple[float, float] | None:
    """Return the command's measured (low, high) wall seconds at ``scale``.

    Parameters
    ----------
    command : str
        The command's name, as ``COMMAND_SECONDS`` keys it ("bottle train").
    scale : str or None
        One of ``SCALES``; None: a command without --scale.

    Returns
    -------
    tuple of (float, float) or None
        ``COMMAND_SECONDS``' range; None when not measured.
    """
    return COMMAND_SECONDS.get(command, {}).get(scale or "default")
