"""Using a motion: follow it, in-between its poses, edit it (library builders, MotionUse, CLI, pipeline)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from omni.control import ControlSpec, edit_motion, follow_motion, inbetween_motion
from omni.control_from_motion import model_frame
from omni.io import load_motion, write_bvh
from omni.motion.skeleton import JOINT_INDEX, JOINT_NAMES
from omni.motion_use import MotionUse

J = JOINT_INDEX
WALK = "bandai/dataset-1/data/dataset-1_walk_normal_001.bvh.gz"


@pytest.fixture(scope="module")
def clip(reference_dir: Path) -> np.ndarray:
    return np.load(reference_dir / "humanml3d/new_joints_012314.npy").astype(np.float64)


@pytest.fixture(scope="module")
def walk(mocap_dir: Path):
    return load_motion(mocap_dir / WALK)       # 130 frames at 20 fps, starts far from the origin


def _yaw(joints: np.ndarray, degrees: float, offset=(3.0, 0.0, -2.0)) -> np.ndarray:
    a = np.radians(degrees)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return joints @ rot.T + np.array(offset)


def test_model_frame_puts_the_origin_frame_at_the_origin_facing_z(clip: np.ndarray) -> None:
    placed, t = model_frame(clip, 0)
    assert np.abs(placed - clip).max() < 1e-5 and abs(t["yaw_deg"]) < 1e-3   # already in the model's frame
    moved, t = model_frame(_yaw(clip, 70.0), 0, retarget=False)
    assert np.abs(moved - clip).max() < 1e-5 and t["yaw_deg"] == pytest.approx(70.0, abs=1e-3)
    later, _ = model_frame(clip, 50, retarget=False)
    assert np.abs(later[50, 0, [0, 2]]).max() < 1e-9
    across = (later[50, J["left_hip"]] - later[50, J["right_hip"]]
              + later[50, J["left_shoulder"]] - later[50, J["right_shoulder"]])
    assert across[0] > 0 and abs(across[2]) < 1e-9                                 # left is +x: facing +z
    with pytest.raises(ValueError, match="origin: frame 500 is outside"):
        model_frame(clip, 500)


def test_follow_motion_keys_the_path(walk) -> None:
    spec = follow_motion(walk, ["pelvis"], axes="xz", start=10, end=90, every=10)
    assert isinstance(spec, ControlSpec) and spec.length == 81
    kf = spec.keyframes()
    assert [k["frame"] for k in kf] == list(range(0, 81, 10)) and {k["axes"] for k in kf} == {"xz"}
    placed, _ = model_frame(walk, 10)
    for k in kf:
        np.testing.assert_allclose([k["target"][0], k["target"][2]], placed[10 + k["frame"], 0, [0, 2]], atol=1e-4)
    assert kf[0]["target"][0] == 0 and kf[0]["target"][2] == 0 and kf[-1]["target"][2] > 3.0   # walks forward (+z)
    hands = follow_motion(walk, {"left_wrist": "xyz", "right_wrist": "y"}, count=5, end=60, at=20, length=120)
    assert hands.length == 120 and sorted(hands.joints) == ["left_wrist", "right_wrist"]
    assert [k.frame for k in hands.joints["left_wrist"]] == [20, 35, 50, 65, 80]
    assert hands.joints["right_wrist"][0].axes == ("y",) and hands.meta["use"] == "follow"


def test_follow_motion_rejects_bad_requests(walk) -> None:
    with pytest.raises(ValueError, match=r"axes: 'xw'"):
        follow_motion(walk, ["pelvis"], axes="xw")
    with pytest.raises(ValueError, match="unknown joint 'tail'"):
        follow_motion(walk, ["tail"])
    with pytest.raises(ValueError, match=r"end: frame 500 is outside 0..129"):
        follow_motion(walk, end=500)
    with pytest.raises(ValueError, match="too short for the keyframes"):
        follow_motion(walk, end=100, length=50)
    with pytest.raises(ValueError, match="expected joints of shape"):
        follow_motion(np.zeros((10, 21, 3)))


def test_inbetween_motion_uses_its_poses(walk) -> None:
    spec = inbetween_motion(walk)
    assert spec.length == 130 and set(spec.joints) == set(JOINT_NAMES)
    assert [k.frame for k in spec.joints["head"]] == [0, 129]
    placed, _ = model_frame(walk, 0)
    k = spec.joints["left_wrist"][-1]
    np.testing.assert_allclose([k.x, k.y, k.z], placed[129, J["left_wrist"]], atol=1e-4)
    stretched = inbetween_motion(walk, [20, 60], at=[0, 99], joints=["pelvis", "head"])
    assert stretched.length == 100 and [k.frame for k in stretched.joints["pelvis"]] == [0, 99]
    with pytest.raises(ValueError, match="target frames must differ"):
        inbetween_motion(walk, [10, 20], at=[5, 5])


def test_edit_motion_control_and_seamless_composite(walk) -> None:
    edit = edit_motion(walk, window=(40, 70), end=119)
    assert edit.length == 120 and edit.window == (40, 70)
    assert edit.keep[:40].all() and edit.keep[71:].all() and not edit.keep[40:71].any()
    spec = edit.control
    assert spec.length == 120 and spec.num_keyframes == 22 * (120 - 31)           # every kept joint, every kept frame
    assert [k.frame for k in spec.joints["head"]][38:41] == [38, 39, 71]
    generated = np.repeat(edit.original[None], 2, 0) + np.array([0.2, 0.0, 0.0])   # 20 cm off everywhere
    out = edit.apply(generated)
    assert out.shape == generated.shape and out.dtype == np.float32
    np.testing.assert_array_equal(out[:, :40], np.broadcast_to(edit.original[:40], out[:, :40].shape))
    np.testing.assert_array_equal(out[:, 71:], np.broadcast_to(edit.original[71:], out[:, 71:].shape))
    # the join: a smoothstep crossfade from the original into the generated motion over `blend` frames
    t = np.arange(1, 7) / 7
    offset_x = out[0, 40:47, 0, 0] - edit.original[40:47, 0, 0]
    np.testing.assert_allclose(offset_x, 0.2 * np.append(3 * t ** 2 - 2 * t ** 3, 1.0), atol=1e-5)
    np.testing.assert_allclose(out[0, 64:71, 0, 0] - edit.original[64:71, 0, 0],
                               0.2 * np.append(1.0, (3 * t ** 2 - 2 * t ** 3)[::-1]), atol=1e-5)
    rep = edit.join_report(out[0])
    assert rep["kept_frames"] == 89 and rep["regenerated_frames"] == 31 and len(rep["joins"]) == 2
    assert rep["joins"][0]["max_step_m"] < rep["original_p99_step_m"] + 0.05
    legs = edit_motion(walk, keep_joints=["left_ankle", "right_ankle", "left_foot", "right_foot"], end=99, every=5)
    assert legs.window is None and legs.keep[:, J["left_foot"]].all() and not legs.keep[:, J["head"]].any()
    assert sorted(legs.control.joints) == sorted(["left_ankle", "right_ankle", "left_foot", "right_foot"])
    np.testing.assert_array_equal(legs.apply(legs.original + 1.0)[:, J["left_foot"]], legs.original[:, J["left_foot"]])


def test_edit_motion_rejects_bad_requests(walk) -> None:
    with pytest.raises(ValueError, match="give a window to regenerate and/or keep_joints"):
        edit_motion(walk)
    with pytest.raises(ValueError, match=r"window\[1\]: frame 300 is outside"):
        edit_motion(walk, window=(10, 300))
    with pytest.raises(ValueError, match="nothing of the motion is kept"):
        edit_motion(walk, window=(0, 129))
    with pytest.raises(ValueError, match=r"an edit needs 24..196 frames"):
        edit_motion(walk, window=(2, 5), end=10)
    with pytest.raises(ValueError, match="generated: expected shape"):
        edit_motion(walk, window=(10, 20)).apply(np.zeros((5, 22, 3)))


def test_motion_use_in_seconds_matches_the_builders(walk) -> None:
    follow = MotionUse.from_dict({"use": "follow", "joints": "pelvis", "axes": "xz", "start": 0.5, "end": 4.5, "every": 10})
    spec, edit = follow.build(walk)
    assert edit is None and spec.to_dict() == follow_motion(walk, ["pelvis"], "xz", start=10, end=90, every=10).to_dict()
    spec, _ = MotionUse.from_dict({"use": "inbetween", "times": [1.0, 3.0], "length": 5.0}).build(walk)
    assert spec.length == 100 and [k.frame for k in spec.joints["pelvis"]] == [0, 99]
    spec, edit = MotionUse.from_dict({"use": "edit", "end": 6.0, "window": [2.0, 3.5], "blend": 3}).build(walk)
    assert edit is not None and edit.window == (40, 70) and edit.blend == 3 and spec is edit.control
    assert MotionUse.from_dict({"use": "edit", "window": [1, 2]}).blend == edit_motion(walk, window=(5, 9)).blend == 6
    assert MotionUse.from_dict(follow.to_dict()) == follow


@pytest.mark.parametrize("data, message", [
    ({"use": "dance"}, "motion_use.use: must be one of follow, inbetween, edit"),
    ({"use": "follow", "speed": 2}, "motion_use.speed: unknown field"),
    ({"use": "follow", "start": -1}, "motion_use.start: must be a non-negative number of seconds"),
    ({"use": "follow", "every": 0}, r"motion_use.every: must be a whole number >= 1"),
    ({"use": "follow", "axes": "up"}, "motion_use.axes: must be a non-empty subset of 'xyz'"),
    ({"use": "follow", "joints": ["nose"]}, "motion_use.joints: unknown joint 'nose'"),
    ({"use": "edit"}, "motion_use.window: an edit needs a window"),
    ({"use": "edit", "window": [3, 1]}, r"motion_use.window: 'to' \(1.0 s\) is before 'from'"),
    ({"use": "follow", "start": 5, "end": 2}, r"motion_use.end: 2.0 s is before start"),
])
def test_motion_use_errors_name_the_field(data, message) -> None:
    with pytest.raises(ValueError, match=message):
        MotionUse.from_dict(data)


def test_motion_use_times_beyond_the_motion(walk) -> None:
    with pytest.raises(ValueError, match=r"motion_use.end: 12 s is beyond the motion \(6.45 s\)"):
        MotionUse.from_dict({"use": "follow", "end": 12}).build(walk)


def test_generate_with_each_use_end_to_end(walk) -> None:
    """The library path: builders -> OmniControlPipeline.generate(control=...) -> (edit) composite."""
    import torch

    from omni.pipeline import OmniControlPipeline

    torch.set_num_threads(1)
    pipe = OmniControlPipeline.random_init()
    follow = follow_motion(walk, ["pelvis"], axes="xz", end=79, every=10)
    res = pipe.generate("a person walks", control=follow, preset="fast", steps=4)
    assert res.joints.shape == (1, 80, 22, 3) and res.metrics[0]["num_keyframes"] == 9
    assert res.metrics[0]["mean_error_m"] < 0.05            # spatial guidance meets the path (untrained model)
    between = inbetween_motion(walk, [0, 59], joints=["pelvis", "left_wrist", "right_wrist"])
    res = pipe.generate("a person waves", control=between, preset="fast", steps=4)
    assert res.length == 60 and res.metrics[0]["num_keyframes"] == 6
    edit = edit_motion(walk, window=(30, 50), end=79)
    res = pipe.generate("a person jumps", control=edit.control, preset="fast", steps=4)
    out = edit.apply(res.joints)
    np.testing.assert_array_equal(out[0, :30], edit.original[:30])
    assert not np.array_equal(out[0, 35:45], edit.original[35:45])   # the window is the model's


def test_cli_import_and_use_motion(tmp_path: Path, mocap_dir: Path, capsys) -> None:
    from omni.__main__ import main

    take = mocap_dir / WALK
    assert main(["import-motion", str(take), "--out", str(tmp_path / "walk.npy"), "--report", str(tmp_path / "r.json"),
                 "--bvh", str(tmp_path / "walk.bvh")]) == 0
    out = capsys.readouterr().out
    assert "joint map: bandai" in out and "units: cm" in out and "up axis: +y" in out
    assert json.loads((tmp_path / "r.json").read_text())["joint_map"] == "bandai"
    np.testing.assert_allclose(np.load(tmp_path / "walk.npy"), load_motion(take).joints)
    assert load_motion(tmp_path / "walk.bvh").report.joint_map == "smplx"          # our export re-imports
    assert main(["use-motion", str(take), "--use", "follow", "--joints", "pelvis", "--axes", "xz", "--to", "4",
                 "--every", "10", "--control-out", str(tmp_path / "c.json")]) == 0
    spec = ControlSpec.from_json(tmp_path / "c.json")
    assert spec.length == 81 and spec.num_keyframes == 9
    assert main(["use-motion", str(take), "--use", "edit", "--to", "5", "--window", "2,3", "--text", "a person jumps",
                 "--out", str(tmp_path / "edit"), "--random-init", "tiny", "--steps", "3", "--preset", "fast",
                 "--no-glb"]) == 0
    out = capsys.readouterr().out
    assert "edit: kept 80 frames, regenerated 21" in out
    joints = np.load(tmp_path / "edit" / "sample_0.npy")
    report = json.loads((tmp_path / "edit" / "motion_import.json").read_text())
    assert joints.shape == (101, 22, 3) and report["edit"]["regenerated_frames"] == 21
    edit = edit_motion(load_motion(take), window=(40, 60), end=100)
    np.testing.assert_allclose(joints[:40], edit.original[:40], atol=1e-6)


def test_cli_bad_input(tmp_path: Path, mocap_dir: Path, capsys) -> None:
    from omni.__main__ import main

    take = str(mocap_dir / WALK)
    assert main(["use-motion", take, "--use", "follow", "--axes", "q", "--control-out", str(tmp_path / "c.json")]) == 2
    assert "motion_use.axes" in capsys.readouterr().err
    assert main(["use-motion", take, "--use", "follow"]) == 2
    assert "--control-out" in capsys.readouterr().err
    assert main(["import-motion", take, "--sample", "1"]) == 2
    assert "--sample: does not apply to a BVH file" in capsys.readouterr().err
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT a\n{\n")
    assert main(["import-motion", str(bad)]) == 2
    assert "bad.bvh" in capsys.readouterr().err
    write_bvh(tmp_path / "ours.bvh", _still_pose())
    assert main(["use-motion", str(tmp_path / "ours.bvh"), "--use", "edit", "--window", "0.5,1",
                 "--control-out", str(tmp_path / "e.json")]) == 2
    assert "an edit needs 24..196 frames" in capsys.readouterr().err


def _still_pose() -> np.ndarray:
    """A 10-frame standing pose of the HumanML3D target skeleton (too short to edit)."""
    from omni.motion.representation import TARGET_OFFSETS
    from omni.motion.skeleton import PARENTS

    pos = np.zeros((22, 3))
    for j in range(1, 22):
        pos[j] = pos[PARENTS[j]] + TARGET_OFFSETS[j]
    pos[:, 1] -= pos[:, 1].min()
    return np.repeat(pos[None], 10, 0) + np.linspace(0, 0.1, 10)[:, None, None] * [0, 0, 1]
