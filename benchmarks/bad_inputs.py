"""Bad inputs through the API (gradio_client) and the page (Playwright): how many give a clear error.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bad_inputs.py [--no-browser]

Starts the studio on 127.0.0.1 (a random-init model: every input here must be refused before
sampling matters) and sends hand-written hostile inputs to every endpoint that takes user data
(``/generate``, ``/validate_control``, ``/import_motion``, ``/motion_control``, ``/generate_long``,
``/validate_timeline``, ``/scene_generate``, ``/video``) and, with Chromium, to the page's prompt,
control JSON box and upload fields. An input counts as a **clear error** when it is refused with a
message that names the expected field or file and shows no traceback, no server path and no bare
"error"; anything else (accepted silently, a vague or leaking message, a dead server) is
**unclear**. After every input the server must still answer ``/validate_control``.
Prints a table and writes ``benchmarks/results/bad_inputs.json``.
"""
from __future__ import annotations

import argparse
import gzip
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(ROOT / "tests"))
sys.path.insert(2, str(ROOT / "benchmarks"))

XSS = '<img src=x onerror="window.__xss=1">'
WALK_CONTROL = '{"joints": {"pelvis": [[5, 0, 0.9, 0.5]]}}'


def _files(work: Path) -> dict[str, Path]:
    """Hostile upload files (made here, none copied from anywhere)."""
    from fuzz_uploads import synthetic_walk

    from omni.io import write_bvh

    good = write_bvh(work / "walk.bvh", synthetic_walk())
    text = good.read_text()
    out: dict[str, Path] = {"walk.bvh": good}

    def put(name: str, data: bytes | str) -> None:
        path = work / name
        path.write_bytes(data.encode() if isinstance(data, str) else data)
        out[name] = path

    put("truncated.bvh", text[: len(text) // 2])
    put("no_motion.bvh", text.split("MOTION")[0])
    put("claims_2e9_frames.bvh", text.replace("Frames: 60", "Frames: 2000000000"))
    put("nan.bvh", text.replace("\n0", "\nnan", 1) if "\n0" in text else text + "nan\n")
    put("frame_time_1e6.bvh", text.replace("Frame Time: 0.05", "Frame Time: 1000000"))
    put("bomb.bvh.gz", gzip.compress(text.split("MOTION")[0].encode()) + gzip.compress(b" " * 2**20) * 40)
    put("deep.bvh", "HIERARCHY\n" + "".join(f"{'ROOT' if i == 0 else 'JOINT'} j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 "
                                           "Zrotation Xrotation Yrotation\n" for i in range(1500))
        + "}\n" * 1500 + "MOTION\nFrames: 1\nFrame Time: 0.05\n" + "0 " * 4500 + "\n")
    put("binary.bvh", bytes(range(256)) * 20)
    put("image.bvh", b"\x89PNG\r\n\x1a\n" + b"\x00" * 200)
    put("empty.bvh", b"")
    buf = work / "objects.npy"
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    out["objects.npy"] = buf
    np.save(work / "shape.npy", np.zeros((10, 21, 3)))
    out["shape.npy"] = work / "shape.npy"
    raw = (work / "shape.npy").read_bytes()
    put("huge_header.npy", raw.replace(b"(10, 21, 3)", b"(2000000000, 22, 3)"))
    put("notes.txt", "hello")
    put("notes.json", "hello, these are my notes")        # the page's control upload takes .json only
    put("binary.json", bytes(range(256)) * 4)
    put("bad_preset.json", json.dumps({"name": "x", "title": "x", "prompt": "walk",
                                       "settings": {"length_seconds": 99}}))
    put("scene_junk.glb", b"\x00garbage" * 50)
    put("scene_notes.obj", "these are my notes\n")
    put("scene_cm.obj", "v 0 0 0\nv 100 0 0\nv 0 100 0\nv 0 0 100\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    put("scene_external.gltf", json.dumps({"asset": {"version": "2.0"}, "buffers": [{"uri": "/etc/passwd",
                                                                                   "byteLength": 10}]}))
    return out


def api_cases(files: dict[str, Path]) -> list[tuple[str, str, tuple, str]]:
    """(endpoint, what, arguments, the field / file the message must name)."""
    from gradio_client import handle_file

    def up(name: str) -> Any:
        return handle_file(str(files[name]))

    g = "/generate"
    cases: list[tuple[str, str, tuple, str]] = [
        (g, "prompt of 501 characters", ("p" * 501, "", 3.0, 0, "fast"), "prompt"),
        (g, "malformed control JSON", ("walk", "{not json", 3.0, 0, "fast"), "malformed JSON"),
        (g, "10 kB of non-JSON control", ("walk", "x" * 10_240, 3.0, 0, "fast"), "malformed JSON"),
        (g, "a server path as control", ("walk", "/etc/passwd", 3.0, 0, "fast"), "malformed JSON"),
        (g, "unknown joint", ("walk", '{"joints": {"nose": [[0, 0, 1, 0]]}}', 3.0, 0, "fast"), "joints.nose"),
        (g, "HTML as a joint name", ("walk", json.dumps({"joints": {XSS: [[0, 0, 1, 0]]}}), 3.0, 0, "fast"), "joints."),
        (g, "keyframe past the motion", ("walk", '{"joints": {"pelvis": [[300, 0, 1, 0]]}}', 3.0, 0, "fast"),
         "joints.pelvis[0].frame"),
        (g, "negative frame", ("walk", '{"joints": {"pelvis": [[-4, 0, 1, 0]]}}', 3.0, 0, "fast"), "joints.pelvis[0]"),
        (g, "text coordinate", ("walk", '{"joints": {"pelvis": [[0, "abc", 1, 0]]}}', 3.0, 0, "fast"), "joints.pelvis[0]"),
        (g, "NaN coordinate", ("walk", '{"joints": {"pelvis": [[0, NaN, 1, 0]]}}', 3.0, 0, "fast"), "joints.pelvis[0]"),
        (g, "1e309 coordinate", ("walk", '{"joints": {"pelvis": [[0, 1e309, 1, 0]]}}', 3.0, 0, "fast"), "joints.pelvis[0]"),
        (g, "time of 1e308 s", ("walk", '{"joints": {"pelvis": [{"time": 1e308, "y": 1}]}}', 3.0, 0, "fast"),
         "joints.pelvis[0].time"),
        (g, "600 kB control", ("walk", json.dumps({"joints": {"pelvis": [[0, 0, 1, 0]]}, "pad": "x" * 600_000}),
                               3.0, 0, "fast"), "kB"),
        (g, "100,000 nested brackets", ("walk", "[" * 100_000, 3.0, 0, "fast"), "control"),
        (g, "length 60 s", ("walk", "", 60.0, 0, "fast"), "length_seconds"),
        (g, "length 0 s", ("walk", "", 0.0, 0, "fast"), "length_seconds"),
        (g, "length -1 s", ("walk", "", -1.0, 0, "fast"), "length_seconds"),
        (g, "length 1e308 s", ("walk", "", 1e308, 0, "fast"), "length_seconds"),
        (g, "negative seed", ("walk", "", 3.0, -3, "fast"), "seed"),
        (g, "unknown preset", ("walk", "", 3.0, 0, "ultra"), "preset"),
        (g, "preset path", ("walk", "", 3.0, 0, "../paper"), "preset"),
        (g, "control length mismatch", ("walk", '{"length": 5000, "joints": {}}', 3.0, 0, "fast"), "length"),
        ("/validate_control", "malformed JSON", ("{not json",), "malformed JSON"),
        ("/validate_control", "unknown joint", ('{"joints": {"nose": [[0, 0, 1, 0]]}}',), "joints.nose"),
        ("/validate_control", "length 5000 frames", ('{"length": 5000, "joints": {}}',), "length"),
        ("/validate_control", "empty keyframe list", ('{"joints": {"right_wrist": []}}',), "joints.right_wrist"),
        ("/validate_control", "a server path", ("/etc/passwd",), "malformed JSON"),
    ]
    for name, must in [("truncated.bvh", "truncated.bvh"), ("no_motion.bvh", "no MOTION"),
                       ("claims_2e9_frames.bvh", "Frames: 2000000000"), ("nan.bvh", "nan.bvh"),
                       ("frame_time_1e6.bvh", "frame rate"), ("bomb.bvh.gz", "32 MB"), ("deep.bvh", "1024 joints"),
                       ("binary.bvh", "binary.bvh"), ("image.bvh", "image.bvh"), ("empty.bvh", "empty.bvh"),
                       ("objects.npy", "pickle"), ("shape.npy", "(10, 21, 3)"), ("huge_header.npy", "huge_header.npy"),
                       ("notes.txt", "not a motion file")]:
        cases.append(("/import_motion", name, (up(name), ""), must))
    cases += [("/import_motion", "unknown joint map", (up("walk.bvh"), "nope"), "nope"),
              ("/import_motion", "malformed joint map JSON", (up("walk.bvh"), "{bad json"), "joint map"),
              ("/import_motion", "joint map with a number", (up("walk.bvh"), '{"pelvis": 3}'), "pelvis"),
              ("/motion_control", "unknown use", (up("walk.bvh"), '{"use": "dance"}'), "motion_use.use"),
              ("/motion_control", "end past the motion", (up("walk.bvh"), '{"use": "follow", "end": 50}'),
               "motion_use.end"),
              ("/motion_control", "use not JSON", (up("walk.bvh"), "follow please"), "use"),
              ("/motion_control", "unknown joint", (up("walk.bvh"), '{"use": "follow", "joints": ["nose"]}'), "nose"),
              ("/validate_timeline", "not JSON", ("a long walk",), "timeline"),
              ("/validate_timeline", "no segments", ('{"segments": []}',), "segments"),
              ("/validate_timeline", "a 90 s segment", ('{"segments": [{"prompt": "walk", "seconds": 90}]}',), "60 s limit"),
              ("/validate_timeline", "unknown joint in a segment",
               ('{"segments": [{"prompt": "walk", "seconds": 4, "control": {"joints": {"nose": [[0, 0, 1, 0]]}}}]}',),
               "nose"),
              ("/generate_long", "not JSON", ("a long walk", 0, "fast"), "timeline"),
              ("/generate_long", "2 hours of segments", (json.dumps({"segments": [{"prompt": "walk", "seconds": 10}] * 720}),
                                                         0, "fast"), "segments"),
              ("/video", "path traversal run id", ("../../etc/passwd", 1), "run_id"),
              ("/video", "unknown run", ("run_20260101_000000_deadbeef", 1), "run_id")]
    sg = "/scene_generate"
    for name, must in [("scene_junk.glb", "scene_junk.glb"), ("scene_notes.obj", "no triangle mesh"),
                       ("scene_cm.obj", "centimetres"), ("scene_external.gltf", "names another file")]:
        cases.append((sg, name, (up(name), "", "walk", "", 3.0, 0, "fast"), must))
    cases += [(sg, "unknown example", (None, "castle", "walk", "", 3.0, 0, "fast"), "castle"),
              (sg, "no scene", (None, "", "walk", "", 3.0, 0, "fast"), "scene")]
    return cases


def judge(message: str, must: str, private: list[str]) -> str | None:
    """None when ``message`` is a clear error naming ``must``; else why it is not."""
    if must.lower() not in message.lower():
        return f"does not name {must!r}"
    if "Traceback" in message or any(p and p in message for p in private):
        return "shows a traceback or a server path"
    if message.strip().lower() in ("error", "internal error", "none"):
        return "bare error"
    return None


def run_api(client: Any, cases: list[tuple[str, str, tuple, str]], private: list[str]) -> list[dict[str, Any]]:
    rows = []
    for endpoint, what, args, must in cases:
        t0 = time.perf_counter()
        try:
            out = client.predict(*args, api_name=endpoint)
            text = out if isinstance(out, str) else json.dumps(out, default=str)
            if endpoint.startswith("/validate"):
                report = json.loads(text)
                why = "accepted" if report.get("ok") else judge("; ".join(report.get("errors", [])), must, private)
                message = "; ".join(report.get("errors", []))
            else:
                why, message = "accepted", text[:200]
        except Exception as e:  # noqa: BLE001 - every refusal arrives as some client exception
            message = str(e)
            why = judge(message, must, private)
        alive = json.loads(client.predict("{}", api_name="/validate_control")).get("ok") is True
        rows.append({"where": f"API {endpoint}", "input": what, "clear": why is None and alive,
                     "why": why if alive else "the server stopped answering", "message": message[:300],
                     "seconds": round(time.perf_counter() - t0, 2)})
    return rows


def run_browser(url: str, files: dict[str, Path], private: list[str]) -> list[dict[str, Any]]:
    """The page: the prompt, the control JSON box, the control upload, the motion-file upload."""
    from playwright.sync_api import sync_playwright
    from test_browser import ARGS, CHROMIUM, json_box, set_number, type_into

    rows = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        pg = browser.new_page(viewport={"width": 1400, "height": 1000})
        dialogs: list[str] = []
        pg.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
        pg.goto(url)
        pg.wait_for_selector("#omni-sketcher canvas.sk-top", timeout=60_000)

        def record(what: str, read: Callable[[], str], must: str) -> None:
            deadline, text = time.monotonic() + 20, ""
            while time.monotonic() < deadline:
                text = read().strip() or text              # the last message seen (toasts close)
                if must.lower() in text.lower():
                    break
                pg.wait_for_timeout(250)
            why = judge(text, must, private)
            if pg.evaluate("window.__xss") is not None or dialogs:
                why = "ran user text as HTML"
            rows.append({"where": "page", "input": what, "clear": why is None, "why": why, "message": text[:300]})

        status = pg.locator("#omni-control-status")
        json_box(pg)
        for what, text, must in [("malformed JSON in the box", "{not json", "malformed JSON"),
                                 ("unknown joint in the box", '{"joints": {"nose": [[0, 0, 1, 0]]}}', "nose"),
                                 ("HTML joint name in the box", json.dumps({"joints": {XSS: [[0, 0, 1, 0]]}}), "unknown joint"),
                                 ("keyframe past the motion", '{"joints": {"pelvis": [[900, 0, 1, 0]]}}', "frame"),
                                 ("a server path in the box", "/etc/passwd", "malformed JSON")]:
            code = pg.locator("#omni-json .cm-content")
            code.click()
            pg.keyboard.press("Control+A")
            pg.keyboard.insert_text(text)
            pg.locator("#omni-apply-json").click()
            record(what, status.inner_text, must)
        for name, must in [("notes.json", "notes.json"), ("binary.json", "binary.json"),
                           ("bad_preset.json", "length_seconds")]:
            pg.locator("#omni-upload input[type=file]").set_input_files(str(files[name]))
            record(f"{name} as a control file", status.inner_text, must)
            clear = pg.locator("#omni-upload button[aria-label='Clear']")
            if clear.count():
                clear.first.click()                                    # the file field takes the next one
                pg.wait_for_timeout(500)
        json_box(pg, False)
        type_into(pg, "omni-prompt", XSS)
        set_number(pg, "omni-length", 60)
        pg.locator("#omni-generate").click()
        record("length of 60 s (and HTML as the prompt)", lambda: " ".join(pg.locator(".toast-wrap").all_inner_texts()),
               "length")
        browser.close()
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-browser", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "bad_inputs.json")
    args = ap.parse_args()
    os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")
    import torch
    from gradio_client import Client

    import app
    from omni.pipeline import OmniControlPipeline
    from test_app import free_port
    from ui.outputs import OutputStore

    torch.set_num_threads(1)
    work = Path(tempfile.mkdtemp(prefix="bad_inputs_"))
    store = OutputStore(work / "outputs")
    demo = app.create_app(OmniControlPipeline.random_init(), steps=3, store=store)
    _, url, _ = app.launch(demo, port=free_port(), prevent_thread_lock=True, quiet=True)
    private = [str(ROOT), str(work), tempfile.gettempdir() + "/gradio"]
    files = _files(work / "files")
    client = Client(url, verbose=False)
    rows = run_api(client, api_cases(files), private)
    if not args.no_browser and Path("/usr/bin/chromium").exists():
        rows += run_browser(url, files, private)
    demo.close()
    summary: dict[str, dict[str, int]] = {}
    for r in rows:
        s = summary.setdefault(r["where"] if r["where"] == "page" else "API", {"tried": 0, "clear": 0, "unclear": 0})
        s["tried"] += 1
        s["clear" if r["clear"] else "unclear"] += 1
    print("where | tried | clear errors | unclear")
    for where, s in summary.items():
        print(f"{where} | {s['tried']} | {s['clear']} | {s['unclear']}")
    for r in rows:
        if not r["clear"]:
            print(f"  unclear: {r['where']} {r['input']}: {r['why']}: {r['message'][:160]!r}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"command": "python benchmarks/bad_inputs.py " + " ".join(sys.argv[1:]),
                                    "summary": summary, "inputs": rows}, indent=1))
    return 0 if all(r["clear"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
