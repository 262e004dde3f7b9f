"""The studio in-process: gradio_client against /generate and /validate_control, handlers directly."""
from __future__ import annotations

import json
import os
import socket
import threading
from functools import lru_cache
from pathlib import Path

os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")

import numpy as np  # noqa: E402
import pygltflib  # noqa: E402
import pytest  # noqa: E402

from conftest import ROOT  # noqa: E402
from omni.motion.skeleton import JOINT_NAMES  # noqa: E402

STEPS = 6  # denoising steps for every run in these tests (a random tiny model: seconds per run)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@lru_cache(maxsize=1)
def studio() -> tuple[object, str]:
    """(demo, url) of one studio on a random-init tiny pipeline, shared by the test modules."""
    import torch

    import app
    from omni.pipeline import OmniControlPipeline

    torch.set_num_threads(1)
    pipeline = OmniControlPipeline.random_init()
    demo = app.create_app(pipeline, steps=STEPS)
    _, url, _ = app.launch(demo, port=free_port(), prevent_thread_lock=True, quiet=True)
    return demo, url


@pytest.fixture(scope="module")
def client():
    from gradio_client import Client

    _, url = studio()
    return Client(url, verbose=False, download_files=True)


def preset_control(name: str) -> tuple[str, float]:
    d = json.loads((ROOT / "examples" / f"{name}.json").read_text())
    return json.dumps(d["control"]), d["settings"]["length_seconds"]


def glb_check(path: str, frames: int) -> pygltflib.GLTF2:
    gl = pygltflib.GLTF2().load(path)
    names = [n.name for n in gl.nodes]
    assert all(names.count(j) == 1 for j in JOINT_NAMES)
    (anim,) = gl.animations
    animated = {names[c.target.node] for c in anim.channels if c.target.path == "translation"}
    assert set(JOINT_NAMES) <= animated
    times = gl.accessors[anim.samplers[0].input]
    assert times.count == frames                       # one keyframe per frame: frames / 20 = length
    assert times.max[0] == pytest.approx((frames - 1) / 20)   # documented duration (T - 1) / fps
    return gl


def test_generate_endpoint_with_preset(client) -> None:
    control, seconds = preset_control("kick_point")
    glb, bvh, metrics = client.predict("a person kicks with his left leg", control, seconds, 3, "fast",
                                       api_name="/generate")
    frames = round(seconds * 20)
    gl = glb_check(glb, frames)
    assert sum(n.name.startswith("target_left_foot_f") for n in gl.nodes) == 10  # frames 20, 22, ..., 38
    assert Path(bvh).read_text().startswith("HIERARCHY")
    m = json.loads(metrics)
    assert m["status"] == "done" and m["length_frames"] == frames and m["settings"]["steps"] == STEPS
    (errors,) = m["keyframe_errors"]
    assert [e["frame"] for e in errors] == list(range(20, 40, 2))
    assert all(e["joint"] == "left_foot" and e["axes"] == "xyz" and e["error_m"] >= 0 for e in errors)
    assert m["metrics"][0]["num_keyframes"] == 10
    assert m["metrics"][0]["mean_error_m"] == pytest.approx(np.mean([e["error_m"] for e in errors]))


def test_generate_text_only_and_bad_input(client) -> None:
    from gradio_client.exceptions import AppError

    glb, _, metrics = client.predict("a person walks", "", 1.2, 0, "fast", api_name="/generate")
    glb_check(glb, 24)
    assert json.loads(metrics)["keyframe_errors"] == [[]]
    cases = {
        (7, "", 60.0, 0, "fast"): "length_seconds",                                    # huge length
        (7, '{"joints": {"pelvis": [[300, 0, 1, 0]]}}', 6.0, 0, "fast"): "joints.pelvis[0].frame",
        (7, "{not json", 6.0, 0, "fast"): "malformed JSON",
        (7, "", 6.0, 0, "ultra"): "preset",
    }
    for (_, control, seconds, seed, preset), field in cases.items():
        with pytest.raises(AppError, match=None) as info:
            client.predict("a person walks", control, seconds, seed, preset, api_name="/generate")
        assert field in str(info.value), (field, str(info.value))
    # The server keeps serving after the errors.
    assert json.loads(client.predict('{"joints": {"head": [{"frame": 3, "y": 1.2}]}}',
                                     api_name="/validate_control")) == {"ok": True, "errors": []}


@pytest.mark.parametrize("control, field", [
    ('{"joints": {"nose": [[0, 0, 1, 0]]}}', "joints.nose"),
    ('{"length": 60, "joints": {"pelvis": [[80, 0, 1, 0]]}}', "joints.pelvis[0].frame"),
    ('{"joints": {"right_wrist": []}}', "joints.right_wrist"),
    ('{"joints": {"pelvis": [[0, "abc", 1, 0]]}}', "joints.pelvis[0]"),
    ('{"joints": {"pelvis": [[0, 0, 1, 0]]', "malformed JSON"),
    ('{"length": 5000, "joints": {"pelvis": [[0, 0, 1, 0]]}}', "length"),
    ("", "control"),
])
def test_validate_control_endpoint(client, control: str, field: str) -> None:
    report = json.loads(client.predict(control, api_name="/validate_control"))
    assert report["ok"] is False
    assert any(field in e for e in report["errors"]), report


def test_progress_streams_during_run(client) -> None:
    job = client.submit("a person walks", '{"joints": {"pelvis": [[10, 0.0, 0.9, 0.4]]}}', 2.0, 1, "fast",
                        api_name="/generate")
    job.result(timeout=120)
    steps = [json.loads(o[2])["step"] for o in job.outputs() if json.loads(o[2])["status"] == "running"]
    assert steps == list(range(1, STEPS + 1))
    assert json.loads(job.outputs()[-1][2])["status"] == "done"


# ---------------------------------------------------------------------- handlers called directly
def test_editor_handlers() -> None:
    from ui import editor

    table, sketch, code, fig, status = editor.on_add([], ["pelvis", "right_wrist"], "seconds", 1.5, None, 1.1, None, 6.0)
    assert [r[:2] for r in table] == [["pelvis", 30], ["right_wrist", 30]] and "2 keyframe" in status
    assert json.loads(code)["joints"]["right_wrist"] == [{"frame": 30, "y": 1.1}]
    assert json.loads(sketch)["joints"]["pelvis"] == [{"frame": 30, "x": None, "y": 1.1, "z": None}]
    assert "outside the motion" in editor.on_add([], ["pelvis"], "frame", 500, 0, 1, 0, 6.0)[-1]
    assert "pick at least one joint" in editor.on_add([], [], "frame", 5, 0, 1, 0, 6.0)[-1]
    assert "x, y, z" in editor.on_add([], ["head"], "frame", 5, None, None, None, 6.0)[-1]
    assert "keyframe row 1, x: 'abc' is not a number" in editor.on_table([["pelvis", 3, None, "abc", 1, 0]], "frame", 6.0)[-1]
    assert "malformed JSON at line 1" in editor.on_json("{oops", 6.0)[-1]
    # a sketch with a non-numeric coordinate is refused; a good one updates table and JSON
    bad = json.dumps({"version": 1, "active": "pelvis", "joints": {"pelvis": [{"frame": 1, "x": "a"}]}})
    assert "sketch ignored" in editor.on_sketch(bad, 6.0)[-1]
    good = json.dumps({"version": 1, "active": "head", "joints": {"head": [{"frame": 10.4, "x": 0.2, "y": None, "z": 1}]}})
    table, _, code, _, _ = editor.on_sketch(good, 6.0)
    assert table == [["head", 10, 0.5, 0.2, None, 1.0]]


def test_upload_limits(tmp_path: Path) -> None:
    from ui import editor
    from ui.control_model import MAX_CONTROL_BYTES

    big = tmp_path / "big.json"
    big.write_text(" " * (MAX_CONTROL_BYTES + 1))
    assert "kB limit" in editor.on_upload(str(big), 6.0)[-1]
    preset = ROOT / "examples" / "low_ceiling.json"
    table = editor.on_upload(str(preset), 9.8)[0]
    assert {r[0] for r in table} == {"head"} and all(r[3] is None and r[4] == 1.35 for r in table)


def test_presets_all_valid() -> None:
    from ui.presets import load_presets

    presets = {p.name: p for p in load_presets()}
    official = {"pelvis_circle", "walk_to_chair_sit", "hand_on_armrest", "low_ceiling", "kick_point",
                "spiral_walk", "lift_box", "inbetween"}
    assert official <= {n for n, p in presets.items() if p.category == "official demo"}
    assert len([p for p in presets.values() if p.category == "mocap styles"]) >= 8
    ceiling = presets["low_ceiling"].control["joints"]["head"]
    assert all(set(k) == {"frame", "y"} for k in ceiling)         # per-axis: height only
    assert set(presets["lift_box"].control["joints"]) == {"left_wrist", "right_wrist"}
    assert len(presets["inbetween"].control["joints"]) == 6


def test_runner_cancel_and_one_run_per_session() -> None:
    import gradio as gr

    from ui.results import SessionRuns
    from ui.runner import Cancelled, Progress, make_request, run_generation

    from omni.pipeline import OmniControlPipeline

    pipe = OmniControlPipeline.random_init()
    req = make_request("a person walks", None, 2.0, 0, "fast", steps=STEPS)
    cancel = threading.Event()
    cancel.set()  # pressed before the first step: the sampler stops at step 1, deterministically
    seen = []
    with pytest.raises(Cancelled):
        for ev in run_generation(pipe, req, cancel):
            assert isinstance(ev, Progress)
            seen.append(ev.step)
    assert seen == [1]
    runs = SessionRuns()
    ev = runs.start("s1")
    with pytest.raises(gr.Error, match="already in progress"):
        runs.start("s1")
    assert runs.cancel("s1") and ev.is_set()
    runs.start("s1")  # a cancelled run no longer blocks the session
    for bad, field in [(dict(seed=-1), "seed"), (dict(num_samples=9), "num_samples"),
                       (dict(cfg_scale="x"), "cfg_scale"), (dict(length_seconds="long"), "length_seconds")]:
        kw = dict(prompt="p", control=None, length_seconds=3.0, seed=0, preset="fast") | bad
        with pytest.raises(ValueError, match=field):
            make_request(**kw)


def test_app_fails_clearly_without_checkpoint(tmp_path: Path, monkeypatch, capsys) -> None:
    import app

    monkeypatch.setenv("OMNI_CHECKPOINT", str(tmp_path / "missing"))
    assert app.main() == 2
    err = capsys.readouterr().err
    assert "cannot start" in err and "missing" in err


def test_history_show_reload_compare(tmp_path: Path) -> None:
    from omni.pipeline import OmniControlPipeline
    from ui import history
    from ui.results import record_views
    from ui.runner import RunRecord, make_request, run_generation

    pipe = OmniControlPipeline.random_init()
    records = []
    for seed in (1, 2):
        req = make_request("a person waves", '{"joints": {"right_wrist": [{"frame": 12, "y": 1.6}]}}', 1.5, seed,
                           "fast", num_samples=2, guidance_iters=2, steps=STEPS)
        (rec,) = [e for e in run_generation(pipe, req, out_root=tmp_path) if isinstance(e, RunRecord)]
        records.insert(0, rec.to_state())
    rows = history.history_rows(records)
    assert [r[3] for r in rows] == [2, 1] and rows[0][5] == 2
    views = record_views(records[1])
    assert [v["visible"] for v in views[:4]] == [True, True, False, False]       # 2 variations side by side
    assert "\n| 1 | 1 |" in views[4] and "\n| 2 | 1 |" in views[4]              # metrics row per variation
    assert views[5][0][:5] == [1, "right_wrist", 12, 0.6, "y"]                   # per-keyframe error table
    assert len(views[7]) == 2 + 2 + 3 and all(Path(f).is_file() for f in views[7])
    reloaded = history.on_reload(records, history.label(records[1]))
    assert reloaded[:5] == ["a person waves", 1.5, 1, 2, "fast"] and reloaded[6] == 2
    assert json.loads(reloaded[10])["joints"]["right_wrist"] == [{"frame": 12, "y": 1.6}]
    a, b, md = history.on_compare(records, history.label(records[0]), history.label(records[1]))
    assert a.endswith("motion_1.glb") and a != b and "**A**" in md and "**B**" in md
