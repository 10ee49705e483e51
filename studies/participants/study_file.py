"""The study file of `howwhy serve --study study.toml`: what an experimenter configures.

A TOML file (read with ``tomllib``) with a ``[server]`` table for the whole server and one
table per study that runs (``[openlock]``, ``[scout]``, ``[trust]``; a study without a table
does not run). Texts are Markdown files named relative to the study file, rendered with raw
HTML switched off (so a consent text cannot carry a script) and links checked. Every error is a
``StudyFileError`` naming the file and the key. The shipped examples (``examples/*.toml``,
printed by `howwhy serve --example-study NAME`) document every key.

Without a study file the server runs today's defaults: OpenLock and the scout game (and the
trust survey with ``--stimuli``), the pages' own consent and debrief texts, no completion code,
participants never marked abandoned, every condition balanced without a cap.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from markdown_it import MarkdownIt

STUDIES = ("openlock", "scout", "trust")
SERVER_KEYS = {"abandon_after_minutes", "pilot", "allow_pilot_links"}
STUDY_KEYS = {
    "title", "consent", "debrief", "completion_code", "completion_url", "declined_code",
    "declined_url", "conditions",
}  # fmt: skip
EXTRA_KEYS = {"scout": {"rounds", "bonus"}, "trust": {"stimuli"}, "openlock": set()}
BONUS_KEYS = {"per_point", "maximum", "currency"}


class StudyFileError(ValueError):
    """A study file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Bonus:
    """The scout study's pay by score: ``per_point`` currency units per point of the final
    score (theta* . fluents, the Score panel), at most ``maximum``, never below 0."""

    per_point: float
    maximum: float
    currency: str = "GBP"

    def of(self, score: float) -> float:
        return round(min(self.maximum, max(0.0, self.per_point * score)), 2)


@dataclass(frozen=True)
class StudySettings:
    """One study's part of the study file (None: the built-in default)."""

    name: str
    title: str | None = None
    consent_html: str | None = None
    debrief_html: str | None = None
    completion_code: str | None = None
    completion_url: str | None = None
    declined_code: str | None = None
    declined_url: str | None = None
    targets: dict[str, int] | None = None  # condition -> how many participants; None: no cap
    rounds: int | None = None  # scout
    bonus: Bonus | None = None  # scout
    stimuli: Path | None = None  # trust

    def completion(self, declined: bool = False) -> dict | None:
        """What the debrief shows and where it sends the participant (None: nothing set)."""
        code, url = (
            (self.declined_code, self.declined_url)
            if declined
            else (self.completion_code, self.completion_url)
        )
        if code is None and url is None:
            return None
        return {"code": code, "url": url}


@dataclass(frozen=True)
class ServerSettings:
    """The whole study file; ``studies`` holds the studies that run."""

    studies: dict[str, StudySettings] = field(default_factory=dict)
    abandon_after_minutes: float | None = None
    pilot: bool = False
    allow_pilot_links: bool = False
    source: Path | None = None

    def study(self, name: str) -> StudySettings:
        return self.studies.get(name) or StudySettings(name)


def defaults(stimuli: Path | None = None) -> ServerSettings:
    """The settings without a study file: OpenLock and scout, trust with ``stimuli``."""
    studies = {name: StudySettings(name) for name in ("openlock", "scout")}
    if stimuli is not None:
        studies["trust"] = StudySettings("trust", stimuli=stimuli)
    return ServerSettings(studies)


def render_markdown(text: str) -> str:
    """Markdown as HTML with raw HTML escaped and unsafe links (javascript:, data:) refused."""
    return MarkdownIt("commonmark", {"html": False}).render(text)


def example_names() -> list[str]:
    folder = resources.files("howwhy.studies.participants") / "examples"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def example_folder() -> Path:
    return Path(str(resources.files("howwhy.studies.participants") / "examples"))


def load(path: str | Path, cells: dict[str, tuple[str, ...]]) -> ServerSettings:
    """The study file at ``path``; ``cells``: each study's condition names (for the targets)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise StudyFileError(f"--study {path}: cannot read it ({error.strerror})") from None
    except UnicodeDecodeError:
        raise StudyFileError(f"--study {path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as error:
        raise StudyFileError(f"--study {path}: not TOML ({error})") from None
    reader = _Reader(path)
    reader.keys(data, {"server", *STUDIES}, "")
    server = reader.table(data, "server", SERVER_KEYS)
    studies = {}
    for name in STUDIES:
        if name in data:
            studies[name] = reader.study(name, reader.table(data, name, None), cells.get(name, ()))
    if not studies:
        raise StudyFileError(f"{path}: no study table: add [openlock], [scout] or [trust]")
    minutes = server.get("abandon_after_minutes")
    if minutes is not None:
        minutes = reader.number("server.abandon_after_minutes", minutes, minimum=0.01)
    return ServerSettings(
        studies=studies,
        abandon_after_minutes=minutes,
        pilot=reader.boolean("server.pilot", server.get("pilot", False)),
        allow_pilot_links=reader.boolean(
            "server.allow_pilot_links", server.get("allow_pilot_links", False)
        ),
        source=path,
    )


class _Reader:
    """Checks of values read from one study file, every error naming the file and the key."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, key: str, message: str):
        raise StudyFileError(f"{self.path}: {key}: {message}")

    def keys(self, table: dict, allowed: set[str], where: str) -> None:
        for key in table:
            if key not in allowed:
                shown = f"{where}.{key}" if where else key
                self.fail(shown, f"unknown key (known here: {', '.join(sorted(allowed))})")

    def table(self, data: dict, name: str, allowed: set[str] | None) -> dict:
        value = data.get(name, {})
        if not isinstance(value, dict):
            self.fail(name, f"should be a table [{name}], got {type(value).__name__}")
        if allowed is not None:
            self.keys(value, allowed, name)
        return value

    def boolean(self, key: str, value: Any) -> bool:
        if not isinstance(value, bool):
            self.fail(key, f"should be true or false, got {value!r}")
        return value

    def number(self, key: str, value: Any, minimum: float) -> float:
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            self.fail(key, f"should be a number, got {value!r}")
        if value < minimum:
            self.fail(key, f"should be at least {minimum:g}, got {value!r}")
        return float(value)

    def text(self, key: str, value: Any, max_length: int = 200) -> str:
        if not isinstance(value, str) or not value.strip() or len(value) > max_length:
            self.fail(key, f"should be a non-empty string of at most {max_length} characters")
        return value.strip()

    def url(self, key: str, value: Any) -> str:
        value = self.text(key, value, 2000)
        if not value.startswith(("https://", "http://")):
            self.fail(key, f"should be an http(s) URL, got {value!r}")
        return value

    def markdown(self, key: str, value: Any) -> str:
        name = self.text(key, value, 500)
        file = self.path.parent / name
        try:
            return render_markdown(file.read_text(encoding="utf-8"))
        except OSError as error:
            self.fail(key, f"cannot read {file} ({error.strerror})")
        except UnicodeDecodeError:
            self.fail(key, f"{file} is not UTF-8 text")

    def study(self, name: str, table: dict, cells: tuple[str, ...]) -> StudySettings:
        self.keys(table, STUDY_KEYS | EXTRA_KEYS[name], name)
        values: dict[str, Any] = {}
        if "title" in table:
            values["title"] = self.text(f"{name}.title", table["title"])
        for key in ("consent", "debrief"):
            if key in table:
                values[f"{key}_html"] = self.markdown(f"{name}.{key}", table[key])
        for key in ("completion_code", "declined_code"):
            if key in table:
                values[key] = self.text(f"{name}.{key}", table[key], 100)
        for key in ("completion_url", "declined_url"):
            if key in table:
                values[key] = self.url(f"{name}.{key}", table[key])
        if "conditions" in table:
            values["targets"] = self.targets(name, table["conditions"], cells)
        if "rounds" in table:
            rounds = table["rounds"]
            if isinstance(rounds, bool) or not isinstance(rounds, int) or not 1 <= rounds <= 60:
                self.fail(f"{name}.rounds", f"should be a whole number 1-60, got {rounds!r}")
            values["rounds"] = rounds
        if "bonus" in table:
            values["bonus"] = self.bonus(name, table["bonus"])
        if "stimuli" in table:
            values["stimuli"] = self.path.parent / self.text(
                f"{name}.stimuli", table["stimuli"], 500
            )
        return StudySettings(name, **values)

    def targets(self, name: str, table: Any, cells: tuple[str, ...]) -> dict[str, int]:
        key = f"{name}.conditions"
        if not isinstance(table, dict) or not table:
            self.fail(key, "should be a table of condition = how many participants")
        for condition, count in table.items():
            if condition not in cells:
                self.fail(f"{key}.{condition}", f"not a condition (choose from {', '.join(cells)})")
            if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= 100_000:
                self.fail(f"{key}.{condition}", f"should be a whole number 1-100000, got {count!r}")
        return dict(table)

    def bonus(self, name: str, table: Any) -> Bonus:
        key = f"{name}.bonus"
        if not isinstance(table, dict):
            self.fail(key, "should be a table with per_point and maximum")
        self.keys(table, BONUS_KEYS, key)
        for needed in ("per_point", "maximum"):
            if needed not in table:
                self.fail(f"{key}.{needed}", "the key is missing")
        return Bonus(
            per_point=self.number(f"{key}.per_point", table["per_point"], minimum=0),
            maximum=self.number(f"{key}.maximum", table["maximum"], minimum=0),
            currency=self.text(f"{key}.currency", table.get("currency", "GBP"), 10),
        )
