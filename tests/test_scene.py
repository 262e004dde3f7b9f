"""Scenes: loading (GLB / OBJ / PLY) and refusing bad files, exact and gridded signed distance,
surfaces and contact helpers, the GLB merge, the shipped example scenes and presets, and the
issue's test — the chair preset puts the pelvis on the seat (±3 cm) without the legs entering
the chair."""
from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess

import numpy as np
import pygltflib
import pytest
import torch
import trimesh

from conftest import ROOT
from omni.export import write_glb
from omni.scene import Scene
from omni.motion.skeleton import FPS
from omni.scene_contacts import (CONTACT_GUIDANCE, SIT_DESCENT_SECONDS, SIT_PELVIS_OFFSET, SIT_STAND_KNEE_HEIGHT,
                                 STAND_FOOT_OFFSET, SIT_START_PELVIS_HEIGHT, TOUCH_OFFSET, contact_keyframes, sit_on,
                                 touch)
from omni.scene_library import EXAMPLE_SCENES, SEAT_HEIGHT, _box
from omni.scene_presets import SCENES_DIR, load_scene_preset, load_scene_presets

VALIDATOR = ROOT / ".cache" / "node" / "node_modules" / "gltf-validator"
LEGS = ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_foot", "right_foot")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def shipped():
    """The shipped model, loaded once for this module's tests on it."""
    from omni.pipeline import OmniControlPipeline

    return OmniControlPipeline.from_pretrained()


@pytest.fixture(scope="module")
def room() -> Scene:
    return Scene.load(SCENES_DIR / "room.glb")


def _box_scene(lo=(0.0, 0.0, 0.0), hi=(1.0, 0.5, 2.0)) -> Scene:
    return Scene.from_parts([("box", _box(lo, hi))], "box")


# ----------------------------------------------------------------------------- loading
@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb"])
def test_load_formats(tmp_path, suffix):
    mesh = trimesh.creation.box(extents=(0.8, 0.4, 0.6))
    mesh.apply_translation((1.0, 0.2, 2.0))
    path = tmp_path / f"crate{suffix}"
    mesh.export(path)
    scene = Scene.load(path)
    lo, hi = scene.bounds
    np.testing.assert_allclose(lo, [0.6, 0.0, 1.7], atol=1e-6)
    np.testing.assert_allclose(hi, [1.4, 0.4, 2.3], atol=1e-6)
    assert scene.name == "crate" and len(scene.faces) == 12


def test_bad_scene_files_are_refused(tmp_path):
    def refused(path, match, **kw):
        with pytest.raises(ValueError, match=match):
            Scene.load(path, **kw)

    (tmp_path / "empty.obj").write_bytes(b"")
    refused(tmp_path / "empty.obj", "empty.obj: the file is empty")
    (tmp_path / "notes.obj").write_text("these are my notes, not a mesh\n")
    refused(tmp_path / "notes.obj", "notes.obj: contains no triangle mesh")
    (tmp_path / "junk.glb").write_bytes(b"\x00\x01garbage" * 10)
    refused(tmp_path / "junk.glb", "junk.glb: not a readable mesh file")
    refused(tmp_path / "model.fbx", "must be one of .glb")
    refused(tmp_path / "missing.obj", "missing.obj: file not found")
    big = trimesh.creation.icosphere(subdivisions=4)
    big.export(tmp_path / "big.ply")
    refused(tmp_path / "big.ply", "is more than the", max_bytes=10_000)
    open_box = trimesh.creation.box()
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)    # one triangle missing: a hole
    open_box.export(tmp_path / "open.obj")
    refused(tmp_path / "open.obj", "open.obj: part .* is not a closed, manifold surface")
    cm = trimesh.creation.box(extents=(80, 45, 60))
    cm.export(tmp_path / "centimetres.obj")
    refused(tmp_path / "centimetres.obj", "centimetres or z-up")


def test_inward_winding_is_turned_out():
    v, f = _box((0, 0, 0), (1, 1, 1))
    scene = Scene.from_parts([("inside_out", (v, f[:, ::-1]))])
    assert scene.signed_distance(np.array([[0.5, 0.5, 0.5]]))[0] == pytest.approx(-0.5)


# ----------------------------------------------------------------------------- distances
def test_exact_signed_distance_of_a_box():
    scene = _box_scene()
    pts = np.array([[0.5, 0.25, 1.0], [0.5, 0.9, 1.0], [1.3, 0.25, 2.4], [0.1, 0.25, 1.0], [-0.3, -0.4, 1.0]])
    expect = [-0.25, 0.4, 0.5, -0.1, 0.5]
    np.testing.assert_allclose(scene.signed_distance(pts), expect, atol=1e-9)


def test_grid_matches_the_exact_distance(room):
    grid = room.sdf_grid()
    rng = np.random.default_rng(0)
    lo, hi = room.bounds
    pts = rng.uniform(lo, hi, (1500, 3))
    exact = room.signed_distance(pts)
    near = np.abs(exact) < 0.3
    got = grid.query(torch.tensor(pts)).numpy()
    err = np.abs(got - exact)[near & (exact > 0)]      # outside: where the guidance pushes from
    assert np.percentile(err, 99) < 1.5 * grid.pitch and err.max() < 2 * grid.pitch
    # differentiable: the gradient points away from the surface
    p = torch.tensor([[1.0, SEAT_HEIGHT + 0.05, 1.2]], requires_grad=True)
    grid.query(p).sum().backward()
    assert p.grad[0, 1] > 0.5


def test_surfaces_and_contacts(room):
    seat = room.surface_below(1.0, 1.2)
    assert seat.part == "chair_seat" and seat.point[1] == pytest.approx(SEAT_HEIGHT)
    assert room.surface_below(1.0, 1.2, y_from=0.3) is None        # nothing under the seat but floor
    assert room.surface_below(0.0, 0.0) is None
    keys = sit_on(room, 1.0, 1.2, [100, 110], facing_deg=0.0, descent_frames=0)
    assert keys["pelvis"][0] == pytest.approx([100, 1.0, SEAT_HEIGHT + SIT_PELVIS_OFFSET, 1.2])
    assert keys["left_knee"][0][3] > 1.5 and keys["left_knee"][0][1] > keys["right_knee"][0][1]
    assert keys["left_foot"][0][2] == pytest.approx(STAND_FOOT_OFFSET) and keys["left_foot"][0][3] > 1.6
    assert keys["left_hip"][0][1] > keys["right_hip"][0][1]            # facing +z: left is +x
    # The descent: the pelvis eases from walking height in front of the seat down onto it over
    # SIT_DESCENT_SECONDS before the first seated frame, never faster than a person sits down.
    keys = sit_on(room, 1.0, 1.2, list(range(100, 111)), facing_deg=0.0, every=1)
    path = np.array([r for r in keys["pelvis"] if r[0] < 100], float)
    assert len(path) == round(SIT_DESCENT_SECONDS * FPS) and path[0, 0] == 100 - len(path)
    assert path[0, 2] == pytest.approx(SIT_START_PELVIS_HEIGHT) and path[0, 3] > 1.2 + 0.2   # walking height, in front
    heights = np.concatenate([path[:, 2], [SEAT_HEIGHT + SIT_PELVIS_OFFSET]])
    assert (np.diff(heights) <= 0).all() and np.abs(np.diff(heights)).max() * FPS < 0.5      # m/s
    assert [r[0] for r in keys["left_foot"]] == list(range(100 - len(path), 111))           # planted all along
    # the knees keep their standing height on the way down (keyed in height only; unkeyed, they
    # bent into a kneel 0.2 m over the floor before the seat), then the seated pose's
    knee = {r[0]: r for r in keys["left_knee"]}
    down = [knee[f] for f in path[:, 0].astype(int)]
    assert all(r[1] is None and r[3] is None for r in down) and knee[100][1] is not None
    assert down[0][2] == pytest.approx(SIT_STAND_KNEE_HEIGHT)
    assert min(r[2] for r in down) >= SIT_STAND_KNEE_HEIGHT - 1e-6 and max(r[2] for r in down) <= knee[100][2] + 1e-6
    head, pelvis = ({r[0]: r[2] for r in keys[name]} for name in ("head", "pelvis"))
    assert head[110] - pelvis[110] > head[90] - pelvis[90]                                  # leans in, sits upright
    y_only = sit_on(room, 1.0, 1.2, [30, 40], descent_frames=10)                             # no facing: height only
    assert y_only["pelvis"][0][1] is None and y_only["pelvis"][0][3] is None and set(y_only) == {"pelvis"}
    assert sit_on(room, 1.0, 1.2, [5, 10])["pelvis"][0][0] == 0                               # cut short at frame 0
    table = touch(room, [-1.0, 2.2], [50])["right_wrist"][0]
    assert table[1:] == pytest.approx([-1.0, 0.76 + TOUCH_OFFSET, 2.2])
    wall = touch(room, [0.0, 1.0, 3.8], [60], joint="left_wrist")["left_wrist"][0]   # the wall ahead: z = 4
    assert wall[1:] == pytest.approx([0.0, 1.0, 4.0 - TOUCH_OFFSET])
    stairs = EXAMPLE_SCENES["stairs"]()
    rows = contact_keyframes(stairs, [{"type": "stand", "at": [0.0, 1.35], "frames": [10, 14], "joint": "left_foot"},
                                      {"type": "stand", "at": [0.0, 1.65], "time": [1.0, 1.0], "joint": "right_foot"}], 40)
    assert [r[0] for r in rows["left_foot"]] == [10, 12, 14] and rows["left_foot"][0][2] == pytest.approx(0.15 + STAND_FOOT_OFFSET)
    assert rows["right_foot"] == [[20, 0.0, pytest.approx(0.30 + STAND_FOOT_OFFSET), 1.65]]
    for bad, match in [({"type": "sit", "at": [0.0, 0.0], "frames": [0, 5]}, "contacts\\[0\\]: sit: there is nothing"),
                       ({"type": "lean", "at": [0, 0], "frames": [0, 5]}, "contacts\\[0\\].type"),
                       ({"type": "sit", "at": [1.0, 1.2], "frames": [30, 5]}, "contacts\\[0\\]: frames"),
                       ({"type": "sit", "at": [1.0], "frames": [0, 5]}, "contacts\\[0\\].at"),
                       ({"type": "sit", "at": [1.0, 1.2], "frames": [9, 20], "descent_s": -1}, "contacts\\[0\\].descent_s"),
                       ({"type": "touch", "at": [1.0, 1.2], "frames": [9, 20], "descent_s": 1}, "only a sit")]:
        with pytest.raises(ValueError, match=match):
            contact_keyframes(room, [bad], 40)


# ----------------------------------------------------------------------------- export + shipped files
def test_shipped_scenes_are_what_the_library_builds():
    for name, build in EXAMPLE_SCENES.items():
        built, shipped = build(), Scene.load(SCENES_DIR / f"{name}.glb")
        assert shipped.fingerprint != "" and len(shipped.faces) == len(built.faces)
        np.testing.assert_allclose(np.sort(shipped.vertices, 0), np.sort(built.vertices, 0), atol=1e-6)
        assert {p.name for p in shipped.parts} == {p.name for p in built.parts}


def test_motion_glb_carries_the_scene(tmp_path, room):
    joints = np.zeros((30, 22, 3), np.float32)
    joints[..., 1] = np.linspace(0.1, 1.6, 22)
    joints[..., 2] = np.linspace(0, 1, 30)[:, None]
    path = write_glb(tmp_path / "m.glb", joints, scene=room)
    gl = pygltflib.GLTF2().load(str(path))
    names = {n.name for n in gl.nodes}
    assert {"scene_chair_seat", "scene_walls", "pelvis", "floor"} <= names
    if shutil.which("node") and VALIDATOR.is_dir():   # the Khronos validator, as tests/test_glb.py
        from test_glb import _VALIDATE_JS

        script = tmp_path / "validate.js"
        script.write_text(_VALIDATE_JS)
        out = subprocess.run(["node", str(script), str(VALIDATOR), str(path)], capture_output=True, text=True, timeout=60)
        assert json.loads(out.stdout)["numErrors"] == 0, out.stdout


def test_scene_presets_load_and_resolve(room):
    presets = {p.name: p for p in load_scene_presets()}
    assert {"scene_chair_sit", "scene_armrest", "scene_low_ceiling", "scene_stairs_up"} <= set(presets)
    chair = presets["scene_chair_sit"]
    spec = chair.control_spec(room)
    assert spec.length == 196 and {"pelvis", "left_knee", "right_knee"} <= set(spec.joints)
    seated = {k.frame: k.y for k in spec.joints["pelvis"]}
    assert seated[110] == pytest.approx(SEAT_HEIGHT + SIT_PELVIS_OFFSET) and seated[86] == pytest.approx(SIT_START_PELVIS_HEIGHT)
    assert any(c.type == "no_penetration" for c in spec.constraints)
    assert not any(c.type == "no_penetration" for c in chair.control_spec(room, scene_terms=False).constraints)
    with pytest.raises(ValueError, match="not found"):
        load_scene_preset("no_such_preset")


# ----------------------------------------------------------------------------- on the shipped model
def test_chair_preset_sits_on_the_seat_without_entering_the_chair(room, shipped):
    from omni.motion.skeleton import JOINT_INDEX

    pipe = shipped
    preset = load_scene_preset("chair_sit")
    res = preset.generate(pipe, scene=room)
    j = res.joints[0]
    seat = room.surface_below(1.0, 1.2).point
    sat = j[115:191, 0]                                    # settled on the seat
    np.testing.assert_allclose(sat[:, [0, 2]], np.broadcast_to(seat[[0, 2]], (len(sat), 2)), atol=0.03)
    np.testing.assert_allclose(sat[:, 1] - seat[1], SIT_PELVIS_OFFSET, atol=0.03)
    # a person lowering themselves, not a drop: from 5 cm under walking height to the seat in
    # >= 0.5 s, the pelvis never sinking faster than 0.7 m/s (before the descent keys: 38 cm in 5 frames)
    down = (np.flatnonzero(j[:, 0, 1] < SIT_START_PELVIS_HEIGHT - 0.05)[0],
            np.flatnonzero(j[:, 0, 1] < seat[1] + SIT_PELVIS_OFFSET + 0.03)[0])
    assert (down[1] - down[0]) / FPS >= 0.5, down
    assert np.diff(j[:, 0, 1]).min() * FPS > -0.7
    # no pop where the descent starts (frame 86): the pelvis does not rise first, and its vertical
    # acceleration there stays within 3x what the walk before it does (95th percentile). Keyed
    # from a straight-legged 0.95 m the pelvis rose at 0.6 m/s and its acceleration was 5.1x.
    start = 110 - round(SIT_DESCENT_SECONDS * FPS)
    y = j[:, 0, 1].astype(np.float64)
    accel = np.abs(np.diff(y, 2)) * FPS * FPS                       # [t - 1]: frame t
    near, walk = accel[start - 7:start + 6], accel[:start - 10]
    assert near.max() <= 3.0 * np.percentile(walk, 95), (near.max(), np.percentile(walk, 95))
    assert np.diff(y)[start - 6:start + 6].max() * FPS < 0.35
    legs = j[:, [JOINT_INDEX[n] for n in LEGS]]
    sd = room.signed_distance(legs.reshape(-1, 3)).reshape(legs.shape[:2])
    assert (sd >= 0).all(), float(sd.min())
    # the body's 3 cm clearance may be grazed (a seated elbow beside the armrest), never used up
    assert all(r["max_depth_m"] < 0.02 for r in res.constraint_report[0]), res.constraint_report[0]


def _chair_script():
    spec = importlib.util.spec_from_file_location("make_chair_preset", ROOT / "scripts" / "make_chair_preset.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_gallery_chair_preset_is_the_scripts_sit():
    """examples/walk_to_chair_sit.json is what scripts/make_chair_preset.py writes: the official
    demo's seat point (pelvis at 1.0, 0.58, 1.2 from frame 90) keyed as a whole sit, with a sit's
    guidance."""
    from omni.preset_file import load_preset_file

    shipped = json.loads((ROOT / "examples" / "walk_to_chair_sit.json").read_text())
    assert shipped == json.loads(json.dumps(_chair_script().chair_preset()))
    preset = load_preset_file(ROOT / "examples" / "walk_to_chair_sit.json")
    assert preset.overrides == CONTACT_GUIDANCE["sit"] and preset.overrides_for("paper") == {}
    seated = {k.frame: (k.x, k.y, k.z) for k in preset.control.joints["pelvis"]}
    assert seated[90] == pytest.approx((1.0, 0.58, 1.2)) and seated[195] == pytest.approx((1.0, 0.58, 1.2))
    assert {"left_knee", "right_knee", "left_foot", "right_foot", "head"} <= set(preset.control.joints)


def test_gallery_chair_preset_sits_down_and_stays_seated(shipped):
    """The shipped model on the gallery's chair preset (as the studio and CLI run it): a person
    lowering themselves over about a second, knees never down in a kneel, seated to the end with
    still feet and rigid bones. With the pelvis keys alone it dropped 0.37 m in 4 frames, the
    knees went to 0.2 m and it stood up again at frame 110."""
    from omni.motion.skeleton import JOINT_INDEX
    from omni.preset_file import load_preset_file

    p = load_preset_file(ROOT / "examples" / "walk_to_chair_sit.json")
    res = shipped.generate(p.prompt, control=p.control, length=p.length, seed=p.seed, preset=p.preset,
                           foot_cleanup=True, **p.overrides)
    j, m = res.joints[0], res.metrics[0]
    y = j[:, 0, 1]
    np.testing.assert_allclose(j[92:, 0], np.broadcast_to([1.0, 0.58, 1.2], (len(j) - 92, 3)), atol=0.03)
    down = (np.flatnonzero(y < SIT_START_PELVIS_HEIGHT - 0.05)[0], np.flatnonzero(y < 0.58 + 0.03)[0])
    assert (down[1] - down[0]) / FPS >= 0.5 and np.diff(y).min() * FPS > -0.7, down
    knees = j[:, [JOINT_INDEX["left_knee"], JOINT_INDEX["right_knee"]], 1]
    assert knees.min() > 0.4, knees.min()
    toes = j[95:, [JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]]]
    assert np.linalg.norm(np.diff(toes, axis=0), axis=-1).max() * FPS < 0.2     # seated feet stay put
    assert m["bone_length_cv"] < 0.02 and m["max_error_m"] < 0.03, m


def test_cli_generate_scene(tmp_path, capsys):
    from omni.__main__ import main

    out = tmp_path / "out"
    assert main(["generate-scene", "--preset", "low_ceiling", "--out", str(out), "--random-init", "tiny",
                 "--steps", "3"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["scene"]["name"] == "low_doorway" and "frames_penetrating" in report["penetration"]
    assert len(report["constraint_report"][0]) == 3
    names = {n.name for n in pygltflib.GLTF2().load(str(out / "motion.glb")).nodes}
    assert "scene_low_ceiling" in names
    assert "penetration:" in capsys.readouterr().out
    bad = tmp_path / "bad.obj"
    bad.write_text("not a mesh")
    assert main(["generate-scene", "--scene", str(bad), "--text", "walk", "--out", str(out), "--random-init", "tiny"]) == 2
    assert "bad.obj: contains no triangle mesh" in capsys.readouterr().err


def test_a_contact_inside_a_clearance_is_a_conflict():
    """A foot keyed 2 cm over a tread cannot also keep 3 cm clear of the mesh: reported, not run."""
    from omni.constraints import ConstraintSet
    from omni.control import ControlSpec
    from omni.pipeline import OmniControlPipeline

    stairs = EXAMPLE_SCENES["stairs"]()
    keys = contact_keyframes(stairs, [{"type": "stand", "at": [0.0, 1.35], "frames": [10, 12], "joint": "left_foot"}], 40)
    spec = ControlSpec.from_json({"length": 40, "joints": keys,
                                  "constraints": [{"type": "no_penetration", "joints": "all", "radius": 0.03}]})
    errors = ConstraintSet(spec.constraints, scene=stairs).scene_conflicts(spec.keyframes())
    assert errors and errors[0].startswith("constraints[0]: contradicts the keyframe joints.left_foot frame 10")
    with pytest.raises(ValueError, match="inside the 3.0 cm clearance"):
        OmniControlPipeline.random_init().generate("walk", control=spec, constraints=ConstraintSet((), scene=stairs),
                                                   preset="fast", steps=2)
