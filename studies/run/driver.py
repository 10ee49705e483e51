"""The one way a study runs: `howwhy reproduce` and every subcommand that produces results.

A subcommand is a registered study with options: it builds ``RunOptions`` (its options in
``study_options``) and calls ``run_studies``, so every result lands in a run folder with
config.json, results.json, manifest, report.html and resumable units.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from howwhy.studies.run.executor import make_executor
from howwhy.studies.run.folder import (
    RunError,
    RunOptions,
    check_folder_config,
    folder_lock,
    read_config,
    run_study,
    write_config,
)
from howwhy.studies.run.registry import Study, command_estimate, study_estimate
from howwhy.studies.run.report import write_report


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
    (--quiet), always with ``force`` (--progress), else only when it is a terminal (where it
    is not, :func:`progress_display` reports in plain lines instead)."""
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
    return (
        "{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        "eta",
        TimeRemainingColumn(),
    )


def progress_console(quiet: bool = False, force: bool = False):
    """The stderr console of a command's messages and bars (see :func:`show_progress`); its
    lines are not wrapped at a width, so a log holds each message on one line."""
    forced = force and not quiet and not show_progress()  # --progress without a terminal
    return Console(
        stderr=True, quiet=quiet, force_terminal=True if forced else None, soft_wrap=True
    )


LINE_INTERVAL_S = 10.0  # plain progress lines: at most one per task in this many seconds


def format_seconds(seconds: float) -> str:
    """``75`` -> ``"1m15s"``: elapsed and remaining times in progress lines."""
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds}s"
    minutes, seconds = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes}m{seconds:02d}s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m"


UNIT_SECONDS = {"s": 1, "min": 60, "h": 3600}


def _unit(seconds: float) -> str:
    """The unit ``seconds`` reads in: seconds below 90 s, minutes below 90 min, else hours."""
    return "s" if seconds < 90 else "min" if seconds < 90 * 60 else "h"


def _number(seconds: float, unit: str, upper: float) -> str:
    """``seconds`` in ``unit``, to a tenth of an hour for a range whose ``upper`` end is under
    10 h, else whole."""
    digits = 1 if unit == "h" and upper < 10 * 3600 else 0
    return f"{seconds / UNIT_SECONDS[unit]:.{digits}f}"


def format_range(low: float, high: float) -> str:
    """``(90, 300)`` -> ``"2-5 min"``, ``(25, 160)`` -> ``"25 s-3 min"``: an estimate in the
    unit of its upper end, the lower end in its own when that one would read 0."""
    unit, low_unit = _unit(high), _unit(low)
    high_number = _number(high, unit, high)
    if low_unit == unit or low == 0:
        low_number = _number(low, unit, high)
        if low_number == high_number:
            return f"{high_number} {unit}"
        return f"{low_number}-{high_number} {unit}"
    return f"{_number(low, low_unit, low)} {low_unit}-{high_number} {unit}"


@dataclass
class _Line:
    description: str
    total: float | None
    completed: float
    started: float
    shown: float  # when its last line was printed
    shown_state: tuple = ()  # (description, completed) of that line
    finished: bool = False
    first: tuple | None = None  # (time, completed) of its first update: the rate starts there


class ProgressLines:
    """Progress as plain lines on a console that is not a terminal (a log, a pipe, a
    notebook): no bars, no cursor movement. A task prints a line when it is added, one when
    it completes, and in between at most one every ``interval`` seconds: when it advances,
    and (from a heartbeat thread, for the task added last) while it runs without advancing.
    ``stop`` prints the last state of a task left unfinished (an interrupted one says so).

    It offers the parts of rich's ``Progress`` that the commands use (``add_task``,
    ``update``, ``advance``, ``start``, ``stop``, ``console``, a context manager), so a study
    or command reports through either without knowing which.
    """

    def __init__(self, console, interval: float = LINE_INTERVAL_S, clock=time.monotonic):
        self.console = console
        self.interval = interval
        self._clock = clock
        self._tasks: dict[int, _Line] = {}
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self._heartbeat: threading.Thread | None = None

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()

    def start(self) -> None:
        if self._heartbeat is None:
            self._stopped.clear()
            self._heartbeat = threading.Thread(target=self._beat, daemon=True)
            self._heartbeat.start()

    def stop(self) -> None:
        self._stopped.set()
        if self._heartbeat is not None:
            self._heartbeat.join()
            self._heartbeat = None
        with self._lock:
            for line in self._tasks.values():
                if not line.finished and line.shown_state != (line.description, line.completed):
                    self._print(line)

    def _beat(self) -> None:
        while not self._stopped.wait(self.interval):
            self.tick()

    def tick(self) -> None:
        """The heartbeat: a line for the task added last if it is unfinished and silent for
        ``interval`` seconds (the outer tasks, a study around its units, would repeat it)."""
        with self._lock:
            running = [line for line in self._tasks.values() if not line.finished]
            if running and self._clock() - running[-1].shown >= self.interval:
                self._print(running[-1])

    def add_task(self, description: str, total: float | None = None, completed: float = 0, **_):
        with self._lock:
            now = self._clock()
            task = len(self._tasks)
            line = self._tasks[task] = _Line(description, total, completed, now, now)
            if total == 0:  # nothing to do: nothing to say
                line.finished = True
                return task
            to_do = f" ({total:g} to do)" if total is not None and total != 1 else ""
            self.console.print(f"{description}: started{to_do}", markup=False, highlight=False)
            line.shown_state = (description, completed)
            return task

    def advance(self, task: int, advance: float = 1) -> None:
        self.update(task, advance=advance)

    def update(
        self,
        task: int,
        *,
        total: float | None = None,
        completed: float | None = None,
        advance: float | None = None,
        description: str | None = None,
        **_,
    ) -> None:
        with self._lock:
            line = self._tasks[task]
            if description is not None:
                line.description = description
            if total is not None:
                line.total = total
            if completed is not None:
                line.completed = completed
            if advance:
                line.completed += advance
            if line.first is None:
                line.first = (self._clock(), line.completed)
            if line.finished:
                return
            line.finished = line.total is not None and line.completed >= line.total
            if line.finished or self._clock() - line.shown >= self.interval:
                self._print(line)

    def _print(self, line: _Line) -> None:
        now = self._clock()
        elapsed = format_seconds(now - line.started)
        done, total = line.completed, line.total
        if line.finished:
            count = f", {done:g}/{total:g}" if total != 1 else ""
            text = f"{line.description}: done{count} in {elapsed}"
        elif total and total != 1:
            text = f"{line.description}: {done:g}/{total:g} ({100 * done / total:.0f}%)"
            text += f", {elapsed} elapsed"
            # the rate since the first update: set-up before it (data, compilation) and
            # units reused from disk would make the time left look longer or shorter
            since, before = line.first or (now, done)
            if done > before and now > since:
                left = (now - since) * (total - done) / (done - before)
                text += f", about {format_seconds(left)} left"
        elif total is None and done:
            text = f"{line.description}: {done:g} so far, {elapsed} elapsed"
        else:
            text = f"{line.description}: running, {elapsed} elapsed"
        self.console.print(text, markup=False, highlight=False)
        line.shown, line.shown_state = now, (line.description, line.completed)


def progress_display(quiet: bool = False, force: bool = False):
    """A command's progress on stderr: rich bars at a terminal or with ``force``
    (--progress), plain lines (:class:`ProgressLines`) when stderr is not a terminal, so that
    a run under nohup, make or a notebook still reports, and nothing with ``quiet``."""
    console = progress_console(quiet, force)
    if quiet or show_progress(quiet, force):
        return Progress(*progress_columns(), console=console, disable=quiet)
    return ProgressLines(console)


def announce(console, what: str, estimate: tuple[float, float] | None, note: str = "") -> None:
    """Say on ``console`` (stderr), before long work starts, what it will do and how long it
    took on a 2-core machine (``estimate``: seconds, low and high; None: not measured), and
    when this machine is busy (a load average above 1.5 per core), that it will take longer."""
    if estimate is None:
        when = "no measured time estimate"
    else:
        when = f"about {format_range(*estimate)} on 2 cores (longer on a loaded machine)"
    console.print(f"{what}: {when}{note}", markup=False, highlight=False)
    cores = os.cpu_count() or 1
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    if estimate is not None and load > 1.5 * cores:
        console.print(
            f"  (the load average here is {load:.1f} on {cores} cores: expect longer)",
            markup=False,
            highlight=False,
        )


def run_studies(
    options: RunOptions,
    studies: list[Study],
    quiet: bool = False,
    progress: bool = False,
    command: str | None = None,
) -> dict:
    """Run ``studies`` into ``options.out`` with progress; returns {study name: results}.

    Before anything runs it says on stderr what will run, its measured duration (the sum of
    ``registry.STUDY_SECONDS``, or ``registry.COMMAND_SECONDS[command]`` for a command that
    runs a study with options of its own) and what an earlier run in the folder lets it
    reuse. Progress
    is drawn as bars on stderr when it is a terminal or ``progress`` (--progress) is given,
    else reported in plain lines, and never with ``quiet`` (which also silences the
    announcement and the headlines). The folder is locked for the run; a folder holding a run
    of another configuration is refused, and so is an executor that cannot start (RunError
    for each).
    """
    if not studies:
        raise RunError("no study selected: name at least one")
    folder = writable_folder(Path(options.out))
    shown = progress_display(quiet, progress)
    console = shown.console
    with folder_lock(folder):
        check_folder_config(folder, options, studies)
        finished = announce_run(console, folder, options, studies, command)
        try:
            executor = make_executor(options.executor, options.workers, options.address)
        except (RuntimeError, ValueError) as error:
            raise RunError(str(error)) from None
        write_config(folder, options, executor, studies)
        all_results = {}
        try:
            with shown:
                for study in studies:
                    task = shown.add_task(f"{study.name}", total=1)
                    results = run_study(study, folder / study.name, options, executor, shown)
                    all_results[study.name] = results
                    shown.update(task, completed=1)
                    headline = results.get("headline")
                    if study.name in finished:
                        headline = f"(reused) {headline or 'finished earlier'}"
                    if headline:
                        console.print(f"[bold]{study.name}[/]: {headline}")
        finally:
            executor.close()
        report = write_report(folder, [s.name for s in studies])
    console.print(f"run folder: {folder}  report: {report}")
    return all_results


def announce_run(
    console, folder: Path, options: RunOptions, studies: list[Study], command: str | None = None
) -> set[str]:
    """Say what the run will do, its measured duration and what it reuses; returns the names
    of the studies that a resumed run has already finished (their results are read back)."""
    finished = {
        study.name
        for study in studies
        if options.resume and (folder / study.name / "results.json").exists()
    }
    to_run = [study.name for study in studies if study.name not in finished]
    estimates = [study_estimate(name, options.scale) for name in to_run]
    unmeasured = [name for name, estimate in zip(to_run, estimates, strict=True) if not estimate]
    total = None
    if command:
        total = command_estimate(command, options.scale) if to_run else None
        unmeasured = []
    elif to_run and not unmeasured:
        total = (sum(low for low, _ in estimates), sum(high for _, high in estimates))
    count = f"{len(to_run)} stud{'y' if len(to_run) == 1 else 'ies'}"
    what = f"running {count} ({', '.join(to_run) or 'none'}) at {options.scale} scale into {folder}"
    note = ""
    if unmeasured and len(unmeasured) < len(to_run):
        note = f" (none measured for {', '.join(unmeasured)})"
    if options.study_options and total and not command:
        note += "; measured at the scale's default sizes, which the options given change"
    announce(console, what, total, note)
    if finished:
        console.print(
            f"resuming {folder}: reusing the results of {len(finished)} finished "
            f"stud{'y' if len(finished) == 1 else 'ies'} ({', '.join(sorted(finished))})",
            markup=False,
            highlight=False,
        )
    elif not options.resume and read_config(folder) is not None:
        console.print(
            f"{folder} holds an earlier run of this configuration: its finished units are "
            f"reused and its studies run again (--resume {folder} reuses finished studies too)",
            markup=False,
            highlight=False,
        )
    return finished


def announce_command(command: str, what: str, scale: str | None = None, quiet: bool = False):
    """One line on stderr before a long command that is not a study run starts: what it
    will do and its measured duration (``registry.COMMAND_SECONDS``); nothing with quiet."""
    announce(progress_console(quiet), f"{command}: {what}", command_estimate(command, scale))
