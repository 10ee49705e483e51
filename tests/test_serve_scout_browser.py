"""The scout game's page in a real browser (Chromium through Playwright; fixtures in conftest):
a participant of each explanation format consents, passes the familiarisation questions, plays
a short game (`--scout-rounds 3`) to its end by accepting and rejecting proposals, rating and
answering their question, reloads mid-game and continues, answers the survey and sees the
debrief; one who misses a familiarisation question is removed from the study."""

from __future__ import annotations

import os

import httpx
import pytest
from test_serve_browser import serve_in_thread

from howwhy.studies.participants.app import create_app
from howwhy.studies.participants.scout import FAMILIARISATION, SURVEY
from howwhy.studies.participants.study_file import StudySettings
from howwhy.studies.scout.names import GROUPS

ROUNDS = 3


@pytest.fixture(scope="module")
def scout_server(tmp_path_factory):
    app = create_app(
        tmp_path_factory.mktemp("scout") / "data", admin_token="t", seed=2, scout_rounds=ROUNDS
    )
    server = serve_in_thread(app)
    url = next(server)
    yield url, app
    next(server, None)


def wait_for_round(page, round_: int) -> None:
    page.wait_for_selector(
        f'body[data-ready="1"][data-round="{round_}"]',
        timeout=120_000,  # a round runs algorithm 1 on the server: slow on a loaded machine
    )


def play_round(page, round_: int) -> None:
    """Accept the odd scouts and reject the others, rate 4, answer, send."""
    cards = page.locator(".proposal")
    for k in range(cards.count()):
        choice = "1" if k % 2 == 0 else "0"
        cards.nth(k).locator(f'button[data-accept="{choice}"]').click()
    if page.is_visible("#rating"):
        page.click('#rating-choices button[data-rating="4"]')
    if page.is_visible("#question-value"):
        # drag "time" to 70%: the other sliders give way and the four stay at 100
        page.evaluate(
            "() => { const s = document.querySelector('[data-fluent=\"time\"]');"
            " s.value = 70; s.dispatchEvent(new Event('input')); }"
        )
        shown = [page.inner_text(f'[data-shown="{f}"]') for f in ("time", "devices")]
        assert shown[0] == "70%" and shown[1] == "10%"
    if page.is_visible("#question-behavior"):
        for scout in (1, 2, 3):
            page.select_option(f'select[data-predict="{scout}"]', "frontier")
    assert page.is_enabled("#send-round")
    page.click("#send-round")


@pytest.mark.parametrize("group", GROUPS)
def test_a_commander_plays_a_short_game_to_its_end(page, scout_server, group):
    url, app = scout_server
    study = app.state.scout
    # steer the assignment to this format: a study whose only open cell is this one
    question = "value" if group != "explanation" else "behavior"
    study.enrolment.settings = StudySettings("scout", targets={f"{group}-{question}": 10})

    page.goto(url + "/scout")
    page.click("#agree")
    page.wait_for_selector("#instructions:not([hidden])")
    text = page.inner_text("#instructions")
    assert (group != "proposal") == ("explanation of why" in text)
    assert ("sliders" in text) == (question == "value")
    page.click("#begin")
    page.wait_for_selector("#familiarisation:not([hidden])")
    assert page.is_disabled("#send-familiarisation")
    for key, item in FAMILIARISATION.items():
        page.check(f'fieldset[data-question="{key}"] input[value="{item["answer"]}"]')
    page.click("#send-familiarisation")
    wait_for_round(page, 1)
    participant = page.evaluate("localStorage.getItem('howwhy.scout.participant')")
    created = httpx.get(f"{url}/api/scout/participants/{participant}").json()
    assert (created["format"], created["question"]) == (group, question)
    # the map shows what the scouts have seen: some tiles, not all; three scouts, base, goal
    assert page.locator('rect[data-tile="unknown"]').count() > 0
    assert page.locator('rect[data-tile="free"]').count() > 0
    assert page.locator("g.scout").count() == 3
    assert page.is_visible("#base") and page.is_visible("#destination")
    assert page.locator("#theta .bar").count() == 4

    rounds_seen = 0
    for round_ in range(1, ROUNDS + 1):
        view = httpx.get(f"{url}/api/scout/participants/{participant}/round").json()
        if view["finished"]:
            break
        assert page.locator(".proposal").count() == len(view["proposals"])
        explained = page.locator(".proposal .explanation").count()
        assert (explained > 0) == (group != "proposal" and bool(view["proposals"]))
        assert page.is_visible("#rating") == ("rating" in view["ask"])
        # each proposal's target square is drawn, numbered like the scout its words name
        marked = [p["scout"] for p in view["proposals"] if p["target"] is not None]
        assert page.locator("rect.target").count() == len(marked)
        for scout in marked:
            assert page.locator(f'rect.target[data-scout="{scout}"]').count() == 1
        assert page.inner_text("#last-moves") == view["panel"]["moves"]
        if round_ == 1:  # the first screen says what has happened: nothing yet
            assert page.inner_text("#last-moves").startswith("No moves yet")
            assert page.inner_text("#score").startswith("Score if the game ended now: ")
            assert "rounds left" in page.inner_text("#fluents")
        keep = os.environ.get("HOWWHY_SCREENSHOT_DIR")
        if keep and round_ == 2 and group == "explanation":  # how the README's image is made
            page.locator("main").screenshot(path=os.path.join(keep, "scout_participant.png"))
        play_round(page, round_)
        rounds_seen += 1
        if round_ == 1:  # reload mid-game: the page continues at the server's round
            wait_for_round(page, 2)
            page.reload()
            wait_for_round(page, 2)
            assert page.is_visible("#play") and not page.is_visible("#consent")
        elif round_ < ROUNDS:
            wait_for_round(page, round_ + 1)
    page.wait_for_selector("#survey:not([hidden])", timeout=120_000)
    for key in SURVEY:
        page.check(f'fieldset[data-item="{key}"] input[value="6"]')
    page.click("#send-survey")
    page.wait_for_selector("#debrief:not([hidden])")
    assert page.inner_text("#code") == participant
    page.reload()
    page.wait_for_selector("#debrief:not([hidden])")

    info = httpx.get(f"{url}/api/scout/participants/{participant}").json()
    assert info["finished"] is True and rounds_seen >= 1
    game = study.players[participant]
    assert game.survey == {key: 6 for key in SURVEY}
    assert all(r["feedback"] is None or r["feedback"][0] == 1 for r in game.game.records)
    if question == "behavior":
        assert all(r["answer"] == {"behavior": ["explore"] * 3} for r in game.game.records)
    else:
        assert all(r["answer"]["value"][0] == 0.7 for r in game.game.records)
    if group != "proposal":
        rated = [r["satisfaction"] for r in game.game.records if r["proposal"] is not None]
        assert rated and set(rated) == {4}
    assert page.console_errors == [] and page.failed_requests == []
    assert page.evaluate("document.documentElement.scrollWidth") <= 1280


def test_a_commander_who_misses_a_familiarisation_question_is_removed(page, scout_server):
    url, app = scout_server
    page.goto(url + "/scout")
    page.click("#agree")
    page.click("#begin")
    page.wait_for_selector("#familiarisation:not([hidden])")
    for key, question in FAMILIARISATION.items():
        wrong = next(c for c in question["choices"] if c != question["answer"])
        choice = wrong if key == "who_knows" else question["answer"]
        page.check(f'fieldset[data-question="{key}"] input[value="{choice}"]')
    page.click("#send-familiarisation")
    page.wait_for_selector("#excluded:not([hidden])")
    participant = page.evaluate("localStorage.getItem('howwhy.scout.participant')")
    assert page.inner_text("#excluded-code") == participant
    page.reload()
    page.wait_for_selector("#excluded:not([hidden])")
    view = httpx.get(f"{url}/api/scout/participants/{participant}/round").json()
    refused = httpx.post(
        f"{url}/api/scout/participants/{participant}/round",
        json={"round": 1, "accept": None, "rating": None, "answer": None},
    )
    assert view["round"] == 1 and refused.status_code == 409
    assert "excluded" in refused.json()["error"]
    assert page.console_errors == [] and page.failed_requests == []
