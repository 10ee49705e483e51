"""Every participant-facing template (explanations, proposals, status) over generated game states:
no zero-valued clauses, nouns that agree with their numbers, and only places the map shows."""

import re

import numpy as np
import pytest

from howwhy.models.explanation import full_forms, render, ritualized_forms
from howwhy.sims.scout import GameConfig, execute_round, joint_plans, new_game
from howwhy.sims.scout.names import DEVICE, RESOURCE, SUBGOALS, UNKNOWN
from howwhy.studies.participants.scout import Player, status_panel
from howwhy.studies.scout.game import explain_proposals, map_json, proposal_places

NOUNS = r"(?:rounds?|suspicious devices?|devices?|tiles?|resources?)"
ZERO = re.compile(rf"(?<![\d.])0(?:\.0+)? (?:more |fewer )?{NOUNS}\b|\babout 0(?:\.0+)?(?![\d.])")
NUMBER_NOUN = re.compile(
    r"(?<![\d.])(\d+(?:\.\d+)?) (?:more |fewer )?(round|suspicious device|device|tile|resource)"
    r"(s?)\b"
)
COORDINATES = re.compile(r"\(\s*\d+\s*,\s*\d+\s*\)|\b(?:row|column|col)\s+\d+|its position")
SQUARE = re.compile(r"(suspicious device in|resource in|unknown area near) square (\d+) on the map")


def wording_problems(text: str) -> list[str]:
    """Zero-valued clauses and number-agreement errors in ``text``."""
    problems = [f"zero clause {m.group(0)!r}" for m in ZERO.finditer(text)]
    for match in NUMBER_NOUN.finditer(text):
        number, noun, plural = match.groups()
        if (number == "1") == bool(plural):
            problems.append(f"agreement {match.group(0)!r}")
    return problems


def place_problems(text: str, scout: int, proposals: list[dict], seen: dict) -> list[str]:
    """Places ``text`` names that the page's map (``seen``: ``map_json``, with the proposals'
    marked squares) does not show."""
    problems = [f"coordinates {m.group(0)!r}" for m in COORDINATES.finditer(text)]
    tiles = np.array(seen["tiles"])
    for what, number in SQUARE.findall(text):
        target = proposals[int(number) - 1]["target"] if int(number) <= len(proposals) else None
        if int(number) != scout or target is None:
            problems.append(f"square {number} is not marked for scout {scout}")
            continue
        r, c = target
        if what.startswith("suspicious device") and (
            tiles[r, c] != DEVICE or [r, c] in seen["investigated"]
        ):
            problems.append(f"no device to investigate in square {number}")
        if what.startswith("resource") and tiles[r, c] != RESOURCE:
            problems.append(f"no resource in square {number}")
        window = tiles[max(r - 2, 0) : r + 3, max(c - 2, 0) : c + 3]
        if what.startswith("unknown") and not (window == UNKNOWN).any():
            problems.append(f"no unknown area near square {number}")
    if "square" in text and not SQUARE.search(text):
        problems.append("a square named in other words")
    if re.search(r"\baround scout (\d+)\b", text) and not 1 <= scout <= len(seen["scouts"]):
        problems.append(f"no scout {scout} on the map")
    return problems


def generated_states(n_games=50, rounds=12, seed=0):
    """Game states along games whose scouts pursue random sub-goals (seeded)."""
    rng = np.random.default_rng(seed)
    config = GameConfig()
    for _ in range(n_games):
        state = new_game(config, int(rng.integers(2**31)))
        executed = None
        for _ in range(int(rng.integers(1, rounds))):
            yield state, executed, rng
            if state.done:
                break
            executed = rng.integers(0, len(SUBGOALS), config.n_scouts)
            execute_round(state, executed)


def test_every_template_over_generated_states():
    plans = joint_plans(3)
    forms = np.vstack([ritualized_forms(), full_forms()])
    texts, states, found, covered = 0, 0, [], set()
    for k, (state, executed, rng) in enumerate(generated_states()):
        theta = rng.dirichlet(np.ones(4))
        # forecasts whose gains range from nothing (stated as 0) to several units
        scale = 10 ** rng.uniform(-4, -0.7)
        fbar = rng.uniform(0, 1, (1, 4)) + scale * rng.normal(size=(len(plans), 4))
        proposal = plans[rng.integers(len(plans))]
        places = proposal_places(state, proposal)
        proposals = [{"target": None if p.target is None else list(p.target)} for p in places]
        seen = map_json(state)
        explanations = explain_proposals(state, theta, fbar, plans, places, forms[k % len(forms)])
        states += 1
        for explanation in explanations:
            text = render(explanation)
            covered.add(explanation.proposal.heading)
            covered.add("no square" if explanation.proposal.target is None else "square")
            covered.update(f"amount {abs(a):g}" for a, _ in explanation.stated().values())
            if explanation.observation is not None:
                covered.update(f"seen {n}" for n in explanation.observation)
            found += wording_problems(text)
            found += place_problems(text, explanation.proposal.scout, proposals, seen)
            texts += 1
        last = None
        if executed is not None:
            last = {"round": state.round, "executed": [SUBGOALS[g] for g in executed]}
        panel = status_panel(state, state.score(theta), last)
        for line in [panel["score"], panel["moves"], *(row["text"] for row in panel["fluents"])]:
            found += wording_problems(line) + place_problems(line, 1, proposals, seen)
            texts += 1
        left = state.config.max_rounds - state.round
        assert panel["fluents"][0]["text"] == f"{left} of {state.config.max_rounds} rounds left"
        assert (last is None) == panel["moves"].startswith("No moves yet")
    assert states >= 300 and texts > 1500
    # the states reach every heading and the amounts the wording must handle: 0, 1, many
    wanted = {"destination", "device", "resource", "frontier", "square", "no square"}
    assert wanted | {"amount 0", "amount 1", "amount 0.1", "seen 0", "seen 1"} <= covered
    assert not found, found[:10]


def test_the_first_screen_shows_what_has_happened():
    """Round 1: no moves yet, every count from the state, no sub-goal claimed as reached."""
    plan = {
        "format": "explanation",
        "question": "value",
        "theta_star": [0.55, 0.15, 0.15, 0.15],
        "map_seed": 0,
        "team_seed": 1,
        "max_rounds": 4,
    }
    player = Player("p1", plan)
    view = player.round_view()
    panel = view["panel"]
    assert panel["moves"] == "No moves yet: the scouts are at the base."
    assert panel["score"] == f"Score if the game ended now: {view['score']['total']:.1f}"
    assert [row["text"] for row in panel["fluents"]][:2] == [
        "4 of 4 rounds left",
        "0 of 8 investigated",
    ]
    seen = view["map"]
    for proposal in view["proposals"]:
        text = proposal["explanation"]
        assert not wording_problems(text), text
        assert not place_problems(text, proposal["scout"], view["proposals"], seen), text
    player.play({"round": 1, "accept": [True] * len(view["proposals"]) or None, "rating": 3,
                 "answer": [0.25] * 4})  # fmt: skip
    assert player.round_view()["panel"]["moves"].startswith("Last round (1): scout 1 went ")


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("Scout 1: we can go, because it saves about 0 rounds on the way", "zero clause"),
        ("we have seen 0 suspicious devices and 1 resources", "zero clause"),
        ("we have seen 1 resources", "agreement"),
        ("it reveals about 1 more tiles", "agreement"),
        ("it reveals about 3 more tile", "agreement"),
    ],
)
def test_the_checks_catch_what_the_old_wording_said(text, problem):
    assert any(p.startswith(problem) for p in wording_problems(text))


def test_the_place_check_catches_coordinates_and_unmarked_squares():
    seen = {"tiles": [[0] * 20] * 20, "investigated": [], "scouts": [[19, 19]] * 3}
    old = "Scout 1: we can investigate the suspicious device near (17, 19)."
    assert place_problems(old, 1, [{"target": None}], seen) == ["coordinates '(17, 19)'"]
    unmarked = "Scout 1: we can investigate the suspicious device in square 1 on the map."
    assert place_problems(unmarked, 1, [{"target": None}], seen)
    assert place_problems(unmarked, 1, [{"target": [3, 4]}], seen) == [
        "no device to investigate in square 1"
    ]
