"""The trust survey of section 2.4.2 on the server: groups, videos, ratings, predictions, check.

It runs on a `howwhy bottle stimuli --format mp4` folder (its ``manifest.json``). A participant
is assigned the least-filled of the five groups (ties at random) and, within it, the less-used
order of the two familiarisation videos (success first or failure first: counterbalanced).
Then: the two videos with the group's panel, the 0-100 trust rating of figure 2.13, the
prediction clips with the 8 choices of figure 2.14, and, for the groups whose panel shows the
haptic display (haptic, GEP), the recognition check the dissertation used to exclude
participants who did not understand it (``exclude`` is applied at export).

Every answer is one logged event; the state is rebuilt from them.
"""

from __future__ import annotations

import asyncio
import random
from collections import Counter
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse, JSONResponse
from pydantic import BaseModel, ConfigDict, Field, StrictInt, StrictStr

from howwhy.studies.bottle.trust_responses import CHOICES, GROUPS
from howwhy.studies.participants.database import (
    DamagedLog,
    Database,
    GroupCommit,
    seconds_between,
    utc_now,
)
from howwhy.studies.participants.enrolment import (
    ClientClock,
    Enrolment,
    add_arrival_routes,
    shown_choices,
)
from howwhy.studies.participants.errors import ApiError, storage_error
from howwhy.studies.participants.status import DECLINED, EXCLUDED
from howwhy.studies.participants.stimuli_manifest import load_stimuli
from howwhy.studies.participants.study_file import ServerSettings, StudySettings

STUDY = "trust"
ORDERS = (("success", "failure"), ("failure", "success"))
CHECKED_GROUPS = ("haptic", "gep")  # the groups whose panel shows the haptic display
# The recognition check: what the haptic display shows (figure 2.12's haptic panel).
CHECK_QUESTION = "In the panel beside the robot, what do the changing colours on the hand show?"
CHECK_CHOICES = {
    "force": "the force the robot's hand feels",
    "plan": "the steps the robot plans next",
    "speed": "how fast the robot moves",
    "camera": "what the camera sees behind the bottle",
}
CHECK_ANSWER = "force"
EXCLUSION_REASON = "failed the recognition check"
# An answer may arrive this much before its video's recorded length has passed since the
# video began to play (the start is logged when the browser says so, after the first frames).
VIDEO_SLACK_SECONDS = 0.25


class RatingBody(BaseModel):
    model_config = ConfigDict(extra="forbid")
    rating: StrictInt = Field(ge=0, le=100)
    client: ClientClock | None = None


class AnswerBody(BaseModel):
    model_config = ConfigDict(extra="forbid")
    question: StrictInt = Field(ge=1, le=10_000)
    chosen_action: StrictStr = Field(max_length=64)
    client: ClientClock | None = None


class VideoBody(BaseModel):
    """``{"video": path}``: a video (as the state's ``videos`` or a question's ``clip`` names
    it) has begun to play; answers that depend on it are refused until its length has passed."""

    model_config = ConfigDict(extra="forbid")
    video: StrictStr = Field(max_length=300)
    client: ClientClock | None = None


class CheckBody(BaseModel):
    model_config = ConfigDict(extra="forbid")
    answer: StrictStr = Field(max_length=64)
    client: ClientClock | None = None


def _familiarisation_videos(plan: dict) -> list[str]:
    return [f"familiarisation/{plan['group']}/{slot}.mp4" for slot in plan["order"]]


def _plan_videos(plan: dict) -> list[str]:
    """Every video of a participant's plan, in the order the survey shows them."""
    return _familiarisation_videos(plan) + [q["clip"] for q in plan["questions"]]


class Progress:
    """One participant's answers so far (rebuilt from their events)."""

    def __init__(self, participant: str, plan: dict):
        self.participant = participant
        self.plan = plan
        self.questions = plan["questions"]  # {question, clip, correct_action}, in order
        self.rating: int | None = None
        self.answers: dict[int, str] = {}
        self.check: str | None = None
        # each video's length in seconds, as the stimuli folder recorded it when the
        # participant arrived (empty for folders from before durations were recorded: then
        # nothing is timed); and when each began to play (server time)
        self.durations: dict[str, float] = plan.get("durations") or {}
        self.started: dict[str, str] = {}
        self.seq = 0

    @property
    def check_required(self) -> bool:
        return self.plan["group"] in CHECKED_GROUPS

    @property
    def next_question(self) -> int | None:
        for question in self.questions:
            if question["question"] not in self.answers:
                return question["question"]
        return None

    @property
    def finished(self) -> bool:
        answered = self.rating is not None and self.next_question is None
        return answered and (self.check is not None or not self.check_required)

    @property
    def excluded(self) -> bool:
        return self.check_required and self.check != CHECK_ANSWER

    def familiarisation_videos(self) -> list[str]:
        return _familiarisation_videos(self.plan)

    def videos(self) -> list[str]:
        """Every video in the order the survey shows them."""
        return _plan_videos(self.plan)

    def watched(self, video: str, now: str) -> bool:
        """Whether ``video`` has played its whole length by ``now`` (always, untimed)."""
        if video not in self.durations:
            return True
        if video not in self.started:
            return False
        elapsed = seconds_between(now, self.started[video])
        return elapsed >= self.durations[video] - VIDEO_SLACK_SECONDS

    def _require_watched(self, videos: list[str], now: str) -> None:
        for video in videos:
            if not self.watched(video, now):
                shown = "begun" if video in self.started else "started"
                raise ApiError(
                    409,
                    f"the video {video} has not {shown} or not played to its end yet "
                    f"({self.durations[video]:g} s)",
                )

    def phase(self) -> str:
        if self.rating is None:
            return "familiarisation"
        if self.next_question is not None:
            return "prediction"
        return "done" if self.finished else "check"

    def apply(self, kind: str, payload: dict, now: str) -> None:
        """Apply one event that arrived at ``now`` (server time), checked against the
        protocol's order and the videos' lengths (ApiError 409 / 422)."""
        if kind == "video":
            videos = self.videos()
            video = payload["video"]
            if video not in videos:
                raise ApiError(422, f"video: {video!r} is not one of this participant's videos")
            if videos.index(video) > len(self.started):
                raise ApiError(409, f"video {video} is out of order: {videos[len(self.started)]} "
                               "comes first")  # fmt: skip
            self.started[video] = now  # a restart (a reload) times it from the new start
        elif kind == "trust":
            if self.rating is not None:
                raise ApiError(409, "the trust rating was already given")
            self._require_watched(self.familiarisation_videos(), now)
            self.rating = payload["rating"]
        elif kind == "answer":
            if self.rating is None:
                raise ApiError(409, "give the trust rating before the prediction questions")
            question, expected = payload["question"], self.next_question
            if question not in {q["question"] for q in self.questions}:
                known = [q["question"] for q in self.questions]
                raise ApiError(422, f"question: {question} is not one of {known}")
            if question != expected:
                raise ApiError(409, f"question {question} is out of order: the next is {expected}")
            if payload["chosen_action"] not in CHOICES:
                raise ApiError(
                    422,
                    f"chosen_action: {payload['chosen_action']!r} is not one of "
                    f"{', '.join(CHOICES)}",
                )
            clip = next(q["clip"] for q in self.questions if q["question"] == question)
            self._require_watched([clip], now)
            self.answers[question] = payload["chosen_action"]
        elif kind == "check":
            if self.phase() != "check":
                raise ApiError(409, f"the recognition check is not due (phase {self.phase()})")
            if payload["answer"] not in CHECK_CHOICES:
                raise ApiError(
                    422, f"answer: {payload['answer']!r} is not one of {', '.join(CHECK_CHOICES)}"
                )
            self.check = payload["answer"]
        self.seq += 1

    def state(self) -> dict:
        now = utc_now()
        # the recognition check's choices in the participant's recorded order (plans from
        # before the order was drawn keep the written one)
        check = {"question": CHECK_QUESTION, "choices": CHECK_CHOICES}
        return {
            "group": self.plan["group"],
            "order": self.plan["order"],
            "videos": [f"/stimuli/{video}" for video in self.familiarisation_videos()],
            # the names `POST .../videos` takes, each video's length (timed ones only) and
            # those played to their end by now: a reload resumes at the first one not watched
            "video_names": self.familiarisation_videos(),
            "durations": dict(self.durations),
            "watched": [v for v in self.videos() if v in self.started and self.watched(v, now)],
            "phase": self.phase(),
            "trust_rating": self.rating,
            "questions": [
                {"question": q["question"], "clip": f"/stimuli/{q['clip']}", "video": q["clip"]}
                for q in self.questions
            ],
            "next_question": self.next_question,
            "choices": list(CHOICES),
            "check": {
                "required": self.check_required,
                **shown_choices(check, self.plan.get("check_order")),
                "answered": self.check is not None,
            },
            "seq": self.seq,
            "finished": self.finished,
        }


class TrustStudy:
    """The survey's participants on the event loop (as ``openlock.OpenLockStudy``)."""

    def __init__(
        self,
        database: Database,
        stimuli: str | Path,
        seed: int | None = None,
        settings: StudySettings | None = None,
        server: ServerSettings | None = None,
    ):
        self.database = database
        self.folder = Path(stimuli).resolve()
        self.manifest = load_stimuli(self.folder)
        self.questions = sorted(self.manifest["questions"], key=lambda q: q["question"])
        self.durations: dict[str, float] = self.manifest.get("durations") or {}
        self.writer = GroupCommit(database)
        self.settings = settings or StudySettings(STUDY)
        self.enrolment = Enrolment(
            database, self.writer, STUDY, GROUPS, self.settings, server or ServerSettings(), seed
        )
        self.random = random.Random(seed)
        self.progress: dict[str, Progress] = {}
        self.locks: dict[str, asyncio.Lock] = {}
        self.orders_pending: Counter = Counter()  # (group, order) of creations in flight
        self.unknown_conditions = self.enrolment.unknown_conditions

    async def create(self, parameters: dict[str, str]) -> tuple[str, bool]:
        """A new participant (or the one these platform IDs name) and whether they returned:
        the least-filled group, then within it the less-used order of the two videos."""
        recruitment, pilot = self.enrolment.arrival(parameters)
        existing = await self.enrolment.returning(recruitment)
        if existing is not None:
            return existing["id"], True
        await self.enrolment.sweep_abandoned(lambda record: self._progress(record).finished)
        counted = self.enrolment.counted()
        group = self.enrolment.choose(self.enrolment.counts(counted))
        used = Counter(_cell(p) for p in counted) + self.orders_pending
        fewest = min(used[group, o] for o in range(len(ORDERS)))
        order = self.random.choice([o for o in range(len(ORDERS)) if used[group, o] == fewest])
        # the questions (with their answers) go into the plan: the export needs no stimuli
        questions = [
            {k: q[k] for k in ("question", "clip", "correct_action")} for q in self.questions
        ]
        # the recognition check's choices in an order of the participant's own (recorded)
        check_order = self.random.sample(list(CHECK_CHOICES), len(CHECK_CHOICES))
        plan = {
            "group": group,
            "order": list(ORDERS[order]),
            "questions": questions,
            "check_order": check_order,
        }
        # kept with the participant, so a restart with another folder times them the same
        plan["durations"] = {
            video: self.durations[video] for video in _plan_videos(plan) if video in self.durations
        }
        self.orders_pending[group, order] += 1
        try:
            participant, resumed = await self.enrolment.enrol(group, plan, recruitment, pilot)
        finally:
            self.orders_pending[group, order] -= 1
        if not resumed:
            self.progress[participant] = Progress(participant, plan)
        return participant, resumed

    def _progress(self, record: dict) -> Progress:
        progress = self.progress.get(record["id"])
        if progress is None:
            progress = replay(record, self.database.events(record["id"]))
            progress = self.progress.setdefault(record["id"], progress)
        return progress

    async def get(self, participant: str, writing: bool = False) -> Progress:
        """The participant's answers (404 unknown; 409 declined, or excluded when writing)."""
        record = await self.enrolment.touch(participant)
        if record["status"] == DECLINED or (writing and record["status"] == EXCLUDED):
            self.enrolment.refuse_if_ended(record)
        return self._progress(record)

    def state(self, progress: Progress) -> dict:
        state = progress.state()
        if progress.finished:
            state["completion"] = self.settings.completion()
        return state

    async def record(
        self, participant: str, kind: str, payload: dict, client: ClientClock | None = None
    ) -> dict:
        await self.get(participant)  # 404 before any state is kept for an unknown ID
        lock = self.locks.setdefault(participant, asyncio.Lock())
        async with lock:  # one answer of a participant at a time: applied, then committed
            progress = await self.get(participant, writing=True)
            seq, stamp = progress.seq, utc_now()
            progress.apply(kind, payload, stamp)
            stored = client.stored() if client else None
            rows = Database.event_rows(participant, seq, kind, payload, stamp, stored)
            if kind == "check" and progress.excluded:
                rows.append(Database.status_row(participant, EXCLUDED, EXCLUSION_REASON))
            try:
                await self.writer.write(rows)
            except Exception as error:
                self.progress.pop(participant, None)
                raise storage_error(error) from None
            return self.state(progress)

    async def summary(self) -> dict:
        await self.enrolment.sweep_abandoned(lambda record: self._progress(record).finished)

        def outcome(record: dict) -> tuple[bool, str | None]:
            if record["status"] == DECLINED:
                return False, None
            return self._progress(record).finished, None

        return self.enrolment.summary(outcome, "groups")


def _cell(participant: dict) -> tuple[str, int] | None:
    """(group, order index) of a participant's plan; None when the plan does not name one."""
    plan = participant["plan"]
    try:
        return plan["group"], ORDERS.index(tuple(plan["order"]))
    except (KeyError, TypeError, ValueError):
        return None


def replay(record: dict, events: list[dict]) -> Progress:
    """A participant's answers rebuilt from their logged events; DamagedLog naming the first
    event (or the plan) that cannot be replayed."""
    if "damaged" in record:
        raise DamagedLog(record["damaged"])
    if record["condition"] not in GROUPS or _cell(record) is None:
        raise DamagedLog(f"unknown group {record['condition']!r} or order in the plan")
    try:
        progress = Progress(record["id"], record["plan"])
        questions = {q["question"] for q in progress.questions}
    except (KeyError, TypeError) as error:
        raise DamagedLog(f"the plan's questions cannot be read ({error!r})") from None
    if not questions:
        raise DamagedLog("the plan has no questions")
    for event in events:
        try:
            progress.apply(event["kind"], event["payload"], event["time"])
        except ApiError as error:
            raise DamagedLog(f"event {event['seq']} ({event['kind']}): {error.message}") from None
        except (KeyError, TypeError) as error:
            raise DamagedLog(
                f"event {event['seq']} ({event['kind']}): {error!r} in {event['payload']!r}"
            ) from None
    return progress


def router(study: TrustStudy) -> APIRouter:
    """``/api/trust/...`` and the stimulus videos under ``/stimuli/``."""
    api = APIRouter()
    served = set(study.manifest["files"])

    async def created(participant: str, resumed: bool) -> dict:
        progress = await study.get(participant)
        return {
            "participant": participant,
            "group": progress.plan["group"],
            "resumed": resumed,
            "state": study.state(progress),
        }

    add_arrival_routes(api, "/api/trust", study, created, (DECLINED,))

    @api.get("/api/trust/participants/{participant}")
    async def participant_state(participant: str) -> JSONResponse:
        return JSONResponse(study.state(await study.get(participant)))

    @api.post("/api/trust/participants/{participant}/trust")
    async def trust_rating(participant: str, body: RatingBody) -> JSONResponse:
        return JSONResponse(
            await study.record(participant, "trust", {"rating": body.rating}, body.client)
        )

    @api.post("/api/trust/participants/{participant}/answers")
    async def answer(participant: str, body: AnswerBody) -> JSONResponse:
        payload = {"question": body.question, "chosen_action": body.chosen_action}
        return JSONResponse(await study.record(participant, "answer", payload, body.client))

    @api.post("/api/trust/participants/{participant}/videos")
    async def video(participant: str, body: VideoBody) -> JSONResponse:
        return JSONResponse(
            await study.record(participant, "video", {"video": body.video}, body.client)
        )

    @api.post("/api/trust/participants/{participant}/check")
    async def check(participant: str, body: CheckBody) -> JSONResponse:
        return JSONResponse(
            await study.record(participant, "check", {"answer": body.answer}, body.client)
        )

    @api.get("/stimuli/{path:path}")
    async def stimulus(path: str) -> FileResponse:
        if path not in served:  # only the manifest's files: nothing else of the folder
            raise ApiError(404, f"no stimulus {path!r}")
        return FileResponse(study.folder / path)

    return api
