"""report.html in a real browser (headless Chromium, see conftest's ``browser``): every image
loads, every link resolves, no console errors, no sideways scrolling at 1280 px; and the report
reads: findings first, one line each, figures never below about 80% of their native width,
each study's section about a screen with its detail folded, no word broken across lines."""

import json
import os
import shutil
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

from howwhy.studies.run.driver import run_studies
from howwhy.studies.run.folder import RunOptions
from howwhy.studies.run.registry import Study
from howwhy.studies.run.report import write_report

WIDTH, SCREEN = 1280, 800  # the viewport of the `page` fixture
LEAST_SHOWN = 0.8  # no figure is shown narrower than this share of its native width
SCREENS = 8  # the most screens a quick report of every study takes with its <details> closed
# HOWWHY_QUICK_RUN: a run folder of `howwhy reproduce --scale quick` (every study, minutes to
# make), whose report the page-height test re-renders; without it that test skips
QUICK_RUN = os.environ.get("HOWWHY_QUICK_RUN")

# Each word of the page's text that wraps across lines (a token longer than 40 characters
# may: no line holds it); breaks after hyphens and at <wbr> (column headers) are line breaks
# between words, not inside one.
BROKEN_WORDS = """() => {
  const broken = [];
  for (const element of document.querySelectorAll('td, p, summary, figcaption, h1, h2')) {
    const walker = document.createTreeWalker(element, NodeFilter.SHOW_TEXT);
    for (let node = walker.nextNode(); node; node = walker.nextNode()) {
      for (const match of node.data.matchAll(/[^\\s\\-]+/g)) {
        if (match[0].length > 40) continue;
        const range = document.createRange();
        range.setStart(node, match.index);
        range.setEnd(node, match.index + match[0].length);
        const lines = new Set([...range.getClientRects()].filter(r => r.width > 0)
          .map(r => Math.round(r.top)));
        if (lines.size > 1) broken.push(match[0]);
      }
    }
  }
  return broken;
}"""

# Each study section's height: from its <h2> to the next one, or to the end of the page.
SECTION_HEIGHTS = """() => {
  const headings = [...document.querySelectorAll('h2')];
  const top = element => element.getBoundingClientRect().top + window.scrollY;
  const end = document.documentElement.scrollHeight;
  return Object.fromEntries(headings.map((h, i) =>
    [h.id, (i + 1 < headings.length ? top(headings[i + 1]) : end) - top(h)]));
}"""


def _open_every_details(page):
    page.evaluate("document.querySelectorAll('details').forEach(d => { d.open = true; })")


def _check_page(page, folder: Path):
    """The checks every report must pass, folded tables open and closed."""
    broken = page.evaluate(
        "[...document.images].filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)"
    )
    assert broken == []
    assert page.evaluate("document.images.length") > 0
    links = page.evaluate("[...document.links].map(a => a.href)")
    assert links
    for href in links:
        url = urlparse(href)
        assert url.scheme == "file", f"report links outside the run folder: {href}"
        if url.fragment:
            target = unquote(url.fragment)
            assert page.evaluate("id => document.getElementById(id) !== null", target), href
        else:
            path = Path(unquote(url.path))
            assert path.is_file(), f"link to a missing file: {href}"
            assert folder in path.parents, f"link outside the run folder: {href}"
    for state in ("folded", "unfolded"):
        if state == "unfolded":
            _open_every_details(page)
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= WIDTH, f"report is {width} px wide with its tables {state}"
    assert page.console_errors == []
    assert page.failed_requests == []


def _figure_scales(page) -> dict[str, float]:
    """Each image's displayed width over its native width, every <details> open."""
    _open_every_details(page)
    return page.evaluate(
        "Object.fromEntries([...document.images].map(i => "
        "[i.getAttribute('src'), i.getBoundingClientRect().width / i.naturalWidth]))"
    )


def _check_findings_first(page):
    """The findings table sits in the first screen, each finding on one line."""
    box = page.locator("table.summary").bounding_box()
    assert box["y"] + box["height"] <= SCREEN, f"the findings end at {box['y'] + box['height']} px"
    line = page.evaluate(
        "parseFloat(getComputedStyle(document.querySelector('table.summary td')).lineHeight)"
    )
    rows = page.evaluate(
        "[...document.querySelectorAll('table.summary tr')].slice(1)"
        ".map(r => [r.innerText.slice(0, 40), r.getBoundingClientRect().height])"
    )
    assert rows
    tall = [(text, height) for text, height in rows if height > 1.6 * line]
    assert tall == [], f"findings over one line of {line} px: {tall}"


def test_quick_report_in_chromium(page, quick_report):
    page.goto((quick_report / "report.html").as_uri())
    page.wait_for_load_state("load")
    assert page.locator("#summary").is_visible()
    # the summary links each study to its section
    page.click("table.summary a[href='#grammar-induction']")
    assert page.evaluate("location.hash") == "#grammar-induction"
    _check_page(page, quick_report)


def wide_study(ctx):
    """A table with today's openlock-rl final_performance.csv header (30 columns)."""
    columns = ["algo", "reward", "schema", "seeds"]
    for phase in ("baseline", "transfer", "incongruent"):
        columns += [f"{phase}_attempts"]
        columns += [f"{phase}_attempts_{s}" for s in ("sd", "min", "max")]
        columns += [f"{phase}_solutions", f"{phase}_mean_attempts"]
    for prefix in ("", "incongruent_"):
        for name in ("transfer_gap", "mean_gap"):
            columns += [f"{prefix}{name}", f"{prefix}{name}_sd"]
    rows = [
        {c: ("ppo" if c == "algo" else 123.456789 * (i + 1)) for c in columns} for i in range(12)
    ]
    ctx.table("final_performance", rows, "a wide table", key=True)
    ctx.note("a note with a long unbroken token " + "x" * 300)
    return {"headline": "wide", "columns": len(columns)}


def test_wide_tables_scroll_inside_the_page(page, tmp_path):
    """A 30-column table scrolls in its own container: the page does not, and scrolling the
    container brings the last column fully into view. So does a 2,200 px figure, shown at 85%
    of its width rather than shrunk to the page's 55%, and its long unbroken note wraps."""
    import matplotlib.pyplot as plt

    def study_fn(ctx):
        fig, axes = plt.subplots(figsize=(20, 3))  # wider than the page
        axes.plot([0, 1], [1, 0])
        ctx.figure("wide", fig, "a figure wider than the page")
        return wide_study(ctx)

    study = Study("wide-study", "Wide", "chapter 0", study_fn)
    run_studies(RunOptions(scale="quick", seed=0, out=tmp_path, workers=1), [study], quiet=True)
    page.goto((tmp_path / "report.html").as_uri())
    page.wait_for_load_state("load")
    _check_page(page, tmp_path)
    assert "(2200 px wide: it scrolls sideways)" in page.locator("figcaption").inner_text()
    last = page.locator("#wide-study ~ .table-wrap th").last
    assert last.inner_text().replace("\u200b", "").replace("\n", "") == "incongruent_mean_gap_sd"
    last.scroll_into_view_if_needed()
    box = last.bounding_box()
    assert box["x"] >= 0 and box["x"] + box["width"] <= WIDTH
    _check_reads(page, tmp_path)


def _check_reads(page, folder: Path):
    """Figures at a readable size and no word broken, every <details> open."""
    scales = _figure_scales(page)
    assert scales, f"{folder}: no figure in the report"
    small = {src: round(scale, 3) for src, scale in scales.items() if scale < LEAST_SHOWN}
    assert small == {}, f"figures shown below {LEAST_SHOWN:.0%} of their native width: {small}"
    assert page.evaluate(BROKEN_WORDS) == []
    assert page.evaluate("document.documentElement.scrollWidth") <= WIDTH


def test_the_quick_report_reads_at_1280_px(page, quick_report):
    """grammar-induction's quick report: its finding on one line in the first screen, its
    section (6 figures, 6 tables) about a screen with the detail folded, every figure at 80%
    of its native width or more (the 1,732 px grammars scroll in their box), no broken word."""
    page.goto((quick_report / "report.html").as_uri())
    page.wait_for_load_state("load")
    _check_findings_first(page)
    sections = page.evaluate(SECTION_HEIGHTS)
    assert sections["grammar-induction"] <= 1.25 * SCREEN, sections
    assert page.locator("#grammar-induction ~ figure img").count() == 1  # the lead figure
    _check_reads(page, quick_report)


@pytest.mark.skipif(
    not QUICK_RUN,
    reason="set HOWWHY_QUICK_RUN to a `howwhy reproduce --scale quick` run folder "
    "(every study: minutes to make) to check its report's height",
)
def test_a_quick_report_of_every_study_fits_eight_screens(page, tmp_path):
    """The report of a whole quick run, re-rendered from its results: findings in the first
    screen, under ``SCREENS`` screens with every <details> closed, every figure readable."""
    folder = tmp_path / "run"
    shutil.copytree(QUICK_RUN, folder, ignore=shutil.ignore_patterns("units", "stimuli"))
    studies = json.loads((folder / "config.json").read_text())["studies"]
    write_report(folder, studies)
    page.goto((folder / "report.html").as_uri())
    page.wait_for_load_state("load")
    _check_findings_first(page)
    height = page.evaluate("document.documentElement.scrollHeight")
    assert height <= SCREENS * SCREEN, f"{height} px: {height / SCREEN:.1f} screens"
    _check_reads(page, folder)
