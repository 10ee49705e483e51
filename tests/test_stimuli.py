import csv
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from howwhy.studies.bottle import explanation_panels, filming, stimuli
from howwhy.studies.run.seeds import derive_seed

OPENS = "approach grasp push twist unpush pull".split()  # opens bottle 2 (push-twist)
FORGETS_PUSH = "approach grasp twist pull".split()  # the lock holds the cap
CAMERA = (80, 60)
STYLE = stimuli.PanelStyle(max_force=100.0, width=120, height=90)


def scripted(actions):
    """A planner stand-in that replays ``actions`` with one-hot distributions."""
    actions = tuple(actions)

    def choose(executed, condition):
        if len(executed) >= len(actions):
            return None, {}
        return actions[len(executed)], {actions[len(executed)]: 1.0}

    return choose


def alternating():
    """Chooser per run (seed -> chooser): runs alternate between opening and forgetting the push."""
    runs = itertools.count()
    return lambda seed: scripted(OPENS if next(runs) % 2 == 0 else FORGETS_PUSH)


@pytest.fixture(scope="module")
def found():
    return filming.find_executions("2", 0, alternating(), max_tries=4, every=40, camera_size=CAMERA)


def test_find_executions_records_success_failure_and_a_new_success(found):
    seeds = [derive_seed(0, "stimulus run", "2", k) for k in range(3)]
    assert {k: (r.seed, r.success) for k, r in found.items()} == {
        "success": (seeds[0], True),
        "failure": (seeds[1], False),
        "prediction": (seeds[2], True),
    }
    run = found["success"]
    assert run.actions == OPENS and run.lock == "push"
    assert len(run.boundaries) == len(OPENS) and run.boundaries[-1] == len(run.frames)
    assert all(f.camera.shape == (60, 80, 3) for f in run.frames)
    # each frame belongs to the action being executed; frame 0 is before the first action
    assert [f.step for f in run.frames[:2]] == [-1, 0]
    assert run.distributions[2] == {"push": 1.0}


def test_missing_outcome_is_a_clear_error():
    with pytest.raises(filming.StimulusError, match="bottle 2: no failure in 2 robot runs") as e:
        filming.find_executions("2", 0, lambda seed: scripted(OPENS), 2, 40, camera_size=CAMERA)
    assert e.value.parameter == "max_tries"


def test_panels_per_group(found):
    renderer = stimuli.PanelRenderer(found["success"], STYLE)
    frame = found["success"].frames[5]
    assert renderer.panel("baseline", frame) is None
    for group in ("symbolic", "haptic", "gep", "text"):
        assert renderer.panel(group, frame).shape == (90, 120, 3)
    assert (renderer.panel("text", frame) == 255).all()  # blank until the run is over
    view = renderer.view(frame.step)
    assert view.chosen == found["success"].actions[frame.step]
    assert view.executed == tuple(found["success"].actions[: frame.step])


def test_write_stimuli_gif(found, tmp_path):
    manifest = stimuli.write_stimuli(found, tmp_path, STYLE, "gif", fps=6)
    for group in ("baseline", "symbolic", "haptic", "gep", "text"):
        for slot in ("success", "failure"):
            assert (tmp_path / "familiarisation" / group / f"{slot}.gif").is_file()
    with Image.open(tmp_path / "familiarisation" / "baseline" / "success.gif") as gif:
        assert gif.size == CAMERA  # the baseline group sees the camera only
    with Image.open(tmp_path / "familiarisation" / "gep" / "success.gif") as gif:
        assert gif.size == (CAMERA[0] + STYLE.width, STYLE.height)
    with Image.open(tmp_path / "familiarisation" / "text" / "failure.gif") as gif:
        gif.seek(gif.n_frames - 1)
        assert gif.info["duration"] == 1000 * stimuli.TEXT_HOLD_SECONDS
        last = np.asarray(gif.convert("RGB"))
        assert (last[:, CAMERA[0] :] < 100).any()  # the summary's text is up at the end

    with (tmp_path / "prediction" / "questions.csv").open() as handle:
        questions = list(csv.DictReader(handle))
    # clip 4 (before unpush) is skipped; the last clip's answer is "nothing"
    assert [(q["question"], q["correct_action"]) for q in questions] == [
        ("1", "grasp"),
        ("2", "push"),
        ("3", "twist"),
        ("5", "pull"),
        ("6", "nothing"),
    ]
    for question in questions:
        with Image.open(tmp_path / question["clip"]) as clip:
            assert clip.size == CAMERA  # no panels in the prediction phase
    header = (tmp_path / "responses_template.csv").read_text().strip()
    assert header == "participant_id,group,trust_rating,question,chosen_action,correct_action"
    assert len(manifest["steps"]) == len(OPENS)
    on_disk = json.loads((tmp_path / "manifest.json").read_text())
    assert on_disk["executions"]["failure"]["actions"] == FORGETS_PUSH
    assert "without pushing" in on_disk["text_summaries"]["failure"]
    assert all((tmp_path / name).exists() for name in on_disk["files"])


def test_write_stimuli_frame_folders(found, tmp_path):
    stimuli.write_stimuli(found, tmp_path, STYLE, "frames", fps=6, groups=("text",))
    folder = tmp_path / "familiarisation" / "text" / "success"
    with (folder / "durations.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == len(found["success"].frames) + 1
    assert rows[-1]["milliseconds"] == str(1000 * stimuli.TEXT_HOLD_SECONDS)
    assert all((folder / row["frame"]).is_file() for row in rows)


def test_beside_pads_the_shorter_image():
    image = stimuli.beside(np.zeros((60, 80, 3), np.uint8), np.zeros((90, 10, 3), np.uint8))
    assert image.shape == (90, 90, 3) and (image[60:, :80] == 255).all()


def test_bad_bottle_and_planner_are_named():
    with pytest.raises(filming.StimulusError, match="unknown bottle '9'") as error:
        filming.check_parameters("9", "symbolic")
    assert error.value.parameter == "bottle"
    with pytest.raises(filming.StimulusError, match="^planner 'random' is not one of") as error:
        filming.candidate_planners("random", haptic_available=False)
    assert error.value.parameter == "planner"
    assert filming.candidate_planners("auto", haptic_available=False) == ["symbolic"]
    assert filming.candidate_planners("auto", haptic_available=True) == ["gep", "symbolic"]
    with pytest.raises(filming.StimulusError, match="needs a trained haptic model"):
        filming.planner_choosers("gep", haptic=None)


def _run_panels(folder, study_options=None):
    from howwhy.studies.run.executor import make_executor
    from howwhy.studies.run.folder import RunOptions, run_study
    from howwhy.studies.run.registry import all_studies

    options = RunOptions(scale="quick", seed=0, out=folder, study_options=study_options or {})
    executor = make_executor("local", 1, None)
    try:
        return run_study(all_studies()["explanation-panels"], folder, options, executor, None)
    finally:
        executor.close()


def test_explanation_panels_study_reads_its_options(tmp_path):
    with pytest.raises(filming.StimulusError, match="unknown bottle '9'"):
        _run_panels(tmp_path, {"bottle": "9"})


@pytest.mark.slow
def test_explanation_panels_study_runs(tmp_path):
    results = _run_panels(tmp_path, {"format": "frames", "every": 24, "max_force": 50.0})
    assert results["data"] == "synthetic" and results["stimulus_files"] > 10
    assert results["max_force"] == 50.0 and set(results["run_seeds"]) == {
        "success",
        "failure",
        "prediction",
    }
    assert (tmp_path / "success_steps.png").is_file()
    gep = tmp_path / "stimuli" / "familiarisation" / "gep" / "success"
    assert (gep / "durations.csv").is_file()  # format "frames" reached the study


def test_symbolic_planner_drives_a_recorded_run():
    choose = filming.planner_choosers("symbolic")(0)
    run = filming.record_execution("2", 0, choose, every=60, camera_size=CAMERA)
    assert run.actions and len(run.distributions) == len(run.actions)
    for action, distribution in zip(run.actions, run.distributions, strict=True):
        assert distribution[action] > 0
        assert sum(distribution.values()) == pytest.approx(1.0)


def _files(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def test_write_stimuli_never_mixes_old_and_new(found, tmp_path):
    stimuli.write_stimuli(found, tmp_path, STYLE, "gif", fps=6, groups=("text",))
    before = _files(tmp_path)
    with pytest.raises(filming.StimulusError, match="already holds stimuli") as error:
        stimuli.write_stimuli(found, tmp_path, STYLE, "frames", fps=6, groups=("text",))
    assert error.value.parameter == "overwrite" and _files(tmp_path) == before
    manifest = stimuli.write_stimuli(
        found, tmp_path, STYLE, "frames", fps=6, groups=("text",), overwrite=True
    )
    assert not list(tmp_path.rglob("*.gif"))  # the old GIFs were deleted, not mixed in
    videos = [tmp_path / name for name in manifest["files"]]
    for path in tmp_path.rglob("*.png"):
        assert path.parent in videos or path.parent.name == "explanation_steps", path


def test_overwrite_keeps_files_that_are_not_stimuli(found, tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "manifest.json").write_text("{}")
    with pytest.raises(filming.StimulusError, match="holds notes.txt, which are not stimuli"):
        stimuli.write_stimuli(found, tmp_path, STYLE, "gif", groups=("text",), overwrite=True)
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert (tmp_path / "manifest.json").read_text() == "{}"


def test_explanation_panels_study_replaces_its_own_stimuli(found, tmp_path, monkeypatch):
    stale = tmp_path / "stimuli" / "prediction" / "clip_09.gif"
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"GIF89a")
    monkeypatch.setattr(
        explanation_panels,
        "find_planned_executions",
        lambda *args, **kwargs: ("symbolic", found, []),
    )
    results = _run_panels(tmp_path, {"max_force": 50.0})
    assert not stale.exists()
    on_disk = json.loads((tmp_path / "stimuli" / "manifest.json").read_text())
    assert sorted(on_disk["files"]) == sorted(
        str(p.relative_to(tmp_path / "stimuli")) for p in (tmp_path / "stimuli").rglob("*.gif")
    )
    assert results["stimulus_files"] == len(on_disk["files"])


def test_tree_panels_show_the_look_ahead_with_path_probabilities(found):
    from howwhy.models.grammar import load_bottle_grammar

    grammar = load_bottle_grammar()
    run = found["success"]  # approach grasp push twist unpush pull, one-hot distributions
    deep = stimuli.PanelRenderer(run, STYLE, grammar, look_ahead=3)
    view = deep.view(1)  # during the grasp
    assert view.chosen == "grasp" and len(view.ahead) == 3
    first = dict(view.ahead[0])  # what may follow the grasp: the grammar's law x p(grasp) = 1
    assert first["push"] == pytest.approx(0.631, abs=1e-3)
    assert set(first) == {"push", "pinch", "twist"}
    # the second row continues below the most probable first step (push): push twist 0.631
    assert dict(view.ahead[1]) == pytest.approx({"twist": 0.631}, abs=1e-3)
    assert dict(view.ahead[2]) == pytest.approx({"unpush": 0.631}, abs=1e-3)
    shallow = stimuli.PanelRenderer(run, STYLE, grammar, look_ahead=1).view(1)
    assert len(shallow.ahead) == 1
    assert stimuli.PanelRenderer(run, STYLE, grammar, look_ahead=0).view(1).ahead == ()
    # the look-ahead changes the drawn panel (dashed rows below the current action)
    frame = next(f for f in run.frames if f.step == 1)
    plain = stimuli.PanelRenderer(run, STYLE).panel("symbolic", frame)
    assert not np.array_equal(deep.panel("symbolic", frame), plain)
    assert deep.panel("gep", frame).shape == plain.shape
    with pytest.raises(filming.StimulusError, match="look_ahead must be 0 or more"):
        stimuli.PanelRenderer(run, STYLE, grammar, look_ahead=-1)


def test_write_stimuli_mp4_is_h264_and_the_manifest_says_so(found, tmp_path):
    import imageio_ffmpeg

    from howwhy.models.grammar import load_bottle_grammar

    manifest = stimuli.write_stimuli(
        found,
        tmp_path,
        STYLE,
        "mp4",
        fps=6,
        planner="symbolic",
        groups=("baseline", "gep"),
        grammar=load_bottle_grammar(),
        look_ahead=2,
    )
    video = tmp_path / "familiarisation" / "gep" / "success.mp4"
    assert video.is_file() and str(video.relative_to(tmp_path)) in manifest["files"]
    assert manifest["video_format"] == "mp4" and manifest["look_ahead"] == 2
    assert manifest["manifest_format"] == 1 and manifest["planner"] == "symbolic"
    # the keys readers of format-0 manifests use are all still there
    assert {"bottle", "lock", "planner", "executions", "questions", "files", "steps"} <= set(
        manifest
    )
    reader = imageio_ffmpeg.read_frames(str(video))
    meta = reader.__next__()
    frames = list(reader)
    assert meta["codec"].startswith("h264") and meta["size"][0] % 2 == 0
    assert len(frames) >= len(found["success"].frames)  # the last frame is held
    assert all(Path(tmp_path / f).suffix == ".mp4" for f in manifest["files"])


def test_auto_films_gep_when_it_never_fails_and_borrows_the_failure(monkeypatch):
    """GEP opening the bottle every time is filmed (success and prediction); the failure video
    comes from the symbolic planner, and the executions and a shortfall line say so."""
    choosers = {
        "gep": lambda seed: scripted(OPENS),
        "symbolic": lambda seed: scripted(FORGETS_PUSH),
    }
    monkeypatch.setattr(filming, "planner_choosers", lambda name, haptic: choosers[name])
    monkeypatch.setattr(filming, "record_execution", _small(filming.record_execution))
    planner, found, shortfalls = filming.find_planned_executions(
        "2", 0, "auto", 8, 40, haptic=object()
    )
    assert planner == "gep"
    assert {slot: run.planner for slot, run in found.items()} == {
        "success": "gep",
        "prediction": "gep",
        "failure": "symbolic",
    }
    assert found["failure"].success is False and found["success"].success
    assert "opened bottle 2 in all 3 runs" in shortfalls[0]
    assert found["failure"].describe()["planner"] == "symbolic"


def _small(record):
    def small(bottle, seed, choose, every=8, max_actions=20, camera_size=CAMERA):
        return record(bottle, seed, choose, every, max_actions, camera_size=CAMERA)

    return small
