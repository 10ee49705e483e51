import json
import math

import numpy as np
import pytest
from howwhy.studies.bottle import synthetic_participants as sp
from howwhy.studies.bottle import trust_study as ts
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

HEADER = "participant_id,group,trust_rating,question,chosen_action,correct_action\n"

# A fixed table: 3 participants in each of 3 groups, 2 questions each.
FIXED = HEADER + "".join(
    f"{pid},{group},{rating},{q},{chosen},{correct}\n"
    for pid, group, rating, answers in [
        ("b1", "baseline", 40, "xx"),
        ("b2", "baseline", 55, "cx"),
        ("b3", "baseline", 35, "xx"),
        ("s1", "symbolic", 70, "cc"),
        ("s2", "symbolic", 62, "cx"),
        ("s3", "symbolic", 81, "cc"),
        ("g1", "gep", 77, "cc"),
        ("g2", "gep", 90, "cc"),
        ("g3", "gep", 58, "xc"),
    ]
    for q, mark in enumerate(answers, start=1)
    for chosen, correct in [("twist", "twist") if mark == "c" else ("pull", "push")]
)
TRUST = {"baseline": [40, 55, 35], "symbolic": [70, 62, 81], "gep": [77, 90, 58]}
ACCURACY = {"baseline": [0, 0.5, 0], "symbolic": [1, 0.5, 1], "gep": [1, 1, 0.5]}


def test_fixed_table_anova_and_t_tests_agree_with_scipy():
    analysis = ts.analyze(ts.parse_responses(FIXED, "fixed.csv"))
    for measure, values in (("trust", TRUST), ("prediction", ACCURACY)):
        expected = stats.f_oneway(*values.values())
        anova = analysis[measure]["anova"]
        assert anova["f"] == pytest.approx(expected.statistic, rel=1e-12)
        assert anova["p"] == pytest.approx(expected.pvalue, rel=1e-12)
        assert (anova["df_between"], anova["df_within"]) == (2, 6)
        assert set(analysis[measure]["t_tests"]) == {
            "gep_vs_symbolic",
            "gep_vs_baseline",
            "symbolic_vs_baseline",
        }
        for pair, test in analysis[measure]["t_tests"].items():
            first, second = pair.split("_vs_")
            reference = stats.ttest_ind(values[first], values[second])
            assert test["t"] == pytest.approx(reference.statistic, rel=1e-12)
            assert test["p"] == pytest.approx(reference.pvalue, rel=1e-12)
            assert test["df"] == 4
    assert analysis["prediction"]["chance"] == 1 / 8
    assert analysis["missing_groups"] == ["haptic", "text"]
    assert analysis["data"] == "participant responses"


def test_confidence_interval_is_students_t():
    values = np.array([40.0, 55, 35, 61, 47])
    mean, low, high = ts.mean_confidence_interval(values)
    ref_low, ref_high = stats.t.interval(0.95, 4, loc=values.mean(), scale=stats.sem(values))
    assert (mean, low, high) == pytest.approx((values.mean(), ref_low, ref_high), rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.lists(st.floats(0, 100, allow_nan=False), min_size=2, max_size=8),
        min_size=2,
        max_size=5,
    )
)
def test_anova_and_t_test_match_scipy_on_random_groups(groups):
    samples = [np.array(g) for g in groups]
    if any(np.ptp(s) < 1e-6 for s in samples):  # scipy's degenerate cases differ in spelling
        return
    ours, theirs = ts.one_way_anova(samples), stats.f_oneway(*samples)
    assert ours.f == pytest.approx(theirs.statistic, rel=1e-8, abs=1e-10)
    if np.isnan(theirs.pvalue):  # equal group means: scipy's F rounds below 0, ours is 0
        assert ours.p == pytest.approx(1.0)
    else:
        assert ours.p == pytest.approx(theirs.pvalue, rel=1e-6, abs=1e-12)
    test, reference = ts.independent_t_test(samples[0], samples[1]), stats.ttest_ind(*samples[:2])
    assert test.t == pytest.approx(reference.statistic, rel=1e-8, abs=1e-10)
    assert test.p == pytest.approx(reference.pvalue, rel=1e-6, abs=1e-12)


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
    with pytest.raises(ts.ResponseFormatError) as error:
        ts.parse_responses(text, "responses.csv")
    assert str(error.value).startswith("responses.csv")
    assert message in str(error.value)


def test_extra_columns_and_column_order_are_accepted(tmp_path):
    path = tmp_path / "r.csv"
    path.write_text(  # with a byte-order mark and Windows line ends, as spreadsheets export
        "\ufeffgroup,age,participant_id,correct_action,chosen_action,question,trust_rating\r\n"
        "gep,20,p1,push,push,1,80\r\ngep,20,p1,pull,twist,2,80\r\n",
        encoding="utf-8",
    )
    (participant,) = ts.load_responses(path).participants
    assert (participant.trust_rating, participant.prediction_accuracy) == (80, 0.5)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ts.ResponseFormatError, match="no such file"):
        ts.load_responses(tmp_path / "absent.csv")


def test_prediction_questions_skip_releases_and_end_with_nothing():
    questions = sp.prediction_questions("approach grasp push twist unpush pull".split())
    assert questions == [(1, "grasp"), (2, "push"), (3, "twist"), (5, "pull"), (6, "nothing")]
    with pytest.raises(ValueError, match="action 1 'jump'"):
        sp.prediction_questions(["grasp", "jump"])


def test_synthetic_participants_are_labelled_and_deterministic():
    text = sp.synthetic_csv(seed=3, participants_per_group=4)
    assert text == sp.synthetic_csv(seed=3, participants_per_group=4)
    assert text != sp.synthetic_csv(seed=4, participants_per_group=4)
    lines = text.splitlines()
    assert lines[0].endswith(",data") and all(line.endswith(",synthetic") for line in lines[1:])
    responses = ts.parse_responses(text, "synthetic.csv")
    assert responses.synthetic and len(responses.participants) == 20
    analysis = ts.analyze(responses)
    assert analysis["data"] == "synthetic"
    assert ts.headline(analysis).startswith("SYNTHETIC participants")
    assert "SYNTHETIC" in ts.plot_figure_2_15(analysis)._suptitle.get_text()


def test_analysis_recovers_the_generators_group_values():
    analysis = ts.analyze(sp.synthetic_responses(seed=0, participants_per_group=2000))
    for group, model in sp.DEFAULT_GROUP_MODELS.items():
        assert analysis["prediction"]["groups"][group]["mean"] == pytest.approx(
            model.expected_accuracy, abs=0.02
        )
        assert analysis["trust"]["groups"][group]["mean"] == pytest.approx(model.trust_mean, abs=2)


def test_power_grows_with_participants():
    questions = sp.prediction_questions(sp.DEFAULT_EXECUTION)
    small = sp.power(np.random.default_rng(0), questions, 8, 200)
    large = sp.power(np.random.default_rng(0), questions, 60, 200)
    for key in ("trust_anova", "prediction_anova", "prediction_gep_vs_baseline"):
        assert 0 <= small[key] < large[key] <= 1


def test_write_analysis_writes_every_file(tmp_path):
    responses = ts.parse_responses(FIXED, "fixed.csv")
    analysis = ts.write_analysis(responses, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(ts.OUTPUT_FILES)
    assert json.loads((tmp_path / "analysis.json").read_text()) == json.loads(json.dumps(analysis))
    rows = (tmp_path / "statistics.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * (1 + 3) and "data" not in rows[0]


def test_undefined_statistics_are_null_not_nan():
    text = HEADER + "a,gep,50,1,push,push\nb,gep,50,1,push,push\nc,text,50,1,push,push\n"
    text += "d,text,50,1,push,push\n"
    analysis = ts.analyze(ts.parse_responses(text))
    assert analysis["trust"]["anova"]["f"] is None
    assert analysis["trust"]["t_tests"]["gep_vs_text"]["t"] is None
    assert not math.isnan(analysis["trust"]["groups"]["gep"]["mean"])
    json.dumps(analysis, allow_nan=False)


def test_registered_study_runs_and_labels_everything(tmp_path):
    from howwhy.studies.run.executor import make_executor
    from howwhy.studies.run.folder import RunOptions, run_study
    from howwhy.studies.run.registry import _STUDIES

    options = RunOptions(scale="quick", seed=0, out=tmp_path)
    executor = make_executor("local", 1, None)
    try:
        results = run_study(_STUDIES["trust-study-synthetic"], tmp_path, options, executor, None)
    finally:
        executor.close()
    assert results["data"] == "synthetic" and results["headline"].startswith("SYNTHETIC")
    assert results["trust_anova"]["df_between"] == 4 and results["trust_anova"]["df_within"] == 145
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert all("SYNTHETIC" in a["reading"] for a in manifest["artifacts"])
    for path in tmp_path.glob("*.csv"):
        assert path.read_text().splitlines()[1].endswith(",synthetic"), path.name


def test_answers_from_the_stimuli_are_checked(tmp_path):
    questions = tmp_path / "questions.csv"
    questions.write_text("question,clip,correct_action\n1,clip_01.gif,push\n2,clip_02.gif,twist\n")
    answers = ts.load_answers(questions)
    assert answers == {1: "push", 2: "twist"}
    good = HEADER + "p1,gep,50,1,pull,push\np1,gep,50,2,twist,twist\n"
    assert ts.parse_responses(good, "r.csv", answers).participants[0].correct == 1
    with pytest.raises(ts.ResponseFormatError, match="row 2 .*'correct_action': 'pull', but"):
        ts.parse_responses(HEADER + "p1,gep,50,1,pull,push\np1,gep,50,2,twist,pull\n", "r", answers)
    with pytest.raises(ts.ResponseFormatError, match="the stimuli have no question 3"):
        ts.parse_responses(HEADER + "p1,gep,50,3,pull,push\n", "r.csv", answers)
    questions.write_text("question,correct_action\n1,jump\n")
    with pytest.raises(ts.ResponseFormatError, match="row 1 .*unknown choice 'jump'"):
        ts.load_answers(questions)
