"""Who takes part in a study: arrival from a recruitment link, return, decline, assignment to a
condition, abandonment, exclusion, and the admin summary's counts. One instance per study; the
study (OpenLock, scout, trust) keeps what is particular to it (its plan, its replay, what
finishing means) and hands this the rest.

Balance (``choose``) counts only participants who hold a place (``status.COUNTED``: active or
finished, not pilots) plus those being created; with targets from the study file a condition
that has reached its target takes no one, and when all have, the study is full (409).
A participant with no event for ``abandon_after_minutes`` who has not finished is marked
``abandoned`` (looked for whenever someone new arrives, and in the summary) and frees their
place; one who comes back (any request of theirs) is active again and holds a place again.
"""

from __future__ import annotations

import random
import secrets
import sqlite3
import time
from collections import Counter
from collections.abc import Callable
from typing import Annotated

from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, StrictFloat, StrictInt, StrictStr

from howwhy.studies.participants import status as st
from howwhy.studies.participants.database import DamagedLog, Database, GroupCommit, utc_stamp
from howwhy.studies.participants.errors import ApiError
from howwhy.studies.participants.recruitment import (
    PILOT_PARAMETER,
    Recruitment,
    RecruitmentError,
    identify,
)
from howwhy.studies.participants.study_file import ServerSettings, StudySettings

Short = Annotated[StrictStr, Field(max_length=256)]


class ArrivalBody(BaseModel):
    """``{"parameters": {name: value}}``: the study link's URL parameters (the page sends
    them all; the platforms' IDs and ``pilot`` are read, the rest ignored). ``{}`` is fine."""

    model_config = ConfigDict(extra="forbid")
    parameters: Annotated[dict[Short, Short], Field(max_length=32)] = {}


# milliseconds since the epoch, as the browser's Date.now() gives them
Milliseconds = (
    Annotated[StrictInt, Field(ge=0, le=10**14)]
    | Annotated[StrictFloat, Field(ge=0, le=1e14, allow_inf_nan=False)]
)


class ClientClock(BaseModel):
    """``{"time", "shown"}``: the browser's clock (ms since the epoch) when it sent an event
    and when the screen it answers was shown; stored with the event for response times."""

    model_config = ConfigDict(extra="forbid")
    time: Milliseconds
    shown: Milliseconds | None = None

    def stored(self) -> dict:
        return self.model_dump(exclude_none=True)


class ExclusionBody(BaseModel):
    model_config = ConfigDict(extra="forbid")
    reason: StrictStr = Field(min_length=1, max_length=500)


class Enrolment:
    """One study's participants as people: who they are, where they stand, where they go."""

    def __init__(
        self,
        database: Database,
        writer: GroupCommit,
        study: str,
        cells: tuple[str, ...],
        settings: StudySettings,
        server: ServerSettings,
        seed: int | None = None,
    ):
        self.database = database
        self.writer = writer
        self.study = study
        self.cells = cells
        self.settings = settings
        self.server = server
        self.random = random.Random(seed)
        self.pending: Counter = Counter()  # condition -> creations not yet committed
        known = {row[0] for row in database.read(
            "SELECT DISTINCT condition FROM participants WHERE study = ? AND status != ?",
            (study, st.DECLINED),
        )}  # fmt: skip
        # participants of conditions this howwhy does not know are damaged: not counted
        self.unknown_conditions = sorted(known - set(cells))

    # ---- arrival

    def arrival(self, parameters: dict[str, str]) -> tuple[Recruitment | None, bool]:
        """The recruitment platform a link names and whether the participant is a pilot
        (422 for IDs no platform issues; 403 for a pilot link the study file does not allow)."""
        try:
            recruitment = identify(parameters)
        except RecruitmentError as error:
            raise ApiError(422, str(error)) from None
        pilot = self.server.pilot
        if parameters.get(PILOT_PARAMETER) not in (None, "0"):
            if not self.server.allow_pilot_links:
                raise ApiError(403, "pilot links are not enabled for this study")
            pilot = True
        return recruitment, pilot

    async def returning(self, recruitment: Recruitment | None) -> dict | None:
        """The participant these platform IDs already name (made active again if they had
        been marked abandoned), or None."""
        if recruitment is None:
            return None
        record = self.database.participant_by_platform(self.study, recruitment.key)
        if record is not None:
            await self.came_back(record)
        return record

    async def came_back(self, record: dict) -> None:
        if record["status"] == st.ABANDONED:
            await self.writer.write([Database.status_row(record["id"], st.ACTIVE)])
            record["status"] = st.ACTIVE

    async def touch(self, participant: str) -> dict:
        """A request of ``participant``: their record (404 if unknown), back from abandoned."""
        record = self.database.participant(participant, self.study)
        if record is None:
            raise ApiError(404, "unknown participant")
        await self.came_back(record)
        return record

    def refuse_if_ended(self, record: dict) -> None:
        """409 for a participant who declined or was excluded: nothing more is recorded."""
        if record["status"] == st.DECLINED:
            raise ApiError(409, "declined: this participant did not agree to take part")
        if record["status"] == st.EXCLUDED:
            raise ApiError(409, f"excluded: {record['reason']}")

    # ---- assignment

    def counted(self) -> list[dict]:
        """The participants who hold a place in the balance (active or finished, no pilots)."""
        return [
            p
            for p in self.database.participants(self.study)
            if p["status"] == st.ACTIVE and not p["pilot"] and p["condition"] in self.cells
        ]

    def counts(self, counted: list[dict] | None = None) -> dict[str, int]:
        counted = self.counted() if counted is None else counted
        tally = Counter(p["condition"] for p in counted) + self.pending
        return {cell: tally.get(cell, 0) for cell in self.open_cells()}

    def open_cells(self) -> tuple[str, ...]:
        targets = self.settings.targets
        return self.cells if targets is None else tuple(c for c in self.cells if c in targets)

    def choose(self, counts: dict[str, int]) -> str:
        """The least-filled condition below its target (ties at random); 409 when full."""
        targets = self.settings.targets or {}
        room = {c: n for c, n in counts.items() if c not in targets or n < targets[c]}
        if not room:
            raise ApiError(409, "the study is full: every condition has its participants")
        fewest = min(room.values())
        return self.random.choice([c for c in room if room[c] == fewest])

    async def enrol(
        self,
        condition: str,
        plan: dict,
        recruitment: Recruitment | None,
        pilot: bool,
        status: str = st.ACTIVE,
    ) -> tuple[str, bool]:
        """Write a new participant (their place counted while the write is in flight); the
        ID and False, or, when the same platform IDs arrived at the same moment, the other
        request's participant and True."""
        participant = secrets.token_urlsafe(16)
        row = Database.participant_row(
            participant, self.study, condition, plan, status=status, pilot=pilot,
            platform=recruitment.ids if recruitment else None,
            platform_key=recruitment.key if recruitment else None,
        )  # fmt: skip
        self.pending[condition] += 1
        try:
            await self.writer.write([row])
        except sqlite3.IntegrityError:
            existing = await self.returning(recruitment)
            if existing is None:
                raise
            return existing["id"], True
        finally:
            self.pending[condition] -= 1
        return participant, False

    async def decline(self, recruitment: Recruitment | None, pilot: bool) -> tuple[str, dict]:
        """Record "I do not agree": a participant with no condition, status declined (a
        returning platform participant keeps the record they have)."""
        existing = await self.returning(recruitment)
        if existing is not None:
            return existing["id"], existing
        participant, _ = await self.enrol("", {}, recruitment, pilot, status=st.DECLINED)
        return participant, self.database.participant(participant, self.study)

    async def sweep_abandoned(self, finished: Callable[[dict], bool]) -> int:
        """Mark abandoned every active participant unseen for the study file's timeout who
        has not ``finished``; how many were marked."""
        minutes = self.server.abandon_after_minutes
        if minutes is None:
            return 0
        cutoff = utc_stamp(time.time() - 60 * minutes)
        stale = self.database.read(
            "SELECT id FROM participants WHERE study = ? AND status = ? AND last_seen < ?",
            (self.study, st.ACTIVE, cutoff),
        )
        marked = []
        for (participant,) in stale:
            record = self.database.participant(participant, self.study)
            try:
                done = finished(record)
            except DamagedLog:
                continue  # reported as damaged, not abandoned
            if not done:
                marked.append(Database.status_row(participant, st.ABANDONED))
        if marked:
            await self.writer.write(marked)
        return len(marked)

    # ---- reporting

    def summary(self, outcome: Callable[[dict], tuple[bool, str | None]], label: str) -> dict:
        """Counts per status, in all and per condition (``label``: "conditions" or "groups"),
        from each participant's ``outcome`` (finished, damage reason or None); the damaged
        listed with their reasons. ``participants`` counts everyone but pilots and decliners;
        ``in_progress`` is the active count under its earlier name."""
        keys = (*st.SUMMARY_COUNTS, "participants", "in_progress")
        per_cell = {c: dict.fromkeys(keys, 0) for c in self.cells}
        totals = dict.fromkeys(keys, 0)
        damaged = []
        for record in self.database.participants(self.study):
            try:
                finished, damage = outcome(record)
            except DamagedLog as error:
                finished, damage = False, str(error)
            if record["condition"] not in self.cells and record["status"] != st.DECLINED:
                damage = damage or f"unknown condition {record['condition']!r}"
            state = st.effective(record["status"], finished, damage is not None)
            if damage is not None:
                damaged.append({"participant": record["id"], "reason": damage})
            key = st.PILOT if record["pilot"] and state != st.DAMAGED else state
            entries = [totals] + (
                [per_cell[record["condition"]]] if record["condition"] in per_cell else []
            )
            for entry in entries:
                entry[key] += 1
                if key not in (st.PILOT, st.DECLINED):
                    entry["participants"] += 1
                if key == st.ACTIVE:
                    entry["in_progress"] += 1
        return {**totals, label: per_cell, "damaged_participants": damaged}


def shown_choices(question: dict, order: list | None) -> dict:
    """A multiple-choice question (``{"question", "choices"}``) as one participant sees it: its
    choices in their recorded order ("order"; a plan from before orders were drawn, or an order
    that does not fit the choices, keeps the written one)."""
    if not isinstance(order, list) or sorted(order) != sorted(question["choices"]):
        order = list(question["choices"])
    return {
        "question": question["question"],
        "choices": {key: question["choices"][key] for key in order},
        "order": order,
    }


def ended_reply(settings: StudySettings, participant: str, record: dict) -> dict:
    """The answer for a participant whose session is over without the study (declined, or
    excluded): the status, the reason, and where the platform wants decliners to go."""
    declined = record["status"] == st.DECLINED
    return {
        "participant": participant,
        "status": record["status"],
        "exclusion_reason": record["reason"],
        "resumed": True,
        "completion": settings.completion(declined=True) if declined else None,
    }


def ended(record: dict, statuses=(st.DECLINED, st.EXCLUDED)) -> bool:
    return record["status"] in statuses


def study_texts(settings: StudySettings) -> dict:
    """``GET /api/<study>/study``: the study file's title, consent and debrief (HTML rendered
    from its Markdown, raw HTML escaped; null: the page's own text)."""
    return {
        "title": settings.title,
        "consent_html": settings.consent_html,
        "debrief_html": settings.debrief_html,
    }


def add_arrival_routes(api, base: str, study, created: Callable, ended_statuses: tuple) -> None:
    """The routes every study shares, on ``api`` under ``base``: ``POST .../participants``
    (arrive, or return with the same platform IDs: 201 new, 200 resumed; the body of
    ``await created(participant, resumed)``, or the ended reply for a participant whose
    status is in ``ended_statuses``), ``POST .../participants/decline`` and ``GET .../study``
    (the study file's texts). ``study`` has ``create``, ``database``, ``enrolment`` and
    ``settings``."""

    @api.post(f"{base}/participants", status_code=201)
    async def create_participant(body: ArrivalBody | None = None) -> JSONResponse:
        participant, resumed = await study.create((body or ArrivalBody()).parameters)
        record = study.database.participant(participant, study.enrolment.study)
        if ended(record, ended_statuses):  # came back after declining (or being excluded)
            return JSONResponse(ended_reply(study.settings, participant, record))
        reply = await created(participant, resumed)
        return JSONResponse(reply, status_code=200 if resumed else 201)

    @api.post(f"{base}/participants/decline", status_code=201)
    async def decline(body: ArrivalBody | None = None) -> JSONResponse:
        recruitment, pilot = study.enrolment.arrival((body or ArrivalBody()).parameters)
        participant, record = await study.enrolment.decline(recruitment, pilot)
        reply = ended_reply(study.settings, participant, record) | {"resumed": False}
        return JSONResponse(reply, status_code=201)

    @api.get(f"{base}/study")
    async def texts() -> JSONResponse:
        return JSONResponse(study_texts(study.settings))
