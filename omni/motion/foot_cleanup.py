"""Foot-contact cleanup: planted feet stay planted (an optional post-process on joints).

1. *Contacts* per foot and frame: the model's own foot-contact channels (features 259..262,
   HumanML3D order: left ankle, left toe, right ankle, right toe) agree with the kinematics —
   the toe joint low (``height_max``) and slow (``speed_max``) — or the kinematics alone are
   unambiguous (very low and very slow). One- and two-frame gaps are closed, segments shorter
   than ``min_frames`` dropped.
2. *Root over the feet* (``anchor_root``, only for a motion without any control): a planted
   foot does not move, so the body does — every frame's horizontal travel is corrected by the
   slide of a foot planted on both that frame and the one before (lightly smoothed, so
   a change of stance does not jerk the root). A "kick" the network renders as a standing pose
   drifting forward at the data's mean root speed (0.55 m/s) then stands; a walk walks over
   its stance feet; with both feet planted the body follows the one that slides least. Then
   the body comes down onto (or up out of) the floor by the height of its lowest planted toe
   (``anchor_height``: the network left its post-kick stance 8 cm up). With a control both are
   off: shifting the body would move a controlled joint.
3. *Lock* (:func:`plant_segments`): during a contact segment the toe joint is pinned where it
   touched down, on the floor (height clamped into [0, 1 cm], where real planted toes are).
   A lock the hip can no longer reach gives way and the foot steps to where the network has
   it, at a real swing's pace, one foot at a time; between two locks the toe clears the floor
   as a real swing does. The pinning offset fades in and out over ``blend_frames`` beside the
   locks so nothing jumps.
4. *Leg IK*: the ankle and toe move by the same offset and the knee is re-solved analytically
   (two-bone IK with the original knee as the pole), so thigh and shin keep their lengths; an
   ankle out of the hip's reach comes back onto it. The hips never move in this step, so
   nothing above the legs changes.

A frame where the user controls any joint of that leg (knee, ankle, toe) is never touched, and
the lock fades out ``blend_frames`` before it: a controlled joint stays exactly on its target.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omni.motion import skeleton as sk

# (hip, knee, ankle, toe) per leg; the contact channels of its ankle and toe.
LEGS = {"left": (1, 4, 7, 10), "right": (2, 5, 8, 11)}
CONTACT_CHANNELS = {"left": (259, 260), "right": (261, 262)}
REACH_SHARE = 0.995   # a locked ankle stays within this share of thigh + shin from the hip
# Real planted toes (our data, foot < 0.2 m/s): height 0.2 cm median, 1.0 cm at the 95th
# percentile.
PLANTED_TOE_MAX_M = 0.01   # a lock's height is clamped into [0, this]: planted feet touch the floor
# m/s: a lock that gave way locks again once a swing this fast on average has caught the toe
# up (real strides: 0.7-1.4 m in 0.35-0.5 s)
SWING_SPEED = 1.5
SWING_FRAMES = 6           # about one swing (0.4 m at SWING_SPEED): no release this close before the other foot's
# A toe that travels d between two locks clears the floor by at least share * d, up to the
# maximum (real swings, toe joint above its lock heights: median 3.2 cm over 0.4-0.7 m, 4.8 cm
# over 0.7-1.0 m, 7.7 cm beyond; about 0.05 d).
SWING_LIFT_SHARE = 0.05
SWING_LIFT_MAX_M = 0.08
SWING_MAX_FRAMES = 20      # longer gaps between locks are not steps: left as they are


@dataclass(frozen=True)
class FootCleanupConfig:
    """Thresholds of :func:`clean_feet` (metres, metres per second, frames)."""

    height_max: float = 0.10      # a toe above this is never in contact
    speed_max: float = 1.2        # m/s: a toe faster than this is never in contact
    # Below sure_height (the skating metric's own "on the floor", 5 cm) and slower than
    # sure_speed, it is a contact whatever the model says: a swinging foot that low moves
    # faster (real walks: > 1.5 m/s), a slower one is sliding.
    sure_height: float = 0.05
    sure_speed: float = 1.0
    min_frames: int = 3
    blend_frames: int = 3
    anchor_root: bool = True      # the body moves over its planted feet (motions without a control)
    anchor_smooth_frames: float = 1.0   # Gaussian sigma of the root correction's per-frame steps

    def __post_init__(self) -> None:
        if not isinstance(self.anchor_root, bool):
            raise ValueError(f"FootCleanupConfig.anchor_root must be True or False, got {self.anchor_root!r}")
        if not self.anchor_smooth_frames >= 0:
            raise ValueError(f"FootCleanupConfig.anchor_smooth_frames must be >= 0, got {self.anchor_smooth_frames!r}")
        for name in ("height_max", "speed_max", "sure_height", "sure_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FootCleanupConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("min_frames", "blend_frames"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"FootCleanupConfig.{name} must be a positive int, got {v!r}")


def _segments(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) runs of True."""
    padded = np.concatenate([[False], flags, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return list(zip(edges[::2], edges[1::2]))


def _close_gaps(flags: np.ndarray, longest: int) -> np.ndarray:
    """``flags (T,)`` with runs of False of at most ``longest`` frames between two Trues set True."""
    out = flags.copy()
    for a, b in _segments(~flags):
        if 0 < a and b < len(flags) and b - a <= longest:
            out[a:b] = True
    return out


def detect_contacts(joints: np.ndarray, features: np.ndarray | None = None,
                    config: FootCleanupConfig = FootCleanupConfig(), fps: int = sk.FPS) -> dict[str, np.ndarray]:
    """``joints (T, 22, 3)`` metres (+ optional un-normalised ``features (T, 263)``) →
    ``{"left": bool (T,), "right": bool (T,)}`` contact per frame."""
    t = joints.shape[0]
    out = {}
    for side, (_, _, _, toe) in LEGS.items():
        p = joints[:, toe]
        speed = np.zeros(t)
        if t > 1:
            v = np.linalg.norm(p[1:] - p[:-1], axis=-1) * fps
            speed = np.concatenate([[v[0]], 0.5 * (v[1:] + v[:-1]), [v[-1]]]) if t > 2 else np.r_[v, v]
        low_slow = (p[:, 1] < config.height_max) & (speed < config.speed_max)
        sure = (p[:, 1] < config.sure_height) & (speed < config.sure_speed)
        if features is not None:
            said = (features[:, list(CONTACT_CHANNELS[side])] > 0.5).any(-1)
            flags = (said & low_slow) | sure
        else:
            flags = sure
        flags = _close_gaps(flags, 2)   # 1-2 frame gaps between contacts
        for a, b in _segments(flags):
            if b - a < config.min_frames:
                flags[a:b] = False
        out[side] = flags
    return out


def anchor_root(joints: np.ndarray, contacts: dict[str, np.ndarray], smooth_frames: float = 1.0) -> np.ndarray:
    """``joints (T, 22, 3)`` shifted horizontally, frame by frame, so that a foot planted on a
    frame and the one before (``contacts`` per side, (T,) bool) does not slide: each frame's step
    is minus the toe travel of the planted foot that slides least, smoothed by a Gaussian of
    ``smooth_frames`` (0: none), then accumulated. Heights never change."""
    t = joints.shape[0]
    slides = []                                              # per side: (T, 2) travel, inf if not planted
    for side, (_, _, _, toe) in LEGS.items():
        both = np.r_[False, contacts[side][1:] & contacts[side][:-1]]
        travel = np.zeros((t, 2))
        travel[1:] = joints[1:, toe][:, [0, 2]] - joints[:-1, toe][:, [0, 2]]
        slides.append(np.where(both[:, None], travel, np.inf))
    slides = np.stack(slides)                                # (2, T, 2)
    # the body follows the planted foot that slides least: a glide moves both feet with the body,
    # a skating foot beside a standing one is the foot's fault, not the body's (the lock fixes it)
    planted = np.isfinite(slides[..., 0])                    # (2, T)
    size = np.where(planted, np.linalg.norm(np.where(planted[..., None], slides, 0.0), axis=-1), np.inf)
    least = np.argmin(size, axis=0)                          # (T,)
    chosen = slides[least, np.arange(t)]
    step = _smooth(-np.where(np.isfinite(chosen), chosen, 0.0), smooth_frames)  # the total is kept
    shift = np.cumsum(step, axis=0)
    out = joints.copy()
    out[:, :, 0] += shift[:, None, 0]
    out[:, :, 2] += shift[:, None, 1]
    return out


def anchor_height(joints: np.ndarray, contacts: dict[str, np.ndarray], smooth_frames: float = 2.0) -> np.ndarray:
    """``joints (T, 22, 3)`` shifted vertically so the lowest planted toe (``contacts`` per side)
    touches the floor (height in [0, ``PLANTED_TOE_MAX_M``]): a body floating with straight
    legs comes down, one sunk into the floor comes up. Frames with no planted foot (a jump's
    flight) take the shift interpolated between their neighbours, then the shift is smoothed by
    a Gaussian of ``smooth_frames``. Only heights change."""
    t = joints.shape[0]
    toes = np.stack([joints[:, LEGS[side][3], 1] for side in LEGS], -1)                 # (T, 2)
    planted = np.stack([contacts[side] for side in LEGS], -1)
    frames = np.flatnonzero(planted.any(-1))
    if len(frames) == 0:
        return joints
    lowest = np.where(planted, toes, np.inf).min(-1)[frames]
    need = np.clip(lowest, 0.0, PLANTED_TOE_MAX_M) - lowest
    shift = np.interp(np.arange(t), frames, need)
    shift = _smooth(shift[:, None], smooth_frames, edge="edge")[:, 0]
    out = joints.copy()
    out[:, :, 1] += shift[:, None]
    return out


def _smooth(x: np.ndarray, sigma: float, edge: str = "constant") -> np.ndarray:
    """Gaussian smoothing of ``x (T, C)`` along time (``sigma`` frames, 0: none); ``edge``
    pads as :func:`numpy.pad` (``"constant"``: zeros, which keeps the sum of per-frame steps)."""
    if sigma <= 0 or len(x) < 2:
        return x
    radius = int(np.ceil(3 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(x, ((radius, radius), (0, 0)), mode=edge)
    return np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(x.shape[1])], -1)


def plant_segments(joints: np.ndarray, flags: np.ndarray, leg: tuple[int, int, int, int], fps: int = sk.FPS,
                   other_swings: np.ndarray | None = None) -> list[tuple[int, int, np.ndarray]]:
    """The locks of one foot (``leg`` = hip, knee, ankle, toe joints): ``[(start, end, toe
    position (3,))]`` for the contact ``flags (T,)``.

    A lock holds the toe where it touched down (height clamped into [0, ``PLANTED_TOE_MAX_M``])
    until the hip can no longer reach it (``REACH_SHARE`` of thigh + shin); then it gives way
    and the foot steps (a network that glides the body off its feet, or shuffles a foot after
    it, renders a step without lifting it; held, the lock would drag the foot and lift it off
    the floor), but not while the other foot swings (``other_swings (T,)`` bool): one foot
    steps at a time. The toe locks again (where the network has it then) once a ``SWING_SPEED``
    swing can have caught it up."""
    from omni.motion.representation import TARGET_BONE_LENGTHS

    hip, knee, ankle, toe = leg
    limit = REACH_SHARE * (TARGET_BONE_LENGTHS[knee] + TARGET_BONE_LENGTHS[ankle])
    busy = np.zeros(len(flags), dtype=bool)
    if other_swings is not None:   # no release within one swing's time before the other foot swings
        for k in np.flatnonzero(other_swings):
            busy[max(k - SWING_FRAMES, 0):k + 1] = True
    locks = []
    for a, b in _segments(flags):
        while a < b:
            lock = joints[a, toe].copy()
            lock[1] = min(max(lock[1], 0.0), PLANTED_TOE_MAX_M)
            # a foot only a straighter-than-straight leg would put on the floor goes as low as it reaches
            rise = joints[a, ankle, 1] - joints[a, toe, 1]
            flat = float(np.linalg.norm((joints[a, ankle] + lock - joints[a, toe] - joints[a, hip])[[0, 2]]))
            if flat < limit:
                lock[1] = min(max(lock[1], joints[a, hip, 1] - np.sqrt(limit ** 2 - flat ** 2) - rise + 1e-6),
                               max(joints[a, toe, 1], lock[1]))
            locked_ankle = joints[a:b, ankle] + (lock - joints[a:b, toe])
            away = (np.linalg.norm(locked_ankle - joints[a:b, hip], axis=-1) > limit) & ~busy[a:b]
            end = a + int(np.argmax(away)) if away.any() else b
            if end > a:
                locks.append((a, end, lock))
            if end == b:
                break
            # the swing needs the frames a real one would take to catch the toe up
            behind = np.linalg.norm((joints[end:b, toe] - lock)[:, [0, 2]], axis=-1)
            caught = np.arange(end, b) - (end - 1) >= behind / (SWING_SPEED / fps)
            a = max(end + int(np.argmax(caught)), a + 1) if caught.any() else b
    return locks


def _ramp_weights(flags: np.ndarray, blend: int) -> np.ndarray:
    """1 inside contact segments, fading linearly to 0 over ``blend`` frames outside them."""
    t = len(flags)
    idx = np.flatnonzero(flags)
    if len(idx) == 0:
        return np.zeros(t)
    dist = np.abs(np.arange(t)[:, None] - idx[None, :]).min(1)
    return np.clip(1.0 - dist / (blend + 1.0), 0.0, 1.0)


def two_bone_ik(hip: np.ndarray, knee: np.ndarray, ankle_target: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Knee position ``(T, 3)`` that keeps thigh ``l1`` and shin ``l2`` with the ankle at
    ``ankle_target``, bending in the plane of the original knee (the pole)."""
    d = ankle_target - hip
    dist = np.linalg.norm(d, axis=-1, keepdims=True).clip(1e-6, None)
    reach = np.clip(dist, abs(l1 - l2) + 1e-6, l1 + l2 - 1e-6)
    axis = d / dist
    # distance along the hip->ankle axis to the knee's projection, and the knee's offset from it
    a = (l1 ** 2 - l2 ** 2 + reach ** 2) / (2 * reach)
    h = np.sqrt(np.clip(l1 ** 2 - a ** 2, 0.0, None))
    pole = knee - hip
    pole = pole - (pole * axis).sum(-1, keepdims=True) * axis
    pole_n = np.linalg.norm(pole, axis=-1, keepdims=True)
    fallback = np.cross(axis, np.array([1.0, 0.0, 0.0]))  # knee forward-ish if the leg is straight
    pole = np.where(pole_n > 1e-6, pole / pole_n.clip(1e-6, None), fallback / np.linalg.norm(fallback, axis=-1, keepdims=True).clip(1e-6, None))
    return hip + axis * a + pole * h


def clean_feet(joints: np.ndarray, features: np.ndarray | None = None, control_mask: np.ndarray | None = None,
               config: FootCleanupConfig = FootCleanupConfig()) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Lock planted feet (without a control, first carry the body over them: :func:`anchor_root`).
    ``joints (T, 22, 3)`` metres, ``features (T, 263)`` un-normalised (for
    the contact channels), ``control_mask (T, 22, 3)`` bool (frames/joints the user pinned).

    Returns (cleaned joints (T, 22, 3) float32, the contacts used per side)."""
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"joints: expected (T, {sk.NUM_JOINTS}, 3), got {joints.shape}")
    t = joints.shape[0]
    if features is not None and np.shape(features) != (t, sk.FEATURE_DIM):
        raise ValueError(f"features: expected ({t}, {sk.FEATURE_DIM}), got {np.shape(features)}")
    if control_mask is not None and np.shape(control_mask) != (t, sk.NUM_JOINTS, 3):
        raise ValueError(f"control_mask: expected ({t}, {sk.NUM_JOINTS}, 3), got {np.shape(control_mask)}")
    from omni.motion.representation import TARGET_BONE_LENGTHS

    contacts = detect_contacts(joints, features, config)
    if config.anchor_root and (control_mask is None or not np.asarray(control_mask).any()):
        joints = anchor_height(anchor_root(joints, contacts, config.anchor_smooth_frames), contacts)
    out = joints.copy()
    swinging = np.zeros(t, dtype=bool)    # frames where the foot already cleaned swings between locks
    for side, (hip, knee, ankle, toe) in LEGS.items():
        locks = plant_segments(joints, contacts[side], (hip, knee, ankle, toe), other_swings=swinging)
        for (_, b, _), (a, _, _) in zip(locks[:-1], locks[1:]):
            swinging[b:a] = True
        if not locks:
            continue
        # The toe is pinned where it touched down, and the pinning offset fades in / out over
        # blend_frames beside the segment, so the toe's path stays continuous. (Pinning to the
        # segment's median with the offset zero outside it jumped at every segment's ends: a
        # skating stance foot's 22 cm in one frame, measured.)
        locked = np.zeros(t, dtype=bool)
        for a, b, _ in locks:
            locked[a:b] = True
        offset = np.zeros((t, 3))
        for a, b, lock in locks:
            offset[a:b] = lock - joints[a:b, toe]
        swings = [(b, a, start, end) for (_, b, start), (a, _, end) in zip(locks[:-1], locks[1:])
                  if a - b <= SWING_MAX_FRAMES]
        held = locked.copy()      # locked or swinging between two locks: no fade there
        for b, a, _, _ in swings:
            held[b:a] = True
        for a, b, _ in locks:    # a lock's offset fades out beside it, except into a swing
            for k in range(1, config.blend_frames + 1):
                fade = 1.0 - k / (config.blend_frames + 1.0)
                if a - k >= 0 and not held[a - k]:
                    offset[a - k] += fade * offset[a]
                if b - 1 + k < t and not held[b - 1 + k]:
                    offset[b - 1 + k] += fade * offset[b - 1]
        # Between two locks the foot swings: the offset goes linearly from one lock's to the
        # next, and the toe clears the floor by at least a share of the distance it travels (a
        # real step's arc), so a foot the network only slides forward steps; a swing that
        # already lifts higher keeps its own height.
        for b, a, start, end in swings:
            gap = a - b
            phase = np.arange(1, gap + 1) / (gap + 1.0)
            offset[b:a] = offset[b - 1] + phase[:, None] * (offset[a] - offset[b - 1])
            travel = float(np.linalg.norm((end - start)[[0, 2]]))
            if travel < 2 * PLANTED_TOE_MAX_M:
                continue
            floor = start[1] + phase * (end[1] - start[1])
            clear = floor + min(SWING_LIFT_SHARE * travel, SWING_LIFT_MAX_M) * np.sin(np.pi * phase)
            offset[b:a, 1] += np.maximum(clear - (joints[b:a, toe, 1] + offset[b:a, 1]), 0.0)
        # never move a leg the user pinned, fade out before it; a leg keyed every few frames
        # (a held foot, a sit's knees) is pinned between its keys too: a lock on the frames
        # between would pull the foot off its keys and back every other frame (measured: a
        # sit's feet keyed every 2nd frame jittered 3.3 cm a frame while seated)
        pinned = (np.zeros(t, dtype=bool) if control_mask is None
                  else _close_gaps(control_mask[:, [knee, ankle, toe]].any((-1, -2)), config.blend_frames))
        offset *= (1.0 - _ramp_weights(pinned, config.blend_frames))[:, None]
        thigh, shin = TARGET_BONE_LENGTHS[knee], TARGET_BONE_LENGTHS[ankle]
        # A lock the hip cannot reach gives way: the ankle comes back onto the leg's reach (the
        # foot slides a little) instead of the shin stretching (measured: locks beyond reach
        # left a bone CV of 2-3 % on controlled samples whose bones were rigid, 0.1-0.4 %). The
        # same for a foot the network left out of reach, unless the user pinned that leg.
        reach = joints[:, ankle] + offset - joints[:, hip]
        dist = np.linalg.norm(reach, axis=-1, keepdims=True)
        limit = REACH_SHARE * (thigh + shin)
        free = ~pinned
        offset = offset + np.where((dist > limit) & free[:, None], reach * (limit / np.maximum(dist, 1e-9) - 1.0), 0.0)
        moved = np.abs(offset).sum(-1) > 0
        new_ankle = joints[:, ankle] + offset
        out[:, toe] = joints[:, toe] + offset
        out[:, ankle] = new_ankle
        new_knee = two_bone_ik(joints[:, hip], joints[:, knee], new_ankle, thigh, shin)
        # the IK knee wherever the foot moved (the blend is already in the ankle's offset; blending
        # the knee again would bend the bones), the model's knee elsewhere
        out[:, knee] = np.where(moved[:, None], new_knee, joints[:, knee])
    return out.astype(np.float32), contacts
