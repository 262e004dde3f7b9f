"""Headless chromium drives the studio the way its defects were found (issue 10), at 1400×900 and
390 px wide: sketch, generate, cancel, variations, imports, errors, two users side by side.

Needs Debian's chromium (``apt-get install -y chromium``) and Playwright for Python; no browser
download (PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1). With ``CI=true`` a missing chromium fails the run
instead of skipping. Screenshots go to ``$OMNI_SCREENSHOT`` / ``$OMNI_SCREENSHOT_PHONE`` when set
(``scripts/screenshot.py`` takes the README's on the shipped model), else into the test's tmp dir.
"""
from __future__ import annotations

import io
import os
import re
import time
from pathlib import Path

import pytest

from conftest import ROOT
from test_app import studio

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]
DESKTOP = {"width": 1400, "height": 900}
PHONE = {"width": 390, "height": 844}

if not CHROMIUM.exists() and os.environ.get("CI", "").lower() == "true":
    raise RuntimeError("CI=true: chromium is required for the browser tests (apt-get install -y chromium)")
pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason="chromium not installed: apt-get install -y chromium")


@pytest.fixture(scope="module")
def browser():
    os.environ.setdefault("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield b
        b.close()


# Waits, not speed checks (timings live in benchmarks/): a run or page load on a 2-core machine
# shared with other test processes took over a minute, and a timed-out wait is a false failure.
LOAD_TIMEOUT_MS = 90_000
RUN_TIMEOUT_MS = 180_000


def open_page(browser, viewport=DESKTOP, **context_args):
    """A fresh browser context (its own gradio session) on the studio."""
    _, url = studio()
    ctx = browser.new_context(viewport=viewport, **context_args)
    pg = ctx.new_page()
    pg.errors = []
    pg.dialogs = []
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    pg.on("dialog", lambda d: (pg.dialogs.append(d.message), d.dismiss()))
    pg.goto(url)
    pg.wait_for_selector("#omni-sketcher canvas.sk-top", timeout=LOAD_TIMEOUT_MS)
    return pg


@pytest.fixture(scope="module")
def page(browser):
    pg = open_page(browser)
    yield pg
    pg.context.close()


def field(pg, elem_id: str):
    return pg.locator(f"#{elem_id} :is(input, textarea)").first


def type_into(pg, elem_id: str, text: str) -> None:
    """Type like a user: select what is there, type key by key, leave the box."""
    box = field(pg, elem_id)
    box.click()
    box.press("Control+A")
    if text:
        box.press_sequentially(text)
    else:
        box.press("Delete")
    box.press("Tab")
    pg.wait_for_timeout(300)


def json_box(pg, open_: bool = True) -> None:
    """Open (or close) the "Control JSON" accordion, whatever state an earlier test left it in."""
    if pg.locator("#omni-json").is_visible() != open_:
        pg.locator("#omni-json-box").get_by_text("Control JSON").first.click()
        pg.wait_for_timeout(300)


def set_number(pg, elem_id: str, value) -> None:
    box = pg.locator(f"#{elem_id} input[type=number]").first
    box.fill(str(value))
    box.press("Enter")


def pick_preset(pg, name: str) -> None:
    pg.locator("#omni-preset label").filter(has_text=name).first.click()


def generate(pg, timeout: float = RUN_TIMEOUT_MS) -> None:
    from playwright.sync_api import expect

    # The previous run's "done" may still be on the page when the click lands: wait for this run's
    # own result too (the metrics header names a run id other than the previous one).
    old = re.search(r"Run ([0-9a-f]{8})", pg.locator("#omni-metrics").inner_text())
    new_run = re.compile(rf"Run (?!{old.group(1) if old else 'x'})[0-9a-f]{{8}}")
    pg.locator("#omni-generate").click()
    expect(pg.locator("#omni-metrics")).to_contain_text(new_run, timeout=timeout)
    expect(pg.locator("#omni-progress")).to_contain_text("done", timeout=timeout)


def table_rows(pg, joint: str, table: str = "#omni-table") -> int:
    """Rows whose joint cell is ``joint`` (the dataframe renders one cell per line)."""
    return [line.strip() for line in pg.locator(table).inner_text().splitlines()].count(joint)


def expect_ready(pg, timeout: float = 1_000) -> None:
    """Generate is enabled and says so (the page is usable without a reload)."""
    from playwright.sync_api import expect

    button = pg.locator("#omni-generate")
    expect(button).to_be_enabled(timeout=timeout)
    expect(button).to_have_text("Generate motion", timeout=timeout)


def canvas_has_picture(pg, selector: str) -> bool:
    """The WebGL canvas shows more than its clear colour (a drawn skeleton / floor)."""
    import numpy as np
    from PIL import Image

    shot = pg.locator(selector).screenshot()
    px = np.asarray(Image.open(io.BytesIO(shot)).convert("RGB")).reshape(-1, 3).astype(int)
    background = np.median(px, axis=0)
    return float((np.abs(px - background).sum(1) > 40).mean()) > 0.01


# ---------------------------------------------------------------------- the main path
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
    for i in range(3, 40, 3):                                                  # a curve forward and left
        pg.mouse.move(x0 - 3.0 * i + 0.04 * i * i, y0 - 5.0 * i)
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

    generate(pg)
    expect(pg.locator("#omni-metrics")).to_contain_text("mean error (cm)", timeout=10_000)
    expect(pg.locator("#omni-metrics")).to_contain_text("error ±1 frame", timeout=10_000)   # issue 9 item 4
    assert table_rows(pg, "pelvis", "#omni-kf-errors") == 8
    downloads = re.sub(r"\s+", "", pg.locator("#omni-downloads").inner_text())
    for name in ("motion_1.glb", "motion_1.bvh", "joints.npy", "control.json", "metrics.json"):
        assert name in downloads, downloads
    pg.locator("#omni-model").scroll_into_view_if_needed()                   # the viewer renders when on screen
    pg.wait_for_selector("#omni-model canvas", timeout=LOAD_TIMEOUT_MS)
    pg.wait_for_timeout(2500)  # let the viewer draw a few frames of the animation for the picture
    assert canvas_has_picture(pg, "#omni-model canvas")
    screenshot = Path(os.environ.get("OMNI_SCREENSHOT") or tmp_path / "studio.png")
    pg.screenshot(path=str(screenshot), full_page=True)
    assert screenshot.stat().st_size > 50_000
    assert not pg.errors, pg.errors


# ---------------------------------------------------------------------- issue 10, defect by defect
def test_1_advanced_fields_blank_and_every_error_recovers(page) -> None:
    from playwright.sync_api import expect

    pg = page
    pick_preset(pg, "fast")
    expect(pg.locator("#omni-foot-cleanup input[type=checkbox]")).to_be_checked()     # visible, on by default
    pg.locator("#omni-advanced").get_by_text("Advanced").first.click()
    cfg = field(pg, "omni-knob-cfg_scale")
    expect(cfg).to_be_visible()
    assert cfg.input_value() == "" and cfg.get_attribute("placeholder") == "2.5"     # blank, not 0
    assert field(pg, "omni-knob-guidance_tol_cm").input_value() == ""
    expect(pg.locator("#omni-knob-guidance_strength")).to_be_hidden()            # no step size with L-BFGS
    type_into(pg, "omni-knob-cfg_scale", "abc")
    pg.locator("#omni-generate").click()
    expect(pg.locator("#omni-progress")).to_contain_text("cfg_scale", timeout=10_000)
    expect_ready(pg)
    type_into(pg, "omni-knob-cfg_scale", "")
    # A keyframe outside the motion: a clear line, the page stays usable.
    set_number(pg, "omni-length", 1.2)
    type_into(pg, "omni-time", "100")
    pg.locator("#omni-add-key").click()
    expect(pg.locator("#omni-control-status")).to_contain_text("outside the motion", timeout=10_000)
    pg.locator("#omni-clear-keys").click()
    expect(pg.locator("#omni-control-status")).to_contain_text("cleared", timeout=10_000)
    type_into(pg, "omni-time", "0")
    generate(pg)                                                                 # and it works again
    expect_ready(pg)
    pick_preset(pg, "paper")
    expect(pg.locator("#omni-knob-guidance_strength")).to_be_visible()
    expect(pg.locator("#omni-knob-guidance_tol_cm")).to_be_hidden()              # no early exit in paper
    assert field(pg, "omni-knob-guidance_iters_late").get_attribute("placeholder") == "500"
    pick_preset(pg, "fast")


def test_2_cancel_paper_gives_the_ui_back_within_a_second(page) -> None:
    from playwright.sync_api import expect

    pg, engine = page, studio()[0].engine
    set_number(pg, "omni-length", 6)
    pg.locator("#preset-lift_box").click()                         # keyframes: guidance runs
    expect(pg.locator("#omni-control-status")).to_contain_text("keyframe", timeout=10_000)
    pick_preset(pg, "paper")                                      # 6 steps, all late: 500 iterations each
    pg.locator("#omni-generate").click()
    expect(pg.locator("#omni-progress")).to_contain_text("denoising step", timeout=30_000)
    expect(pg.locator("#omni-generate")).to_be_disabled()
    t0 = time.monotonic()
    pg.locator("#omni-cancel").click()
    expect_ready(pg, timeout=1_000)
    expect(pg.locator("#omni-progress")).to_contain_text("cancelled", timeout=1_000)
    while engine.slots.busy and time.monotonic() - t0 < 1.0:       # the server really stopped
        time.sleep(0.01)
    assert engine.slots.busy == 0, "the computation was still running 1 s after Cancel"
    pg.wait_for_timeout(1500)                                      # nothing stale arrives later
    expect(pg.locator("#omni-progress")).to_contain_text("cancelled")
    expect_ready(pg)
    pick_preset(pg, "fast")
    generate(pg)


def test_3_every_variation_renders(page) -> None:
    from playwright.sync_api import expect

    pg = page
    pg.locator("#preset-kick_point").click()
    expect(pg.locator("#omni-preset-note")).to_contain_text("Kick at a point", timeout=10_000)
    pick_preset(pg, "fast")
    set_number(pg, "omni-variations", 3)
    generate(pg)
    pick = pg.locator("#omni-variation-pick")
    expect(pick).to_be_visible(timeout=10_000)
    assert [t.strip() for t in pick.locator("label").all_inner_texts()] == ["Variation 1", "Variation 2", "Variation 3"]
    link = pg.locator("#omni-model [data-testid=model3d-download-link]")
    expect(link).to_have_attribute("href", re.compile(r"motion_1\.glb"), timeout=10_000)
    pg.locator("#omni-model").scroll_into_view_if_needed()
    for i in (3, 2):
        pick.locator("label").filter(has_text=f"Variation {i}").click()
        expect(link).to_have_attribute("href", re.compile(rf"motion_{i}\.glb"), timeout=10_000)
    pg.wait_for_selector("#omni-model canvas", timeout=20_000)
    pg.wait_for_timeout(1500)
    assert canvas_has_picture(pg, "#omni-model canvas"), "variation 2 is blank"
    set_number(pg, "omni-variations", 1)


def test_4_phone_layout_fits_and_is_tappable(browser) -> None:
    from playwright.sync_api import expect

    pg = open_page(browser, PHONE, has_touch=True, is_mobile=True)
    try:
        # (defect 8, on this fresh session) nothing picked yet: a toast only, no "Error" on the status line
        pg.locator("#omni-history-reload").tap()
        expect(pg.locator(".toast-body, [data-testid=toast-body]").first).to_contain_text("Pick a run", timeout=10_000)
        pg.locator("#omni-clear-keys").tap()
        expect(pg.locator("#omni-control-status")).to_contain_text("cleared", timeout=10_000)
        assert "Error" not in pg.locator("#omni-control-status").inner_text()
        pg.locator("#preset-kick_point").tap()
        expect(pg.locator("#omni-control-status")).to_contain_text("keyframe", timeout=LOAD_TIMEOUT_MS)
        pg.locator("#omni-generate").tap()
        expect(pg.locator("#omni-progress")).to_contain_text("done", timeout=RUN_TIMEOUT_MS)
        expect(pg.locator("#omni-metrics")).to_contain_text("mean error", timeout=10_000)
        pg.wait_for_timeout(500)
        width = pg.evaluate("document.documentElement.scrollWidth")
        assert width <= PHONE["width"], f"the page lays out {width} px wide"
        outside = pg.evaluate("""(w) => [...document.querySelectorAll(
              'button, input, textarea, select, canvas, table, .js-plotly-plot, [data-testid=model3d], #omni-history, #omni-kf-errors')]
            .filter(e => e.offsetParent !== null && !e.closest('.hidden'))
            .map(e => {   // what is on screen: clipped by the nearest box that scrolls or clips sideways
                let r = e.getBoundingClientRect(), left = r.left, right = r.right;
                for (let a = e.parentElement; a; a = a.parentElement) {
                    if (['auto', 'scroll', 'hidden'].includes(getComputedStyle(a).overflowX)) {
                        const c = a.getBoundingClientRect(); left = Math.max(left, c.left); right = Math.min(right, c.right); break; }
                }
                return [e.id || e.tagName, {left, right, width: right - left}]; })
            .filter(([, r]) => r.width > 0 && (r.left < -1 || r.right > w + 1))
            .map(([n, r]) => `${n} ${Math.round(r.left)}..${Math.round(r.right)}`)""", PHONE["width"])
        assert not outside, outside
        small = pg.evaluate("""() => [...document.querySelectorAll('#omni-generate, #omni-cancel, .omni-chip, #omni-add-key')]
            .map(e => [e.id || e.textContent.trim(), e.getBoundingClientRect().height]).filter(([, h]) => h < 32)""")
        assert not small, f"too small to tap: {small}"
        chips = pg.evaluate("""(w) => [...document.querySelectorAll('.omni-chip')].map(e => e.getBoundingClientRect())
            .map(r => r.left >= 0 && r.right <= w + 1)""", PHONE["width"])
        assert len(chips) >= 16 and all(chips)
        if os.environ.get("OMNI_SCREENSHOT_PHONE"):
            pg.screenshot(path=os.environ["OMNI_SCREENSHOT_PHONE"], full_page=True)
        assert not pg.errors, pg.errors
    finally:
        pg.context.close()


def test_5_keyframe_boxes_blank_means_free(page) -> None:
    from playwright.sync_api import expect

    pg = page
    pg.locator("#omni-clear-keys").click()
    expect(pg.locator("#omni-control-status")).to_contain_text("cleared", timeout=10_000)
    assert field(pg, "omni-x").input_value() == "" and field(pg, "omni-z").input_value() == ""
    type_into(pg, "omni-time", "4")
    pg.locator("#omni-add-key").click()                                   # untouched x / z: free, not 0
    expect(pg.locator("#omni-control-status")).to_contain_text("1 keyframe(s)", timeout=10_000)
    json_box(pg)
    code = pg.locator("#omni-json")
    expect(code).to_contain_text('"frame": 4', timeout=10_000)
    text = re.sub(r"\s+", "", code.inner_text())
    assert '"pelvis":[{"frame":4,"y":0.9}]' in text, text
    json_box(pg, False)


def test_6_sketcher_range_follows_the_length(page) -> None:
    from playwright.sync_api import expect

    pg = page
    set_number(pg, "omni-length", 6)
    pg.locator("#preset-pelvis_circle").click()                             # a 9.8 s preset
    expect(pg.locator("#omni-sketcher .sk-end")).to_have_value("195", timeout=10_000)
    expect(pg.locator("#omni-sketcher .sk-status")).to_contain_text("keys in all", timeout=10_000)
    keys = int(re.search(r"(\d+) keyframes", pg.locator("#omni-sketcher .sk-status").inner_text()).group(1))
    labels = int(pg.locator("#omni-sketcher canvas.sk-top").get_attribute("data-labels"))
    assert keys > 60 and 2 <= labels <= 20, (keys, labels)                 # readable, not 98 labels
    # the chair preset runs with a sit's guidance: it fills those Advanced fields and says so;
    # the next preset clears them
    pg.locator("#preset-walk_to_chair_sit").click()
    expect(pg.locator("#omni-preset-note")).to_contain_text("bone rigidity near keys 30", timeout=10_000)
    expect(field(pg, "omni-knob-guidance_bone_weight")).to_have_value("30")
    expect(field(pg, "omni-knob-guidance_iters_late")).to_have_value("400")
    pg.locator("#preset-kick_point").click()                                # back to 6 s
    expect(pg.locator("#omni-sketcher .sk-end")).to_have_value("119", timeout=10_000)
    expect(field(pg, "omni-knob-guidance_bone_weight")).to_have_value("")


def test_7_plots_and_tables_fit(page) -> None:
    from playwright.sync_api import expect

    pg = page
    pg.locator("#preset-spiral_walk").click()
    expect(pg.locator("#omni-preset-note")).to_contain_text("Spiral", timeout=10_000)
    pick_preset(pg, "fast")
    generate(pg)
    pg.wait_for_timeout(500)
    span = pg.evaluate("""() => { const l = document.querySelector('#omni-live .js-plotly-plot')._fullLayout;
        return [Math.abs(l.xaxis.range[1] - l.xaxis.range[0]), Math.abs(l.yaxis.range[1] - l.yaxis.range[0])]; }""")
    assert max(span) < 15, f"live preview spans {span} m"
    overlaps = pg.evaluate("""() => {
        const root = document.querySelector('#omni-trajectories .js-plotly-plot');
        const legend = root.querySelector('.legend').getBoundingClientRect();
        const titles = [...root.querySelectorAll('.infolayer text')].filter(t => /[xy]\\d*title/.test(t.getAttribute('class')));
        const hit = (a, b) => a.left < b.right && b.left < a.right && a.top < b.bottom && b.top < a.bottom;
        return [titles.length, titles.filter(t => hit(legend, t.getBoundingClientRect())).map(t => t.textContent)]; }""")
    assert overlaps[0] >= 4 and not overlaps[1], overlaps
    for table, header in (("#omni-table", "z"), ("#omni-history", "mean err (cm)"), ("#omni-kf-errors", "error (cm)")):
        clipped = pg.evaluate("""([sel, name]) => {
            const t = document.querySelector(sel);
            const box = t.getBoundingClientRect();
            const th = [...t.querySelectorAll('th, [role=columnheader]')].find(h => h.textContent.trim().startsWith(name));
            if (!th) return 'no header ' + name;
            const r = th.getBoundingClientRect();
            return r.right <= box.right + 1 && r.left >= box.left - 1 ? '' : `${name}: ${r.left}..${r.right} outside ${box.left}..${box.right}`;
        }""", [table, header])
        assert not clipped, clipped


def test_8_wording_and_status_lines(page) -> None:
    """(The "Error" + "✓ cleared" status line is checked on the phone test's fresh session.)"""
    from playwright.sync_api import expect

    pg = page
    pg.locator("#preset-happy_walk").click()
    note = pg.locator("#omni-preset-note")
    expect(note).to_contain_text("Happy walk", timeout=10_000)
    description = note.inner_text()
    assert len(description) > len("Preset “Happy walk”") + 5
    pg.wait_for_timeout(1500)
    assert note.inner_text() == description                           # not overwritten
    pick_preset(pg, "fast")
    generate(pg)
    progress = pg.locator("#omni-progress").inner_text()
    assert "done" in progress and not re.search(r"step 1 / 1", progress), progress
    assert note.inner_text() == description


def test_9_importing_a_preset_file_takes_its_length(page) -> None:
    from playwright.sync_api import expect

    pg = page
    set_number(pg, "omni-length", 6)
    json_box(pg)
    pg.locator("#omni-upload input[type=file]").set_input_files(str(ROOT / "examples" / "pelvis_circle.json"))
    status = pg.locator("#omni-control-status")
    expect(status).to_contain_text("preset file", timeout=15_000)
    expect(pg.locator("#omni-length input[type=number]")).to_have_value("9.8", timeout=10_000)
    assert int(re.search(r"(\d+) keyframe", status.inner_text()).group(1)) > 60
    assert table_rows(pg, "pelvis") >= 5                        # (the table renders only the rows in view)
    json_box(pg, False)


# ---------------------------------------------------------------------- issue 11 in the browser
def test_two_sessions_never_see_each_other(browser, page) -> None:
    from playwright.sync_api import expect

    a, b = page, open_page(browser)          # the shared page is one session, a new context another
    try:
        type_into(a, "omni-prompt", "session alpha walks")
        generate(a)
        expect(a.locator("#omni-history")).to_contain_text("session alpha", timeout=10_000)
        a_links = a.locator("#omni-downloads a").evaluate_all("els => els.map(e => e.href)")
        assert a_links
        b.wait_for_timeout(500)
        assert "session alpha" not in b.locator("#omni-history").inner_text()
        assert "Run a generation" in b.locator("#omni-metrics").inner_text()
        assert b.locator("#omni-downloads a").count() == 0
        type_into(b, "omni-prompt", "session beta waves")
        generate(b)
        expect(b.locator("#omni-history")).to_contain_text("session beta", timeout=10_000)
        assert "session alpha" not in b.locator("#omni-history").inner_text()
        assert "session beta" not in a.locator("#omni-history").inner_text()
        b_links = b.locator("#omni-downloads a").evaluate_all("els => els.map(e => e.href)")
        assert b_links and not set(a_links) & set(b_links)
        assert "session alpha" in a.locator("#omni-metrics").inner_text()
    finally:
        b.context.close()


def test_user_text_never_runs_as_html(page) -> None:
    from playwright.sync_api import expect

    pg = page
    payload = '<img src=x onerror="window.__xss=1;alert(1)">'
    type_into(pg, "omni-prompt", payload)
    pick_preset(pg, "fast")
    generate(pg)
    expect(pg.locator("#omni-metrics")).to_contain_text("<img src=x", timeout=10_000)   # shown as text
    json_box(pg)
    code = pg.locator("#omni-json .cm-content")
    code.click()
    pg.keyboard.press("Control+A")
    pg.keyboard.type('{"joints": {"<svg onload=window.__xss2=1>": [[0, 0, 1, 0]]}}')
    pg.locator("#omni-apply-json").click()
    expect(pg.locator("#omni-control-status")).to_contain_text("unknown joint", timeout=10_000)
    assert "<svg" in pg.locator("#omni-control-status").inner_text()
    pg.wait_for_timeout(500)
    assert pg.evaluate("[window.__xss, window.__xss2]") == [None, None]
    assert not pg.dialogs, pg.dialogs
    json_box(pg, False)
    type_into(pg, "omni-prompt", "a person walks forward")


def test_preset_titles_and_file_names_never_run_as_html(page, tmp_path) -> None:
    """Issue 11: an uploaded preset file's title (shown in the status line) and an upload's file
    name are shown as text; neither runs as HTML."""
    import json

    from playwright.sync_api import expect

    pg = page
    preset = json.loads((ROOT / "examples" / "pelvis_circle.json").read_text())
    preset["title"] = preset["name"] = '<img src=x onerror="window.__xss3=1;alert(3)">'
    titled = tmp_path / "hostile_preset.json"
    titled.write_text(json.dumps(preset))
    named = tmp_path / "<img src=x onerror=window.__xss4=1>.json"
    named.write_text('{"joints": {"pelvis": [[0, 0, 0.9, 0]]}}')
    def upload(path) -> None:
        clear = pg.locator("#omni-upload button[aria-label='Clear']")
        if clear.count():                                  # the field holds an earlier file: free it
            clear.first.click()
            pg.wait_for_timeout(300)
        pg.locator("#omni-upload input[type=file]").set_input_files(str(path))

    json_box(pg)
    status = pg.locator("#omni-control-status")
    upload(titled)
    expect(status).to_contain_text('preset file “<img src=x onerror="window.__xss3=1;alert(3)">”', timeout=15_000)
    upload(named)
    expect(status).to_contain_text("imported", timeout=15_000)
    expect(status).to_contain_text("onerror=window.__xss4=1.json")  # gradio drops < >; the rest is text
    assert status.locator("img").count() == 0
    pg.wait_for_timeout(500)
    assert pg.evaluate("[window.__xss3, window.__xss4]") == [None, None]
    assert not pg.dialogs, pg.dialogs
    json_box(pg, False)
