"""What a mocap take does not say about itself: up axis, units, leading T-pose, floor, frame rate.

Every detector works on the 22 mapped SMPL joints (``(F, 22, 3)``, file units) except
:func:`detect_relative_positions`, which reads the raw BVH channels. Each returns what it found
so that :mod:`omni.io.motion_import` can report it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omni.io.bvh_reader import Bvh
from omni.motion import skeleton as sk

J = sk.JOINT_INDEX
FEET = tuple(sk.FOOT_LEFT + sk.FOOT_RIGHT)

# ----------------------------------------------------------------------------------- up axis

# Proper rotations (det +1, so left stays left) taking each world axis to +y.
_UP_ROTATIONS: dict[str, np.ndarray] = {
    "+y": np.eye(3),
    "-y": np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]]),
    "+z": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),      # (x, y, z) -> (x, z, -y)
    "-z": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),      # (x, y, z) -> (x, -z, y)
    "+x": np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]]),      # (x, y, z) -> (y, -x, z)
    "-x": np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]),      # (x, y, z) -> (-y, x, z)
}
UP_AXES: tuple[str, ...] = tuple(_UP_ROTATIONS)
MIN_UP_CONFIDENCE = 0.5  # mean cosine between the body's feet->head axis and the chosen world axis


@dataclass(frozen=True)
class UpAxis:
    """The file's up axis (``"+y"``, ``"+z"``...), the rotation taking it to +y, and the evidence."""
    axis: str
    rotation: np.ndarray   # (3, 3), applied as p @ rotation.T
    confidence: float      # mean cosine of the feet->head direction with that axis, 0..1
    detected: bool         # False when given by the caller

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) -> (..., 3) in a y-up frame (returned unchanged for +y)."""
        return points if self.axis == "+y" else points @ self.rotation.T


def up_axis(name: str) -> UpAxis:
    """The :class:`UpAxis` for a given name (``"y"``/``"+y"``, ``"z"``, ``"-z"``...)."""
    key = name.strip().lower() if isinstance(name, str) else ""
    key = key if key[:1] in "+-" else "+" + key
    if key not in _UP_ROTATIONS:
        raise ValueError(f"up_axis: {name!r} is not one of {', '.join(UP_AXES)}")
    return UpAxis(key, _UP_ROTATIONS[key], 1.0, False)


def detect_up_axis(joints: np.ndarray, where: str = "BVH") -> UpAxis:
    """The world axis the body stands along: mean of the unit feet->head vectors over the take.

    joints: (F, 22, 3) mapped joints. Raises ``ValueError`` (asking for ``up_axis=``) when no
    axis gets a mean cosine of at least 0.5 (a take lying down, or a broken map).
    """
    feet = 0.5 * (joints[:, J["left_ankle"]] + joints[:, J["right_ankle"]])
    v = joints[:, J["head"]] - feet
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    mean = (v / np.maximum(n, 1e-12)).mean(axis=0)
    k = int(np.argmax(np.abs(mean)))
    axis = ("+" if mean[k] > 0 else "-") + "xyz"[k]
    conf = float(abs(mean[k]))
    if conf < MIN_UP_CONFIDENCE:
        raise ValueError(
            f"{where}: cannot tell the up axis (the feet->head direction is never steady: best "
            f"{axis} with mean cosine {conf:.2f}); pass up_axis= one of {', '.join(UP_AXES)}"
        )
    return UpAxis(axis, _UP_ROTATIONS[axis], conf, True)


# ----------------------------------------------------------------------------------- units

# Unit candidates (metres per file unit); the one giving the most adult-like stature wins.
UNIT_SCALES: dict[str, float] = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
TYPICAL_STATURE = 1.7  # m
# stature ~= 1.19 x (shin + thigh + pelvis->neck + neck->head): HumanML3D clip 012314 has
# 0.43 + 0.39 + 0.51 + 0.10 = 1.43 m of chain for a ~1.7 m SMPL body.
STATURE_PER_CHAIN = 1.19
STATURE_RANGE = (1.0, 2.5)  # m: any human (children excepted) after unit conversion


def estimate_stature(joints: np.ndarray) -> float:
    """Body height in the joints' units from pose-independent bone-chain lengths.

    joints: (T, 22, 3). shin + thigh + pelvis->neck + neck->head (medians over frames), x1.19.
    """
    def dist(a: str, b: str) -> float:
        return float(np.median(np.linalg.norm(joints[:, J[a]] - joints[:, J[b]], axis=-1)))

    chain = (0.5 * (dist("left_knee", "left_ankle") + dist("right_knee", "right_ankle"))
             + 0.5 * (dist("left_hip", "left_knee") + dist("right_hip", "right_knee"))
             + dist("pelvis", "neck") + dist("neck", "head"))
    return chain * STATURE_PER_CHAIN


def detect_unit_scale(joints: np.ndarray, where: str = "BVH") -> tuple[float, str]:
    """Metres per file unit from the body's size.

    joints: (T, 22, 3) mapped SMPL joints in file units. The unit among m / dm / cm / mm / in /
    ft that makes :func:`estimate_stature` closest to 1.7 m (and within 1.0-2.5 m) wins.
    """
    stature = estimate_stature(joints)
    name = min(UNIT_SCALES, key=lambda u: abs(np.log(max(stature * UNIT_SCALES[u], 1e-12) / TYPICAL_STATURE)))
    metres = stature * UNIT_SCALES[name]
    if not STATURE_RANGE[0] <= metres <= STATURE_RANGE[1]:
        raise ValueError(
            f"{where}: cannot infer the units: estimated body height {stature:.4g} file units is not "
            f"a human height in any of {', '.join(UNIT_SCALES)}; pass scale=<metres per unit>"
        )
    return UNIT_SCALES[name], name


# ----------------------------------------------------------------------------------- T-pose

MIN_ARM_STRAIGHTNESS = 0.95   # |wrist - shoulder| / (upper arm + forearm)
MIN_LEG_STRAIGHTNESS = 0.97   # |ankle - hip| / (thigh + shin)
MAX_LEG_TILT_DEG = 8.0        # legs this close to vertical
TPOSE_ARM_DEG = 15.0          # T-pose: arms within this of the horizontal
APOSE_ARM_DEG = (15.0, 50.0)  # A-pose: arms this far below the horizontal...
MIN_APOSE_HOLD_S = 0.25       # ... held this long (walkers pass through it; calibrations hold it)


def calibration_pose(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: ``(is_tpose, is_apose)`` (F,) bool.

    Both need straight legs within 8° of vertical and straight arms pointing to opposite
    sides; a T-pose has them within 15° of the horizontal, an A-pose 15-50° below it. Measured
    on CMU's converter T-pose (arms within 5°, legs within 4°) against Bandai walks that swing
    the arms out (arms 45° down, legs 8-17° off vertical). joints: (F, 22, 3), y up, any units.
    """
    def length(a: str, b: str) -> np.ndarray:
        return np.linalg.norm(joints[:, J[a]] - joints[:, J[b]], axis=-1)

    body = np.ones(len(joints), dtype=bool)
    elevation, horizontal = [], []
    for side in ("left", "right"):
        arm = joints[:, J[f"{side}_wrist"]] - joints[:, J[f"{side}_shoulder"]]
        arm_n = np.maximum(np.linalg.norm(arm, axis=-1), 1e-12)
        reach = length(f"{side}_shoulder", f"{side}_elbow") + length(f"{side}_elbow", f"{side}_wrist")
        body &= arm_n >= MIN_ARM_STRAIGHTNESS * reach
        elevation.append(np.degrees(np.arcsin(np.clip(arm[:, 1] / arm_n, -1.0, 1.0))))
        flat = arm[:, [0, 2]]
        horizontal.append(flat / np.maximum(np.linalg.norm(flat, axis=-1, keepdims=True), 1e-12))
        leg = joints[:, J[f"{side}_ankle"]] - joints[:, J[f"{side}_hip"]]
        leg_n = np.maximum(np.linalg.norm(leg, axis=-1), 1e-12)
        leg_reach = length(f"{side}_hip", f"{side}_knee") + length(f"{side}_knee", f"{side}_ankle")
        body &= leg_n >= MIN_LEG_STRAIGHTNESS * leg_reach
        body &= -leg[:, 1] / leg_n >= np.cos(np.radians(MAX_LEG_TILT_DEG))
    body &= (horizontal[0] * horizontal[1]).sum(-1) <= -0.7
    elev = np.stack(elevation)                                     # (2, F)
    tpose = body & (np.abs(elev) <= TPOSE_ARM_DEG).all(0)
    apose = body & ((-elev >= APOSE_ARM_DEG[0]) & (-elev <= APOSE_ARM_DEG[1])).all(0)
    return tpose, apose


def _leading(flags: np.ndarray) -> int:
    return len(flags) if flags.all() else int(np.argmin(flags))


def leading_tpose(joints: np.ndarray, src_fps: float, where: str = "BVH") -> tuple[int, str]:
    """Frames to drop at the start of a take and why: ``(drop, kind)``, kind one of ``""``
    (nothing found), ``"t-pose"``, ``"a-pose"``.

    A T-pose at frame 0 is a calibration frame (no one walks in a perfect T-pose); when it lasts
    under 0.25 s it is a converter's (CMU's BVHs start with one and blend out of it over a few
    frames), so the drop covers the blend too (:func:`_tpose_lead_in`). A T- or A-pose held
    for at least 0.25 s is a captured calibration: it is dropped with the 0.05 s after it.
    joints: (F, 22, 3), y up, file units.
    """
    tpose, apose = calibration_pose(joints)
    held_t, held_a = _leading(tpose), _leading(tpose | apose)
    hold = int(np.ceil(MIN_APOSE_HOLD_S * src_fps))
    if held_a >= len(joints) - 1:
        raise ValueError(f"{where}: the take is a calibration pose only ({held_a} frames), no motion")
    if held_a >= hold:
        return held_a - 1 + _tpose_lead_in(joints[held_a - 1:], src_fps, where), \
            "t-pose" if held_t >= hold else "a-pose"
    if held_t:
        return max(held_t, _tpose_lead_in(joints, src_fps, where)), "t-pose"
    return 0, ""


def _tpose_lead_in(joints: np.ndarray, src_fps: float, where: str) -> int:
    """Frames to drop from a T-pose frame 0: the T-pose frame plus the converter's blend from it
    into the first real pose (a few frames in which joints move 15-300 cm per frame).

    The lead-in ends after the last frame of the first 0.1 s whose fastest joint moves more
    than twice the take's 99th-percentile speed measured after that window (at least frame 0
    is dropped), plus 0.05 s for the blend's slow tail. joints: (F, 22, 3) mapped joints in file
    units.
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


# ----------------------------------------------------------------------------------- channels

RELATIVE_POSITION_RATIO = 0.1  # position channels this small next to a non-zero OFFSET add to it


def detect_relative_positions(bvh: Bvh) -> list[int]:
    """Non-root joints whose position channels are offsets *added* to the OFFSET.

    The standard reading replaces the OFFSET with the position channels (exporters writing 6
    channels per joint store the bone vector there). Some exporters write near-zero position
    channels and keep the bone in the OFFSET: read the standard way the bone would collapse.
    A joint is relative when its mean channel vector length is under 10 % of a non-zero OFFSET.
    """
    out = []
    for j, chans in enumerate(bvh.channels):
        axes = [k for k, c in enumerate(chans) if c.endswith("position")]
        offset_len = float(np.linalg.norm(bvh.offsets[j]))
        if bvh.parents[j] < 0 or not axes or offset_len == 0:
            continue
        start = int(bvh.channel_start[j])
        values = np.broadcast_to(bvh.offsets[j], (bvh.num_frames, 3)).copy()
        for k in axes:
            values[:, "XYZ".index(chans[k][0])] = bvh.motion[:, start + k]
        if np.sqrt((values ** 2).sum(-1)).mean() < RELATIVE_POSITION_RATIO * offset_len:
            out.append(j)
    return out


# ----------------------------------------------------------------------------------- time

def resample(x: np.ndarray, src_fps: float, dst_fps: float) -> np.ndarray:
    """Linear interpolation in time: (F, ...) at ``src_fps`` -> (T, ...) at ``dst_fps``.

    T = floor((F - 1) * dst_fps / src_fps) + 1: frames at t = k / dst_fps inside the take.
    """
    n_src = x.shape[0]
    duration = (n_src - 1) / src_fps
    # BVH frame times are rounded (0.0333333 s for 30 fps), so a take whose end falls exactly on
    # an output frame may lose that last frame; the dataset was built so, keep it bit-identical.
    n_out = int(np.floor(duration * dst_fps + 1e-6)) + 1
    pos = np.arange(n_out) * (src_fps / dst_fps)  # fractional source frame index
    lo = np.minimum(np.floor(pos).astype(np.int64), n_src - 1)
    hi = np.minimum(lo + 1, n_src - 1)
    w = (pos - lo).reshape((-1,) + (1,) * (x.ndim - 1))
    return x[lo] * (1.0 - w) + x[hi] * w


# ----------------------------------------------------------------------------------- floor

MAX_FLOOR_TILT_DEG = 5.0  # a steeper fitted "floor" is terrain or a jump, not a capture tilt


def level_floor(joints: np.ndarray, fps: float) -> np.ndarray:
    """Rotate a take so its floor plane is horizontal (see :func:`floor_rotation`).
    joints: (T, 22, 3) metres -> (T, 22, 3)."""
    rot = floor_rotation(joints, fps)
    if rot is None:
        return joints
    pivot = joints[:, 0].mean(axis=0)
    return (joints - pivot) @ rot.T + pivot


def floor_rotation(joints: np.ndarray, fps: float) -> np.ndarray | None:
    """The rotation (3, 3) levelling a take's floor, or None to leave it alone.

    Some CMU captures have a floor tilted by ~1° (a walk's stance foot rises 5 cm over 3 m).
    The plane y = a x + b z + c is fitted by least squares to the lowest foot joint of the
    frames where that foot is (nearly) still (slope only along horizontal directions they span
    by >= 1 m), refitted on the half of them closest to it; None when the contacts span under
    1 m (in-place motions) or the fitted tilt exceeds 5°. joints: (T, 22, 3) metres.
    """
    from omni.motion.quaternion import qbetween_np, quat_to_matrix_np

    feet = np.array(FEET)
    lowest = feet[joints[:, feet, 1].argmin(axis=1)]  # (T,) joint index of the lowest foot
    points = joints[np.arange(len(joints)), lowest]
    if len(points) < 10:
        return None
    speed = np.linalg.norm(np.diff(points, axis=0), axis=-1) * fps
    contact = points[1:][speed < 0.5]
    if len(contact) < 10 or np.ptp(contact[:, [0, 2]], axis=0).max() < 1.0:
        return None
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
        return None
    return quat_to_matrix_np(qbetween_np(normal[None], np.array([[0.0, 1.0, 0.0]])))[0]
