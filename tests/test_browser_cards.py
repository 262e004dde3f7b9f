"""Headless chromium on the timeline and scene cards (as tests/test_browser.py: Debian chromium,
Playwright, no browser download; with ``CI=true`` a missing chromium fails instead of skipping).

* timeline editor: add a segment, select and move it, resize it, see the timeline figure and
  status follow, generate the whole timeline with streamed window progress, get the 3D result;
* scene upload: an OBJ built here is shown (info, 3D preview, top view); clicking the top view
  gives a surface point; a file that is not a mesh is refused with its name, and the page keeps
  working;
* timeline in a scene: a path drawn in the sketcher stretched over the timeline's global time, a
  scene chosen for the timeline with its keep-out constraint, generated with the constraint's
  report; then a sit contact added at global seconds.
"""
from __future__ import annotations

import pytest
import trimesh

# the browser / page fixtures (one chromium and one studio page per module) and the CI rule come with it
from test_browser import CHROMIUM, browser, page  # noqa: F401

pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason="chromium not installed: apt-get install -y chromium")


def _cell_texts(pg, selector: str) -> list[str]:
    return [t.strip() for t in pg.locator(selector).inner_text().splitlines() if t.strip()]


def test_timeline_editor_add_reorder_resize_and_generate(page) -> None:
    from playwright.sync_api import expect

    pg = page
    card = pg.locator("#omni-timeline-table")
    card.scroll_into_view_if_needed()
    status = pg.locator("#omni-timeline-status")
    pg.locator("#omni-timeline-add").click()
    expect(card).to_contain_text("a person stands still", timeout=10_000)
    expect(status).to_contain_text("4 segment(s), 25 s", timeout=10_000)
    # the new (selected) last segment moves up one place
    expect(pg.locator("#omni-timeline-selected input[type=number]")).to_have_value("4", timeout=5_000)
    pg.locator("#omni-timeline-up").click()
    expect(pg.locator("#omni-timeline-selected input[type=number]")).to_have_value("3", timeout=5_000)
    texts = _cell_texts(pg, "#omni-timeline-table")
    assert texts.index("a person stands still") < texts.index("a person is walking and turns to their left")
    # resize: edit the seconds cell of the first segment
    first_seconds = card.locator(".body-cell[data-row='0']").nth(1)   # gradio's virtual rows
    first_seconds.dblclick()
    cell = first_seconds.locator("input, textarea").first      # wait for the cell's editor (a busy
    expect(cell).to_be_visible(timeout=5_000)                  # machine: keys typed before it append)
    cell.fill("2")
    cell.press("Enter")
    expect(status).to_contain_text("4 segment(s), 19 s", timeout=10_000)
    # remove two segments to keep the run short, then generate the whole timeline
    for _ in range(2):
        pg.locator("#omni-timeline-remove").click()
        pg.wait_for_timeout(500)
    expect(status).to_contain_text("2 segment(s)", timeout=10_000)
    assert pg.locator("#omni-timeline-figure .js-plotly-plot").count() == 1
    pg.locator("#omni-timeline-run").click()
    progress = pg.locator("#omni-timeline-progress")
    expect(progress).to_contain_text("done", timeout=120_000)
    expect(pg.locator("#omni-timeline-report")).to_contain_text("acceleration", timeout=10_000)
    expect(pg.locator("#omni-timeline-model canvas")).to_have_count(1, timeout=20_000)
    assert not pg.errors, pg.errors


def test_scene_upload_top_view_and_bad_file(page, tmp_path) -> None:
    from playwright.sync_api import expect

    pg = page
    crate = trimesh.creation.box(extents=(0.8, 0.5, 0.6))
    crate.apply_translation((0.6, 0.25, 1.5))
    path = tmp_path / "crate.obj"
    crate.export(path)
    pg.locator("#omni-scene-upload").scroll_into_view_if_needed()
    upload = pg.locator("#omni-scene-upload input[type=file]")
    upload.set_input_files(str(path))
    info = pg.locator("#omni-scene-info")
    expect(info).to_contain_text("crate.obj", timeout=20_000)
    expect(info).to_contain_text("12 triangles")
    expect(pg.locator("#omni-scene-preview canvas")).to_have_count(1, timeout=20_000)
    top = pg.locator("#omni-scene-top img")
    expect(top).to_be_visible(timeout=10_000)
    box = top.bounding_box()
    top.click(position={"x": box["width"] / 2, "y": box["height"] / 2})
    point = pg.locator("#omni-scene-point textarea, #omni-scene-point input").first
    expect(point).not_to_have_value("", timeout=10_000)
    x, z = (float(v) for v in point.input_value().split(","))
    assert -1.0 < x < 2.0 and 0.0 < z < 3.0
    bad = tmp_path / "notes.obj"
    bad.write_text("these are notes, not a mesh\n")
    pg.locator("#omni-scene-upload button[aria-label='Clear']").first.click()   # the file box takes a new file
    upload.set_input_files(str(bad))
    expect(info).to_contain_text("notes.obj: contains no triangle mesh", timeout=20_000)
    assert "/tmp" not in info.inner_text()
    # the card still works: an example scene opens after the error
    box = pg.locator("#omni-scene-example input").first
    box.click()
    box.press_sequentially("stairs")
    box.press("Enter")
    expect(info).to_contain_text("stairs.glb", timeout=20_000)
    assert not pg.errors, pg.errors


def test_scene_card_sit_runs_with_the_presets_guidance(page) -> None:
    """A sit added from the scene card's contact row runs with the guidance a sit needs (the chair
    preset's bone weight 30 instead of the default 1), shown in the scene report."""
    from playwright.sync_api import expect

    pg = page
    status = pg.locator("#omni-control-status")
    pg.locator("#omni-clear-keys").click()                     # the page is shared: start from no keyframes
    expect(status).to_contain_text("text only", timeout=15_000)
    box = pg.locator("#omni-scene-example input").first
    box.scroll_into_view_if_needed()
    box.click()
    box.press("Control+A")
    box.press_sequentially("room")
    box.press("Enter")
    expect(pg.locator("#omni-scene-info")).to_contain_text("room.glb", timeout=20_000)
    point = pg.locator("#omni-scene-point textarea, #omni-scene-point input").first
    point.fill("1.0, 1.2")
    facing = pg.locator("#omni-scene-facing input").first      # out of the chair, as the preset
    facing.fill("-140.19")
    facing.press("Enter")
    pg.locator("#omni-scene-add").click()
    expect(status).to_contain_text("sit at (1, 1.2)", timeout=15_000)
    pg.locator("#omni-scene-run").click()
    report = pg.locator("#omni-scene-report")
    expect(report).to_contain_text("In room", timeout=180_000)
    expect(report).to_contain_text("guidance: bone weight 30")
    pg.locator("#omni-clear-keys").click()
    expect(status).to_contain_text("text only", timeout=15_000)
    assert not pg.errors, pg.errors


def test_timeline_sketch_in_global_time_and_scene(page) -> None:
    import re

    from playwright.sync_api import expect

    pg = page
    pg.locator("#omni-sketcher circle[data-joint='pelvis']").click()
    canvas = pg.locator("#omni-sketcher canvas.sk-top")
    canvas.scroll_into_view_if_needed()
    box = canvas.bounding_box()
    x0, y0 = box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.74
    pg.mouse.move(x0, y0)
    pg.mouse.down()
    for i in range(3, 40, 3):
        pg.mouse.move(x0 - 2.0 * i, y0 - 4.0 * i)
    pg.mouse.up()
    expect(pg.locator("#omni-control-status")).to_contain_text("8 keyframe(s)", timeout=15_000)
    status = pg.locator("#omni-timeline-status")
    status.scroll_into_view_if_needed()
    total = float(re.search(r"segment\(s\), ([0-9.]+) s", status.inner_text()).group(1))
    end = pg.locator("#omni-timeline-sketch-to input")
    end.fill(f"{total - 0.5:g}")
    end.press("Enter")
    pg.locator("#omni-timeline-place-sketch").click()
    expect(status).to_contain_text("8 keyframe(s)", timeout=10_000)
    assert "pelvis" in pg.locator("#omni-timeline-controls").inner_text()
    scene = pg.locator("#omni-timeline-scene input").first
    scene.click()
    scene.press("Control+A")          # replaces "none"
    scene.press_sequentially("room")
    scene.press("Enter")
    expect(pg.locator("#omni-timeline-scene-info")).to_contain_text("triangles", timeout=20_000)
    pg.locator("#omni-timeline-keep-out").click()
    expect(status).to_contain_text("1 constraint(s)", timeout=10_000)
    pg.locator("#omni-timeline-run").click()
    # the progress may still say "done" from an earlier run: wait for this run's report
    report = pg.locator("#omni-timeline-report")
    expect(report).to_contain_text("constraint 0 (no_penetration)", timeout=180_000)
    expect(report).to_contain_text("keyframes: 8")
    expect(pg.locator("#omni-timeline-progress")).to_contain_text("done", timeout=10_000)
    # a sit on the room's chair at global seconds goes into the JSON's contacts
    point = pg.locator("#omni-timeline-contact-point textarea, #omni-timeline-contact-point input").first
    point.fill("1.0, 1.2")
    pg.locator("#omni-timeline-add-contact").click()
    expect(status).to_contain_text("1 contact(s)", timeout=10_000)
    assert '"contacts"' in pg.locator("#omni-timeline-controls").inner_text()
    assert not pg.errors, pg.errors
