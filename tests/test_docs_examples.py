"""Every example in the manual (docs/*.md) runs as written, as README.md's do (test_readme.py).

Python blocks run in an empty folder; a block right after a `<!-- not run: REASON -->` line is
skipped with that reason. Shell commands that return at once (`howwhy ... --help`, `--list`,
`--version`) run; every other shell command runs a study, a training or a server for minutes,
and is listed as skipped with that reason.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").glob("*.md"))
BLOCK = re.compile(
    r"(?:<!-- not run: (?P<reason>.*?) -->\n)?```(?P<lang>python|sh)\n(?P<code>.*?)```", re.S
)
QUICK_OPTIONS = ("--help", "--list", "--version")
ENV = {**os.environ, "JAX_PLATFORMS": "cpu", "MPLBACKEND": "Agg"}


def _blocks(lang):
    for page in PAGES:
        for match in BLOCK.finditer(page.read_text()):
            if match["lang"] == lang:
                yield page.name, match["code"], match["reason"]


def _commands():
    """Each shell command of the manual (continuation lines joined, comments dropped)."""
    for page, code, reason in _blocks("sh"):
        for command in re.sub(r"\\\n\s*", " ", code).splitlines():
            command = re.sub(r"\s+#.*$", "", command).strip()
            if command and not command.startswith("#"):
                yield page, command, reason


PYTHON = list(_blocks("python"))
SHELL = list(_commands())


def test_the_manual_has_examples():
    assert len(PYTHON) >= 8 and len(SHELL) >= 40


@pytest.mark.parametrize(
    "page,code,reason", PYTHON, ids=[f"{p}:{c.splitlines()[0][:40]}" for p, c, _ in PYTHON]
)
def test_python_example_runs(page, code, reason, tmp_path):
    if reason:
        pytest.skip(reason)
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=ENV, capture_output=True, text=True
    )
    assert result.returncode == 0, f"{page}: {result.stderr[-2000:]}"


@pytest.mark.parametrize("page,command,reason", SHELL, ids=[f"{p}:{c[:60]}" for p, c, _ in SHELL])
def test_shell_example_runs(page, command, reason, tmp_path):
    words = shlex.split(command)
    if reason:
        pytest.skip(reason)
    if words[0] != "howwhy" or not set(words) & set(QUICK_OPTIONS):
        pytest.skip("long shell command: runs a study, a training, a build or a server (minutes)")
    executable = shutil.which("howwhy", path=str(Path(sys.executable).parent))
    result = subprocess.run(
        [executable, *words[1:]], cwd=tmp_path, env=ENV, capture_output=True, text=True
    )
    assert result.returncode == 0, f"{page}: {command}: {result.stderr[-2000:]}"
