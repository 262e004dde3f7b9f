"""Motion import: every naming convention, the topology fallback, detection, real takes, .npy, bad files.

Synthetic BVHs (``synthetic_rigs``) put a real HumanML3D clip on each convention's rig (its
names, hierarchy, units, up axis, frame rate, rotation order, realistic rest offsets), so an
import must give back the clip's limb joints (they sit on rig joints) to within a millimetre.
"""
from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from omni.io import CONVENTION_NAMES, import_bvh, load_motion, read_bvh, write_bvh
from omni.io.motion_detect import calibration_pose, detect_up_axis
from omni.motion.skeleton import FOOT_LEFT, FOOT_RIGHT, JOINT_INDEX, JOINT_NAMES
from synthetic_rigs import RIGS, renamed, write_rig

J = JOINT_INDEX
FEET = list(FOOT_LEFT + FOOT_RIGHT)
LIMBS = [J[f"{s}_{n}"] for s in ("left", "right") for n in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")]
CENTRE = [J[n] for n in ("pelvis", "spine1", "spine2", "spine3", "neck", "head")]
# convention -> what the synthetic rig is written as (the import must report it)
EXPECTED = {"mixamo": ("mixamo", "cm", "+y", 30), "m_avg": ("smpl", "cm", "+y", 60), "cmu_asf": ("cmu_asf", "in", "+y", 120),
            "cmu_mb": ("cmu_mb", "cm", "+y", 120), "lafan1": ("lafan1", "cm", "+y", 30), "smpl": ("smpl", "m", "+z", 60),
            "biped": ("biped", "in", "+z", 30), "unreal": ("unreal", "cm", "+z", 30), "rokoko": ("rokoko", "cm", "+y", 60),
            "truebones": ("truebones", "m", "+y", 30), "biovision": ("biovision", "in", "+y", 30),
            "bandai": ("bandai", "cm", "+y", 30), "daz": ("daz", "in", "+y", 120),
            "daz_genesis": ("daz_genesis", "cm", "+y", 30)}


@pytest.fixture(scope="module")
def clip(reference_dir: Path) -> np.ndarray:
    """A real HumanML3D clip (170 frames at 20 fps), lowest foot point on the floor."""
    j = np.load(reference_dir / "humanml3d/new_joints_012314.npy").astype(np.float64)
    return j - [0.0, j[:, FEET, 1].min(), 0.0]


@pytest.fixture(scope="module")
def rig_files(clip: np.ndarray, tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("rigs")
    files = {}
    for name, make in RIGS.items():
        files[name] = out / f"{name}.bvh"
        write_rig(files[name], make(), clip)
    return files


def _exact_frames(fps: float, n: int) -> np.ndarray:
    """Output frames (20 fps) that fall on a source frame of the rig's rate (no interpolation)."""
    step = 2 if fps == 30 else 1
    return np.arange(0, n, step)


def _plausible(j: np.ndarray, walking: bool = True) -> None:
    """The foundation tests' checks: femur 0.35-0.50 m, standing head 1.2-1.7 m, feet on the floor."""
    femur = np.linalg.norm(j[:, J["left_hip"]] - j[:, J["left_knee"]], axis=-1)
    assert 0.35 <= femur.mean() <= 0.50, femur.mean()
    lowest = j[:, FEET, 1].min(axis=1)
    assert abs(lowest.min()) < 1e-5
    still = np.linalg.norm(np.diff(j[:, FEET], axis=0), axis=-1).min(axis=1) < 0.01
    if still.any():
        assert np.median(lowest[1:][still]) < 0.03
    if walking:
        assert 1.2 <= j[0, J["head"], 1] <= 1.75
        spine = j[0, [J[n] for n in ("pelvis", "spine1", "spine2", "spine3", "neck", "head")], 1]
        assert np.all(np.diff(spine) > 0)


# ------------------------------------------------------------------------------ conventions


@pytest.mark.parametrize("rig", list(RIGS))
def test_every_convention_maps_to_the_clip(rig: str, rig_files: dict[str, Path], clip: np.ndarray) -> None:
    m = load_motion(rig_files[rig], floor="keep")
    r = m.report
    conv, unit, up, fps = EXPECTED[rig]
    assert (r.joint_map, r.units, r.up_axis, r.fps_in) == (conv, unit, up, fps), r.summary()
    assert r.up_axis_detected and r.fps == 20 and r.tpose_frames == 0
    assert r.mapping is not None and set(r.mapping) == set(JOINT_NAMES)
    n = min(len(m.joints), len(clip))
    frames = _exact_frames(fps, n)
    got = m.joints[frames].astype(np.float64)
    got -= [0.0, got[:, FEET, 1].min(), 0.0]
    err = np.linalg.norm(got - clip[frames], axis=-1)                     # (F, 22)
    assert err[:, LIMBS].max() < 0.003, (rig, err[:, LIMBS].max())        # limb joints sit on rig joints
    assert err[:, CENTRE].max() < 0.10, (rig, err[:, CENTRE].max(0))      # the centre line is placed by the recipe
    _plausible(load_motion(rig_files[rig]).joints)


def test_names_match_case_separator_and_prefix_insensitively(tmp_path: Path, clip: np.ndarray) -> None:
    rig = RIGS["mixamo"]("")                 # no namespace
    for rj in rig.joints:                    # left_up_leg, RIGHT-ARM, ... with a common prefix
        rj.name = "Char1_" + "_".join(part for part in _split_camel(rj.name)).upper()
        rj.parent = None if rj.parent is None else "Char1_" + "_".join(_split_camel(rj.parent)).upper()
    path = tmp_path / "styled.bvh"
    write_rig(path, rig, clip)
    m = load_motion(path)
    assert m.report.joint_map == "mixamo" and m.report.mapping["left_hip"] == "Char1_LEFT_UP_LEG"


def _split_camel(name: str) -> list[str]:
    import re

    return re.findall(r"[A-Z][a-z0-9]*|[a-z0-9]+", name)


def test_joint_map_override_by_name_dict_and_report(rig_files: dict[str, Path], tmp_path: Path) -> None:
    auto = import_bvh(rig_files["mixamo"])
    forced = import_bvh(rig_files["mixamo"], joint_map="topology")
    assert forced.report.joint_map == "topology" and "requested" in forced.report.joint_map_reason
    custom = dict(auto.report.mapping, pelvis="mixamorig:Hips")
    (tmp_path / "map.json").write_text(json.dumps(custom))
    via_file = import_bvh(rig_files["mixamo"], joint_map=tmp_path / "map.json")
    assert via_file.report.joint_map == "custom"
    np.testing.assert_array_equal(import_bvh(rig_files["mixamo"], joint_map=auto.report.mapping).joints, auto.joints)
    assert np.abs(via_file.joints[:, 0] - auto.joints[:, 0]).max() > 0.01
    with pytest.raises(ValueError, match="joint_map='cmu_asf'.*lacks lfemur"):
        import_bvh(rig_files["mixamo"], joint_map="cmu_asf")
    assert set(CONVENTION_NAMES) >= {"mixamo", "cmu_asf", "cmu_mb", "lafan1", "smpl", "smplx", "biped", "unreal",
                                     "rokoko", "truebones", "bandai", "daz"}


# ------------------------------------------------------------------------------ topology fallback


@pytest.mark.parametrize("rig", ["mixamo", "cmu_asf", "daz_genesis", "unreal", "biped", "lafan1"])
def test_topology_fallback_on_renamed_rigs(rig: str, tmp_path: Path, clip: np.ndarray, rig_files) -> None:
    original = RIGS[rig]()
    path = tmp_path / f"renamed_{rig}.bvh"
    write_rig(path, renamed(original, seed=3), clip)
    m = load_motion(path, floor="keep")
    named = load_motion(rig_files[rig], floor="keep")
    assert m.report.joint_map == "topology", m.report.joint_map_reason
    assert "limbs found from the hierarchy" in m.report.joint_map_reason and "bone" in m.report.joint_map_reason
    back = {new.name: old.name for old, new in zip(original.joints, renamed(original, seed=3).joints)}
    for side in ("left", "right"):   # the same limb joints as the named map: left is left
        for part in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist"):
            assert back[m.report.mapping[f"{side}_{part}"]] == named.report.mapping[f"{side}_{part}"]
    err = np.linalg.norm(m.joints - named.joints, axis=-1)
    assert err[:, LIMBS].max() < 1e-4
    assert err.max() < 0.05, err.max(0)    # neck placed by height, so the centre line moves a few cm
    _plausible(load_motion(path).joints)


def test_topology_on_real_takes_renamed(mocap_dir: Path, tmp_path: Path) -> None:
    for rel in ("bandai/dataset-2/data/dataset-2_walk_normal_001.bvh.gz", "cmu/bvh/02_01.bvh.gz"):
        text = gzip.decompress((mocap_dir / rel).read_bytes()).decode()
        bvh = read_bvh(mocap_dir / rel)
        for k, name in enumerate(sorted(n for n, e in zip(bvh.joint_names, bvh.is_end_site) if not e)[::-1]):
            text = text.replace(f"JOINT {name}\n", f"JOINT j{k:02d}\n").replace(f"ROOT {name}\n", f"ROOT j{k:02d}\n")
        path = tmp_path / Path(rel).name.replace(".gz", "")
        path.write_text(text)
        m, ref = load_motion(path), load_motion(mocap_dir / rel)
        assert m.report.joint_map == "topology"
        err = np.linalg.norm(m.joints - ref.joints, axis=-1)
        assert np.median(err[:, LIMBS]) < 0.05 and err[:, [J["left_knee"], J["right_knee"]]].max() < 0.02, rel
        _plausible(m.joints)


# ------------------------------------------------------------------------------ detection


def test_z_up_and_inch_variants_of_one_rig(tmp_path: Path, clip: np.ndarray) -> None:
    base = import_bvh(_write(tmp_path / "y_cm.bvh", "mixamo", clip))
    for up, unit, name in (("z", 0.01, "cm"), ("y", 0.0254, "in"), ("z", 0.0254, "in"), ("y", 1.0, "m")):
        rig = RIGS["mixamo"]()
        rig.up, rig.unit = up, unit
        m = import_bvh(_write(tmp_path / f"{up}_{name}.bvh", rig, clip))
        assert (m.report.up_axis, m.report.units) == ("+" + up, name)
        assert np.abs(m.joints - base.joints).max() < 1e-3
    rig = RIGS["mixamo"]()
    rig.up = "z"
    m = import_bvh(_write(tmp_path / "forced.bvh", rig, clip), up_axis="y", scale=0.01, floor="keep")
    assert m.report.up_axis == "+y" and not m.report.up_axis_detected and m.report.units == "given"


def _write(path: Path, rig, clip: np.ndarray) -> Path:
    write_rig(path, RIGS[rig]() if isinstance(rig, str) else rig, clip)
    return path


@pytest.mark.parametrize("fps", [24, 25, 50, 60, 120])
def test_frame_rate_is_detected_and_resampled(fps: int, tmp_path: Path, clip: np.ndarray) -> None:
    rig = RIGS["rokoko"]()
    rig.fps = fps
    m = import_bvh(_write(tmp_path / f"r{fps}.bvh", rig, clip))
    assert m.report.fps_in == pytest.approx(fps) and m.report.fps == 20
    # A rounded Frame Time (0.00833333 s) may drop the last 20 fps frame, never more.
    assert 0 <= (len(clip) - 1) / 20 - m.duration <= 1 / 20 + 1e-9
    native = import_bvh(tmp_path / f"r{fps}.bvh", fps=None)
    assert native.fps == pytest.approx(fps) and native.num_frames == m.report.frames_in


def test_leading_tpose_is_detected_and_dropped(tmp_path: Path, clip: np.ndarray) -> None:
    tpose = _tpose_like(clip)
    held = np.concatenate([np.repeat(tpose[None], 10, 0), clip])           # 0.5 s calibration pose
    m = import_bvh(_write(tmp_path / "held.bvh", "mixamo", held))
    assert m.report.tpose_frames >= 15 and m.report.tpose_kind == "t-pose"  # 10 frames at 20 fps -> 15 at 30
    kept = import_bvh(tmp_path / "held.bvh", trim_tpose=False)
    assert kept.report.tpose_frames == 0 and kept.num_frames > m.num_frames
    flags_t, _ = calibration_pose(kept.joints)
    assert flags_t[0] and not calibration_pose(m.joints)[0][0]


def _tpose_like(clip: np.ndarray) -> np.ndarray:
    """The clip's first frame turned into a T-pose: legs straight down, arms straight out."""
    p = clip[0].copy()
    for side, sign in (("left", 1.0), ("right", -1.0)):
        hip = p[J[f"{side}_hip"]]
        thigh = np.linalg.norm(clip[0, J[f"{side}_knee"]] - clip[0, J[f"{side}_hip"]])
        shin = np.linalg.norm(clip[0, J[f"{side}_ankle"]] - clip[0, J[f"{side}_knee"]])
        foot = clip[0, J[f"{side}_foot"]] - clip[0, J[f"{side}_ankle"]]
        p[J[f"{side}_knee"]] = hip - [0, thigh, 0]
        p[J[f"{side}_ankle"]] = hip - [0, thigh + shin, 0]
        p[J[f"{side}_foot"]] = p[J[f"{side}_ankle"]] + foot
        prev = f"{side}_collar"
        for n in (f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist"):
            length = np.linalg.norm(clip[0, J[n]] - clip[0, J[prev]])
            p[J[n]] = p[J[prev]] + [sign * length, 0, 0]
            prev = n
    return p


def test_relative_position_channels_and_root_offset_are_reported(tmp_path: Path, clip: np.ndarray) -> None:
    path = _write(tmp_path / "six.bvh", "truebones", clip)
    text = path.read_text()
    # Give LeftKnee 6 channels with zero translations (its bone stays in the OFFSET), and the root an OFFSET.
    lines = text.split("\n")
    knee = next(i for i, ln in enumerate(lines) if ln.strip() == "JOINT LeftKnee")
    chans = lines[knee + 3].strip().split()
    lines[knee + 3] = lines[knee + 3].replace(f"CHANNELS 3 {' '.join(chans[2:])}",
                                              f"CHANNELS 6 Xposition Yposition Zposition {' '.join(chans[2:])}")
    root_offset = next(i for i, ln in enumerate(lines) if ln.strip().startswith("OFFSET"))
    lines[root_offset] = "\tOFFSET 0.000000 0.950000 0.000000"
    bvh = read_bvh(path)
    col = int(bvh.channel_start[bvh.joint_index("LeftKnee")])
    start = lines.index("MOTION") + 3
    for i in range(start, len(lines)):
        if lines[i].strip():
            vals = lines[i].split()
            lines[i] = " ".join(vals[:col] + ["0.000000"] * 3 + vals[col:])
    path.write_text("\n".join(lines))
    m = import_bvh(path)
    assert any("LeftKnee" in n and "added to the OFFSET" in n for n in m.report.notes)
    assert any("non-zero OFFSET" in n for n in m.report.notes) and m.report.root_offset[1] == pytest.approx(0.95)
    assert np.abs(m.joints - import_bvh(_write(tmp_path / "plain.bvh", "truebones", clip)).joints).max() < 1e-4


def test_up_axis_detection_needs_a_steady_body() -> None:
    lying = np.zeros((10, 22, 3))
    lying[:, J["head"]] = [[np.cos(a), 0.1, np.sin(a)] for a in np.linspace(0, 2 * np.pi, 10)]
    with pytest.raises(ValueError, match="cannot tell the up axis.*up_axis="):
        detect_up_axis(lying, "lying.bvh")


# ------------------------------------------------------------------------------ real takes


def test_every_real_take_imports(mocap_dir: Path) -> None:
    """All 1,614 shared takes import with a map and a plausible body (the slowest test here: ~35 s)."""
    files = sorted(mocap_dir.rglob("*.bvh.gz"))
    assert len(files) == 1614
    maps: dict[str, int] = {}
    for f in files:
        m = import_bvh(f)
        maps[m.report.joint_map] = maps.get(m.report.joint_map, 0) + 1
        j = m.joints
        femur = np.linalg.norm(j[:, J["left_hip"]] - j[:, J["left_knee"]], axis=-1).mean()
        assert 0.35 <= femur <= 0.50 and abs(j[:, FEET, 1].min()) < 1e-5, f
        assert np.linalg.norm(np.diff(j, axis=0), axis=-1).max() < 1.0, f   # sprints (09_10): 0.91 m in a frame
        assert 1.0 <= m.report.height_m <= 2.0 and m.report.up_axis == "+y", f
        assert (m.report.tpose_frames > 0) == ("cmu" in f.parts), f
    assert maps == {"bandai": 1571, "daz": 43}


# ------------------------------------------------------------------------------ round trip and .npy


def test_our_bvh_export_reimports_to_the_same_joints(tmp_path: Path, reference_dir: Path) -> None:
    clip = np.load(reference_dir / "humanml3d/new_joints_012314.npy")
    data = np.load(reference_dir / "mdm/mdm_samples_throw_ball.npz")
    generated = data["motion"][0].transpose(2, 0, 1)[: int(data["lengths"][0])]   # not on the floor, bones stretch
    for name, joints in (("clip", clip), ("generated", generated)):
        m = load_motion(write_bvh(tmp_path / f"{name}.bvh", joints))
        assert m.report.joint_map == "smplx" and "coordinates kept" in " ".join(m.report.notes)
        assert np.abs(m.joints - joints).max() < 0.01, name          # the bound; ~2e-6 m in fact
        assert np.abs(m.joints - joints).max() < 1e-4


def test_npy_joints_and_features(tmp_path: Path, reference_dir: Path) -> None:
    joints = np.load(reference_dir / "humanml3d/new_joints_012314.npy")
    feats = np.load(reference_dir / "humanml3d/new_joint_vecs_012314.npy")
    np.save(tmp_path / "j.npy", joints)
    np.save(tmp_path / "batch.npy", np.stack([joints, joints + [1.0, 0.0, 0.0]]))
    np.save(tmp_path / "mdm.npy", joints.transpose(1, 2, 0))
    np.save(tmp_path / "f.npy", feats)
    np.save(tmp_path / "zup_cm.npy", np.stack([joints[..., 0], -joints[..., 2], joints[..., 1]], -1) * 100)
    for name, kw, fmt in (("j", {}, "joints_npy"), ("mdm", {}, "joints_npy"), ("f", {}, "features_npy"),
                          ("zup_cm", {}, "joints_npy"), ("batch", {"sample": 0}, "joints_npy")):
        m = load_motion(tmp_path / f"{name}.npy", **kw)
        assert m.report.format == fmt and np.abs(m.joints - joints).max() < 1e-5, name
    assert load_motion(tmp_path / "zup_cm.npy").report.up_axis == "+z"
    assert np.abs(load_motion(tmp_path / "batch.npy", sample=1).joints - joints - [1, 0, 0]).max() < 1e-5
    slow = load_motion(tmp_path / "j.npy", src_fps=10)
    assert slow.num_frames == 2 * len(joints) - 1


# ------------------------------------------------------------------------------ bad input


@pytest.mark.parametrize("name, content, message", [
    ("short.npy", np.zeros((1, 22, 3)), r"short.npy: a motion needs at least 2 frames"),
    ("shape.npy", np.zeros((10, 21, 3)), r"shape.npy: expected joints \(T, 22, 3\) or 263-d features \(T, 263\), got .*\(10, 21, 3\)"),
    ("nan.npy", np.full((10, 22, 3), np.nan), r"nan.npy: NaN or inf at frame 0"),
    ("strings.npy", np.array(["a", "b"]), r"strings.npy: expected a numeric array"),
])
def test_bad_npy_files_name_the_file_and_problem(tmp_path: Path, name: str, content, message: str) -> None:
    np.save(tmp_path / name, content)
    with pytest.raises(ValueError, match=message):
        load_motion(tmp_path / name)


def test_bad_files_name_the_file_and_problem(tmp_path: Path, reference_dir: Path) -> None:
    feats = np.load(reference_dir / "humanml3d/new_joint_vecs_012314.npy")
    mean, std = np.load(reference_dir / "humanml3d/Mean.npy"), np.load(reference_dir / "humanml3d/Std.npy")
    np.save(tmp_path / "normalised.npy", (feats - mean) / std)
    with pytest.raises(ValueError, match=r"normalised.npy: .*do not decode to a human skeleton.*normalised"):
        load_motion(tmp_path / "normalised.npy")
    np.save(tmp_path / "tiny.npy", np.load(reference_dir / "humanml3d/new_joints_012314.npy") * 1e-5)
    with pytest.raises(ValueError, match=r"tiny.npy: cannot infer the units.*scale="):
        load_motion(tmp_path / "tiny.npy")
    np.save(tmp_path / "objects.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(ValueError, match=r"objects.npy: not a plain numeric .npy"):
        load_motion(tmp_path / "objects.npy")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(ValueError, match=r"notes.txt: not a motion file we read"):
        load_motion(tmp_path / "notes.txt")
    (tmp_path / "empty.bvh").write_text("")
    with pytest.raises(ValueError, match=r"empty.bvh: no MOTION section"):
        load_motion(tmp_path / "empty.bvh")
    with pytest.raises(ValueError, match=r"missing.bvh: motion file not found"):
        load_motion(tmp_path / "missing.bvh")
    with pytest.raises(ValueError, match=r"does not apply to a npy file"):
        load_motion(tmp_path / "normalised.npy", joint_map="mixamo")
    with pytest.raises(ValueError, match="floor must be one of"):
        import_bvh(tmp_path / "empty.bvh", floor="sideways")


def test_unmappable_rig_explains_itself(tmp_path: Path, clip: np.ndarray) -> None:
    rig = RIGS["mixamo"]()
    right_leg = ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase")
    rig.joints = [rj for rj in rig.joints if not any(rj.name.endswith(n) or (rj.parent or "").endswith(n)
                                                     for n in right_leg)]
    path = tmp_path / "one_leg.bvh"
    write_rig(path, renamed(rig), clip)
    with pytest.raises(ValueError) as info:
        load_motion(path)
    msg = str(info.value)
    assert "one_leg.bvh: cannot map this skeleton" in msg and "topology fallback failed" in msg
    assert "only 4 end(s)" in msg and "joint_map=" in msg and "bone1" in msg   # the file's names, how to map them
