"""The study server's scout game API: assignment, rounds run by algorithm 1 exactly as the
simulated study runs them, 409/422/404, the survey, state rebuilt from the log, concurrency,
and the export `howwhy scout analyze` reads."""

from __future__ import annotations

import asyncio
import json

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from serve_support import run_async
from test_serve_browser import serve_in_thread

from howwhy.studies.participants.app import create_app
from howwhy.studies.participants.export import open_database, scout_game_records
from howwhy.studies.participants.scout import (
    CONDITIONS,
    FAMILIARISATION,
    GAMES,
    SURVEY,
    game_config,
)
from howwhy.studies.run.seeds import derive_seed
from howwhy.studies.scout.game import play_game

TOKEN = "t"
ROUNDS = 2  # a short game (`howwhy serve --scout-rounds 2`): each round runs algorithm 1
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture
def client(tmp_path):
    app = create_app(tmp_path / "data", admin_token=TOKEN, seed=4, scout_rounds=ROUNDS)
    with TestClient(app) as client:
        yield client


def create(client) -> dict:
    response = client.post("/api/scout/participants", json={})
    assert response.status_code == 201, response.text
    return response.json()


def feedback_for(view: dict, question: str, k: int = 0) -> dict:
    """A commander's reply to ``view``: alternate accept/reject, rating 3, an answer."""
    proposals = view["proposals"]
    answer = [0.4, 0.2, 0.3, 0.1] if question == "value" else ["frontier", "device", "resource"]
    return {
        "round": view["round"],
        "accept": [(k + i) % 2 == 0 for i in range(len(proposals))] if proposals else None,
        "rating": 3 if "rating" in view["ask"] else None,
        "answer": answer,
    }


def play(client, participant: str, question: str) -> list[dict]:
    """Play the game to its end; returns the feedback sent."""
    sent = []
    view = client.get(f"/api/scout/participants/{participant}/round").json()
    while not view["finished"]:
        body = feedback_for(view, question, len(sent))
        response = client.post(f"/api/scout/participants/{participant}/round", json=body)
        assert response.status_code == 200, response.text
        sent.append(body)
        view = response.json()
    return sent


def answer_survey(client, participant: str, value: int = 5):
    answers = {key: value for key in SURVEY}
    return client.post(f"/api/scout/participants/{participant}/survey", json={"answers": answers})


def test_participants_fill_the_six_cells_with_the_documented_games(client):
    created = [create(client) for _ in range(12)]
    keys = {"participant", "format", "question", "theta_star", "resumed"}
    assert all(set(c) == keys and c["resumed"] is False for c in created)
    cells = [f"{c['format']}-{c['question']}" for c in created]
    assert sorted(cells) == sorted(CONDITIONS * 2)
    # the k-th participant of a cell plays GAMES[k]: the formats differ only in what they show
    seen: dict[str, int] = {}
    for cell, c in zip(cells, created, strict=True):
        k = seen.get(cell, 0)
        seen[cell] = k + 1
        assert c["theta_star"] == [p / 100 for p in GAMES[k][0]]
        assert abs(sum(c["theta_star"]) - 1) < 1e-9


def test_a_round_has_the_map_proposals_and_what_it_asks(client):
    created = create(client)
    view = client.get(f"/api/scout/participants/{created['participant']}/round").json()
    assert list(view)[:5] == ["round", "map", "proposals", "ask", "finished"]
    assert view["round"] == 1 and view["finished"] is False
    tiles = np.array(view["map"]["tiles"])
    assert tiles.shape == (20, 20) and (tiles == -1).any() and (tiles >= 0).any()
    assert len(view["map"]["scouts"]) == 3 and view["map"]["base"] == [19, 19]
    assert len(view["proposals"]) in (0, 3)
    for k, proposal in enumerate(view["proposals"]):
        assert proposal["scout"] == k + 1
        assert proposal["plan"] in ("destination", "device", "explore", "resource")
        assert (proposal["explanation"] is None) == (created["format"] == "proposal")
        # where it leads: the square the page marks with the scout's number, what lies there
        assert proposal["heading"] in ("destination", "device", "resource", "frontier")
        target = proposal["target"]
        if proposal["heading"] == "destination":
            assert target is None  # the map's "D" is the landmark
        elif proposal["heading"] != "frontier":
            assert target is not None  # a frontier may be the area around the scout itself
        if proposal["heading"] == "device":
            assert tiles[tuple(target)] == view["map"]["legend"]["device"]
    assert view["panel"]["moves"] == "No moves yet: the scouts are at the base."
    expected = ["rating"] if created["format"] != "proposal" and view["proposals"] else []
    assert view["ask"] == expected + [created["question"]]


class Scripted:
    """A commander object for ``play_game`` that gives the feedback a participant sent."""

    def __init__(self, sent: list[dict]):
        self.rounds = iter(sent)
        self.current = None

    def feedback(self, view):
        self.current = next(self.rounds)
        return [int(a) for a in self.current["accept"]]

    def satisfaction(self, view):
        return self.current["rating"]

    def answer(self, view, executed):
        if view.proposal is None:  # no feedback was asked for this round
            self.current = next(self.rounds)
        return self.current["answer"]


def test_the_server_runs_algorithm_1_exactly_as_the_simulated_study(client, tmp_path):
    """The records of a game played through the API equal those of ``play_game`` (the
    simulated study's loop) with a scripted commander giving the same feedback."""
    played = {}
    for _ in range(6):
        created = create(client)
        sent = play(client, created["participant"], created["question"])
        assert answer_survey(client, created["participant"]).status_code == 200
        played[created["participant"]] = (created, sent)
    database = open_database(tmp_path / "data")
    records = scout_game_records(database)
    database.close()
    for participant, (created, sent) in played.items():
        game = [r for r in records if r["participant"] == participant]
        plan = {
            "map_seed": GAMES[0][1],
            "team_seed": derive_seed(GAMES[0][1], "scouts"),
        }  # each is the first of its cell

        expected = play_game(
            Scripted(sent),
            created["format"],
            created["theta_star"],
            plan["map_seed"],
            plan["team_seed"],
            participant=participant,
            question=created["question"],
            config=game_config(ROUNDS),
            synthetic=False,
            source="human",
        )
        assert [r["survey"] for r in game if "survey" in r] == [{k: 5 for k in SURVEY}]
        for record in game:
            record.pop("time"), record.pop("survey", None)
            assert record.pop("status") == "finished" and record.pop("platform") == ""
            for key in ("exclusion_reason", "pilot", "platform_id"):
                record.pop(key)
        assert len(game) == len(sent) >= 1
        assert json.loads(json.dumps(expected)) == game


def test_repeated_skipped_and_invalid_rounds_are_refused_and_change_nothing(client):
    created = create(client)
    participant, question = created["participant"], created["question"]
    url = f"/api/scout/participants/{participant}/round"
    view = client.get(url).json()
    good = feedback_for(view, question)
    skipped = client.post(url, json=dict(good, round=2))
    assert skipped.status_code == 409 and "next is round 1" in skipped.json()["error"]
    n = len(view["proposals"])
    bad_answer = [0.5, 0.5, 0.5, 0.1] if question == "value" else ["frontier", "home", "device"]
    bad = [
        dict(good, answer=bad_answer),
        dict(good, answer=None),
        dict(good, answer=[0.5, 0.5] if question == "value" else ["frontier"]),
        dict(good, accept=[True] * (n + 1)),
        dict(good, accept=[1, 0, 1][:n] or [1]),  # integers are not booleans
        dict(good, rating=6),
        dict(good, round=0),
        dict(good, extra=1),
    ]
    if "rating" in view["ask"]:
        bad.append(dict(good, rating=None))
    else:
        bad.append(dict(good, rating=3))
    for body in bad:
        response = client.post(url, json=body)
        assert response.status_code == 422, (body, response.text)
        assert "error" in response.json()
    assert (
        client.post(
            url, content=b"{not json", headers={"content-type": "application/json"}
        ).status_code
        == 422
    )
    assert client.get(url).json() == view  # nothing changed
    assert client.post(url, json=good).status_code == 200
    repeated = client.post(url, json=good)
    assert repeated.status_code == 409 and "out of order" in repeated.json()["error"]
    assert client.get("/api/scout/participants/nobody/round").status_code == 404
    missing = client.post("/api/scout/participants/nobody/round", json=good)
    assert missing.status_code == 404 and missing.json() == {"error": "unknown participant"}
    assert client.get("/api/scout/participants/nobody").status_code == 404
    assert answer_survey(client, "nobody").status_code == 404


def test_the_survey_closes_the_game_and_the_admin_summary_counts_it(client):
    created = create(client)
    participant = created["participant"]
    early = answer_survey(client, participant)
    assert early.status_code == 409 and "after the game" in early.json()["error"]
    play(client, participant, created["question"])
    view = client.get(f"/api/scout/participants/{participant}/round").json()
    assert view["finished"] is True and view["ask"] == [] and view["round"] <= ROUNDS
    after = client.post(
        f"/api/scout/participants/{participant}/round", json=feedback_for(view, "value")
    )
    assert after.status_code == 409 and "game is over" in after.json()["error"]
    url = f"/api/scout/participants/{participant}/survey"
    answers = {key: 4 for key in SURVEY}
    for wrong in (
        dict(answers, trust_alone=0),
        dict(answers, trust_alone=8),
        {k: v for k, v in answers.items() if k != "competence"},
        dict(answers, mood=3),
    ):
        assert client.post(url, json={"answers": wrong}).status_code == 422
    create(client)  # one more, in progress
    summary = client.get("/api/admin/summary", headers=AUTH).json()["scout"]
    assert (summary["participants"], summary["finished"], summary["in_progress"]) == (2, 0, 2)
    assert summary["excluded"] == 0
    assert answer_survey(client, participant).status_code == 200
    assert answer_survey(client, participant).status_code == 409
    summary = client.get("/api/admin/summary", headers=AUTH).json()["scout"]
    assert (summary["finished"], summary["in_progress"]) == (1, 1)
    assert client.get(f"/api/scout/participants/{participant}").json()["finished"] is True


def familiarise(client, participant: str, correct: bool = True):
    answers = {key: q["answer"] for key, q in FAMILIARISATION.items()}
    if not correct:
        answers["map"] = "all"
    return client.post(
        f"/api/scout/participants/{participant}/familiarisation", json={"answers": answers}
    )


def test_a_missed_familiarisation_question_removes_the_participant_and_frees_the_cell(
    tmp_path,
):
    data = tmp_path / "data"
    with TestClient(create_app(data, admin_token=TOKEN, seed=3, scout_rounds=ROUNDS)) as client:
        everyone = [create(client) for _ in CONDITIONS]  # one in each cell
        passed, failed = everyone[:2]
        url = "/api/scout/participants/{}/familiarisation"
        for wrong in (
            {"who_knows": "commander"},
            {"who_knows": "me", "learning": "feedback", "map": "seen"},
        ):
            response = client.post(url.format(passed["participant"]), json={"answers": wrong})
            assert response.status_code == 422, response.text
        assert familiarise(client, passed["participant"]).json() == {
            "passed": True,
            "excluded": False,
        }
        assert familiarise(client, passed["participant"]).status_code == 409
        assert familiarise(client, failed["participant"], correct=False).json()["excluded"]
        view = client.get(f"/api/scout/participants/{failed['participant']}/round").json()
        refused = client.post(
            f"/api/scout/participants/{failed['participant']}/round",
            json=feedback_for(view, failed["question"]),
        )
        assert refused.status_code == 409 and "excluded" in refused.json()["error"]
        info = client.get(f"/api/scout/participants/{failed['participant']}").json()
        assert info["excluded"] is True and info["familiarisation"]["answered"] is True
        summary = client.get("/api/admin/summary", headers=AUTH).json()["scout"]
        assert (summary["in_progress"], summary["excluded"]) == (len(CONDITIONS) - 1, 1)
        # the freed place goes to the next participant: the same cell, the same game
        again = create(client)
        assert (again["format"], again["question"]) == (failed["format"], failed["question"])
        assert again["theta_star"] == failed["theta_star"]
        play(client, passed["participant"], passed["question"])
        late = familiarise(client, again["participant"])
        assert late.status_code == 200  # before its own first round: still allowed
    client.app.state.database.close()
    # a restarted server counts the exclusion too
    with TestClient(create_app(data, admin_token=TOKEN, seed=3, scout_rounds=ROUNDS)) as client:
        study = client.app.state.scout
        assert sum(study.enrolment.counts().values()) == len(CONDITIONS)  # 6 - 1 excluded + 1
        assert client.get(f"/api/scout/participants/{failed['participant']}").json()["excluded"]
    client.app.state.database.close()


def test_a_new_server_rebuilds_the_game_from_the_logged_rounds(tmp_path):
    data = tmp_path / "data"
    with TestClient(create_app(data, admin_token=TOKEN, seed=1, scout_rounds=3)) as first:
        created = create(first)
        participant = created["participant"]
        url = f"/api/scout/participants/{participant}/round"
        view = first.get(url).json()
        view = first.post(url, json=feedback_for(view, created["question"])).json()
    first.app.state.database.close()
    # another --scout-rounds: this participant's game keeps the length it was created with
    with TestClient(create_app(data, admin_token=TOKEN, seed=2, scout_rounds=1)) as second:
        assert second.get(url).json() == view
        assert second.get(f"/api/scout/participants/{participant}").json()["max_rounds"] == 3
        assert second.post(url, json=feedback_for(view, created["question"])).status_code == 200
    second.app.state.database.close()


def test_a_log_that_no_longer_replays_as_it_was_shown_is_damaged(client, tmp_path, howwhy):
    created = create(client)
    participant = created["participant"]
    view = client.get(f"/api/scout/participants/{participant}/round").json()
    body = feedback_for(view, created["question"])
    assert client.post(f"/api/scout/participants/{participant}/round", json=body).status_code == 200
    database = client.app.state.database
    (payload,) = database.read("SELECT payload FROM events WHERE participant = ?", (participant,))
    logged = json.loads(payload[0])
    assert logged["shown"]["proposal"] == [p["plan"] for p in view["proposals"]]
    logged["shown"]["proposal"] = ["resource"] * 3  # as if the game driver had changed
    with database.transaction():
        database.execute(
            "UPDATE events SET payload = ? WHERE participant = ?", (json.dumps(logged), participant)
        )
    other = create(client)["participant"]  # an intact participant, exported as before
    code, _, err = howwhy(
        "participants", "export", "--data", str(tmp_path / "data"), "--study", "scout",
        "--out", str(tmp_path / "games.jsonl"), "--include-unfinished",
    )  # fmt: skip
    assert code == 0 and "1 participants left out" in err, err
    (entry,) = json.loads((tmp_path / "games.jsonl.damaged.json").read_text())["damaged"]
    assert entry["participant"] == participant
    assert "round 1: the game replays as" in entry["reason"] and "differs" in entry["reason"]
    assert participant not in (tmp_path / "games.jsonl").read_text()
    # the server marks them damaged too, and still serves everyone else
    client.app.state.scout.players.pop(participant, None)  # as after a restart
    state = client.get(f"/api/scout/participants/{participant}/round")
    assert state.status_code == 409 and state.json()["status"] == "damaged"
    assert client.get(f"/api/scout/participants/{other}/round").status_code == 200
    summary = client.get("/api/admin/summary", headers={"Authorization": f"Bearer {TOKEN}"}).json()
    assert summary["scout"]["damaged"] == 1
    assert summary["scout"]["damaged_participants"][0]["participant"] == participant


async def _concurrent_games(url: str, participants: int) -> dict:
    """``participants`` commanders at once; each sends every round twice at the same time
    (two tabs): exactly one is acknowledged, the other gets 409."""
    async with httpx.AsyncClient(base_url=url, timeout=120) as client:
        created = await asyncio.gather(
            *(client.post("/api/scout/participants", json={}) for _ in range(participants))
        )
        assert all(r.status_code == 201 for r in created)

        async def commander(info):
            participant, sent = info["participant"], []
            path = f"/api/scout/participants/{participant}/round"
            view = (await client.get(path)).json()
            while not view["finished"]:
                body = feedback_for(view, info["question"], len(sent))
                a, b = await asyncio.gather(
                    client.post(path, json=body), client.post(path, json=body)
                )
                assert sorted([a.status_code, b.status_code]) == [200, 409], (a.text, b.text)
                sent.append(body)
                view = (a if a.status_code == 200 else b).json()
            return participant, sent

        return dict(await asyncio.gather(*(commander(r.json()) for r in created)))


def test_concurrent_commanders_each_get_every_round_once(tmp_path):
    app = create_app(tmp_path / "data", admin_token=TOKEN, seed=7, scout_rounds=ROUNDS)
    server = serve_in_thread(app)
    url = next(server)
    try:
        sent = run_async(_concurrent_games(url, 8))
    finally:
        next(server, None)
    database = open_database(tmp_path / "data")
    records = scout_game_records(database, include_unfinished=True)
    database.close()
    for participant, rounds in sent.items():
        game = [r for r in records if r["participant"] == participant]
        assert [r["round"] for r in game] == [b["round"] for b in rounds]
        assert [r["feedback"] for r in game] == [
            None if b["accept"] is None else [int(a) for a in b["accept"]] for b in rounds
        ]
    # unfinished (no survey) games are left out by default
    database = open_database(tmp_path / "data")
    assert scout_game_records(database) == []
    database.close()


def test_the_export_is_the_log_scout_analyze_reads_as_human_data(client, tmp_path, howwhy):
    for _ in range(6):
        created = create(client)
        play(client, created["participant"], created["question"])
        assert answer_survey(client, created["participant"]).status_code == 200
    create(client)  # unfinished: not exported
    out = tmp_path / "games.jsonl"

    def export(*extra):
        data = str(tmp_path / "data")
        return howwhy(
            "participants", "export", "--data", data, "--study", "scout", "--out", str(out), *extra
        )

    code, _, err = export()
    assert code == 0, err
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert len({r["participant"] for r in lines}) == 6 and "of 6 participants" in err
    assert all(r["source"] == "human" and r["synthetic"] is False for r in lines)
    code, stdout, err = howwhy("scout", "analyze", str(out), "--json")
    assert code == 0, err
    result = json.loads(stdout)
    assert result["data"] == "human"
    assert result["n"] == {"proposal": 2, "explanation": 2, "ritualized": 2}
    assert set(result["l2"]) == {"proposal", "explanation", "ritualized"}
    assert all(len(curve) == 10 for curve in result["l2"].values())
    # the end-of-game questionnaire, per format (H4, H5)
    assert result["survey"] == {g: {k: 5.0 for k in sorted(SURVEY)} for g in result["n"]}
    assert result["satisfaction"]["proposal"] is None
    assert result["satisfaction"]["explanation"] in (None, 3.0)  # None: nothing proposed
    code, _, err = export("--format", "csv")
    assert code == 2 and "jsonl only" in err
