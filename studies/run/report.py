"""report.html: every study's figures and tables with a one-line reading of each."""

from __future__ import annotations

import csv
import html
import json
from pathlib import Path

from howwhy.studies.run import atomic

MAX_TABLE_ROWS = 30

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 70em; color: #222; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: 0.2em; }
.meta, .reading { color: #555; } .synthetic { color: #b22222; font-weight: bold; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
td, th { border: 1px solid #ddd; padding: 0.2em 0.6em; text-align: right; }
th { background: #f4f4f4; } img { max-width: 100%; border: 1px solid #eee; }
figure { margin: 0 0 1.5em; }
"""


def _cell(text: str) -> str:
    """Long floats shown to 4 significant digits (the CSV keeps full precision)."""
    if "." in text or "e" in text.lower():
        try:
            return f"{float(text):.4g}"
        except ValueError:
            pass
    return text


def _table_html(path: Path) -> str:
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    header, body = rows[0], rows[1:]
    cells = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    lines = [f"<tr>{cells}</tr>"]
    for row in body[:MAX_TABLE_ROWS]:
        lines.append("<tr>" + "".join(f"<td>{html.escape(_cell(c))}</td>" for c in row) + "</tr>")
    more = len(body) - MAX_TABLE_ROWS
    tail = f"<p class='meta'>{more} more rows in {path.name}</p>" if more > 0 else ""
    return "<table>" + "".join(lines) + "</table>" + tail


def _study_html(folder: Path) -> str:
    manifest = json.loads((folder / "manifest.json").read_text())
    name = folder.name
    parts = [f"<h2 id='{name}'>{html.escape(manifest['title'])}</h2>"]
    meta = f"{manifest['chapter']} · study <code>{name}</code> · {manifest['seconds']} s"
    parts.append(f"<p class='meta'>{meta} · <a href='{name}/results.json'>results.json</a></p>")
    if manifest["synthetic"]:
        parts.append("<p class='synthetic'>Synthetic / simulated data: not human results.</p>")
    for artifact in manifest["artifacts"]:
        reading = f"<p class='reading'>{html.escape(artifact['reading'])}</p>"
        href = f"{name}/{artifact['path']}"
        if artifact["kind"] == "figure":
            parts.append(f"<figure><img src='{href}' alt='{artifact['path']}'>{reading}</figure>")
        elif artifact["kind"] == "table":
            parts.append(reading + f"<p class='meta'><a href='{href}'>{artifact['path']}</a></p>")
            if artifact["path"].endswith(".csv"):  # other files (JSON Lines logs) stay links
                parts.append(_table_html(folder / artifact["path"]))
        elif artifact["kind"] == "netcdf":
            parts.append(reading + f"<p class='meta'>posterior: <a href='{href}'>{href}</a></p>")
        else:
            parts.append(reading)
    return "\n".join(parts)


def write_report(run_folder: Path, study_names: list[str]) -> Path:
    """Write ``report.html`` over the studies of ``run_folder`` that have finished."""
    config = json.loads((run_folder / "config.json").read_text())
    options = config["options"]
    finished = [n for n in study_names if (run_folder / n / "manifest.json").exists()]
    index = "".join(f"<li><a href='#{n}'>{n}</a></li>" for n in finished)
    body = "\n".join(_study_html(run_folder / n) for n in finished)
    page = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>howwhy run report</title><style>{STYLE}</style></head>
<body><h1>howwhy run report</h1>
<p class="meta">scale {options["scale"]} · seed {options["seed"]} · started {config["started"]}
· <a href="config.json">config.json</a></p>
<ul>{index}</ul>
{body}
</body></html>
"""
    return atomic.write_text(run_folder / "report.html", page)
