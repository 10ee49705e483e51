"""The trust survey's stimuli manifest is checked whole before the server starts: every malformed
manifest is one ValueError (one line, exit 2 from `howwhy serve`) naming the key and the entry,
and the manifests `howwhy bottle stimuli --format mp4` writes, with each video's duration, pass."""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
import subprocess
import sys

import pytest
from test_serve_trust import build_stimuli
from test_stimuli import CAMERA, STYLE, alternating

from howwhy.studies.bottle import filming, video_encoding
from howwhy.studies.bottle import stimuli as bottle_stimuli
from howwhy.studies.participants.app import create_app
from howwhy.studies.participants.stimuli_manifest import load_stimuli


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return build_stimuli(tmp_path_factory.mktemp("good"))


def with_manifest(good, folder, manifest):
    """A copy of the ``good`` stimuli folder whose manifest.json is ``manifest`` (text or JSON)."""
    shutil.copytree(good, folder)
    text = manifest if isinstance(manifest, str) else json.dumps(manifest)
    (folder / "manifest.json").write_text(text)
    return folder


def edited(change):
    def edit(manifest):
        manifest = copy.deepcopy(manifest)
        change(manifest)
        return manifest

    return edit


def durations(manifest, **changed):
    return {**{name: 2.5 for name in manifest["files"]}, **changed}


MALFORMED = {
    "a list": (lambda m: [m], ": expected an object, got a list"),
    "questions as a string": (
        edited(lambda m: m.update(questions="1,2,3")),
        " questions: expected a list, got '1,2,3'",
    ),
    "no questions": (edited(lambda m: m.update(questions=[])), " questions: expected at least"),
    "a question that is not an object": (
        edited(lambda m: m["questions"].__setitem__(1, 2)),
        " questions[1]: expected an object, got 2",
    ),
    "a question without clip": (
        edited(lambda m: m["questions"][1].pop("clip")),
        " questions[1].clip: the key is missing",
    ),
    "a question without correct_action": (
        edited(lambda m: m["questions"][1].pop("correct_action")),
        " questions[1].correct_action: the key is missing",
    ),
    "a question numbered 'one'": (
        edited(lambda m: m["questions"][2].update(question="one")),
        " questions[2].question: expected an integer, got 'one'",
    ),
    "a question numbered true": (
        edited(lambda m: m["questions"][0].update(question=True)),
        " questions[0].question: expected an integer, got true",
    ),
    "a question numbered 0": (
        edited(lambda m: m["questions"][0].update(question=0)),
        " questions[0].question: expected 1 or more, got 0",
    ),
    "two questions numbered 1": (
        edited(lambda m: m["questions"][2].update(question=1)),
        " questions[2].question: 1 is also questions[0]'s number",
    ),
    "an unknown correct_action": (
        edited(lambda m: m["questions"][0].update(correct_action="grab")),
        " questions[0].correct_action: expected 'push', 'pinch', ",
    ),
    "a clip outside the folder": (
        edited(lambda m: m["questions"][0].update(clip="../good0/prediction/clip_01.mp4")),
        " questions[0].clip: '../good0/prediction/clip_01.mp4': not a relative path inside",
    ),
    "an absolute clip": (
        edited(lambda m: m["questions"][0].update(clip="/etc/passwd")),
        " questions[0].clip: '/etc/passwd': not a relative path inside",
    ),
    "a listed file outside the folder": (
        edited(lambda m: m["files"].update({"../manifest.json": "x"})),
        " files['../manifest.json']: not a relative path inside",
    ),
    "a clip that is not listed": (
        edited(lambda m: m["files"].pop("prediction/clip_02.mp4")),
        " questions[1].clip: 'prediction/clip_02.mp4' is not listed in files",
    ),
    "a listed file not on disk": (
        edited(lambda m: m["files"].update({"prediction/clip_09.mp4": "x"})),
        " files['prediction/clip_09.mp4']: listed, but no such file in the folder",
    ),
    "a group without its failure video": (
        edited(lambda m: m["files"].pop("familiarisation/gep/failure.mp4")),
        " files: no familiarisation/gep/failure.mp4",
    ),
    "a GIF manifest": (
        edited(lambda m: m.update(video_format="gif")),
        " video_format: expected 'mp4', got 'gif'; browsers need MP4: write the folder with "
        "`howwhy bottle stimuli --format mp4`",
    ),
    "{}": (
        lambda m: {},
        " video_format: the key is missing (a manifest from before MP4 support: its videos are "
        "GIFs); browsers need MP4: write the folder with `howwhy bottle stimuli --format mp4` "
        "(and 2 more: files, questions)",
    ),
    "a NaN duration": (
        lambda m: json.dumps(
            {**m, "durations": durations(m, **{"prediction/clip_01.mp4": math.nan})}
        ),
        " durations['prediction/clip_01.mp4']: expected a finite number, got NaN",
    ),
    "a negative duration": (
        edited(lambda m: m.update(durations=durations(m, **{"prediction/clip_01.mp4": -1}))),
        " durations['prediction/clip_01.mp4']: expected more than 0",
    ),
    "a clip without its duration": (
        edited(lambda m: m.update(durations={"prediction/clip_01.mp4": 2.0})),
        " durations: no duration for familiarisation/baseline/success.mp4",
    ),
}


@pytest.mark.parametrize("case", MALFORMED)
def test_each_malformed_manifest_is_one_line_naming_the_key(case, good, tmp_path):
    change, expected = MALFORMED[case]
    manifest = json.loads((good / "manifest.json").read_text())
    folder = with_manifest(good, tmp_path / "stimuli", change(manifest))
    with pytest.raises(ValueError) as error:
        load_stimuli(folder)
    message = str(error.value)
    assert message.startswith(f"--stimuli {folder}: manifest.json{expected}"), message
    assert "\n" not in message
    with pytest.raises(ValueError, match="manifest.json"):  # the server does not start
        create_app(tmp_path / "data", admin_token="t", stimuli=folder)


def test_a_complete_folder_loads_with_or_without_durations(good, tmp_path):
    manifest = load_stimuli(good)
    assert [q["question"] for q in manifest["questions"]] == [1, 2, 3]
    timed = {**manifest, "durations": durations(manifest, **{"prediction/clip_01.mp4": 1})}
    folder = with_manifest(good, tmp_path / "timed", timed)
    assert load_stimuli(folder)["durations"]["prediction/clip_01.mp4"] == 1


def test_serve_exits_2_with_one_line_before_serving(good, tmp_path):
    manifest = json.loads((good / "manifest.json").read_text())
    manifest["questions"][2]["question"] = "one"
    folder = with_manifest(good, tmp_path / "stimuli", manifest)
    command = [
        sys.executable,
        "-m",
        "howwhy.studies.cli.main",
        "serve",
        "--data",
        str(tmp_path / "d"),
    ]
    command += ["--stimuli", str(folder), "--port", "0"]
    environment = {**os.environ, "JAX_PLATFORMS": "cpu"}
    result = subprocess.run(command, capture_output=True, text=True, timeout=60, env=environment)
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [
        f"howwhy serve: error: --stimuli {folder}: manifest.json questions[2].question: "
        "expected an integer, got 'one'"
    ]
    assert result.stdout == ""


def test_the_writer_records_each_video_duration_and_its_folder_loads(tmp_path):
    """The MP4s hold as many frames as the manifest's seconds say (the held last frame too)."""
    import imageio_ffmpeg

    found = filming.find_executions(
        "2", 0, alternating(), max_tries=4, every=40, camera_size=CAMERA
    )
    fps = 6
    written = bottle_stimuli.write_stimuli(found, tmp_path, STYLE, "mp4", fps=fps)
    manifest = load_stimuli(tmp_path)
    assert manifest == written and set(manifest["durations"]) == set(manifest["files"])
    for name, seconds in manifest["durations"].items():
        reader = imageio_ffmpeg.read_frames(str(tmp_path / name))
        next(reader)  # the metadata
        assert sum(1 for _ in reader) == pytest.approx(seconds * fps), name
    text = manifest["durations"]["familiarisation/text/success.mp4"]
    baseline = manifest["durations"]["familiarisation/baseline/success.mp4"]
    assert text - baseline == pytest.approx(
        bottle_stimuli.TEXT_HOLD_SECONDS - bottle_stimuli.END_HOLD_SECONDS + 1 / fps
    )  # the summary frame, held for 8 s where the camera's last frame is held for 1 s


def test_gif_durations_are_what_the_gif_says(tmp_path):
    import numpy as np
    from PIL import Image

    frames = [np.full((8, 8, 3), 40 * k, np.uint8) for k in range(5)]
    path = video_encoding.write_video(frames, tmp_path / "clip", "gif", 6, 2)
    with Image.open(path) as gif:
        shown = 0
        for index in range(gif.n_frames):
            gif.seek(index)
            shown += gif.info["duration"]
    assert video_encoding.video_seconds(5, "gif", 6, 2) == shown / 1000
