"""The run folder of `howwhy reproduce`: config, one subfolder per study, resumable units.

Layout::

    RUN/config.json                every option, seed and package version, and each study's
                                   options resolved over its defaults ("resolved_options")
    RUN/<study>/results.json       the study's headline numbers (written last: marks it finished)
    RUN/<study>/manifest.json      tables, figures and NetCDF files with a one-line reading each,
                                   and the study's findings against the dissertation's
    RUN/<study>/units/<key>.json   finished units (agents, seeds, ...) for --resume
    RUN/report.html                every figure and table of every study
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import time
from collections.abc import Callable, Iterable
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from howwhy.studies.run import atomic
from howwhy.studies.run.executor import Executor
from howwhy.studies.run.locks import LockHeld, exclusive_lock
from howwhy.studies.run.options import options_record, resolve_options
from howwhy.studies.run.registry import Study
from howwhy.studies.run.seeds import derive_seed

PACKAGES = (
    "howwhy",
    "numpy",
    "scipy",
    "jax",
    "jaxlib",
    "numpyro",
    "funsor",
    "networkx",
    "pymunk",
    "pybullet",
    "torch",
    "arviz",
    "matplotlib",
    "gymnasium",
    "stable-baselines3",
    "sb3-contrib",
    "rich",
    "ray",
)


def package_versions() -> dict[str, str | None]:
    """Return the installed version of each package a run records in config.json.

    Returns
    -------
    dict of str to str or None
        Each package's version; None when it is not installed.
    """
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


@dataclass
class Artifact:
    """One item of a study's report.

    Attributes
    ----------
    kind : str
        "table", "figure", "netcdf" or "note".
    path : str
        Relative to the study folder ("" for notes).
    reading : str
        One line saying what the artifact shows.
    key : bool
        The study's key table: the report shows more of its rows before folding.
    """

    kind: str  # "table" | "figure" | "netcdf" | "note"
    path: str  # relative to the study folder ("" for notes)
    reading: str  # one line saying what the artifact shows
    key: bool = False  # the study's key table: the report shows its first 20 rows, not 5


@dataclass
class Finding:
    """One of the dissertation's findings, checked on this run (the report's summary rows).

    Attributes
    ----------
    claim : str
        The dissertation's finding, in words ("CE4 harder than CC4").
    holds : bool or None
        Whether it holds here; None: not assessed at this scale.
    measured : str
        What this run measured ("CE4 8.65 vs CC4 4.55 attempts per room").
    dissertation : str
        The dissertation's own figures, where it gives them ("t(79) = 3.0").
    test : str
        The test that decided ``holds`` and its numbers ("t(78) = 10.9, p = 1e-16").
    """

    claim: str  # the dissertation's finding, in words ("CE4 harder than CC4")
    holds: bool | None  # whether it holds here; None: not assessed at this scale
    measured: str  # what this run measured ("CE4 8.65 vs CC4 4.55 attempts per room")
    dissertation: str = ""  # the dissertation's own figures, where it gives them ("t(79) = 3.0")
    test: str = ""  # the test that decided ``holds`` and its numbers ("t(78) = 10.9, p = 1e-16")


@dataclass
class StudyContext:
    """What a study function gets: its folder, scale, seed, executor and artifact writers.

    Attributes
    ----------
    study : Study
        The study being run.
    folder : pathlib.Path
        Its folder in the run folder.
    scale : str
        The run's scale.
    seed : int
        The run's seed.
    executor : Executor
        Where its units run.
    progress : rich.progress.Progress or None
        The run's progress display; None when running silently.
    options : Any
        The study's resolved options (its options dataclass), or the given dict for a study
        that declares none.
    artifacts : list of Artifact
        What the study has written for the report so far.
    findings : list of Finding
        The findings it has checked so far.
    """

    study: Study
    folder: Path
    scale: str
    seed: int
    executor: Executor
    progress: Any = None  # a rich.progress.Progress, or None when running silently
    # the study's resolved options (its options dataclass), or the given dict for a study
    # that declares none
    options: Any = field(default_factory=dict)
    artifacts: list[Artifact] = field(default_factory=list)
    findings: list[Finding] = field(default_factory=list)

    @property
    def name(self) -> str:
        """The study's name."""
        return self.study.name

    @property
    def quick(self) -> bool:
        """Whether the run is at the quick scale."""
        return self.scale == "quick"

    def seed_for(self, *names: int | str) -> int:
        """Return the seed of this study's stream ``names`` (the one seed rule, ``derive_seed``).

        Parameters
        ----------
        *names : int or str
            The stream's names.

        Returns
        -------
        int
            The stream's seed.
        """
        return derive_seed(self.seed, self.name, *names)

    def rng(self, *names: int | str) -> np.random.Generator:
        """Make a generator for this study's stream ``names`` (see ``seed_for``).

        Parameters
        ----------
        *names : int or str
            The stream's names.

        Returns
        -------
        numpy.random.Generator
            The stream's generator.
        """
        return np.random.default_rng(self.seed_for(*names))

    def _synthetic(self, synthetic: bool | None) -> bool:
        """Tell whether an artifact shows synthetic data: ``synthetic`` if given, else the study's.

        A synthetic study may show real data: bottle-robot's real-data haptic table.
        """
        return self.study.synthetic if synthetic is None else bool(synthetic)

    def _label(self, text: str, synthetic: bool | None = None) -> str:
        return f"[SYNTHETIC DATA] {text}" if self._synthetic(synthetic) else text

    def table(
        self,
        name: str,
        rows: list[dict[str, Any]],
        reading: str,
        synthetic: bool | None = None,
        key: bool = False,
    ) -> Path:
        """Write ``rows`` (dicts with the same keys) as ``<name>.csv``.

        Parameters
        ----------
        name : str
            The file's name, without ``.csv``.
        rows : list of dict
            The rows, with the same keys.
        reading : str
            One line saying what the table shows.
        synthetic : bool, optional
            Whether the artifact shows synthetic data (so in ``figure``, ``netcdf``,
            ``attach``, ``note``); None, the default, takes the study's flag.
        key : bool
            Marks the study's key table, which the report shows at more length before
            folding (without one, its shortest table is the key table).

        Returns
        -------
        pathlib.Path
            The CSV file.

        Raises
        ------
        ValueError
            When ``rows`` is empty.
        """
        if not rows:
            raise ValueError(f"study {self.name}: table {name!r} has no rows")
        path = atomic.write_csv(self.folder / f"{name}.csv", rows)
        label = self._label(reading, synthetic)
        self.artifacts.append(Artifact("table", path.name, label, key=bool(key)))
        return path

    def figure(self, name: str, fig, reading: str, synthetic: bool | None = None) -> Path:
        """Save a matplotlib figure as ``<name>.png`` (and close it).

        A synthetic figure is marked "synthetic data" in its top-right corner, in a strip
        added above the plot so that it covers no title or panel.

        Parameters
        ----------
        name : str
            The file's name, without ``.png``.
        fig : matplotlib.figure.Figure
            The figure.
        reading : str
            One line saying what the figure shows.
        synthetic : bool, optional
            As for ``table``.

        Returns
        -------
        pathlib.Path
            The PNG file.
        """
        # pyplot: 0.3 s; every study module (so each worker process) imports this module
        import matplotlib.pyplot as plt

        if self._synthetic(synthetic):
            # Grow the figure by a strip at the top, keep every axes and figure text where it
            # was in inches, and write the mark in the strip's right corner.
            width, height = fig.get_size_inches()
            strip = 0.25  # inches
            scale = height / (height + strip)
            fig.set_size_inches(width, height + strip)
            for axes in fig.axes:
                box = axes.get_position()
                axes.set_position([box.x0, box.y0 * scale, box.width, box.height * scale])
            for text in fig.texts:
                if text.get_transform() == fig.transFigure:
                    text.set_y(text.get_position()[1] * scale)
            fig.text(
                0.995,
                1 - 0.5 * strip / (height + strip),
                "synthetic data",
                ha="right",
                va="center",
                fontsize=9,
                color="firebrick",
            )
        path = atomic.write_figure(self.folder / f"{name}.png", fig)
        plt.close(fig)
        self.artifacts.append(Artifact("figure", path.name, self._label(reading, synthetic)))
        return path

    def netcdf(self, name: str, idata, reading: str, synthetic: bool | None = None) -> Path:
        """Save an arviz InferenceData as ``<name>.nc``.

        Parameters
        ----------
        name : str
            The file's name, without ``.nc``.
        idata : arviz.InferenceData
            The samples.
        reading : str
            One line saying what they are.
        synthetic : bool, optional
            As for ``table``.

        Returns
        -------
        pathlib.Path
            The netCDF file.
        """
        path = atomic.write_atomically(
            self.folder / f"{name}.nc", lambda tmp: idata.to_netcdf(str(tmp), engine="h5netcdf")
        )
        self.artifacts.append(Artifact("netcdf", path.name, self._label(reading, synthetic)))
        return path

    def attach(self, kind: str, filename: str, reading: str, synthetic: bool | None = None) -> None:
        """List a file some other code already wrote into the study folder in the report.

        Parameters
        ----------
        kind : str
            The artifact's kind ("table", "figure", ...).
        filename : str
            The file, relative to the study folder.
        reading : str
            One line saying what it shows.
        synthetic : bool, optional
            As for ``table``.

        Raises
        ------
        FileNotFoundError
            When the file was not written.
        """
        if not (self.folder / filename).exists():
            raise FileNotFoundError(f"study {self.name}: {filename} was not written")
        self.artifacts.append(Artifact(kind, filename, self._label(reading, synthetic)))

    def note(self, reading: str, synthetic: bool | None = None) -> None:
        """Add a line of the study's reading to the report (a finding, a caveat).

        Parameters
        ----------
        reading : str
            The line.
        synthetic : bool, optional
            As for ``table``.
        """
        self.artifacts.append(Artifact("note", "", self._label(reading, synthetic)))

    def finding(
        self,
        claim: str,
        holds: bool | None,
        measured: str,
        dissertation: str = "",
        test: str = "",
    ) -> None:
        """Record one of the dissertation's findings as checked here.

        The report's summary puts ``claim`` beside ``measured``, the ``test`` that decided it
        and whether it ``holds`` (`report.verdict` decides). Stored in manifest.json under
        "findings".

        Parameters
        ----------
        claim : str
            The dissertation's finding, in words.
        holds : bool or None
            Whether it holds here; None: not assessed at this scale.
        measured : str
            What this run measured.
        dissertation : str
            The text's own figures, where it has them.
        test : str
            The test that decided ``holds`` and its numbers.

        Raises
        ------
        TypeError
            When ``holds`` is not True, False or None.
        """
        if holds is not None:
            if not isinstance(holds, (bool, np.bool_)):
                raise TypeError(
                    f"study {self.name}: finding {claim!r} holds must be True, False or None, "
                    f"got {holds!r}"
                )
            holds = bool(holds)
        self.findings.append(Finding(claim, holds, str(measured), str(dissertation), str(test)))

    @contextmanager
    def bar(self, total: int, description: str):
        """Show a progress bar for this study while the block runs.

        The bar counts what was really done: when the block ends by an exception (Ctrl-C
        included) it stays at that count and says "interrupted"; a block that ends normally
        fills it (a bar of work that is not counted unit by unit).

        Parameters
        ----------
        total : int
            What a full bar counts.
        description : str
            The bar's label, after the study's name.

        Yields
        ------
        callable
            ``advance(n=1)``, which moves the bar (does nothing when running silently).
        """
        if self.progress is None:
            yield lambda n=1: None
            return
        label = f"{self.name}: {description}"
        task = self.progress.add_task(label, total=total)
        try:
            yield lambda n=1: self.progress.advance(task, n)
        except BaseException:
            self.progress.update(task, description=f"{label} (interrupted)")
            raise
        self.progress.update(task, completed=total)

    def units(
        self,
        fn: Callable[..., Any],
        arguments: dict[str, tuple],
        description: str = "units",
        store: Callable[[str, Any], Any] | None = None,
        reuse: Callable[[str, Any], bool] | None = None,
        batch: tuple[Callable[[list[tuple]], list[Any]], int] | None = None,
    ) -> dict[str, Any]:
        """Run ``fn(*args)`` for every ``key: args`` through the executor, resumably.

        Each finished unit's JSON-able result is written atomically to ``units/<key>.json`` the
        moment it finishes, with its identity (``unit_identity``); a unit already on disk is
        read instead of rerun only when its identity matches, so a file left by a run with
        another seed, scale, option or code is recomputed, never reused.

        ``store(key, result)``, called on the driver as each unit comes back, returns what is
        written instead of ``result``: a study moves large binary parts into files of its own
        under ``units/`` before the JSON is written. ``reuse(key, stored_result)``: a stored
        unit whose identity matches is reused only when it returns True (its files are intact),
        else the unit is recomputed.

        ``batch = (batch_fn, size)``: the units to run go to the executor in groups of up to
        ``size``, ``batch_fn([args, ...])`` returning their results in order (a study whose
        units run faster together, lockstep agents); each unit is still identified, written
        and resumed on its own, as if ``fn`` had run it.

        Parameters
        ----------
        fn : callable
            The unit function.
        arguments : dict of str to tuple
            Each unit's key and arguments.
        description : str
            The progress bar's label.
        store : callable, optional
            ``store(key, result)``, as above.
        reuse : callable, optional
            ``reuse(key, stored_result)``, as above.
        batch : tuple of (callable, int), optional
            ``(batch_fn, size)``, as above.

        Returns
        -------
        dict of str to Any
            Each unit's result (as stored), by key.

        Raises
        ------
        UnitsFailed
            When units fail after their retries; the others are kept for a resume.
        """
        folder = self.folder / "units"
        results: dict[str, Any] = {}
        # what every unit of this call shares: the function's identity and the options' record
        shared = {**_function_identity(fn), "options": options_record(self.options)}
        identities = {key: self._unit_identity(shared, args) for key, args in arguments.items()}
        todo: list[str] = []
        for key in arguments:
            stored = _read_unit(folder / f"{key}.json")
            if (
                stored is not None
                and stored.get("identity") == identities[key]
                and (reuse is None or reuse(key, stored["result"]))
            ):
                results[key] = stored["result"]
            else:
                todo.append(key)
        if results and self.progress is not None:  # say it: a rerun must not look like new work
            self.progress.console.print(
                f"{self.name}: reused {len(results)} of {len(arguments)} {description} "
                f"finished earlier ({folder})",
                markup=False,
                highlight=False,
            )
        with self.bar(len(arguments), description) as advance:
            advance(len(results))
            if batch is None:
                finished = self.executor.run(fn, (arguments[key] for key in todo))
            else:
                finished = _ungrouped(self.executor, batch, [arguments[key] for key in todo])
            for index, result in finished:
                key = todo[index]
                if store is not None:
                    result = store(key, result)
                stored = {"identity": identities[key], "result": result}
                text = atomic.json_text(atomic.json_safe(stored, _tag_float))
                atomic.write_text(folder / f"{key}.json", text + "\n")
                # the study sees the result as a resumed run will read it back
                results[key] = json.loads(text, object_hook=_decode_float)["result"]
                advance()
        return {key: results[key] for key in arguments}

    def _unit_identity(self, shared: dict[str, Any], args: tuple) -> str:
        """Hash everything that determines a unit's result.

        That is study, scale, seed, the study's options and the unit function (``shared``,
        the same for every unit of a ``units`` call) and its arguments.
        """
        identity = {
            "study": self.name,
            "scale": self.scale,
            "seed": self.seed,
            **shared,
            "arguments": list(args),
        }
        text = json.dumps(identity, sort_keys=True, default=atomic.to_builtin)
        return hashlib.sha256(text.encode()).hexdigest()


def _ungrouped(executor, batch, arguments: list[tuple]):
    """Yield (index, result) of each of ``arguments``, run by ``batch_fn`` in groups of ``size``."""
    batch_fn, size = batch
    starts = range(0, len(arguments), size)
    groups = ((arguments[start : start + size],) for start in starts)
    for group, results in executor.run(batch_fn, groups):
        for offset, result in enumerate(results):
            yield starts[group] + offset, result


def _function_identity(fn: Callable[..., Any]) -> dict[str, str]:
    """Identify a unit function by name and its module's source (read once per ``units`` call)."""
    module = sys.modules.get(fn.__module__)
    source = Path(module.__file__).read_bytes() if getattr(module, "__file__", None) else b""
    return {
        "function": f"{fn.__module__}.{fn.__qualname__}",
        "code": hashlib.sha256(source).hexdigest(),
    }


def _read_unit(path: Path) -> dict | None:
    """Read a stored unit, or return None when absent or not a unit file of this format."""
    try:
        stored = json.loads(path.read_text(), object_hook=_decode_float)
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    return stored if isinstance(stored, dict) and "identity" in stored else None


# A unit's result must come back as it went in, -inf log-likelihoods included, yet be valid
# JSON: non-finite floats are stored as {"$float": "-inf"} and decoded when read.
def _tag_float(value: float) -> dict[str, str]:
    return {"$float": repr(value)}


def _decode_float(obj: dict) -> Any:
    return float(obj["$float"]) if len(obj) == 1 and "$float" in obj else obj


class RunError(ValueError):
    """A run that cannot start: a bad run folder, a mismatched resume, an executor that fails."""


@dataclass
class RunOptions:
    """What the user asked of a run (`howwhy reproduce` and the study subcommands).

    Attributes
    ----------
    scale : str
        quick or paper.
    seed : int
        The run's seed.
    out : pathlib.Path
        The run folder.
    only : list of str or None
        The studies to run; None: all.
    executor : str
        local or ray.
    workers : int or None
        Worker processes (local) or CPUs of a local Ray.
    address : str or None
        A Ray cluster's address.
    resume : bool
        Resume a run in ``out``.
    study_options : dict
        Options of a study run by its own subcommand ({} under `howwhy reproduce`):
        JSON-able, only those the user gave; each study resolves them over its defaults
        (`resolved_options`).
    """

    scale: str
    seed: int
    out: Path
    only: list[str] | None = None
    executor: str = "local"
    workers: int | None = None
    address: str | None = None
    resume: bool = False
    # Options of a study run by its own subcommand ({} under `howwhy reproduce`): JSON-able,
    # only those the user gave; each study resolves them over its defaults (`resolved_options`).
    study_options: dict[str, Any] = field(default_factory=dict)

    def as_config(self) -> dict[str, Any]:
        """Return the options as config.json records them (``out`` and ``resume`` left out).

        Returns
        -------
        dict
            ``scale``, ``seed``, ``only``, ``executor``, ``workers``, ``address`` and
            ``study_options``.
        """
        return {
            "scale": self.scale,
            "seed": self.seed,
            "only": self.only,
            "executor": self.executor,
            "workers": self.workers,
            "address": self.address,
            "study_options": self.study_options,
        }


# The options that decide what a run computes (the executor and its workers do not); with
# config.json's "resolved_options", every study's options over its defaults.
IDENTITY_OPTIONS = ("scale", "seed", "only")


def resolved_options(options: RunOptions, studies: Iterable[Study]) -> dict[str, dict[str, Any]]:
    """Resolve each study's options over its defaults at the run's scale.

    Parameters
    ----------
    options : RunOptions
        The run's options.
    studies : iterable of Study
        The studies.

    Returns
    -------
    dict of str to dict
        Each study's options, as config.json records them.

    Raises
    ------
    RunError
        Naming the study, when its options are refused.
    """
    resolved = {}
    for study in studies:
        try:
            chosen = resolve_options(study.options, options.scale, options.study_options)
        except (TypeError, ValueError) as error:
            raise RunError(f"study {study.name}: {error}") from None
        resolved[study.name] = options_record(chosen)
    return resolved


def read_config(folder: Path) -> dict | None:
    """Read the run folder's config.json.

    Parameters
    ----------
    folder : pathlib.Path
        The run folder.

    Returns
    -------
    dict or None
        The configuration; None when there is none.

    Raises
    ------
    RunError
        When it is unreadable.
    """
    path = Path(folder) / "config.json"
    try:
        config = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise RunError(f"{path}: not a howwhy run config ({error})") from None
    if not isinstance(config, dict) or not isinstance(config.get("options"), dict):
        raise RunError(f"{path}: not a howwhy run config (no 'options' object)")
    return config


def check_folder_config(folder: Path, options: RunOptions, studies: Iterable[Study]) -> None:
    """Refuse to mix runs in one folder.

    A folder that holds a run of another configuration is written only by nothing; a resumed
    run must match the configuration it started with, its studies' resolved options included.
    A folder of an older howwhy, whose config.json does not record them, is refused whole:
    its units were identified otherwise.

    Parameters
    ----------
    folder : pathlib.Path
        The run folder.
    options : RunOptions
        The run's options.
    studies : iterable of Study
        The studies to run.

    Raises
    ------
    RunError
        Naming the differences, when the folder holds another run.
    """
    studies = list(studies)
    config = read_config(folder)
    if config is None:
        if options.resume:
            raise RunError(f"run folder {folder}: no config.json there, so nothing to resume")
        return
    if "resolved_options" not in config:
        raise RunError(
            f"run folder {folder} was written by an older howwhy (its config.json records no "
            "resolved study options), so it cannot be resumed or reused: start a new run with --out"
        )
    previous = {key: config["options"].get(key) for key in IDENTITY_OPTIONS}
    previous["studies"] = config.get("studies")
    current = atomic.json_safe(options.as_config())  # as config.json holds it
    current = {key: current[key] for key in IDENTITY_OPTIONS}
    current["studies"] = [s.name for s in studies]
    differences = [
        f"{k}={previous[k]!r}, not {current[k]!r}" for k in current if previous[k] != current[k]
    ]
    if not differences:  # the same studies: compare their options, one by one
        before = config["resolved_options"]
        for name, now in resolved_options(options, studies).items():
            then = before.get(name) or {}
            differences += [
                f"{name} option {key}={then.get(key)!r}, not {now.get(key)!r}"
                for key in sorted(set(then) | set(now))
                if then.get(key) != now.get(key)
            ]
    if not differences:
        return
    if options.resume:
        raise RunError(f"cannot resume {folder}: the run there used {'; '.join(differences)}")
    raise RunError(
        f"run folder {folder} holds another run ({'; '.join(differences)}; see "
        f"{folder / 'config.json'}): choose another output folder, or resume that run"
    )


@contextmanager
def folder_lock(folder: Path):
    """Hold an exclusive lock on the run folder (``<folder>/.lock``) while a run writes it.

    A lock left by a killed run is taken over.

    Parameters
    ----------
    folder : pathlib.Path
        The run folder.

    Yields
    ------
    None
        While the lock is held.

    Raises
    ------
    RunError
        When another process holds it.
    """
    path = Path(folder) / ".lock"
    try:
        with exclusive_lock(path):
            yield
    except LockHeld as held:
        raise RunError(
            f"run folder {folder} is in use by process {held.holder} ({path}): wait for that "
            "run to end, or choose another output folder"
        ) from None


def write_config(folder: Path, options: RunOptions, executor: Executor, studies: Iterable[Study]):
    """Write the run's config.json: options, resolved options, executor, studies, environment.

    Parameters
    ----------
    folder : pathlib.Path
        The run folder.
    options : RunOptions
        The run's options.
    executor : Executor
        Where the units run.
    studies : iterable of Study
        The studies.

    Raises
    ------
    RunError
        When a study's options are refused.
    """
    studies = list(studies)
    config = {
        "options": options.as_config(),
        "resolved_options": resolved_options(options, studies),
        "executor": executor.describe(),
        "studies": [s.name for s in studies],
        "command": sys.argv,
        "python": sys.version,
        "platform": platform.platform(),
        "packages": package_versions(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    atomic.write_json(folder / "config.json", config)


def run_study(study: Study, folder: Path, options: RunOptions, executor, progress) -> dict:
    """Run one study into ``folder`` unless a resumed run already finished it.

    Parameters
    ----------
    study : Study
        The study.
    folder : pathlib.Path
        Its folder.
    options : RunOptions
        The run's options.
    executor : Executor
        Where its units run.
    progress : rich.progress.Progress or None
        The run's progress display.

    Returns
    -------
    dict
        Its results, as results.json holds them.
    """
    results_path = folder / "results.json"
    if options.resume and results_path.exists():
        return json.loads(results_path.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    ctx = StudyContext(
        study,
        folder,
        options.scale,
        options.seed,
        executor,
        progress,
        options=resolve_options(study.options, options.scale, options.study_options),
    )
    started = time.perf_counter()
    results = study.run(ctx)
    manifest = {
        "study": study.name,
        "title": study.title,
        "chapter": study.chapter,
        "synthetic": study.synthetic,
        "seconds": round(time.perf_counter() - started, 2),
        "artifacts": [vars(a) for a in ctx.artifacts],
        "findings": [vars(f) for f in ctx.findings],
    }
    atomic.write_json(folder / "manifest.json", manifest)
    payload = {"study": study.name, "scale": options.scale, "seed": options.seed, **results}
    if study.synthetic:
        payload["data"] = "synthetic"
    atomic.write_json(results_path, payload)
    return payload
