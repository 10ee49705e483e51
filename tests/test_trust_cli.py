import json
import subprocess
import sys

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
