"""MkDocs hook: lets mkdocstrings find `howwhy.models` and its siblings by static analysis.

The distribution maps the repository's folders onto one namespace (`models/` installs as
`howwhy.models`), which griffe cannot follow; this builds `build/docs/howwhy/` as links to those
folders, the search path mkdocs.yml gives the python handler.
"""

from __future__ import annotations

from pathlib import Path

PACKAGES = ("models", "inference", "sims", "studies")


def on_config(config):
    root = Path(config.config_file_path).parent
    namespace = root / "build" / "docs" / "howwhy"
    namespace.mkdir(parents=True, exist_ok=True)
    for name in PACKAGES:
        link = namespace / name
        if not link.is_symlink():
            link.symlink_to(root / name, target_is_directory=True)
    return config
