"""A run's 3-D view in a real browser: Debian's headless Chromium, driven by Playwright,
loads the page from disk, draws it (plotly's SVG and WebGL canvas) and plays its frames
with no console error and no request leaving the file.

Skipped where Chromium or Playwright's client is missing; nothing here downloads a browser.
"""

import shutil
from pathlib import Path

import pytest

import itsense_cosim as it
from itsense_cosim.view import write_view

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
# plotly.js and a software-rendered WebGL scene take tens of seconds to start on a busy
# two-core machine: the waits are for events, this only bounds a hung browser.
PATIENCE_MS = 300_000

BROWSER = str(CHROMIUM) if CHROMIUM.exists() else shutil.which("chromium")

pytestmark = pytest.mark.skipif(BROWSER is None, reason="no Chromium browser installed "
                                "(Debian package chromium)")
sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright's Python client is "
                               "not installed (pip install playwright)")


@pytest.fixture(scope="module")
def page_path(tmp_path_factory):
    result = it.simulate("cylinder_38mm", duration=0.6, progress=False)
    return write_view(result, tmp_path_factory.mktemp("view") / "view.html", fps=10.0)


def test_page_loads_draws_and_plays_offline(page_path, tmp_path):
    errors, requests = [], []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch_persistent_context(
            str(tmp_path / "profile"), executable_path=BROWSER, args=ARGS, headless=True,
            viewport={"width": 800, "height": 600})
        try:
            page = browser.new_page()
            page.set_default_timeout(PATIENCE_MS)
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(page_path.as_uri(), wait_until="commit")
            page.wait_for_selector("body[data-view=ready]")
            drawn = page.evaluate("""() => [document.querySelectorAll('svg.main-svg').length,
                document.querySelectorAll('canvas').length,
                document.getElementById('plot')._transitionData._frames.length]""")
            page.evaluate("""() => { window.played = [];
                document.getElementById('plot').on('plotly_animatingframe',
                                                    e => played.push(e.name)); }""")
            page.click("text=Play")
            page.wait_for_function("() => played.length >= 3")
            played = page.evaluate("() => played")
        finally:
            browser.close()
    assert drawn[0] > 0 and drawn[1] > 0, f"svg and canvas elements: {drawn[:2]}"
    assert drawn[2] == 7  # 0.6 s at 10 frames/s: t = 0, 0.1, ..., 0.5 and the end
    assert played[:3] == ["0", "1", "2"]  # from the current, first, frame on, in order
    assert not errors, errors
    assert all(url.startswith(("file:", "data:", "blob:")) for url in requests), requests
