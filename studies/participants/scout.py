"""The chapter-4 scout game for human commanders on the server (section 4.3): assignment,
rounds, the end-of-game survey, the JSON API.

Design (section 4.3.2): 3 x 2 between subjects, explanation format (proposal only, proposal +
explanation, ritualised explanation) x question type (the scouts' value function, or their next
sub-goal). A participant is assigned the least-filled of the six cells, ties at random, so the
cells stay balanced. The dissertation gives each commander a value function theta* that the
Value Function panel shows and they cannot change (fig. 4.4); it does not say which ones were
used. Here participant k of each cell plays ``GAMES[k % 6]``: one of six value functions
(one per fluent leading, and two mixes) on one of six maps, so the formats differ only in what
they show, as in the simulated study, where participant j of every format plays map j.

Every round runs algorithm 1 on the server through ``studies.scout.game.ScoutGame``, the same
driver `howwhy scout study` and `howwhy scout play` use: the scouts' forecast (eq. 4.1), their
proposal by expected belief change, the explanation (algorithm 2, eq. 4.7), the ToM update of
thetabar (eq. 4.4 / 4.6) from the accept/reject feedback, the action and the transition. The
browser only shows the round and collects the commander's feedback. Each acknowledged round is
one logged event (``{"round", "accept", "rating", "answer", "shown"}``: the feedback and what
the round showed) committed before the server answers, and a participant's game is rebuilt by
applying those rounds again to a new ``ScoutGame`` (deterministic given the map and team seeds
stored in the participant's plan); a round that does not show again what it showed is an
error, so a changed game driver cannot silently rewrite what participants saw.

Before the first round the page asks the familiarisation questions (``FAMILIARISATION``;
optional for an API client): as in section 4.3.2, a participant who misses one is removed from
the study (their rounds get 409) and frees their place in the cell.

After the game the participant answers the trust and satisfaction items (``SURVEY``, 1-7
Likert): the two trust questions section 4.3.2 quotes and items on reliability, technical
competence and understandability (Muir 1994; Madsen and Gregor 2000), and explanation
satisfaction.
"""

from __future__ import annotations

import asyncio
import json
import random
import threading
from collections import Counter
from typing import Annotated

import numpy as np
from fastapi import APIRouter
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictFloat, StrictInt, StrictStr

from howwhy.sims.scout import GameConfig
from howwhy.sims.scout.names import FLUENTS
from howwhy.studies.participants.database import DamagedLog, Database, GroupCommit, utc_now
from howwhy.studies.participants.enrolment import (
    ClientClock,
    Enrolment,
    add_arrival_routes,
    shown_choices,
)
from howwhy.studies.participants.errors import ApiError, storage_error
from howwhy.studies.participants.status import ACTIVE, DECLINED, EXCLUDED, effective
from howwhy.studies.participants.study_file import ServerSettings, StudySettings
from howwhy.studies.run.seeds import derive_seed
from howwhy.studies.scout.names import GROUPS, QUESTIONS

STUDY = "scout"
# The six cells of the 3 x 2 design, as "format-question" condition names.
CONDITIONS = tuple(f"{g}-{q}" for g in GROUPS for q in QUESTIONS)
# (theta* in percentages of time, devices, explored, resources; map seed of `howwhy scout map`)
GAMES = (
    ((55, 15, 15, 15), 0),
    ((15, 55, 15, 15), 1),
    ((15, 15, 55, 15), 2),
    ((15, 15, 15, 55), 3),
    ((40, 10, 10, 40), 4),
    ((10, 40, 40, 10), 5),
)
# The familiarisation questions after the instructions (section 4.3.2: "Participants who did
# not answer these questions correctly were removed from the study"): key -> the question, its
# choices and the correct one. A participant who misses one is excluded: no game is played.
FAMILIARISATION = {
    "who_knows": {
        "question": "Who knows your team's value function?",
        "choices": {
            "commander": "Only you, the commander",
            "scouts": "Only the scouts",
            "both": "You and the scouts",
            "nobody": "Nobody",
        },
        "answer": "commander",
    },
    "learning": {
        "question": "How do the scouts learn what your team values?",
        "choices": {
            "feedback": "From which of their proposals you accept or reject",
            "map": "From the map",
            "typed": "You type it in at the start",
            "never": "They never learn it",
        },
        "answer": "feedback",
    },
    "map": {
        "question": "What does the map show you?",
        "choices": {
            "seen": "The tiles the scouts have seen so far",
            "all": "The whole area, every tile",
            "plans": "Only where the scouts will go next",
            "nothing": "Nothing until the game ends",
        },
        "answer": "seen",
    },
}
# The end-of-game questionnaire: key -> statement, each rated 1 (not at all) to 7 (completely).
LIKERT = (1, 7)
SURVEY = {
    "trust_alone": "How much would you trust the robot scouts to achieve a high score on their "
    "own, given they have the correct value function?",
    "trust_other": "How much do you trust the robot scouts to learn the value function of "
    "another commander in another circumstance?",
    "reliability": "The scouts' proposals were dependable.",
    "competence": "The scouts explored the map competently.",
    "understanding": "I understood why the scouts proposed what they proposed.",
    "satisfaction": "The scouts' messages told me what I needed to judge their proposals.",
}
EXCLUSION_REASON = "missed a familiarisation question"
SUBGOAL_WORDS = {  # how the page names the sub-goals (the behaviour question's "frontier")
    "destination": "head for the destination",
    "device": "investigate a device",
    "explore": "explore the frontier",
    "resource": "collect a resource",
}

MOVE_WORDS = {  # the status line's words for a sub-goal a scout pursued last round
    "destination": "toward the destination",
    "device": "to investigate a device",
    "explore": "to explore the frontier",
    "resource": "to collect a resource",
}


def _import_game():
    # the driver imports JAX (the explainer's HMM): seconds, so not at `howwhy serve --help`
    from howwhy.studies.scout import game

    return game


def warm_up() -> threading.Thread:
    """Import the game driver in the background, so the first participant does not wait."""
    thread = threading.Thread(target=_import_game, name="scout-import", daemon=True)
    thread.start()
    return thread


# A value answer's share (0-1) or a behaviour answer's sub-goal name; JSON numbers outside
# these bounds, non-finite ones, or nested shapes are refused by the model (422 naming them).
Share = (
    Annotated[StrictInt, Field(ge=0, le=1)]
    | Annotated[StrictFloat, Field(ge=0, le=1, allow_inf_nan=False)]
)
Word = Annotated[StrictStr, Field(max_length=32)]
AnswerList = Annotated[list[Share] | list[Word], Field(max_length=16)]


class RoundBody(BaseModel):
    """``{"round", "accept", "rating", "answer"}``: ``answer`` is null, a list of shares or
    sub-goal names, or ``{question: that list}``; whether it fits the question is checked by
    the game driver (422 naming the value)."""

    model_config = ConfigDict(extra="forbid")
    round: StrictInt = Field(ge=1, le=10_000)
    accept: Annotated[list[StrictBool], Field(max_length=16)] | None = None
    rating: StrictInt | None = Field(default=None, ge=1, le=5)
    answer: AnswerList | Annotated[dict[Word, AnswerList], Field(max_length=1)] | None = None
    client: ClientClock | None = None


class FamiliarisationBody(BaseModel):
    """``{"answers": {question: choice, ...}}`` with every question of ``FAMILIARISATION``."""

    model_config = ConfigDict(extra="forbid")
    answers: Annotated[dict[Word, Word], Field(max_length=16)]
    client: ClientClock | None = None


def familiarisation_passed(answers: dict) -> bool:
    return all(answers.get(key) == q["answer"] for key, q in FAMILIARISATION.items())


class SurveyBody(BaseModel):
    """``{"answers": {item: 1-7, ...}}`` with every item of ``SURVEY``."""

    model_config = ConfigDict(extra="forbid")
    answers: Annotated[
        dict[Word, Annotated[StrictInt, Field(ge=-1000, le=1000)]], Field(max_length=16)
    ]
    client: ClientClock | None = None


def game_config(max_rounds: int | None):
    """The game's constants: the simulated study's, with ``max_rounds`` (a short game for
    tests or a pilot) where given."""
    return GameConfig() if max_rounds is None else GameConfig(max_rounds=max_rounds)


class Player:
    """One participant's game (a ``ScoutGame``) and survey, rebuilt from their events."""

    def __init__(self, participant: str, plan: dict):
        game = _import_game()
        self.participant = participant
        self.plan = plan
        self.game = game.ScoutGame(*self.game_arguments(), **self.game_options())
        self.familiarisation: dict[str, str] | None = None
        self.survey: dict[str, int] | None = None
        self.times: list[str] = []  # when each round was acknowledged
        self.seq = 0

    def game_arguments(self) -> tuple:
        plan = self.plan
        return plan["format"], plan["theta_star"], plan["map_seed"], plan["team_seed"]

    def game_options(self) -> dict:
        return {
            "participant": self.participant,
            "question": self.plan["question"],
            "config": game_config(self.plan["max_rounds"]),
            "source": "human",
        }

    @property
    def finished(self) -> bool:
        return self.game.finished and self.survey is not None

    @property
    def excluded(self) -> bool:
        """Missed a familiarisation question: removed from the study, as in section 4.3.2."""
        return self.familiarisation is not None and not familiarisation_passed(self.familiarisation)

    def check_round(self, round_: int) -> None:
        """409 unless ``round_`` is the round waiting for feedback."""
        if self.excluded:
            raise ApiError(409, "excluded: a familiarisation question was not answered correctly")
        if self.game.finished:
            raise ApiError(409, f"the game is over after {len(self.game.records)} rounds")
        if round_ != self.game.round:
            raise ApiError(
                409,
                f"round {round_} is out of order: {self.game.round - 1} rounds are "
                f"acknowledged, so the next is round {self.game.round}",
            )

    def shown(self) -> dict:
        """What the current round showed the commander: the proposed sub-goals and the
        explanations (logged with the feedback, so a replay can check it shows the same)."""
        view = self.game.round_json()
        return {
            "proposal": [p["plan"] for p in view["proposals"]],
            "explanation": [p["explanation"] for p in view["proposals"]],
        }

    def play(self, feedback: dict) -> dict:
        """One round of algorithm 1 with the commander's feedback (422 on a bad value)."""
        self.check_round(feedback["round"])
        try:
            record = self.game.apply(feedback)
        except ValueError as error:
            raise ApiError(422, str(error)) from None
        self.seq += 1
        return record

    def replay_round(self, payload: dict) -> None:
        """A logged round applied again; a RuntimeError if it does not replay as it was
        played (the game driver changed since: the records would not be what was shown)."""
        feedback = {key: payload[key] for key in ("round", "accept", "rating", "answer")}
        if "shown" in payload and self.shown() != payload["shown"]:
            raise RuntimeError(
                f"participant {self.participant} round {feedback['round']}: the game replays "
                f"as {self.shown()} but showed {payload['shown']}; this howwhy's scout game "
                "differs from the one that served it"
            )
        try:
            self.play(feedback)
        except ApiError as error:
            raise RuntimeError(
                f"participant {self.participant} round {feedback['round']}: the logged round "
                f"no longer replays ({error.message})"
            ) from None

    def answer_familiarisation(self, answers: dict) -> None:
        """The familiarisation questions, once, before the first round."""
        if self.familiarisation is not None:
            raise ApiError(409, "the familiarisation questions were already answered")
        if self.game.records:
            raise ApiError(409, "the familiarisation questions come before the first round")
        _check_keys(answers, FAMILIARISATION)
        for key, value in answers.items():
            choices = FAMILIARISATION[key]["choices"]
            if value not in choices:
                raise ApiError(422, f"answers.{key}: {value!r} is not one of {', '.join(choices)}")
        self.familiarisation = {key: answers[key] for key in FAMILIARISATION}
        self.seq += 1

    def answer_survey(self, answers: dict) -> None:
        if self.excluded:
            raise ApiError(409, "excluded: a familiarisation question was not answered correctly")
        if not self.game.finished:
            raise ApiError(
                409, f"the survey comes after the game (round {self.game.round} is next)"
            )
        if self.survey is not None:
            raise ApiError(409, "the survey was already answered")
        _check_keys(answers, SURVEY)
        low, high = LIKERT
        for key, value in answers.items():
            if not low <= value <= high:
                raise ApiError(422, f"answers.{key}: a whole number {low}-{high} (got {value})")
        self.survey = {key: answers[key] for key in SURVEY}
        self.seq += 1

    def apply_event(self, event: dict) -> None:
        """A logged event applied again (the replay of ``rebuild``)."""
        if event["kind"] == "round":
            self.replay_round(event["payload"])
            self.times.append(event["time"])
        elif event["kind"] == "familiarisation":
            self.answer_familiarisation(event["payload"]["answers"])
        else:
            self.answer_survey(event["payload"]["answers"])

    def round_view(self) -> dict:
        """``GET .../round``: ``{"round", "map", "proposals", "ask", "finished"}`` (see
        ``ScoutGame.round_json``), plus "score" (the Score panel: total and fluents under
        theta*), "max_rounds", "previous" (the sub-goals the scouts executed last round), "panel"
        (``status_panel``: the status words the page shows) and, once the game is over,
        "survey" (items, scale, answered). Once over, "round" is the
        number of rounds played, "proposals" and "ask" are empty."""
        game = self.game
        view = game.round_json()
        state = game.state
        if game.finished:
            # the final map stays on screen under the survey
            view.update(map=_map_json(state), proposals=[], ask=[])
        theta = self.plan["theta_star"]
        view["score"] = {
            "total": round(state.score(theta), 3),
            "fluents": dict(zip(FLUENTS, np.round(state.fluents(), 4).tolist(), strict=True)),
        }
        view["max_rounds"] = game.config.max_rounds
        last = game.records[-1] if game.records else None
        if last is not None:
            view["previous"] = {"round": last["round"], "executed": last["executed"]}
        view["panel"] = status_panel(state, view["score"]["total"], last)
        if game.finished:  # the end-of-game questionnaire
            view["survey"] = {
                "items": SURVEY,
                "scale": list(LIKERT),
                "answered": self.survey is not None,
            }
        return view

    def records(self) -> list[dict]:
        """The game's round records (``ROUND_KEYS`` + "source"), with when each was
        acknowledged; the last carries the survey answers once given."""
        out = []
        for record, stamp in zip(self.game.records, self.times, strict=True):
            out.append(dict(record, time=stamp))
        if out and self.survey is not None:
            out[-1]["survey"] = dict(self.survey)
        return out


def status_panel(state, score: float, last: dict | None) -> dict:
    """The Status and Score panels (fig. 4.4) in words, from what has happened so far.

    ``{"score", "moves", "fluents": [{"fluent", "fraction", "text"}]}``: the score as the
    value-weighted fluents of the state now (time counts the rounds still left, so it is
    high before any move: the words say "if the game ended now"), the last round's moves or
    that there were none yet, and each fluent as the counts behind its fraction.
    """
    c = state.config
    fractions = state.fluents()
    counts = (
        f"{c.max_rounds - state.round} of {c.max_rounds} rounds left",
        f"{int(state.investigated.sum())} of {c.n_devices} investigated",
        f"{int(state.known.sum())} of {c.n_tiles} tiles seen",
        f"{int(state.collected.sum())} of {c.n_resources} collected",
    )
    if last is None:
        moves = "No moves yet: the scouts are at the base."
    else:
        moves = (
            f"Last round ({last['round']}): "
            + ", ".join(
                f"scout {i + 1} went {MOVE_WORDS[plan]}" for i, plan in enumerate(last["executed"])
            )
            + "."
        )
    return {
        "score": f"Score if the game ended now: {score:.1f}",
        "moves": moves,
        "fluents": [
            {"fluent": name, "fraction": float(fraction), "text": text}
            for name, fraction, text in zip(FLUENTS, fractions, counts, strict=True)
        ],
    }


def _check_keys(answers: dict, expected: dict) -> None:
    """422 unless ``answers`` has exactly the keys of ``expected``."""
    missing = [key for key in expected if key not in answers]
    unknown = [key for key in answers if key not in expected]
    if missing or unknown:
        raise ApiError(
            422,
            f"answers: need exactly the items {', '.join(expected)}; "
            + (f"missing {missing[0]!r}" if missing else f"unknown {unknown[0]!r}"),
        )


def _map_json(state) -> dict:
    return _import_game().map_json(state)


def rebuild(record: dict, events: list[dict]) -> Player:
    """A participant's game and survey rebuilt from their logged events, in order;
    DamagedLog naming the first event (or the plan) that cannot be replayed."""
    if "damaged" in record:
        raise DamagedLog(record["damaged"])
    if record["condition"] not in CONDITIONS:
        raise DamagedLog(f"unknown condition {record['condition']!r}")
    try:
        player = Player(record["id"], record["plan"])
    except (KeyError, TypeError, ValueError, IndexError) as error:
        raise DamagedLog(f"the plan's game cannot be set up ({error!r})") from None
    for event in events:
        try:
            player.apply_event(event)
        except (RuntimeError, ApiError, KeyError, TypeError, ValueError, IndexError) as error:
            reason = error.message if isinstance(error, ApiError) else str(error)
            raise DamagedLog(f"event {event['seq']} ({event['kind']}): {reason}") from None
    return player


class ScoutStudy:
    """The game's participants, kept in memory once rebuilt; the database is the truth.

    A round costs tens to hundreds of milliseconds of CPU (the forecast over 64 joint plans),
    so it runs in a worker thread, under a per-participant lock: a participant's rounds (and
    reads of their game) are serialised, while other participants' requests go on. A write
    that fails drops the participant from memory, to be rebuilt from what was committed.
    """

    def __init__(
        self,
        database: Database,
        seed: int | None = None,
        max_rounds: int | None = None,
        settings: StudySettings | None = None,
        server: ServerSettings | None = None,
    ):
        self.database = database
        self.writer = GroupCommit(database)
        self.settings = settings or StudySettings(STUDY)
        self.enrolment = Enrolment(
            database, self.writer, STUDY, CONDITIONS, self.settings, server or ServerSettings(),
            seed,
        )  # fmt: skip
        self.max_rounds = max_rounds
        self.players: dict[str, Player] = {}
        self.locks: dict[str, asyncio.Lock] = {}
        self.damaged: dict[str, str] = {}  # participant -> why their game did not rebuild
        self.games_pending: dict[str, Counter] = {c: Counter() for c in CONDITIONS}
        self.unknown_conditions = self.enrolment.unknown_conditions
        self._record_exclusions()

    def _record_exclusions(self) -> None:
        """Store as ``excluded`` the participants whose familiarisation answers exclude them
        but whose status does not say so yet (a database from before statuses were stored)."""
        rows = self.database.read(
            "SELECT p.id, e.payload FROM participants p JOIN events e ON e.participant = p.id "
            "WHERE p.study = ? AND p.status = ? AND e.kind = 'familiarisation'",
            (STUDY, ACTIVE),
        )
        updates = []
        for participant, payload in rows:
            try:
                passed = familiarisation_passed(json.loads(payload)["answers"])
            except (TypeError, ValueError, KeyError, AttributeError):
                continue  # left to their replay, which reports the damage
            if not passed:
                updates.append([Database.status_row(participant, EXCLUDED, EXCLUSION_REASON)])
        if updates:
            self.database.write_batch(updates)

    async def create(self, parameters: dict[str, str]) -> tuple[str, bool]:
        """A new participant (or the one these platform IDs name) and whether they returned.

        The game is the least-played one among the cell's participants who hold a place
        (ties: the first), so a cell freed by an abandoned or excluded participant gives
        their game to the next arrival rather than a second copy of another."""
        recruitment, pilot = self.enrolment.arrival(parameters)
        existing = await self.enrolment.returning(recruitment)
        if existing is not None:
            return existing["id"], True
        await self.enrolment.sweep_abandoned(_has_survey(self.database))
        counted = self.enrolment.counted()
        condition = self.enrolment.choose(self.enrolment.counts(counted))
        played = (
            Counter(_game_of(p["plan"]) for p in counted if p["condition"] == condition)
            + self.games_pending[condition]
        )
        game = min(range(len(GAMES)), key=lambda k: (played[k], k))
        group, question = condition.split("-")
        percentages, map_seed = GAMES[game]
        shuffle = random.Random(self.enrolment.random.getrandbits(64))
        plan = {
            "format": group,
            "question": question,
            "game": game,
            # each question's choices in an order of the participant's own (recorded)
            "choice_orders": {
                key: shuffle.sample(list(q["choices"]), len(q["choices"]))
                for key, q in FAMILIARISATION.items()
            },
            "theta_star": [p / 100 for p in percentages],
            "map_seed": map_seed,
            # the scouts' seed as `howwhy scout play --seed MAP` derives it
            "team_seed": derive_seed(map_seed, "scouts"),
            # stored, so a restart with another --scout-rounds replays this game unchanged
            "max_rounds": game_config(self.max_rounds).max_rounds,
        }
        self.games_pending[condition][game] += 1
        try:
            return await self.enrolment.enrol(condition, plan, recruitment, pilot)
        finally:
            self.games_pending[condition][game] -= 1

    def created_reply(self, participant: str, resumed: bool) -> dict:
        record = self.database.participant(participant, STUDY)
        plan = record["plan"]
        return {
            "participant": participant,
            "format": plan["format"],
            "question": plan["question"],
            "theta_star": plan["theta_star"],
            "resumed": resumed,
        }

    def lock(self, participant: str) -> asyncio.Lock:
        """The participant's lock; 404 for an unknown ID (no state is kept for those)."""
        lock = self.locks.get(participant)
        if lock is None:
            if self.database.participant(participant, STUDY) is None:
                raise ApiError(404, "unknown participant")
            lock = self.locks.setdefault(participant, asyncio.Lock())
        return lock

    async def player(self, participant: str, writing: bool = False) -> Player:
        """The participant's game (call with their lock held): from memory or rebuilt;
        409 for one who declined, or, when ``writing``, was excluded by the experimenter."""
        record = await self.enrolment.touch(participant)
        if record["status"] == DECLINED or (writing and record["status"] == EXCLUDED):
            if not (writing and record["reason"] == EXCLUSION_REASON):  # the game says why
                self.enrolment.refuse_if_ended(record)
        player = self.players.get(participant)
        if player is not None:
            return player
        try:
            events = self.database.events(participant)
            player = await asyncio.to_thread(rebuild, record, events)
        except DamagedLog as error:
            self.damaged[participant] = str(error)  # for the summary
            raise
        self.players[participant] = player
        return player

    async def view(self, participant: str) -> dict:
        async with self.lock(participant):
            player = await self.player(participant)
            return self.round_view(player)

    async def info(self, participant: str) -> dict:
        async with self.lock(participant):
            player = await self.player(participant)
            return {
                "participant": participant,
                "format": player.plan["format"],
                "question": player.plan["question"],
                "theta_star": player.plan["theta_star"],
                "max_rounds": player.game.config.max_rounds,
                "round": player.game.round if not player.game.finished else None,
                "game_finished": player.game.finished,
                "finished": player.finished,
                "familiarisation": {
                    "questions": {
                        key: shown_choices(q, player.plan.get("choice_orders", {}).get(key))
                        for key, q in FAMILIARISATION.items()
                    },
                    "answered": player.familiarisation is not None,
                },
                "excluded": player.excluded,
                "status": self.status(player),
                "completion": self.settings.completion() if player.finished else None,
            }

    def status(self, player: Player) -> str:
        record = self.database.participant(player.participant, STUDY)
        return effective(record["status"], player.finished, False)

    def round_view(self, player: Player) -> dict:
        view = player.round_view()
        if player.finished:
            view["completion"] = self.settings.completion()
        return view

    async def play(self, participant: str, body: RoundBody) -> dict:
        """One round: checked, run (algorithm 1), committed, answered with the next round.

        Shielded: a client that goes away mid-round does not stop it half way, which would
        leave the game in memory a round ahead of the database."""
        return await asyncio.shield(self._play(participant, body))

    async def answer_survey(
        self, participant: str, answers: dict, client: dict | None = None
    ) -> dict:
        return await asyncio.shield(self._answer_survey(participant, answers, client))

    async def _play(self, participant: str, body: RoundBody) -> dict:
        feedback = {
            "round": body.round,
            "accept": body.accept,
            "rating": body.rating,
            "answer": body.answer,
        }
        async with self.lock(participant):
            player = await self.player(participant, writing=True)
            player.check_round(body.round)  # 409 before the round's CPU is spent
            seq, shown = player.seq, player.shown()
            try:
                await asyncio.to_thread(player.play, feedback)
            except ApiError:
                raise  # refused before anything changed (``ScoutGame.apply`` checks first)
            except Exception:
                self.players.pop(participant, None)
                raise
            stamp = utc_now()
            player.times.append(stamp)
            payload = dict(feedback, shown=shown)
            client = body.client.stored() if body.client else None
            rows = Database.event_rows(participant, seq, "round", payload, stamp, client)
            await self._commit(participant, rows)
            return self.round_view(player)

    async def answer_familiarisation(
        self, participant: str, answers: dict, client: dict | None = None
    ) -> dict:
        return await asyncio.shield(self._answer_familiarisation(participant, answers, client))

    async def _answer_familiarisation(
        self, participant: str, answers: dict, client: dict | None = None
    ) -> dict:
        async with self.lock(participant):
            player = await self.player(participant, writing=True)
            seq = player.seq
            player.answer_familiarisation(answers)
            payload = {"answers": answers}
            rows = Database.event_rows(
                participant, seq, "familiarisation", payload, utc_now(), client
            )
            if player.excluded:  # frees the place in the cell
                rows.append(Database.status_row(participant, EXCLUDED, EXCLUSION_REASON))
            await self._commit(participant, rows)
            return {"passed": not player.excluded, "excluded": player.excluded}

    async def _answer_survey(
        self, participant: str, answers: dict, client: dict | None = None
    ) -> dict:
        async with self.lock(participant):
            player = await self.player(participant, writing=True)
            seq = player.seq
            player.answer_survey(answers)
            payload = {"answers": answers}
            rows = Database.event_rows(participant, seq, "survey", payload, utc_now(), client)
            await self._commit(participant, rows)
            return self.round_view(player)

    async def _commit(self, participant: str, rows: list) -> None:
        try:
            await self.writer.write(rows)
        except Exception as error:
            self.players.pop(participant, None)  # rebuilt from the database next time
            raise storage_error(error) from None

    async def summary(self) -> dict:
        """Participants per status and cell, from the database without replaying games:
        finished (game and survey), damaged (a log that does not decode, or a game that did
        not replay when rebuilt), excluded (a familiarisation question missed, or by the
        experimenter), and the rest of the status vocabulary."""
        finished = _has_survey(self.database)
        await self.enrolment.sweep_abandoned(finished)

        def outcome(record: dict) -> tuple[bool, str | None]:
            if record["status"] == DECLINED:
                return False, None
            if record.get("damaged") or record["id"] in self.damaged:
                return False, record.get("damaged") or self.damaged[record["id"]]
            return finished(record), None

        return self.enrolment.summary(outcome, "conditions")


def _has_survey(database: Database):
    """Whether a participant finished: their log (checked to decode) has the survey."""

    def finished(record: dict) -> bool:
        if "damaged" in record:
            raise DamagedLog(record["damaged"])
        return any(event["kind"] == "survey" for event in database.events(record["id"]))

    return finished


def _game_of(plan: dict) -> int | None:
    """Which of ``GAMES`` a plan plays (older plans stored the cell's count as "index")."""
    if "game" in plan:
        return plan["game"]
    return plan.get("index", 0) % len(GAMES) if isinstance(plan.get("index"), int) else None


def router(study: ScoutStudy) -> APIRouter:
    """``/api/scout/...``: create a participant, read and play rounds, answer the survey."""
    api = APIRouter(prefix="/api/scout")

    async def created(participant: str, resumed: bool) -> dict:
        return study.created_reply(participant, resumed)

    add_arrival_routes(api, "", study, created, (DECLINED,))

    @api.get("/participants/{participant}")
    async def participant_info(participant: str) -> JSONResponse:
        return JSONResponse(await study.info(participant))

    @api.get("/participants/{participant}/round")
    async def current_round(participant: str) -> JSONResponse:
        return JSONResponse(await study.view(participant))

    @api.post("/participants/{participant}/round")
    async def play_round(participant: str, body: RoundBody) -> JSONResponse:
        return JSONResponse(await study.play(participant, body))

    @api.post("/participants/{participant}/familiarisation")
    async def familiarisation(participant: str, body: FamiliarisationBody) -> JSONResponse:
        client = body.client.stored() if body.client else None
        return JSONResponse(await study.answer_familiarisation(participant, body.answers, client))

    @api.post("/participants/{participant}/survey")
    async def survey(participant: str, body: SurveyBody) -> JSONResponse:
        client = body.client.stored() if body.client else None
        return JSONResponse(await study.answer_survey(participant, body.answers, client))

    return api
