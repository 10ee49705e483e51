import json

import pytest
from howwhy.studies.run import registry
from howwhy.studies.run.driver import run_studies
from howwhy.studies.run.executor import LocalExecutor
from howwhy.studies.run.folder import RunOptions, StudyContext

CALLS = []


def square(x):
    return {"x": x, "square": x * x}


def toy_study(ctx):
    CALLS.append(ctx.name)
    results = ctx.units(square, {f"unit{x}": (x,) for x in range(4)})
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


def test_resume_skips_finished_units_and_studies(tmp_path, toy, monkeypatch):
    (tmp_path / "toy" / "units").mkdir(parents=True)
    # a unit left by an interrupted run: its stored value must be used, not recomputed
    (tmp_path / "toy" / "units" / "unit3.json").write_text('{"x": 3, "square": 100}')
    options = RunOptions(scale="quick", seed=0, out=tmp_path, workers=1, resume=True)
    run_studies(options, [toy], quiet=True)
    assert json.loads((tmp_path / "toy" / "results.json").read_text())["total"] == 105
    run_studies(options, [toy], quiet=True)
    assert CALLS == ["toy"]  # the finished study was not run again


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
