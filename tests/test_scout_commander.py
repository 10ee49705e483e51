"""The Bayesian commander's fluent posterior, the exact grid posterior over theta, the
round-by-round game driver (replay), the horizon / update variants and the log's source."""

import json

import numpy as np
import pytest

from howwhy.inference.tom import (
    GridPosterior,
    ToMConfig,
    clause_weights,
    conditional_fluents,
    linear_gaussian_draws,
    linear_gaussian_posterior,
    simplex_grid,
)
from howwhy.models.explanation import Explanation, FluentClause, Proposal
from howwhy.sims.scout import GameConfig, joint_plans
from howwhy.studies.scout.commander import BayesianPerception, SyntheticCommander, fluent_posterior
from howwhy.studies.scout.game import ScoutGame, TeamSettings, play_game

PLANS = joint_plans(3)
# Games in these tests stop after 8 rounds: the rules are the same, the tests 5 times faster.
SHORT = GameConfig(max_rounds=8)


def test_one_direct_observation_is_the_gaussian_conjugate_update():
    # x ~ N(m, s^2), y = x_2 + e, e ~ N(0, r^2): mean (m/s^2 + y/r^2) / (1/s^2 + 1/r^2)
    mean, variance = np.array([0.1, 0.2, 0.3]), np.array([0.04, 0.01, 0.09])
    weights, y, r2 = np.array([[0.0, 0.0, 1.0]]), np.array([0.5]), np.array([0.01])
    post_mean, post_cov = linear_gaussian_posterior(mean, variance, weights, y, r2)
    precision = 1 / 0.09 + 1 / 0.01
    assert post_mean[2] == pytest.approx((0.3 / 0.09 + 0.5 / 0.01) / precision)
    assert post_cov[2, 2] == pytest.approx(1 / precision)
    np.testing.assert_allclose(post_mean[:2], mean[:2])  # unobserved, independent: unchanged
    np.testing.assert_allclose(np.diag(post_cov)[:2], variance[:2])


def test_a_linear_observation_matches_the_information_form():
    rng = np.random.default_rng(3)
    mean, variance = rng.normal(size=6), rng.uniform(0.1, 1.0, size=6)
    weights, y, r2 = rng.normal(size=(2, 6)), rng.normal(size=2), np.array([0.2, 0.5])
    post_mean, post_cov = linear_gaussian_posterior(mean, variance, weights, y, r2)
    precision = np.diag(1 / variance) + weights.T @ np.diag(1 / r2) @ weights
    covariance = np.linalg.inv(precision)
    np.testing.assert_allclose(post_cov, covariance, atol=1e-10)
    np.testing.assert_allclose(post_mean, covariance @ (mean / variance + weights.T @ (y / r2)))
    draws = linear_gaussian_draws(mean, variance, weights, y, r2, rng, 40000)
    np.testing.assert_allclose(draws.mean(0), post_mean, atol=0.03)
    np.testing.assert_allclose(np.cov(draws.T), covariance, atol=0.03)


def test_an_unstated_fluent_keeps_its_prior_and_a_stated_one_is_pinned():
    rng = np.random.default_rng(0)
    fbar = rng.uniform(0, 0.5, size=(64, 4))
    weights = clause_weights(np.full(4, 0.25), fbar, PLANS, np.array([1, 2, 0]))
    stated = np.full((3, 4), np.nan)
    stated[:, 1] = weights @ fbar[:, 1]  # the devices clause of every scout, exactly
    resolution = np.full((3, 4), 1e-3)
    prior_mean, prior_var = fbar + 0.05, np.full((64, 4), 0.05**2)
    mean, variance, _ = fluent_posterior(prior_mean, prior_var, weights, stated, resolution)
    np.testing.assert_allclose(mean[:, [0, 2, 3]], prior_mean[:, [0, 2, 3]])
    np.testing.assert_allclose(variance[:, 0], prior_var[:, 0])
    np.testing.assert_allclose(weights @ mean[:, 1], stated[:, 1], atol=1e-3)
    assert (variance[:, 1] <= prior_var[:, 1] + 1e-15).all() and variance[:, 1].min() < 0.05**2


def test_clause_weights_give_the_stated_gain_of_eq_4_4():
    rng = np.random.default_rng(1)
    fbar, theta = rng.uniform(0, 0.5, size=(64, 4)), np.array([0.1, 0.4, 0.1, 0.4])
    proposal = np.array([3, 1, 0])
    _, inside, outside, _ = conditional_fluents(theta, fbar, PLANS)
    gain = inside[np.arange(3), proposal] - outside[np.arange(3), proposal]
    np.testing.assert_allclose(clause_weights(theta, fbar, PLANS, proposal) @ fbar, gain)


def test_the_reader_takes_the_stated_numbers_and_their_precision_in_fluent_units():
    theta = np.array([0.1, 0.4, 0.1, 0.4])
    game = ScoutGame("explanation", theta, 3, 4)
    view = game.view()
    place = Proposal(1, "destination", "destination")
    clauses = (FluentClause("time", -2, 0), FluentClause("devices", -1.5, 1))
    view.explanations = [Explanation(place, clauses)] + [Explanation(place)] * 2
    stated, resolution = SyntheticCommander(theta, 1, kind="bayesian")._read(view)
    np.testing.assert_allclose(stated[0, :2], [-2 / 60, -1.5 / 8])
    np.testing.assert_allclose(resolution[0, :2], [1 / 60, 0.1 / 8])
    assert np.isnan(stated[0, 2:]).all() and np.isnan(stated[1:]).all()


def test_the_bayesian_commander_plays_deterministically_from_what_it_is_shown():
    theta = [0.1, 0.4, 0.1, 0.4]
    games = [
        play_game(
            SyntheticCommander(theta, 7, kind="bayesian", question="value"),
            group,
            theta,
            3,
            4,
            question="value",
        )
        for group in ("proposal", "explanation", "explanation")
    ]
    assert games[1] == games[2]
    assert games[0][-1]["done"] and games[1][-1]["done"]
    assert all(set(r["feedback"] or []) <= {0, 1} for g in games for r in g)


def test_explanations_narrow_the_bayesian_commanders_posterior():
    theta = np.array([0.1, 0.4, 0.1, 0.4])
    game = ScoutGame("explanation", theta, 3, 4)
    view = game.view()
    assert view.proposal is not None and view.explanations
    told = SyntheticCommander(theta, 1, kind="bayesian", perception=BayesianPerception())
    _, told_var = told.posterior(view)
    view.explanations = None  # the same round, shown without the explanation
    blind = SyntheticCommander(theta, 1, kind="bayesian")
    _, blind_var = blind.posterior(view)
    assert (told_var <= blind_var + 1e-12).all() and told_var.sum() < blind_var.sum()


def test_the_grid_posterior_matches_importance_sampling_of_the_same_density():
    rng = np.random.default_rng(2)
    rounds = [(rng.uniform(0, 0.3, size=(64, 4)), PLANS[rng.integers(64)]) for _ in range(5)]
    truth = np.array([0.05, 0.6, 0.05, 0.3])
    posterior = GridPosterior(4, 30)
    samples = rng.dirichlet(np.ones(4), size=30_000)
    log_w = np.zeros(len(samples))
    for fbar, proposal in rounds:
        logits = 100 * fbar @ truth
        p = np.exp(logits - logits.max())
        member = PLANS == proposal
        feedback = (rng.random(3) < (p / p.sum()) @ member).astype(int)
        posterior.observe(fbar, PLANS, proposal, feedback)
        logits = 100 * samples @ fbar.T
        q = np.exp(logits - logits.max(1, keepdims=True))
        marginal = np.clip((q / q.sum(1, keepdims=True)) @ member, 1e-6, 1 - 1e-6)
        log_w += np.log(np.where(feedback == 1, marginal, 1 - marginal)).sum(1)
    w = np.exp(log_w - log_w.max())
    reference = (w / w.sum()) @ samples
    np.testing.assert_allclose(posterior.mean(), reference, atol=0.02)
    delta = posterior.expected_change(rounds[0][0], PLANS)
    assert delta.shape == (64,) and (delta >= 0).all()


def test_the_simplex_grid_covers_the_simplex():
    grid = simplex_grid(4, 10)
    assert len(grid) == 286 and np.allclose(grid.sum(1), 1) and (grid >= 0).all()
    np.testing.assert_allclose(grid.mean(0), 0.25)  # the flat prior's mean


def commander_rounds(game: ScoutGame, commander: SyntheticCommander):
    """A synthetic commander's feedback of every round, applied through ``apply``."""
    while not game.finished:
        view = game.view()
        payload = game.round_json()
        assert payload["finished"] is False and payload["round"] == game.round
        accept = None
        assert len(payload["proposals"]) == (0 if view.proposal is None else 3)
        if view.proposal is not None:
            accept = [bool(a) for a in commander.feedback(view)]
        rating = 4 if "rating" in payload["ask"] else None
        answer = [0.25, 0.25, 0.25, 0.25] if "value" in payload["ask"] else None
        game.apply(
            {"round": payload["round"], "accept": accept, "rating": rating, "answer": answer}
        )


def test_replaying_the_feedback_log_rebuilds_the_game_exactly():
    args = ("ritualized", [0.1, 0.4, 0.1, 0.4], 5, 6)
    kwargs = {"participant": "p1", "question": "value", "source": "human", "config": SHORT}
    game = ScoutGame(*args, **kwargs)
    commander_rounds(game, SyntheticCommander(args[1], 3))
    assert game.finished and game.round_json() == {"round": len(game.records), "finished": True}
    again = ScoutGame.replay(game.feedback_log(), *args, **kwargs)
    assert again.records == game.records
    np.testing.assert_array_equal(again.state.positions, game.state.positions)
    np.testing.assert_array_equal(again.state.known, game.state.known)
    np.testing.assert_allclose(again.team.theta, game.team.theta)
    np.testing.assert_allclose(again.team.chooser.alpha, game.team.chooser.alpha)
    from_records = ScoutGame.replay(game.records, *args, **kwargs)  # a log's records also do
    assert from_records.records == game.records
    assert all(r["source"] == "human" and not r["synthetic"] for r in game.records)


def test_a_half_played_game_replays_to_the_same_next_round():
    args = ("explanation", [0.4, 0.2, 0.2, 0.2], 2, 9)
    game = ScoutGame(*args, question="behavior")
    for _ in range(3):
        rating = 3 if "rating" in game.asks() else None
        accept = None if game.view().proposal is None else [True, False, True]
        game.apply({"accept": accept, "rating": rating, "answer": ["frontier"] * 3})
    again = ScoutGame.replay(game.feedback_log(), *args, question="behavior")
    assert again.round_json() == game.round_json()
    assert game.records[0]["answer"] == {"behavior": ["explore"] * 3}


def test_play_game_is_the_driver_with_a_commander():
    theta = [0.25, 0.25, 0.25, 0.25]
    records = play_game(SyntheticCommander(theta, 3), "ritualized", theta, 5, 6, config=SHORT)
    game = ScoutGame.replay(
        records, "ritualized", theta, 5, 6, synthetic=True, source="synthetic", config=SHORT
    )
    assert game.records == records


@pytest.mark.parametrize(
    "feedback, message",
    [
        ({"accept": [True, True]}, "accept must be 3 booleans"),
        ({"accept": [1.0, 0, 1]}, "accept must be 3 booleans"),
        ({"accept": [True] * 3, "rating": 6}, "rating must be a whole number 1-5"),
        ({"accept": [True] * 3, "rating": 4, "answer": [0.5, 0.5, 0.5, 0.5]}, "summing to 1"),
        ({"accept": [True] * 3, "rating": 4, "answer": None}, "non-negative numbers"),
        ({"round": 2, "accept": [True] * 3}, "is not the current round 1"),
        ({"accept": [True] * 3, "colour": 1}, "unknown feedback key 'colour'"),
    ],
)
def test_a_bad_round_is_refused_and_changes_nothing(feedback, message):
    game = ScoutGame("explanation", [0.1, 0.4, 0.1, 0.4], 3, 4, question="value")
    before = json.dumps(game.round_json())
    with pytest.raises(ValueError, match=message):
        game.apply(feedback)
    assert json.dumps(game.round_json()) == before and game.records == []


def test_the_round_payload_shows_the_map_as_the_commander_sees_it():
    game = ScoutGame("explanation", [0.1, 0.4, 0.1, 0.4], 3, 4, question="behavior")
    payload = json.loads(json.dumps(game.round_json()))  # JSON-able
    assert set(payload) == {"round", "map", "proposals", "ask", "finished"}
    view = payload["map"]
    assert view["size"] == 20 and len(view["tiles"]) == 20 and view["base"] == [19, 19]
    assert view["tiles"][0][0] == -1  # the destination is not seen yet
    assert len(view["scouts"]) == 3 and view["destination"] == [0, 0]
    assert payload["ask"] == ["rating", "behavior"]
    assert [p["scout"] for p in payload["proposals"]] == [1, 2, 3]
    assert all(p["explanation"].startswith(f"Scout {p['scout']}") for p in payload["proposals"])


def test_the_receding_horizon_and_the_posterior_update_play_a_game():
    theta = [0.1, 0.4, 0.1, 0.4]
    for settings in (TeamSettings(horizon="end"), TeamSettings(update="posterior")):
        commander = SyntheticCommander(theta, 1, settings=settings)
        records = play_game(commander, "proposal", theta, 3, 4, settings=settings, config=SHORT)
        assert records[-1]["done"]
        assert np.isclose(sum(records[-1]["theta_bar"]), 1.0)
    with pytest.raises(ValueError, match="horizon must be a positive number of rounds or 'end'"):
        TeamSettings(horizon=0)
    with pytest.raises(ValueError, match="update must be one of gradient, posterior"):
        TeamSettings(update="laplace")
    assert TeamSettings().tom == ToMConfig()


def test_analyze_labels_a_log_of_people_human(tmp_path, capsys):
    from howwhy.studies.cli.main import main

    theta = [0.1, 0.4, 0.1, 0.4]
    lines = []
    for group in ("proposal", "explanation"):
        for seed in (1, 2):
            game = ScoutGame(group, theta, seed, seed, participant=f"{group}{seed}", config=SHORT)
            commander_rounds(game, SyntheticCommander(theta, seed))
            lines += [json.dumps(r) for r in game.records]
    log = tmp_path / "games.jsonl"
    log.write_text("\n".join(lines) + "\n")
    assert main(["scout", "analyze", str(log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["data"] == "human"
    log.write_text("\n".join(lines[:-1] + [lines[-1].replace('"human"', '"terminal"')]) + "\n")
    assert main(["scout", "analyze", str(log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["data"] == "logged games"
    log.write_text(lines[0].replace('"human"', '"martian"') + "\n")
    assert main(["scout", "analyze", str(log), "--json"]) == 2
    assert "line 1: source 'martian' is not one of" in capsys.readouterr().err
