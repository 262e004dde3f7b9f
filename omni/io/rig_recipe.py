"""Place the 22 SMPL joints on any humanoid rig whose body parts are known (:class:`Landmarks`).

Limb joints map one to one (hip, knee, ankle, ball of the foot, shoulder, elbow, wrist). The
centre line is a polyline (:attr:`Landmarks.axis`, from the hips' common ancestor up the spine
and neck to the head's tip) on which the pelvis, spine1..3, neck and head are placed by height
and arc length with the proportions our two training rigs' hand-tuned maps give
(``benchmarks/calibrate_rig_recipe.py`` measures them; :mod:`omni.io.bvh_maps`):

* pelvis at 0.19 thigh lengths above the hip joints' midpoint (along the body's up axis);
* spine1, spine2, spine3 at 0.27, 0.45, 0.52 of the pelvis->neck arc;
* the neck at the rig's neck joint (or, without one, 0.18 shoulder widths above the shoulders);
* the head 0.34 pelvis->neck arcs beyond the neck, along the neck/head bones;
* each collar at the rig's clavicle joint when it sits out from the spine (>= 30 % of the
  shoulder's distance), else 42 % of the way out towards the shoulder.

Points fall inside (or extrapolate) one source bone, so rigid bones stay rigid. Heights and
lengths are medians/means over calibration frames of the take, not the rest pose, so rigs whose
rest pose is not a standing human (LAFAN1's) work too.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omni.io.bvh_maps import JointSpec, spec_weights
from omni.io.bvh_reader import Bvh
from omni.motion import skeleton as sk

K_PELVIS = 0.19
SPINE_FRACTIONS = (0.268, 0.447, 0.524)
K_HEAD = 0.34
K_NECK = 0.18
K_COLLAR = 0.42
MIN_COLLAR = 0.3
HEAD_TIP_COS = 0.6        # a head child this aligned with the neck->head bone is the head's tip
CALIBRATION_FRAMES = 64


@dataclass(frozen=True)
class Landmarks:
    """Body parts as joint indices of one Bvh: (left, right) pairs, the centre ``axis`` and
    where on it the neck is (``neck`` indexes ``axis``; None: placed by height)."""
    hip: tuple[int, int]
    knee: tuple[int, int]
    ankle: tuple[int, int]
    foot: tuple[int | None, int | None]
    collar: tuple[int | None, int | None]
    shoulder: tuple[int, int]
    elbow: tuple[int, int]
    wrist: tuple[int, int]
    axis: tuple[int, ...]
    neck: int | None


# ----------------------------------------------------------------------------------- tree helpers

def ancestors(bvh: Bvh, j: int) -> list[int]:
    """``[j, parent(j), ..., root]``."""
    out = [j]
    while bvh.parents[out[-1]] >= 0:
        out.append(int(bvh.parents[out[-1]]))
    return out


def lca(bvh: Bvh, *joints: int) -> int:
    """Lowest common ancestor of the joints."""
    common = set(ancestors(bvh, joints[0]))
    for j in joints[1:]:
        common &= set(ancestors(bvh, j))
    return next(a for a in ancestors(bvh, joints[0]) if a in common)


def path_down(bvh: Bvh, top: int, bottom: int) -> list[int]:
    """``[top, ..., bottom]`` for ``top`` an ancestor of ``bottom``."""
    up = ancestors(bvh, bottom)
    return list(reversed(up[: up.index(top) + 1]))


def calibration_frames(bvh: Bvh, count: int = CALIBRATION_FRAMES) -> np.ndarray:
    """Up to ``count`` frame indices spread evenly over the take."""
    return np.unique(np.linspace(0, bvh.num_frames - 1, min(count, bvh.num_frames)).round().astype(np.int64))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def head_tip(bvh: Bvh, head: int, positions: np.ndarray) -> int | None:
    """The head's child that continues the neck->head bone (a head-top End Site), if any:
    eyes or a jaw point elsewhere. positions: (F, J, 3) calibration frames."""
    parent = int(bvh.parents[head])
    if parent < 0:
        return None
    bone = _unit(positions[:, head] - positions[:, parent])
    best, best_len = None, 0.0
    for c in bvh.children(head):
        d = positions[:, c] - positions[:, head]
        length = float(np.median(np.linalg.norm(d, axis=-1)))
        if length > 1e-9 and float((_unit(d) * bone).sum(-1).mean()) >= HEAD_TIP_COS and length > best_len:
            best, best_len = c, length
    return best


def named_axis(bvh: Bvh, hips: tuple[int, int], neck: int, head: int, positions: np.ndarray) -> tuple[tuple[int, ...], int]:
    """Centre axis of a named rig: hips' common ancestor -> neck -> head (-> head tip).

    Returns (axis, index of the neck in it). Raises ``ValueError`` when the head is not below
    the neck.
    """
    base = lca(bvh, *hips)
    if base not in ancestors(bvh, neck):
        base = lca(bvh, base, neck)
    if neck not in ancestors(bvh, head):
        raise ValueError(f"{bvh.path or 'BVH'}: the head joint {bvh.joint_names[head]!r} is not below "
                         f"the neck joint {bvh.joint_names[neck]!r}")
    axis = path_down(bvh, base, neck)
    neck_at = len(axis) - 1
    axis += path_down(bvh, neck, head)[1:]
    tip = head_tip(bvh, head, positions)
    if tip is not None:
        axis.append(tip)
    return tuple(axis), neck_at


def foot_point(bvh: Bvh, ankle: int, positions: np.ndarray) -> int:
    """The ball of the foot for a rig without a named toe: the ankle's child with the longest
    bone (a toe joint or the foot's End Site). Raises when the ankle has no child."""
    kids = bvh.children(ankle)
    if not kids:
        raise ValueError(f"{bvh.path or 'BVH'}: cannot place the foot: ankle {bvh.joint_names[ankle]!r} "
                         "has no toe joint or End Site")
    return max(kids, key=lambda c: float(np.median(np.linalg.norm(positions[:, c] - positions[:, ankle], axis=-1))))


# ----------------------------------------------------------------------------------- placement

class _Polyline:
    """The centre axis as a polyline of non-coincident joints, addressed by arc length."""

    def __init__(self, bvh: Bvh, axis: tuple[int, ...], positions: np.ndarray, eps: float):
        self.names = bvh.joint_names
        self.kept: list[int] = [axis[0]]
        self.index_of: dict[int, int] = {axis[0]: 0}   # axis joint -> polyline node (merged when coincident)
        for j in axis[1:]:
            d = float(np.median(np.linalg.norm(positions[:, j] - positions[:, self.kept[-1]], axis=-1)))
            if d > eps:
                self.kept.append(j)
            self.index_of[j] = len(self.kept) - 1
        if len(self.kept) < 2:
            raise ValueError(f"{bvh.path or 'BVH'}: the spine/neck/head chain has no length")
        p = positions[:, self.kept]                                   # (F, K, 3)
        self.seg = np.median(np.linalg.norm(np.diff(p, axis=1), axis=-1), axis=0)   # (K-1,)
        self.s = np.concatenate([[0.0], np.cumsum(self.seg)])        # (K,)
        self.points = p

    def spec(self, s: float) -> JointSpec:
        """The point at arc length ``s`` (extrapolated along the end bones) as a map entry."""
        k = int(np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.seg) - 1))
        t = (s - self.s[k]) / self.seg[k]
        a, b = self.names[self.kept[k]], self.names[self.kept[k + 1]]
        if abs(t) < 1e-4:
            return a
        if abs(t - 1.0) < 1e-4:
            return b
        return {"lerp": [a, b], "t": round(float(t), 4)}

    def at_height(self, heights: np.ndarray, target: float) -> float:
        """Arc length where the mean height along the axis first reaches ``target``."""
        for k in range(len(self.seg)):
            lo, hi = heights[k], heights[k + 1]
            if (lo - target) * (hi - target) <= 0 and hi != lo:
                return float(self.s[k] + (target - lo) / (hi - lo) * self.seg[k])
        k = 0 if abs(target - heights[0]) < abs(target - heights[-1]) else len(self.seg) - 1
        slope = (heights[k + 1] - heights[k]) / self.seg[k]
        if abs(slope) < 1e-9:
            return float(self.s[k])
        return float(self.s[k] + (target - heights[k]) / slope)


def evaluate(bvh: Bvh, spec: JointSpec, positions: np.ndarray) -> np.ndarray:
    """(F, 3) positions of one map entry over the calibration frames."""
    return sum(w * positions[:, bvh.joint_names.index(n)] for n, w in spec_weights("point", spec, bvh.path).items())


def _lateral(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance of points p (F, 3) from the lines a->b (F, 3 each)."""
    axis = _unit(b - a)
    v = p - a
    return float(np.linalg.norm(v - (v * axis).sum(-1, keepdims=True) * axis, axis=-1).mean())


def place_joints(bvh: Bvh, lm: Landmarks, positions: np.ndarray) -> dict[str, JointSpec]:
    """The joint map (SMPL joint -> entry with the rig's names) for landmarks ``lm``.

    positions: (F, J, 3) calibration frames (:func:`calibration_frames`), file units.
    """
    names = bvh.joint_names
    hip_mid = 0.5 * (positions[:, lm.hip[0]] + positions[:, lm.hip[1]])
    shoulder_mid = 0.5 * (positions[:, lm.shoulder[0]] + positions[:, lm.shoulder[1]])
    up = _unit(shoulder_mid - hip_mid)                                   # (F, 3)
    thigh = float(np.mean([np.median(np.linalg.norm(positions[:, h] - positions[:, k], axis=-1))
                           for h, k in zip(lm.hip, lm.knee)]))
    line = _Polyline(bvh, lm.axis, positions, eps=1e-3 * thigh)
    heights = ((line.points - hip_mid[:, None]) * up[:, None]).sum(-1).mean(0)   # (K,)
    s_pelvis = line.at_height(heights, K_PELVIS * thigh)
    if lm.neck is not None:
        s_neck = float(line.s[line.index_of[lm.axis[lm.neck]]])
    else:
        width = float(np.median(np.linalg.norm(positions[:, lm.shoulder[0]] - positions[:, lm.shoulder[1]], axis=-1)))
        shoulder_h = float(((shoulder_mid - hip_mid) * up).sum(-1).mean())
        s_neck = line.at_height(heights, shoulder_h + K_NECK * width)
    if s_neck <= s_pelvis:
        raise ValueError(f"{bvh.path or 'BVH'}: the neck is not above the pelvis on the spine "
                         f"({' -> '.join(names[j] for j in lm.axis)})")
    spine = s_neck - s_pelvis
    out: dict[str, JointSpec] = {"pelvis": line.spec(s_pelvis), "neck": line.spec(s_neck),
                                 "head": line.spec(s_neck + K_HEAD * spine)}
    for name, frac in zip(("spine1", "spine2", "spine3"), SPINE_FRACTIONS):
        out[name] = line.spec(s_pelvis + frac * spine)
    pelvis_p, neck_p = evaluate(bvh, out["pelvis"], positions), evaluate(bvh, out["neck"], positions)
    for i, side in enumerate(("left", "right")):
        out[f"{side}_hip"], out[f"{side}_knee"] = names[lm.hip[i]], names[lm.knee[i]]
        out[f"{side}_ankle"] = names[lm.ankle[i]]
        foot = lm.foot[i] if lm.foot[i] is not None else foot_point(bvh, lm.ankle[i], positions)
        out[f"{side}_foot"] = names[foot]
        out[f"{side}_shoulder"], out[f"{side}_elbow"] = names[lm.shoulder[i]], names[lm.elbow[i]]
        out[f"{side}_wrist"] = names[lm.wrist[i]]
        shoulder = lm.shoulder[i]
        base = lm.collar[i] if lm.collar[i] is not None else int(bvh.parents[shoulder])
        l_shoulder = _lateral(positions[:, shoulder], pelvis_p, neck_p)
        l_base = _lateral(positions[:, base], pelvis_p, neck_p)
        if lm.collar[i] is not None and l_base >= MIN_COLLAR * l_shoulder:
            out[f"{side}_collar"] = names[base]
        else:
            t = float(np.clip((K_COLLAR * l_shoulder - l_base) / max(l_shoulder - l_base, 1e-12), 0.0, 0.9))
            out[f"{side}_collar"] = names[base] if t < 1e-4 else {"lerp": [names[base], names[shoulder]], "t": round(t, 4)}
    return {n: out[n] for n in sk.JOINT_NAMES}
