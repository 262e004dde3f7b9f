"""Long motions from a timeline: validation, window planning, the seam measures, the CLI, and the
issue's test — a 30 s three-segment timeline on the shipped model meets its per-segment controls
and keeps its seams within 1.3x of the inside."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from omni.long_motion import (MAX_TOTAL_FRAMES, Timeline, generate_long, heading_of, per_frame_skating,
                              plan_windows, seam_report, validate_timeline)
from omni.eval.metrics import foot_skating_ratio
from omni.motion.skeleton import MAX_FRAMES, MIN_FRAMES
from omni.pipeline import GenerationCancelled, OmniControlPipeline


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _tl(*seconds: float, **extra) -> dict:
    return {"segments": [{"prompt": f"a person walks {i}", "seconds": s} for i, s in enumerate(seconds)], **extra}


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize("bad, field", [
    ({"segments": []}, "segments: must be a non-empty list"),
    (_tl(5, 0), "segments[1]: has zero or negative length"),
    (_tl(5, 0.5), "segments[1]: 0.5 s is shorter than the minimum"),
    (_tl(30, 25, 10), "segments: 65 s in all is more than the 60 s limit"),
    ({"segments": [{"prompt": "x" * 10_000, "seconds": 5}]}, "segments[0].prompt: 10000 characters"),
    ({"segments": [{"prompt": "a", "seconds": 5}, {"prompt": "b", "start": 4.0, "seconds": 5}]},
     "segments[1].start: 4 s overlaps the previous segment"),
    ({"segments": [{"prompt": "a", "seconds": 5}, {"prompt": "b", "start": 6.0, "seconds": 5}]},
     "segments[1].start: 6 s leaves a gap"),
    ({"segments": [{"prompt": "a", "seconds": 5, "frames": 100}]}, "segments[0]: give exactly one of"),
    ({"segments": [{"prompt": "a", "end": 3.0}, {"prompt": "b", "end": 2.0}]}, "segments[1]: has zero or negative"),
    ({"segments": [{"prompt": "a", "seconds": 5, "probe": "fly"}]}, "segments[0].probe"),
    ({**_tl(5, 5), "joints": {"pelvis": [[250, 0, 0.9, 1]]}}, "joints.pelvis[0].frame: 250 is outside"),
    ({**_tl(5), "overlap_seconds": 9}, "overlap_seconds"),
    ({**_tl(5), "speed": 2}, "speed: unknown field"),
    ({"segments": [{"prompt": "a", "seconds": 5, "control": {"joints": {"head": [[120, 0, 1.5, 0]]}}}]},
     "segments[0].control.joints.head[0].frame: 120 is outside the motion (frames 0..99)"),
    ({"segments": [{"prompt": "a", "seconds": 5, "control": {"joints": {"head": [[50, 0, 1.6, 0]]},
                                                             "constraints": [{"type": "below", "joint": "head",
                                                                              "axis": "y", "value": 1.4}]}}]},
     "segments[0].control.constraints[0]: contradicts the keyframe segments[0].control.joints.head frame 50"),
    ("{not json", "timeline: malformed JSON"),
    ('{"segments": ' + "[" * 100_000, "timeline: JSON is nested too deeply"),
])
def test_bad_timelines_name_the_field(bad, field):
    errors = validate_timeline(bad)
    assert errors and any(e.startswith(field) for e in errors), errors
    with pytest.raises(ValueError):
        Timeline.from_json(bad)


def test_segment_controls_move_into_global_time():
    tl = Timeline.from_json({"segments": [
        {"prompt": "walk", "seconds": 4},
        {"prompt": "wave", "frames": 60, "control": {
            "joints": {"right_wrist": [{"time": 1.0, "y": 1.5}]},
            "constraints": [{"type": "below", "joint": "head", "axis": "y", "value": 1.5, "frames": [10, None]}]}},
        {"prompt": "walk", "end": 8.5}],
        "joints": {"pelvis": [{"time": 7.5, "x": 0.5, "z": 3.0}]}})
    assert [(s.start, s.frames) for s in tl.segments] == [(0, 80), (80, 60), (140, 30)] and tl.total_frames == 170
    assert tl.joins == [80, 140]
    assert tl.joints["right_wrist"][0].frame == 100 and tl.joints["pelvis"][0].frame == 150
    c = tl.constraints[0]
    assert (c.first, c.last) == (90, 139)              # "to the end" = to the end of its segment
    target, mask = tl.targets()
    assert mask.sum() == 3 and target[100, 21, 1] == 1.5
    again = Timeline.from_json(json.loads(json.dumps(tl.to_json())))
    assert again.total_frames == tl.total_frames and again.joints == tl.joints and again.constraints == tl.constraints


def test_windows_cover_the_timeline():
    tl = Timeline.from_json(_tl(10, 1.2, 25, 23.8))
    assert tl.total_frames == MAX_TOTAL_FRAMES
    windows = plan_windows(tl)
    assert windows[0].start == 0 and windows[0].overlap == 0 and windows[-1].end == tl.total_frames
    for a, b in zip(windows, windows[1:]):
        assert b.new == a.end                          # new frames tile the motion
        assert b.overlap == tl.overlap or b.length == MIN_FRAMES
    for w in windows:
        assert MIN_FRAMES <= w.length <= MAX_FRAMES
        seg = tl.segments[w.segment]
        assert seg.start <= w.new < w.end <= seg.end and w.prompt == seg.prompt
        assert w.end - w.new >= MIN_FRAMES // 2 or w.end == seg.end  # never a sliver
    # the 1.2 s segment borrows overlap so that its window is long enough for the model
    short = [w for w in windows if w.segment == 1]
    assert len(short) == 1 and short[0].length >= MIN_FRAMES


def test_seam_measures():
    t = np.arange(200) / 20.0
    joints = np.zeros((200, 22, 3))
    joints[..., 2] = t[:, None] * 1.0
    joints[:, 0, 1] = 0.9
    joints[100:, :, 0] += 0.05                          # a 5 cm jump at frame 100
    rep = seam_report(joints, [100])
    assert rep["accel_inside_m_s2"] == pytest.approx(0.0, abs=1e-9)
    assert rep["accel_seam_m_s2"] > 1.0 and not rep["accel_within_target"]
    swing = joints * [0, 1, 1]
    swing[..., 0] = 0.1 * np.sin(2 * np.pi * t)[:, None]   # the same 1 Hz swing everywhere
    smooth = seam_report(swing, [100])
    assert 0.8 < smooth["accel_ratio"] < 1.2 and smooth["accel_within_target"]
    # the per-frame skating flags average to the official ratio
    rng = np.random.default_rng(0)
    walk = rng.normal(0, 0.02, (120, 22, 3)).cumsum(0)
    walk[..., 1] = np.abs(walk[..., 1]) * 0.5
    flags = per_frame_skating(walk)
    assert np.nanmean(flags) == pytest.approx(float(foot_skating_ratio(walk[None])[0]))


def test_heading_follows_the_body():
    pose = np.zeros((22, 3))
    pose[2], pose[1], pose[17], pose[16] = [-0.1, 0.9, 0], [0.1, 0.9, 0], [-0.2, 1.4, 0], [0.2, 1.4, 0]
    assert heading_of(pose) == pytest.approx(0.0)       # facing +z
    rot = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # yaw +90°: +z -> +x
    assert heading_of(pose @ rot.T) == pytest.approx(math.pi / 2)


# ----------------------------------------------------------------------------- generation
@pytest.fixture(scope="module")
def tiny() -> OmniControlPipeline:
    return OmniControlPipeline.random_init(device="cpu")


def test_generate_long_continues_each_window(tiny):
    """Random tiny model: the overlap frames are met (the window continues the motion so far),
    a single-axis keyframe of a later window holds in the world, progress covers the whole run,
    cancel works."""
    tl = {"segments": [{"prompt": "walk", "seconds": 6}, {"prompt": "wave", "seconds": 5}],
          "joints": {"pelvis": [{"frame": 200, "x": 0.7}]}}
    calls = []
    res = generate_long(tiny, tl, preset="fast", steps=6, progress=lambda s, n, p: calls.append((s, n, p.shape)))
    assert res.joints.shape == (1, 220, 22, 3) and np.isfinite(res.joints).all()
    assert len(res.windows) == 2 and res.windows[1].overlap == 40
    assert [c[0] for c in calls] == list(range(1, 13)) and calls[-1][1] == 12
    assert calls[0][2][1] == res.windows[0].length and calls[-1][2][1] == 220
    w1 = res.settings["windows"][1]
    assert w1["overlap_error_m"] < 0.03                # guided onto the motion so far
    assert abs(res.joints[0, 200, 0, 0] - 0.7) < 0.03  # x alone, through the world equality (fast: 1 cm tol)
    assert res.metrics[0]["num_keyframes"] == 1
    with pytest.raises(GenerationCancelled):
        generate_long(tiny, tl, preset="fast", steps=6, progress=lambda s, n, p: s < 8)
    with pytest.raises(ValueError, match="num_samples"):
        generate_long(tiny, tl, num_samples=2)


def test_timeline_contacts_move_into_global_time_and_name_their_field():
    tl = Timeline.from_json({"segments": [
        {"prompt": "walk to the chair", "seconds": 4},
        {"prompt": "sit down", "seconds": 4, "control": {"contacts": [
            {"type": "sit", "at": [1.0, 1.2], "time": [2.0, 3.9], "facing_deg": -140.19}]}}],
        "contacts": [{"type": "touch", "at": [0.5, 1.5], "frames": [10, 20], "joint": "right_wrist"}]})
    assert [(c["type"], c["frames"]) for c in tl.contacts] == [("touch", [10, 20]), ("sit", [120, 158])]
    again = Timeline.from_json(json.loads(json.dumps(tl.to_json())))
    assert again.contacts == tl.contacts
    for bad, field in [({"contacts": [{"type": "sit", "at": [1, 1], "frames": [10, 90]}]}, "contacts[0]: frames 10..90"),
                       ({"segments": [{"prompt": "a", "seconds": 4, "control": {"contacts": [
                           {"type": "lie", "at": [0, 0], "frames": [1, 2]}]}}]}, "segments[0].control.contacts[0].type"),
                       ({"contacts": [{"type": "stand", "at": [0, 1], "frames": [1, 2], "joint": "nose"}]},
                        "contacts[0].joint: unknown joint 'nose'")]:
        errors = validate_timeline({"segments": [{"prompt": "a", "seconds": 4}], **bad})
        assert any(e.startswith(field) for e in errors), errors


def test_generate_long_sits_with_the_presets_guidance(tiny):
    """A sit in the timeline's second segment: its keyframes on the chair's seat, and the window
    that holds them runs with the guidance a sit needs (the chair preset's), the first window not."""
    from omni.scene_contacts import CONTACT_GUIDANCE, SIT_PELVIS_OFFSET
    from omni.scene_library import room

    scene = room()
    tl = {"segments": [{"prompt": "walk", "seconds": 4},
                       {"prompt": "sit", "seconds": 4, "control": {"contacts": [
                           {"type": "sit", "at": [1.0, 1.2], "time": [2.0, 3.9], "facing_deg": -140.19}]}}]}
    res = generate_long(tiny, tl, preset="fast", steps=3, scene=scene)
    windows = res.settings["windows"]
    assert len(windows) == 2 and windows[0]["contact_guidance"] == {}
    assert windows[1]["contact_guidance"] == CONTACT_GUIDANCE["sit"]
    seat = scene.surface_below(1.0, 1.2).point[1] + SIT_PELVIS_OFFSET
    assert res.target_mask[120, 0].all() and res.target[120, 0, 1] == pytest.approx(seat, abs=1e-3)
    assert res.target_mask[96, 0].all() and not res.target_mask[95, 0].any()    # the 1.2 s descent
    assert res.settings["contacts"][0]["frames"] == [120, 158]
    # the paper preset keeps the official method; two kinds take the larger of each setting
    from omni.scene_contacts import contact_guidance

    assert contact_guidance(["sit"], "paper") == {} and contact_guidance(["sit", "stand"], "fast") == CONTACT_GUIDANCE["sit"]
    with pytest.raises(ValueError, match="contacts: a contact needs a scene"):
        generate_long(tiny, tl, preset="fast", steps=3)
    with pytest.raises(ValueError, match=r"contacts\[0\]: pelvis frame 120 is already keyed"):
        generate_long(tiny, {**tl, "joints": {"pelvis": [[120, 0.0, 0.9, 0.0]]}}, preset="fast", steps=3, scene=scene)


def test_thirty_second_timeline_on_the_shipped_model():
    pipe = OmniControlPipeline.from_pretrained()
    tl = {"segments": [
        {"prompt": "a man is walking at a normal pace", "seconds": 10, "probe": "walk",
         "control": {"joints": {"pelvis": [{"time": 9.0, "x": 0.2, "z": 5.0}]}}},
        {"prompt": "a man is waving his right hand", "seconds": 8, "probe": "wave_right",
         "control": {"joints": {"right_wrist": [{"time": 4.0, "y": 1.6}]}}},
        {"prompt": "a person is walking and turns to their left", "seconds": 12, "probe": "turn_left",
         "control": {"joints": {"pelvis": [{"time": 11.0, "x": -2.0, "z": 8.0}]}}}]}
    res = generate_long(pipe, tl, seed=0, preset="fast")
    assert res.joints.shape == (1, 600, 22, 3)
    errors = {e["frame"]: e["error_m"] for e in res.keyframe_errors[0]}
    assert set(errors) == {180, 280, 580} and max(errors.values()) < 0.03, errors
    seams = res.seams
    assert len(seams["joins"]) >= 2 and set(res.timeline.joins) <= set(seams["joins"])
    assert seams["accel_within_target"] and seams["skating_within_target"], seams
    assert [p["label"] for p in res.probes] == ["walk", "wave_right", "turn_left"]


def test_cli_generate_long(tmp_path, capsys):
    from omni.__main__ import main

    tl = tmp_path / "tl.json"
    tl.write_text(json.dumps({"segments": [{"prompt": "walk", "seconds": 2}, {"prompt": "wave", "seconds": 2}]}))
    out = tmp_path / "out"
    assert main(["generate-long", "--timeline", str(tl), "--out", str(out), "--random-init", "tiny",
                 "--steps", "3"]) == 0
    assert np.load(out / "motion.npy").shape == (80, 22, 3)
    assert (out / "motion.glb").read_bytes()[:4] == b"glTF" and (out / "motion.bvh").read_text().startswith("HIERARCHY")
    report = json.loads((out / "report.json").read_text())
    assert report["length"] == 80 and len(report["windows"]) == 2 and "accel_ratio" in report["seams"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_tl(40, 30)))
    assert main(["generate-long", "--timeline", str(bad), "--out", str(out), "--random-init", "tiny"]) == 2
    assert "more than the 60 s limit" in capsys.readouterr().err
