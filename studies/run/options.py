"""A study's options: one frozen dataclass per study, the one home of their defaults.

A study declares ``@study(..., options=SomeOptions)`` with ``SomeOptions`` a frozen dataclass
subclassing ``StudyOptions``; its field defaults are the study's defaults, and
``scale_defaults`` gives those that depend on the scale. A subcommand passes only the options
the user gave (a JSON-able dict keyed by field name); the run resolves them with
``from_options(scale, given)``, hands the instance to the study as ``ctx.options`` and records
it in config.json (``resolved_options``), so a resumed run is checked against what was really
computed. ``default_text`` writes a field's default for ``--help``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Self

from howwhy.studies.run.atomic import json_safe
from howwhy.studies.run.registry import SCALES, OptionsType


@dataclass(frozen=True)
class StudyOptions:
    """Base of a study's options dataclass, a `registry.OptionsType`.

    Subclass it with ``@dataclass(frozen=True)``.  A field whose default depends on another
    field defaults to None and is filled in the subclass's ``__post_init__`` (with
    ``object.__setattr__``); ``__post_init__`` also refuses bad values with a ValueError
    naming the field.

    Attributes
    ----------
    study : str
        The study's name, for error messages (a class variable).
    """

    study: ClassVar[str] = "study"  # the study's name, for error messages

    @classmethod
    def scale_defaults(cls, scale: str) -> dict[str, Any]:
        """Return the defaults that differ by scale (the field defaults hold the rest).

        Parameters
        ----------
        scale : str
            One of ``SCALES``.

        Returns
        -------
        dict of str to Any
            Field values by name.
        """
        return {}

    @classmethod
    def from_options(cls, scale: str, given: Mapping[str, Any]) -> Self:
        """Resolve the options at ``scale``, the user's ``given`` ones laid over the defaults.

        Parameters
        ----------
        scale : str
            One of ``SCALES``.
        given : Mapping of str to Any
            The options the user gave, by field name (JSON lists become the tuples the
            fields hold).

        Returns
        -------
        Self
            The options.

        Raises
        ------
        ValueError
            For an unknown name, or a value the subclass refuses.
        """
        names = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(given) - set(names))
        if unknown:
            raise ValueError(f"{cls.study} options: unknown {unknown} (known: {sorted(names)})")
        chosen = {**cls.scale_defaults(scale), **given}
        for name, value in chosen.items():
            if isinstance(value, list) and str(names[name].type).startswith("tuple"):
                chosen[name] = tuple(value)
        return cls(**chosen)

    def record(self) -> dict[str, Any]:
        """Return the resolved options as config.json and the unit identities hold them.

        Returns
        -------
        dict of str to Any
            The fields, JSON-able.
        """
        return json_safe(dataclasses.asdict(self))

    @classmethod
    def default_text(cls, name: str) -> str:
        """Write ``name``'s default for --help.

        Parameters
        ----------
        name : str
            A field.

        Returns
        -------
        str
            "16 at quick scale, 40 at paper scale" when the scales differ, else the one
            default ("chosen from the other options" for None).
        """
        field = next(f for f in dataclasses.fields(cls) if f.name == name)
        fallback = field.default if field.default_factory is dataclasses.MISSING else None
        shown = [cls.scale_defaults(scale).get(name, fallback) for scale in SCALES]
        if shown[0] != shown[1]:
            return ", ".join(
                f"{_shown(v)} at {scale} scale" for v, scale in zip(shown, SCALES, strict=True)
            )
        return "chosen from the other options" if shown[0] is None else _shown(shown[0])


def _shown(value: Any) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    return ",".join(map(str, value)) if isinstance(value, tuple) else str(value)


def resolve_options(
    options_type: type[OptionsType] | None, scale: str, given: Mapping[str, Any]
) -> Any:
    """Resolve a study's options.

    Parameters
    ----------
    options_type : type or None
        The study's options class.
    scale : str
        One of ``SCALES``.
    given : Mapping of str to Any
        The options the user gave.

    Returns
    -------
    Any
        ``options_type.from_options(scale, given)``, or ``given`` itself (a dict) for a
        study that declares none.

    Raises
    ------
    ValueError
        As ``from_options`` raises it.
    """
    if options_type is None:
        return dict(given)
    return options_type.from_options(scale, given)


def options_record(options: Any) -> dict[str, Any]:
    """Return what config.json records of resolved options (see ``resolve_options``).

    Parameters
    ----------
    options : Any
        Resolved options: a ``StudyOptions`` (or another ``OptionsType``), or a dict.

    Returns
    -------
    dict of str to Any
        The record, JSON-able.
    """
    return json_safe(options if isinstance(options, dict) else options.record())
