"""The study database as the files the toolkit's analyses read.

- OpenLock attempts (``openlock_attempt_rows``): one row per participant and finished room, in
  the columns of the `openlock-transfer` study's ``attempts.csv`` (``ablation`` is ``human``,
  ``agent`` the participant ID), so `howwhy openlock analyze` reads either.
- OpenLock action log (``openlock_action_records``): one record per acknowledged action.
- Trust responses (``trust_response_rows``): the participant-response CSV of
  ``studies/bottle/trust_responses.py``.
- Scout games (``scout_game_records``): one JSON record per round, the log format of
  `howwhy scout play` / `scout study` (``ROUND_KEYS``, "source": "human"), which
  `howwhy scout analyze` reads and labels "human".
- Scout bonuses (``scout_bonus_rows``): each finished participant's platform ID, final score
  and bonus under the study file's rule.

Every row also says who the participant is to the study (``PARTICIPANT_KEYS``): their status
(``status.py``), the reason when excluded, the pilot tag, the recruitment platform and its ID
of the participant (Prolific's PROLIFIC_PID, MTurk's workerId, or pid), or a salted hash of it
(``pseudonymiser``). Which participants a table holds is a ``Selection``: by default the
finished ones who are neither pilots nor excluded; never those who declined.

A participant whose log does not replay (``DamagedLog``) is left out of every table; each
function adds them, with the reason, to ``Selection.damaged`` when it is a list, so that the
export can say who was left out and why while everyone else is exported as before.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from howwhy.studies.bottle.trust_responses import COLUMNS
from howwhy.studies.openlock.human import HUMAN
from howwhy.studies.participants import openlock, trust
from howwhy.studies.participants import status as st
from howwhy.studies.participants.database import FILENAME, DamagedLog, Database, SchemaError
from howwhy.studies.participants.recruitment import PLATFORMS

ACTION_LOG_KEYS = ("participant", "seq", "action", "condition", "schema", "room", "attempt", "time")
PARTICIPANT_KEYS = ("status", "exclusion_reason", "pilot", "platform", "platform_id")
BONUS_COLUMNS = ("participant", "platform", "platform_id", "score", "bonus", "currency")
SALT_FILE = "pseudonym.salt"


@dataclass
class Selection:
    """Which participants a table holds, and how their platform IDs are written."""

    include_unfinished: bool = False
    include_excluded: bool = False
    include_pilot: bool = False
    pseudonym: Callable[[str], str] | None = None
    damaged: list | None = None

    def keeps(self, record: dict, finished: bool) -> bool:
        if record["status"] == st.DECLINED:
            return False
        if record["pilot"] and not self.include_pilot:
            return False
        if record["status"] == st.EXCLUDED and not self.include_excluded:
            return False
        return finished or self.include_unfinished

    def columns(self, record: dict, finished: bool) -> dict:
        platform = next(
            (name for name, keys in PLATFORMS.items() if keys[0] in record["platform"]), ""
        )
        identity = record["platform"].get(PLATFORMS[platform][0], "") if platform else ""
        if identity and self.pseudonym is not None:
            identity = self.pseudonym(identity)
        return {
            "status": st.effective(record["status"], finished, False),
            "exclusion_reason": record["reason"],
            "pilot": "true" if record["pilot"] else "false",
            "platform": platform,
            "platform_id": identity,
        }

    def left_out(self, record: dict, error: DamagedLog) -> None:
        if self.damaged is not None:
            self.damaged.append({"participant": record["id"], "reason": str(error)})


def open_database(data: str | Path) -> Database:
    """The database of an existing ``data`` folder (ValueError naming it when there is none,
    or when it is damaged, foreign, of a newer version or cannot be opened)."""
    path = Path(data) / FILENAME
    if not path.is_file():
        raise ValueError(
            f"--data {data}: no {FILENAME} there (is it the folder `howwhy serve` used?)"
        )
    try:
        return Database(data)
    except SchemaError as error:
        raise ValueError(f"--data {data}: {error}") from None


def pseudonymiser(data: str | Path) -> Callable[[str], str]:
    """Platform IDs as salted hashes (HMAC-SHA256, 16 hex digits): the same ID gives the same
    pseudonym in every export of this data folder (the salt is kept in DATA/pseudonym.salt,
    readable by its owner only), and nobody without the salt can go back."""
    path = Path(data) / SALT_FILE
    if not path.exists():
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(descriptor, "w") as handle:
            handle.write(secrets.token_hex(32) + "\n")
    salt = path.read_text().strip().encode()
    return lambda identity: hmac.new(salt, identity.encode(), hashlib.sha256).hexdigest()[:16]


def participant_logs(database: Database, study: str, selection: Selection) -> Iterator[tuple]:
    """(record, events) of every participant of ``study`` who did not decline, read in one
    snapshot; those whose events do not decode go to ``selection.damaged``."""
    with database.snapshot():
        records = [p for p in database.participants(study) if p["status"] != st.DECLINED]
        logs = {}
        for record in records:
            try:
                logs[record["id"]] = database.events(record["id"])
            except DamagedLog as error:
                logs[record["id"]] = error
    for record in records:
        if isinstance(logs[record["id"]], DamagedLog):
            selection.left_out(record, logs[record["id"]])
            continue
        yield record, logs[record["id"]]


def _replayed(database: Database, selection: Selection):
    for participant, events in participant_logs(database, openlock.STUDY, selection):
        try:
            session, records = openlock.replay(participant, events)
        except DamagedLog as error:
            selection.left_out(participant, error)
            continue
        yield participant, session, records


def openlock_attempt_rows(
    database: Database, include_unfinished: bool = False, selection: Selection | None = None
) -> list[dict]:
    """Attempts per finished room of each participant who finished every room (with
    ``include_unfinished``, the finished rooms of the others too)."""
    selection = selection or Selection(include_unfinished=include_unfinished)
    rows = []
    for participant, session, _ in _replayed(database, selection):
        if not selection.keeps(participant, session.finished):
            continue
        who = selection.columns(participant, session.finished)
        for index, result in enumerate(session.results):
            rows.append(
                {
                    "study_seed": "",
                    "variant": HUMAN,
                    "ablation": HUMAN,
                    "top_down": "",
                    "condition": participant["condition"],
                    "agent": participant["id"],
                    "room_index": index + 1,
                    **result,
                    **who,
                }
            )
    return rows


def openlock_action_records(database: Database, selection: Selection | None = None) -> list[dict]:
    """Every acknowledged action, in order per participant, with its room and attempt."""
    selection = selection or Selection(include_unfinished=True)
    out = []
    for participant, session, records in _replayed(database, selection):
        if not selection.keeps(participant, session.finished):
            continue
        who = selection.columns(participant, session.finished)
        for record in records:
            out.append(
                {
                    "participant": participant["id"],
                    "seq": record["seq"],
                    "action": record["action"],
                    "condition": participant["condition"],
                    "schema": record["schema"],
                    "room": record["room"],
                    "attempt": record["attempt"],
                    "time": record["time"],
                    **who,
                }
            )
    return out


def trust_response_rows(
    database: Database, include_excluded: bool = False, selection: Selection | None = None
):
    """The trust survey's responses CSV rows and its columns: finished participants, one row
    per answered question; those excluded (the failed recognition check, or by the
    experimenter) only with ``include_excluded``, then marked in an ``excluded`` column."""
    selection = selection or Selection(include_excluded=include_excluded)
    selection.include_unfinished = False  # an unfinished survey has no complete answers
    rows = []
    for record, events in participant_logs(database, trust.STUDY, selection):
        try:
            progress = trust.replay(record, events)
        except DamagedLog as error:
            selection.left_out(record, error)
            continue
        excluded = progress.excluded or record["status"] == st.EXCLUDED
        if excluded and record["status"] != st.EXCLUDED:  # a database from before statuses
            record = dict(record, status=st.EXCLUDED)
        if not selection.keeps(record, progress.finished):
            continue
        correct = {q["question"]: q["correct_action"] for q in progress.questions}
        who = selection.columns(record, progress.finished)
        for question, chosen in sorted(progress.answers.items()):
            row = {
                "participant_id": record["id"],
                "group": progress.plan["group"],
                "trust_rating": progress.rating,
                "question": question,
                "chosen_action": chosen,
                "correct_action": correct[question],
            }
            if selection.include_excluded:
                row["excluded"] = "true" if excluded else "false"
            rows.append(row | who)
    columns = (*COLUMNS, "excluded") if selection.include_excluded else COLUMNS
    return rows, (*columns, *PARTICIPANT_KEYS)


def _games(database: Database, selection: Selection):
    from howwhy.studies.participants.scout import STUDY, rebuild  # 0.3 s; only scout exports

    for record, events in participant_logs(database, STUDY, selection):
        try:
            player = rebuild(record, events)
        except DamagedLog as error:
            selection.left_out(record, error)
            continue
        yield record, player


def scout_game_records(
    database: Database, include_unfinished: bool = False, selection: Selection | None = None
) -> list[dict]:
    """Every round of every participant's game, rebuilt by replaying its logged rounds through
    algorithm 1, in the JSON Lines records `howwhy scout analyze` reads (``ROUND_KEYS``,
    "source": "human", plus "time", ``PARTICIPANT_KEYS`` and, on a game's last round,
    "survey"): participants who finished the game and the survey, or with
    ``include_unfinished`` everyone's acknowledged rounds."""
    selection = selection or Selection(include_unfinished=include_unfinished)
    out = []
    for record, player in _games(database, selection):
        if selection.keeps(record, player.finished):
            who = selection.columns(record, player.finished)
            out.extend(round_record | who for round_record in player.records())
    return out


def scout_bonus_rows(database: Database, bonus, selection: Selection | None = None) -> list[dict]:
    """Each finished participant's final score (theta* . fluents, the Score panel) and bonus
    under the study file's ``bonus`` rule (``study_file.Bonus``), with their platform ID."""
    selection = selection or Selection()
    rows = []
    for record, player in _games(database, selection):
        if not selection.keeps(record, player.finished):
            continue
        who = selection.columns(record, player.finished)
        score = float(player.game.state.score(record["plan"]["theta_star"]))
        rows.append(
            {
                "participant": record["id"],
                "platform": who["platform"],
                "platform_id": who["platform_id"],
                "score": score,
                "bonus": bonus.of(score),
                "currency": bonus.currency,
            }
        )
    return rows
