import contextlib
import io
import json
import os
import subprocess
import sys
from dataclasses import dataclass

import pytest

from howwhy.studies.cli import main as cli
from howwhy.studies.run.registry import all_studies


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str


def run_cli(*args):
    """`howwhy ARGS` in this process (a subprocess per case would re-import jax and torch)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = cli.main(list(args))
        except SystemExit as stop:
            code = stop.code
    return Result(code, out.getvalue(), err.getvalue())


def test_help_lists_every_subcommand():
    result = run_cli("--help")
    assert result.returncode == 0
    for name in cli.SUBCOMMANDS:
        assert name in result.stdout


@pytest.mark.parametrize("name", list(cli.SUBCOMMANDS))
def test_every_subcommand_has_help(name):
    result = run_cli(name, "--help")
    assert result.returncode == 0, result.stderr
    assert "usage: howwhy" in result.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["reproduce", "--only", "no-such-study"], "unknown study 'no-such-study'"),
        (["reproduce", "--scale", "huge"], "invalid choice: 'huge'"),
        (["reproduce", "--out", "/proc/howwhy-cannot-write-here"], "not writable"),
        (["reproduce", "--workers", "0"], "argument --workers: 0 is below the minimum 1"),
        (["reproduce", "--seed", "-1"], "argument --seed: -1 is below the minimum 0"),
        (["nonsense"], "invalid choice"),
    ],
)
def test_bad_options_give_one_line_error_and_exit_2(args, message):
    result = run_cli(*args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert message in lines[0]


def test_resume_refuses_a_different_seed(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"options": {"scale": "quick", "seed": 1}}))
    result = run_cli("reproduce", "--resume", str(tmp_path), "--seed", "2")
    assert result.returncode == 2
    assert "--seed 2 contradicts the run" in result.stderr and "(1, config.json)" in result.stderr


def test_list_shows_registered_studies():
    result = run_cli("reproduce", "--list")
    assert result.returncode == 0
    for name in all_studies():
        assert name in result.stdout


def test_package_data_is_found_from_another_directory(tmp_path):
    code = "from howwhy.sims.bottle.openbottle import load_sentences; print(len(load_sentences()))"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env
    )
    assert result.stdout.strip() == "65", result.stderr


@pytest.fixture
def toy_registry(monkeypatch):
    """Two quick registered studies in place of the real ones."""
    from howwhy.studies.run import registry

    ran = []

    def make(name):
        def toy(ctx):
            ran.append((name, ctx.seed))
            return {"headline": f"{name} done"}

        return registry.Study(name, name, "tests", toy)

    monkeypatch.setattr(registry, "STUDY_MODULES", ())
    monkeypatch.setattr(registry, "_STUDIES", {"toy-a": make("toy-a"), "toy-b": make("toy-b")})
    return ran


def test_resume_restores_the_selection_and_options_of_the_run(tmp_path, toy_registry):
    out = str(tmp_path / "run")
    common = ("--quiet", "--workers", "1")
    assert (
        run_cli("reproduce", "--only", "toy-b", "--seed", "4", "--out", out, *common).returncode
        == 0
    )
    (tmp_path / "run" / "toy-b" / "results.json").unlink()  # as if interrupted
    assert run_cli("reproduce", "--resume", out, *common).returncode == 0
    assert toy_registry == [("toy-b", 4), ("toy-b", 4)]  # not toy-a, not seed 0
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["options"]["only"] == ["toy-b"] and config["options"]["seed"] == 4
    refused = run_cli("reproduce", "--resume", out, "--only", "toy-a", *common)
    assert refused.returncode == 2 and "--only ['toy-a'] contradicts" in refused.stderr


def test_another_run_into_a_used_folder_is_refused_in_one_line(tmp_path, toy_registry):
    out = str(tmp_path / "run")
    assert run_cli("reproduce", "--out", out, "--quiet", "--workers", "1").returncode == 0
    result = run_cli("reproduce", "--out", out, "--seed", "1", "--quiet", "--workers", "1")
    assert result.returncode == 2
    assert "holds another run (seed=0, not 1" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("only", [",", " ", ""])
def test_an_empty_selection_is_an_error(only, toy_registry, tmp_path):
    result = run_cli("reproduce", "--only", only, "--out", str(tmp_path))
    assert result.returncode == 2 and "names no study" in result.stderr
    assert toy_registry == []


def test_reproduce_json_prints_what_was_written_and_stdout_holds_only_it(tmp_path, toy_registry):
    out = tmp_path / "run"
    result = run_cli("reproduce", "--out", str(out), "--workers", "1", "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)  # the JSON alone: headlines and the folder on stderr
    assert summary["run_folder"] == str(out) and summary["report"] == str(out / "report.html")
    assert set(summary["studies"]) == {"toy-a", "toy-b"}
    toy = summary["studies"]["toy-b"]
    assert toy["headline"] == "toy-b done" and toy["files"] == []
    assert json.loads(open(toy["results"]).read())["study"] == "toy-b"
    assert "toy-b done" in result.stderr and "run folder:" in result.stderr


def test_a_run_folder_of_an_older_howwhy_is_refused_in_one_line(tmp_path, toy_registry):
    out = tmp_path / "run"
    assert run_cli("reproduce", "--out", str(out), "--quiet", "--workers", "1").returncode == 0
    config = json.loads((out / "config.json").read_text())
    del config["resolved_options"]  # as an older howwhy wrote it
    (out / "config.json").write_text(json.dumps(config))
    for argv in (("--out", str(out)), ("--resume", str(out))):
        result = run_cli("reproduce", *argv, "--quiet", "--workers", "1")
        assert result.returncode == 2
        assert result.stderr.count("\n") == 1 and "written by an older howwhy" in result.stderr


def test_participants_export_json_summarises_the_files_written(tmp_path):
    from howwhy.studies.participants.app import create_app

    data = tmp_path / "data"
    create_app(data, admin_token="t", seed=1).state.database.close()
    out = tmp_path / "attempts.csv"
    argv = ["--data", str(data), "--study", "openlock", "--out", str(out), "--json"]
    result = run_cli("participants", "export", *argv)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary == {
        "study": "openlock",
        "table": "attempts",
        "format": "csv",
        "out": str(out),
        "rows": 0,
        "participants": 0,
        "codebook": [
            str(tmp_path / "attempts.codebook.json"),
            str(tmp_path / "attempts.codebook.md"),
        ],
        "damaged": None,
    }
    assert all(os.path.exists(path) for path in (out, *summary["codebook"]))
    assert "table attempts, 0 rows" in result.stderr


def test_study_options_have_one_set_of_defaults_that_help_shows():
    from howwhy.studies.openlock.rl import MATRICES
    from howwhy.studies.scout.options import AlignmentOptions

    quick, paper = (AlignmentOptions.from_options(s, {}) for s in ("quick", "paper"))
    assert (quick.participants, quick.posterior_games, quick.variants) == (10, 1, False)
    assert (paper.participants, paper.posterior_games, paper.variants) == (35, 3, True)
    given = {"commander": "boltzmann", "participants": 2, "posterior_games": 5}
    resolved = AlignmentOptions.from_options("quick", given)
    assert resolved.commander == "noisy" and resolved.posterior_games == 2  # at most participants
    assert resolved.sweep_horizons == (4,)  # --horizon's alone
    with pytest.raises(ValueError, match="^scout-alignment option update: 'exact'"):
        AlignmentOptions.from_options("quick", {"update": "exact"})
    text = " ".join(run_cli("scout", "study", "--help").stdout.split())
    assert "(default 10 at quick scale, 35 at paper scale)" in text
    assert "(default: off at quick scale, on at paper scale)" in text
    text = " ".join(run_cli("rl", "sweep", "--help").stdout.split())
    quick, paper = MATRICES["quick"], MATRICES["paper"]
    assert f"(quick {quick.iterations}, paper {paper.iterations}; at most 2000)" in text
