"""A new user's first hour: long work says what it will do and how long it takes, reports
progress in plain lines when stderr is not a terminal, says what a rerun reuses; no pybullet
banner or setuptools warnings; a sample probability matrix for `howwhy gep parse`."""

from __future__ import annotations

import importlib.resources
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from howwhy.studies.run import registry
from howwhy.studies.run.driver import (
    ProgressLines,
    format_range,
    format_seconds,
    progress_display,
    run_studies,
)
from howwhy.studies.run.folder import RunOptions

ROOT = Path(__file__).resolve().parents[1]


class Console:
    """Records what a ProgressLines prints."""

    def __init__(self):
        self.lines = []

    def print(self, text, **_):
        self.lines.append(text)


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_progress_lines_report_start_rate_limited_updates_completion_and_interruption():
    console, clock = Console(), Clock()
    lines = ProgressLines(console, interval=10, clock=clock)
    task = lines.add_task("study: runs", total=4)
    assert console.lines == ["study: runs: started (4 to do)"]
    clock.now += 50  # set-up before the first unit (data, compilation) is not its rate
    lines.advance(task)
    assert console.lines[-1] == "study: runs: 1/4 (25%), 50s elapsed"  # no rate yet
    clock.now += 5
    lines.update(task, completed=1)  # within the interval: no line
    assert len(console.lines) == 2
    clock.now += 7
    lines.advance(task)  # 2 of 4: one unit per 12 s since the first, 2 left
    assert console.lines[-1] == "study: runs: 2/4 (50%), 1m02s elapsed, about 24s left"
    clock.now += 3
    lines.update(task, completed=4)
    assert console.lines[-1] == "study: runs: done, 4/4 in 1m05s"
    lines.advance(task)  # a finished task prints nothing more
    assert len(console.lines) == 4

    other = lines.add_task("study: fit", total=10)
    lines.advance(other, 3)
    lines.update(other, description="study: fit (interrupted)")
    lines.add_task("study: nothing to fit", total=0)  # says nothing
    lines.stop()  # its last state, not yet shown, is printed
    assert console.lines[-1].startswith("study: fit (interrupted): 3/10 (30%)")


def test_the_heartbeat_names_the_innermost_silent_task_only():
    console, clock = Console(), Clock()
    lines = ProgressLines(console, interval=10, clock=clock)
    lines.add_task("outer", total=1)
    lines.add_task("outer: sampling", total=1)
    lines.tick()
    assert len(console.lines) == 2  # nothing silent for 10 s yet
    clock.now += 30
    lines.tick()
    assert console.lines[-1] == "outer: sampling: running, 30s elapsed"
    lines.tick()  # just shown
    assert len(console.lines) == 3


def test_the_display_is_bars_at_a_terminal_or_when_asked_lines_otherwise_nothing_quiet(capsys):
    from rich.progress import Progress

    assert isinstance(progress_display(), ProgressLines)  # capsys's stderr is no terminal
    assert isinstance(progress_display(force=True), Progress)
    quiet = progress_display(quiet=True, force=True)
    assert isinstance(quiet, Progress) and quiet.disable


def test_durations_are_written_for_people():
    assert format_seconds(75) == "1m15s" and format_seconds(3 * 3600 + 120) == "3h02m"
    assert format_range(5, 11) == "5-11 s" and format_range(90, 300) == "2-5 min"
    assert format_range(100 * 3600, 259 * 3600) == "100-259 h"
    assert format_range(25, 160) == "25 s-3 min" and format_range(0, 1) == "0-1 s"


def test_every_registered_study_has_a_measured_estimate_at_every_scale():
    for name in registry.all_studies():
        for scale in registry.SCALES:
            low, high = registry.study_estimate(name, scale)
            assert 0 <= low <= high, (name, scale)


def square(x):
    return {"x": x, "square": x * x}


def toy_study(ctx):
    results = ctx.units(square, {f"unit{x}": (x,) for x in range(3)})
    return {"headline": "ok", "total": sum(r["square"] for r in results.values())}


def test_a_run_announces_its_duration_reports_progress_and_says_what_it_reuses(
    tmp_path, monkeypatch, capsys
):
    toy = registry.Study("toy", "A toy study", "tests", toy_study)
    monkeypatch.setitem(registry.STUDY_SECONDS, "toy", {"quick": (90, 300)})
    options = RunOptions(scale="quick", seed=0, out=tmp_path / "run", workers=1)
    run_studies(options, [toy])
    captured = capsys.readouterr()
    assert captured.out == ""  # everything on stderr: --json output stays clean
    err = captured.err.splitlines()
    assert err[0] == (
        f"running 1 study (toy) at quick scale into {tmp_path / 'run'}: about 2-5 min on 2 "
        "cores (longer on a loaded machine)"
    )
    assert "toy: units: started (3 to do)" in err and "toy: units: done, 3/3" in " ".join(err)
    assert not any("━" in line for line in err)  # plain lines, not bars

    run_studies(options, [toy])  # the same command again, into the same folder
    err = capsys.readouterr().err
    assert "holds an earlier run of this configuration" in err
    units = tmp_path / "run" / "toy" / "units"
    assert f"toy: reused 3 of 3 units finished earlier ({units})" in err

    resumed = RunOptions(scale="quick", seed=0, out=tmp_path / "run", workers=1, resume=True)
    run_studies(resumed, [toy])
    err = capsys.readouterr().err
    assert "running 0 studies (none)" in err and "no measured time estimate" in err
    assert "reusing the results of 1 finished study (toy)" in err and "toy: (reused) ok" in err

    run_studies(RunOptions(scale="quick", seed=1, out=tmp_path / "q", workers=1), [toy], quiet=True)
    assert capsys.readouterr().err == ""


def test_a_command_with_options_of_its_own_announces_its_own_estimate(tmp_path, capsys):
    from howwhy.studies.run.driver import announce_command

    announce_command("bottle train", "training the haptic model")
    low, high = registry.command_estimate("bottle train", None)
    assert capsys.readouterr().err.splitlines()[0] == (
        f"bottle train: training the haptic model: about {format_range(low, high)} on 2 cores "
        "(longer on a loaded machine)"
    )
    announce_command("bottle train", "training the haptic model", quiet=True)
    assert capsys.readouterr().err == ""


def test_a_busy_machine_is_named_beside_the_estimate(monkeypatch, capsys):
    import os

    from howwhy.studies.run.driver import announce_command

    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setattr(os, "getloadavg", lambda: (9.5, 8.0, 7.0))
    announce_command("bottle train", "training the haptic model")
    assert capsys.readouterr().err.splitlines()[1] == (
        "  (the load average here is 9.5 on 2 cores: expect longer)"
    )
    monkeypatch.setattr(os, "getloadavg", lambda: (2.5, 2.0, 2.0))
    announce_command("bottle train", "training the haptic model")
    assert len(capsys.readouterr().err.splitlines()) == 1


def test_the_bottle_world_keeps_pybullet_s_build_banner_out_of_the_output():
    code = "from howwhy.sims.bottle.world import BottleWorld; BottleWorld(1); print('ok')"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout == "ok\n"
    assert "pybullet" not in result.stderr


def test_gep_parse_reads_the_shipped_sample_matrix(howwhy):
    sample = importlib.resources.files("howwhy.inference") / "data" / "sample_probabilities.csv"
    code, out, err = howwhy("gep", "parse", "--probs", str(sample), "--json")
    assert code == 0 and err == ""  # every row sums to 1: no renormalisation note
    result = json.loads(out)
    sentence = "approach grasp push twist unpush ungrasp move grasp push twist unpush pull"
    assert result["best"] == sentence.split()
    assert result["segmentation"][0] == ["approach", 0, 4]
    assert result["segmentation"][-1] == ["pull", 44, 48]


def test_the_wheel_builds_without_setuptools_warnings_and_ships_the_sample(tmp_path):
    source = tmp_path / "source"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for package in ("models", "inference", "sims", "studies"):
        shutil.copytree(ROOT / package, source / package, ignore=ignore)
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, source / name)
    build = [sys.executable, "-m", "pip", "wheel", str(source), "--no-deps"]
    build += ["--no-build-isolation", "-v", "-w", str(tmp_path / "wheel")]
    result = subprocess.run(build, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    log = result.stdout + result.stderr
    assert "Warning" not in log and "absent from the `packages` configuration" not in log
    (wheel,) = (tmp_path / "wheel").glob("howwhy-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
    assert "howwhy/inference/data/sample_probabilities.csv" in names
    assert "howwhy/models/data/openbottle.pcfg" in names
    assert "howwhy/sims/bottle/data/openbottle/LICENSE" in names
    assert "howwhy/studies/participants/static/trust.html" in names


@pytest.mark.parametrize("target", ["install"])
def test_make_install_names_the_torch_index_and_how_to_reach_howwhy(target):
    result = subprocess.run(
        ["make", "-n", target, "-B", "TORCH_INDEX=https://download.pytorch.org/whl/cpu"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    assert "pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu" in (
        result.stdout
    )
    assert "source .venv/bin/activate" in result.stdout and ".venv/bin/howwhy" in result.stdout
    default = subprocess.run(["make", "-n", target, "-B"], cwd=ROOT, capture_output=True, text=True)
    assert "pip install torch==2.13.0\n" in default.stdout


def test_writing_an_mp4_after_jax_started_forks_no_python(tmp_path):
    """imageio-ffmpeg's preexec_fn would run Python in a fork of this JAX process."""
    code = (
        "import jax.numpy as jnp, numpy as np, pathlib; jnp.ones(1).block_until_ready()\n"
        "from howwhy.studies.bottle.video_encoding import write_video\n"
        f"write_video([np.zeros((8, 8, 3), np.uint8)] * 3, pathlib.Path({str(tmp_path)!r}) / 'v',"
        " 'mp4', 30, 0.1)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "IMAGEIO_FFMPEG_NO_PREVENT_SIGINT"}
    result = subprocess.run(
        [sys.executable, "-W", "default", "-c", code],
        capture_output=True,
        text=True,
        env={**env, "JAX_PLATFORMS": "cpu"},
    )
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "v.mp4").exists()
    assert "os.fork() was called" not in result.stderr
