"""Put a real clip's gait onto a pelvis path (ours, beyond the paper): the retrieval start for a
sketched trajectory.

A pelvis path dragged through the model by spatial guidance alone comes out as a body that
glides along it without stepping (measured: pelvis circle, feet as fast as the pelvis, skating
0.95). Starting the sampler instead from a real walk laid onto the path gives it the walk's
steps: the clip is played back at the path's speed (time-warped by arc length, the playback rate
limited to ``RATE_LIMITS`` so a step still looks like a step), its pelvis is put on the path and
the body turned with the path's direction, and the denoiser then makes it new under the prompt.
How long the steps survive is the model's: the whole 196 frames under a walking prompt, about
60–90 frames on the official violin circle, after which today's model glides again (rendered
and measured; docs/RESULTS.md, control quality).

Frame 0 stays at the origin facing +z, as every motion of the 263-d representation does: the
turn onto the path's direction is eased in over ``TURN_IN_FRAMES``.
"""
from __future__ import annotations

import numpy as np

from omni.motion.representation import facing_yaw, rotate_yaw

MIN_PATH_M = 0.3          # a shorter pelvis path is a pose, not a route: no warping
MIN_MOVING_SHARE = 0.6    # a route that moves on fewer of its frames is not walked either
RATE_LIMITS = (0.5, 2.0)  # clip frames per output frame
PLAYBACK_RATES = (1.0, 0.75, 0.5)  # constant rates a clip is tried at when picking one for a path
SLOW_MOTION_COST = 0.2    # per unit of |log rate|: a walk in slow motion is a worse start than a real one
TURN_IN_FRAMES = 15       # frames over which the body turns from +z onto the path's direction
_SMOOTH_FRAMES = 2.0      # σ of the low-pass on pelvis tracks before taking arc length and direction
_STILL_M_PER_FRAME = 0.005  # slower than 0.1 m/s: direction is noise, hold the last one
_TURN_SMOOTH_FRAMES = 4.0   # σ of the low-pass on the turn onto the path


def pelvis_path(target: np.ndarray, mask: np.ndarray, length: int) -> np.ndarray | None:
    """The pelvis route a control asks for: ``(last + 1, 2)`` xz per frame from frame 0 (the
    origin, where every motion starts) to the last keyframe with both pelvis x and z pinned,
    linear between keyframes; None when the control pins no such route of ``MIN_PATH_M``, or
    one that moves on fewer than ``MIN_MOVING_SHARE`` of its frames.
    ``target`` / ``mask`` ``(T, 22, 3)`` metres / bool, ``T >= length``."""
    keyed = np.nonzero(mask[:length, 0, 0] & mask[:length, 0, 2])[0]
    keyed = keyed[keyed > 0]
    if len(keyed) == 0:
        return None
    frames = np.r_[0, keyed]
    xz = np.concatenate([np.zeros((1, 2)), target[keyed][:, 0, [0, 2]].astype(np.float64)])
    t = np.arange(frames[-1] + 1)
    path = np.stack([np.interp(t, frames, xz[:, 0]), np.interp(t, frames, xz[:, 1])], -1)
    if arc_length(path)[-1] < MIN_PATH_M:
        return None
    # A route that mostly stands (walk up to a chair, then sit for seconds) is a place to be, not
    # a way to walk: no walk is laid onto it (measured: its pace picked a dance for the approach).
    moving = np.linalg.norm(np.diff(smooth_track(path), axis=0), axis=-1) > _STILL_M_PER_FRAME
    return path if moving.mean() >= MIN_MOVING_SHARE else None


def arc_length(xz: np.ndarray) -> np.ndarray:
    """Cumulative distance along a lightly smoothed track ``(T, 2)`` → ``(T,)``, 0 at frame 0."""
    step = np.linalg.norm(np.diff(smooth_track(xz), axis=0), axis=-1)
    return np.r_[0.0, np.cumsum(step)]


def track_speed(xz: np.ndarray) -> np.ndarray:
    """Per-frame speed ``(T − 1,)`` (metres per frame) of a low-passed track ``(T, 2)``."""
    return np.linalg.norm(np.diff(smooth_track(xz), axis=0), axis=-1)


def speed_mismatch(clip_xz: np.ndarray, path: np.ndarray, stride: int = 4) -> tuple[float, int]:
    """How far a clip's pace is from a path's, frame by frame: min over start frames (every
    ``stride``) and playback rates (``PLAYBACK_RATES``, a slower one costing
    ``|log rate|·SLOW_MOTION_COST`` more) of the mean ``|log((v_clip + v0) / (v_path + v0))|``
    over the path's frames (speeds of the low-passed pelvis tracks, ``v0`` = 0.1 m/s), and that
    start. A steady walk at the path's pace costs ~0; a dance whose pelvis wanders, or a clip
    twice as fast, ~0.7. ``clip_xz`` ``(Tc, 2)``, ``path`` ``(P, 2)``; ``inf`` when no rate
    lets the clip last the path."""
    return pace_mismatch(track_speed(clip_xz), track_speed(path), stride)


def pace_mismatch(speed: np.ndarray, path_speed: np.ndarray, stride: int = 4) -> tuple[float, int]:
    """:func:`speed_mismatch` from the two :func:`track_speed` arrays (a bank measuring every
    clip against one route computes each only once)."""
    span = len(path_speed)
    v0 = _STILL_M_PER_FRAME
    want = np.log(path_speed + v0)                                                 # (span,)
    best = (float("inf"), 0)
    for rate in PLAYBACK_RATES:
        need = int(np.ceil(span * rate))
        if need > len(speed):
            continue
        starts = np.arange(0, len(speed) - need + 1, stride)
        at = starts[:, None] + rate * np.arange(span)[None]                            # (W, span) clip times
        have = np.log(rate * np.interp(at, np.arange(len(speed)), speed) + v0)
        cost = np.abs(have - want).mean(-1) + abs(np.log(rate)) * SLOW_MOTION_COST
        i = int(np.argmin(cost))
        if cost[i] < best[0]:
            best = (float(cost[i]), int(starts[i]))
    return best


def warp_onto_path(clip: np.ndarray, start: int, path: np.ndarray, frames: int) -> np.ndarray:
    """``frames`` frames ``(frames, 22, 3)`` of ``clip`` ``(Tc, 22, 3)`` from frame ``start``,
    played back at the pace of ``path`` ``(P, 2)`` (from :func:`pelvis_path`), its pelvis on the
    path and its body turned with the path; past the path's end the clip goes on at its own pace
    and heading. Heights and the pose relative to the pelvis are the clip's."""
    clip = _canonical(clip.astype(np.float64), start)
    span = len(path) - 1
    # Clip time per output frame: match the path's distance walked, within the rate limits.
    have, want = arc_length(clip[:, 0, [0, 2]]), arc_length(path)
    u = np.empty(frames)
    u[0] = start
    for t in range(1, frames):
        if t <= span:
            goal = np.interp(have[start] + want[t], have, np.arange(len(clip)))
            rate = np.clip(goal - u[t - 1], *RATE_LIMITS)
        else:
            rate = 1.0
        u[t] = min(u[t - 1] + rate, len(clip) - 1)
    pose = sample_frames(clip, u)                                               # (frames, 22, 3)
    # Heading change that turns the clip's direction of travel onto the path's.
    clip_dir = _direction(smooth_track(pose[:, 0, [0, 2]]))
    path_dir = _direction(smooth_track(path))
    turn = np.zeros(frames)
    turn[:span + 1] = np.unwrap(path_dir - clip_dir[:span + 1])
    turn[span + 1:] = turn[span]
    turn = smooth_track(turn[:, None], _TURN_SMOOTH_FRAMES)[:, 0]        # no whip of the feet round the pelvis
    ease = np.clip(np.arange(frames) / TURN_IN_FRAMES, 0.0, 1.0)
    turn *= ease * ease * (3 - 2 * ease)                                 # smoothstep: 0 at frame 0
    # Rebuild: the clip's pose about its pelvis, turned, on the path (then the clip's own steps).
    root = pose[:, 0, [0, 2]]
    local = pose.copy()
    local[..., [0, 2]] -= root[:, None]
    local = rotate_yaw(local, turn)
    move = np.diff(root, axis=0)
    step = rotate_yaw(np.stack([move[:, 0], np.zeros(len(move)), move[:, 1]], -1), turn[1:])[:, [0, 2]]
    out_root = np.empty_like(root)
    out_root[:span + 1] = path
    for t in range(span + 1, frames):
        out_root[t] = out_root[t - 1] + step[t - 1]
    local[..., [0, 2]] += out_root[:, None]
    return local


def _canonical(joints: np.ndarray, start: int) -> np.ndarray:
    """The clip moved so that frame ``start`` has its pelvis at the origin (xz) facing +z."""
    out = joints.copy()
    out[..., [0, 2]] -= joints[start, 0, [0, 2]]
    return rotate_yaw(out, -facing_yaw(joints[start]))


def sample_frames(clip: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``clip`` ``(Tc, ...)`` at fractional frames ``u`` ``(N,)``."""
    lo = np.floor(u).astype(int)
    hi = np.minimum(lo + 1, len(clip) - 1)
    w = (u - lo).reshape((-1,) + (1,) * (clip.ndim - 1))
    return (1 - w) * clip[lo] + w * clip[hi]


def smooth_track(track: np.ndarray, sigma: float = _SMOOTH_FRAMES) -> np.ndarray:
    """Gaussian low-pass (σ frames) of ``(T, D)`` along time. The ends are padded by point
    reflection, which keeps a steady pace steady up to the last frame (a renormalised edge
    would slow it down there)."""
    radius = min(int(np.ceil(4 * sigma)), len(track) - 1)
    if radius < 1:
        return track.astype(np.float64)
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.concatenate([2 * track[:1] - track[radius:0:-1], track, 2 * track[-1:] - track[-2:-radius - 2:-1]])
    return np.stack([np.convolve(padded[:, d], kernel, mode="valid") for d in range(track.shape[1])], -1)


def _direction(track: np.ndarray) -> np.ndarray:
    """Yaw of travel per frame ``(T,)`` (0 = +z, towards +x positive), held while still."""
    vel = np.gradient(track, axis=0)
    angle = np.arctan2(vel[:, 0], vel[:, 1])
    moving = np.linalg.norm(vel, axis=-1) > _STILL_M_PER_FRAME
    if not moving.any():
        return np.zeros(len(track))
    idx = np.where(moving, np.arange(len(track)), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(moving))
    idx[:first] = first
    return np.unwrap(angle[idx])
