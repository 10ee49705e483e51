"""README.md: every Python example runs as written (in an empty folder, as a new user would), it
stays short, its links into the manual resolve, and neither it nor the manual speaks of the
history of the work."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
EXAMPLES = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)


# words that tell of the work's past rather than of the toolkit (grep -w, case-insensitive)
HISTORY = re.compile(r"\b(issues?|sessions?|previous(ly)?|earlier|now|used to|no longer)\b", re.I)


def test_the_readme_has_one_example_per_chapter():
    assert len(EXAMPLES) >= 3


def test_the_readme_is_short():
    assert len(README.read_text().splitlines()) <= 210


def test_the_readme_links_into_the_manual():
    links = re.findall(r"\]\((docs/[^)#]*)", README.read_text())
    assert len(links) >= 10
    assert [link for link in links if not (ROOT / link).exists()] == []


@pytest.mark.parametrize(
    "page", [README, *sorted((ROOT / "docs").glob("*.md"))], ids=lambda p: p.name
)
def test_no_history_words(page):
    # names are not history: Prolific's SESSION_ID placeholder, words in inline code (a JSON
    # key such as `previous`, `systemctl enable --now`)
    text = re.sub(r"`[^`\n]*`", "", page.read_text()).replace("SESSION_ID", "")
    hits = [line for line in text.splitlines() if HISTORY.search(line)]
    assert hits == []


@pytest.mark.parametrize("code", EXAMPLES, ids=[e.splitlines()[0][:40] for e in EXAMPLES])
def test_readme_example_runs(code, tmp_path):
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "MPLBACKEND": "Agg"}
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr[-2000:]
