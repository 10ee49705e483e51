"""`howwhy scout`: play from stdin with a JSON Lines log, the study's --json, log analysis."""

import io
import json

import numpy as np
import pytest

from howwhy.studies.cli.main import main
from howwhy.studies.scout.analysis import analyze, behavior_accuracy, l2_at_deciles, split_games
from howwhy.studies.scout.game import ROUND_KEYS


def record(participant, group, round_, theta_bar, theta_star=(0.25, 0.25, 0.25, 0.25), **extra):
    return {
        "participant": participant,
        "group": group,
        "round": round_,
        "theta_star": list(theta_star),
        "theta_bar": list(theta_bar),
        "executed": ["destination"] * 3,
        "score": 50.0,
        **extra,
    }


def test_play_reads_answers_from_stdin_and_logs_every_round(tmp_path, monkeypatch, capsys):
    log = tmp_path / "game.jsonl"
    answers = "maybe\n" + "yny\n4\n" * 80  # one bad answer first: it is asked again
    monkeypatch.setattr("sys.stdin", io.StringIO(answers))
    assert main(["scout", "play", "--seed", "2", "--log", str(log)]) == 0
    out = capsys.readouterr().out
    assert "need 3 letters, each y or n" in out and "game over after" in out
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert records and all(set(ROUND_KEYS) <= set(r) for r in records)
    assert records[-1]["done"] and not records[-1]["synthetic"]
    proposed = [r for r in records if r["proposal"]]
    assert proposed and all(r["feedback"] == [1, 0, 1] and r["satisfaction"] == 4 for r in proposed)
    assert main(["scout", "analyze", str(log), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert len(payload["l2"]["explanation"]) == 10 and payload["data"] == "logged games"


def test_play_stops_cleanly_when_stdin_ends(monkeypatch, capsys):
    monkeypatch.setattr("sys.stdin", io.StringIO("yyy\n"))
    assert main(["scout", "play", "--format", "proposal", "--question", "value"]) == 0
    assert "game stopped" in capsys.readouterr().out


def test_study_runs_the_registered_study_with_its_options(tmp_path, capsys):
    out, log = tmp_path / "run", tmp_path / "games.jsonl"
    argv = ["scout", "study", "--participants", "2", "--commander", "cooperative"]
    argv += ["--workers", "1", "--out", str(out), "--log", str(log), "--quiet", "--json"]
    assert main(argv) == 0
    payload = json.loads(capsys.readouterr().out)
    assert set(payload["l2"]) == {"proposal", "explanation", "ritualized"}
    assert all(len(v) == 10 for v in payload["l2"].values())
    tests = payload["ttests"]["explanation_vs_proposal"]
    assert len(tests) == 10 and all(set(t) == {"t", "p"} for t in tests)
    assert payload["data"] == "synthetic"
    # the options reached the study through ctx.options, and the run folder is the usual one
    assert payload["participants_per_format"] == 2 and payload["commander"] == "cooperative"
    assert payload == json.loads((out / "scout-alignment" / "results.json").read_text())
    config = json.loads((out / "config.json").read_text())["options"]
    assert config["study_options"] == {"participants": 2, "commander": "cooperative"}
    assert log.read_text() == (out / "scout-alignment" / "games.jsonl").read_text()
    assert main(["scout", "analyze", str(log)]) == 0
    assert (
        "L2(thetabar, theta*) by percent of game (SYNTHETIC commanders)" in capsys.readouterr().out
    )


def test_the_study_library_names_its_parameters_not_cli_flags():
    from howwhy.studies.scout.alignment import study_arguments

    with pytest.raises(ValueError, match=r"^participants must be at least 2 per format, got 1"):
        study_arguments(1, 0)
    with pytest.raises(ValueError, match=r"^commander 'lazy' is not one of boltzmann"):
        study_arguments(2, 0, "lazy")


@pytest.mark.parametrize(
    "argv, message",
    [
        (["scout", "play", "--theta", "0.5,0.5,0.5,0.5"], "sum to 1"),
        (["scout", "study", "--participants", "1"], "at least 2"),
    ],
)
def test_bad_options_exit_2_with_one_line(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_a_bad_log_line_is_named(tmp_path, capsys):
    log = tmp_path / "bad.jsonl"
    good = json.dumps(record("a", "proposal", 1, [0.25] * 4))
    log.write_text(good + "\n{not json\n")
    assert main(["scout", "analyze", str(log)]) == 2
    assert "line 2: not JSON" in capsys.readouterr().err
    log.write_text(json.dumps(record("a", "bogus", 1, [0.25] * 4)) + "\n")
    assert main(["scout", "analyze", str(log)]) == 2
    assert "line 1: group 'bogus'" in capsys.readouterr().err


def test_deciles_pick_the_round_at_each_tenth_of_the_game():
    game = [
        record("a", "proposal", t + 1, [0.25 + 0.01 * t, 0.25 - 0.01 * t, 0.25, 0.25])
        for t in range(20)
    ]
    l2 = l2_at_deciles(game)
    np.testing.assert_allclose(l2, [np.sqrt(2) * 0.01 * t for t in range(1, 20, 2)])


def test_behavior_accuracy_compares_with_the_next_round():
    game = [
        record(
            "a",
            "proposal",
            1,
            [0.25] * 4,
            question="behavior",
            answer={"behavior": ["destination", "device", "destination"]},
        ),
        record("a", "proposal", 2, [0.25] * 4),
    ]
    assert behavior_accuracy(game) == pytest.approx(2 / 3)


def test_analysis_t_tests_compare_groups_per_decile():
    records = []
    for i in range(4):
        for group, offset in (("proposal", 0.3), ("explanation", 0.1)):
            for t in range(10):
                bar = [0.25 + offset + 0.01 * i, 0.25 - offset, 0.25, 0.25]
                records.append(record(f"{group}{i}", group, t + 1, bar))
    result = analyze(records)
    assert result["l2"]["proposal"][0] > result["l2"]["explanation"][0]
    assert all(t["t"] < 0 and t["p"] < 0.01 for t in result["ttests"]["explanation_vs_proposal"])
    with pytest.raises(ValueError, match="repeat"):
        split_games(records + [records[0]])


def test_synthetic_games_are_deterministic_and_labelled():
    from howwhy.studies.scout.alignment import simulate_participant

    first = simulate_participant("ritualized", 3, 11)
    assert first == simulate_participant("ritualized", 3, 11)
    assert all(r["synthetic"] for r in first)
    scored = [r for r in first if r["satisfaction"] is not None]
    assert scored and all(1 <= r["satisfaction"] <= 5 and r["attributes"] for r in scored)


def test_the_cooperative_teacher_plays_a_game():
    from howwhy.studies.scout.alignment import simulate_participant

    records = simulate_participant("explanation", 1, 5, kind="cooperative")
    assert records[-1]["done"]
    assert all(r["feedback"] is None or set(r["feedback"]) <= {0, 1} for r in records)


def test_logged_forecasts_give_the_inputs_of_the_theta_posterior():
    from howwhy.studies.scout.alignment import simulate_participant
    from howwhy.studies.scout.posterior import value_posterior_inputs

    game = simulate_participant("explanation", 0, 2, include_forecast=True)
    fbars, plans, proposals, feedbacks = value_posterior_inputs(game)
    rounds = sum(1 for r in game if r["proposal"])
    assert fbars.shape == (rounds, 64, 4) and plans.shape == (64, 3)
    assert proposals.shape == feedbacks.shape == (rounds, 3)
    with pytest.raises(ValueError, match="no rounds with a forecast"):
        value_posterior_inputs(simulate_participant("explanation", 0, 2))
