"""The `howwhy` command: argument parsing and printing only, one module per subcommand.

``main.py`` builds the parser. A subcommand module defines ``HELP`` (one line),
``configure(parser)`` (adds its options; imports stay light so that `howwhy --help` is fast) and
``run(args) -> int`` (the exit code). A subcommand that produces results adds the shared run
options (``add_run_options``) and runs its registered study through ``run_study_command``: the
same run-folder path as `howwhy reproduce`.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from howwhy.studies.run.atomic import json_safe, json_text


class UsageError(Exception):
    """A bad option or input file: `howwhy` prints it on one line and exits 2."""


def _bounded(convert, kind: str, minimum, maximum, why: str, shown=str):
    """An argparse ``type``: ``convert(text)`` (a ValueError: "is not a {kind}"), then refused
    outside [minimum, maximum] at parse time (exit 2, the option named); ``why`` explains an
    upper bound; ``shown`` formats the bounds."""

    def parse(text: str):
        try:
            value = convert(text)  # may raise ArgumentTypeError with a message of its own
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {kind}") from None
        if minimum is not None and value < minimum:
            raise argparse.ArgumentTypeError(f"{text} is below the minimum {shown(minimum)}")
        if maximum is not None and value > maximum:
            reason = f" ({why})" if why else ""
            raise argparse.ArgumentTypeError(
                f"{text} is above the maximum {shown(maximum)}{reason}"
            )
        return value

    parse.__name__ = kind  # argparse names the type in its messages
    return parse


def integer(minimum: int | None = None, maximum: int | None = None, why: str = ""):
    """Whole numbers in [minimum, maximum] (see ``_bounded``)."""
    return _bounded(int, "whole number", minimum, maximum, why)


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text} is not a finite number")
    return value


def real(minimum: float | None = None, maximum: float | None = None, why: str = ""):
    """Finite numbers in [minimum, maximum] (see ``_bounded``)."""
    return _bounded(_finite_float, "number", minimum, maximum, why, shown=lambda x: f"{x:g}")


SEED = integer(0, 2**32 - 1)  # numpy's SeedSequence takes any non-negative int; 32 bits is plenty
COUNT = integer(1)


def print_json(obj: Any, indent: int | None = None) -> None:
    """Print valid JSON (NaN and infinities as null), built whole before anything is printed."""
    text = json_text(obj, indent=indent)
    print(text)


def add_run_options(
    parser,
    default_scale: str | None = "quick",
    out_help: str = "run folder to create (default: runs/<date>-<time>)",
) -> None:
    """--scale, --out, --resume, --seed, --executor, --workers, --address, --quiet,
    --progress."""
    # the executor and the registry (multiprocessing, dataclasses, inspect): 20 ms of
    # `howwhy --help`'s 60; main imports this module for it
    from howwhy.studies.run.executor import EXECUTOR_KINDS
    from howwhy.studies.run.registry import SCALES

    parser.add_argument(
        "--scale",
        choices=SCALES,
        default=default_scale,
        help="quick: the whole pipeline, small; paper: the dissertation's protocol (hours for "
        "some studies); the command says its measured duration before it starts"
        + (f" (default {default_scale})" if default_scale else " (default: quick, or as resumed)"),
    )
    parser.add_argument("--out", metavar="DIR", type=Path, help=out_help)
    parser.add_argument(
        "--resume",
        metavar="DIR",
        type=Path,
        help="continue the run in DIR, skipping finished studies and units",
    )
    parser.add_argument("--seed", type=SEED, default=0, help="run seed (default 0)")
    parser.add_argument(
        "--executor",
        choices=EXECUTOR_KINDS,
        default="local",
        help="where independent units run: local process pool (default) or ray",
    )
    parser.add_argument(
        "--workers", type=COUNT, default=None, help="local worker processes (default: one per core)"
    )
    parser.add_argument("--address", help="Ray cluster address (with --executor ray)")
    parser.add_argument(
        "--quiet",
        action="store_true",
        help="no time estimate, progress or headlines on stderr",
    )
    parser.add_argument(
        "--progress",
        action="store_true",
        help="progress bars on stderr even when it is not a terminal (default: bars at a "
        "terminal, else plain lines: each step's start and end, its count at most every 10 s; "
        "--quiet wins)",
    )


def run_options(
    args,
    study_options: dict[str, Any] | Callable[[str], dict[str, Any]] | None = None,
    prefix: str = "",
):
    """``RunOptions`` from the shared run options of ``add_run_options``.

    With ``--resume DIR`` the run's selection and options come from DIR/config.json; an option
    given on the command line that contradicts them is refused. ``study_options`` keys are the
    subcommand's option destinations (``args.<key>``) so that they can be checked so; it may be
    a function of the scale when its defaults depend on it.
    """
    # the run folder (numpy): 0.17 s (see add_run_options)
    from howwhy.studies.run.folder import RunError, RunOptions, read_config

    if args.resume and args.out and args.resume != args.out:
        raise UsageError("give either --out or --resume, not both")
    folder = args.resume or args.out or Path("runs") / time.strftime(f"{prefix}%Y%m%d-%H%M%S")
    stored = None
    if args.resume:
        try:
            config = read_config(folder)
        except RunError as error:
            raise UsageError(str(error)) from None
        if config is None:
            raise UsageError(f"--resume {folder}: no config.json there, so nothing to resume")
        stored = config["options"]
    scale = args.scale or (stored or {}).get("scale") or "quick"
    if callable(study_options):
        study_options = study_options(scale)
    chosen = {
        "scale": scale,
        "seed": args.seed,
        "only": getattr(args, "only_names", None),
        "study_options": json_safe(study_options or {}),  # as config.json will hold them
    }
    if stored is not None:
        # main() records which options were given; without that record, every option counts
        explicit = getattr(args, "explicit", None)
        if explicit is None:
            explicit = {"scale", "seed", "only", *chosen["study_options"]} - {
                key for key in ("scale", "only") if getattr(args, key, None) is None
            }
        chosen = _resumed(chosen, stored, explicit, folder)
    return RunOptions(
        out=folder,
        executor=args.executor,
        workers=args.workers,
        address=args.address,
        resume=args.resume is not None,
        **chosen,
    )


def _resumed(chosen: dict, stored: dict, explicit: set[str], folder: Path) -> dict:
    """The stored options of a resumed run; options given now must agree with them."""
    stored_options = stored.get("study_options") or {}
    given = [(key, chosen[key], stored.get(key)) for key in ("scale", "seed", "only")]
    given += [
        (key, value, stored_options.get(key)) for key, value in chosen["study_options"].items()
    ]
    for key, value, before in given:
        if key in explicit and before != value:
            raise UsageError(
                f"--{key.replace('_', '-')} {value!r} contradicts the run in {folder} "
                f"({before!r}, config.json); leave it out to resume, or start a new run with --out"
            )
    return {
        "scale": stored.get("scale", chosen["scale"]),
        "seed": stored.get("seed", chosen["seed"]),
        "only": stored.get("only"),
        "study_options": stored_options,
    }


def run_study_command(
    options, studies, quiet: bool = False, progress: bool = False, command: str | None = None
) -> dict:
    """Run ``studies`` (registered Study objects) into the run folder of ``options``, as
    :func:`howwhy.studies.run.driver.run_studies` does: a time estimate first (``command``'s
    own, from ``registry.COMMAND_SECONDS``, when the command runs a study with options of its
    own), then bars on stderr at a terminal or with ``progress`` (--progress), plain lines
    otherwise, nothing with ``quiet``."""
    # the run driver (numpy, rich): 0.17 s (see add_run_options)
    from howwhy.studies.run.driver import run_studies
    from howwhy.studies.run.folder import RunError

    try:
        return run_studies(options, studies, quiet=quiet, progress=progress, command=command)
    except RunError as error:
        raise UsageError(str(error)) from None
