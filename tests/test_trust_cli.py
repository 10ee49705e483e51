import json
import subprocess
import sys

import pytest

HEADER = "participant_id,group,trust_rating,question,chosen_action,correct_action\n"


def howwhy(*args):
    return subprocess.run(
        [sys.executable, "-m", "howwhy.studies.cli.main", "bottle", *args],
        capture_output=True,
        text=True,
    )


def test_analyze_synthetic_then_its_csv(tmp_path):
    result = howwhy("analyze", "--synthetic", "5", "--seed", "1", "--out", str(tmp_path), "--quiet")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("SYNTHETIC participants: 25 participants")
    study = tmp_path / "trust-study-synthetic"  # the run folder's study folder
    assert (study / "figure_2_15.png").is_file()
    config = json.loads((tmp_path / "config.json").read_text())["options"]
    assert config["seed"] == 1 and config["study_options"] == {"synthetic": 5}
    again = howwhy("analyze", str(study / "responses_synthetic.csv"), "--json")
    assert again.returncode == 0, again.stderr
    analysis = json.loads(again.stdout)
    assert analysis["data"] == "synthetic"
    assert analysis["trust"]["anova"]["df_within"] == 20
    assert set(analysis["prediction"]["t_tests"]) >= {"gep_vs_baseline", "symbolic_vs_text"}
    # without --out nothing is written, and the same --seed gives the same participants
    printed = howwhy("analyze", "--synthetic", "5", "--seed", "1", "--json")
    assert json.loads(printed.stdout) == json.loads((study / "analysis.json").read_text())


def test_analyze_a_csv_into_a_run_folder(tmp_path):
    path = tmp_path / "responses.csv"
    path.write_text(
        HEADER
        + "".join(
            f"p{i},{g},{50 + i},1,push,push\n"
            for i, g in enumerate(["gep", "gep", "baseline", "baseline"])
        )
    )
    result = howwhy("analyze", str(path), "--out", str(tmp_path / "run"), "--quiet", "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["participants"] == 4
    study = tmp_path / "run" / "trust-analysis"
    assert {"analysis.json", "group_means.csv", "figure_2_15.png", "results.json"} <= {
        p.name for p in study.iterdir()
    }


def test_analyze_rejects_a_bad_csv_on_one_line(tmp_path):
    path = tmp_path / "responses.csv"
    path.write_text(HEADER + "p1,gep,50,1,push,push\np2,gep,150,1,push,push\n")
    result = howwhy("analyze", str(path))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "row 2 (line 3), column 'trust_rating': rating 150 is outside 0-100" in lines[0]


def test_analyze_needs_exactly_one_input(tmp_path):
    result = howwhy("analyze")
    assert result.returncode == 2 and "give a responses CSV or --synthetic N" in result.stderr
    result = howwhy("analyze", str(tmp_path / "r.csv"), "--synthetic", "3")
    assert result.returncode == 2


def test_stimuli_rejects_an_unknown_bottle(tmp_path):
    result = howwhy("stimuli", "--bottle", "9", "--out", str(tmp_path / "run"))
    assert result.returncode == 2
    assert "--bottle: unknown bottle '9'" in result.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "run").exists()  # refused before any run folder is made


def test_analyze_checks_responses_against_the_stimuli_questions(tmp_path):
    questions = tmp_path / "questions.csv"
    questions.write_text("question,correct_action\n1,grasp\n3,twist\n")
    out = tmp_path / "out"
    result = howwhy(
        "analyze", "--synthetic", "3", "--questions", str(questions), "--out", str(out), "--quiet"
    )
    assert result.returncode == 0, result.stderr
    responses = out / "trust-study-synthetic" / "responses_synthetic.csv"
    rows = responses.read_text().splitlines()[1:]
    assert {row.split(",")[3] for row in rows} == {"1", "3"}
    questions.write_text("question,correct_action\n1,grasp\n3,pull\n")
    result = howwhy("analyze", str(responses), "--questions", str(questions))
    assert result.returncode == 2
    assert "column 'correct_action': 'twist', but the robot's next action" in result.stderr


def _constant_csv(path):
    rows = [("g1", "gep", 80), ("g2", "gep", 80), ("b1", "baseline", 40), ("b2", "baseline", 40)]
    path.write_text(HEADER + "".join(f"{p},{g},{r},1,push,push\n" for p, g, r in rows))
    return path


def test_analyze_zero_variance_prints_valid_json_with_notes(tmp_path):
    responses = _constant_csv(tmp_path / "constant.csv")
    result = howwhy("analyze", str(responses), "--json")
    assert result.returncode == 0 and result.stderr == ""
    analysis = json.loads(result.stdout)  # the whole document, valid JSON
    anova = analysis["trust"]["anova"]
    assert (anova["f"], anova["p"]) == (None, None)
    assert anova["note"] == "zero within-group variance: F is undefined (infinite)"
    out = tmp_path / "run"
    result = howwhy("analyze", str(responses), "--json", "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    on_disk = (out / "trust-analysis" / "analysis.json").read_text()
    assert "Infinity" not in on_disk and json.loads(on_disk) == json.loads(result.stdout)
    result = howwhy("analyze", str(responses))
    assert "trust: ANOVA undefined (zero within-group variance" in result.stdout


def test_analyze_a_directory_is_a_one_line_error(tmp_path):
    for argv in ([str(tmp_path)], ["--synthetic", "3", "--questions", str(tmp_path)]):
        result = howwhy("analyze", *argv)
        assert result.returncode == 2
        assert result.stderr.strip().splitlines() == [
            f"howwhy bottle: error: {tmp_path}: a directory, not a CSV file"
        ]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["analyze", "--synthetic", "1"], "argument --synthetic: 1 is below the minimum 2"),
        (["analyze", "--synthetic", "x"], "argument --synthetic: 'x' is not a whole number"),
        (
            ["analyze", "--synthetic", "100000000"],
            "argument --synthetic: 100000000 is above the maximum 10000 (participants per group",
        ),
        (["analyze", "--synthetic", "3", "--seed", "-1"], "argument --seed: -1 is below"),
        (["stimuli", "--every", "0"], "argument --every: 0 is below the minimum 1"),
        (["stimuli", "--every", "241"], "argument --every: 241 is above the maximum 240"),
        (["stimuli", "--max-tries", "2"], "argument --max-tries: 2 is below the minimum 3"),
        (["stimuli", "--max-force", "-1"], "argument --max-force: -1.0 is not a positive number"),
        (["stimuli", "--max-force", "nan"], "argument --max-force: nan is not a positive number"),
        (["stimuli", "--max-force", "inf"], "argument --max-force: inf is not a positive number"),
        (["stimuli", "--seed", "-1"], "argument --seed: -1 is below the minimum 0"),
    ],
)
def test_numeric_options_are_refused_at_parse_time(argv, message, capsys):
    from howwhy.studies.cli.main import main

    with pytest.raises(SystemExit) as exit_:
        main(["bottle", *argv])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


def test_stimuli_refuses_a_folder_that_holds_stimuli(tmp_path):
    old = tmp_path / "run" / "explanation-panels" / "stimuli" / "familiarisation" / "old.gif"
    old.parent.mkdir(parents=True)
    old.write_bytes(b"GIF89a")
    result = howwhy("stimuli", "--out", str(tmp_path / "run"), "--scale", "quick", "--quiet")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"howwhy bottle: error: --out {tmp_path / 'run'}: "
        f"{old.parent.parent} already holds stimuli: pass --overwrite to replace them "
        "(its contents are deleted first), or choose another --out"
    ]
    assert old.exists() and not (tmp_path / "run" / "config.json").exists()


def test_stimuli_overwrite_replaces_the_old_set(tmp_path):
    run = tmp_path / "run"
    options = ["--out", str(run), "--scale", "quick", "--every", "24", "--max-force", "50"]
    options += ["--planner", "symbolic", "--quiet", "--workers", "1"]
    assert howwhy("stimuli", *options).returncode == 0
    folder = run / "explanation-panels" / "stimuli"
    stale = folder / "prediction" / "clip_99.gif"
    stale.write_bytes(b"GIF89a")
    again = howwhy("stimuli", *options)
    assert again.returncode == 2 and "already holds stimuli" in again.stderr
    assert stale.exists()
    replaced = howwhy("stimuli", *options, "--overwrite")
    assert replaced.returncode == 0, replaced.stderr
    assert not stale.exists()
    manifest = json.loads((folder / "manifest.json").read_text())
    assert sorted(manifest["files"]) == sorted(
        str(p.relative_to(folder)) for p in folder.rglob("*.gif")
    )
