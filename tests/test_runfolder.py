import json
import os
import shutil
import stat
from dataclasses import dataclass, replace
from typing import ClassVar

import pytest

from howwhy.studies.run import atomic, registry
from howwhy.studies.run.driver import run_studies
from howwhy.studies.run.executor import LocalExecutor
from howwhy.studies.run.folder import RunError, RunOptions, StudyContext, folder_lock
from howwhy.studies.run.options import StudyOptions, resolve_options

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
    assert "A toy study" in report and "x and its square" in report and ">9</td>" in report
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


class _StopsAfter:
    """An executor that runs units in order and is interrupted (Ctrl-C) after ``n`` of them."""

    def __init__(self, n):
        self.n = n

    def run(self, fn, arguments):
        for index, args in enumerate(arguments):
            if index == self.n:
                raise KeyboardInterrupt
            yield index, fn(*args)


def _progress():
    import io

    from rich.console import Console
    from rich.progress import Progress

    return Progress(console=Console(file=io.StringIO()))


def test_an_interrupted_bar_shows_the_units_really_finished(tmp_path, toy):
    arguments = {f"unit{x}": (x,) for x in range(8)}
    progress = _progress()
    ctx = StudyContext(toy, tmp_path, "quick", 0, _StopsAfter(3), progress=progress)
    with pytest.raises(KeyboardInterrupt):
        ctx.units(square, arguments)
    (task,) = progress.tasks
    assert (task.completed, task.total) == (3, 8)  # not 8/8
    assert "interrupted" in task.description
    assert len(list((tmp_path / "units").glob("*.json"))) == 3
    # resumed: the bar starts at the 3 units found on disk
    progress = _progress()
    ctx = StudyContext(toy, tmp_path, "quick", 0, _StopsAfter(0), progress=progress)
    with pytest.raises(KeyboardInterrupt):
        ctx.units(square, arguments)
    assert progress.tasks[0].completed == 3
    # a bar that ends normally is full
    progress = _progress()
    ctx = StudyContext(toy, tmp_path, "quick", 0, LocalExecutor(1), progress=progress)
    ctx.units(square, arguments)
    assert progress.tasks[0].completed == 8 and "interrupted" not in progress.tasks[0].description


def test_progress_is_off_without_a_terminal_unless_asked(tmp_path, toy, capsys):
    from rich.progress import TimeRemainingColumn

    from howwhy.studies.run.driver import progress_columns, show_progress

    class Stream:
        def __init__(self, tty):
            self.tty = tty

        def isatty(self):
            return self.tty

    assert show_progress(stream=Stream(True))
    assert not show_progress(stream=Stream(False))
    assert show_progress(force=True, stream=Stream(False))  # --progress
    assert not show_progress(quiet=True, force=True, stream=Stream(True))  # --quiet wins
    assert not show_progress(stream=object())  # a stream that cannot say
    assert any(isinstance(column, TimeRemainingColumn) for column in progress_columns())
    # capsys's stderr is not a terminal: no bars but plain lines, the headline and the folder
    run_studies(RunOptions(scale="quick", seed=0, out=tmp_path / "a", workers=1), [toy])
    err = capsys.readouterr().err
    assert "toy: units: done, 4/4" in err and "━" not in err
    assert "toy: ok" in err and "run folder:" in err
    options = RunOptions(scale="quick", seed=0, out=tmp_path / "b", workers=1)
    run_studies(options, [toy], progress=True)
    err = capsys.readouterr().err
    assert "toy: units" in err and "4/4" in err


def test_the_synthetic_label_follows_each_artifact_s_data(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    study = registry.Study("fake", "Fake", "tests", lambda ctx: {}, synthetic=True)
    ctx = StudyContext(study, tmp_path, "quick", 0, LocalExecutor(1))
    ctx.table("real", [{"a": 1}], "real rows", synthetic=False)
    ctx.table("simulated", [{"a": 1}], "simulated rows")
    ctx.note("a real finding", synthetic=False)
    (tmp_path / "x.csv").write_text("a\n1\n")
    ctx.attach("table", "x.csv", "real file", synthetic=False)
    fig, ax = plt.subplots()
    ctx.figure("real", fig, "real figure", synthetic=False)
    readings = {a.path or "note": a.reading for a in ctx.artifacts}
    assert readings == {
        "real.csv": "real rows",
        "simulated.csv": "[SYNTHETIC DATA] simulated rows",
        "note": "a real finding",
        "x.csv": "real file",
        "real.png": "real figure",
    }
    plain = registry.Study("plain", "Plain", "tests", lambda ctx: {})
    ctx = StudyContext(plain, tmp_path, "quick", 0, LocalExecutor(1))
    ctx.note("simulated here", synthetic=True)
    assert ctx.artifacts[0].reading == "[SYNTHETIC DATA] simulated here"


def test_the_synthetic_mark_covers_no_title(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    study = registry.Study("fake", "Fake", "tests", lambda ctx: {}, synthetic=True)
    ctx = StudyContext(study, tmp_path, "quick", 0, LocalExecutor(1))
    fig, axes = plt.subplots(1, 3, figsize=(9, 3))  # as scout-alignment's measures.png
    for ax, label in zip(axes, ("final score", "value-estimate error", "accuracy"), strict=True):
        ax.bar(["a", "b"], [1, 2])
        ax.set_title(label, fontsize=9)
    fig.tight_layout()
    renderer = fig.canvas.get_renderer()
    before = [ax.title.get_window_extent(renderer) for ax in axes]
    ctx.figure("measures", fig, "two panels")
    mark = [t for t in fig.texts if t.get_text() == "synthetic data"]
    assert len(mark) == 1, "the figure carries one synthetic-data mark"
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    renderer = FigureCanvasAgg(fig).get_renderer()  # plt.close left a bare canvas
    box = mark[0].get_window_extent(renderer)
    for ax, old in zip(axes, before, strict=True):
        title = ax.title.get_window_extent(renderer)
        assert not box.overlaps(title)
        assert abs(title.y0 - old.y0) < 1  # the panels stay where they were, in pixels
    assert box.y1 <= fig.bbox.y1 + 1  # inside the figure


def test_bottle_robot_s_real_data_table_is_not_labelled_synthetic(tmp_path, monkeypatch):
    # issue 15 item 10: the haptic table of a synthetic study comes from the REAL OpenBottle data
    from howwhy.studies.bottle import robot

    class Stop(Exception):
        pass

    def no_matrix(*args, **kwargs):
        raise Stop

    real = {
        "next_action_accuracy": 0.8,
        "baselines": {"majority": 0.2},
        "robot_next_action_accuracy": 0.7,
        "robot_baselines": {"majority": 0.3},
    }
    monkeypatch.setattr(robot, "run_matrix", no_matrix)
    (study,) = registry.select_studies(["bottle-robot"])
    options = resolve_options(study.options, "quick", {"planners": ["symbolic"]})
    ctx = StudyContext(study, tmp_path, "quick", 0, LocalExecutor(1), options=options)
    monkeypatch.setattr(ctx, "units", lambda fn, arguments, description: {"haptic_real": real})
    with pytest.raises(Stop):
        study.run(ctx)
    [table] = ctx.artifacts
    assert table.path == "haptic_real.csv" and study.synthetic
    assert table.reading.startswith("haptic model on the REAL OpenBottle data")


@dataclass(frozen=True)
class SquaresOptions(StudyOptions):
    """A toy study's options: one default by scale, one for every scale."""

    study: ClassVar[str] = "typed"

    size: int = 6
    names: tuple[str, ...] = ("a",)

    @classmethod
    def scale_defaults(cls, scale: str) -> dict:
        return {"size": 2} if scale == "quick" else {}

    def __post_init__(self):
        if self.size < 1:
            raise ValueError(f"typed option size: {self.size} is below 1")


def typed_study(ctx):
    assert isinstance(ctx.options, SquaresOptions)
    results = ctx.units(square, {f"unit{x}": (x,) for x in range(ctx.options.size)})
    return {"headline": "ok", "total": sum(r["square"] for r in results.values())}


@pytest.fixture
def typed():
    return registry.Study("typed", "A typed study", "tests", typed_study, options=SquaresOptions)


def test_study_options_resolve_over_the_scale_defaults_and_are_recorded(tmp_path, typed):
    given = {"names": ["b", "c"]}  # JSON's list for the tuple field
    options = RunOptions(scale="quick", seed=0, out=tmp_path, workers=1, study_options=given)
    assert run_studies(options, [typed], quiet=True)["typed"]["total"] == 0 + 1
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["options"]["study_options"] == given  # what was given, only
    assert config["resolved_options"] == {"typed": {"size": 2, "names": ["b", "c"]}}
    paper = SquaresOptions.from_options("paper", {})
    assert (paper.size, paper.names) == (6, ("a",))
    assert SquaresOptions.default_text("size") == "2 at quick scale, 6 at paper scale"
    assert SquaresOptions.default_text("names") == "a"
    for bad, message in (({"sizes": 3}, r"unknown \['sizes'\]"), ({"size": 0}, "below 1")):
        refused = replace(options, out=tmp_path / "bad", study_options=bad)
        with pytest.raises(RunError, match=f"^study typed: typed option.*{message}"):
            run_studies(refused, [typed], quiet=True)


def test_a_changed_default_or_an_older_run_folder_is_refused(tmp_path, typed):
    options = RunOptions(scale="quick", seed=0, out=tmp_path, workers=1)
    run_studies(options, [typed], quiet=True)
    config_path = tmp_path / "config.json"
    config = json.loads(config_path.read_text())
    config["resolved_options"]["typed"]["size"] = 3  # as if the study's default had changed
    config_path.write_text(json.dumps(config))
    with pytest.raises(RunError, match="cannot resume .*typed option size=3, not 2"):
        run_studies(replace(options, resume=True), [typed], quiet=True)
    del config["resolved_options"]  # the config.json of a run before options were resolved
    config_path.write_text(json.dumps(config))
    for each in (options, replace(options, resume=True)):
        with pytest.raises(RunError, match="written by an older howwhy") as refused:
            run_studies(each, [typed], quiet=True)
        assert "\n" not in str(refused.value)
