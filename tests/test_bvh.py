"""BVH I/O: parser semantics, retargeting of real Bandai / CMU takes, round trip, bad input."""
from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from omni.io import BANDAI_MAP, CMU_MAP, detect_unit_scale, load_bvh_joints, read_bvh, resample, write_bvh
from omni.motion.skeleton import FOOT_LEFT, FOOT_RIGHT, JOINT_INDEX, JOINT_NAMES, PARENTS
from tpose import assert_tpose

BANDAI_1 = "bandai/dataset-1/data/dataset-1_{}.bvh.gz"
BANDAI_2 = "bandai/dataset-2/data/dataset-2_{}.bvh.gz"
CMU = "cmu/bvh/{}.bvh.gz"
WALKS = [BANDAI_1.format("walk_normal_001"), BANDAI_2.format("walk_normal_001"), CMU.format("02_01"),
         CMU.format("05_01"), CMU.format("07_01")]
OTHERS = [BANDAI_1.format("run_normal_001"), BANDAI_1.format("kick_normal_001"),
          BANDAI_1.format("bow_active_001"), BANDAI_2.format("raise-up-left-hand_normal_001"),
          BANDAI_2.format("wave-both-hands_elderly_001"), BANDAI_2.format("walk-turn-left_feminine_001"),
          CMU.format("02_03"), CMU.format("09_01")]
FEET = list(FOOT_LEFT + FOOT_RIGHT)

SIMPLE = """HIERARCHY
ROOT root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT child
  {
    OFFSET 1 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 2 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.05
0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 0 90
"""


def _bvh(tmp_path: Path, text: str, name: str = "t.bvh") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _smpl(bvh, positions: np.ndarray) -> np.ndarray:
    return positions[:, [bvh.joint_names.index(n) for n in JOINT_NAMES]]


# ---------------------------------------------------------------------------- parser and FK


def test_forward_kinematics_semantics(tmp_path: Path) -> None:
    b = read_bvh(_bvh(tmp_path, SIMPLE))
    assert b.joint_names == ["root", "child", "child_End"]
    assert b.parents.tolist() == [-1, 0, 1] and b.is_end_site.tolist() == [False, False, True]
    assert b.motion.shape == (2, 9) and b.fps == pytest.approx(20)
    p = b.forward_kinematics()
    np.testing.assert_allclose(p[0], [[0, 0, 0], [1, 0, 0], [1, 2, 0]], atol=1e-12)
    # Root translated to (1,2,3), rotated 90° about z: the child's offset x -> y; the child's
    # own 90° about y leaves its (0,2,0) End Site offset along the root's rotated y (-x).
    np.testing.assert_allclose(p[1], [[1, 2, 3], [1, 3, 3], [-1, 3, 3]], atol=1e-12)


@pytest.mark.parametrize("order", ["ZXY", "ZYX", "XYZ", "YXZ"])
def test_rotation_order_composes_in_channel_order(tmp_path: Path, order: str) -> None:
    angles = [30.0, -50.0, 70.0]
    chans = " ".join(f"{a}rotation" for a in order)
    text = SIMPLE.replace("CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
                          f"CHANNELS 6 Xposition Yposition Zposition {chans}")
    text = text.split("Frames:")[0] + "Frames: 1\nFrame Time: 0.05\n0 0 0 " + " ".join(map(str, angles)) + " 0 0 0\n"
    p = read_bvh(_bvh(tmp_path, text)).forward_kinematics()
    expected = Rotation.from_euler(order, angles, degrees=True).as_matrix() @ np.array([1.0, 0, 0])
    np.testing.assert_allclose(p[0, 1], expected, atol=1e-12)


def test_gz_and_plain_text_read_identically(tmp_path: Path, mocap_dir: Path) -> None:
    src = mocap_dir / CMU.format("02_01")
    plain = tmp_path / "02_01.bvh"
    plain.write_bytes(gzip.decompress(src.read_bytes()))
    a, b = read_bvh(src), read_bvh(plain)
    assert a.joint_names == b.joint_names and a.channels == b.channels
    np.testing.assert_array_equal(a.motion, b.motion)
    assert a.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
    assert a.fps == pytest.approx(120, rel=1e-4) and a.num_frames == 344


# Parse speed (40 takes read + FK): benchmarks/bench_kernels.py, not a timed test.


# ---------------------------------------------------------------------------- retargeting


@pytest.mark.parametrize("rel", WALKS + OTHERS)
def test_retargeted_takes_are_plausible(mocap_dir: Path, rel: str) -> None:
    path = mocap_dir / rel
    j = load_bvh_joints(path)
    src = read_bvh(path)
    assert j.dtype == np.float32 and j.shape[1:] == (22, 3) and np.isfinite(j).all()
    # 30 fps (Bandai) or 120 fps minus the T-pose lead-in (CMU: 1 + 6 to 12 + 6 frames) -> 20 fps.
    def count(n_src: int) -> int:
        return int(np.floor((n_src - 1) * 20 / src.fps + 1e-6)) + 1

    if "cmu" in rel:
        assert count(src.num_frames - 18) <= len(j) <= count(src.num_frames - 7)
    else:
        assert len(j) == count(src.num_frames)
    femur = np.linalg.norm(j[:, JOINT_INDEX["left_hip"]] - j[:, JOINT_INDEX["left_knee"]], axis=-1)
    assert 0.35 <= femur.mean() <= 0.50
    lowest = j[:, FEET, 1].min(axis=1)
    assert abs(lowest.min()) < 1e-6  # the floor is the lowest foot point of the take
    jumps = np.linalg.norm(np.diff(j, axis=0), axis=-1)
    assert jumps.max() < 0.6
    # Frames where the body barely moves are standing/contact frames: a foot is on the floor.
    still = np.linalg.norm(np.diff(j[:, FEET], axis=0), axis=-1).min(axis=1) < 0.01
    if still.any():
        assert np.median(lowest[1:][still]) < 0.02
    # Anatomical order of the spine, like SMPL's.
    y = j[0, :, 1]
    spine = [JOINT_INDEX[n] for n in ("pelvis", "spine1", "spine2", "spine3", "neck", "head")]
    if rel in WALKS:
        assert np.all(np.diff(y[spine]) > 0)
        assert 1.2 <= y[JOINT_INDEX["head"]] <= 1.7
        # Facing: left is on the person's left (forward = up x (right - left)) while walking forward.
        across = j[:, JOINT_INDEX["right_hip"]] - j[:, JOINT_INDEX["left_hip"]]
        forward = np.cross([0.0, 1.0, 0.0], across).mean(0)
        travel = j[-1, 0] - j[0, 0]
        assert np.dot(forward[[0, 2]], travel[[0, 2]]) > 0


def test_fps_resampling_and_native_rate(mocap_dir: Path) -> None:
    path = mocap_dir / WALKS[0]
    native = load_bvh_joints(path, fps=None)
    assert len(native) == read_bvh(path).num_frames
    at10 = load_bvh_joints(path, fps=10)
    assert len(at10) == (len(native) - 1) // 3 + 1
    x = np.arange(7, dtype=float)[:, None]
    np.testing.assert_allclose(resample(x, 30, 20)[:, 0], [0, 1.5, 3, 4.5, 6])


def test_unit_detection(mocap_dir: Path) -> None:
    j = load_bvh_joints(mocap_dir / WALKS[0], fps=None).astype(np.float64)
    assert detect_unit_scale(j * 100)[1] == "cm"
    assert detect_unit_scale(j)[1] == "m"
    assert detect_unit_scale(j / 0.0254)[1] == "in"
    with pytest.raises(ValueError, match="units"):
        detect_unit_scale(j * 1e7)


def test_custom_joint_map_dict_and_json(tmp_path: Path, mocap_dir: Path) -> None:
    path = mocap_dir / WALKS[0]
    auto = load_bvh_joints(path)
    map_file = tmp_path / "map.json"
    map_file.write_text(json.dumps(BANDAI_MAP))
    np.testing.assert_array_equal(load_bvh_joints(path, joint_map=map_file), auto)
    # A different map moves the joints: pelvis placed exactly on the Hips joint.
    custom = dict(BANDAI_MAP, pelvis="Hips")
    moved = load_bvh_joints(path, joint_map=custom)
    assert np.abs(moved[:, 0] - auto[:, 0]).max() > 0.02
    weights = dict(BANDAI_MAP, pelvis={"weights": {"Hips": 0.7, "Spine": 0.3}})
    np.testing.assert_allclose(load_bvh_joints(path, joint_map=weights), auto, atol=1e-6)


# ---------------------------------------------------------------------------- writing


def test_round_trip_reference_clip(tmp_path: Path, reference_dir: Path) -> None:
    joints = np.load(reference_dir / "humanml3d/new_joints_012314.npy")
    out = write_bvh(tmp_path / "clip.bvh", joints)
    b = read_bvh(out)
    assert set(JOINT_NAMES) <= set(b.joint_names) and b.fps == pytest.approx(20)
    assert len(b.channels[0]) == 6 and all(len(c) == 3 for c in b.channels[1:] if c)  # rigid clip
    assert b.is_end_site.sum() == 5  # head, two feet, two wrists
    err = np.abs(_smpl(b, b.forward_kinematics()) - joints).max()
    assert err < 1e-3, err


def test_round_trip_bandai_and_cmu_takes_gz(tmp_path: Path, mocap_dir: Path) -> None:
    for rel in (BANDAI_2.format("walk_normal_001"), CMU.format("02_01")):
        joints = load_bvh_joints(mocap_dir / rel)
        b = read_bvh(write_bvh(tmp_path / "take.bvh.gz", joints))
        err = np.abs(_smpl(b, b.forward_kinematics()) - joints).max()
        assert err < 1e-3, (rel, err)
        assert not list(tmp_path.glob("*.tmp"))  # atomic write leaves no temp file


def test_round_trip_non_rigid_motion_gets_position_channels(tmp_path: Path, reference_dir: Path) -> None:
    data = np.load(reference_dir / "mdm/mdm_samples_throw_ball.npz")
    joints = data["motion"][0].transpose(2, 0, 1)[: int(data["lengths"][0])]  # generated: bones stretch
    b = read_bvh(write_bvh(tmp_path / "gen.bvh", joints))
    assert np.abs(_smpl(b, b.forward_kinematics()) - joints).max() < 1e-3


def _take(source: str, reference_dir: Path, mocap_dir: Path) -> np.ndarray:
    """(T, 22, 3) joints: a HumanML3D clip, a retargeted CMU take, or a generated (non-rigid) motion."""
    if source == "humanml3d":
        return np.load(reference_dir / "humanml3d/new_joints_012314.npy")
    if source == "cmu":
        return load_bvh_joints(mocap_dir / CMU.format("02_01"))
    data = np.load(reference_dir / "mdm/mdm_samples_throw_ball.npz")
    return data["motion"][0].transpose(2, 0, 1)[: int(data["lengths"][0])]


@pytest.mark.parametrize("source", ["humanml3d", "cmu", "generated"])
def test_rest_pose_is_a_tpose_with_the_takes_bone_lengths(tmp_path: Path, reference_dir: Path,
                                                          mocap_dir: Path, source: str) -> None:
    """The BVH's rest pose (all channels zero) is the bind pose retargeting tools expect: arms out
    along ±x, legs straight down, spine to head up, feet forward (+z), hips across x."""
    joints = _take(source, reference_dir, mocap_dir).astype(np.float64)
    b = read_bvh(write_bvh(tmp_path / "t.bvh", joints))
    rest = b.rest_pose()
    assert_tpose({n: rest[b.joint_names.index(n)] for n in JOINT_NAMES}, what=f"{source} BVH rest pose")
    # The bones are the take's own: each rest bone is its mean length over the take.
    lengths = np.linalg.norm(joints[:, 1:] - joints[:, list(PARENTS[1:])], axis=-1).mean(0)
    rest_lengths = np.linalg.norm(b.offsets[[b.joint_names.index(n) for n in JOINT_NAMES[1:]]], axis=-1)
    np.testing.assert_allclose(rest_lengths, lengths, atol=1e-3)
    # The leaves' End Sites carry on along their bones: hands out, head up, toes forward.
    ends = {b.joint_names[b.parents[e]]: b.offsets[e] / np.linalg.norm(b.offsets[e])
            for e in np.flatnonzero(b.is_end_site)}
    np.testing.assert_allclose([ends["left_wrist"], ends["right_wrist"], ends["head"], ends["left_foot"]],
                               [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, 0, 1]], atol=1e-9)
    # ... and the file still reproduces the take.
    assert np.abs(_smpl(b, b.forward_kinematics()) - joints).max() < 1e-3


# ---------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda t: t.split("MOTION")[0], "no MOTION"),
        (lambda t: t.replace("1 2 3 90 0 0 0 0 90", "1 2 3 90 0 0 0 0"), r"t.bvh:20: frame 1 has 8 numbers"),
        (lambda t: t.replace("1 2 3 90", "1 2 abc 90"), r"t.bvh:20: non-numeric value 'abc'"),
        (lambda t: t.replace("Frames: 2", "Frames: 3"), r"only 2 frame lines but 'Frames: 3'"),
        (lambda t: t.replace("Frames: 2", "Frames: 1"), r"t.bvh:20: more frame lines"),
        (lambda t: t.replace("1 2 3 90", "1 2 nan 90"), r"NaN or inf in frame 1"),
        (lambda t: t.replace("1 2 3 90", "1 2 inf 90"), r"NaN or inf in frame 1"),
        (lambda t: t.split("Frames:")[0] + "Frames: 0\nFrame Time: 0.05\n", "at least one frame"),
        (lambda t: t.replace("OFFSET 1 0 0", "OFFSET 1 x 0"), r"t.bvh:8: OFFSET of 'child' is not numeric"),
        (lambda t: t.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation"), r"t.bvh:9: .*unknown channel 'Wrotation'"),
        (lambda t: t.replace("CHANNELS 3", "CHANNELS 4"), r"t.bvh:9: CHANNELS of 'child' says 4 but lists 3"),
        (lambda t: t.replace("Frame Time: 0.05", "Frame Time: 0"), "Frame Time"),
        (lambda t: t.replace("MOTION", "}\nMOTION", 1), r"unbalanced"),
        (lambda t: t.split("End Site")[0] + "MOTION\n", r"ends inside a joint"),
    ],
)
def test_corrupt_bvh_raises(tmp_path: Path, mutate, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        read_bvh(_bvh(tmp_path, mutate(SIMPLE)))


def test_truncated_gz_and_missing_file(tmp_path: Path, mocap_dir: Path) -> None:
    data = (mocap_dir / WALKS[0]).read_bytes()
    cut = tmp_path / "cut.bvh.gz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cut.bvh.gz"):
        read_bvh(cut)
    with pytest.raises(ValueError, match="not found"):
        read_bvh(tmp_path / "missing.bvh")


def test_unmappable_skeleton_explains_joint_map(tmp_path: Path, mocap_dir: Path) -> None:
    path = _bvh(tmp_path, SIMPLE)
    with pytest.raises(ValueError) as info:
        load_bvh_joints(path)
    msg = str(info.value)
    assert "t.bvh" in msg and "cannot map this skeleton" in msg and "root, child" in msg
    assert "topology fallback failed" in msg and "only 1 end" in msg
    assert "joint_map" in msg and "JSON" in msg and "lerp" in msg and "pelvis" in msg
    cmu = mocap_dir / CMU.format("02_01")
    with pytest.raises(ValueError, match="source joints not in the file: .*Hips"):
        load_bvh_joints(cmu, joint_map=BANDAI_MAP)
    with pytest.raises(ValueError, match=r"unmapped SMPL joints: head"):
        load_bvh_joints(cmu, joint_map={k: v for k, v in CMU_MAP.items() if k != "head"})
    with pytest.raises(ValueError, match="unknown SMPL joints"):
        load_bvh_joints(cmu, joint_map=dict(CMU_MAP, tail="hip"))
    with pytest.raises(ValueError, match="must sum to 1"):
        load_bvh_joints(cmu, joint_map=dict(CMU_MAP, pelvis={"weights": {"hip": 0.5}}))
    bad_json = tmp_path / "bad.json"
    bad_json.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json"):
        load_bvh_joints(cmu, joint_map=bad_json)
    with pytest.raises(ValueError, match="unknown joint 'Tail'"):
        read_bvh(cmu).joint_index("Tail")
    with pytest.raises(ValueError, match="fps"):
        load_bvh_joints(cmu, fps=0)


def test_write_bvh_rejects_bad_arrays(tmp_path: Path) -> None:
    good = np.random.default_rng(0).normal(size=(4, 22, 3))
    with pytest.raises(ValueError, match=r"shape \(T, 22, 3\)"):
        write_bvh(tmp_path / "a.bvh", good[:, :21])
    with pytest.raises(ValueError, match="zero frames"):
        write_bvh(tmp_path / "a.bvh", good[:0])
    bad = good.copy()
    bad[2, 15, 1] = np.nan
    with pytest.raises(ValueError, match="frame 2, joint head"):
        write_bvh(tmp_path / "a.bvh", bad)
    same = good.copy()
    same[1, 4] = same[1, 1]
    with pytest.raises(ValueError, match="left_knee coincides with its parent left_hip at frame 1"):
        write_bvh(tmp_path / "a.bvh", same)
    with pytest.raises(ValueError, match="fps"):
        write_bvh(tmp_path / "a.bvh", good, fps=-1)
    assert not list(tmp_path.iterdir())  # nothing half-written
