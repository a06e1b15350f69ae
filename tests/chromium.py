"""Debian's chromium for the browser tests: where it is, how to launch it headless, and the
mark that skips a test without it (under CI=true a missing browser is a failure instead:
scripts/setup installs it)."""

from __future__ import annotations

import os
import shutil

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None and os.environ.get("CI") == "true":
    raise RuntimeError("CI=true but chromium is missing; scripts/setup should install it.")
# Headless, with WebGL in software (SwiftShader): no GPU on a CI machine.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--use-angle=swiftshader", "--disable-background-networking"]
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="Debian's chromium is not installed (apt-get install chromium); "
    ".ci/run installs it")


def LaunchChromium(playwright):
    """A headless chromium from a ``sync_playwright()`` context."""
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)


# ms: the deadline of every page action (click, screenshot, wait) that names none. Playwright's
# own 30 s is too short on a loaded 2-core machine that renders WebGL in software: a screenshot
# of the 50 MB standalone scene or a click while a study runs beside it took longer.
PAGE_TIMEOUT_MS = 120_000


def NewPage(browser, **options):
    """``browser.new_page(**options)`` with every action's deadline at ``PAGE_TIMEOUT_MS``."""
    page = browser.new_page(**options)
    page.set_default_timeout(PAGE_TIMEOUT_MS)
    return page
