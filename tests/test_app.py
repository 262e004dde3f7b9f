"""The studio in-process: gradio_client against /generate and /validate_control, handlers directly."""
from __future__ import annotations

import json
import os
import socket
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
def tiny_pipeline():
    import torch

    from omni.pipeline import OmniControlPipeline

    torch.set_num_threads(1)
    return OmniControlPipeline.random_init()


@lru_cache(maxsize=1)
def studio() -> tuple[object, str]:
    """(demo, url) of one studio on a random-init tiny pipeline, shared by the test modules."""
    import tempfile

    import app
    from ui.outputs import OutputStore

    store = OutputStore(Path(tempfile.mkdtemp(prefix="omni-studio-test-")))
    demo = app.create_app(tiny_pipeline(), steps=STEPS, store=store)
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
    animated = {names[c.target.node] for c in anim.channels}
    assert set(JOINT_NAMES) <= animated                 # every joint moves (translation or rotation)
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
    assert "/" not in json.dumps(m["settings"]).replace("m/s", "")      # no server path in the payload


def test_generate_text_only_and_bad_input(client) -> None:
    glb, _, metrics = client.predict("a person walks", "", 1.2, 0, "fast", api_name="/generate")
    glb_check(glb, 24)
    assert json.loads(metrics)["keyframe_errors"] == [[]]
    cases = {
        ("", 60.0, 0, "fast"): "length_seconds",                                    # huge length
        ('{"joints": {"pelvis": [[300, 0, 1, 0]]}}', 6.0, 0, "fast"): "joints.pelvis[0].frame",
        ("{not json", 6.0, 0, "fast"): "malformed JSON",
        ("", 6.0, 0, "ultra"): "preset",
        ("x" * 10_240, 6.0, 0, "fast"): "malformed JSON",                          # 10 kB of non-JSON
        ("", 6.0, -3, "fast"): "seed",
    }
    for (control, seconds, seed, preset), field in cases.items():
        # refused before it queues (gradio_client ValidationError; both are ValueErrors)
        with pytest.raises(ValueError) as info:
            client.predict("a person walks", control, seconds, seed, preset, api_name="/generate")
        assert field in str(info.value), (field, str(info.value))
        assert "Traceback" not in str(info.value) and "/work" not in str(info.value)
    # The server keeps serving after the errors.
    assert json.loads(client.predict('{"joints": {"head": [{"frame": 3, "y": 1.2}]}}',
                                     api_name="/validate_control"))["ok"] is True


@pytest.mark.parametrize("control, field", [
    ('{"joints": {"nose": [[0, 0, 1, 0]]}}', "joints.nose"),
    ('{"length": 60, "joints": {"pelvis": [[80, 0, 1, 0]]}}', "joints.pelvis[0].frame"),
    ('{"joints": {"right_wrist": []}}', "joints.right_wrist"),
    ('{"joints": {"pelvis": [[0, "abc", 1, 0]]}}', "joints.pelvis[0]"),
    ('{"joints": {"pelvis": [[0, 0, 1, 0]]', "malformed JSON"),
    ('{"length": 5000, "joints": {"pelvis": [[0, 0, 1, 0]]}}', "length"),
    ("/etc/passwd", "malformed JSON"),                      # text is never read as a server path
])
def test_validate_control_endpoint(client, control: str, field: str) -> None:
    report = json.loads(client.predict(control, api_name="/validate_control"))
    assert report["ok"] is False
    assert any(field in e for e in report["errors"]), report


def test_validate_control_with_length_matches_generate(client) -> None:
    """Defect 10: a keyframe at frame 150 passes on its own, fails for a 6 s motion — as /generate does."""
    control = '{"joints": {"pelvis": [[150, 0, 0.9, 1.0]]}}'
    alone = json.loads(client.predict(control, api_name="/validate_control"))
    assert alone == {"ok": True, "errors": [], "keyframes": 1, "length_frames": None}
    at6 = json.loads(client.predict(control, 6.0, api_name="/validate_control"))
    assert at6["ok"] is False and at6["length_frames"] == 120
    assert any("joints.pelvis[0].frame" in e and "150" in e for e in at6["errors"])
    with pytest.raises(ValueError, match=r"joints\.pelvis\[0\]\.frame"):
        client.predict("walk", control, 6.0, 0, "fast", api_name="/generate")
    at9 = json.loads(client.predict(control, 9.0, api_name="/validate_control"))
    assert at9 == {"ok": True, "errors": [], "keyframes": 1, "length_frames": 180}
    clash = json.loads(client.predict('{"length": 100, "joints": {"head": [[3, 0, 1.5, 0]]}}', 6.0,
                                      api_name="/validate_control"))
    assert not clash["ok"] and "control.length" in clash["errors"][0]
    bad_len = json.loads(client.predict(control, 60.0, api_name="/validate_control"))
    assert not bad_len["ok"] and "length_seconds" in bad_len["errors"][0]
    # An empty control is what /generate runs as text only.
    assert json.loads(client.predict("", 6.0, api_name="/validate_control"))["ok"] is True


def test_foot_cleanup_is_on_by_default_and_can_be_turned_off(client) -> None:
    """The engine's foot-contact cleanup: on unless asked otherwise, and it changes the motion."""
    from ui.runner import make_request

    control = '{"joints": {"pelvis": [[5, 0.3, 0.9, 0.5], [20, -0.2, 0.9, 1.2]]}}'
    *_, on = client.predict("a person walks", control, 1.5, 2, "fast", api_name="/generate")
    *_, off = client.predict("a person walks", control, 1.5, 2, "fast", False, api_name="/generate")
    assert json.loads(on)["settings"]["foot_cleanup"] is True and json.loads(off)["settings"]["foot_cleanup"] is False
    from omni.motion.foot_cleanup import clean_feet

    # the engine's own runs (no control: the random model's feet then rest on the floor; under the
    # pelvis keys above they hang in the air, and there is nothing to clean): cleanup on is the
    # cleanup applied to the run without it, and it moves the feet
    pipe = tiny_pipeline()
    on_run, off_run = (pipe.generate("a person walks", **make_request("a person walks", "", 1.5, 2, "fast", steps=STEPS,
                                                                      foot_cleanup=flag).generate_kwargs())
                       for flag in (True, False))
    expected, _ = clean_feet(off_run.joints[0], off_run.features[0], off_run.target_mask)
    assert np.allclose(on_run.joints[0], expected, atol=1e-6)
    assert np.abs(on_run.joints - off_run.joints).max() > 1e-3


def test_one_client_cannot_fill_the_queue() -> None:
    """Issue 11: a session may have MAX_QUEUED_PER_SESSION jobs queued or running; more are refused
    before they queue, and other sessions are not affected."""
    import time

    from gradio_client import Client
    from gradio_client.exceptions import ValidationError
    from gradio_client.utils import Status

    from ui.studio import MAX_QUEUED_PER_SESSION

    _, url = studio()
    flood, other = Client(url, verbose=False), Client(url, verbose=False)
    control, seconds = preset_control("lift_box")          # paper on the test studio: seconds per job
    jobs = []
    for i in range(MAX_QUEUED_PER_SESSION):
        job = flood.submit("walk", control, seconds, i, "paper", api_name="/generate")
        end = time.monotonic() + 30
        while job.status().code not in (Status.IN_QUEUE, Status.PROCESSING, Status.ITERATING) \
                and time.monotonic() < end:
            time.sleep(0.02)
        jobs.append(job)
    try:
        with pytest.raises(ValidationError, match=f"already has {MAX_QUEUED_PER_SESSION} jobs"):
            flood.predict("walk", "", 2.0, 9, "fast", api_name="/generate")
        fine = other.submit("walk", "", 1.2, 0, "fast", api_name="/generate")
        assert fine.status().code != Status.FINISHED or fine.result()   # accepted (it waits its turn)
    finally:
        for job in jobs:
            job.cancel()
        fine.cancel()


def test_progress_streams_during_run(client) -> None:
    job = client.submit("a person walks", '{"joints": {"pelvis": [[10, 0.0, 0.9, 0.4]]}}', 2.0, 1, "fast",
                        api_name="/generate")
    job.result(timeout=120)
    statuses = [json.loads(o[2]) for o in job.outputs()]
    steps = [s["step"] for s in statuses if s["status"] == "running"]
    # "latest wins": the newest step is streamed, never a backlog; it ends on the last step.
    assert steps and steps == sorted(set(steps)) and steps[-1] == STEPS
    assert statuses[-1]["status"] == "done" and statuses[-1]["queued_s"] >= 0


# ---------------------------------------------------------------------- handlers called directly
def test_editor_handlers() -> None:
    from ui import editor

    table, sketch, code, fig, status = editor.on_add([], ["pelvis", "right_wrist"], "seconds", 1.5, "", "1.1", "", 6.0)
    assert [r[:2] for r in table] == [["pelvis", 30], ["right_wrist", 30]] and "2 keyframe" in status
    assert json.loads(code)["joints"]["right_wrist"] == [{"frame": 30, "y": 1.1}]
    assert json.loads(sketch)["joints"]["pelvis"] == [{"frame": 30, "x": None, "y": 1.1, "z": None}]
    assert "outside the motion" in editor.on_add([], ["pelvis"], "frame", 500, "0", "1", "0", 6.0)[-1]
    assert "pick at least one joint" in editor.on_add([], [], "frame", 5, "0", "1", "0", 6.0)[-1]
    assert "x, y, z" in editor.on_add([], ["head"], "frame", 5, "", " ", None, 6.0)[-1]
    assert "x: 'a' is not a number" in editor.on_add([], ["head"], "frame", 5, "a", "1", "", 6.0)[-1]
    assert "keyframe row 1, x: 'abc' is not a number" in editor.on_table([["pelvis", 3, None, "abc", 1, 0]], "frame", 6.0)[-1]
    assert "malformed JSON at line 1" in editor.on_json("{oops", 6.0)[4]
    # a sketch with a non-numeric coordinate is refused; a good one updates table and JSON
    bad = json.dumps({"version": 1, "active": "pelvis", "joints": {"pelvis": [{"frame": 1, "x": "a"}]}})
    assert "sketch ignored" in editor.on_sketch(bad, 6.0)[-1]
    good = json.dumps({"version": 1, "active": "head", "joints": {"head": [{"frame": 10.4, "x": 0.2, "y": None, "z": 1}]}})
    table, _, code, _, _ = editor.on_sketch(good, 6.0)
    assert table == [["head", 10, 0.5, 0.2, None, 1.0]]
    # user text in a status line is escaped, never markup
    assert "<img" not in editor.on_table([["<img src=x onerror=alert(1)>", 3, None, 0, 1, 0]], "frame", 6.0)[-1]


def test_json_and_upload_take_the_files_length(tmp_path: Path) -> None:
    """Defect 9: a gallery preset (or a control with a length) sets the motion length; limits hold."""
    from ui import editor
    from ui.control_model import MAX_CONTROL_BYTES

    big = tmp_path / "big.json"
    big.write_text(" " * (MAX_CONTROL_BYTES + 1))
    assert "kB limit" in editor.on_upload(str(big), 6.0)[4]
    out = editor.on_upload(str(ROOT / "examples" / "pelvis_circle.json"), 6.0)   # a 9.8 s preset at 6 s
    table, status, seconds = out[0], out[4], out[5]
    assert seconds == pytest.approx(9.8) and "preset file" in status
    assert {r[0] for r in table} == {"pelvis"} and max(r[1] for r in table) > 120
    ceiling = editor.on_upload(str(ROOT / "examples" / "low_ceiling.json"), 6.0)[0]
    assert {r[0] for r in ceiling} == {"head"} and all(r[3] is None and r[4] == 1.35 for r in ceiling)
    applied = editor.on_json('{"length": 40, "joints": {"head": [[39, 0, 1.5, 0]]}}', 6.0)
    assert applied[5] == pytest.approx(2.0) and applied[0][0][:2] == ["head", 39]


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
    # a preset's guidance overrides fill the Advanced fields they are (in the studio's units)
    assert presets["walk_to_chair_sit"].knobs == {"guidance_iters_late": "400", "guidance_bone_weight": "30",
                                                  "guidance_polish_accel": "1"}
    assert presets["pelvis_circle"].knobs == {}
    from ui.presets import parse_preset

    chair = json.loads((ROOT / "examples" / "walk_to_chair_sit.json").read_text())
    for overrides, match in [({"guidance_smooth_frames": 4.0}, "guidance_smooth_frames: not one of the studio's"),
                             ({"guidance_bone_weight": True}, "guidance_bone_weight: must be a number")]:
        with pytest.raises(ValueError, match=match):
            parse_preset({**chair, "settings": {**chair["settings"], "overrides": overrides}}, "chair.json")


def test_make_request_validates_every_field() -> None:
    from ui.runner import make_request

    for bad, field in [(dict(seed=-1), "seed"), (dict(num_samples=9), "num_samples"),
                       (dict(knobs={"cfg_scale": "x"}), "cfg_scale"), (dict(length_seconds="long"), "length_seconds"),
                       (dict(knobs={"guidance_strength": 5}), "guidance_strength"),   # fast has no step size
                       (dict(preset="paper", knobs={"guidance_tol_cm": 1}), "guidance_tol_cm"),
                       (dict(knobs={"lr": 1}), "lr"), (dict(prompt="p" * 501), "prompt"),
                       (dict(knobs={"steps": 2.5}), "steps"), (dict(foot_cleanup="yes"), "foot_cleanup")]:
        kw = dict(prompt="p", control=None, length_seconds=3.0, seed=0, preset="fast") | bad
        with pytest.raises(ValueError, match=field):
            make_request(**kw)
    req = make_request("p", None, 3.0, 0, "paper", knobs={"guidance_strength": "10", "cfg_scale": "",
                                                           "steps": "7"}, steps=STEPS)
    assert req.overrides == {"guidance_strength": 10.0} and req.steps == 7      # the knob wins over the server's
    assert make_request("p", None, 3.0, 0, "fast", steps=STEPS).steps == STEPS


def test_every_knob_changes_the_result() -> None:
    """Defect 13: every Advanced knob offered for a preset changes the motion (or it is not offered)."""
    from ui.knobs import ANY_RULE, KNOBS, PRESETS, rule_of
    from ui.runner import make_request

    pipe = tiny_pipeline()
    control = '{"joints": {"pelvis": [[5, 0.3, 0.9, 0.5], [20, -0.2, 0.9, 1.2]], "right_wrist": [[12, 0.3, 1.4, 0.6]]}}'

    def joints(preset: str, knobs: dict) -> np.ndarray:
        req = make_request("a person walks", control, 1.2, 4, preset, knobs=knobs,
                           steps=12 if preset == "paper" else 4)   # paper: 2 early steps (K_e), 10 late (K_l)
        kw = req.generate_kwargs()
        if preset == "paper" and "guidance_iters_late" not in req.overrides:
            kw["guidance_iters_late"] = 20          # keep the test fast; K_l itself is tested below
        return pipe.generate(req.prompt, **kw).joints

    changes = {"cfg_scale": "0.5", "steps": "2", "guidance_iters": "0", "guidance_iters_late": "1",
               "guidance_tol_cm": "20", "guidance_strength": "1", "guidance_bone_weight": "50",
               "guidance_polish_accel": "20"}
    assert set(changes) == {k.name for k in KNOBS}
    # One preset per guidance rule (default shares fast's L-BFGS): every knob offered there must act.
    rules = {rule_of(p): p for p in reversed(PRESETS)}
    assert set(rules.values()) == {"fast", "paper"}
    for preset in rules.values():
        base = joints(preset, {})
        if preset == "fast":
            assert np.array_equal(joints(preset, {}), base)       # deterministic: any change is the knob's
        for k in KNOBS:
            if k.applies_to(preset) and (preset == "fast" or ANY_RULE not in k.rules):
                changed = joints(preset, {k.name: changes[k.name]})
                assert np.abs(changed - base).max() > 1e-5, (preset, k.name)


def test_metrics_overlay_shows_spike_and_neighbour_measures() -> None:
    """Issue 9 item 4: the keyframe error is shown beside the spike and neighbour measures."""
    from ui.results import metrics_markdown

    rec = {"run_id": "run_x_12345678", "seconds": 1.0,
           "request": {"prompt": "<b>hi</b> | *x*", "length": 40, "seed": 0, "preset": "fast"},
           "metrics": [{"num_keyframes": 3, "mean_error_m": 0.0, "max_error_m": 0.0, "keyframe_spike_share": 2 / 3,
                        "max_keyframe_accel_m": 0.41, "neighbor_error_m": 0.25, "bone_length_cv": 0.05,
                        "mean_acceleration": 30.0, "foot_skating_ratio": 0.2, "glide_share": 0.4}]}
    md = metrics_markdown(rec)
    for text in ("mean error (cm) | 0.0", "keyframes with a spike | 67 %", "error ±1 frame (cm) | 25.0",
                 "max jump at a keyframe (cm/frame²) | 41.0", "bone-length variation | 5 %",
                 "frames gliding (body moves, no foot still) | 40 %"):
        assert text in md, md
    assert "⚠ Variation 1" in md and "<b>" not in md and "\\|" in md
    assert "started from a real clip" not in md                    # no retrieval start recorded
    rec["settings"] = {"init": "retrieval", "init_strength": 0.5,
                       "retrieved": [{"caption": "a person kicks high.", "kind": "kick", "mirrored": True}]}
    assert ("Variation 1 started from a real clip (kick, mirrored): “a person kicks high.”, noised to 50 % "
            "of the steps and made new by the model.") in metrics_markdown(rec)
    rec["settings"]["retrieved"][0]["edit_hz"] = 1.0                  # no control: the clip's fast motion kept
    assert "made new by the model; its motion faster than 1 Hz is the clip's" in metrics_markdown(rec)
    rec["metrics"] = [{"num_keyframes": 0, "mean_error_m": None, "max_error_m": None, "foot_skating_ratio": 0.1}]
    assert "spike" not in metrics_markdown(rec)          # an engine without the measures: no empty columns


def test_app_fails_clearly_without_checkpoint(tmp_path: Path, monkeypatch, capsys) -> None:
    import app

    monkeypatch.setenv("OMNI_CHECKPOINT", str(tmp_path / "missing"))
    assert app.main() == 2
    err = capsys.readouterr().err
    assert "cannot start" in err and "missing" in err


def test_model_note_names_the_model_not_its_path() -> None:
    import app

    class Meta:
        meta = {"checkpoint": "/srv/secret/place/omni/weights/default", "trained_steps": 3759}
        model = tiny_pipeline().model

    note = app.model_note(Meta())
    assert "default" in note and "3,759 training steps" in note and "/srv" not in note and "/" not in note.split(".")[0]


def test_history_show_reload_compare(tmp_path: Path) -> None:
    from ui import history
    from ui.knobs import KNOBS
    from ui.outputs import OutputStore
    from ui.results import record_views
    from ui.runner import export_result, make_request

    pipe, store = tiny_pipeline(), OutputStore(tmp_path)
    records = []
    for seed in (1, 2):
        req = make_request("a person waves", '{"joints": {"right_wrist": [{"frame": 12, "y": 1.6}]}}', 1.5, seed,
                           "fast", num_samples=2, knobs={"guidance_iters": 2}, steps=STEPS)
        res = pipe.generate(req.prompt, **req.generate_kwargs())
        records.insert(0, export_result(res, req, store, 0.5).to_state())
    rows = history.history_rows(records)
    assert [r[7] for r in rows] == [2, 1] and rows[0][8] == 2 and rows[0][2] != "–"
    views = record_views(records[1])
    pick, md, kf, _, files, model = views
    assert pick["choices"] == [("Variation 1", "Variation 1"), ("Variation 2", "Variation 2")] or \
        [c if isinstance(c, str) else c[0] for c in pick["choices"]] == ["Variation 1", "Variation 2"]
    assert pick["visible"] is True and model.endswith("motion_1.glb")
    assert "| var. 1 | var. 2 |" in md and "| keyframes | 1 | 1 |" in md     # a column per variation
    assert kf[0][:5] == [1, "right_wrist", 12, 0.6, "y"]                     # per-keyframe error table
    assert len(files) == 2 * 4 + 3 and all(Path(f).is_file() for f in files)   # GLB BVH MP4 GIF per variation
    n_inputs = 6 + len(KNOBS) + 5   # settings, the Advanced fields, the editor views
    reloaded = history.on_reload(records, history.label(records[1]), n_inputs)
    assert reloaded[:5] == ["a person waves", 1.5, 1, 2, "fast"] and reloaded[8] == "2"   # guidance_iters knob
    assert len(reloaded) == n_inputs
    assert json.loads(reloaded[-3])["joints"]["right_wrist"] == [{"frame": 12, "y": 1.6}]
    a, b, md = history.on_compare(records, history.label(records[0]), history.label(records[1]))
    assert a.endswith("motion_1.glb") and a != b and "**A**" in md and "**B**" in md
