"""GLB exporter: structure (pygltflib), animation timing, validation, Khronos validator."""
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


def test_structure_and_duration(tmp_path: Path) -> None:
    T, fps = 40, 20
    joints = _motion(T)
    target, mask = _targets(T)
    path = write_glb(tmp_path / "m.glb", joints, target, mask, fps=fps)
    gl = pygltflib.GLTF2().load(str(path))
    names = [n.name for n in gl.nodes]
    for name in JOINT_NAMES:
        assert names.count(name) == 1, name
    # hierarchy follows PARENTS
    idx = {n: i for i, n in enumerate(names)}
    for j in range(1, 22):
        assert idx[JOINT_NAMES[j]] in gl.nodes[idx[JOINT_NAMES[PARENTS[j]]]].children
    assert sum(n.startswith("bone_") for n in names) == 21
    assert sorted(n for n in names if n.startswith("target_")) == sorted(
        ["target_pelvis_f10", "target_right_wrist_f30", "target_head_f39"])
    assert "floor" in names
    (anim,) = gl.animations
    paths = {(c.target.node, c.target.path) for c in anim.channels}
    for name in JOINT_NAMES:
        assert (idx[name], "translation") in paths
    assert any(p == "rotation" for _, p in paths) and any(p == "scale" for _, p in paths)
    t_acc = gl.accessors[anim.samplers[0].input]
    assert t_acc.count == T
    assert t_acc.max[0] == pytest.approx((T - 1) / fps)
    # The animated translations reproduce the world joint positions through the hierarchy.
    blob = gl.binary_blob()
    def read(acc_i: int) -> np.ndarray:
        acc = gl.accessors[acc_i]; view = gl.bufferViews[acc.bufferView]
        n = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc.type]
        return np.frombuffer(blob, np.float32, acc.count * n, view.byteOffset).reshape(acc.count, n)
    local = {}
    for c in anim.channels:
        if c.target.path == "translation" and names[c.target.node] in JOINT_NAMES:
            local[names[c.target.node]] = read(anim.samplers[c.sampler].output)
    world = np.zeros_like(joints)
    for j, name in enumerate(JOINT_NAMES):
        world[:, j] = local[name] + (world[:, PARENTS[j]] if j else 0)
    np.testing.assert_allclose(world, joints, atol=1e-5)
    # The y-only marker keeps the joint's own x/z at that frame and the target's y.
    node = gl.nodes[idx["target_right_wrist_f30"]]
    np.testing.assert_allclose(node.translation, [joints[30, 21, 0], 1.4, joints[30, 21, 2]], atol=1e-6)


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
    # A frame where a bone points straight down exercises the half-turn quaternion branch.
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
