"""The study registry: adding a study is one decorated function and one line in STUDY_MODULES."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

# One line per study module; each module registers its studies with @study on import.
STUDY_MODULES: tuple[str, ...] = (
    "howwhy.studies.bottle.diagnostics_demo",
    "howwhy.studies.bottle.grammar_induction",
    "howwhy.studies.bottle.robot",
    "howwhy.studies.scout.alignment",
    "howwhy.studies.bottle.trust_study",
    "howwhy.studies.bottle.stimuli",
    "howwhy.studies.openlock.rl",
    "howwhy.studies.openlock.transfer",
)

SCALES = ("quick", "paper")


@dataclass(frozen=True)
class Study:
    name: str
    title: str
    chapter: str
    run: Callable[..., dict[str, Any]]  # run(ctx: folder.StudyContext) -> results
    synthetic: bool = False  # True when the study's data are simulated / synthetic
    # its options dataclass (`options.StudyOptions`); None: ``ctx.options`` is the given dict
    options: type | None = None


_STUDIES: dict[str, Study] = {}


def study(
    name: str, title: str, chapter: str, synthetic: bool = False, options: type | None = None
):
    """Register ``fn(ctx) -> results dict`` as the study ``name`` for `howwhy reproduce`;
    ``options`` is its options dataclass (`howwhy.studies.run.options`), resolved from what the
    user gave and handed to ``fn`` as ``ctx.options``."""

    def register(fn):
        if name in _STUDIES and _STUDIES[name].run is not fn:
            raise ValueError(f"study {name!r} registered twice")
        _STUDIES[name] = Study(name, title, chapter, fn, synthetic, options)
        return fn

    return register


def all_studies() -> dict[str, Study]:
    """Every registered study, in STUDY_MODULES order."""
    for module in STUDY_MODULES:
        importlib.import_module(module)
    return dict(_STUDIES)


def select_studies(only: list[str] | None) -> list[Study]:
    """The studies named in ``only`` (all when None); unknown names raise ValueError."""
    studies = all_studies()
    if not only:
        return list(studies.values())
    unknown = [name for name in only if name not in studies]
    if unknown:
        raise ValueError(
            f"unknown study {', '.join(map(repr, unknown))} (known: {', '.join(studies)})"
        )
    return [studies[name] for name in only]
