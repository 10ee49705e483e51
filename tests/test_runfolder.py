import json
import os
import shutil
import stat
from dataclasses import replace

import pytest

from howwhy.studies.run import atomic, registry
from howwhy.studies.run.driver import run_studies
from howwhy.studies.run.executor import LocalExecutor
from howwhy.studies.run.folder import RunError, RunOptions, StudyContext, folder_lock

CALLS = []


def square(x):
    return {"x": x, "square": x * x}


def toy_study(ctx):
    CALLS.append(ctx.name)
    size = ctx.options.get("size", 4)
    results = ctx.units(square, {f"unit{x}": (x,) for x in range(size)})
    rows = [results[k] for k in sorted(results)]
    ctx.table("squares", rows, "x and its square")
    return {"headline": "ok", "total": sum(r["square"] for r in rows)}


@pytest.fixture
def toy(monkeypatch):
    study = registry.Study("toy", "A toy study", "tests", toy_study)
    CALLS.clear()
    return study


def test_run_writes_folder_and_report(tmp_path, toy):
    options = RunOptions(scale="quick", seed=3, out=tmp_path, workers=1)
    assert set(run_studies(options, [toy], quiet=True)) == {"toy"}
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["options"]["seed"] == 3 and config["packages"]["numpy"]
    results = json.loads((tmp_path / "toy" / "results.json").read_text())
    assert results["total"] == 0 + 1 + 4 + 9
    assert sorted(p.name for p in (tmp_path / "toy" / "units").iterdir()) == [
        f"unit{x}.json" for x in range(4)
    ]
    report = (tmp_path / "report.html").read_text()
    assert "A toy study" in report and "x and its square" in report and "<td>9</td>" in report
    assert not list(tmp_path.rglob("*.tmp"))


def test_resume_skips_finished_units_and_studies(tmp_path, toy):
    options = RunOptions(scale="quick", seed=0, out=tmp_path, workers=1)
    run_studies(options, [toy], quiet=True)
    (tmp_path / "toy" / "results.json").unlink()  # as if interrupted before the study ended
    unit = tmp_path / "toy" / "units" / "unit3.json"
    stored = json.loads(unit.read_text())
    stored["result"]["square"] = 100  # a finished unit's stored value is used, not recomputed
    unit.write_text(json.dumps(stored))
    resumed = replace(options, resume=True)
    run_studies(resumed, [toy], quiet=True)
    assert json.loads((tmp_path / "toy" / "results.json").read_text())["total"] == 105
    run_studies(resumed, [toy], quiet=True)
    assert CALLS == ["toy", "toy"]  # the finished study was not run a third time


def test_units_of_another_configuration_are_recomputed_not_reused(tmp_path, toy):
    run_studies(RunOptions(scale="quick", seed=0, out=tmp_path / "a", workers=1), [toy], quiet=True)
    shutil.copytree(tmp_path / "a" / "toy" / "units", tmp_path / "b" / "toy" / "units")
    for unit in (tmp_path / "b" / "toy" / "units").iterdir():
        stored = json.loads(unit.read_text())
        stored["result"]["square"] = -1  # would show up in the total if reused
        unit.write_text(json.dumps(stored))
    for seed, options in ((1, {}), (0, {"size": 2})):
        out = tmp_path / "b"
        (out / "config.json").unlink(missing_ok=True)
        run_studies(
            RunOptions(scale="quick", seed=seed, out=out, workers=1, study_options=options),
            [toy],
            quiet=True,
        )
        expected = sum(x * x for x in range(options.get("size", 4)))
        assert json.loads((out / "toy" / "results.json").read_text())["total"] == expected
        (out / "toy" / "results.json").unlink()


def test_a_folder_holding_another_run_is_refused(tmp_path, toy):
    run_studies(RunOptions(scale="quick", seed=0, out=tmp_path, workers=1), [toy], quiet=True)
    run_studies(RunOptions(scale="quick", seed=0, out=tmp_path, workers=1), [toy], quiet=True)
    for changed in ({"seed": 1}, {"scale": "paper"}, {"study_options": {"agents": 3}}):
        options = RunOptions(**{"scale": "quick", "seed": 0, "out": tmp_path, **changed})
        with pytest.raises(RunError, match="holds another run"):
            run_studies(options, [toy], quiet=True)
        with pytest.raises(RunError, match="cannot resume"):
            run_studies(replace(options, resume=True), [toy], quiet=True)
    assert json.loads((tmp_path / "config.json").read_text())["options"]["seed"] == 0


def test_a_locked_folder_is_refused_and_a_stale_lock_taken_over(tmp_path, toy):
    options = RunOptions(scale="quick", seed=0, out=tmp_path, workers=1)
    with folder_lock(tmp_path):
        with pytest.raises(RunError, match=f"in use by process {os.getpid()}"):
            run_studies(options, [toy], quiet=True)
    (tmp_path / ".lock").write_text("999999999\n")  # left by a killed run: no flock held
    run_studies(options, [toy], quiet=True)
    assert (tmp_path / "toy" / "results.json").exists()


def test_written_files_get_the_umask_mode(tmp_path):
    mask = os.umask(0o027)
    try:
        path = atomic.write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640


def test_seeds_are_deterministic_and_distinct(tmp_path, toy):
    make = lambda seed: StudyContext(toy, tmp_path, "quick", seed, LocalExecutor(1))  # noqa: E731
    assert make(0).seed_for("agent", 1) == make(0).seed_for("agent", 1)
    assert make(0).seed_for("agent", 1) != make(0).seed_for("agent", 2)
    assert make(0).seed_for("agent", 1) != make(1).seed_for("agent", 1)


def test_synthetic_studies_are_labelled(tmp_path):
    study = registry.Study("fake", "Fake", "tests", lambda ctx: {}, synthetic=True)
    ctx = StudyContext(study, tmp_path, "quick", 0, LocalExecutor(1))
    ctx.table("t", [{"a": 1}], "a reading")
    assert ctx.artifacts[0].reading.startswith("[SYNTHETIC DATA]")


def test_select_unknown_study_names_it():
    with pytest.raises(ValueError, match="'nope'"):
        registry.select_studies(["nope"])


def log_likelihood(x):
    return {"x": x, "log_likelihood": float("-inf") if x else 0.0}


def strict_json(path):
    def refuse(constant):
        raise ValueError(f"{path}: {constant} is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


def test_json_files_are_valid_json_and_units_keep_infinities(tmp_path):
    def study(ctx):
        units = ctx.units(log_likelihood, {"a": (0,), "b": (1,)})
        assert units["b"]["log_likelihood"] == float("-inf")  # as the unit returned it
        return {"mean": float("nan"), "worst": min(u["log_likelihood"] for u in units.values())}

    toy = registry.Study("inf", "Infinite", "tests", study)
    options = RunOptions(scale="quick", seed=0, out=tmp_path, workers=1)
    run_studies(options, [toy], quiet=True)
    results = strict_json(tmp_path / "inf" / "results.json")
    assert results["mean"] is None and results["worst"] is None
    for unit in (tmp_path / "inf" / "units").iterdir():
        strict_json(unit)
    (tmp_path / "inf" / "results.json").unlink()
    run_studies(replace(options, resume=True), [toy], quiet=True)  # read back from the units
