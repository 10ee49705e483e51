"""Atomic file writes (text, JSON, CSV, anything with a writer): on disk whole or not at all.

The project's one home for writing files: only studies write files (models and inference return
tables and figures), so the helper lives with the run machinery and every study, subcommand and
report uses it.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any


def write_atomically(path: Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it onto ``path``.

    The rename is atomic on POSIX, so a reader (or a resumed run) never sees a half-written file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        write(tmp)
        # mkstemp makes the file 0600; give it the mode an ordinary file gets under the umask
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: Path, text: str) -> Path:
    return write_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def json_safe(value: Any, non_finite: Callable[[float], Any] = lambda x: None) -> Any:
    """``value`` as plain JSON data: numpy / jax values and paths as Python ones, and the floats
    NaN and +-infinity, which RFC 8259 JSON cannot hold, as ``non_finite(x)`` (None: null)."""
    if isinstance(value, dict):
        return {key: json_safe(item, non_finite) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(item, non_finite) for item in value]
    if isinstance(value, float):
        return value if math.isfinite(value) else non_finite(value)
    if isinstance(value, bool | int | str) or value is None:
        return value
    return json_safe(to_builtin(value), non_finite)


def json_text(obj: Any, indent: int | None = 2) -> str:
    """Valid JSON (``json_safe``, then ``allow_nan=False``): the one way the project writes or
    prints JSON, so a reader never meets ``NaN`` or ``Infinity``."""
    return json.dumps(json_safe(obj), indent=indent, allow_nan=False)


def write_json(path: Path, obj: Any) -> Path:
    return write_text(path, json_text(obj) + "\n")


def csv_text(rows: Iterable[Mapping[str, Any]], fieldnames: Sequence[str] | None = None) -> str:
    """Rows (dicts) as CSV text with a header row and ``\\n`` line endings.

    ``fieldnames`` defaults to the first row's keys; with no rows it gives the header alone.
    """
    rows = list(rows)
    if fieldnames is None:
        if not rows:
            raise ValueError("csv_text: no rows and no fieldnames, so no header to write")
        fieldnames = list(rows[0])
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(fieldnames), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def write_csv(
    path: Path, rows: Iterable[Mapping[str, Any]], fieldnames: Sequence[str] | None = None
) -> Path:
    return write_text(path, csv_text(rows, fieldnames))


def write_frame(path: Path, frame, index_label: str = "parameter") -> Path:
    """A pandas DataFrame (an arviz summary, say) as CSV with its index as the first column."""
    return write_atomically(path, lambda tmp: frame.to_csv(tmp, index_label=index_label))


def write_figure(path: Path, fig, dpi: int = 110) -> Path:
    """Save a matplotlib figure as PNG (the caller closes it)."""
    return write_atomically(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi))


def to_builtin(value: Any) -> Any:
    """JSON fallback for numpy / jax scalars and arrays."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} to JSON: {value!r}")
