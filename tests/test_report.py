"""report.html: the summary of findings first, key tables shown, long tables folded."""

import json
import re
from html.parser import HTMLParser

import pytest

from howwhy.studies.run.driver import run_studies
from howwhy.studies.run.folder import RunOptions
from howwhy.studies.run.registry import Study
from howwhy.studies.run.report import KEY_ROWS, PREVIEW_ROWS, SLACK_ROWS, study_findings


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
    fig, axes = plt.subplots()
    axes.plot([0, 1], [0, 1])
    ctx.figure("line", fig, "a line")
    ctx.finding("CE4 harder than CC4", True, "CE4 8.6 vs CC4 4.5", dissertation="t(79) = 3.0")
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
    # each finding beside the dissertation's, with its verdict
    assert "CE4 harder than CC4" in head and "t(79) = 3.0" in head and "CE4 8.6 vs CC4 4.5" in head
    assert re.search(r"class='holds'>holds<", head)
    assert re.search(r"class='fails'>does not hold<", head)
    assert "1 of the dissertation's findings hold here, 1 do not, 1 not assessed" in head


def test_long_tables_fold_and_the_key_table_shows(demo_report):
    page = (demo_report / "report.html").read_text()
    tables = [t for t in tables_of(page) if t["class"].get("class") != "summary"]
    # (rows incl. header, folded?) for long, main (key), short, in manifest order
    assert [(t["rows"], t["folded"]) for t in tables] == [
        (PREVIEW_ROWS + 1, False),
        (40 - PREVIEW_ROWS + 1, True),
        (KEY_ROWS + 1, False),
        (30 - KEY_ROWS + 1, True),
        (3 + 1, False),
    ]
    assert f"rows {PREVIEW_ROWS + 1}-40 of 40" in page
    for name in ("long", "main", "short"):
        assert f"href='demo-study/{name}.csv'" in page
    assert "<img src='demo-study/line.png'" in page


def test_findings_are_read_from_the_forms_results_already_have():
    as_dict = {"findings": {"CE4 harder": {"holds": True, "detail": "8.6 vs 4.5"}}}
    assert study_findings({}, as_dict) == [
        {"claim": "CE4 harder", "holds": True, "measured": "8.6 vs 4.5", "dissertation": ""}
    ]
    lines = {
        "findings": [
            "Scale caveat: 3 iterations",
            "DQN-type agents do poorly: does not hold (mean 3.0 of 10)",
            "MAML adapts better: holds (4 vs 5); and stays worse: does not hold (TRPO 3)",
            "PPO ends low: holds (CC4 4.0)",
        ]
    }
    found = study_findings({}, lines)
    assert [(f["claim"], f["holds"]) for f in found] == [
        ("Scale caveat", None),
        ("DQN-type agents do poorly", False),
        ("MAML adapts better", False),  # one of its two verdicts fails
        ("PPO ends low", True),
    ]
    assert found[1]["measured"] == "(mean 3.0 of 10)"
    trends = study_findings({}, {"trends": {"gep_best_every_bottle": False}})
    assert trends[0]["claim"] == "gep best every bottle" and trends[0]["holds"] is False
    # a manifest's own findings win over the results' forms
    manifest = {"findings": [{"claim": "c", "holds": None, "measured": "m", "dissertation": ""}]}
    assert study_findings(manifest, as_dict)[0]["claim"] == "c"
    assert study_findings({}, {"headline": "only a headline"}) == []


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
    assert "(figure 2.8B)" in head and "class='holds'>holds<" in head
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
    assert sum(t["folded"] for t in tables_of(page)) == len(folded)
