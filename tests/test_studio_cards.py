"""The timeline and scene cards of the studio: their pure helpers, and their API endpoints
(``/generate_long``, ``/validate_timeline``, ``/scene_generate``) through gradio_client on the
shared random-init studio of tests/test_app.py."""
from __future__ import annotations

import json

import numpy as np
import pygltflib
import pytest

from test_app import client  # noqa: F401  (the module-scoped gradio_client fixture)
from ui.scene_card import kept_contact_kinds, pixel_to_point, top_view
from ui.timeline import (KEEP_OUT, add_contact, add_keep_out, place_editor_keyframes, place_sketch,
                         segments_from_table, timeline_scene, timeline_text)


def test_segments_table_and_placing_editor_keyframes():
    table = [["walk forward", 4], ["", None], ["wave", "2.5"]]
    assert segments_from_table(table) == [{"prompt": "walk forward", "seconds": 4.0}, {"prompt": "wave", "seconds": 2.5}]
    with pytest.raises(ValueError, match="segment 2: seconds 'long'"):
        segments_from_table([["a", 3], ["b", "long"]])
    with pytest.raises(ValueError, match="add at least one segment"):
        segments_from_table([["", None]])
    editor = {"length": 60, "joints": {"pelvis": [{"frame": 10, "x": 0.5, "z": 1.0}, [50, 0.0, 0.9, 2.0]]}}
    text = place_editor_keyframes('{"joints": {"pelvis": [[20, 0, 0.9, 0.5]]}}', editor, 80)
    placed = json.loads(text)["joints"]["pelvis"]
    assert [k[0] if isinstance(k, list) else k["frame"] for k in placed] == [20, 90, 130]
    with pytest.raises(ValueError, match="global frame 90 already has a keyframe"):
        place_editor_keyframes(text, editor, 80)
    tl = json.loads(timeline_text(table, text, 1.5))
    assert tl["overlap_seconds"] == 1.5 and len(tl["segments"]) == 2 and len(tl["joints"]["pelvis"]) == 3
    with pytest.raises(ValueError, match="keyframes & constraints: unknown field"):
        timeline_text(table, '{"segments": []}')


def test_sketch_in_global_time_and_a_timeline_scene():
    from omni.long_motion import Timeline
    from ui.control_model import SKETCH_VERSION

    sketch = json.dumps({"version": SKETCH_VERSION, "active": "pelvis", "joints": {
        "pelvis": [{"frame": 20, "x": 0.0, "y": None, "z": 0.0}, {"frame": 120, "x": 1.0, "z": 2.0},
                   {"frame": 195, "x": 2.0, "z": 5.0}],
        "right_wrist": [{"frame": 70, "y": 1.5}]}})
    text, n = place_sketch('{"joints": {"head": [[3, null, 1.6, null]]}}', sketch, 5.0, 25.0, 600)
    joints = json.loads(text)["joints"]
    assert n == 4 and [k["frame"] for k in joints["pelvis"]] == [100, 329, 500]   # 20 -> 5 s, 195 -> 25 s
    assert joints["right_wrist"] == [{"frame": 214, "y": 1.5}] and joints["head"] == [[3, None, 1.6, None]]
    tl = Timeline.from_json({"segments": [{"prompt": "walk", "seconds": 30}], **json.loads(text)})
    assert tl.joints["pelvis"][-1].z == 5.0
    for t0, t1, match in [(20, 10, "start before end"), (0, 31, "within the timeline"), ("a", 3, "not two numbers")]:
        with pytest.raises(ValueError, match=f"sketch time range: .*{match}"):
            place_sketch("", sketch, t0, t1, 600)
    with pytest.raises(ValueError, match="draw a path first"):
        place_sketch("", json.dumps({"version": SKETCH_VERSION, "joints": {}}), 0, 3, 600)
    # the scene and its keep-out constraint travel with the timeline
    once = add_keep_out(text)
    assert json.loads(add_keep_out(once))["constraints"] == [KEEP_OUT]
    with pytest.raises(ValueError, match="malformed JSON"):
        add_keep_out("{oops")
    assert timeline_scene("none", None) is None and timeline_scene("room", None).name.startswith("room")
    with pytest.raises(ValueError, match="must be one of"):
        timeline_scene("none", "notes.txt")


def test_contacts_in_the_timeline_and_the_scene_card():
    from omni.long_motion import Timeline
    from omni.scene_contacts import contact_keyframes
    from omni.scene_library import room

    text = add_contact("", "sit", "1.0, 1.2", -140.19, None, 5.5, 7.9, 160)
    text = add_contact(text, "touch", "0.5; 1.5", None, "left_wrist", 1, 2, 160)
    contacts = json.loads(text)["contacts"]
    assert contacts == [{"type": "sit", "at": [1.0, 1.2], "time": [5.5, 7.9], "facing_deg": -140.19},
                        {"type": "touch", "at": [0.5, 1.5], "time": [1.0, 2.0], "joint": "left_wrist"}]
    tl = Timeline.from_json(timeline_text([["walk", 4], ["sit", 4]], text))
    assert [c["frames"] for c in tl.contacts] == [[110, 158], [20, 40]]
    for args, match in [(("", "sit", "one", 0, None, 1, 2, 160), "contact point: 'one'"),
                        (("", "sit", "1, 1", 0, None, 7, 9, 160), "contact: frames 140..180 must lie within 0..159"),
                        (("", "stand", "1, 1", 0, "nose", 1, 2, 160), "contact.joint: unknown joint"),
                        (("{oops", "sit", "1, 1", 0, None, 1, 2, 160), "malformed JSON")]:
        with pytest.raises(ValueError, match=match):
            add_contact(*args)
    # the scene card: a contact added from the top view keeps its guidance while its keyframes stay
    keys = contact_keyframes(room(), [{"type": "sit", "at": [1.0, 1.2], "frames": [100, 140], "facing_deg": 0}], 160)
    table = {"length": 160, "joints": {n: [{"frame": r[0], **{a: v for a, v in zip("xyz", r[1:]) if v is not None}}
                                           for r in rows] for n, rows in keys.items()}}
    added = [{"type": "sit", "keys": keys}]
    assert kept_contact_kinds(added, table) == ["sit"]
    table["joints"]["pelvis"] = table["joints"]["pelvis"][:-1]          # one of its keyframes deleted
    assert kept_contact_kinds(added, table) == []
    table["joints"]["pelvis"] = [{**k, "y": k["y"] + 0.1} if k.get("y") else k
                                 for k in json.loads(json.dumps(table["joints"]["pelvis"]))]
    assert kept_contact_kinds(added, table) == [] and kept_contact_kinds(None, table) == []


def test_top_view_maps_pixels_to_metres():
    from omni.scene_library import room

    scene = room()
    img, meta = top_view(scene)
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    # the pixel under the chair's seat centre maps back to it, and is drawn as a surface
    col, row = (1.0 - meta["x0"]) / meta["res"], (meta["z1"] - 1.2) / meta["res"]
    x, z = pixel_to_point(meta, col, row)
    assert (x, z) == pytest.approx((1.0, 1.2), abs=0.01)
    assert img[int(row), int(col)].sum() > 3 * 60          # lit: a surface at seat height


def test_generate_long_endpoint(client):  # noqa: F811
    tl = {"segments": [{"prompt": "a person walks", "seconds": 2}, {"prompt": "a person waves", "seconds": 2}],
          "joints": {"pelvis": [{"time": 3.5, "x": 0.3, "z": 1.0}]}}
    glb, bvh, report = client.predict(json.dumps(tl), 0, "fast", api_name="/generate_long")
    rep = json.loads(report)
    assert rep["status"] == "done" and rep["length_frames"] == 80
    assert rep["settings"]["seams"]["joins"] and len(rep["settings"]["windows"]) == 2
    assert rep["metrics"][0]["num_keyframes"] == 1
    gl = pygltflib.GLTF2().load(glb)
    assert gl.accessors[gl.animations[0].samplers[0].input].count == 80
    assert open(bvh).read().startswith("HIERARCHY")
    ok = json.loads(client.predict(json.dumps(tl), api_name="/validate_timeline"))
    assert ok == {"ok": True, "errors": [], "seconds": 4.0}
    bad = json.loads(client.predict(json.dumps({"segments": [{"prompt": "x" * 10_000, "seconds": 70}]}),
                                    api_name="/validate_timeline"))
    assert not bad["ok"] and bad["errors"][0].startswith("segments[0].prompt: 10000 characters")
    with pytest.raises(Exception, match="more than the 60 s limit"):
        client.predict(json.dumps({"segments": [{"prompt": "a", "seconds": 40}, {"prompt": "b", "seconds": 30}]}),
                       0, "fast", api_name="/generate_long")


def test_generate_long_endpoint_in_a_scene(client, tmp_path):  # noqa: F811
    """/generate_long takes a scene: an example name or an uploaded mesh, validated as /scene_generate's."""
    import trimesh
    from gradio_client import handle_file

    tl = {"segments": [{"prompt": "a person walks", "seconds": 2}, {"prompt": "a person waves", "seconds": 2}],
          "constraints": [{"type": "no_penetration", "joints": "all", "radius": 0.02}]}
    glb, bvh, report = client.predict(json.dumps(tl), 0, "fast", None, "room", api_name="/generate_long")
    rep = json.loads(report)
    assert rep["status"] == "done" and rep["length_frames"] == 80 and rep["settings"]["scene"] == "room"
    assert {"frames_penetrating", "max_depth_m"} <= set(rep["settings"]["penetration"])
    assert rep["settings"]["constraint_report"][0][0]["type"] == "no_penetration"
    assert {"scene_chair_seat", "scene_walls", "pelvis"} <= {n.name for n in pygltflib.GLTF2().load(glb).nodes}
    # an uploaded mesh: a 1 m box standing 3 m ahead, its one part merged into the GLB
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    box.apply_translation((0.0, 0.5, 3.0))
    mesh = tmp_path / "crate.obj"
    box.export(mesh)
    glb, _, report = client.predict(json.dumps(tl), 0, "fast", handle_file(str(mesh)), "", api_name="/generate_long")
    assert json.loads(report)["settings"]["scene"] == "crate"
    assert any(n.name.startswith("scene_") for n in pygltflib.GLTF2().load(glb).nodes)
    bad = tmp_path / "notes.obj"
    bad.write_text("not a mesh at all")
    for scene, example, match in [(handle_file(str(bad)), "", "notes.obj: contains no triangle mesh"),
                                  (None, "castle", "example: 'castle' is not one of room, low_doorway, stairs"),
                                  (handle_file(str(mesh)), "room", "not both"),
                                  (None, "", "no_penetration needs a scene")]:
        with pytest.raises(Exception, match=match):
            client.predict(json.dumps(tl), 0, "fast", scene, example, api_name="/generate_long")
    # a sit in the timeline: the window holding it runs with the chair preset's guidance
    from omni.scene_contacts import CONTACT_GUIDANCE

    sit = {"segments": tl["segments"], "contacts": [{"type": "sit", "at": [1.0, 1.2], "time": [3.5, 3.9],
                                                      "facing_deg": -140.19, "descent_s": 0.5}]}
    rep = json.loads(client.predict(json.dumps(sit), 0, "fast", None, "room", api_name="/generate_long")[2])
    assert [w["contact_guidance"] for w in rep["settings"]["windows"]] == [{}, CONTACT_GUIDANCE["sit"]]
    assert rep["metrics"][0]["num_keyframes"] > 50                   # the sit's keyframes on the seat
    # the server keeps serving: the old three-argument call runs on an empty floor
    plain = {"segments": tl["segments"]}
    rep = json.loads(client.predict(json.dumps(plain), 0, "fast", api_name="/generate_long")[2])
    assert rep["status"] == "done" and "scene" not in rep["settings"]


def test_scene_generate_endpoint(client, tmp_path):  # noqa: F811
    control = {"joints": {"pelvis": [[40, 1.0, 0.58, 1.2]]},
               "constraints": [{"type": "no_penetration", "joints": "all", "radius": 0.02}]}
    glb, report = client.predict(None, "room", "a person walks to the chair", json.dumps(control), 3.0, 1, "fast",
                                 api_name="/scene_generate")
    rep = json.loads(report)
    assert rep["settings"]["scene"]["name"] == "room" and "frames_penetrating" in rep["settings"]["penetration"]
    assert rep["settings"]["constraint_report"][0][0]["type"] == "no_penetration"
    names = {n.name for n in pygltflib.GLTF2().load(glb).nodes}
    assert {"scene_chair_seat", "scene_walls", "pelvis"} <= names
    bad = tmp_path / "notes.obj"
    bad.write_text("not a mesh at all")
    from gradio_client import handle_file

    with pytest.raises(Exception, match="notes.obj: contains no triangle mesh"):
        client.predict(handle_file(str(bad)), "", "walk", "", 3.0, 1, "fast", api_name="/scene_generate")
    with pytest.raises(Exception, match="no_penetration needs a scene|choose an example"):
        client.predict(None, "", "walk", json.dumps(control), 3.0, 1, "fast", api_name="/scene_generate")
