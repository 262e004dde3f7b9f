"""Take the README screenshots: the studio on the shipped default model after one run.

    .venv/bin/python scripts/screenshot.py [--out docs/screenshot.png] [--phone docs/screenshot_phone.png]
                                           [--preset walk_to_chair_sit]

Starts the studio in-process on a free port, loads a gallery preset, generates with the
``default`` quality preset and saves a full-page PNG at 1360 px wide, then three screens of the
same at 390 px (a phone) side by side (Debian chromium, no browser download).
"""
from __future__ import annotations

import argparse
import io
import os
import socket
import sys
from pathlib import Path

os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")
os.environ.setdefault("PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ARGS = ["--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]


BAND_PX = 2000   # height of one capture band of the desktop screenshot


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "screenshot.png")
    ap.add_argument("--phone", type=Path, default=ROOT / "docs" / "screenshot_phone.png")
    ap.add_argument("--preset", default="walk_to_chair_sit", help="examples/<name>.json")
    args = ap.parse_args()
    from PIL import Image
    from playwright.sync_api import expect, sync_playwright

    import app

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    demo = app.create_app(app.load_pipeline())
    app.launch(demo, port=port, prevent_thread_lock=True)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        for viewport, out in (({"width": 1360, "height": 900}, args.out), ({"width": 390, "height": 844}, args.phone)):
            ctx = browser.new_context(viewport=viewport, is_mobile=viewport["width"] < 600,
                                      has_touch=viewport["width"] < 600)
            pg = ctx.new_page()
            pg.goto(f"http://127.0.0.1:{port}/")
            pg.wait_for_selector("#omni-sketcher canvas.sk-top", timeout=60_000)
            pg.locator(f"#preset-{args.preset}").click()
            expect(pg.locator("#omni-control-status")).to_contain_text("keyframe", timeout=15_000)
            pg.locator("#omni-preset label").filter(has_text="default").first.click()
            pg.locator("#omni-generate").click()
            expect(pg.locator("#omni-progress")).to_contain_text("done", timeout=300_000)
            pg.locator("#omni-model").scroll_into_view_if_needed()
            pg.wait_for_selector("#omni-model canvas", timeout=60_000)
            pg.wait_for_timeout(5000)  # let the viewer draw the animation
            out.parent.mkdir(parents=True, exist_ok=True)
            if viewport["width"] >= 600:
                # in bands, stitched: one full-page capture of a page this tall (~9000 px) with
                # software WebGL repeated the page's head below ~7900 px instead of its end
                height = int(pg.evaluate("document.documentElement.scrollHeight"))
                page = Image.new("RGB", (viewport["width"], height), "white")
                for top in range(0, height, BAND_PX):
                    band = min(BAND_PX, height - top)
                    shot = pg.screenshot(full_page=True, clip={"x": 0, "y": top, "width": viewport["width"],
                                                               "height": band})
                    page.paste(Image.open(io.BytesIO(shot)).convert("RGB"), (0, top))
                page.save(out)
            else:
                # A phone page is ~8 screens tall: show three screens side by side (the prompt, the
                # controls, the result), as a phone shows them.
                shots = []
                for anchor in ("#omni-prompt", "#omni-sketcher", "#omni-model"):
                    pg.locator(anchor).evaluate("e => e.scrollIntoView({block: 'start'})")
                    pg.wait_for_timeout(1500)
                    shots.append(Image.open(io.BytesIO(pg.screenshot())))
                sheet = Image.new("RGB", (sum(im.width for im in shots) + 20 * (len(shots) - 1), shots[0].height),
                                  "white")
                for i, im in enumerate(shots):
                    sheet.paste(im, (i * (im.width + 20), 0))
                sheet.save(out)
            print(f"wrote {out}")
            ctx.close()
        browser.close()
    demo.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
