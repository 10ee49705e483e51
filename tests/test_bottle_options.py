"""The chapter-2 studies' options: one dataclass of defaults each, the CLI passing only what the
user gave, --help showing the dataclasses' defaults; files keep full precision."""

import json

import pytest

from howwhy.inference.planners import as_chooser
from howwhy.studies.bottle import options as bo
from howwhy.studies.bottle.episodes import load_planner, rollout, run_episode
from howwhy.studies.cli.main import build_parser, main
from howwhy.studies.run.seeds import derive_seed


def test_stimuli_default_to_the_quick_scale_like_every_command():
    for command in ("stimuli", "study", "analyze"):
        argv = ["bottle", command]
        assert build_parser(argv).parse_args(argv).scale == "quick", command


def test_help_shows_the_dataclass_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["bottle", "study", "--help"])
    shown = " ".join(capsys.readouterr().out.split())
    assert f"default {bo.RobotOptions.default_text('runs')}" in shown
    assert "default 4 at quick scale, 31 at paper scale" in shown
    assert "default 1 at quick scale, 3 at paper scale" in shown
    with pytest.raises(SystemExit):
        main(["bottle", "stimuli", "--help"])
    shown = " ".join(capsys.readouterr().out.split())
    assert f"0-6, default {bo.LOOK_AHEAD}" in shown and "(default quick)" in shown


def _captured_options(monkeypatch, argv):
    seen = []

    class Stop(Exception):
        pass

    def fake(options, studies, *args, **kwargs):
        seen.append(options)
        raise Stop

    # `howwhy bottle study` runs through howwhy.studies.cli.bottle_study, and so on
    monkeypatch.setattr(f"howwhy.studies.cli.bottle_{argv[1]}.run_study_command", fake)
    with pytest.raises(Stop):
        main(argv)
    return seen[-1]


def test_study_passes_only_the_options_given(tmp_path, monkeypatch):
    argv = ["bottle", "study", "--planners", "symbolic", "--runs", "2"]
    options = _captured_options(monkeypatch, [*argv, "--out", str(tmp_path / "run")])
    assert options.study_options == {"real_haptic": False, "planners": ["symbolic"], "runs": 2}
    resolved = bo.RobotOptions.from_options(options.scale, options.study_options)
    assert (resolved.runs, resolved.training_seeds) == (2, bo.QUICK_TRAINING_SEEDS)
    assert resolved.bottles == bo.RobotOptions.bottles
    paper = bo.RobotOptions.from_options("paper", {})
    assert (paper.runs, paper.training_seeds) == (bo.PAPER_RUNS, bo.PAPER_TRAINING_SEEDS)


def test_stimuli_pass_the_planner_and_what_was_given(tmp_path, monkeypatch):
    argv = ["bottle", "stimuli", "--format", "mp4", "--out", str(tmp_path / "run")]
    options = _captured_options(monkeypatch, argv)
    assert options.study_options == {"planner": bo.COMMAND_PLANNER, "format": "mp4"}
    resolved = bo.PanelsOptions.from_options("quick", options.study_options)
    assert (resolved.bottle, resolved.look_ahead, resolved.every) == ("2", bo.LOOK_AHEAD, 8)


@pytest.mark.parametrize(
    "given, message",
    [
        ({"format": "avi"}, "format: 'avi' is not one of gif, mp4, frames"),
        ({"every": 0}, "every must be a whole number >= 1, got 0"),
        ({"frames": 3}, r"unknown \['frames'\]"),
    ],
)
def test_panels_options_refuse_bad_values(given, message):
    with pytest.raises(ValueError, match=message):
        bo.PanelsOptions.from_options("quick", given)


def test_trust_options_need_a_file_or_a_size():
    with pytest.raises(ValueError, match="responses: the trust analysis needs"):
        bo.AnalysisOptions.from_options("quick", {})
    with pytest.raises(ValueError, match="synthetic: at least 2"):
        bo.SyntheticOptions.from_options("quick", {"synthetic": 1})
    assert bo.SyntheticOptions.from_options("paper", {}).synthetic == 30


def test_episode_files_keep_full_precision():
    planner = load_planner("symbolic")
    episode = run_episode("2", planner, 5, max_actions=3)
    run = rollout("2", as_chooser(planner, derive_seed(5, "planner")), 5, 3)
    assert episode["peak_force"] == run.peak_force
    assert episode["distributions"] == run.distributions
    assert episode["post_conditions"] == [[float(x) for x in post] for post in run.post_conditions]
    assert json.loads(json.dumps(episode))["peak_force"] == run.peak_force
