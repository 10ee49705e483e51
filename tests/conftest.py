"""Test settings: CPU JAX, one torch thread (small nets are 3-9x faster so on 2 cores).

The test session is an entry point: thread counts are set here, not in library code.
"""

import os
import warnings

import pytest

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("OMP_NUM_THREADS", "1")  # inherited by spawned study workers
os.environ.setdefault("MPLBACKEND", "Agg")
# numba colours its error messages through colorama, whose exit hook then writes to a stdout
# that pytest's capture has closed ("Exception ignored in atexit callback")
os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")
warnings.filterwarnings("ignore", category=FutureWarning, module="arviz")

try:
    import torch
except ImportError:  # torch is a runtime dependency; tolerate its absence only here
    torch = None
else:
    torch.set_num_threads(1)


@pytest.fixture
def howwhy(capsys):
    """`howwhy ARGV` in this process: ``howwhy(*argv) -> (exit code, stdout, stderr stripped)``."""
    from howwhy.studies.cli.main import main

    def run(*argv):
        try:
            code = main(list(argv))
        except SystemExit as stop:
            code = stop.code
        captured = capsys.readouterr()
        return code, captured.out, captured.err.strip()

    return run


@pytest.fixture(scope="session")
def browser():
    """A headless Chromium (Playwright), shared by the session; skips where none exists.

    Contract for browser tests: ask for ``page`` (a fresh page, 1280 x 800 viewport, closed
    after the test) and, after driving it, assert ``page.console_errors == []`` (console
    messages of type "error" and uncaught page errors, in order) and, where loads matter,
    ``page.failed_requests == []``. ``browser`` itself is the Playwright ``Browser``, for tests
    that need their own context. The binary is ``HOWWHY_CHROMIUM`` or ``chromium`` /
    ``chromium-browser`` on PATH, launched through ``executable_path`` (Playwright's browser
    download is never used); ``make test`` installs Debian's chromium as root, and elsewhere
    these tests skip with the reason (they fail instead when ``HOWWHY_REQUIRE_BROWSER`` is set,
    as CI sets it). Example::

        def test_page_loads(page):
            page.goto("http://127.0.0.1:8000/")
            assert page.title() == "Study"
            assert page.console_errors == []
            assert page.evaluate("document.documentElement.scrollWidth") <= 1280
    """
    from browser import find_chromium, launch_args  # tests/browser.py

    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]')"
    )
    path, reason = find_chromium()
    if path is None:
        if os.environ.get("HOWWHY_REQUIRE_BROWSER"):  # set by .ci/run: CI must not skip these
            pytest.fail(f"HOWWHY_REQUIRE_BROWSER is set but {reason}")
        pytest.skip(reason)
    with sync_api.sync_playwright() as playwright:
        chromium = playwright.chromium.launch(
            executable_path=path, headless=True, args=launch_args()
        )
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture
def page(browser):
    """A new page at 1280 x 800 recording ``console_errors`` and ``failed_requests`` (lists)."""
    from browser import VIEWPORT, record_errors

    context = browser.new_context(viewport=VIEWPORT)
    try:
        yield record_errors(context.new_page())
    finally:
        context.close()


@pytest.fixture(scope="session")
def quick_report(tmp_path_factory):
    """A real run folder with report.html: `howwhy reproduce --only grammar-induction` at quick
    scale (the fastest study with figures, folded tables, a NetCDF and an attached file;
    ~20-30 s on 2 cores), run once per session. Returns the run folder's Path."""
    from howwhy.studies.cli.main import main

    folder = tmp_path_factory.mktemp("quick-report") / "run"
    argv = ["reproduce", "--only", "grammar-induction", "--out", str(folder), "--quiet"]
    code = main([*argv, "--workers", "1"])
    assert code in (0, None), f"howwhy {' '.join(argv)} exited {code}"
    return folder
