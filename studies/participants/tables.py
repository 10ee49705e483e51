"""The study database's named tables, each with a codebook: what `participants export --table
NAME` writes and `GET /api/admin/export?study=...&table=NAME` serves.

- ``events`` (every study): one long-format row per logged event, with its name, the server's
  and the browser's times, response times, and who the participant is to the study;
- ``participants`` (every study): one row per participant with their status;
- ``attempts`` (openlock): attempts per finished room, `openlock analyze`'s input;
- ``actions`` (openlock, JSON Lines): the action log;
- ``games`` (scout, JSON Lines): the round log `scout analyze` reads;
- ``rounds`` (scout): the rounds flat, one row per round and scout;
- ``responses`` (trust): the responses CSV `bottle analyze` reads;
- ``bonus`` (scout): each finished participant's platform ID, score and bonus.

A codebook lists every column with its type, unit and meaning (``codebook``), as JSON and as
Markdown. CSV cells carry full precision (``atomic.csv_text`` writes ``repr`` floats).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime

from howwhy.sims.openlock.names import action_name
from howwhy.sims.scout.names import FLUENTS
from howwhy.studies.openlock.human import ATTEMPT_COLUMNS
from howwhy.studies.participants import export, openlock, trust
from howwhy.studies.participants import status as st
from howwhy.studies.participants.database import DamagedLog, Database, seconds_between

STUDIES = ("openlock", "scout", "trust")
_WHO = (
    ("status", "string", "", "the participant's status: " + ", ".join(st.STATUSES)),
    ("exclusion_reason", "string", "", "why the participant was excluded (empty otherwise)"),
    ("pilot", "boolean", "", "true for a pilot participant (left out unless --include-pilot)"),
    ("platform", "string", "", "recruitment platform: prolific, mturk, generic or empty"),
    ("platform_id", "string", "", "the platform's ID of the participant (PROLIFIC_PID, workerId "
     "or pid), or its salted hash with --pseudonymise"),
)  # fmt: skip


@dataclass(frozen=True)
class Table:
    name: str
    studies: tuple[str, ...]
    format: str  # "csv" or "jsonl"
    columns: tuple[tuple[str, str, str, str], ...]  # (name, type, unit, meaning)
    build: Callable[[Database, str, export.Selection], list[dict]]
    about: str

    @property
    def column_names(self) -> tuple[str, ...]:
        return tuple(c[0] for c in self.columns)


def codebook(table: Table) -> dict:
    """The table's codebook: every column with its type, unit and meaning."""
    return {
        "table": table.name,
        "about": table.about,
        "format": table.format,
        "studies": list(table.studies),
        "columns": [
            {"name": n, "type": t, "unit": u, "meaning": m} for n, t, u, m in table.columns
        ],
    }


def codebook_markdown(table: Table) -> str:
    lines = [f"# Codebook: {table.name}", "", table.about, "", f"Format: {table.format}; "
             f"studies: {', '.join(table.studies)}.", "", "| column | type | unit | meaning |",
             "|---|---|---|---|"]  # fmt: skip
    for name, kind, unit, meaning in table.columns:
        lines.append(f"| {name} | {kind} | {unit or '-'} | {meaning.replace('|', '/')} |")
    return "\n".join(lines) + "\n"


# ---- events and participants (every study)


def _client_iso(milliseconds) -> str:
    if not isinstance(milliseconds, int | float):
        return ""
    return datetime.fromtimestamp(milliseconds / 1000, UTC).isoformat(timespec="milliseconds")


def _event_names(study: str, record: dict, events: list[dict]) -> tuple[list[dict], bool]:
    """Per event: its readable name and where in the study it happened; and whether the
    participant finished (OpenLock's come from one replay)."""
    if study == "openlock":
        try:
            session, replayed = openlock.replay(record, events)
            by_seq, finished = {r["seq"]: r for r in replayed}, session.finished
        except DamagedLog:
            by_seq, finished = {}, False
        out = []
        for event in events:
            where = by_seq.get(event["seq"], {})
            out.append(
                {
                    "name": action_name(event["payload"]["action"]) if where else event["kind"],
                    "room": where.get("room", ""),
                    "attempt": where.get("attempt", ""),
                    "round": "",
                }
            )
        return out, finished
    out = []
    for event in events:
        payload = event["payload"]
        name = event["kind"]
        if study == "trust" and event["kind"] == "answer":
            name = f"answer {payload.get('question')}: {payload.get('chosen_action')}"
        elif study == "trust" and event["kind"] == "trust":
            name = f"trust rating {payload.get('rating')}"
        elif study == "scout" and event["kind"] == "round":
            name = f"round {payload.get('round')}"
        out.append(
            {"name": name, "room": "", "attempt": "",
             "round": payload.get("round", "") if event["kind"] == "round" else ""}
        )  # fmt: skip
    return out, _finished(study, record, events)


def event_rows(
    database: Database, study: str, selection: export.Selection, participant: str | None = None
) -> list[dict]:
    """The events table of ``study`` (of one ``participant`` when given): every logged event
    of every participant the selection keeps, finished or not."""
    selection.include_unfinished = True
    rows = []
    for record, events in export.participant_logs(database, study, selection):
        if participant is not None and record["id"] != participant:
            continue
        names, finished = _event_names(study, record, events)
        if not selection.keeps(record, finished):
            continue
        who = selection.columns(record, finished)
        previous = None
        for event, where in zip(events, names, strict=True):
            client = event.get("client") or {}
            shown, sent = client.get("shown"), client.get("time")
            rt = (
                sent - shown
                if isinstance(sent, int | float) and isinstance(shown, int | float)
                else ""
            )
            gap = 1000 * seconds_between(event["time"], previous) if previous else ""
            rows.append(
                {
                    "study": study,
                    "participant": record["id"],
                    "condition": record["condition"],
                    "seq": event["seq"],
                    "kind": event["kind"],
                    **where,
                    "detail": json.dumps(event["payload"], separators=(",", ":")),
                    "server_time": event["time"],
                    "client_time": _client_iso(sent),
                    "shown_time": _client_iso(shown),
                    "rt_ms": rt,
                    "ms_since_previous": gap,
                    **who,
                }
            )
            previous = event["time"]
    return rows


def _finished(study: str, record: dict, events: list[dict]) -> bool:
    try:
        if study == "openlock":
            return openlock.replay(record, events)[0].finished
        if study == "scout":
            return any(e["kind"] == "survey" for e in events)
        return trust.replay(record, events).finished
    except DamagedLog:
        return False


def participant_rows(database: Database, study: str, selection: export.Selection) -> list[dict]:
    rows = []
    for record in database.participants(study):
        if record["pilot"] and not selection.include_pilot:
            continue
        try:
            events = database.events(record["id"])
            damage = None
        except DamagedLog as error:
            events, damage = [], str(error)
        finished = _finished(study, record, events) if damage is None else False
        who = selection.columns(record, finished)
        if damage is not None:
            who["status"] = st.DAMAGED
        rows.append(
            {
                "study": study,
                "participant": record["id"],
                "condition": record["condition"],
                "created": record["created"],
                "last_seen": record["last_seen"],
                "events": len(events),
                "damage": damage or "",
                **who,
            }
        )
    return rows


# ---- the study tables


def _scout_rounds(database: Database, study: str, selection: export.Selection) -> list[dict]:
    rows = []
    for record in export.scout_game_records(database, selection=selection):
        base = {
            "participant": record["participant"],
            "group": record["group"],
            "question": record["question"],
            "round": record["round"],
            "satisfaction": record["satisfaction"],
            "common_mind": record["common_mind"],
            "score": record["score"],
            "done": record["done"],
            "time": record["time"],
        }
        vectors = {"theta_star": "theta_star", "theta_bar": "theta_bar", "fluent": "fluents"}
        for name, key in vectors.items():
            values = record[key]
            base |= {
                f"{name}_{fluent}": value for fluent, value in zip(FLUENTS, values, strict=True)
            }
        answer = record["answer"] or {}
        value = answer.get("value") or [""] * len(FLUENTS)
        base |= {f"answer_{fluent}": v for fluent, v in zip(FLUENTS, value, strict=True)}
        proposals = record["proposal"] or []
        for scout, executed in enumerate(record["executed"]):
            rows.append(
                base
                | {
                    "scout": scout,
                    "proposal": proposals[scout] if scout < len(proposals) else "",
                    "explanation": (record["explanation"] or [""] * (scout + 1))[scout] or "",
                    "accepted": (record["feedback"] or [""] * (scout + 1))[scout],
                    "executed": executed,
                    "answer_behavior": (answer.get("behavior") or [""] * (scout + 1))[scout],
                }
                | {k: record[k] for k in export.PARTICIPANT_KEYS}
            )
    return rows


def _attempts(database, study, selection):
    return export.openlock_attempt_rows(database, selection=selection)


def _actions(database, study, selection):
    selection.include_unfinished = True  # the log holds every acknowledged action
    return export.openlock_action_records(database, selection)


def _games(database, study, selection):
    return export.scout_game_records(database, selection=selection)


def _responses(database, study, selection):
    return export.trust_response_rows(database, selection=selection)[0]


_ATTEMPT_MEANINGS = {
    "study_seed": ("string", "", "empty for people (the model's study seed otherwise)"),
    "variant": ("string", "", "'human' for people"),
    "ablation": ("string", "", "'human' for people"),
    "top_down": ("string", "", "empty for people"),
    "condition": ("string", "", "the protocol condition (CC4, CE4, CC3-CC4, ...)"),
    "agent": ("string", "", "the participant ID"),
    "room_index": ("integer", "", "1-based position of the room in the participant's sequence"),
    "schema": ("string", "", "the room's causal schema (CC3, CE3, CC4, CE4)"),
    "room": ("integer", "", "the room's number (1-11)"),
    "attempts": ("integer", "attempts", "attempts used in the room (of 30)"),
    "solutions_found": ("integer", "solutions", "solutions found in the room"),
    "num_solutions": ("integer", "solutions", "solutions the room has"),
}
WHERE_COLUMNS = (
    ("name", "string", "", "what happened, readable (OpenLock: 'push UPPER', 'push door')"),
    ("room", "integer", "", "OpenLock: the room of the action (empty otherwise)"),
    ("attempt", "integer", "", "OpenLock: the 1-based attempt of the action (empty otherwise)"),
    ("round", "integer", "", "scout: the round (empty otherwise)"),
)
TABLES = {
    t.name: t
    for t in (
        Table(
            "events",
            STUDIES,
            "csv",
            (
                ("study", "string", "", "openlock, scout or trust"),
                ("participant", "string", "", "the participant ID"),
                ("condition", "string", "", "the condition, cell or group assigned"),
                ("seq", "integer", "", "the event's number in the participant's log, from 0"),
                (
                    "kind",
                    "string",
                    "",
                    "action, round, familiarisation, survey, trust, answer, check",
                ),
                *WHERE_COLUMNS,
                ("detail", "JSON", "", "the event as logged (what the participant sent)"),
                ("server_time", "ISO-8601 time", "UTC", "when the server committed the event"),
                (
                    "client_time",
                    "ISO-8601 time",
                    "UTC",
                    "the browser's clock when it sent the event",
                ),
                (
                    "shown_time",
                    "ISO-8601 time",
                    "UTC",
                    "the browser's clock when the screen was shown",
                ),
                (
                    "rt_ms",
                    "number",
                    "ms",
                    "response time: client_time - shown_time (browser clock)",
                ),
                ("ms_since_previous", "number", "ms", "server time since the previous event"),
                *_WHO,
            ),
            event_rows,
            "One row per logged event, in order per participant.",
        ),  # fmt: skip
        Table(
            "participants",
            STUDIES,
            "csv",
            (
                ("study", "string", "", "openlock, scout or trust"),
                ("participant", "string", "", "the participant ID"),
                ("condition", "string", "", "the condition, cell or group (empty if declined)"),
                ("created", "ISO-8601 time", "UTC", "when the participant arrived"),
                ("last_seen", "ISO-8601 time", "UTC", "their last event (or arrival)"),
                ("events", "integer", "events", "how many events they logged"),
                ("damage", "string", "", "why their log does not replay (empty when it does)"),
                *_WHO,
            ),
            participant_rows,
            "One row per participant, declined and excluded included.",
        ),  # fmt: skip
        Table(
            "attempts",
            ("openlock",),
            "csv",
            (*((c, *_ATTEMPT_MEANINGS[c]) for c in ATTEMPT_COLUMNS), *_WHO),
            _attempts,
            "Attempts per finished room, the columns of `howwhy openlock study`'s "
            "attempts.csv (what `howwhy openlock analyze` reads).",
        ),  # fmt: skip
        Table(
            "actions",
            ("openlock",),
            "jsonl",
            (
                ("participant", "string", "", "the participant ID"),
                ("seq", "integer", "", "the action's number, from 0"),
                ("action", "integer", "", "0-6 push lever, 7-13 pull lever, 14 push door"),
                ("condition", "string", "", "the protocol condition"),
                ("schema", "string", "", "the room's causal schema"),
                ("room", "integer", "", "the room's number"),
                ("attempt", "integer", "", "the 1-based attempt of the action"),
                ("time", "ISO-8601 time", "UTC", "when the server committed it"),
                *_WHO,
            ),
            _actions,
            "The action log, one JSON line per acknowledged action.",
        ),  # fmt: skip
        Table(
            "games",
            ("scout",),
            "jsonl",
            (
                ("participant", "string", "", "the participant ID"),
                ("group", "string", "", "explanation format: proposal, explanation, ritualized"),
                ("question", "string", "", "value or behavior"),
                ("round", "integer", "", "the round, from 1"),
                (
                    "theta_star",
                    "list of 4 numbers",
                    "share",
                    "the commander's value function (time, devices, explored, resources)",
                ),
                ("theta_bar_before", "list of 4 numbers", "share", "the scouts' belief before"),
                (
                    "theta_bar",
                    "list of 4 numbers",
                    "share",
                    "the scouts' belief after the feedback",
                ),
                ("proposal", "list of strings", "", "each scout's proposed sub-goal (null: none)"),
                (
                    "explanation",
                    "list of strings",
                    "",
                    "the explanation per scout (null: format without)",
                ),
                ("attributes", "JSON", "", "the fluents each explanation names"),
                ("common_mind", "number", "", "the explainer HMM's common-mind share"),
                ("feedback", "list of 0/1", "", "accept (1) or reject (0) per scout"),
                ("satisfaction", "integer", "1-5", "explanation-satisfaction rating (if asked)"),
                ("executed", "list of strings", "", "the sub-goal each scout executed"),
                ("answer", "JSON", "", "{value: 4 shares} or {behavior: 3 sub-goals} or null"),
                ("fluents", "list of 4 numbers", "share", "each fluent's progress after the round"),
                ("score", "number", "points", "theta* . fluents after the round"),
                ("done", "boolean", "", "whether the game ended with this round"),
                ("synthetic", "boolean", "", "false for people"),
                ("source", "string", "", "'human'"),
                ("time", "ISO-8601 time", "UTC", "when the round was committed"),
                ("survey", "JSON", "1-7", "on a game's last round: the end-of-game Likert answers"),
                *_WHO,
            ),
            _games,
            "The scout round log, one JSON line per round.",
        ),  # fmt: skip
        Table(
            "rounds",
            ("scout",),
            "csv",
            (
                ("participant", "string", "", "the participant ID"),
                ("group", "string", "", "explanation format: proposal, explanation, ritualized"),
                ("question", "string", "", "value or behavior"),
                ("round", "integer", "", "the round, from 1"),
                ("satisfaction", "integer", "1-5", "explanation-satisfaction rating (if asked)"),
                ("common_mind", "number", "", "the explainer HMM's common-mind share of the round"),
                ("score", "number", "points", "theta* . fluents after the round (the Score panel)"),
                ("done", "boolean", "", "whether the game ended with this round"),
                ("time", "ISO-8601 time", "UTC", "when the round was committed"),
                *(
                    (f"{name}_{f}", "number", unit, f"{meaning} ({f})")
                    for name, unit, meaning in (
                        ("theta_star", "share", "the commander's value function"),
                        ("theta_bar", "share", "the scouts' belief after the round"),
                        ("fluent", "share", "the fluent's progress after the round"),
                        ("answer", "share", "the commander's estimate of the scouts' values"),
                    )
                    for f in FLUENTS
                ),
                ("scout", "integer", "", "which scout (0-2)"),
                ("proposal", "string", "", "the scout's proposed sub-goal"),
                (
                    "explanation",
                    "string",
                    "",
                    "the explanation shown with it (formats that explain)",
                ),
                ("accepted", "integer", "", "1 accepted, 0 rejected (empty: nothing proposed)"),
                ("executed", "string", "", "the sub-goal the scout executed"),
                ("answer_behavior", "string", "", "the commander's predicted next sub-goal"),
                *_WHO,
            ),
            _scout_rounds,
            "The scout rounds flat: one row per round and scout.",
        ),  # fmt: skip
        Table(
            "responses",
            ("trust",),
            "csv",
            (
                ("participant_id", "string", "", "the participant ID"),
                ("group", "string", "", "the explanation group (figure 2.12)"),
                ("trust_rating", "integer", "0-100", "the trust rating of figure 2.13"),
                ("question", "integer", "", "the prediction question's number"),
                ("chosen_action", "string", "", "the action the participant predicted"),
                ("correct_action", "string", "", "the action the robot took"),
                ("excluded", "boolean", "", "with --include-excluded only: whether excluded"),
                *_WHO,
            ),
            _responses,
            "The trust survey's responses, what `howwhy bottle analyze` reads.",
        ),  # fmt: skip
        Table(
            "bonus",
            ("scout",),
            "csv",
            (
                ("participant", "string", "", "the participant ID"),
                ("platform", "string", "", "recruitment platform"),
                ("platform_id", "string", "", "the platform's ID (to pay the bonus to)"),
                ("score", "number", "points", "final score, theta* . fluents"),
                (
                    "bonus",
                    "number",
                    "currency",
                    "the study file's per_point x score, within 0-maximum",
                ),
                ("currency", "string", "", "the bonus's currency"),
            ),
            None,
            "Each finished participant's bonus under the study file's rule.",
        ),  # fmt: skip
    )
}
# today's `--format` choices, as tables
FORMAT_TABLES = {("openlock", "csv"): "attempts", ("openlock", "jsonl"): "actions",
                 ("scout", "jsonl"): "games", ("trust", "csv"): "responses"}  # fmt: skip


def table_for(study: str, name: str) -> Table:
    """The table ``name`` of ``study`` (ValueError naming the choices)."""
    table = TABLES.get(name)
    if table is None or study not in table.studies:
        choices = [t.name for t in TABLES.values() if study in t.studies]
        raise ValueError(f"table {name!r}: {study} has the tables {', '.join(choices)}")
    return table
