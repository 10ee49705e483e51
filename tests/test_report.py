"""report.html: the summary of findings first, key tables shown, long tables folded."""

import json
import re
from html.parser import HTMLParser

import pytest

from howwhy.studies.run.driver import run_studies
from howwhy.studies.run.folder import RunOptions
from howwhy.studies.run.registry import Study
from howwhy.studies.run.report import (
    KEY_ROWS,
    MIN_SCALE,
    NOT_ASSESSED,
    PAGE_WIDTH,
    PREVIEW_ROWS,
    SLACK_ROWS,
    png_size,
    study_findings,
    verdict,
)


class Tables(HTMLParser):
    """Each <table> of a page with its row count and whether it sits inside <details>."""

    def __init__(self):
        super().__init__()
        self.tables, self._details = [], 0

    def handle_starttag(self, tag, attrs):
        if tag == "details":
            self._details += 1
        elif tag == "table":
            self.tables.append({"rows": 0, "folded": self._details > 0, "class": dict(attrs)})
        elif tag == "tr":
            self.tables[-1]["rows"] += 1

    def handle_endtag(self, tag):
        if tag == "details":
            self._details -= 1


def tables_of(page: str) -> list[dict]:
    parser = Tables()
    parser.feed(page)
    return parser.tables


def _rows(n, prefix="r"):
    return [{"name": f"{prefix}{i}", "value": i * 0.5} for i in range(n)]


def demo_study(ctx):
    """A study using every report-facing writer: three tables, a figure and findings."""
    import matplotlib.pyplot as plt

    ctx.table("long", _rows(40), "forty rows, folded after the first ones")
    ctx.table("main", _rows(30, "k"), "the key table", key=True)
    ctx.table("short", _rows(3, "s"), "three rows, shown whole")
    fig, axes = plt.subplots(figsize=(4, 3))  # short enough to lead the section
    axes.plot([0, 1], [0, 1])
    ctx.figure("line", fig, "a line")
    ctx.finding(
        "CE4 harder than CC4",
        True,
        "CE4 8.6 vs CC4 4.5",
        dissertation="t(79) = 3.0",
        test="Welch t(70) = 9.1, p = 1e-12",
    )
    ctx.finding("attempts fall over rooms", False, "CC4 4.5 -> 4.6")
    ctx.finding("DQN does poorly", None, "not assessed at quick scale")
    return {"headline": "demo headline"}


@pytest.fixture(scope="module")
def demo_report(tmp_path_factory):
    folder = tmp_path_factory.mktemp("report") / "run"
    study = Study("demo-study", "A demo study", "chapter 0", demo_study, synthetic=True)
    run_studies(RunOptions(scale="quick", seed=0, out=folder, workers=1), [study], quiet=True)
    return folder


def test_findings_are_recorded_in_the_manifest(demo_report):
    manifest = json.loads((demo_report / "demo-study" / "manifest.json").read_text())
    assert [f["holds"] for f in manifest["findings"]] == [True, False, None]
    assert manifest["findings"][0]["dissertation"] == "t(79) = 3.0"
    assert [a["key"] for a in manifest["artifacts"] if a["kind"] == "table"] == [
        False,
        True,
        False,
    ]


def test_summary_comes_first_and_links_each_study(demo_report):
    page = (demo_report / "report.html").read_text()
    summary, section = page.index("id='summary'"), page.index("id='demo-study'")
    assert summary < section
    head = page[summary:section]
    assert "href='#demo-study'" in head
    # each finding on one line: the claim, what was measured (opened: the dissertation's
    # number and the test), the test beside the verdict
    assert "<td title='CE4 harder than CC4'>CE4 harder than CC4</td>" in head
    assert (
        "<details><summary>CE4 8.6 vs CC4 4.5</summary><div class='meta'>dissertation: "
        "t(79) = 3.0</div><div class='meta'>test: Welch t(70) = 9.1, p = 1e-12</div>"
    ) in head
    assert "<td title='Welch t(70) = 9.1, p = 1e-12'>Welch t(70) = 9.1, p = 1e-12</td>" in head
    assert re.search(r"class='holds' title='holds'>holds<", head)
    assert re.search(r"class='fails' title='does not hold'>does not hold<", head)
    assert re.search(rf"class='open' title='{NOT_ASSESSED}'>not assessed<", head)
    assert "1 of the dissertation's findings hold here, 1 do not, 1 not assessed" in head
    assert "href='#demo-study'>demo-study</a> <span class='synthetic'" in head  # the † mark


def test_long_tables_fold_and_the_key_table_shows(demo_report):
    page = (demo_report / "report.html").read_text()
    tables = [t for t in tables_of(page) if t["class"].get("class") != "summary"]
    # (rows incl. header, folded?): the key table first, then the section's folded part with
    # the others in manifest order, each with its first rows shown once it is opened
    assert [(t["rows"], t["folded"]) for t in tables] == [
        (KEY_ROWS + 1, False),
        (30 - KEY_ROWS + 1, True),
        (PREVIEW_ROWS + 1, True),
        (40 - PREVIEW_ROWS + 1, True),
        (3 + 1, True),
    ]
    assert "<summary>more of this study: 2 tables</summary>" in page
    assert f"rows {PREVIEW_ROWS + 1}-40 of 40" in page
    for name in ("long", "main", "short"):
        assert f"href='demo-study/{name}.csv'" in page
    assert "<img src='demo-study/line.png'" in page


def test_findings_are_the_manifests_own():
    manifest = {"findings": [{"claim": "c", "holds": None, "measured": "m", "dissertation": ""}]}
    assert study_findings(manifest) == [
        {"claim": "c", "holds": None, "measured": "m", "dissertation": "", "test": ""}
    ]
    assert study_findings({}) == []


def test_the_verdict_rule():
    # a significance claim holds only below the level it states, with the claimed sign
    assert verdict(p=0.004, level=0.01, direction=True) is True
    assert verdict(p=0.02, level=0.01, direction=True) is False
    assert verdict(p=0.001, level=0.05, direction=False) is False
    # a claim of no difference holds when the test does not reject
    assert verdict(p=0.44, level=0.05, null=True) is True
    assert verdict(p=0.013, level=0.05, null=True) is False
    # a test that could not be computed, or a scale that cannot assess it: not assessed
    assert verdict(p=None, level=0.05, direction=True) is None
    assert verdict(assessable=False, p=1e-9, level=0.05, direction=True) is None
    # a criterion without a p-value
    assert verdict(passed=True) is True and verdict(passed=False) is False
    assert verdict(passed=None) is None


def test_the_quick_reports_rl_claims_are_not_assessed_below_paper_scale():
    """Issue 27: "PPO baseline ends at or below about 10" was marked does-not-hold at the quick
    scale, where the study itself says such claims are tested only at paper scale."""
    from howwhy.studies.openlock.rl import MATRICES, declare_findings

    class Recorder:
        def __init__(self):
            self.findings = []

        def finding(self, claim, holds, measured, dissertation="", test=""):
            self.findings.append((claim, holds, measured, test))

    rows = [
        {"algo": "ppo", "reward": "U", "schema": schema, "baseline_attempts": value,
         "baseline_attempts_sd": 1.0, "transfer_gap": "", "transfer_attempts": "",
         "incongruent_attempts": ""}
        for schema, value in (("CC4", 60.0), ("CE4", 70.0))
    ]  # fmt: skip
    for matrix, expected in ((MATRICES["quick"], None), (MATRICES["paper"], False)):
        ctx = Recorder()
        lines = declare_findings(ctx, rows, matrix)
        [(claim, holds, measured, test)] = [f for f in ctx.findings if f[0].startswith("PPO")]
        assert claim == "PPO baseline ends at or below about 10 (CC4) / 25 (CE4) attempts"
        assert holds is expected  # it fails on these numbers: not assessed at the quick scale
        assert measured.startswith("CC4 60.0 sd 1.0, CE4 70.0 sd 1.0") and "CC4 <= 15" in test
        said = NOT_ASSESSED if expected is None else "does not hold"
        assert any(line.startswith(f"{claim}: {said} (CC4 60.0") for line in lines)
        assert lines[0].startswith("Scale caveat") == (expected is None)


def test_a_claim_at_p_094_does_not_hold_and_the_bottle_trends_carry_numbers():
    """Issue 27: "explanation closer than proposal" was marked holds at p = .094; the bottle
    rows said "holds on 0 of 1 training seeds" with no numbers."""
    from howwhy.studies.bottle.robot import trend_findings, trends

    assert verdict(p=0.094, level=0.05, direction=True) is False
    episodes = {}
    for planner, bottle, successes in (
        ("symbolic", "1", 7), ("haptic", "1", 5), ("symbolic", "3", 1), ("haptic", "3", 9),
        ("gep", "1", 9), ("gep", "3", 9),
    ):  # fmt: skip
        for run in range(10):
            episodes[f"{planner}-{bottle}-{run}"] = {
                "planner": planner, "bottle": bottle, "success": run < successes,
            }  # fmt: skip
    from howwhy.studies.bottle.robot import success_rates

    rates = success_rates(episodes)
    found = {f["claim"]: f for f in trend_findings(episodes, rates, [trends(rates)])}
    ahead = found["symbolic ahead of haptic on bottle 1 (p < .05)"]
    # 7/10 vs 5/10: ahead, but not at the level: does not hold, with the counts and the test
    assert ahead["holds"] is False and "symbolic 7/10 vs haptic 5/10" in ahead["measured"]
    assert ahead["test"].startswith("Fisher's exact test, p = ")
    assert "shown on 1 of 1 training seeds" in ahead["measured"]
    assert found["haptic ahead of symbolic on bottle 3 (p < .05)"]["holds"] is True
    best = found["GEP best on every bottle"]
    assert (
        best["holds"] is True
        and "bottle 1: symbolic 0.70, haptic 0.50, gep 0.90" in (best["measured"])
    )
    # bottles 4 and 5 were not run: the unseen-bottle trend is not assessed
    assert (
        found["unseen bottles 4-5: symbolic holds, haptic drops (against bottles 1-2)"]["holds"]
        is None
    )


def test_a_finding_needs_a_boolean_verdict(tmp_path):
    def bad(ctx):
        ctx.finding("claim", "yes", "measured")
        return {}

    study = Study("bad-study", "Bad", "chapter 0", bad)
    with pytest.raises(TypeError, match="holds must be True, False or None, got 'yes'"):
        run_studies(RunOptions(scale="quick", seed=0, out=tmp_path, workers=1), [study], quiet=True)


def test_the_quick_report_of_a_real_study(quick_report):
    """grammar-induction's report: its figure 2.8 finding in the summary; each table longer
    than a preview (its key table excepted) is folded, with its CSV link."""
    page = (quick_report / "report.html").read_text()
    head = page[page.index("id='summary'") : page.index("id='grammar-induction'")]
    assert "GEP on figure 2.8&#x27;s worked example gives the figure&#x27;s table" in head
    assert "dissertation: figure 2.8B" in head and "class='holds' title='holds'>holds<" in head
    folder = quick_report / "grammar-induction"
    manifest = json.loads((folder / "manifest.json").read_text())
    csvs = [a["path"] for a in manifest["artifacts"] if a["path"].endswith(".csv")]
    lengths = {name: len((folder / name).read_text().splitlines()) - 1 for name in csvs}
    key = min(csvs, key=lengths.get)  # no table is marked key: the shortest one is
    folded = []
    for name in csvs:
        rows = lengths[name]
        limit = KEY_ROWS if name == key else PREVIEW_ROWS
        assert f"href='grammar-induction/{name}'" in page
        if rows > limit + SLACK_ROWS:
            folded.append(name)
            assert f"rows {limit + 1}-{rows} of {rows}" in page, name
    assert folded, "the quick grammar-induction run should have a table long enough to fold"
    assert page.count("<summary>rows ") == len(folded)
    # only the key table is out of the section's folded part
    assert [t["folded"] for t in tables_of(page) if not t["class"]].count(False) == 1


def figures_study(ctx):
    """Three figures: a plain one, a tall one of the dissertation's, a short one of its."""
    import matplotlib.pyplot as plt

    for name, size, reading in (
        ("plain", (4, 3), "a line"),
        ("tall", (4, 9), "Figure 2.6: too tall to lead"),
        ("short", (12, 3), "Like fig. 3.6: short"),
    ):
        fig, axes = plt.subplots(figsize=size)
        axes.plot([0, 1], [0, 1])
        ctx.figure(name, fig, reading)
    return {"headline": "three figures"}


def test_the_lead_figure_is_the_dissertations_that_fits_and_the_rest_fold(tmp_path):
    study = Study("figures-study", "Figures", "chapter 0", figures_study)
    run_studies(RunOptions(scale="quick", seed=0, out=tmp_path, workers=1), [study], quiet=True)
    page = (tmp_path / "report.html").read_text()
    section = page[page.index("id='figures-study'") :]
    shown, folded = section.split("<details class='more'>")
    assert "src='figures-study/short.png'" in shown and shown.count("<img") == 1
    assert "src='figures-study/plain.png'" in folded and "src='figures-study/tall.png'" in folded
    assert "<summary>more of this study: 2 figures</summary>" in folded
    # 1,320 px wide: shrunk to the page (92%), never below MIN_SCALE, its size given to the page
    assert png_size(tmp_path / "figures-study" / "short.png") == (1320, 330)
    least = -(-1320 * MIN_SCALE // 1)
    assert f"width='1320' height='330' style='width: {PAGE_WIDTH}px; min-width: {least:.0f}px'" in (
        shown
    )


def test_png_size_reads_the_header_and_nothing_else(tmp_path):
    text = tmp_path / "table.csv"
    text.write_text("a,b\n1,2\n")
    assert png_size(text) is None
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    assert png_size(empty) is None


def test_the_explanation_step_sheet_is_enlarged_and_fits_the_page():
    """The panels' 6-7 pt labels were unreadable two to a row at 85%: one step a row, drawn
    1.6 times its pixel size, no wider than the page."""
    import numpy as np

    from howwhy.studies.bottle.explanation_panels import step_sheet

    images = [(f"step_{k}", np.zeros((300, 720, 3), np.uint8)) for k in range(3)]
    fig = step_sheet(images, "title")
    width, height = (fig.get_size_inches() * 110).round()  # atomic.write_figure's dpi
    assert width == 1.6 * 720 <= PAGE_WIDTH
    assert height >= 3 * 1.6 * 300


def test_figure_3_5_puts_each_variant_on_its_own_row(tmp_path):
    """Five variants side by side made fig. 3.5 2,200 px wide, shown at 55%: one row each,
    baseline beside transfer, it is as wide as fig. 3.4 and shown whole."""
    from howwhy.studies.cli.main import main

    argv = ["openlock", "study", "--agents", "2", "--workers", "1", "--conditions", "CE4"]
    assert main([*argv, "--ablation", "all", "--out", str(tmp_path), "--quiet"]) == 0
    width, height = png_size(tmp_path / "openlock-transfer" / "figure_3_5.png")
    assert width <= PAGE_WIDTH < 2 * width and height > width
