"""`howwhy openlock study` and the openlock-transfer study (human protocol, simulated agents)."""

import json
from pathlib import Path

import numpy as np
import pytest

from howwhy.sims.openlock.names import CONDITIONS
from howwhy.sims.openlock.protocol import condition_rooms
from howwhy.studies.cli.main import main


def test_condition_rooms_follow_the_human_protocol():
    rng = np.random.default_rng(0)
    baseline = condition_rooms("CE4", rng)
    assert sorted(r for _, r in baseline) == [7, 8, 9, 10, 11] and {s for s, _ in baseline} == {
        "CE4"
    }
    transfer = condition_rooms("CC3-CE4", rng)
    assert sorted(r for _, r in transfer[:6]) == [1, 2, 3, 4, 5, 6]
    assert transfer[-1] == ("CE4", 7) and {s for s, _ in transfer[:6]} == {"CC3"}
    assert len(CONDITIONS) == 6


def test_study_command_json_and_resume(tmp_path, capsys):
    out = tmp_path / "study"
    args = ["openlock", "study", "--agents", "3", "--workers", "1", "--out", str(out)]
    assert main([*args, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary) == {"baseline", "baseline_sd", "transfer", "transfer_sd", "ttests"}
    assert len(summary["baseline"]["CC4"]) == 5 and len(summary["baseline_sd"]["CE4"]) == 5
    assert set(summary["transfer"]) == {"CC3-CC4", "CC3-CE4", "CE3-CC4", "CE3-CE4"}
    assert set(summary["transfer_sd"]) == set(summary["transfer"])
    test = summary["ttests"]["CE4"]
    assert set(test) == {"a", "b", "test", "t", "df", "p", "d", "d_ci"} and test["df"] == 4
    assert test["a"]["n"] == test["b"]["n"] == 3
    folder = out / "openlock-transfer"  # the registered study's folder in the run folder
    units = sorted(p.name for p in (folder / "units").iterdir())
    assert len(units) == 18 and (folder / "attempts.csv").exists()
    assert (folder / "figure_3_4.png").exists() and (out / "report.html").exists()
    config = json.loads((out / "config.json").read_text())
    # the options given (the subcommand's --ablation default among them), and every option of
    # the study as it ran, its defaults at the run's scale resolved
    assert config["options"]["study_options"] == {"agents": 3, "ablation": "none"}
    assert config["resolved_options"]["openlock-transfer"] == {
        "agents": 3,
        "conditions": list(CONDITIONS),
        "ablation": "none",
        "space": "faithful",
        "likelihood": "sample",
        "top_down": "text",
        "scoring": "chain",
        "study_seeds": 1,
        "levers": 4,
        "samples": None,
    }
    (folder / "units" / units[0]).unlink()
    (folder / "results.json").unlink()  # an interrupted run: not finished
    resume = [
        "openlock",
        "study",
        "--agents",
        "3",
        "--workers",
        "1",
        "--resume",
        str(out),
        "--json",
    ]
    assert main(resume) == 0
    assert json.loads(capsys.readouterr().out) == summary
    assert (folder / "units" / units[0]).exists()


def test_study_command_ablation_and_bad_options(tmp_path, capsys, howwhy):
    out = tmp_path / "ablated"
    argv = [
        "openlock",
        "study",
        "--agents",
        "2",
        "--workers",
        "1",
        "--conditions",
        "CC4",
        "--ablation",
        "bottom-up",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    assert "baseline CC4" in capsys.readouterr().out
    results = json.loads((out / "openlock-transfer" / "results.json").read_text())
    assert results["agents"] == 2 and list(results["summaries"]) == ["bottom-up"]
    assert main(["openlock", "study", "--conditions", "CC5"]) == 2
    assert "--conditions" in capsys.readouterr().err
    assert howwhy("openlock", "study", "--agents", "0")[0] == 2  # refused when parsed
    assert main(["openlock", "study", "--ablation", "sideways"]) == 2
    assert "--ablation: unknown 'sideways'" in capsys.readouterr().err
    resume = ["openlock", "study", "--agents", "3", "--resume", str(out)]
    assert main(resume) == 2
    assert "--agents 3 contradicts the run" in capsys.readouterr().err


@pytest.fixture
def nothing_runs(monkeypatch):
    """A refused command must not start its study (or read a room choice from the terminal)."""

    def ran(*args, **kwargs):
        raise AssertionError("the command ran instead of refusing")

    monkeypatch.setattr("howwhy.studies.cli.openlock.run_study_command", ran)
    monkeypatch.setattr("howwhy.sims.openlock.protocol.run_rooms", ran)


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["study", "--conditions", ""],
            "howwhy openlock: error: --conditions '' selects nothing (choose from CC4, CE4,",
        ),
        (
            ["study", "--conditions", " , "],
            "howwhy openlock: error: --conditions ' , ' selects nothing (choose from CC4,",
        ),
        (["study", "--agents", "0"], "argument --agents: 0 is below the minimum 1"),
        (["study", "--agents", "2.5"], "argument --agents: '2.5' is not a whole number"),
        (
            ["study", "--agents", "1000000000"],
            "argument --agents: 1000000000 is above the maximum 10000 (agents per condition",
        ),
        (["study", "--seed", "-1"], "argument --seed: -1 is below the minimum 0"),
        (["play", "--attempt-limit", "0"], "argument --attempt-limit: 0 is below the minimum 1"),
        (["play", "--room", "7.5"], "argument --room: '7.5' is not a whole number"),
        (["play", "--room", "17"], "argument --room: 17 is above the maximum 16"),
        # issue 25 item 8: options the compact learner has no use for, even at their defaults
        *(
            (
                ["study", "--space", "compact", flag, value],
                f"howwhy openlock: error: {flag} {value}: applies to --space faithful and "
                "sampled, not --space compact",
            )
            for flag, value in (
                ("--scoring", "chain"),
                ("--scoring", "subchain"),
                ("--top-down", "authors"),
            )
        ),
    ],
)
def test_openlock_options_are_refused_on_one_line(argv, message, tmp_path, nothing_runs, howwhy):
    """Issue 14 items 5 and 7: empty selections and numbers outside their range, exit 2."""
    code, _, err = howwhy(
        "openlock",
        *argv,
        *(
            ["--log", str(tmp_path / "l")]
            if argv[0] == "play"
            else ["--out", str(tmp_path / "run")]
        ),
    )
    assert code == 2
    [line] = err.splitlines()
    assert message in line
    assert not (tmp_path / "run").exists()


def test_study_json_says_on_stderr_where_the_results_went(tmp_path, capsys, monkeypatch, howwhy):
    """Issue 14 item 17: stdout is the JSON alone; stderr names the run folder, one line."""
    monkeypatch.chdir(tmp_path)
    argv = ["openlock", "study", "--agents", "1", "--conditions", "CC4", "--workers", "1"]
    code, out, err = howwhy(*argv, "--json")
    assert code == 0
    assert set(json.loads(out)) == {"baseline", "baseline_sd", "transfer", "transfer_sd", "ttests"}
    [run] = (tmp_path / "runs").iterdir()
    assert run.name.startswith("openlock-study-")
    assert err == f"results: {Path('runs') / run.name / 'openlock-transfer'}"
    assert (run / "openlock-transfer" / "results.json").exists()


def test_openlock_study_defaults_to_the_quick_scale_like_every_subcommand():
    """Issue 14 item 15: one default scale (quick) for every subcommand that runs a study."""
    from howwhy.studies.cli.main import build_parser

    for argv in (["openlock", "study"], ["rl", "run"], ["reproduce"]):
        assert build_parser(argv).parse_args(argv).scale == "quick", argv


def test_the_benchmark_prints_the_baseline_it_timed_not_an_extrapolation(capsys, monkeypatch):
    import importlib

    benchmarks = Path(__file__).resolve().parent.parent / "benchmarks"
    monkeypatch.syspath_prepend(str(benchmarks))
    bench = importlib.import_module("openlock")
    # the batched core: 5,000,000 env-steps in 0.5 s; the naive loop: 50,000 in 63.7 ms
    line = bench.per_step_report("batched core", 0.5, 5_000_000, 0.0637, 50_000, "naive FSM")
    assert capsys.readouterr().out.strip() == line
    assert "63.70 ms" in line and "(50,000 env-steps)" in line and "(5,000,000 env-steps)" in line
    assert "6370" not in line  # the 100x extrapolation is not printed as a timing
    assert line.endswith("-> 12.74x")


def test_an_ablation_writes_figure_3_5_and_says_so(tmp_path, capsys):
    # issue 15 item 12: fig. 3.4 is the full model, fig. 3.5 the ablated models
    out = tmp_path / "td"
    argv = ["openlock", "study", "--agents", "2", "--workers", "1", "--conditions", "CE4"]
    assert main([*argv, "--ablation", "top-down", "--out", str(out)]) == 0
    folder = out / "openlock-transfer"
    assert (folder / "figure_3_5.png").exists() and not (folder / "figure_3_4.png").exists()
    assert "figure figure_3_5.png: [SYNTHETIC DATA] Fig. 3.5" in capsys.readouterr().out


def test_study_seeds_report_spread_and_findings_per_seed(tmp_path, capsys):
    out = tmp_path / "seeds"
    argv = ["openlock", "study", "--agents", "3", "--workers", "1", "--space", "compact"]
    argv += ["--conditions", "CC4,CE4,CE3-CE4,CC3-CE4", "--study-seeds", "2", "--out", str(out)]
    assert main([*argv, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(summary) == {"baseline", "baseline_sd", "transfer", "transfer_sd", "ttests"}
    results = json.loads((out / "openlock-transfer" / "results.json").read_text())
    assert results["study_seeds"] == 2 and results["space"] == "compact"
    # the compact learner has no top-down or scoring choice: neither is recorded
    config = json.loads((out / "config.json").read_text())["options"]["study_options"]
    assert not {"top_down", "scoring"} & (set(results) | set(config))
    seeds = results["seeds"]
    assert [s["study_seed"] for s in seeds] == [0, 1]
    for seed in seeds:
        stats = seed["summaries"]["none"]
        assert len(stats["baseline_sd"]["CE4"]) == 5
        assert set(stats["ttests"]["CE4"]) >= {"t", "df", "p", "d", "d_ci"}
        assert "CE4 harder than CC4" in seed["findings"]
    # every test of both seeds in the key table, with d and its interval
    tests = (out / "openlock-transfer" / "tests.csv").read_text().splitlines()
    header = tests[0].split(",")
    assert {"a_sd", "b_sd", "t", "df", "p", "d", "d_low", "d_high"} <= set(header)
    assert {line.split(",")[0] for line in tests[1:]} == {"0", "1"}
    # the second seed's agents are new agents: other room orders, other attempts
    rows = (out / "openlock-transfer" / "attempts.csv").read_text().splitlines()
    assert {line.split(",")[0] for line in rows[1:]} == {"0", "1"}


def test_study_help_says_which_options_apply_to_which_space(howwhy):
    code, out, _ = howwhy("openlock", "study", "--help")
    text = " ".join(out.split())  # argparse wraps lines
    assert code == 0
    assert "compact: a teaching simplification, not the dissertation's model" in text
    assert "takes --likelihood, --top-down, --scoring, --samples" in text  # sampled
    assert "a flag a learner does not take is refused" in text
    assert "chain (as the authors' code scores" in text
    # the defaults shown are the study's own (TransferOptions), by scale where they differ
    assert "subchain prior (default chain)" in text
    assert "(default 16 at quick scale, 40 at paper scale; at most 10,000)" in text


def test_study_rejects_unknown_space_and_names_no_learning(tmp_path, howwhy):
    code, _, err = howwhy("openlock", "study", "--agents", "1", "--space", "tiny")
    assert code == 2 and "--space" in err
    code, _, err = howwhy("openlock", "study", "--agents", "1", "--ablation", "nothing")
    assert code != 0 and "no-learning" in err


def test_every_comparison_gives_t_d_and_an_exact_interval_for_d():
    from scipy import stats

    from howwhy.studies.openlock.comparisons import compare, test_text

    rng = np.random.default_rng(0)
    a, b = rng.normal(10, 2, 40), rng.normal(12, 2, 40)
    result = compare(a, b)
    reference = stats.ttest_ind(b, a)
    assert result["t"] == pytest.approx(reference.statistic, abs=1e-3) and result["df"] == 78
    pooled = np.sqrt((a.var(ddof=1) + b.var(ddof=1)) / 2)
    assert result["d"] == pytest.approx((b.mean() - a.mean()) / pooled, abs=1e-3)
    # the interval inverts the noncentral t: its ends put the observed t at the 97.5th / 2.5th
    # percentiles; and it lies close to the usual normal approximation at this size
    scale = np.sqrt(40 * 40 / 80)
    low, high = result["d_ci"]
    t = result["d"] * scale
    assert stats.nct.cdf(t, 78, low * scale) == pytest.approx(0.975, abs=2e-3)
    assert stats.nct.cdf(t, 78, high * scale) == pytest.approx(0.025, abs=2e-3)
    se = np.sqrt(80 / 1600 + result["d"] ** 2 / 160)
    assert low == pytest.approx(result["d"] - 1.96 * se, abs=0.02)
    assert high == pytest.approx(result["d"] + 1.96 * se, abs=0.02)
    # reversed groups: the same test with the sign flipped
    flipped = compare(b, a)
    assert flipped["t"] == -result["t"]
    assert flipped["d_ci"] == pytest.approx([-high, -low], abs=1e-8)  # brentq's tolerance
    paired = compare(a, b, paired=True)
    assert paired["test"] == "paired" and paired["df"] == 39
    assert paired["t"] == pytest.approx(stats.ttest_rel(b, a).statistic, abs=1e-3)
    welch = compare(a, rng.normal(12, 6, 40), equal_var=False)
    assert welch["test"] == "Welch" and welch["df"] < 78 and welch["df"] != int(welch["df"])
    assert test_text(result).startswith("t(78) = ") and ", d = " in test_text(result)
    assert test_text(paired).startswith("paired t(39) = ") and "d_z = " in test_text(paired)
    # no spread at all: nothing to test, said so
    none = compare([3, 3, 3], [3, 3, 3])
    assert none["t"] is None and none["d"] is None and "undefined" in test_text(none)


def test_findings_state_their_level_and_need_the_text_scale_for_a_null_claim():
    from howwhy.studies.openlock.transfer import comparisons, findings

    def units(condition, attempts):
        return [
            {"condition": condition, "agent": i, "rooms": [{"attempts": a}] * 7}
            for i, a in enumerate(attempts)
        ]

    # transfer to CE4: congruent faster, significant at .05 but not at the text's .01
    congruent = [10, 11, 12, 10, 11, 12, 10, 11]
    incongruent = [11, 12, 13, 11, 12, 14, 12, 12]
    by_variant = {"none": units("CE3-CE4", congruent) + units("CC3-CE4", incongruent)}
    rows = comparisons(by_variant)
    [row] = [r for r in rows if r["comparison"].startswith("transfer to CE4")]
    assert 0.01 < row["p"] < 0.05 and row["t"] > 0
    claim = "transfer to CE4: congruent easier than incongruent, p < .01"
    assert findings(rows, agents=8)[claim]["holds"] is False
    # no difference to CC4 at 8 agents: not assessed; the same numbers at 40 agents: holds
    by_variant = {"none": units("CC3-CC4", congruent) + units("CE3-CC4", congruent[::-1])}
    null = "transfer to CC4: no significant difference (p >= .05)"
    assert findings(comparisons(by_variant), agents=8)[null]["holds"] is None
    assert findings(comparisons(by_variant), agents=40)[null]["holds"] is True
