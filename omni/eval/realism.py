"""Does a motion move like a person? Per-motion realism measures for the quality report.

All on one motion ``joints (T, 22, 3)`` metres, y up, 20 fps (floor at y = 0), compared in the
report with real clips of the same action:

* ``accel_m_s2`` / ``jerk_m_s3``: mean joint acceleration and jerk (``omni.eval.smoothness``);
* ``skating``: the official foot skating ratio (``omni.eval.metrics.foot_skating_ratio``);
* ``bone_cv_pct``: the largest coefficient of variation over time of any bone length, in %;
* ``contact_alternations_per_s``: how often the supporting foot changes sides (a walk: ~2/s);
* ``penetration_cm``: mean depth of the lowest joint below the floor; ``penetration_share``: the
  share of frames more than 2 cm below it;
* ``float_share``: the share of frames whose lowest joint is more than 5 cm above the floor
  (flight phases of runs and jumps count too: compare with the real clips of the label);
* ``speed_spike_share``: the share of joint-frames whose per-frame travel exceeds twice the
  joint's 95th percentile in real motion (``real_motion_stats.json``): teleports and flutter;
* ``glide_share``: the share of frames where the body travels (pelvis faster than 0.15 m/s)
  with both feet on the floor and neither standing still (the slower toe moves at half the
  pelvis' speed or more): a glide. The skating ratio misses it below its 0.5 m/s threshold
  (measured: a "kick" drifting forward at 0.2 m/s scored a skating ratio of 0.01).
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from omni.motion import skeleton as sk

from . import smoothness
from .metrics import foot_skating_ratio

CONTACT_HEIGHT_M = 0.05      # the skating ratio's contact height
CONTACT_SPEED_M_S = 0.5      # ... and its speed
MIN_SUPPORT_FRAMES = 2       # a single-support phase must last 0.1 s to count
PENETRATION_M = 0.02
FLOAT_M = 0.05
SPEED_SPIKE_FACTOR = 2.0
GLIDE_SPEED_M_S = 0.15       # the pelvis travels faster than this ...
GLIDE_FOOT_SHARE = 0.5       # ... and the slower toe, low, at least this share of its speed

REALISM_KEYS: tuple[str, ...] = (
    "accel_m_s2", "jerk_m_s3", "skating", "bone_cv_pct", "contact_alternations_per_s", "penetration_cm",
    "penetration_share", "float_share", "speed_spike_share", "glide_share",
)
REALISM_HEADERS: dict[str, str] = {
    "accel_m_s2": "accel m/s²", "jerk_m_s3": "jerk m/s³", "skating": "skating", "bone_cv_pct": "bone CV %",
    "contact_alternations_per_s": "foot alt./s", "penetration_cm": "below floor cm",
    "penetration_share": "frames < −2 cm", "float_share": "frames > 5 cm up", "speed_spike_share": "speed spikes",
    "glide_share": "gliding",
}


def _check(joints: np.ndarray) -> np.ndarray:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (sk.NUM_JOINTS, 3) or j.shape[0] < 4:
        raise ValueError(f"joints: expected shape (T >= 4, {sk.NUM_JOINTS}, 3), got {j.shape}")
    if not np.isfinite(j).all():
        raise ValueError("joints: contains NaN or inf")
    return j


def contact_alternations_per_s(joints: np.ndarray) -> float:
    """Changes of the single supporting foot per second (``joints (T, 22, 3)``).

    A foot is in contact when it is below 5 cm and moves slower than 0.5 m/s horizontally
    (lightly smoothed, sigma 1 frame); a frame with exactly one foot in contact is a
    single-support frame of that foot; runs of >= 2 such frames form the support sequence,
    and every left <-> right change in it counts.
    """
    j = gaussian_filter1d(_check(joints), 1.0, axis=0, mode="nearest")
    feet = j[:, list(sk.SKATING_JOINTS)]                                   # (T, 2, 3) left, right
    speed = np.linalg.norm(np.diff(feet[:, :, [0, 2]], axis=0), axis=-1) * sk.FPS   # (T-1, 2)
    contact = (feet[1:, :, 1] < CONTACT_HEIGHT_M) & (speed < CONTACT_SPEED_M_S)
    single = np.where(contact[:, 0] & ~contact[:, 1], 0, np.where(contact[:, 1] & ~contact[:, 0], 1, -1))
    phases: list[int] = []
    run_side, run_len = -1, 0
    for side in list(single) + [-1]:
        if side == run_side:
            run_len += 1
            continue
        if run_side >= 0 and run_len >= MIN_SUPPORT_FRAMES and (not phases or phases[-1] != run_side):
            phases.append(run_side)
        run_side, run_len = side, 1
    return max(len(phases) - 1, 0) / ((j.shape[0] - 1) / sk.FPS)


def speed_spike_share(joints: np.ndarray) -> float:
    """Share of joint-frames travelling more than 2x the joint's real p95 per-frame travel."""
    j = _check(joints)
    travel = np.linalg.norm(np.diff(j, axis=0), axis=-1)                   # (T-1, 22)
    limit = SPEED_SPIKE_FACTOR * np.asarray(smoothness.real_motion_stats()["travel_p95_m"])
    return float((travel > limit).mean())


def glide_share(joints: np.ndarray) -> float:
    """Share of frame pairs where the body glides (see the module docstring), ``joints (T, 22, 3)``."""
    j = _check(joints)
    speed = np.linalg.norm(np.diff(j[:, :, [0, 2]], axis=0), axis=-1) * sk.FPS        # (T-1, 22)
    feet = list(sk.SKATING_JOINTS)
    low = (j[1:, feet, 1] < CONTACT_HEIGHT_M).all(-1) & (j[:-1, feet, 1] < CONTACT_HEIGHT_M).all(-1)
    pelvis = speed[:, 0]
    gliding = (pelvis > GLIDE_SPEED_M_S) & low & (speed[:, feet].min(-1) >= GLIDE_FOOT_SHARE * pelvis)
    return float(gliding.mean())


def realism_metrics(joints: np.ndarray) -> dict[str, float]:
    """Every :data:`REALISM_KEYS` measure of one motion ``joints (T >= 4, 22, 3)``."""
    j = _check(joints)
    lowest = j[:, :, 1].min(1)                                             # (T,)
    batch = j[None]
    return {
        "accel_m_s2": float(smoothness.mean_acceleration(batch)[0]),
        "jerk_m_s3": float(smoothness.mean_jerk(batch)[0]),
        "skating": float(foot_skating_ratio(batch)[0]),
        "bone_cv_pct": float(smoothness.bone_length_cv(batch)[0] * 100.0),
        "contact_alternations_per_s": contact_alternations_per_s(j),
        "penetration_cm": float(np.maximum(-lowest, 0.0).mean() * 100.0),
        "penetration_share": float((lowest < -PENETRATION_M).mean()),
        "float_share": float((lowest > FLOAT_M).mean()),
        "speed_spike_share": speed_spike_share(j),
        "glide_share": glide_share(j),
    }
