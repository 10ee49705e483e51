"""Chromium for the browser tests: where to find it, how to launch it, what a page records.

Playwright's own browser download is not used (it needs the network and pins a build): the
tests drive a system Chromium through ``executable_path``. ``make test`` installs Debian's
``chromium`` first when it is missing and the user is root (the Makefile's ``browser`` target);
elsewhere the browser tests skip and say why. ``HOWWHY_CHROMIUM`` names another binary.
"""

import os
import shutil

VIEWPORT = {"width": 1280, "height": 800}
CANDIDATES = ("chromium", "chromium-browser")


def find_chromium():
    """``(path, None)`` for the Chromium to use, or ``(None, reason)`` when there is none.

    ``HOWWHY_CHROMIUM`` wins when set; a value that is not an executable file is reported as
    such rather than silently replaced by the one on PATH.
    """
    named = os.environ.get("HOWWHY_CHROMIUM")
    if named:
        path = shutil.which(named)
        if path is None:
            return None, f"HOWWHY_CHROMIUM={named!r} is not an executable file"
        return path, None
    for name in CANDIDATES:
        path = shutil.which(name)
        if path is not None:
            return path, None
    return None, (
        "no Chromium found (neither `chromium` nor `chromium-browser` is on PATH and "
        "HOWWHY_CHROMIUM is unset); `make test` installs Debian's chromium when run as root"
    )


def launch_args():
    """Command-line switches for a headless Chromium in a container or CI machine."""
    args = [
        # /dev/shm is 64 MB in most containers; Chromium's renderer crashes when it fills
        "--disable-dev-shm-usage",
        "--disable-gpu",
    ]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        # Chromium refuses to start its sandbox as root (CI runs `make test` as root)
        args.append("--no-sandbox")
    return args


def record_errors(page):
    """Attach ``page.console_errors`` and ``page.failed_requests`` lists, filled as it runs.

    ``console_errors`` holds the text of each console message of type "error" (a resource that
    fails to load logs one) and of each uncaught page error, prefixed "pageerror: ";
    ``failed_requests`` holds "URL (reason)" for each request that failed at the network level.
    """
    page.console_errors = []
    page.failed_requests = []
    page.on(
        "console",
        lambda message: (
            page.console_errors.append(message.text) if message.type == "error" else None
        ),
    )
    page.on("pageerror", lambda error: page.console_errors.append(f"pageerror: {error}"))
    page.on(
        "requestfailed",
        lambda request: page.failed_requests.append(f"{request.url} ({request.failure})"),
    )
    return page
