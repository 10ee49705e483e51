"""Simulated demonstrations, glove model, robot replays, and the `howwhy bottle` train/study CLI."""

import json

import numpy as np
import pytest

from howwhy.sims.bottle import demonstrations as demo
from howwhy.sims.bottle.openbottle import load_sentences
from howwhy.studies.cli.main import main


def test_corpus_sentences_are_assigned_29_23_12_by_lock():
    plan = demo.assign_sentences(load_sentences())
    assert {b: len(s) for b, s in plan.items()} == {"1": 29, "2": 23, "3": 12}
    assert all("pinch" in s for s in plan["3"])
    assert all("push" in s and "pinch" not in s for s in plan["2"])
    assert not any("pinch" in s for s in plan["1"])
    assert sum(1 for s in plan["1"] if "push" not in s) == 12
    with pytest.raises(ValueError, match="unknown bottles \\['4'\\]"):
        demo.assign_sentences(load_sentences(), {"4": 3})


def test_glove_model_size_is_a_parameter_and_forces_follow_contact():
    rng = np.random.default_rng(0)
    hand = np.array([[0.11, 0.0, 0.0, 0.0, 0.0, 0.06], [0.065, 40.0, 0.0, -30.0, 0.0, 0.0]])
    for size in (80, 159):
        reading = demo.GloveModel(size=size).reading(hand, rng)
        assert reading.shape == (2, size)
    reading = demo.GloveModel().reading(hand, rng)
    assert reading[1, :26].sum() > 20 * max(reading[0, :26].sum(), 1.0)  # squeeze and push
    with pytest.raises(ValueError, match="must exceed the 26 force sensors"):
        demo.GloveModel(size=20)


def test_simulated_demonstrations_and_robot_replays_make_training_arrays():
    demos = demo.simulate_demonstrations({"1": 1, "2": 1, "3": 1}, glove_size=80, seed=0)
    assert [d.bottle for d in demos] == ["1", "2", "3"]
    assert all(d.simulated and d.success for d in demos)
    assert all(step.post.shape == (80,) and step.pre.shape == (80,) for step in demos[0].steps)
    runs = demo.robot_executions(demos, seed=1)
    assert len(runs) == 3 and all(r.simulated for r in runs)
    assert runs[0].post_conditions.shape == (len(runs[0].sentence), 4)
    arrays = demo.training_arrays(demos, runs)
    n_steps = sum(len(d.steps) for d in demos)
    assert arrays["human_post"].shape == (n_steps + 3, 80)
    assert arrays["robot_post"].shape == (sum(len(r.sentence) for r in runs) + 3, 4)
    assert set(arrays["human_next"]) >= {-1} and arrays["human_action"].min() == -1
    # Every robot step has an equivalent human step (same key and action).
    human = set(zip(arrays["human_key"], arrays["human_action"], strict=True))
    assert all(
        (k, a) in human for k, a in zip(arrays["robot_key"], arrays["robot_action"], strict=True)
    )


def test_bottle_train_and_study_cli(tmp_path, capsys):
    weights = tmp_path / "haptic.pt"
    code = main(
        [
            "bottle",
            "train",
            "--epochs",
            "2",
            "--skip-real",
            "--demonstrations",
            "1,1,1",
            "--out",
            str(weights),
            "--json",
        ]
    )
    assert code == 0 and weights.exists()
    report = json.loads(capsys.readouterr().out)
    assert report["simulated"]["data"] == "simulated"
    assert report["simulated"]["demonstrations"] == 3
    code = main(
        [
            "bottle",
            "study",
            "--runs",
            "1",
            "--bottles",
            "1,2",
            "--weights",
            str(weights),
            "--workers",
            "1",
            "--json",
            "--out",
            str(tmp_path / "study"),
        ]
    )
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["success"]) == {"symbolic", "haptic", "gep"}
    assert set(result["success"]["gep"]) == {"1", "2"}
    assert set(result["chi2"]) == {"gep_vs_symbolic", "gep_vs_haptic", "symbolic_vs_haptic"}
    assert {"chi2", "p", "dof"} <= set(result["chi2"]["gep_vs_haptic"])
    # one training seed: its own tests are the pooled ones
    assert result["chi2_by_training_seed"] == [result["chi2"]]
    assert result["trends_by_training_seed"] == [result["trends"]]
    # The registered study ran in the run folder with this command's options.
    folder = tmp_path / "study" / "bottle-robot"
    run = json.loads((folder / "units" / "b1_gep_r00.json").read_text())["result"]
    assert run["actions"] and "peak_force" in run and isinstance(run["success"], bool)
    assert sorted(p.name for p in (folder / "units").glob("b*_r*.json")) == sorted(
        f"b{b}_{p}_r00.json" for b in "12" for p in ("symbolic", "haptic", "gep")
    )
    results = json.loads((folder / "results.json").read_text())
    assert results["runs_per_cell"] == 1 and "haptic_real" not in results
    config = json.loads((tmp_path / "study" / "config.json").read_text())
    assert config["options"]["study_options"]["weights"] == str(weights.resolve())


@pytest.mark.parametrize(
    "argv, message",
    [
        (["bottle", "study", "--bottles", "1,9"], "--bottles: 9 not in"),
        (["bottle", "study", "--planners", "oracle"], "--planners: oracle not in"),
        (["bottle", "study", "--weights", "/nonexistent.pt"], "--weights /nonexistent.pt: no such"),
    ],
)
def test_bad_options_exit_2_with_the_option_named(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["study", "--runs", "0"], "argument --runs: 0 is below the minimum 1"),
        (["study", "--runs", "1000000000"], "argument --runs: 1000000000 is above the maximum"),
        # --epochs 0 would train nothing and cache that model for every later study
        (["study", "--epochs", "0"], "argument --epochs: 0 is below the minimum 1"),
        (["study", "--max-actions", "0"], "argument --max-actions: 0 is below the minimum 1"),
        (["study", "--seed", "-1"], "argument --seed: -1 is below the minimum 0"),
        (["train", "--seed", "-1"], "argument --seed: -1 is below the minimum 0"),
        (["train", "--epochs", "0"], "argument --epochs: 0 is below the minimum 1"),
        (["train", "--epochs", "1.5"], "argument --epochs: '1.5' is not a whole number"),
        (["train", "--glove-size", "10"], "argument --glove-size: 10 is below the minimum 27"),
        (["train", "--glove-size", "99999999"], "above the maximum 1024 (the glove vector's"),
        (["train", "--demonstrations", "1,2"], "'1,2': give three positive counts N1,N2,N3"),
        (["train", "--demonstrations", "1,0,1"], "'1,0,1': give three positive counts"),
        (["train", "--demonstrations", "1,1,100000000"], "each at most 1000"),
    ],
)
def test_numeric_options_are_refused_at_parse_time(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bottle", *argv])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "--weights" not in err.replace("--weights PATH", "")


def test_train_checks_its_output_path_before_training(tmp_path, capsys, monkeypatch):
    from howwhy.studies.bottle import haptic_training

    def no_training(*args, **kwargs):
        raise AssertionError("trained before checking --out")

    monkeypatch.setattr(haptic_training, "train_simulated_haptic", no_training)
    monkeypatch.setattr(haptic_training, "evaluate_real_haptic", no_training)
    assert main(["bottle", "train", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"howwhy bottle: error: --out {tmp_path}: a directory; give a file path such as "
        f"{tmp_path / 'haptic.pt'}"
    )
    (tmp_path / "file").write_text("")
    assert main(["bottle", "train", "--out", str(tmp_path / "file" / "haptic.pt")]) == 2
    assert "cannot write there" in capsys.readouterr().err


def test_study_rejects_weights_that_are_not_a_robot_model(tmp_path, capsys):
    from howwhy.models.haptic import HapticConfig, HapticModel

    HapticModel(HapticConfig(actions=2, action_names=("a", "b"))).save(tmp_path / "two.pt")
    (tmp_path / "junk.pt").write_text("junk")
    for name, message in (("two.pt", "not the robot's actions"), ("junk.pt", "not a haptic")):
        assert main(["bottle", "study", "--weights", str(tmp_path / name)]) == 2
        assert message in capsys.readouterr().err


def test_force_traces_for_figure_2_5():
    from howwhy.studies.bottle.robot import force_figure, force_traces

    traces = force_traces("2", ["approach", "grasp", "push"], seed=0)
    human, robot = traces["human"], traces["robot"]
    assert human["force"].shape[1] == 26 and robot["force"].shape[1] == 3
    assert [s[0] for s in robot["segments"]] == ["approach", "grasp", "push"]
    assert robot["segments"][-1][2] == len(robot["force"])
    push = slice(*robot["segments"][2][1:])
    assert robot["force"][push, 2].min() < -15  # the push is felt as axial force
    force_figure(traces)


def test_study_table_header_lines_up_with_its_columns():
    from howwhy.studies.cli.bottle_study import rates_table

    rates = {"symbolic": {"1": 0.25, "2": 1.0}, "gep": {"1": 0.5, "2": 0.75}}
    lines = rates_table(["1", "2"], ["symbolic", "gep"], rates)
    assert lines[0] == "planner     bottle 1  bottle 2"
    assert lines[1] == "symbolic        0.25      1.00"
    assert len({len(line) for line in lines}) == 1


def test_study_passes_progress_and_quiet_to_the_run(tmp_path, monkeypatch):
    seen = []

    class Stop(Exception):
        pass

    def fake(options, studies, quiet=False, progress=False):
        seen.append((quiet, progress))
        raise Stop

    monkeypatch.setattr("howwhy.studies.cli.bottle_study.run_study_command", fake)
    argv = ["bottle", "study", "--planners", "symbolic", "--out", str(tmp_path / "run")]
    for extra, expected in [([], (False, False)), (["--progress"], (False, True))]:
        with pytest.raises(Stop):
            main([*argv, *extra])
        assert seen[-1] == expected
    with pytest.raises(Stop):
        main([*argv, "--quiet", "--json"])
    assert seen[-1] == (True, False)


def test_train_shows_an_epoch_bar_and_the_callback_does_not_change_training(tmp_path, capsys):
    from howwhy.models.haptic import HapticConfig, train_haptic_model
    from howwhy.studies.bottle.haptic_training import simulated_haptic_data

    data = simulated_haptic_data(0, 40, {"1": 1, "2": 1, "3": 1})[0]
    config = HapticConfig(input_size=40, epochs=3)
    epochs = []
    _, history = train_haptic_model(data, config, seed=1, on_epoch=lambda i, h: epochs.append(i))
    assert epochs == [1, 2, 3]
    assert history == train_haptic_model(data, config, seed=1)[1]
    argv = ["bottle", "train", "--epochs", "3", "--skip-real", "--demonstrations", "1,1,1"]
    assert main([*argv, "--out", str(tmp_path / "h.pt"), "--progress"]) == 0
    err = capsys.readouterr().err
    assert "simulated data: epochs" in err and "3/3" in err
    assert main([*argv, "--out", str(tmp_path / "h2.pt")]) == 0  # not a terminal: plain lines
    err = capsys.readouterr().err
    assert err.startswith("bottle train: training the haptic model: about ")
    assert "simulated data: epochs: done, 3/3" in err and "━" not in err


def test_a_study_of_one_planner_has_no_chi_square_but_a_note(tmp_path, capsys):
    code = main(
        ["bottle", "study", "--planners", "symbolic", "--bottles", "1", "--runs", "1"]
        + ["--workers", "1", "--quiet", "--out", str(tmp_path / "run"), "--json"]
    )
    assert code == 0
    assert json.loads(capsys.readouterr().out)["chi2"] == {}
    manifest = json.loads((tmp_path / "run" / "bottle-robot" / "manifest.json").read_text())
    assert any("no chi-square test" in a["reading"] for a in manifest["artifacts"])
