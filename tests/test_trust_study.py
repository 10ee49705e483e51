import csv
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from howwhy.studies.bottle import synthetic_participants as sp
from howwhy.studies.bottle import trust_analysis as ta
from howwhy.studies.bottle import trust_responses as tr
from howwhy.studies.bottle import trust_study as ts
from howwhy.studies.run.registry import all_studies

HEADER = "participant_id,group,trust_rating,question,chosen_action,correct_action\n"

# A table small enough to work by hand: 3 participants in each of 3 groups, 4 questions each.
# Trust: baseline 40 50 60, symbolic 55 65 75, gep 70 80 90 (means 50, 65, 80; sd 10 each).
# Questions right: baseline 0 1 2, symbolic 1 2 3, gep 2 3 4 (accuracy means .25, .5, .75).
PEOPLE = [
    ("b1", "baseline", 40, 0),
    ("b2", "baseline", 50, 1),
    ("b3", "baseline", 60, 2),
    ("s1", "symbolic", 55, 1),
    ("s2", "symbolic", 65, 2),
    ("s3", "symbolic", 75, 3),
    ("g1", "gep", 70, 2),
    ("g2", "gep", 80, 3),
    ("g3", "gep", 90, 4),
]
FIXED = HEADER + "".join(
    f"{pid},{group},{rating},{q},{'twist' if q <= right else 'pull'},twist\n"
    for pid, group, rating, right in PEOPLE
    for q in range(1, 5)
)
T_975_2 = 4.302652729749464  # Student t quantile t_{0.975} with 2 degrees of freedom


def test_fixed_table_statistics_by_hand():
    analysis = ta.analyze(tr.parse_responses(FIXED, "fixed.csv"))
    trust, prediction = analysis["trust"], analysis["prediction"]
    # SS_between = 3 (15^2 + 0 + 15^2) = 1350, SS_within = 3 * 200 = 600: F = 675 / 100
    assert trust["anova"]["f"] == pytest.approx(6.75)
    assert (trust["anova"]["df_between"], trust["anova"]["df_within"]) == (2, 6)
    # F(2, d) has survival function (1 + 2F/d)^(-d/2)
    assert trust["anova"]["p"] == pytest.approx(3.25**-3)
    # SS_between = 3 (2 * .25^2) = .375, SS_within = 3 * .125: F = .1875 / .0625
    assert prediction["anova"]["f"] == pytest.approx(3.0)
    assert prediction["anova"]["p"] == pytest.approx(2.0**-3)
    # pooled variance 100 (trust) / .0625 (prediction), standard error sqrt(var * 2/3)
    expected_t = {
        "trust": {"gep_vs_symbolic": 15, "gep_vs_baseline": 30, "symbolic_vs_baseline": 15},
        "prediction": {
            "gep_vs_symbolic": 0.25,
            "gep_vs_baseline": 0.5,
            "symbolic_vs_baseline": 0.25,
        },
    }
    for measure, sd in (("trust", 10.0), ("prediction", 0.25)):
        tests = analysis[measure]["t_tests"]
        assert set(tests) == set(expected_t[measure])
        for pair, difference in expected_t[measure].items():
            t = difference / (sd * math.sqrt(2 / 3))
            assert tests[pair]["t"] == pytest.approx(t)
            assert tests[pair]["df"] == 4
            assert tests[pair]["p"] == pytest.approx(2 * stats.t.sf(t, 4))
    baseline = trust["groups"]["baseline"]
    half = T_975_2 * 10 / math.sqrt(3)
    assert (baseline["n"], baseline["mean"], baseline["sd"]) == (3, pytest.approx(50), 10)
    assert baseline["ci95"] == pytest.approx([50 - half, 50 + half])
    assert prediction["groups"]["gep"]["ci95"] == pytest.approx(
        [0.75 - T_975_2 * 0.25 / math.sqrt(3), 0.75 + T_975_2 * 0.25 / math.sqrt(3)]
    )
    assert prediction["chance"] == 1 / 8
    assert analysis["missing_groups"] == ["haptic", "text"]
    assert analysis["data"] == "participant responses"


def test_confidence_interval_of_one_value_is_undefined():
    mean, low, high = ta.mean_confidence_interval(np.array([40.0]))
    assert mean == 40 and math.isnan(low) and math.isnan(high)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(0, 100, allow_nan=False), min_size=2, max_size=8),
    st.lists(st.floats(0, 100, allow_nan=False), min_size=2, max_size=8),
)
def test_two_group_anova_is_the_squared_t_test(a, b):
    """With two groups the ANOVA's F is the pooled t statistic squared, with the same p."""
    if np.ptp(a) < 1e-6 and np.ptp(b) < 1e-6:
        return  # constant data: both undefined
    anova, test = ta.one_way_anova([a, b]), ta.independent_t_test(a, b)
    assert anova.f == pytest.approx(test.t**2, rel=1e-6, abs=1e-9)
    assert (anova.df_between, anova.df_within) == (1, test.df)
    assert anova.p == pytest.approx(test.p, rel=1e-6, abs=1e-9)
    assert ta.independent_t_test(b, a).t == pytest.approx(-test.t)


def _bad(row: str, header: str = HEADER) -> str:
    good = "p1,gep,50,1,push,push\n"
    return header + good + row


@pytest.mark.parametrize(
    "text, message",
    [
        (_bad("p2,control,50,1,push,push\n"), "row 2 (line 3), column 'group': unknown group"),
        (_bad("p2,gep,101,1,push,push\n"), "row 2 (line 3), column 'trust_rating': rating 101"),
        (_bad("p2,gep,-3,1,push,push\n"), "row 2 (line 3), column 'trust_rating': rating -3"),
        (_bad("p2,gep,nan,1,push,push\n"), "column 'trust_rating': rating nan"),
        (_bad("p2,gep,high,1,push,push\n"), "column 'trust_rating': 'high' is not a number"),
        (_bad("p2,gep,50,0,push,push\n"), "row 2 (line 3), column 'question': question 0"),
        (_bad("p2,gep,50,1,unpush,push\n"), "column 'chosen_action': unknown choice 'unpush'"),
        (_bad("p2,gep,50,1,push,approach\n"), "column 'correct_action': unknown choice"),
        (_bad(",gep,50,1,push,push\n"), "row 2 (line 3), column 'participant_id': empty"),
        (_bad("p1,text,50,2,push,push\n"), "row 2 (line 3), column 'group': participant 'p1'"),
        (_bad("p1,gep,60,2,push,push\n"), "row 2 (line 3), column 'trust_rating': participant"),
        (_bad("p1,gep,50,1,push,push\n"), "column 'question': participant 'p1' answered question"),
        (_bad("p2,gep,50,1,push\n"), "row 2 (line 3): has 5 fields, the header has 6"),
        (_bad("p2,gep,50,1,push,push,extra\n"), "row 2 (line 3): has"),
        (
            "participant_id,group,question,chosen_action,correct_action\np1,gep,1,push,push\n",
            "line 1: missing column 'trust_rating'",
        ),
        (HEADER, "no response rows"),
        ("", "no header row"),
        (
            HEADER.strip() + ",data\np1,gep,50,1,push,push,synthetic\np2,gep,50,1,push,push,\n",
            "row 2 (line 3), column 'data'",
        ),
    ],
)
def test_malformed_csv_is_rejected_with_row_and_column(text, message):
    with pytest.raises(tr.ResponseFormatError) as error:
        tr.parse_responses(text, "responses.csv")
    assert str(error.value).startswith("responses.csv")
    assert message in str(error.value)


def test_extra_columns_and_column_order_are_accepted(tmp_path):
    path = tmp_path / "r.csv"
    path.write_text(  # with a byte-order mark and Windows line ends, as spreadsheets export
        "\ufeffgroup,age,participant_id,correct_action,chosen_action,question,trust_rating\r\n"
        "gep,20,p1,push,push,1,80\r\ngep,20,p1,pull,twist,2,80\r\n",
        encoding="utf-8",
    )
    (participant,) = tr.load_responses(path).participants
    assert (participant.trust_rating, participant.prediction_accuracy) == (80, 0.5)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(tr.ResponseFormatError, match="no such file"):
        tr.load_responses(tmp_path / "absent.csv")


def test_prediction_questions_skip_releases_and_end_with_nothing():
    questions = tr.prediction_questions("approach grasp push twist unpush pull".split())
    assert questions == [(1, "grasp"), (2, "push"), (3, "twist"), (5, "pull"), (6, "nothing")]
    with pytest.raises(ValueError, match="action 1 'jump'"):
        tr.prediction_questions(["grasp", "jump"])


def test_synthetic_participants_are_labelled_and_deterministic():
    text = sp.synthetic_csv(seed=3, participants_per_group=4)
    assert text == sp.synthetic_csv(seed=3, participants_per_group=4)
    assert text != sp.synthetic_csv(seed=4, participants_per_group=4)
    lines = text.splitlines()
    assert lines[0].endswith(",data") and all(line.endswith(",synthetic") for line in lines[1:])
    responses = tr.parse_responses(text, "synthetic.csv")
    assert responses.synthetic and len(responses.participants) == 20
    analysis = ta.analyze(responses)
    assert analysis["data"] == "synthetic"
    assert ta.headline(analysis).startswith("SYNTHETIC participants")
    assert "SYNTHETIC" in ta.plot_figure_2_15(analysis)._suptitle.get_text()


def test_analysis_recovers_the_generators_group_values():
    text = sp.synthetic_csv(seed=0, participants_per_group=2000)
    analysis = ta.analyze(tr.parse_responses(text, "synthetic.csv"))
    for group, model in sp.DEFAULT_GROUP_MODELS.items():
        assert analysis["prediction"]["groups"][group]["mean"] == pytest.approx(
            model.expected_accuracy, abs=0.02
        )
        assert analysis["trust"]["groups"][group]["mean"] == pytest.approx(model.trust_mean, abs=2)


def test_power_grows_with_participants():
    questions = tr.prediction_questions(sp.DEFAULT_EXECUTION)
    small = sp.power(np.random.default_rng(0), questions, 8, 200)
    large = sp.power(np.random.default_rng(0), questions, 60, 200)
    for key in ("trust_anova", "prediction_anova", "prediction_gep_vs_baseline"):
        assert 0 <= small[key] < large[key] <= 1


def test_write_analysis_writes_every_file(tmp_path):
    responses = tr.parse_responses(FIXED, "fixed.csv")
    analysis = ta.write_analysis(responses, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(ta.OUTPUT_FILES)
    assert json.loads((tmp_path / "analysis.json").read_text()) == json.loads(json.dumps(analysis))
    rows = (tmp_path / "statistics.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * (1 + 3) and "data" not in rows[0]
    assert rows[1] == 'trust,one-way ANOVA,all,F,6.75,"2, 6",0.029130632680928543,'  # no note
    # every CSV keeps full precision (the report and the terminal round for people)
    means = list(csv.DictReader((tmp_path / "group_means.csv").open()))[0]
    group = analysis["trust"]["groups"]["baseline"]
    assert float(means["trust_ci_low"]) == group["ci95"][0] == 25.1586228824967
    prediction = analysis["prediction"]["groups"]["baseline"]
    assert float(means["prediction_ci_high"]) == prediction["ci95"][1]


def test_undefined_statistics_are_null_not_nan():
    text = HEADER + "a,gep,50,1,push,push\nb,gep,50,1,push,push\nc,text,50,1,push,push\n"
    text += "d,text,50,1,push,push\n"
    analysis = ta.analyze(tr.parse_responses(text))
    assert analysis["trust"]["anova"]["f"] is None
    assert analysis["trust"]["t_tests"]["gep_vs_text"]["t"] is None
    assert not math.isnan(analysis["trust"]["groups"]["gep"]["mean"])
    json.dumps(analysis, allow_nan=False)


def test_registered_study_runs_and_labels_everything(tmp_path):
    results = _run(all_studies()[ts.SYNTHETIC_STUDY], tmp_path)
    assert results["data"] == "synthetic" and results["headline"].startswith("SYNTHETIC")
    assert results["trust_anova"]["df_between"] == 4 and results["trust_anova"]["df_within"] == 145
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert all("SYNTHETIC" in a["reading"] for a in manifest["artifacts"])
    for path in tmp_path.glob("*.csv"):
        assert path.read_text().splitlines()[1].endswith(",synthetic"), path.name


def test_answers_from_the_stimuli_are_checked(tmp_path):
    questions = tmp_path / "questions.csv"
    questions.write_text("question,clip,correct_action\n1,clip_01.gif,push\n2,clip_02.gif,twist\n")
    answers = tr.load_answers(questions)
    assert answers == {1: "push", 2: "twist"}
    good = HEADER + "p1,gep,50,1,pull,push\np1,gep,50,2,twist,twist\n"
    assert tr.parse_responses(good, "r.csv", answers).participants[0].correct == 1
    with pytest.raises(tr.ResponseFormatError, match="row 2 .*'correct_action': 'pull', but"):
        tr.parse_responses(HEADER + "p1,gep,50,1,pull,push\np1,gep,50,2,twist,pull\n", "r", answers)
    with pytest.raises(tr.ResponseFormatError, match="the stimuli have no question 3"):
        tr.parse_responses(HEADER + "p1,gep,50,3,pull,push\n", "r.csv", answers)
    questions.write_text("question,correct_action\n1,jump\n")
    with pytest.raises(tr.ResponseFormatError, match="row 1 .*unknown choice 'jump'"):
        tr.load_answers(questions)


def _run(study, folder, study_options=None):
    from howwhy.studies.run.executor import make_executor
    from howwhy.studies.run.folder import RunOptions, run_study

    options = RunOptions(scale="quick", seed=0, out=folder, study_options=study_options or {})
    executor = make_executor("local", 1, None)
    try:
        return run_study(study, folder, options, executor, None)
    finally:
        executor.close()


def test_trust_analysis_study_reads_its_options(tmp_path):
    responses = tmp_path / "responses.csv"
    responses.write_text(FIXED)
    questions = tmp_path / "questions.csv"
    questions.write_text("question,correct_action\n" + "".join(f"{q},twist\n" for q in range(1, 5)))
    folder = tmp_path / "run"
    options = {"responses": str(responses), "questions": str(questions)}
    results = _run(ts.TRUST_ANALYSIS, folder, options)
    assert "data" not in results or results["data"] == "participant responses"
    assert results["participants"] == 9 and results["trust_anova"]["f"] == pytest.approx(6.75)
    assert sorted(p.name for p in folder.iterdir() if p.suffix != ".json") == sorted(
        name for name in ta.OUTPUT_FILES if not name.endswith(".json")
    )
    questions.write_text("question,correct_action\n1,pull\n")
    with pytest.raises(tr.ResponseFormatError, match="'correct_action': 'twist', but"):
        _run(ts.TRUST_ANALYSIS, tmp_path / "again", options)


def test_synthetic_study_takes_the_group_size_and_questions(tmp_path):
    questions = tmp_path / "questions.csv"
    questions.write_text("question,correct_action\n1,grasp\n3,twist\n")
    folder = tmp_path / "run"
    results = _run(
        all_studies()[ts.SYNTHETIC_STUDY], folder, {"synthetic": 4, "questions": str(questions)}
    )
    assert results["participants"] == 5 * 4
    rows = (folder / "responses_synthetic.csv").read_text().splitlines()[1:]
    assert {row.split(",")[3] for row in rows} == {"1", "3"}
    # the same participants as `howwhy bottle analyze --synthetic 4` without --out
    _, responses = ts.synthetic_responses(ts.participants_seed(0), 4, tr.load_answers(questions))
    on_disk = json.loads((folder / "analysis.json").read_text())
    assert on_disk == json.loads(json.dumps(ta.analyze(responses)))


def _constant_groups(gep: float, baseline: float) -> str:
    rows = [("g1", "gep", gep), ("g2", "gep", gep), ("b1", "baseline", baseline)]
    rows.append(("b2", "baseline", baseline))
    return HEADER + "".join(f"{p},{g},{r},1,push,push\n" for p, g, r in rows)


def test_zero_within_group_variance_reports_null_and_says_why():
    from howwhy.studies.run.atomic import json_text

    analysis = ta.analyze(tr.parse_responses(_constant_groups(80, 40), "constant.csv"))
    anova = analysis["trust"]["anova"]
    # F = SS_between / 0 is infinite: no number, and no p-value that would read as a result
    assert (anova["f"], anova["p"], anova["df_between"], anova["df_within"]) == (None, None, 1, 2)
    assert anova["note"] == "zero within-group variance: F is undefined (infinite)"
    test = analysis["trust"]["t_tests"]["gep_vs_baseline"]
    assert (test["t"], test["p"], test["df"]) == (None, None, 2)
    assert test["note"] == "zero variance in both groups: t is undefined (infinite)"
    # every accuracy is 1: no variance within or between groups, 0/0
    anova = analysis["prediction"]["anova"]
    assert (anova["f"], anova["p"]) == (None, None)
    assert anova["note"] == "every value is equal: F is undefined (0/0)"
    note = analysis["prediction"]["t_tests"]["gep_vs_baseline"]["note"]
    assert note == "every value is equal: t is undefined (0/0)"
    assert "Infinity" not in json_text(analysis) and "NaN" not in json_text(analysis)
    assert json.loads(json.dumps(analysis, allow_nan=False)) == analysis  # nothing to clean
    line = ta.headline(analysis)
    assert "trust: ANOVA undefined (zero within-group variance: F is undefined (infinite))" in line
    rows = ta.statistics_rows(analysis)
    assert rows[0]["value"] is None and rows[0]["note"] == anova_note(analysis, "trust")
    defined = ta.analyze(tr.parse_responses(FIXED, "fixed.csv"))
    assert "note" not in defined["trust"]["anova"] and ta.statistics_rows(defined)[0]["note"] == ""


def anova_note(analysis, measure):
    return analysis[measure]["anova"]["note"]


def test_one_participant_group_says_why_sd_and_ci_are_null():
    text = HEADER + "a,gep,50,1,push,push\nb,text,40,1,push,push\nc,text,60,1,push,push\n"
    group = ta.analyze(tr.parse_responses(text))["trust"]["groups"]["gep"]
    assert (group["sd"], group["ci95"]) == (None, [None, None])
    assert group["note"] == "one participant: sd and 95% CI are undefined"


def test_write_analysis_of_degenerate_data_is_valid_json(tmp_path):
    responses = tr.parse_responses(_constant_groups(80, 40), "constant.csv")
    analysis = ta.write_analysis(responses, tmp_path)
    text = (tmp_path / "analysis.json").read_text()
    assert "Infinity" not in text and json.loads(text) == analysis
    rows = (tmp_path / "statistics.csv").read_text().splitlines()
    assert rows[0].endswith(",note")
    assert (
        rows[1] == 'trust,one-way ANOVA,all,F,,"1, 2",,zero within-group variance: F is '
        "undefined (infinite)"
    )


def test_a_directory_or_unreadable_file_is_named(tmp_path):
    with pytest.raises(tr.ResponseFormatError, match=f"^{tmp_path}: a directory, not a CSV file"):
        tr.load_responses(tmp_path)
    with pytest.raises(tr.ResponseFormatError, match="a directory, not a CSV file"):
        tr.load_answers(tmp_path)
