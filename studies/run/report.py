"""report.html: one screen of findings first, then each study's section, its detail folded.

The findings table has one line per finding a study checked against the dissertation: the
study, its claim, what this run measured (click it for the whole text, the dissertation's
number and the test), the test, and the verdict. Every study declares its findings with
``StudyContext.finding`` (manifest.json "findings") and decides each verdict with `verdict`,
the one rule for all of them: a finding *holds* only when its test passes at the level the
finding states and the run's scale can assess it. A study without findings shows its headline,
"not compared".

A study's section shows its headline, its lead figure (the first that reproduces one of the
dissertation's, else its first, none taller than ``TALL_FIGURE``) and the first rows of its
key table (``ctx.table(..., key=True)``, else its shortest); every other figure, table, note
and file is folded into one ``<details>``. Every table shows its first rows, folds the rest
and links its CSV. A figure is never shown below ``MIN_SCALE`` of its native width: one wider
than the page scrolls sideways in its own box, as wide tables do, so the page itself never
scrolls sideways at 1280 px; words wrap only between words (a token longer than a line
excepted).
"""

from __future__ import annotations

import csv
import html
import json
import math
import re
import struct
from pathlib import Path
from typing import Any

from howwhy.studies.run import atomic

PREVIEW_ROWS = 3  # rows of a table shown above its <details>
KEY_ROWS = 3  # rows of a study's key table shown before the rest is folded
MAX_TABLE_ROWS = 200  # rows put in the page at all; the CSV has the rest
SLACK_ROWS = 2  # a table this many rows over its limit is shown whole rather than folded
WIDE_COLUMNS = 14  # more columns than fit 1280 px: the page says the table scrolls sideways
PAGE_WIDTH = 1216  # px of the page's column at 1280 px (STYLE's 76em of 16 px)
MIN_SCALE = 0.85  # no figure is shown narrower than this share of its native width
LEAD_FIGURE_HEIGHT = 400  # px: a taller lead figure is shrunk towards it, down to MIN_SCALE
TALL_FIGURE = 450  # px: a lead figure still taller than this is folded with the rest
# a figure's reading that names one of the dissertation's ("Figure 2.6", "fig. 3.4a,c")
DISSERTATION_FIGURE = re.compile(r"\bfig(?:ure|\.)\s*\d+\.\d+", re.IGNORECASE)

STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 76em;
  padding: 0 1em; color: #222; overflow-wrap: break-word; line-height: 1.3; }
h1 { margin: 0 0 0.1em; font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc;
  padding-bottom: 0.1em; margin: 1.2em 0 0.3em; font-size: 1.3em; }
p { margin: 0.4em 0; }
.meta, .reading { color: #555; } .synthetic { color: #b22222; font-weight: bold; }
.table-wrap { max-width: 100%; overflow-x: auto; margin: 0.3em 0 0.6em; }
table { border-collapse: collapse; font-size: 0.85em; }
td, th { border: 1px solid #ddd; padding: 0.15em 0.5em; vertical-align: top; }
th { background: #f4f4f4; }
/* a wide table scrolls in its container with its first column kept in view */
.table-wrap td:first-child, .table-wrap th:first-child { position: sticky; left: 0;
  background: #fff; } .table-wrap th:first-child { background: #f4f4f4; }
td.num { text-align: right; white-space: nowrap; }
details { margin: 0 0 0.6em; } summary { cursor: pointer; color: #345; }
details.more { border-left: 3px solid #dde; padding-left: 0.8em; }
details.more > summary { font-weight: 600; }
figure { margin: 0.4em 0 0.8em; overflow-x: auto; }
figure img { display: block; max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 0.9em; }
/* the findings: one line each, the whole text a click away */
table.summary { font-size: 0.85em; width: 100%; table-layout: fixed; }
table.summary td:first-child, table.summary th:first-child { position: static; }
table.summary td { white-space: nowrap; overflow: hidden; text-overflow: ellipsis;
  padding: 0.1em 0.5em; }
table.summary td.study { vertical-align: top; }
table.summary details { margin: 0; }
table.summary summary { overflow: hidden; text-overflow: ellipsis; color: inherit; }
table.summary details[open], table.summary details[open] summary { white-space: normal; }
table.summary tr:has(details[open]) td { white-space: normal; }
details.headline > summary { font-weight: bold; color: inherit; display: -webkit-box;
  -webkit-box-orient: vertical; -webkit-line-clamp: 2; overflow: hidden; }
details.headline[open] > summary { display: block; }
.holds { color: #1a7f37; font-weight: bold; }
.fails { color: #b22222; font-weight: bold; }
.open { color: #777; }
"""

NOT_ASSESSED = "not assessed at this scale"
SYNTHETIC = "synthetic or simulated data, not human results"
HELD_TEXT = {
    True: ("holds", "holds"),
    False: ("does not hold", "fails"),
    None: (NOT_ASSESSED, "open"),
}


def verdict(
    *,
    assessable: bool = True,
    p: float | None = None,
    level: float | None = None,
    direction: bool | None = None,
    null: bool = False,
    passed: bool | None = None,
) -> bool | None:
    """Decide whether a finding holds here: the one rule every study's verdicts go through.

    Parameters
    ----------
    assessable : bool
        Whether the run's scale can test the finding at all (the study says: RL claims
        below the dissertation's attempts per room, a claim of no difference below its number
        of agents). If not: None, whatever the numbers.
    p : float, optional
        A significance claim's two-sided p-value. A test that could not be computed (p None,
        e.g. no spread at all) is not assessed.
    level : float, optional
        The level the finding states (0.01 for "p < .01", the conventional 0.05 where it
        states none).
    direction : bool, optional
        Whether the effect has the claimed sign: a significance claim holds when p < level
        and it has.
    null : bool
        The claim is of no significant difference: it holds when p >= level.
    passed : bool, optional
        A criterion without a p-value (a threshold, an exact match).

    Returns
    -------
    bool or None
        True (holds), False (does not) or None (not assessed).
    """
    if not assessable:
        return None
    if level is not None:
        if p is None or not 0 <= p <= 1:
            return None
        if null:
            return bool(p >= level)
        return bool(direction) and bool(p < level)
    return None if passed is None else bool(passed)


def read_table(path: Path) -> tuple[list[str], list[list[str]]]:
    """Read a CSV's header and rows.

    Parameters
    ----------
    path : pathlib.Path
        The CSV file.

    Returns
    -------
    header : list of str
        The column names.
    rows : list of list of str
        The rows.

    Raises
    ------
    ValueError
        Naming the file, when it has no header.
    """
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    if not rows:
        raise ValueError(f"{path}: empty CSV, no header row")
    return rows[0], rows[1:]


def _cell(text: str) -> str:
    """Show a long float to 4 significant digits (the CSV keeps full precision)."""
    if "." in text or "e" in text.lower():
        try:
            return f"{float(text):.4g}"
        except ValueError:
            pass
    return text


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return text == ""
    return True


def _header(text: str) -> str:
    """Let a column name wrap after its underscores (``baseline_<wbr>attempts``)."""
    return html.escape(text).replace("_", "_<wbr>")


def _rows_html(header: list[str], rows: list[list[str]]) -> str:
    cells = "".join(f"<th>{_header(h)}</th>" for h in header)
    lines = [f"<tr>{cells}</tr>"]
    for row in rows:
        tds = "".join(
            (
                f"<td class='num'>{html.escape(_cell(c))}</td>"
                if _is_number(c)
                else f"<td>{html.escape(c)}</td>"
            )
            for c in row
        )
        lines.append(f"<tr>{tds}</tr>")
    return "<div class='table-wrap'><table>" + "".join(lines) + "</table></div>"


def table_html(path: Path, key: bool = False, caption: str = "") -> str:
    """Render a CSV as HTML, ``KEY_ROWS`` or ``PREVIEW_ROWS`` rows shown, the rest folded.

    The rest goes into ``<details>`` (up to ``MAX_TABLE_ROWS`` rows in the page; the CSV has
    them all).

    Parameters
    ----------
    path : pathlib.Path
        The CSV file.
    key : bool
        The study's key table (``KEY_ROWS`` shown).
    caption : str
        HTML that goes above it, with a note when the table scrolls sideways.

    Returns
    -------
    str
        The HTML.

    Raises
    ------
    ValueError
        When the CSV has no header.
    """
    header, body = read_table(path)
    if len(header) > WIDE_COLUMNS:
        caption += f" <span class='meta'>({len(header)} columns: it scrolls sideways)</span>"
    hint = f"<p class='reading'>{caption.strip()}</p>" if caption.strip() else ""
    shown = KEY_ROWS if key else PREVIEW_ROWS
    if len(body) <= shown + SLACK_ROWS:
        return hint + _rows_html(header, body)
    rest = body[shown:MAX_TABLE_ROWS]
    last = shown + len(rest)
    beyond = (
        f" ({len(body) - last} more in <a href='{html.escape(path.parent.name)}/"
        f"{html.escape(path.name)}'>{html.escape(path.name)}</a>)"
        if len(body) > last
        else ""
    )
    return (
        hint
        + _rows_html(header, body[:shown])
        + f"<details><summary>rows {shown + 1}-{last} of {len(body)}</summary>"
        + _rows_html(header, rest)
        + (f"<p class='meta'>{beyond.strip()}</p>" if beyond else "")
        + "</details>"
    )


def study_findings(manifest: dict[str, Any]) -> list[dict[str, Any]]:
    """List the study's findings as ``{claim, holds, measured, dissertation, test}`` rows.

    Parameters
    ----------
    manifest : dict
        The study's manifest.json.

    Returns
    -------
    list of dict
        One row per finding (empty strings where a key is missing).
    """
    return [
        {
            "claim": f["claim"],
            "holds": f.get("holds"),
            "measured": f.get("measured", ""),
            "dissertation": f.get("dissertation", ""),
            "test": f.get("test", ""),
        }
        for f in manifest.get("findings") or ()
    ]


def _held_html(holds: bool | None) -> str:
    """Render the verdict, "not assessed at this scale" shortened to fit the findings' column."""
    text, css = HELD_TEXT[holds if holds in (True, False) else None]
    short = text.removesuffix(" at this scale")
    return f"<span class='{css}' title='{text}'>{short}</span>"


def _measured_html(finding: dict[str, Any]) -> str:
    """Render what the run measured on one line.

    Opened, it shows the whole of it, the dissertation's number and the test.
    """
    more = "".join(
        f"<div class='meta'>{label}: {html.escape(finding[key])}</div>"
        for label, key in (("dissertation", "dissertation"), ("test", "test"))
        if finding[key]
    )
    return f"<details><summary>{html.escape(finding['measured'])}</summary>{more}</details>"


def summary_html(studies: list[dict[str, Any]]) -> str:
    """Render the findings table: per study, each finding on one line, held or not.

    Parameters
    ----------
    studies : list of dict
        Per study: ``name``, ``synthetic``, ``findings`` (``study_findings``) and
        ``headline``.

    Returns
    -------
    str
        The HTML, with its heading and the count of verdicts.
    """
    lines = [
        "<tr><th>study</th><th>the dissertation's finding</th><th>this run (click for more)</th>"
        "<th>test</th><th>verdict</th></tr>"
    ]
    tally = {True: 0, False: 0, None: 0}
    for entry in studies:
        name = html.escape(entry["name"])
        label = f"<a href='#{name}'>{name}</a>"
        if entry["synthetic"]:
            label += f" <span class='synthetic' title='{SYNTHETIC}'>†</span>"
        findings = entry["findings"]
        if not findings:
            headline = html.escape(entry["headline"] or "(no headline)")
            lines.append(
                f"<tr><td class='study'>{label}</td><td class='open'>not compared</td>"
                f"<td><details><summary>{headline}</summary></details></td><td></td>"
                "<td class='open'>—</td></tr>"
            )
            continue
        for index, finding in enumerate(findings):
            first = (
                f"<td class='study' rowspan='{len(findings)}'>{label}</td>" if index == 0 else ""
            )
            claim, test = html.escape(finding["claim"]), html.escape(finding["test"])
            tally[finding["holds"] if finding["holds"] in (True, False) else None] += 1
            lines.append(
                f"<tr>{first}<td title='{claim}'>{claim}</td><td>{_measured_html(finding)}</td>"
                f"<td title='{test}'>{test}</td><td>{_held_html(finding['holds'])}</td></tr>"
            )
    counts = (
        f"{tally[True]} of the dissertation's findings hold here, {tally[False]} do not, "
        f"{tally[None]} not assessed at this scale"
    )
    return (
        f"<h2 id='summary'>Findings</h2><p class='meta'>{counts}; † {SYNTHETIC}</p>"
        "<div class='table-wrap'><table class='summary'><colgroup><col style='width: 13em'>"
        "<col style='width: 28%'><col><col style='width: 15%'><col style='width: 9.5em'>"
        "</colgroup>" + "".join(lines) + "</table></div>"
    )


def _key_table(folder: Path, artifacts: list[dict[str, Any]]) -> str | None:
    """Find the study's key table: the one marked ``key``, else its shortest CSV table.

    The first of the shortest: a study's summary table is short, its raw dumps are long.
    """
    tables = [a["path"] for a in artifacts if a["kind"] == "table" and a["path"].endswith(".csv")]
    marked = [a["path"] for a in artifacts if a["kind"] == "table" and a.get("key")]
    if marked or not tables:
        return marked[0] if marked else None
    lengths = {}
    for path in tables:
        with (folder / path).open(newline="") as handle:
            lengths[path] = sum(1 for _ in csv.reader(handle))
    return min(tables, key=lambda path: lengths[path])  # min keeps the first of equals


def png_size(path: Path) -> tuple[int, int] | None:
    """Read a PNG's ``(width, height)`` in pixels from its header.

    Parameters
    ----------
    path : pathlib.Path
        The file.

    Returns
    -------
    tuple of (int, int) or None
        The size; None for any other kind of file.
    """
    with path.open("rb") as handle:
        head = handle.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", head[16:24])


def _scale(size: tuple[int, int], height: float | None = None) -> float:
    """Return the share of its native width a figure of ``size`` is shown at in a 1280 px page.

    No wider than the page, no taller than ``height`` if given, never below ``MIN_SCALE``.
    """
    width, native_height = size
    fits = min(1.0, PAGE_WIDTH / width, height / native_height if height else 1.0)
    return max(MIN_SCALE, fits)


def _lead_figure(folder: Path, artifacts: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Pick the figure a study's section shows unfolded.

    Its first that reproduces one of the dissertation's figures, else its first, leaving out
    any taller than ``TALL_FIGURE`` as shown.
    """
    figures = [a for a in artifacts if a["kind"] == "figure"]
    ranked = [a for a in figures if DISSERTATION_FIGURE.search(a["reading"])] + figures
    for artifact in ranked:
        size = png_size(folder / artifact["path"])
        if size is None or size[1] * _scale(size, LEAD_FIGURE_HEIGHT) <= TALL_FIGURE:
            return artifact
    return None


def _figure_html(folder: Path, artifact: dict[str, Any], lead: bool = False) -> str:
    """Render a figure at its native size, shrunk to the page's width.

    A lead figure is also shrunk towards ``LEAD_FIGURE_HEIGHT``, but none below
    ``MIN_SCALE``: wider ones scroll sideways in their own box.
    """
    href = f"{folder.name}/{artifact['path']}"
    size = png_size(folder / artifact["path"])
    dimensions, hint = "", ""
    if size:
        least = math.ceil(size[0] * MIN_SCALE)
        width = f"width: {size[0] * _scale(size, LEAD_FIGURE_HEIGHT):.0f}px; " if lead else ""
        dimensions = f" width='{size[0]}' height='{size[1]}' style='{width}min-width: {least}px'"
        if least > PAGE_WIDTH:
            hint = f" <span class='meta'>({size[0]} px wide: it scrolls sideways)</span>"
    return (
        f"<figure><a href='{href}'><img src='{href}' alt='{html.escape(artifact['path'])}'"
        f"{dimensions}></a><figcaption class='reading'>{html.escape(artifact['reading'])}"
        f"{hint}</figcaption></figure>"
    )


def _artifact_html(
    folder: Path, artifact: dict[str, Any], key: str | None, lead: bool = False
) -> str:
    href = f"{folder.name}/{artifact['path']}"
    reading = html.escape(artifact["reading"])
    link = f"<a href='{href}'>{html.escape(artifact['path'])}</a>"
    if artifact["kind"] == "figure":
        return _figure_html(folder, artifact, lead)
    if artifact["kind"] == "table":
        if artifact["path"].endswith(".csv"):  # other files (JSON Lines logs) stay links
            return table_html(
                folder / artifact["path"], artifact["path"] == key, f"{reading} · {link}"
            )
        return f"<p class='reading'>{reading} · {link}</p>"
    if artifact["kind"] == "netcdf":
        return f"<p class='reading'>{reading} · posterior: {link}</p>"
    if artifact["path"]:  # any other file a study attached (a grammar, a log)
        return f"<p class='reading'>{reading} · {link}</p>"
    return f"<p class='reading'>{reading}</p>"  # a note


def _counted(artifacts: list[dict[str, Any]]) -> str:
    """Count the folded part of a section: "3 figures, 5 tables, 2 notes, 1 file"."""
    kinds = {"figure": 0, "table": 0, "note": 0, "file": 0}
    for artifact in artifacts:
        kind = artifact["kind"] if artifact["kind"] in ("figure", "table") else "file"
        kinds["note" if not artifact["path"] else kind] += 1
    return ", ".join(f"{n} {kind}{'s' if n > 1 else ''}" for kind, n in kinds.items() if n)


def _study_html(folder: Path, manifest: dict[str, Any], results: dict[str, Any]) -> str:
    name = folder.name
    parts = [f"<h2 id='{html.escape(name)}'>{html.escape(manifest['title'])}</h2>"]
    meta = f"{manifest['chapter']} · study <code>{name}</code> · {manifest['seconds']} s"
    synthetic = f" · <span class='synthetic'>{SYNTHETIC}</span>" if manifest["synthetic"] else ""
    parts.append(
        f"<p class='meta'>{meta} · <a href='{name}/results.json'>results.json</a>"
        f" · <a href='#summary'>findings</a>{synthetic}</p>"
    )
    if results.get("headline"):  # two lines of it, the rest a click away
        headline = html.escape(str(results["headline"]))
        parts.append(f"<details class='headline'><summary>{headline}</summary></details>")
    artifacts = manifest["artifacts"]
    key = _key_table(folder, artifacts)
    lead = _lead_figure(folder, artifacts)
    shown = [a for a in (lead, next((a for a in artifacts if a["path"] == key), None)) if a]
    parts += [_artifact_html(folder, a, key, lead=a is lead) for a in shown]
    rest = [a for a in artifacts if not any(a is s for s in shown)]
    if rest:
        parts.append(
            f"<details class='more'><summary>more of this study: {_counted(rest)}</summary>"
            + "\n".join(_artifact_html(folder, a, key) for a in rest)
            + "</details>"
        )
    return "\n".join(parts)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return {}


def write_report(run_folder: Path, study_names: list[str]) -> Path:
    """Write ``report.html`` over the studies of ``run_folder`` that have finished.

    Parameters
    ----------
    run_folder : pathlib.Path
        The run folder (its config.json and study folders).
    study_names : list of str
        The studies, in the report's order; those without a manifest.json are left out.

    Returns
    -------
    pathlib.Path
        The report.
    """
    config = json.loads((run_folder / "config.json").read_text())
    options = config["options"]
    finished = [n for n in study_names if (run_folder / n / "manifest.json").exists()]
    entries, sections = [], []
    for name in finished:
        folder = run_folder / name
        manifest = json.loads((folder / "manifest.json").read_text())
        results = _read_json(folder / "results.json")
        entries.append(
            {
                "name": name,
                "synthetic": manifest["synthetic"],
                "headline": results.get("headline"),
                "findings": study_findings(manifest),
            }
        )
        sections.append(_study_html(folder, manifest, results))
    summary = summary_html(entries) if entries else "<p>No study has finished yet.</p>"
    body = "\n".join(sections)
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>howwhy run report</title><style>{STYLE}</style></head>
<body><h1>howwhy run report</h1>
<p class="meta">scale {options["scale"]} · seed {options["seed"]} · started {config["started"]}
· <a href="config.json">config.json</a></p>
{summary}
{body}
</body></html>
"""
    return atomic.write_text(run_folder / "report.html", page)
