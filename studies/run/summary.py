"""What a run folder holds, as the `--json` summary of the commands that write one.

Paths are as the run's ``--out`` names them (absolute when it was); each study lists its
results, manifest and the files of its manifest (tables, figures, NetCDF posteriors), so a
script can find every output without knowing the folder's layout.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def run_summary(folder: Path, results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The summary of run folder ``folder`` after its studies returned ``results`` (the
    {study name: results.json payload} of ``driver.run_studies``)."""
    folder = Path(folder)
    studies = {}
    for name, payload in results.items():
        study = folder / name
        manifest = json.loads((study / "manifest.json").read_text())
        studies[name] = {
            "folder": str(study),
            "results": str(study / "results.json"),
            "manifest": str(study / "manifest.json"),
            "headline": payload.get("headline"),
            "files": [str(study / a["path"]) for a in manifest["artifacts"] if a["path"]],
        }
    return {
        "run_folder": str(folder),
        "config": str(folder / "config.json"),
        "report": str(folder / "report.html"),
        "studies": studies,
    }
