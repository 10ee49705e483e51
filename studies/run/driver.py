"""The one way a study runs: `howwhy reproduce` and every subcommand that produces results.

A subcommand is a registered study with options: it builds ``RunOptions`` (its options in
``study_options``) and calls ``run_studies``, so every result lands in a run folder with
config.json, results.json, manifest, report.html and resumable units.
"""

from __future__ import annotations

import sys
from pathlib import Path

from howwhy.studies.run.folder import (
    RunError,
    RunOptions,
    check_folder_config,
    folder_lock,
    run_study,
    write_config,
)
from howwhy.studies.run.registry import Study


def writable_folder(folder: Path) -> Path:
    """Create ``folder`` if needed and check that it can be written (RunError if not)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".howwhy-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as error:
        raise RunError(f"run folder {folder}: not writable ({error.strerror})") from None
    return folder


def show_progress(quiet: bool = False, force: bool = False, stream=None) -> bool:
    """Whether to draw progress bars on ``stream`` (default stderr): never with ``quiet``
    (--quiet), always with ``force`` (--progress), else only when it is a terminal."""
    if quiet:
        return False
    if force:
        return True
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def progress_columns() -> tuple:
    """The columns of every progress bar: description, bar, done/total, elapsed, ETA."""
    from rich.progress import BarColumn, MofNCompleteColumn, TimeElapsedColumn, TimeRemainingColumn

    return (
        "{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        "eta",
        TimeRemainingColumn(),
    )


def progress_console(quiet: bool = False, force: bool = False):
    """The stderr console of a command's messages and bars (see :func:`show_progress`)."""
    from rich.console import Console

    forced = force and not quiet and not show_progress()  # --progress without a terminal
    return Console(stderr=True, quiet=quiet, force_terminal=True if forced else None)


def run_studies(
    options: RunOptions, studies: list[Study], quiet: bool = False, progress: bool = False
) -> dict:
    """Run ``studies`` into ``options.out`` with progress bars; returns {study name: results}.

    Bars are drawn on stderr when it is a terminal or ``progress`` (--progress) is given, and
    never with ``quiet`` (which also silences the headlines). The folder is locked for the
    run; a folder holding a run of another configuration is refused, and so is an executor
    that cannot start (RunError for each).
    """
    from rich.progress import Progress

    from howwhy.studies.run.executor import make_executor
    from howwhy.studies.run.report import write_report

    if not studies:
        raise RunError("no study selected: name at least one")
    folder = writable_folder(Path(options.out))
    console = progress_console(quiet, progress)
    bars = show_progress(quiet, progress)
    with folder_lock(folder):
        check_folder_config(folder, options, studies)
        try:
            executor = make_executor(options.executor, options.workers, options.address)
        except (RuntimeError, ValueError) as error:
            raise RunError(str(error)) from None
        write_config(folder, options, executor, studies)
        all_results = {}
        try:
            with Progress(*progress_columns(), console=console, disable=not bars) as shown:
                for study in studies:
                    task = shown.add_task(f"{study.name}", total=1)
                    results = run_study(study, folder / study.name, options, executor, shown)
                    all_results[study.name] = results
                    shown.update(task, completed=1)
                    headline = results.get("headline")
                    if headline:
                        console.print(f"[bold]{study.name}[/]: {headline}")
        finally:
            executor.close()
        report = write_report(folder, [s.name for s in studies])
    console.print(f"run folder: {folder}  report: {report}")
    return all_results
