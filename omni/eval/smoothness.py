"""What a viewer sees that a keyframe error hides: teleports, jitter and stretching bones.

A control met by moving one frame (a *teleport*) has a tiny keyframe error and a huge second
difference ``|p[f-1] - 2 p[f] + p[f+1]|`` at the keyframe, neighbours far from the target and
bones that stretch for a frame. These functions measure exactly that, per sample, in metres
at 20 fps, on joints ``[N, T, 22, 3]`` (y up) with the control mask ``[T, 22, 3]`` or
``[N, T, 22, 3]`` (bool, per joint / frame / axis).

Thresholds come from real motion (``real_motion_stats.json``, written by
``scripts/calibrate_real_motion.py`` from our train split): a keyframe *spikes* when the
controlled joint's second difference there exceeds ``max(3 cm, 1.5 x p95 of that joint in real
clips)``; the error one frame away is acceptable up to ``p95 per-frame travel + 2 cm``.
"""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from omni.motion import skeleton as sk

STATS_FILE = Path(__file__).with_name("real_motion_stats.json")
SPIKE_FACTOR = 1.5     # x the real p95 second difference
SPIKE_FLOOR_M = 0.03   # never call less than 3 cm a spike
NEIGHBOR_SLACK_M = 0.02  # + 2 cm over the real per-frame travel
# Bones: every joint but the root, to its parent.
BONES = tuple((j, sk.PARENTS[j]) for j in range(1, sk.NUM_JOINTS))


@lru_cache(maxsize=1)
def real_motion_stats() -> dict:
    """The calibrated per-joint statistics (p95 second difference and travel, metres)."""
    data = json.loads(STATS_FILE.read_text())
    for key in ("second_difference_p95_m", "travel_p95_m"):
        if len(data.get(key, ())) != sk.NUM_JOINTS:
            raise ValueError(f"{STATS_FILE}: {key} must list {sk.NUM_JOINTS} joints")
    return data


def spike_thresholds() -> np.ndarray:
    """(22,) metres: the second difference above which a keyframe counts as a spike."""
    p95 = np.asarray(real_motion_stats()["second_difference_p95_m"])
    return np.maximum(SPIKE_FLOOR_M, SPIKE_FACTOR * p95)


def neighbor_allowance() -> np.ndarray:
    """(22,) metres: the largest acceptable distance from the target one frame off a keyframe."""
    return np.asarray(real_motion_stats()["travel_p95_m"]) + NEIGHBOR_SLACK_M


def _joints(joints) -> np.ndarray:
    arr = np.asarray(joints, dtype=np.float64)
    if arr.ndim == 3:
        arr = arr[None]
    if arr.ndim != 4 or arr.shape[2:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"joints: expected [N, T, {sk.NUM_JOINTS}, 3], got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError("joints: contains NaN or inf")
    return arr


def second_difference(joints) -> np.ndarray:
    """``[N, T, 22]`` metres: |p[t-1] - 2 p[t] + p[t+1]| (0 on the first and last frame)."""
    j = _joints(joints)
    out = np.zeros(j.shape[:3])
    if j.shape[1] >= 3:
        out[:, 1:-1] = np.linalg.norm(j[:, :-2] - 2 * j[:, 1:-1] + j[:, 2:], axis=-1)
    return out


def mean_acceleration(joints, fps: int = sk.FPS) -> np.ndarray:
    """``[N]`` m/s²: the mean second difference over joints and interior frames, times fps²."""
    d2 = second_difference(joints)
    if d2.shape[1] < 3:
        return np.zeros(d2.shape[0])
    return d2[:, 1:-1].mean((1, 2)) * fps ** 2


def feet_travel(joints) -> np.ndarray:
    """``[N]`` metres: the farthest any foot joint (ankles, toes) gets from its first frame's place."""
    feet = _joints(joints)[:, :, (*sk.FOOT_LEFT, *sk.FOOT_RIGHT)]
    return np.linalg.norm(feet - feet[:, :1], axis=-1).max((1, 2))


def mean_jerk(joints, fps: int = sk.FPS) -> np.ndarray:
    """``[N]`` m/s³: the mean norm of the third difference over joints and frames, times fps³."""
    j = _joints(joints)
    if j.shape[1] < 4:
        return np.zeros(j.shape[0])
    third = j[:, 3:] - 3 * j[:, 2:-1] + 3 * j[:, 1:-2] - j[:, :-3]
    return np.linalg.norm(third, axis=-1).mean((1, 2)) * fps ** 3


def bone_lengths(joints) -> np.ndarray:
    """``[N, T, 21]`` metres: every bone (joint to parent) in every frame."""
    j = _joints(joints)
    child, parent = (np.array(x) for x in zip(*BONES))
    return np.linalg.norm(j[:, :, child] - j[:, :, parent], axis=-1)


def bone_length_cv(joints) -> np.ndarray:
    """``[N]``: the largest coefficient of variation over time of any bone (0 = rigid)."""
    lengths = bone_lengths(joints)
    cv = lengths.std(1) / np.maximum(lengths.mean(1), 1e-6)
    return cv.max(-1)


def _mask(mask, n: int, t: int) -> np.ndarray:
    m = np.asarray(mask, dtype=bool)
    if m.ndim == 3:
        m = np.broadcast_to(m[None], (n,) + m.shape)
    if m.shape != (n, t, sk.NUM_JOINTS, 3):
        raise ValueError(f"mask: expected [{n}, {t}, {sk.NUM_JOINTS}, 3] or [{t}, {sk.NUM_JOINTS}, 3], "
                         f"got {np.asarray(mask).shape}")
    return m


def keyframe_spike_metrics(joints, target, mask) -> list[dict[str, float | int | None]]:
    """Per sample: how the motion behaves *around* its keyframes.

    Returns one dict per sample with ``num_keyframes``; ``keyframe_spike_share`` (share of
    interior keyframes whose second difference exceeds :func:`spike_thresholds`; a keyframe
    with free neighbours on both sides counts, one at the very first / last frame cannot
    spike); ``max_keyframe_accel_m`` (largest second difference at a keyframe);
    ``neighbor_error_m`` (95th percentile over keyframes of the error one frame before / after,
    on the keyframe's axes, against the keyframe's target, minus nothing: raw metres);
    ``neighbor_excess_share`` (share of keyframe neighbours further than
    :func:`neighbor_allowance` from the target); ``neighbor2_error_m`` (the same at ±2);
    ``bone_jump_m`` (largest frame-to-frame change of any bone length within ±2 frames of a
    keyframe). All None without keyframes.
    """
    j = _joints(joints)
    n, t = j.shape[:2]
    m = _mask(mask, n, t)
    tgt = np.asarray(target, dtype=np.float64)
    if tgt.ndim == 3:
        tgt = np.broadcast_to(tgt[None], j.shape)
    if tgt.shape != j.shape:
        raise ValueError(f"target: expected the joints' shape {j.shape}, got {tgt.shape}")
    d2 = second_difference(j)
    thr, allow = spike_thresholds(), neighbor_allowance()
    bones = bone_lengths(j)
    bone_step = np.zeros((n, t))
    if t >= 2:
        bone_step[:, 1:] = np.abs(bones[:, 1:] - bones[:, :-1]).max(-1)
    out = []
    for i in range(n):
        frames, joints_k = np.nonzero(m[i].any(-1))
        if len(frames) == 0:
            out.append({"num_keyframes": 0, "keyframe_spike_share": None, "max_keyframe_accel_m": None,
                        "neighbor_error_m": None, "neighbor_excess_share": None, "neighbor2_error_m": None,
                        "bone_jump_m": None})
            continue
        interior = (frames > 0) & (frames < t - 1)
        accel = d2[i, frames, joints_k]
        spikes = (accel > thr[joints_k]) & interior
        near: dict[int, list[float]] = {1: [], 2: []}
        excess = []
        for f, jj in zip(frames, joints_k):
            axes = m[i, f, jj]
            for off in (1, 2):
                for g in (f - off, f + off):
                    if 0 <= g < t and not m[i, g, jj].any():  # a controlled neighbour is its own key
                        e = float(np.linalg.norm((j[i, g, jj] - tgt[i, f, jj]) * axes))
                        near[off].append(e)
                        if off == 1:
                            excess.append(e > allow[jj])
        lo, hi = np.clip(frames - 2, 0, t - 1), np.clip(frames + 2, 0, t - 1)
        bone_jump = max(float(bone_step[i, a:b + 1].max()) for a, b in zip(lo, hi))
        out.append({
            "num_keyframes": int(len(frames)),
            "keyframe_spike_share": float(spikes.sum() / max(int(interior.sum()), 1)),
            "max_keyframe_accel_m": float(accel.max()),
            "neighbor_error_m": float(np.percentile(near[1], 95)) if near[1] else 0.0,
            "neighbor_excess_share": float(np.mean(excess)) if excess else 0.0,
            "neighbor2_error_m": float(np.percentile(near[2], 95)) if near[2] else 0.0,
            "bone_jump_m": bone_jump,
        })
    return out
