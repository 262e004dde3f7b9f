"""The studio's downloads in a real importer: Blender (3.x, apt) reads the GLB and the BVH of a run
and puts every joint where the studio generated it (≤ 1 cm), frame by frame. The GLB is a rig:
one armature of our 22 bones with a skinned body whose head and hands Blender's own skinning
puts on the generated joints. Both armatures rest in a T-pose.

Skipped only when Blender is not installed (``apt-get install -y blender``; scripts/test.sh
installs it when it can).
"""
from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from conftest import ROOT
from omni.motion.skeleton import JOINT_NAMES
from tpose import assert_tpose

BLENDER = shutil.which("blender")
pytestmark = pytest.mark.skipif(BLENDER is None, reason="blender not installed: apt-get install -y blender")


@pytest.fixture(scope="module")
def run_files(tmp_path_factory):
    """A studio run through the API: (GLB, BVH, joints (T, 22, 3)) of variation 1."""
    from gradio_client import Client

    from test_app import studio

    demo, url = studio()
    client = Client(url, verbose=False, download_files=str(tmp_path_factory.mktemp("dl")))
    control = json.dumps(json.loads((ROOT / "examples" / "kick_point.json").read_text())["control"])
    glb, bvh, metrics = client.predict("a person kicks", control, 6.0, 5, "fast", api_name="/generate")
    run_id = json.loads(metrics)["run_id"]
    joints = np.load(demo.engine.store.root / run_id / "joints.npy")[0]
    return glb, bvh, joints


def test_blender_imports_glb_and_bvh_where_the_joints_are(run_files, tmp_path) -> None:
    glb, bvh, joints = run_files
    frames = [0, len(joints) // 2, len(joints) - 1]
    out = tmp_path / "blender.json"
    proc = subprocess.run([BLENDER, "-b", "--factory-startup", "--python", str(ROOT / "tests" / "blender_import.py"),
                           "--", glb, bvh, str(out), ",".join(map(str, frames))],
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0 and out.is_file(), proc.stdout[-2000:] + proc.stderr[-2000:]
    result = json.loads(out.read_text())
    bvh_info = result["bvh"]
    (arm,) = bvh_info["armatures"]                                     # one armature, our 22 joints as bones
    assert set(JOINT_NAMES) <= set(arm["bones"])
    assert bvh_info["fps"] == 20
    (rng,) = bvh_info["action_frame_ranges"]
    assert rng[1] - rng[0] == pytest.approx(len(joints) - 1, abs=1)   # one key per frame
    glb_info = result["glb"]
    (glb_arm,) = glb_info["armatures"]                                 # a rig, not 141 animated empties
    assert sorted(glb_arm["bones"]) == sorted(JOINT_NAMES)
    assert glb_info["meshes_skinned"] == 1
    for rng in glb_info["action_frame_ranges"]:                      # the rig's, and each pulsing target's
        assert rng == pytest.approx([0, len(joints) - 1], abs=1e-3)
    for f in frames:
        centres = glb_info["skin_centres"][str(f)]
        assert set(centres) == {"head", "left_wrist", "right_wrist"}, centres
        for joint, got in centres.items():
            err = np.linalg.norm(np.array(got) - joints[f, JOINT_NAMES.index(joint)])
            assert err < 0.01, f"skinned {joint} sphere at frame {f} is {err:.3f} m from the joint"
    for name, info in (("bvh", bvh_info), ("glb", glb_info)):
        # Blender's armature stands in its rest pose as a T-pose facing +z (Blender -y), the pose
        # retargeting add-ons bind to.
        assert_tpose(info["armatures"][0]["rest_heads"], what=f"Blender's {name} armature rest pose")
        for f in frames:
            pos = info["positions"][str(f)]
            assert set(pos) == set(JOINT_NAMES), (name, f, sorted(set(JOINT_NAMES) - set(pos)))
            got = np.array([pos[j] for j in JOINT_NAMES])
            err = np.linalg.norm(got - joints[f], axis=-1)
            assert err.max() < 0.01, f"{name} frame {f}: {JOINT_NAMES[int(err.argmax())]} off by {err.max():.3f} m"
