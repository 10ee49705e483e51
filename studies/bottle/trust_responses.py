"""The trust study's participant-response CSV (section 2.4.2): its vocabulary and validator.

Participant-response CSV (UTF-8, comma-separated, one header row, one row per prediction
question a participant answered; column order free, extra columns kept out of the analysis):

==================  ========================================================================
column              content
==================  ========================================================================
``participant_id``  non-empty text; a participant belongs to exactly one group
``group``           ``baseline`` (no explanation), ``symbolic``, ``haptic``, ``gep``, ``text``
``trust_rating``    number from 0 to 100: the familiarisation-phase answer to "to what extent
                    do you trust/believe this robot possesses the ability to open a medicine
                    bottle?" (figure 2.13); the same value on every row of one participant
``question``        whole number >= 1: the prediction clip the row answers (clip ``i`` shows the
                    execution up to its ``i``-th action boundary, see ``prediction_questions``)
``chosen_action``   the participant's answer, one of the 8 choices of figure 2.14:
                    ``push pinch pull twist grasp ungrasp move nothing``
``correct_action``  what the robot did next, same vocabulary
==================  ========================================================================

An optional column ``data`` holding ``synthetic`` on every row marks a file of synthetic
participants (``synthetic_participants``); every output of its analysis then says so,
and so does a ``data`` column in each CSV it writes. A file mixing synthetic and other rows is
rejected.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from howwhy.studies.run import atomic

GROUPS = ("baseline", "symbolic", "haptic", "gep", "text")  # figure 2.12E's order
# The answers offered after each prediction clip (figure 2.14), in its order.
CHOICES = ("push", "pinch", "pull", "twist", "grasp", "ungrasp", "move", "nothing")
COLUMNS = (
    "participant_id",
    "group",
    "trust_rating",
    "question",
    "chosen_action",
    "correct_action",
)
DATA_COLUMN, SYNTHETIC = "data", "synthetic"

# Robot action -> the answer of figure 2.14 that names it. unpush / unpinch (releasing the cap)
# have no answer among the 8, so no question is asked at the boundary before them.
CHOICE_OF_ACTION = {
    "approach": "move",
    "move": "move",
    "grasp": "grasp",
    "ungrasp": "ungrasp",
    "push": "push",
    "pinch": "pinch",
    "twist": "twist",
    "pull": "pull",
    "unpush": None,
    "unpinch": None,
}


def prediction_questions(actions: Sequence[str]) -> list[tuple[int, str]]:
    """``(question, correct_action)`` for the clips of one execution (section 2.4.2.1).

    Clip ``i`` (1-based) shows the execution up to the end of its ``i``-th action and asks what
    comes next: the next action's answer, or ``nothing`` after the last action. Boundaries
    followed by an action without an answer (``CHOICE_OF_ACTION``) are skipped.
    """
    unknown = [(i, a) for i, a in enumerate(actions) if a not in CHOICE_OF_ACTION]
    if unknown:
        index, action = unknown[0]
        raise ValueError(f"action {index} {action!r} is not a bottle action")
    questions = []
    for boundary in range(1, len(actions) + 1):
        answer = CHOICE_OF_ACTION[actions[boundary]] if boundary < len(actions) else "nothing"
        if answer is not None:
            questions.append((boundary, answer))
    return questions


class ResponseFormatError(ValueError):
    """A malformed participant-response file; the message names the file, row and column."""


@dataclass(frozen=True)
class Participant:
    """One participant's two trust measures (section 2.4.2.1)."""

    participant_id: str
    group: str
    trust_rating: float
    questions: int
    correct: int

    @property
    def prediction_accuracy(self) -> float:
        return self.correct / self.questions


@dataclass(frozen=True)
class Responses:
    """A validated response file: participants in file order, and whether it is synthetic."""

    participants: tuple[Participant, ...]
    synthetic: bool
    source: str

    def measure(self, name: str, group: str) -> np.ndarray:
        """``trust`` ratings or ``prediction`` accuracies of one group's participants."""
        values = [
            p.trust_rating if name == "trust" else p.prediction_accuracy
            for p in self.participants
            if p.group == group
        ]
        return np.asarray(values, dtype=float)

    @property
    def groups(self) -> tuple[str, ...]:
        present = {p.group for p in self.participants}
        return tuple(g for g in GROUPS if g in present)


def parse_responses(
    text: str, source: str = "<responses>", answers: Mapping[int, str] | None = None
) -> Responses:
    """Validate a participant-response CSV (format in the module docstring).

    ``answers`` (question -> correct answer, from the stimuli's ``prediction/questions.csv``,
    see ``load_answers``) also checks every row's question and ``correct_action`` against the
    stimuli that were shown.

    Every error names ``source``, the data row (1 = first row after the header), its file line
    and the column, for example ``responses.csv: row 4 (line 5), column 'group': unknown group
    'control' (known: baseline, symbolic, haptic, gep, text)``.
    """
    reader = csv.DictReader(io.StringIO(text))
    header = reader.fieldnames
    if not header:
        raise ResponseFormatError(
            f"{source}: no header row (expected columns {', '.join(COLUMNS)})"
        )
    header = [name.strip() for name in header]
    reader.fieldnames = header
    missing = [name for name in COLUMNS if name not in header]
    if missing:
        raise ResponseFormatError(
            f"{source}: line 1: missing column {', '.join(map(repr, missing))} "
            f"(header has {', '.join(map(repr, header))})"
        )
    seen: dict[str, dict[str, Any]] = {}
    synthetic_rows: list[bool] = []
    for row_number, row in enumerate(reader, start=1):
        where = f"{source}: row {row_number} (line {reader.line_num})"
        if None in row or any(row[name] is None for name in COLUMNS):
            raise ResponseFormatError(
                f"{where}: has {len([v for v in row.values() if v is not None])} fields, "
                f"the header has {len(header)}"
            )
        record = _parse_row({k: row[k].strip() for k in COLUMNS}, where)
        synthetic_rows.append((row.get(DATA_COLUMN) or "").strip() == SYNTHETIC)
        if synthetic_rows[-1] != synthetic_rows[0]:
            raise ResponseFormatError(
                f"{where}, column {DATA_COLUMN!r}: row 1 is "
                f"{'' if synthetic_rows[0] else 'not '}synthetic but this row is "
                f"{'' if synthetic_rows[-1] else 'not'}; keep synthetic and real responses apart"
            )
        pid = record["participant_id"]
        entry = seen.setdefault(
            pid, {"group": record["group"], "trust": record["trust_rating"], "answers": {}}
        )
        if record["group"] != entry["group"]:
            raise ResponseFormatError(
                f"{where}, column 'group': participant {pid!r} is in group {entry['group']!r} "
                f"on an earlier row, not {record['group']!r}"
            )
        if record["trust_rating"] != entry["trust"]:
            raise ResponseFormatError(
                f"{where}, column 'trust_rating': participant {pid!r} rated {entry['trust']:g} "
                f"on an earlier row, not {record['trust_rating']:g} (one rating per participant)"
            )
        if record["question"] in entry["answers"]:
            raise ResponseFormatError(
                f"{where}, column 'question': participant {pid!r} answered question "
                f"{record['question']} twice"
            )
        if answers is not None:
            _check_answer(record, answers, where)
        entry["answers"][record["question"]] = record["chosen_action"] == record["correct_action"]
    if not seen:
        raise ResponseFormatError(f"{source}: no response rows after the header")
    participants = tuple(
        Participant(pid, e["group"], e["trust"], len(e["answers"]), sum(e["answers"].values()))
        for pid, e in seen.items()
    )
    return Responses(participants, synthetic_rows[0], source)


def _parse_row(row: dict[str, str], where: str) -> dict[str, Any]:
    def fail(column: str, message: str):
        raise ResponseFormatError(f"{where}, column {column!r}: {message}")

    if not row["participant_id"]:
        fail("participant_id", "empty participant id")
    if row["group"] not in GROUPS:
        fail("group", f"unknown group {row['group']!r} (known: {', '.join(GROUPS)})")
    try:
        rating = float(row["trust_rating"])
    except ValueError:
        fail("trust_rating", f"{row['trust_rating']!r} is not a number")
    if not 0 <= rating <= 100:  # also rejects nan
        fail("trust_rating", f"rating {row['trust_rating']} is outside 0-100")
    try:
        question = int(row["question"])
    except ValueError:
        fail("question", f"{row['question']!r} is not a whole number")
    if question < 1:
        fail("question", f"question {question} must be 1 or more")
    for column in ("chosen_action", "correct_action"):
        if row[column] not in CHOICES:
            fail(column, f"unknown choice {row[column]!r} (the 8 choices: {', '.join(CHOICES)})")
    return {**row, "trust_rating": rating, "question": question}


def _check_answer(record: dict[str, Any], answers: Mapping[int, str], where: str) -> None:
    if record["question"] not in answers:
        raise ResponseFormatError(
            f"{where}, column 'question': the stimuli have no question {record['question']} "
            f"(they have {', '.join(map(str, sorted(answers)))})"
        )
    expected = answers[record["question"]]
    if record["correct_action"] != expected:
        raise ResponseFormatError(
            f"{where}, column 'correct_action': {record['correct_action']!r}, but the robot's "
            f"next action after clip {record['question']} is {expected!r}"
        )


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8-sig")  # spreadsheets often write a BOM
    except FileNotFoundError:
        raise ResponseFormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ResponseFormatError(f"{path}: a directory, not a CSV file") from None
    except OSError as error:
        raise ResponseFormatError(f"{path}: cannot read ({error.strerror})") from None
    except UnicodeDecodeError as error:
        raise ResponseFormatError(f"{path}: not UTF-8 text ({error.reason})") from None


def load_answers(path: str | Path) -> dict[int, str]:
    """Question -> correct answer from the stimuli's ``prediction/questions.csv``."""
    path = Path(path)
    reader = csv.DictReader(io.StringIO(_read(path)))
    if not reader.fieldnames or not {"question", "correct_action"} <= set(reader.fieldnames):
        raise ResponseFormatError(f"{path}: line 1: needs columns 'question' and 'correct_action'")
    answers = {}
    for row_number, row in enumerate(reader, start=1):
        where = f"{path}: row {row_number} (line {reader.line_num})"
        try:
            question = int(row["question"])
        except (TypeError, ValueError):
            raise ResponseFormatError(f"{where}, column 'question': not a whole number") from None
        if row["correct_action"] not in CHOICES:
            raise ResponseFormatError(
                f"{where}, column 'correct_action': unknown choice {row['correct_action']!r}"
            )
        answers[question] = row["correct_action"]
    return answers


def load_responses(path: str | Path, answers: Mapping[int, str] | None = None) -> Responses:
    """Read and validate a participant-response CSV file (see ``parse_responses``)."""
    path = Path(path)
    return parse_responses(_read(path), str(path), answers)


def marked_csv_text(rows: list[dict[str, Any]], synthetic: bool) -> str:
    """Rows as CSV text (``atomic.csv_text``); synthetic rows get a last column ``data``."""
    if synthetic:
        rows = [{**row, DATA_COLUMN: SYNTHETIC} for row in rows]
    return atomic.csv_text(rows)


def responses_csv(rows: Iterable[dict[str, Any]], synthetic: bool) -> str:
    """Rows with the ``COLUMNS`` keys as a response CSV (with the synthetic mark if so)."""
    return marked_csv_text([{k: row[k] for k in COLUMNS} for row in rows], synthetic)
