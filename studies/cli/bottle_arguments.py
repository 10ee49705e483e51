"""Argument types and checks shared by the `howwhy bottle` subcommands."""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path

from howwhy.studies.cli import UsageError

# Upper bounds of counts that allocate (or queue) their work up front, with the reason.
MAX_SYNTHETIC = 10_000  # each synthetic participant takes ~45 KB and ~1.5 ms (10,000: ~0.5 GB)
MAX_RUNS = 1_000
MAX_DEMONSTRATIONS = 1_000
MAX_GLOVE_SIZE = 1_024


def positive_number(text: str) -> float:
    """An argparse ``type``: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{value} is not a positive number")
    return value


positive_number.__name__ = "positive number"


def demonstration_counts(text: str) -> tuple[int, int, int]:
    """An argparse ``type``: three counts N1,N2,N3, each 1 to MAX_DEMONSTRATIONS."""
    try:
        counts = tuple(int(n) for n in text.split(","))
    except ValueError:
        counts = ()
    if len(counts) != 3 or not all(1 <= n <= MAX_DEMONSTRATIONS for n in counts):
        raise argparse.ArgumentTypeError(
            f"{text!r}: give three positive counts N1,N2,N3, each at most {MAX_DEMONSTRATIONS} "
            "(each demonstration is simulated and kept in memory)"
        )
    return counts


demonstration_counts.__name__ = "counts"


def writable_file(path: Path, what: str) -> None:
    """UsageError unless ``path`` can be written as a file (checked before any long work)."""
    if path.is_dir():
        raise UsageError(
            f"{what} {path}: a directory; give a file path such as {path / 'haptic.pt'}"
        )
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=path.parent)
    except OSError as error:
        raise UsageError(f"{what} {path}: cannot write there ({error.strerror})") from None
    os.close(handle)
    os.unlink(probe)
