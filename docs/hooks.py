"""MkDocs hook: lets mkdocstrings find `howwhy.models` and its siblings by static analysis.

The distribution maps the repository's folders onto one namespace (`models/` installs as
`howwhy.models`), which griffe cannot follow; this builds `build/docs/howwhy/` as links to those
folders, the search path mkdocs.yml gives the python handler.
"""

from __future__ import annotations

from pathlib import Path

PACKAGES = ("models", "inference", "sims", "studies")


def link_packages(root: Path) -> None:
    """Make ``build/docs/howwhy/<package>`` links to the repository's package folders."""
    namespace = root / "build" / "docs" / "howwhy"
    namespace.mkdir(parents=True, exist_ok=True)
    for name in PACKAGES:
        link = namespace / name
        if not link.is_symlink():
            link.symlink_to(root / name, target_is_directory=True)


def on_startup(command, dirty):
    # before any plugin's on_config: mkdocstrings reads its search path there, and a path that
    # does not exist yet (a fresh clone) is dropped
    link_packages(Path(__file__).resolve().parent.parent)
