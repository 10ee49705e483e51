"""`howwhy reproduce`: run every registered study into a run folder with report.html."""

from __future__ import annotations

import os
import time
from pathlib import Path

from studies.commands import UsageError

HELP = "run every registered study (or --only some) and write a run folder with report.html"
DESCRIPTION = (
    HELP
    + "\n\nThe run folder holds config.json, one subfolder per study (results.json, CSV tables,"
    "\nPNG figures, arviz NetCDF posteriors) and report.html. Finished units are written"
    "\natomically; `--resume DIR` continues an interrupted run without redoing them."
)


def configure(parser):
    from studies.executor import EXECUTOR_KINDS
    from studies.registry import SCALES

    parser.add_argument(
        "--scale",
        choices=SCALES,
        default="quick",
        help="quick: minutes on 2 cores (default); paper: the dissertation's protocol",
    )
    parser.add_argument(
        "--only",
        metavar="NAMES",
        help="comma-separated study names to run (default: all; see --list)",
    )
    parser.add_argument(
        "--out", metavar="DIR", type=Path, help="run folder to create (default: runs/<date>-<time>)"
    )
    parser.add_argument(
        "--resume",
        metavar="DIR",
        type=Path,
        help="continue the run in DIR, skipping finished studies and units",
    )
    parser.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    parser.add_argument(
        "--executor",
        choices=EXECUTOR_KINDS,
        default="local",
        help="where independent units run: local process pool (default) or ray",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default: one per CPU core)",
    )
    parser.add_argument("--address", help="Ray cluster address (with --executor ray)")
    parser.add_argument("--list", action="store_true", help="list the registered studies and exit")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")  # fmt: skip


def _writable_folder(folder: Path) -> Path:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".howwhy-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as error:
        raise UsageError(f"--out {folder}: not writable ({error.strerror})") from None
    return folder


def run(args) -> int:
    from studies.registry import all_studies, select_studies

    if args.list:
        for name, study in all_studies().items():
            tag = " [synthetic data]" if study.synthetic else ""
            print(f"{name:32s} {study.chapter}: {study.title}{tag}")
        return 0
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.resume and args.out and args.resume != args.out:
        raise UsageError("give either --out or --resume, not both")
    only = [n.strip() for n in args.only.split(",") if n.strip()] if args.only else None
    try:
        studies = select_studies(only)
    except ValueError as error:
        raise UsageError(f"--only: {error}") from None

    from studies.runfolder import RunOptions, check_resume_config

    folder = args.resume or args.out or Path("runs") / time.strftime("%Y%m%d-%H%M%S")
    options = RunOptions(
        scale=args.scale, seed=args.seed, out=folder, only=only, executor=args.executor,
        workers=args.workers, address=args.address, resume=args.resume is not None,
    )  # fmt: skip
    if options.resume:
        try:
            check_resume_config(folder, options)
        except ValueError as error:
            raise UsageError(str(error)) from None
    _writable_folder(folder)
    return reproduce(options, studies, quiet=args.quiet)


def reproduce(options, studies, quiet: bool = False) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from studies.executor import make_executor
    from studies.report import write_report
    from studies.runfolder import run_study, write_config

    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    # One thread per process (inherited by spawned workers, read by torch when it loads): the
    # small nets here run several times faster so on 2 cores. Set OMP_NUM_THREADS to override.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    console = Console(stderr=True, quiet=quiet)
    try:
        executor = make_executor(options.executor, options.workers, options.address)
    except (RuntimeError, ValueError) as error:
        raise UsageError(str(error)) from None
    write_config(options.out, options, executor, studies)
    columns = ("{task.description}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    try:
        with Progress(*columns, console=console, disable=quiet) as progress:
            for study in studies:
                task = progress.add_task(f"{study.name}", total=1)
                results = run_study(study, options.out / study.name, options, executor, progress)
                progress.update(task, completed=1)
                headline = results.get("headline")
                if headline:
                    console.print(f"[bold]{study.name}[/]: {headline}")
    finally:
        executor.close()
    report = write_report(options.out, [s.name for s in studies])
    console.print(f"run folder: {options.out}  report: {report}")
    return 0
