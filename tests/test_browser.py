"""Headless chromium drives the studio: sketch a path, generate, see the 3D view and the metrics.

Needs Debian's chromium (``apt-get install -y chromium``) and Playwright for Python; no browser
download (PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1). Saves a full-page screenshot to $OMNI_SCREENSHOT (e.g. docs/screenshot.png for the README)
when that is set, else into the test's tmp dir, so a test run never edits tracked files.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from test_app import studio

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]

pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason="chromium not installed: apt-get install -y chromium")


@pytest.fixture(scope="module")
def page():
    os.environ.setdefault("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")
    sync_api = pytest.importorskip("playwright.sync_api")
    _, url = studio()
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        pg = browser.new_page(viewport={"width": 1360, "height": 900})
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(url)
        pg.wait_for_selector("#omni-sketcher canvas.sk-top", timeout=30_000)
        pg.errors = errors
        yield pg
        browser.close()


def table_rows(pg, joint: str, table: str = "#omni-table") -> int:
    """Rows whose joint cell is ``joint`` (the dataframe renders one cell per line)."""
    return [line.strip() for line in pg.locator(table).inner_text().splitlines()].count(joint)


def test_sketch_generate_and_view(page, tmp_path) -> None:
    from playwright.sync_api import expect

    pg = page
    pg.locator("#omni-sketcher circle[data-joint='pelvis']").click()       # body diagram picks the joint
    canvas = pg.locator("#omni-sketcher canvas.sk-top")
    canvas.scroll_into_view_if_needed()
    box = canvas.bounding_box()
    x0, y0 = box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.74   # near the start marker
    pg.mouse.move(x0, y0)
    pg.mouse.down()
    for i in range(1, 40):                                                     # a curve forward and left
        pg.mouse.move(x0 - 3.0 * i + 0.04 * i * i, y0 - 5.0 * i, steps=2)
    pg.mouse.up()
    # The stroke is sampled into 8 keyframes (the Keys field) and reaches Python: table + status.
    expect(pg.locator("#omni-control-status")).to_contain_text("8 keyframe(s) on 1 joint(s)", timeout=15_000)
    assert table_rows(pg, "pelvis") == 8
    # Edit mode: click adds a point, right-click on it deletes it again.
    pg.locator("#omni-sketcher .sk-mode[data-mode='edit']").click()
    pg.mouse.click(box["x"] + box["width"] * 0.2, box["y"] + box["height"] * 0.3)
    expect(pg.locator("#omni-control-status")).to_contain_text("9 keyframe(s)", timeout=10_000)
    pg.mouse.click(box["x"] + box["width"] * 0.2, box["y"] + box["height"] * 0.3, button="right")
    expect(pg.locator("#omni-control-status")).to_contain_text("8 keyframe(s)", timeout=10_000)

    pg.locator("#omni-generate").click()
    expect(pg.locator("#omni-progress")).to_contain_text("done", timeout=60_000)
    expect(pg.locator("#omni-metrics")).to_contain_text("mean error (cm)", timeout=10_000)
    assert table_rows(pg, "pelvis", "#omni-kf-errors") == 8
    pg.locator("#omni-model-1").scroll_into_view_if_needed()                  # the viewer renders when on screen
    pg.wait_for_selector("#omni-model-1 canvas", timeout=30_000)              # babylon 3D view of the GLB
    downloads = re.sub(r"\s+", "", pg.locator("#omni-downloads").inner_text())
    for name in ("motion_1.glb", "motion_1.bvh", "joints.npy", "control.json", "metrics.json"):
        assert name in downloads, downloads
    pg.wait_for_timeout(4000)  # let the viewer draw a few frames of the animation for the picture
    screenshot = Path(os.environ.get("OMNI_SCREENSHOT") or tmp_path / "studio.png")
    pg.screenshot(path=str(screenshot), full_page=True)
    assert screenshot.stat().st_size > 50_000
    assert not pg.errors, pg.errors


def test_preset_click_loads_controls(page) -> None:
    from playwright.sync_api import expect

    pg = page
    pg.locator("#preset-lift_box").click()
    expect(pg.locator("#omni-control-status")).to_contain_text("Both wrists lift a box", timeout=10_000)
    expect(pg.locator("#omni-prompt textarea")).to_have_value("a person raises the toolbox with both hands")
    # Python -> sketcher: the preset's 2 x 12 wrist keyframes reach the JS widget.
    expect(pg.locator("#omni-sketcher .sk-status")).to_contain_text("2 joint(s), 24 keys in all", timeout=10_000)
    assert table_rows(pg, "left_wrist") >= 1
