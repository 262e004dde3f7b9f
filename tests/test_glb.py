"""GLB exporter: the skinned rig (pygltflib: skin, inverse bind matrices, channels, FK of the file),
animation timing, validation, Khronos validator."""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from conftest import ROOT
from omni.export import write_glb, write_npy
from omni.motion.skeleton import JOINT_NAMES, PARENTS
from tpose import assert_tpose

VALIDATOR = ROOT / ".cache" / "node" / "node_modules" / "gltf-validator"
NODE = shutil.which("node")
# Reads a GLB path, prints the validator's JSON report (issues only).
_VALIDATE_JS = """
const fs = require('fs');
const v = require(process.argv[2]);
v.validateBytes(new Uint8Array(fs.readFileSync(process.argv[3])), {maxIssues: 50})
  .then(r => { console.log(JSON.stringify(r.issues)); })
  .catch(e => { console.error(e); process.exit(2); });
"""


def _motion(T: int = 40) -> np.ndarray:
    """A stick figure walking forward along +z with a swinging right wrist: (T, 22, 3)."""
    rng = np.random.default_rng(0)
    rest = np.zeros((22, 3))
    for j in range(1, 22):
        rest[j] = rest[PARENTS[j]] + rng.normal(0, 0.12, 3)
    rest[:, 1] += 0.9
    t = np.arange(T)[:, None]
    joints = np.repeat(rest[None], T, 0)
    joints[:, :, 2] += 0.05 * t
    joints[:, 21, 0] += 0.2 * np.sin(t[:, 0] / 4)
    return joints.astype(np.float32)


def _targets(T: int) -> tuple[np.ndarray, np.ndarray]:
    target = np.zeros((T, 22, 3), np.float32)
    mask = np.zeros((T, 22, 3), bool)
    target[10, 0] = [0.0, 0.9, 0.5]; mask[10, 0] = True
    target[30, 21, 1] = 1.4; mask[30, 21, 1] = True          # y only (low ceiling style)
    target[T - 1, 15] = [0.1, 1.6, 2.0]; mask[T - 1, 15] = True
    return target, mask


def _read(gl: pygltflib.GLTF2, acc_i: int) -> np.ndarray:
    """An accessor's data as (count, components) (float32, or the integer type it stores)."""
    acc = gl.accessors[acc_i]
    view = gl.bufferViews[acc.bufferView]
    n = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
    dtype = {pygltflib.FLOAT: np.float32, pygltflib.UNSIGNED_SHORT: np.uint16,
             pygltflib.UNSIGNED_INT: np.uint32}[acc.componentType]
    return np.frombuffer(gl.binary_blob(), dtype, acc.count * n, view.byteOffset).reshape(acc.count, n)


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """glTF quaternions (T, 4) as (x, y, z, w) -> rotation matrices (T, 3, 3)."""
    x, y, z, w = q.T
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                     2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                     2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1).reshape(-1, 3, 3)


def _joint_world(gl: pygltflib.GLTF2, T: int) -> np.ndarray:
    """World 4x4 transforms (T, 22, 4, 4) of the joint nodes, by evaluating the file's own node
    TRS and animation channels (one key per frame) down the hierarchy."""
    names = [n.name for n in gl.nodes]
    idx = {n: i for i, n in enumerate(names)}
    (anim,) = gl.animations
    track = {(c.target.node, c.target.path): _read(gl, anim.samplers[c.sampler].output) for c in anim.channels}
    world = np.zeros((T, 22, 4, 4))
    for j, name in enumerate(JOINT_NAMES):
        node = gl.nodes[idx[name]]
        local = np.tile(np.eye(4), (T, 1, 1))
        local[:, :3, 3] = track.get((idx[name], "translation"), np.array([node.translation or [0, 0, 0]]))
        local[:, :3, :3] = _quat_matrix(track.get((idx[name], "rotation"), np.array([node.rotation or [0, 0, 0, 1]])))
        world[:, j] = local if j == 0 else world[:, PARENTS[j]] @ local
    return world


def test_rig_structure_and_duration(tmp_path: Path) -> None:
    T, fps = 40, 20
    joints = _motion(T)
    target, mask = _targets(T)
    path = write_glb(tmp_path / "m.glb", joints, target, mask, fps=fps)
    gl = pygltflib.GLTF2().load(str(path))
    names = [n.name for n in gl.nodes]
    for name in JOINT_NAMES:
        assert names.count(name) == 1, name
    # hierarchy follows PARENTS, under the OmniControl root
    idx = {n: i for i, n in enumerate(names)}
    for j in range(1, 22):
        assert idx[JOINT_NAMES[j]] in gl.nodes[idx[JOINT_NAMES[PARENTS[j]]]].children
    assert idx["pelvis"] in gl.nodes[idx["OmniControl"]].children
    assert not any(n.startswith("bone_") for n in names)     # no puppet of stretched cylinders any more
    assert sorted(n for n in names if n.startswith("target_")) == sorted(
        ["target_pelvis_f10", "target_right_wrist_f30", "target_head_f39"])
    assert "floor" in names
    # The skin: 22 joints in JOINT_NAMES order, the pelvis as skeleton root, on a root-level body node.
    (skin,) = gl.skins
    assert skin.joints == [idx[n] for n in JOINT_NAMES] and skin.skeleton == idx["pelvis"]
    body = gl.nodes[idx["body"]]
    assert body.skin == 0 and idx["body"] in gl.scenes[0].nodes
    assert {"JOINTS_0", "WEIGHTS_0"} <= {k for k, v in vars(gl.meshes[body.mesh].primitives[0].attributes).items()
                                        if v is not None}
    for prim in gl.meshes[body.mesh].primitives:
        w = _read(gl, prim.attributes.WEIGHTS_0)
        np.testing.assert_allclose(w.sum(1), 1.0, atol=1e-6)
        assert _read(gl, prim.attributes.JOINTS_0).max() < 22
    # Channels: a rotation on every joint, a translation on the pelvis (+ bones that change length).
    (anim,) = gl.animations
    paths = [(names[c.target.node], c.target.path) for c in anim.channels]
    assert sorted(n for n, p in paths if p == "rotation") == sorted(JOINT_NAMES)
    assert ("pelvis", "translation") in paths
    assert any(p == "scale" and n.startswith("target_") for n, p in paths)   # markers pulse
    t_acc = gl.accessors[anim.samplers[0].input]
    assert t_acc.count == T
    assert t_acc.max[0] == pytest.approx((T - 1) / fps)
    # The rotations + translations reproduce the world joint positions through the hierarchy.
    world = _joint_world(gl, T)
    np.testing.assert_allclose(world[:, :, :3, 3], joints, atol=1e-4)
    # Bind pose: IBM_j inverts joint j's rest world transform; skinning moves bind[j] onto joint j.
    ibm = _read(gl, skin.inverseBindMatrices).reshape(22, 4, 4).transpose(0, 2, 1)   # column-major
    rest = gl.nodes[idx["pelvis"]]
    assert rest.rotation in (None, [0.0, 0.0, 0.0, 1.0])
    bind = -ibm[:, :3, 3]
    assert bind[:, 1].min() == pytest.approx(0.0, abs=1e-6)        # bind pose stands on the floor
    skinned = np.einsum("tjab,jbc,jc->tja", world, ibm, np.concatenate([bind, np.ones((22, 1))], 1))
    np.testing.assert_allclose(skinned[..., :3], joints, atol=1e-4)
    # The y-only marker keeps the joint's own x/z at that frame and the target's y.
    node = gl.nodes[idx["target_right_wrist_f30"]]
    np.testing.assert_allclose(node.translation, [joints[30, 21, 0], 1.4, joints[30, 21, 2]], atol=1e-6)


def test_rigid_motion_animates_rotations_only(tmp_path: Path) -> None:
    """A take with rigid bones needs no translation but the root's: a rig that retargets."""
    from omni.io.bvh_writer import solve_pose

    loose = _motion(30)
    pose = solve_pose(loose)
    # Rebuild the take from its own rotations on the fixed rest skeleton: every bone rigid.
    joints = np.zeros_like(loose, dtype=np.float64)
    rot = np.zeros((30, 22, 3, 3))
    for j in range(22):
        rot[:, j] = pose.local_rot[j] if j == 0 else rot[:, PARENTS[j]] @ pose.local_rot[j]
        joints[:, j] = loose[:, 0] if j == 0 else joints[:, PARENTS[j]] + rot[:, PARENTS[j]] @ pose.offsets[j]
    gl = pygltflib.GLTF2().load(str(write_glb(tmp_path / "r.glb", joints.astype(np.float32), floor=False)))
    names = [n.name for n in gl.nodes]
    (anim,) = gl.animations
    assert [names[c.target.node] for c in anim.channels if c.target.path == "translation"] == ["pelvis"]
    assert "floor" not in names and not any(n.startswith("target_") for n in names)
    np.testing.assert_allclose(_joint_world(gl, 30)[:, :, :3, 3], joints, atol=1e-4)


def test_nearly_rigid_bones_get_rotations_only_within_7mm(tmp_path: Path) -> None:
    """Bones that drift by well under a millimetre: the rig keeps rotation channels only (plus the
    root's translation), and FK of the file stays within the documented 7 mm."""
    from omni.io.bvh_writer import solve_pose

    loose = _motion(30)
    pose = solve_pose(loose)
    rng = np.random.default_rng(1)
    joints = np.zeros((30, 22, 3))
    rot = np.zeros((30, 22, 3, 3))
    for j in range(22):
        rot[:, j] = pose.local_rot[j] if j == 0 else rot[:, PARENTS[j]] @ pose.local_rot[j]
        if j:
            offset = pose.offsets[j] * (1 + rng.uniform(-1, 1, (30, 1)) * 0.4e-3 / np.linalg.norm(pose.offsets[j]))
            joints[:, j] = joints[:, PARENTS[j]] + np.einsum("tab,tb->ta", rot[:, PARENTS[j]], offset)
        else:
            joints[:, 0] = loose[:, 0]
    gl = pygltflib.GLTF2().load(str(write_glb(tmp_path / "n.glb", joints.astype(np.float32))))
    names = [n.name for n in gl.nodes]
    (anim,) = gl.animations
    assert [names[c.target.node] for c in anim.channels if c.target.path == "translation"] == ["pelvis"]
    err = np.linalg.norm(_joint_world(gl, 30)[:, :, :3, 3] - joints, axis=-1)
    assert 1e-4 < err.max() < 0.007


def test_bind_pose_is_a_tpose(tmp_path: Path, reference_dir: Path) -> None:
    """The rig's rest pose (node TRS) is the skin's bind pose and a T-pose facing +z, with the body
    modelled around it: what retargeting tools expect to bind to."""
    joints = np.load(reference_dir / "humanml3d/new_joints_012314.npy")
    gl = pygltflib.GLTF2().load(str(write_glb(tmp_path / "t.glb", joints)))
    idx = {n.name: i for i, n in enumerate(gl.nodes)}
    rest = np.zeros((22, 3))
    for j, name in enumerate(JOINT_NAMES):
        node = gl.nodes[idx[name]]
        assert node.rotation in (None, [0.0, 0.0, 0.0, 1.0]) and node.scale in (None, [1.0, 1.0, 1.0])
        rest[j] = np.array(node.translation) + (rest[PARENTS[j]] if j else 0.0)
    assert_tpose(dict(zip(JOINT_NAMES, rest)), what="GLB rest pose")
    ibm = _read(gl, gl.skins[0].inverseBindMatrices).reshape(22, 4, 4).transpose(0, 2, 1)   # column-major
    np.testing.assert_allclose(ibm[:, :3, :3], np.tile(np.eye(3), (22, 1, 1)), atol=1e-7)
    np.testing.assert_allclose(-ibm[:, :3, 3], rest, atol=1e-6)
    # The skinned body spans the outstretched arms: its x extent ends at the hand spheres.
    body = gl.meshes[gl.nodes[idx["body"]].mesh]
    lo = min(gl.accessors[p.attributes.POSITION].min[0] for p in body.primitives)
    hi = max(gl.accessors[p.attributes.POSITION].max[0] for p in body.primitives)
    wrist = rest[JOINT_NAMES.index("left_wrist"), 0]
    assert wrist > 0.6 and hi == pytest.approx(wrist + 0.045, abs=0.01) and lo == pytest.approx(-hi, abs=0.03)


def test_collinear_branching_pose_still_exports(tmp_path: Path) -> None:
    """Hips and spine on one vertical line (a synthetic pose): the twist is undetermined, not an error."""
    joints = np.zeros((12, 22, 3), np.float32)
    joints[..., 1] = np.linspace(0.1, 1.6, 22)
    joints[..., 2] = np.linspace(0, 1, 12)[:, None]
    gl = pygltflib.GLTF2().load(str(write_glb(tmp_path / "v.glb", joints)))
    np.testing.assert_allclose(_joint_world(gl, 12)[:, :, :3, 3], joints, atol=1e-4)


def test_bad_input_raises(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="joints must have shape"):
        write_glb(tmp_path / "a.glb", np.zeros((10, 21, 3)))
    with pytest.raises(ValueError, match="at least 2 frames"):
        write_glb(tmp_path / "a.glb", np.zeros((1, 22, 3)))
    bad = _motion(5); bad[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        write_glb(tmp_path / "a.glb", bad)
    with pytest.raises(ValueError, match="target has 4 frames"):
        write_glb(tmp_path / "a.glb", _motion(5), np.zeros((4, 22, 3)))
    with pytest.raises(ValueError, match="fps"):
        write_glb(tmp_path / "a.glb", _motion(5), fps=0)
    stuck = _motion(5); stuck[3, 4] = stuck[3, 1]                      # a knee on its hip: no bone to rotate
    with pytest.raises(ValueError, match="left_knee coincides with its parent left_hip at frame 3"):
        write_glb(tmp_path / "a.glb", stuck)
    assert not (tmp_path / "a.glb").exists()  # nothing half-written
    with pytest.raises(ValueError, match="joints must have shape"):
        write_npy(tmp_path / "a.npy", np.zeros((3, 4)))


def test_npy_roundtrip(tmp_path: Path) -> None:
    j = _motion(6)
    np.testing.assert_array_equal(np.load(write_npy(tmp_path / "j.npy", j)), j)


@pytest.mark.skipif(NODE is None, reason="node is not installed")
@pytest.mark.skipif(not VALIDATOR.is_dir(),
                    reason="gltf-validator missing: npm install --prefix .cache/node gltf-validator")
@pytest.mark.parametrize("with_targets", [False, True])
def test_khronos_validator_no_errors(tmp_path: Path, with_targets: bool) -> None:
    joints = _motion(60)
    # A frame where a bone points straight down exercises the half-turn rotation of the solve.
    joints[5, 21] = joints[5, 19] - [0, 0.25, 0]
    args = _targets(60) if with_targets else (None, None)
    path = write_glb(tmp_path / "m.glb", joints, *args)
    script = tmp_path / "v.js"
    script.write_text(_VALIDATE_JS)
    out = subprocess.run([NODE, str(script), str(VALIDATOR), str(path)], capture_output=True,
                         text=True, timeout=60, check=True)
    issues = json.loads(out.stdout)
    errors = [m for m in issues["messages"] if m["severity"] == 0]
    assert issues["numErrors"] == 0, errors
    assert issues["numWarnings"] == 0, issues["messages"]
