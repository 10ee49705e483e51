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


class Terminal(io.StringIO):
    """Answers typed at a terminal: a bad one is asked again."""

    def isatty(self):
        return True


def exit_code(argv) -> int:
    """main's exit status, also when argparse refuses the command line (SystemExit)."""
    try:
        return main(argv)
    except SystemExit as stop:
        return stop.code


def test_play_reads_answers_from_stdin_and_logs_every_round(tmp_path, monkeypatch, capsys):
    log = tmp_path / "game.jsonl"
    answers = "maybe\n" + "yny\n4\n" * 80  # one bad answer first: at a terminal, asked again
    monkeypatch.setattr("sys.stdin", Terminal(answers))
    assert main(["scout", "play", "--seed", "2", "--log", str(log)]) == 0
    out = capsys.readouterr().out
    assert "need 3 letters, each y or n" in out and "game over after" in out
    # the terminal's map has no marks, so each explanation's square is told in rows and columns
    assert "square 1 on the map, because" in out and "(square 1: row " in out
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert records and all(set(ROUND_KEYS) <= set(r) for r in records)
    assert records[-1]["done"] and not records[-1]["synthetic"]
    proposed = [r for r in records if r["proposal"]]
    assert proposed and all(r["feedback"] == [1, 0, 1] and r["satisfaction"] == 4 for r in proposed)
    assert main(["scout", "analyze", str(log), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert len(payload["l2"]["explanation"]) == 10 and payload["data"] == "logged games"


def test_play_stops_cleanly_when_stdin_ends(tmp_path, monkeypatch, capsys):
    log = tmp_path / "game.jsonl"
    monkeypatch.setattr("sys.stdin", io.StringIO("yyy\n10,20,30,40\n" * 2))
    argv = ["scout", "play", "--format", "proposal", "--question", "value", "--log", str(log)]
    assert main(argv) == 0
    captured = capsys.readouterr()
    note = captured.err.splitlines()
    assert len(note) == 1 and "stdin ended after line 4" in note[0] and "2 rounds" in note[0]
    assert str(log) in note[0]
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r["round"] for r in records] == [1, 2]  # the log keeps the rounds played
    assert records[0]["answer"] == {"value": [0.1, 0.2, 0.3, 0.4]}


def test_a_bad_piped_answer_is_an_error_naming_the_line(tmp_path, monkeypatch, capsys):
    # `yes $'yyy\n4' | howwhy scout play --question value` looped forever on the third line
    log = tmp_path / "game.jsonl"
    monkeypatch.setattr("sys.stdin", io.StringIO("yyy\n4\n" * 5000))
    argv = ["scout", "play", "--format", "proposal", "--question", "value", "--log", str(log)]
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    assert len(err) == 1 and "stdin line 2: estimate '4'" in err[0]
    assert "4 comma-separated percentages summing to 100" in err[0]
    assert captured.out.count("percentages summing to 100") == 0  # not asked again
    assert [json.loads(line)["round"] for line in log.read_text().splitlines()] == []
    monkeypatch.setattr("sys.stdin", io.StringIO("yyy\n4\n" * 5000))
    assert main(["scout", "play", "--question", "value"]) == 2  # explanation: a score first
    assert "stdin line 3: estimate 'yyy'" in capsys.readouterr().err


def test_theta_and_the_value_answer_are_both_percentages(tmp_path, monkeypatch, capsys):
    log = tmp_path / "game.jsonl"
    monkeypatch.setattr("sys.stdin", io.StringIO("yyy\n"))
    argv = ["scout", "play", "--theta", "10,40,10,40", "--format", "proposal", "--log", str(log)]
    assert main(argv) == 0
    record = json.loads(log.read_text().splitlines()[0])
    assert record["theta_star"] == pytest.approx([0.1, 0.4, 0.1, 0.4])  # the log keeps fractions
    assert exit_code(["scout", "play", "--theta", "0.1,0.4,0.1,0.4"]) == 2
    err = capsys.readouterr().err
    assert "argument --theta" in err and "percentages summing to 100, got a sum of 1" in err
    assert "percentages" in main_help(["scout", "play"], capsys)


def main_help(argv, capsys) -> str:
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    return capsys.readouterr().out


@pytest.mark.parametrize(
    "text", ["nan,0,0,100", "inf,0,0,100", "50,50", "-10,50,30,30", "25,25,25,20", "a,b,c,d"]
)
def test_bad_percentages_are_refused(text):
    from howwhy.studies.cli.scout import parse_percentages

    with pytest.raises(ValueError, match="percentages summing to 100"):
        parse_percentages(text)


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
    with pytest.raises(ValueError, match=r"^commander 'lazy' is not one of noisy, bayesian"):
        study_arguments(2, 0, "lazy")


@pytest.mark.parametrize(
    "argv, message",
    [
        (["scout", "play", "--theta", "50,50,50,50"], "argument --theta"),
        (["scout", "play", "--seed", "-1"], "argument --seed: -1 is below the minimum 0"),
        (["scout", "map", "--seed", "-1"], "argument --seed: -1 is below the minimum 0"),
        (["scout", "analyze", "x.jsonl", "--seed", "-1"], "argument --seed: -1 is below"),
        (["scout", "study", "--seed", "-1"], "argument --seed: -1 is below the minimum 0"),
        (["scout", "study", "--participants", "1"], "argument --participants: 1 is below"),
        (["scout", "study", "--participants", "1e9"], "argument --participants: '1e9' is not"),
        (["scout", "study", "--participants", "1000000000"], "above the maximum 1000"),
        (["scout", "study", "--horizon", "0"], "argument --horizon: 0 rounds: need at least 1"),
        (["scout", "study", "--horizon", "soon"], "argument --horizon: 'soon' is not a number"),
        (["scout", "study", "--noise-sweep", "1,-2"], "argument --noise-sweep: '1,-2': every"),
        (["scout", "study", "--update", "laplace"], "argument --update: invalid choice"),
        (["scout", "study", "--commander", "lazy"], "argument --commander: invalid choice"),
        (["scout", "study", "--sweep-horizons", "4,x"], "argument --sweep-horizons: 'x' is not"),
        (["scout", "study", "--sweep-horizons", "4,4"], "'4,4': a horizon is repeated"),
        (["scout", "study", "--sweep-horizons", "end"], "--sweep-horizons: needs --noise-sweep"),
        (["scout", "figure", "nowhere"], "the following arguments are required: --png"),
        (["scout", "figure", "nowhere", "--png", "x.png"], "results.json: cannot read"),
    ],
)
def test_bad_options_exit_2_with_one_line_at_parse_time(argv, message, capsys):
    assert exit_code(argv) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and message in err[0]


def test_the_participant_bound_is_the_study_s_own():
    from howwhy.studies.scout.alignment import study_arguments
    from howwhy.studies.scout.names import MAX_PARTICIPANTS

    assert len(study_arguments(MAX_PARTICIPANTS, 0)) == 3 * MAX_PARTICIPANTS
    with pytest.raises(ValueError, match=rf"^participants must be at most {MAX_PARTICIPANTS}"):
        study_arguments(MAX_PARTICIPANTS + 1, 0)


def bad_log(tmp_path, lines) -> str:
    log = tmp_path / "bad.jsonl"
    log.write_text("".join(line + "\n" for line in lines))
    return str(log)


GOOD = json.dumps(record("a", "proposal", 1, [0.25] * 4))


@pytest.mark.parametrize(
    "second, key",
    [
        (record("a", "proposal", 2, ["0.25"] * 4), "theta_bar"),
        (record("a", "proposal", 2, [0.25] * 4, theta_star=["x"] * 4), "theta_star"),
        (record("a", "proposal", 2, [0.25] * 4) | {"score": "high"}, "score"),
        (record("a", "proposal", 2, [0.25] * 4) | {"score": True}, "score"),
        (record("a", "proposal", 2, [0.25] * 4) | {"round": 2.5}, "round"),
        (record("a", "proposal", 2, [0.25] * 4) | {"executed": "destination"}, "executed"),
        (record("a", "proposal", 2, [0.25] * 4) | {"satisfaction": "4"}, "satisfaction"),
        (record("a", "proposal", 2, [0.25] * 4) | {"answer": "x"}, "answer"),
        (
            record("a", "proposal", 2, [0.25] * 4, question="value", answer={"value": ["a"] * 4}),
            "answer.value",
        ),
        (
            record("a", "proposal", 2, [0.25] * 4, question="behavior", answer={"behavior": [1]}),
            "answer.behavior",
        ),
        (record("a", "proposal", 2, [0.25] * 4) | {"forecast": "x"}, "forecast"),
        (record("a", "proposal", 2, [0.25] * 4) | {"proposal": ["fly"] * 3}, "proposal"),
        (record("a", "proposal", 2, [0.25] * 4) | {"feedback": ["y"] * 3}, "feedback"),
    ],
)
def test_a_bad_value_in_a_log_names_file_line_and_key(tmp_path, capsys, second, key):
    log = bad_log(tmp_path, [GOOD, json.dumps(second)])
    assert main(["scout", "analyze", log, "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    err = captured.err.splitlines()
    assert len(err) == 1 and f"{log} line 2: {key} " in err[0]


def test_a_non_finite_theta_bar_is_refused_not_printed_as_nan(tmp_path, capsys):
    # json.dumps writes float("nan") as NaN, which json.loads reads back
    second = json.dumps(record("a", "proposal", 2, [float("nan")] * 4))
    log = bad_log(tmp_path, [GOOD, second])
    assert main(["scout", "analyze", log, "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert f"{log} line 2: theta_bar must be a list of 4 finite numbers" in captured.err


def test_random_bytes_are_refused_naming_file_and_line(tmp_path, capsys):
    log = tmp_path / "random.bin"
    log.write_bytes(np.random.default_rng(0).bytes(4000))
    assert main(["scout", "analyze", str(log)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and f"{log} line " in err[0]
    log.write_bytes(b"[" * 100_000 + b"\n")
    assert main(["scout", "analyze", str(log)]) == 2
    assert f"{log} line 1: not JSON" in capsys.readouterr().err


def test_degenerate_t_tests_are_null_with_a_note_and_the_json_is_valid(tmp_path, capsys):
    # every game of a format has the same L2: zero variance, so t and p are undefined
    lines = [
        json.dumps(record(f"{group}{i}", group, t + 1, [0.25 + offset, 0.25 - offset, 0.25, 0.25]))
        for group, offset in (("proposal", 0.2), ("explanation", 0.1))
        for i in range(2)
        for t in range(3)
    ]
    lines += [json.dumps(record("ritualized0", "ritualized", 1, [0.25] * 4))]  # one game only
    log = bad_log(tmp_path, lines)
    assert main(["scout", "analyze", log, "--json"]) == 0
    payload = json.loads(capsys.readouterr().out, parse_constant=pytest.fail)
    for test in payload["ttests"]["explanation_vs_proposal"]:
        assert test["t"] is None and test["p"] is None
        assert "zero variance" in test["note"]
    for test in payload["ttests"]["ritualized_vs_proposal"]:
        assert test["t"] is None and "at least 2 games per format" in test["note"]
    assert (
        payload["anova_final_l2"]["F"] is None
        and "at least 2 games" in (payload["anova_final_l2"]["note"])
    )
    assert "no satisfaction scores" in payload["notes"]["satisfaction"]
    assert main(["scout", "analyze", log]) == 0
    out = capsys.readouterr().out
    assert "note: explanation_vs_proposal n/a: zero variance within every format" in out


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


def test_study_shows_progress_bars_when_asked_and_keeps_stdout_json(tmp_path, capsys):
    argv = ["scout", "study", "--participants", "2", "--workers", "1", "--json"]
    argv += ["--posterior-games", "0"]  # no NUTS: these runs are about the output streams
    assert main([*argv, "--out", str(tmp_path / "a"), "--progress"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["data"] == "synthetic"  # bars go to stderr only
    assert "scout-alignment: games" in captured.err and "6/6" in captured.err
    # stderr is not a terminal here: without --progress plain lines, not bars
    assert main([*argv, "--out", str(tmp_path / "b")]) == 0
    captured = capsys.readouterr()
    assert "scout-alignment: games: done, 6/6" in captured.err and "━" not in captured.err
    assert main([*argv, "--out", str(tmp_path / "c"), "--progress", "--quiet"]) == 0
    assert capsys.readouterr().err == ""


TODAYS_KEYS = {
    "headline",
    "participants_per_format",
    "commander",
    "data",
    "l2",
    "ttests",
    "n",
    "score",
    "value_error",
    "behavior_accuracy",
    "satisfaction",
    "anova_final_l2",
    "notes",
    "approaches_theta_star",
    "explanation_closer_at_end",
    "value_posterior",
    "utility_hmm",
}


@pytest.mark.slow
def test_the_bayesian_commander_and_the_receding_horizon_keep_the_json_keys(tmp_path, capsys):
    argv = ["scout", "study", "--participants", "2", "--workers", "1", "--quiet", "--json"]
    argv += ["--commander", "bayesian", "--horizon", "end", "--noise-sweep", "1,10"]
    assert main([*argv, "--out", str(tmp_path / "run")]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert TODAYS_KEYS <= set(payload)
    assert payload["commander"] == "bayesian" and payload["horizon"] == "end"
    assert [row["ratio"] for row in payload["noise_sweep"]] == [1.0, 10.0]
    comparison = payload["posterior_comparison"]["explanation"]
    assert comparison["games"] == 2 and len(comparison["l2_exact_by_decile"]) == 10
    assert comparison["nuts_l2_posterior_mean"] is not None


def test_variants_report_both_commanders_at_both_horizons_on_the_same_games(tmp_path, capsys):
    argv = ["scout", "study", "--participants", "2", "--workers", "2", "--quiet", "--json"]
    argv += ["--commander", "bayesian", "--posterior-games", "0", "--variants"]
    assert main([*argv, "--out", str(tmp_path / "run")]) == 0
    payload = json.loads(capsys.readouterr().out)
    rows = payload["variants"]
    assert [(r["commander"], r["horizon"]) for r in rows] == [
        ("noisy", 4),
        ("bayesian", 4),
        ("noisy", "end"),
        ("bayesian", "end"),
    ]
    # the main run's pair is reported from the main run's own games
    main_row = rows[1]
    assert main_row["l2_explanation"] == payload["l2"]["explanation"][-1]
    assert main_row["t"] == payload["ttests"]["explanation_vs_proposal"][-1]["t"]
    # the other pairs are other games: a commander or a horizon changes what the scouts learn
    assert len({r["l2_proposal"] for r in rows}) == 4
    folder = tmp_path / "run" / "scout-alignment"
    assert (folder / "commanders_and_horizons.csv").exists()
    assert len(list((folder / "units").glob("variant-*.json"))) == 3 * 3 * 2
    # each row has the spread of L2, the effect size and the forecasts' plan-to-plan spread
    for row in rows:
        assert row["n_proposal"] == row["n_explanation"] == 2
        low, high = row["ci95"]
        assert low < row["difference"] < high and row["d"] is not None
        assert set(row["forecast_spread"]["sd"]) == {"time", "devices", "explored", "resources"}
    # followed to the game's end, the plans' fluents differ more than over 4 rounds
    sd = {(r["commander"], r["horizon"]): r["forecast_spread"]["sd"] for r in rows}
    for commander in ("noisy", "bayesian"):
        assert all(sd[commander, "end"][f] > sd[commander, 4][f] for f in ("time", "explored"))


def test_effect_size_agrees_with_scipy_on_the_raw_values():
    from scipy import stats

    from howwhy.studies.scout.analysis import effect_size

    rng = np.random.default_rng(0)
    a, b = rng.normal(0.2, 0.05, 12), rng.normal(0.25, 0.08, 9)
    effect = effect_size(a.mean(), a.std(ddof=1), 12, b.mean(), b.std(ddof=1), 9)
    test = stats.ttest_ind(a, b)
    assert effect["t"] == pytest.approx(test.statistic) and effect["p"] == pytest.approx(
        test.pvalue
    )
    pooled = np.sqrt((11 * a.var(ddof=1) + 8 * b.var(ddof=1)) / 19)
    assert effect["d"] == pytest.approx((a.mean() - b.mean()) / pooled)
    interval = stats.ttest_ind(a, b).confidence_interval(0.95)
    assert effect["ci95"] == pytest.approx([interval.low, interval.high])
    flat = effect_size(0.2, 0.0, 5, 0.3, 0.0, 5)
    assert (
        flat["difference"] == pytest.approx(-0.1) and flat["d"] is None and "zero" in flat["note"]
    )
    assert effect_size(0.2, 0.1, 1, 0.3, 0.1, 5)["ci95"] is None


def test_forecast_spread_is_the_plan_to_plan_sd_and_correlation_per_round():
    from howwhy.studies.scout.analysis import forecast_spread, pooled_spread

    rng = np.random.default_rng(1)
    x = rng.normal(size=64)
    first = np.stack([np.full(64, 0.5), 0.1 * x, 0.2 * x + 0.3, -0.05 * x], axis=1)
    second = np.stack([0.1 * x, 0.3 * x, rng.normal(size=64), np.zeros(64)], axis=1)
    spread = forecast_spread([{"forecast": first.tolist()}, {"round": 2}])
    assert spread["rounds"] == 1
    assert spread["sd"]["devices"] == pytest.approx(0.1 * x.std())
    assert spread["sd"]["time"] == 0.0 and spread["r"]["time/devices"] is None
    assert spread["r"]["devices/explored"] == pytest.approx(1.0)
    assert spread["r"]["devices/resources"] == pytest.approx(-1.0)
    other = forecast_spread([{"forecast": second.tolist()}])
    pooled = pooled_spread([spread, None, other])
    assert pooled["rounds"] == 2
    assert pooled["sd"]["devices"] == pytest.approx((0.1 + 0.3) / 2 * x.std())
    # a correlation is averaged over the rounds that have one: time/devices only in round 2
    assert pooled["r"]["time/devices"] == pytest.approx(1.0)
    assert pooled["r_rounds"]["time/devices"] == 1 and pooled["r_rounds"]["devices/explored"] == 2
    assert forecast_spread([{"round": 1}]) is None and pooled_spread([None]) is None


def test_the_noise_sweep_runs_at_both_horizons_and_scout_figure_draws_it(tmp_path, capsys):
    argv = ["scout", "study", "--participants", "2", "--workers", "1", "--quiet", "--json"]
    argv += ["--posterior-games", "0", "--noise-sweep", "1,20", "--sweep-horizons", "4,end"]
    assert main([*argv, "--out", str(tmp_path / "run")]) == 0
    rows = json.loads(capsys.readouterr().out)["noise_sweep"]
    assert [(r["horizon"], r["ratio"]) for r in rows] == [(4, 1), (4, 20), ("end", 1), ("end", 20)]
    assert all(r["ci95"][0] < r["difference"] < r["ci95"][1] for r in rows)
    units = tmp_path / "run" / "scout-alignment" / "units"
    assert len(list(units.glob("sweep-hend-*.json"))) == 2 * 2 + 2  # 2 ratios + explanation
    png = tmp_path / "sweep.png"
    assert main(["scout", "figure", str(tmp_path / "run"), "--png", str(png)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and lines[2].startswith("seed 0: noise sweep, horizon end, ratio 1:")
    assert "95% CI" in lines[0] and png.stat().st_size > 10_000
    # a run without a sweep has nothing to draw
    plain = tmp_path / "plain" / "scout-alignment"
    plain.mkdir(parents=True)
    (plain / "results.json").write_text(json.dumps({"noise_sweep": None}))
    (plain.parent / "config.json").write_text(json.dumps({"options": {"seed": 1}}))
    assert exit_code(["scout", "figure", str(tmp_path / "plain"), "--png", str(png)]) == 2
    assert "no noise sweep in this run" in capsys.readouterr().err
    # the same run twice would count its participants twice
    twice = ["scout", "figure", str(tmp_path / "run"), str(tmp_path / "run"), "--png", str(png)]
    assert exit_code(twice) == 2
    assert "runs of the same seed 0" in capsys.readouterr().err


def test_pooled_sweeps_are_the_sweep_of_all_their_games():
    from scipy import stats

    from howwhy.studies.scout.analysis import pooled_summary
    from howwhy.studies.scout.figures import pool_sweeps

    rng = np.random.default_rng(2)
    samples = [rng.normal(0.2, 0.1, 7), rng.normal(0.3, 0.05, 5), rng.normal(0.25, 0.1, 9)]
    mean, sd, n = pooled_summary([(x.mean(), x.std(ddof=1), len(x)) for x in samples])
    joined = np.concatenate(samples)
    assert (mean, sd, n) == pytest.approx((joined.mean(), joined.std(ddof=1), 21))

    def row(proposal, explanation):
        return {
            "horizon": "end",
            "ratio": 10.0,
            **{
                f"{key}_{group}": value
                for group, x in (("proposal", proposal), ("explanation", explanation))
                for key, value in (("l2", x.mean()), ("sd", x.std(ddof=1)), ("n", len(x)))
            },
        }

    a, b = [rng.normal(0.25, 0.1, 6) for _ in range(2)], [rng.normal(0.2, 0.1, 8) for _ in range(2)]
    [pooled] = pool_sweeps([[row(a[0], b[0])], [row(a[1], b[1])]])
    test = stats.ttest_ind(np.concatenate(b), np.concatenate(a))
    assert pooled["runs"] == 2 and pooled["n_proposal"] == 12 and pooled["n_explanation"] == 16
    assert pooled["t"] == pytest.approx(test.statistic) and pooled["p"] == pytest.approx(
        test.pvalue
    )
