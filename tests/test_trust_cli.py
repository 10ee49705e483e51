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
    result = howwhy("analyze", "--synthetic", "5", "--seed", "1", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("SYNTHETIC participants: 25 participants")
    assert (tmp_path / "figure_2_15.png").is_file()
    again = howwhy("analyze", str(tmp_path / "responses_synthetic.csv"), "--json")
    assert again.returncode == 0, again.stderr
    analysis = json.loads(again.stdout)
    assert analysis["data"] == "synthetic"
    assert analysis["trust"]["anova"]["df_within"] == 20
    assert set(analysis["prediction"]["t_tests"]) >= {"gep_vs_baseline", "symbolic_vs_text"}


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
    result = howwhy("stimuli", "--bottle", "9", "--out", str(tmp_path))
    assert result.returncode == 2
    assert "unknown bottle '9'" in result.stderr.strip().splitlines()[-1]


def test_analyze_checks_responses_against_the_stimuli_questions(tmp_path):
    questions = tmp_path / "questions.csv"
    questions.write_text("question,correct_action\n1,grasp\n3,twist\n")
    result = howwhy(
        "analyze", "--synthetic", "3", "--questions", str(questions), "--out", str(tmp_path / "out")
    )
    assert result.returncode == 0, result.stderr
    rows = (tmp_path / "out" / "responses_synthetic.csv").read_text().splitlines()[1:]
    assert {row.split(",")[3] for row in rows} == {"1", "3"}
    questions.write_text("question,correct_action\n1,grasp\n3,pull\n")
    result = howwhy(
        "analyze", str(tmp_path / "out" / "responses_synthetic.csv"), "--questions", str(questions)
    )
    assert result.returncode == 2
    assert "column 'correct_action': 'twist', but the robot's next action" in result.stderr
