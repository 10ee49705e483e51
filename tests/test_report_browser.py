"""report.html in a real browser (headless Chromium, see conftest's ``browser``): every image
loads, every link resolves, no console errors, no sideways scrolling at 1280 px."""

from pathlib import Path
from urllib.parse import unquote, urlparse

from howwhy.studies.run.driver import run_studies
from howwhy.studies.run.folder import RunOptions
from howwhy.studies.run.registry import Study

WIDTH = 1280  # the viewport of the `page` fixture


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
    container brings the last column fully into view."""
    import matplotlib.pyplot as plt

    def study_fn(ctx):
        fig, axes = plt.subplots(figsize=(20, 3))  # wider than the page: scaled to fit
        axes.plot([0, 1], [1, 0])
        ctx.figure("wide", fig, "a figure wider than the page")
        return wide_study(ctx)

    study = Study("wide-study", "Wide", "chapter 0", study_fn)
    run_studies(RunOptions(scale="quick", seed=0, out=tmp_path, workers=1), [study], quiet=True)
    page.goto((tmp_path / "report.html").as_uri())
    page.wait_for_load_state("load")
    _check_page(page, tmp_path)
    last = page.locator("#wide-study ~ .table-wrap th").last
    assert last.inner_text().replace("\u200b", "").replace("\n", "") == "incongruent_mean_gap_sd"
    last.scroll_into_view_if_needed()
    box = last.bounding_box()
    assert box["x"] >= 0 and box["x"] + box["width"] <= WIDTH
