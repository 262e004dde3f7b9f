"""Retarget BVH mocap onto the 22 HumanML3D / SMPL joints: skeleton maps, units, floor, fps.

A *joint map* says where each of the 22 SMPL joints (``skeleton.JOINT_NAMES``) sits on the
source skeleton. Each entry is one of

* ``"SourceJoint"`` -- the world position of that source joint (End Sites are joints named
  ``<parent>_End``, e.g. ``"lFoot_End"``);
* ``{"lerp": ["A", "B"], "t": 0.3}`` -- ``A + t * (B - A)``; ``t`` outside [0, 1] extrapolates
  (``{"lerp": ["Neck", "Head"], "t": 2}`` is one neck->head bone length beyond the head joint);
* ``{"weights": {"A": 0.5, "B": 0.5}}`` -- an affine combination (weights must sum to 1).

As JSON (a file passed as ``joint_map="my_map.json"``)::

    {"pelvis": {"lerp": ["Hips", "Spine"], "t": 0.3}, "left_hip": "UpperLeg_L", ...,
     "head": {"lerp": ["Neck", "Head"], "t": 2.0}, "left_foot": "Toes_L", ...}

The built-in maps (Bandai Namco and CMU/DAZ naming, auto-detected) place the joints like
SMPL's: pelvis ~7 cm above the hip joints, spine1..spine3 along the source spine up to the
chest, the neck at the base of the neck, the head one neck->head length above the source head
joint (the head's centre), the feet at the toe/ball. Blends stay inside one source bone, so a
rigid source bone gives a rigid SMPL bone (and ``write_bvh`` needs no position channels).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from omni.io.bvh import Bvh, read_bvh
from omni.motion import skeleton as sk

JointSpec = Any  # str | {"lerp": [a, b], "t": float} | {"weights": {name: float}}

BANDAI_MAP: dict[str, JointSpec] = {
    "pelvis": {"lerp": ["Hips", "Spine"], "t": 0.3},
    "left_hip": "UpperLeg_L", "right_hip": "UpperLeg_R",
    "spine1": "Spine",
    "left_knee": "LowerLeg_L", "right_knee": "LowerLeg_R",
    "spine2": {"lerp": ["Spine", "Chest"], "t": 0.7},
    "left_ankle": "Foot_L", "right_ankle": "Foot_R",
    "spine3": "Chest",
    "left_foot": "Toes_L", "right_foot": "Toes_R",
    "neck": "Neck",
    "left_collar": "Shoulder_L", "right_collar": "Shoulder_R",
    "head": {"lerp": ["Neck", "Head"], "t": 2.0},
    "left_shoulder": "UpperArm_L", "right_shoulder": "UpperArm_R",
    "left_elbow": "LowerArm_L", "right_elbow": "LowerArm_R",
    "left_wrist": "Hand_L", "right_wrist": "Hand_R",
}

CMU_MAP: dict[str, JointSpec] = {
    "pelvis": {"lerp": ["hip", "abdomen"], "t": 0.5},
    "left_hip": "lThigh", "right_hip": "rThigh",
    "spine1": "abdomen",
    "left_knee": "lShin", "right_knee": "rShin",
    "spine2": {"lerp": ["abdomen", "chest"], "t": 0.7},
    "left_ankle": "lFoot", "right_ankle": "rFoot",
    "spine3": "chest",
    "left_foot": "lFoot_End", "right_foot": "rFoot_End",  # CMU/DAZ has no toe joint
    "neck": "neck",
    "left_collar": "lCollar", "right_collar": "rCollar",
    "head": {"lerp": ["neck", "head"], "t": 2.0},
    "left_shoulder": "lShldr", "right_shoulder": "rShldr",
    "left_elbow": "lForeArm", "right_elbow": "rForeArm",
    "left_wrist": "lHand", "right_wrist": "rHand",
}

# name -> (map, drop the first frame?). CMU's converter puts a T-pose in frame 0.
BUILTIN_MAPS: dict[str, tuple[dict[str, JointSpec], bool]] = {
    "bandai": (BANDAI_MAP, False),
    "cmu": (CMU_MAP, True),
}

# Unit candidates (metres per file unit); the one giving the most adult-like stature wins.
UNIT_SCALES: dict[str, float] = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
TYPICAL_STATURE = 1.7  # m
# stature ~= 1.19 x (shin + thigh + pelvis->neck + neck->head): HumanML3D clip 012314 has
# 0.43 + 0.39 + 0.51 + 0.10 = 1.43 m of chain for a ~1.7 m SMPL body.
STATURE_PER_CHAIN = 1.19


def _source_names(spec: JointSpec) -> list[str]:
    if isinstance(spec, str):
        return [spec]
    if isinstance(spec, Mapping) and "lerp" in spec:
        return list(spec["lerp"])
    if isinstance(spec, Mapping) and "weights" in spec:
        return list(spec["weights"])
    return []


def _spec_weights(smpl_name: str, spec: JointSpec, where: str) -> dict[str, float]:
    """Validate one map entry and turn it into {source joint: weight} (weights sum to 1)."""
    if isinstance(spec, str):
        return {spec: 1.0}
    if isinstance(spec, Mapping) and "lerp" in spec:
        pair, t = spec.get("lerp"), spec.get("t", 0.5)
        if (not isinstance(pair, (list, tuple)) or len(pair) != 2
                or not all(isinstance(p, str) for p in pair)):
            raise ValueError(f"{where}: joint_map[{smpl_name!r}]['lerp'] must be two source joint names")
        if not isinstance(t, (int, float)) or isinstance(t, bool) or not np.isfinite(t):
            raise ValueError(f"{where}: joint_map[{smpl_name!r}]['t'] must be a finite number, got {t!r}")
        a, b = pair
        weights = {a: 1.0 - float(t)}
        weights[b] = weights.get(b, 0.0) + float(t)
        return weights
    if isinstance(spec, Mapping) and "weights" in spec:
        w = spec["weights"]
        if not isinstance(w, Mapping) or not w or not all(
                isinstance(k, str) and isinstance(v, (int, float)) and np.isfinite(v) for k, v in w.items()):
            raise ValueError(f"{where}: joint_map[{smpl_name!r}]['weights'] must map source joint names to numbers")
        if abs(sum(w.values()) - 1.0) > 1e-6:
            raise ValueError(f"{where}: joint_map[{smpl_name!r}]['weights'] must sum to 1, got {sum(w.values())}")
        return {k: float(v) for k, v in w.items()}
    raise ValueError(
        f"{where}: joint_map[{smpl_name!r}] must be a source joint name, "
        f"{{'lerp': [a, b], 't': 0.5}} or {{'weights': {{a: 0.5, b: 0.5}}}}, got {spec!r}"
    )


_HOW_TO = (
    "Pass joint_map= a dict (or the path of a JSON file) mapping each of the 22 SMPL joints "
    f"({', '.join(sk.JOINT_NAMES)}) to a source joint name, or to {{\"lerp\": [\"A\", \"B\"], \"t\": 0.5}} "
    "or {\"weights\": {\"A\": 0.5, \"B\": 0.5}}; see omni.io.bvh_maps for the format."
)


def _load_map(joint_map: Mapping[str, JointSpec] | str | os.PathLike) -> dict[str, JointSpec]:
    if isinstance(joint_map, (str, os.PathLike)):
        p = Path(joint_map)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ValueError(f"{p}: cannot read joint_map JSON file ({exc})") from exc
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p}: joint_map is not valid JSON (line {exc.lineno}: {exc.msg})") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{p}: joint_map JSON must be an object of the 22 SMPL joint names")
        return data
    if isinstance(joint_map, Mapping):
        return dict(joint_map)
    raise ValueError(f"joint_map must be a dict or a JSON file path, got {type(joint_map).__name__}")


def resolve_joint_map(bvh: Bvh, joint_map: Mapping[str, JointSpec] | str | os.PathLike | None = None
                      ) -> tuple[np.ndarray, bool, str]:
    """Turn a joint map (or the auto-detected built-in one) into a blend matrix.

    Returns:
        weights (22, J) float64 (row i: SMPL joint i as an affine combination of the BVH's J
        joints), whether to drop the first frame, and the map's name ("bandai", "cmu", "custom").
    """
    where = bvh.path or "BVH"
    available = set(bvh.joint_names)
    if joint_map is None:
        scores = []
        for name, (m, drop) in BUILTIN_MAPS.items():
            missing = [s for s, spec in m.items() if any(n not in available for n in _source_names(spec))]
            if not missing:
                return _blend_matrix(bvh, m, where), drop, name
            scores.append((len(missing), name, missing))
        _, best, missing = min(scores)
        raise ValueError(
            f"{where}: cannot map this skeleton to the 22 SMPL joints: no built-in map fits "
            f"(closest, {best!r}, leaves unmapped: {', '.join(missing)}). Source joints: "
            f"{', '.join(bvh.joint_names)}. {_HOW_TO}"
        )
    mapping = _load_map(joint_map)
    unknown = [k for k in mapping if k not in sk.JOINT_INDEX]
    if unknown:
        raise ValueError(f"{where}: joint_map has unknown SMPL joints {unknown}; expected {', '.join(sk.JOINT_NAMES)}")
    return _blend_matrix(bvh, mapping, where), False, "custom"


def _blend_matrix(bvh: Bvh, mapping: Mapping[str, JointSpec], where: str) -> np.ndarray:
    unmapped = [n for n in sk.JOINT_NAMES if n not in mapping]
    bad_sources = sorted({s for n in sk.JOINT_NAMES if n in mapping
                          for s in _spec_weights(n, mapping[n], where) if s not in bvh.joint_names})
    if unmapped or bad_sources:
        parts = []
        if unmapped:
            parts.append(f"unmapped SMPL joints: {', '.join(unmapped)}")
        if bad_sources:
            parts.append(f"source joints not in the file: {', '.join(bad_sources)}")
        raise ValueError(
            f"{where}: cannot map this skeleton ({'; '.join(parts)}). Source joints: "
            f"{', '.join(bvh.joint_names)}. {_HOW_TO}"
        )
    weights = np.zeros((sk.NUM_JOINTS, bvh.num_joints))
    for i, name in enumerate(sk.JOINT_NAMES):
        for src, w in _spec_weights(name, mapping[name], where).items():
            weights[i, bvh.joint_names.index(src)] += w
    return weights


def detect_unit_scale(joints: np.ndarray, where: str = "BVH") -> tuple[float, str]:
    """Metres per file unit from the body's size.

    joints: (T, 22, 3) mapped SMPL joints in file units. The stature is estimated from bone
    chain lengths (pose-independent): shin + thigh + pelvis->neck + neck->head, x1.19. The unit
    among m / dm / cm / mm / in / ft that makes it closest to 1.7 m (and within 1.0-2.5 m) wins.
    """
    j = sk.JOINT_INDEX

    def dist(a: str, b: str) -> float:
        return float(np.median(np.linalg.norm(joints[:, j[a]] - joints[:, j[b]], axis=-1)))

    chain = (0.5 * (dist("left_knee", "left_ankle") + dist("right_knee", "right_ankle"))
             + 0.5 * (dist("left_hip", "left_knee") + dist("right_hip", "right_knee"))
             + dist("pelvis", "neck") + dist("neck", "head"))
    stature = chain * STATURE_PER_CHAIN
    name = min(UNIT_SCALES, key=lambda u: abs(np.log(max(stature * UNIT_SCALES[u], 1e-12) / TYPICAL_STATURE)))
    metres = stature * UNIT_SCALES[name]
    if not 1.0 <= metres <= 2.5:
        raise ValueError(
            f"{where}: cannot infer the units: estimated body height {stature:.4g} file units is not "
            f"a human height in any of {', '.join(UNIT_SCALES)}; pass scale=<metres per unit>"
        )
    return UNIT_SCALES[name], name


def resample(x: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """Linear interpolation in time: (F, ...) at ``src_fps`` -> (T, ...) at ``dst_fps``.

    T = floor((F - 1) * dst_fps / src_fps) + 1: frames at t = k / dst_fps inside the take.
    """
    n_src = x.shape[0]
    duration = (n_src - 1) / src_fps
    n_out = int(np.floor(duration * dst_fps + 1e-6)) + 1
    pos = np.arange(n_out) * (src_fps / dst_fps)  # fractional source frame index
    lo = np.minimum(np.floor(pos).astype(np.int64), n_src - 1)
    hi = np.minimum(lo + 1, n_src - 1)
    w = (pos - lo).reshape((-1,) + (1,) * (x.ndim - 1))
    return x[lo] * (1.0 - w) + x[hi] * w


def _tpose_lead_in(joints: np.ndarray, src_fps: float, where: str) -> int:
    """Frames to drop at the start of a CMU take: the T-pose frame plus the converter's blend
    from it into the first real pose (a few frames in which joints move 15-300 cm per frame).

    The lead-in ends after the last frame of the first 0.1 s whose fastest joint moves more
    than twice the take's 99th-percentile speed measured after that window (at least frame 0
    is dropped), plus 0.05 s for the blend's slow tail. joints: (F, 22, 3) mapped joints in file units.
    """
    if len(joints) < 3:
        raise ValueError(f"{where}: only a T-pose frame, no motion")
    speed = np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=1)  # (F-1,)
    window = max(2, int(round(0.1 * src_fps)))
    rest = speed[window:]
    if len(rest) == 0:
        return 1
    fast = np.flatnonzero(speed[:window] > 2.0 * np.percentile(rest, 99))
    k = max(1, int(fast[-1]) + 1 if len(fast) else 1)
    # The blend's tail is slow but not over yet (the feet settle for ~5 more frames at 120 fps).
    k += int(round(0.05 * src_fps))
    if len(joints) - k < 2:
        raise ValueError(f"{where}: no motion left after dropping the T-pose lead-in")
    return k


MAX_FLOOR_TILT_DEG = 5.0  # a steeper fitted "floor" is terrain or a jump, not a capture tilt


def level_floor(joints: np.ndarray, fps: float) -> np.ndarray:
    """Rotate a take so its floor plane is horizontal (some CMU captures have a floor tilted by
    ~1°: a walk's stance foot rises 5 cm over 3 m).

    The plane y = a x + b z + c is fitted by least squares to the lowest foot joint of the
    frames where that foot is (nearly) still (slope only along horizontal directions they span
    by >= 1 m), refitted on the half of them closest to it; the take is left alone when the
    contacts span under 1 m (in-place motions) or the fitted tilt exceeds 5°. joints: (T, 22, 3) metres -> (T, 22, 3).
    """
    from omni.motion.quaternion import qbetween_np, quat_to_matrix_np

    feet = np.array(FEET)
    lowest = feet[joints[:, feet, 1].argmin(axis=1)]  # (T,) joint index of the lowest foot
    points = joints[np.arange(len(joints)), lowest]
    if len(points) < 10:
        return joints
    speed = np.linalg.norm(np.diff(points, axis=0), axis=-1) * fps
    contact = points[1:][speed < 0.5]
    if len(contact) < 10 or np.ptp(contact[:, [0, 2]], axis=0).max() < 1.0:
        return joints
    # Fit the slope only along horizontal directions the contacts actually span (a straight
    # walk spans one): principal axes of the contacts' x-z positions with >= 1 m extent.
    xz = contact[:, [0, 2]] - contact[:, [0, 2]].mean(axis=0)
    _, _, axes = np.linalg.svd(xz, full_matrices=False)
    proj = xz @ axes.T
    axes = axes[np.ptp(proj, axis=0) >= 1.0]
    design = np.column_stack([xz @ axes.T, np.ones(len(contact))])
    sol = np.linalg.lstsq(design, contact[:, 1], rcond=None)[0]
    resid = np.abs(design @ sol - contact[:, 1])
    keep = resid <= np.median(resid)
    if keep.sum() >= len(sol):
        sol = np.linalg.lstsq(design[keep], contact[keep, 1], rcond=None)[0]
    coef = sol[:-1] @ axes  # slope (dy/dx, dy/dz)
    normal = np.array([-coef[0], 1.0, -coef[1]])
    normal /= np.linalg.norm(normal)
    if np.degrees(np.arccos(normal[1])) > MAX_FLOOR_TILT_DEG:
        return joints
    rot = quat_to_matrix_np(qbetween_np(normal[None], np.array([[0.0, 1.0, 0.0]])))[0]
    pivot = joints[:, 0].mean(axis=0)
    return (joints - pivot) @ rot.T + pivot


FEET = tuple(sk.FOOT_LEFT + sk.FOOT_RIGHT)


def load_bvh_joints(
    path: str | os.PathLike,
    joint_map: Mapping[str, JointSpec] | str | os.PathLike | None = None,
    fps: float | None = 20,
    *,
    scale: float | None = None,
) -> np.ndarray:
    """World positions of the 22 SMPL joints from a BVH take, ready for ``joints_to_features``.

    Args:
        path: a ``.bvh`` / ``.bvh.gz`` file.
        joint_map: None (auto-detect the Bandai or CMU naming), a dict, or a JSON file path; the
            format is in this module's docstring (each SMPL joint -> a source joint name,
            ``{"lerp": [a, b], "t": 0.5}`` or ``{"weights": {a: wa, b: wb}}``).
        fps: output frame rate (linear interpolation in time); None keeps the file's rate.
        scale: metres per file unit; None infers it from the body height.

    Returns:
        (T, 22, 3) float32, metres, y up, the floor levelled (``level_floor``) and put at
        y = 0 (the lowest foot/toe point over the take); the x-z position is the file's. CMU's T-pose first frame (and the
        converter's few-frame blend out of it) is dropped.

    Raises:
        ValueError: malformed file (see ``read_bvh``), unmappable skeleton (lists the unmapped
            joints and the source joint names), bad ``fps`` / ``scale``, or too few frames.
    """
    if fps is not None and not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number or None, got {fps!r}")
    if scale is not None and not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number (metres per file unit), got {scale!r}")
    bvh = read_bvh(path)
    weights, drop_first, _ = resolve_joint_map(bvh, joint_map)
    joints = np.einsum("ij,fjc->fic", weights, bvh.forward_kinematics())
    if drop_first:
        joints = joints[_tpose_lead_in(joints, bvh.fps, bvh.path):]
    if scale is None:
        scale, _ = detect_unit_scale(joints, bvh.path)
    joints = joints * scale
    if fps is not None:
        joints = resample(joints, bvh.fps, float(fps))
    joints = level_floor(joints, float(fps) if fps is not None else bvh.fps)
    joints[..., 1] -= joints[:, list(FEET), 1].min()
    return joints.astype(np.float32)
