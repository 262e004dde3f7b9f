"""Use a motion (an imported take, :func:`omni.io.load_motion`, or any (T, 22, 3) joints) as control.

Three uses, each a :class:`~omni.control.ControlSpec` builder (re-exported by ``omni.control``):

* :func:`follow_motion` -- chosen joints (and axes) of the motion over a time range, as keyframes
  every ``every`` frames (or ``count`` of them): "walk along the path of this take"
  (``joints=["pelvis"], axes="xz"``), "keep the hands of this clip".
* :func:`inbetween_motion` -- the motion's poses at chosen frames (default its first and last)
  as the ends of a new motion.
* :func:`edit_motion` -- keep the motion outside a time window (and/or on chosen joints) and
  regenerate the rest: a :class:`MotionEdit` whose ``control`` keys every kept joint at every
  kept frame (the in-painting use of MDM / OmniControl through spatial control) and whose
  :meth:`MotionEdit.apply` puts the kept part back exactly and crossfades into each join.

The model generates in the HumanML3D frame (metres, y up, floor at y = 0, the pelvis at the x-z
origin facing +z at frame 0, 20 fps), so the motion is first put there (:func:`model_frame`):
retargeted to the model's skeleton (HumanML3D bone lengths, the root path scaled by the leg
length ratio; ``retarget=False`` keeps the motion's own proportions), floored, and moved so
that the source frame that becomes frame 0 of the new motion is at the origin facing +z.

    m = load_motion("walk.bvh")
    spec = follow_motion(m, ["pelvis"], axes="xz", start=0, end=119, every=5)
    res = pipe.generate("a person walks like a zombie", control=spec)
    edit = edit_motion(m, window=(60, 100))                 # regenerate frames 60..100
    res = pipe.generate("a person jumps", control=edit.control)
    joints = edit.apply(res.joints)                         # kept frames exact, joins crossfaded
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from omni.control import AXES, ControlSpec
from omni.motion import skeleton as sk

__all__ = ["model_frame", "follow_motion", "inbetween_motion", "edit_motion", "MotionEdit", "motion_joints"]


def motion_joints(motion: Any, what: str = "motion") -> tuple[np.ndarray, dict[str, Any]]:
    """(T, 22, 3) float64 joints at 20 fps from an ``ImportedMotion`` or an array, and meta."""
    meta: dict[str, Any] = {}
    if hasattr(motion, "joints") and hasattr(motion, "fps"):
        if abs(float(motion.fps) - sk.FPS) > 1e-6:
            raise ValueError(f"{what}: at {motion.fps:g} fps; import it at {sk.FPS} fps (load_motion(..., fps={sk.FPS}))")
        report = getattr(motion, "report", None)
        if report is not None:
            meta["source"] = str(report.source)
        motion = motion.joints
    arr = np.asarray(motion, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"{what}: expected joints of shape (T, 22, 3), got {arr.shape}")
    if len(arr) < 2:
        raise ValueError(f"{what}: needs at least 2 frames, got {len(arr)}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{what}: contains NaN or inf")
    return arr, meta


def _facing(joints: np.ndarray) -> np.ndarray:
    """(T, 22, 3) -> (T, 2) unit x-z forward direction (HumanML3D: y x (right - left) of hips + shoulders)."""
    r_hip, l_hip, r_sh, l_sh = sk.FACE_JOINTS
    across = (joints[:, r_hip] - joints[:, l_hip]) + (joints[:, r_sh] - joints[:, l_sh])
    forward = np.stack([across[:, 2], -across[:, 0]], -1)           # y x across, x-z components
    n = np.linalg.norm(forward, axis=-1, keepdims=True)
    if (n < 1e-9).any():
        raise ValueError("motion: cannot tell which way the body faces (hips and shoulders degenerate)")
    return forward / n


def model_frame(motion: Any, origin: int = 0, retarget: bool = True) -> tuple[np.ndarray, dict[str, Any]]:
    """The motion in the model's frame (module docstring): (T, 22, 3) float64 and the transform.

    origin: the frame put at the x-z origin facing +z. Returns ``(joints, {"origin", "yaw_deg",
    "offset_xz", "retargeted"})``: ``joints = R_yaw @ (source - offset)`` (after retargeting).
    """
    joints, _ = motion_joints(motion)
    if not 0 <= origin < len(joints):
        raise ValueError(f"origin: frame {origin} is outside the motion (0..{len(joints) - 1})")
    if retarget:
        from omni.motion.representation import uniform_skeleton

        joints = uniform_skeleton(joints)
    joints = joints.copy()
    joints[..., 1] -= joints[:, list(sk.FOOT_LEFT + sk.FOOT_RIGHT), 1].min()
    fx, fz = _facing(joints[origin:origin + 1])[0]
    yaw = np.arctan2(fx, fz)                     # rotate by -yaw about y: forward -> +z
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
    offset = joints[origin, 0] * np.array([1.0, 0.0, 1.0])
    out = (joints - offset) @ rot.T
    return out, {"origin": int(origin), "yaw_deg": float(np.degrees(yaw)),
                 "offset_xz": [float(offset[0]), float(offset[2])], "retargeted": bool(retarget)}


def _joint_axes(joints: Iterable[str | int] | Mapping[str, str] | str, axes: str, what: str) -> dict[str, str]:
    """{canonical joint name: axes} from names / indices (one axes string) or a name -> axes map."""
    if isinstance(joints, str):
        joints = [joints]
    items = joints.items() if isinstance(joints, Mapping) else [(j, axes) for j in joints]
    out: dict[str, str] = {}
    for j, ax in items:
        name = sk.JOINT_NAMES[sk.joint_index(j)]
        if not isinstance(ax, str) or not ax or any(a not in AXES for a in ax.lower()) or len(set(ax.lower())) != len(ax):
            raise ValueError(f"{what}.axes: {ax!r} must be a non-empty subset of 'xyz' (e.g. 'xz' for a ground path)")
        out[name] = "".join(a for a in AXES if a in ax.lower())
    if not out:
        raise ValueError(f"{what}.joints: give at least one joint")
    return out


def _check_frame(value: Any, name: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: must be a whole frame number, got {value!r}")
    if not lo <= int(value) <= hi:
        raise ValueError(f"{name}: frame {value} is outside {lo}..{hi}")
    return int(value)


def _check_length(length: Any, need: int, name: str = "length") -> int:
    if length is None:
        length = max(need, sk.MIN_FRAMES)
    length = _check_frame(length, name, sk.MIN_FRAMES, sk.MAX_FRAMES)
    if need > length:
        raise ValueError(f"{name}: {length} frames is too short for the keyframes (they need {need})")
    return length


def _keyframes(points: np.ndarray, frames: Sequence[int], axes: str) -> list[dict[str, Any]]:
    return [{"frame": int(f), **{a: round(float(p[AXES.index(a)]), 5) for a in axes}} for f, p in zip(frames, points)]


def follow_motion(motion: Any, joints: Iterable[str | int] | Mapping[str, str] | str = ("pelvis",),
                  axes: str = "xyz", *, start: int = 0, end: int | None = None, every: int = 1,
                  count: int | None = None, at: int = 0, length: int | None = None,
                  retarget: bool = True) -> ControlSpec:
    """Keyframes of ``joints`` (their ``axes``) from source frames ``start..end`` (inclusive).

    Keys every ``every`` frames (``end`` always included), or ``count`` evenly spaced ones;
    source frame ``f`` becomes frame ``at + f - start`` of a new motion of ``length`` frames
    (default: just long enough, at least 24). The source frame that becomes frame 0 (or
    ``start`` when ``at > start``) is put at the origin facing +z. ``joints`` may map names to
    their own axes (``{"pelvis": "xz", "right_wrist": "xyz"}``).
    """
    src, meta = motion_joints(motion)
    n = len(src)
    start = _check_frame(start, "start", 0, n - 1)
    at = _check_frame(at, "at", 0, sk.MAX_FRAMES - 1)
    end = min(n - 1, start + sk.MAX_FRAMES - 1 - at) if end is None else _check_frame(end, "end", start, n - 1)
    if at + end - start > sk.MAX_FRAMES - 1:
        raise ValueError(f"end: frames {start}..{end} placed from frame {at} run past the longest motion "
                         f"({sk.MAX_FRAMES} frames = {sk.MAX_FRAMES / sk.FPS} s)")
    if count is not None:
        count = _check_frame(count, "count", 1, end - start + 1)
        frames = np.unique(np.linspace(start, end, count).round().astype(int))
    else:
        every = _check_frame(every, "every", 1, sk.MAX_FRAMES)
        frames = np.unique(np.append(np.arange(start, end + 1, every), end))
    length = _check_length(length, at + end - start + 1)
    placed, transform = model_frame(src, origin=max(start - at, 0), retarget=retarget)
    spec = {name: _keyframes(placed[frames, sk.JOINT_INDEX[name]], frames - start + at, ax)
            for name, ax in _joint_axes(joints, axes, "follow").items()}
    return ControlSpec.from_json({"length": length, "joints": spec, "meta": {
        **meta, "use": "follow", "source_frames": [int(start), int(end)], "at": int(at), "transform": transform}})


def inbetween_motion(motion: Any, frames: Sequence[int] | None = None, *, at: Sequence[int] | None = None,
                     joints: Iterable[str | int] | Mapping[str, str] | None = None, axes: str = "xyz",
                     length: int | None = None, retarget: bool = True) -> ControlSpec:
    """The motion's poses at source ``frames`` (default: first and last, within 196 frames) as
    keyframes at ``at`` (default: the same spacing from frame 0) of a new motion of ``length``
    frames (default ``at[-1] + 1``). ``joints``: default all 22."""
    src, meta = motion_joints(motion)
    n = len(src)
    frames = [0, min(n, sk.MAX_FRAMES) - 1] if frames is None else list(frames)
    if len(frames) < 1:
        raise ValueError("frames: give at least one source frame")
    frames = [_check_frame(f, f"frames[{i}]", 0, n - 1) for i, f in enumerate(frames)]
    at = [f - frames[0] for f in frames] if at is None else list(at)
    if len(at) != len(frames):
        raise ValueError(f"at: {len(at)} target frames for {len(frames)} source frames")
    at = [_check_frame(a, f"at[{i}]", 0, sk.MAX_FRAMES - 1) for i, a in enumerate(at)]
    if len(set(at)) != len(at):
        raise ValueError(f"at: target frames must differ, got {at}")
    length = _check_length(length, max(at) + 1)
    origin = frames[int(np.argmin(at))]
    placed, transform = model_frame(src, origin=max(origin - min(at), 0), retarget=retarget)
    chosen = _joint_axes(sk.JOINT_NAMES if joints is None else joints, axes, "inbetween")
    spec = {name: _keyframes(placed[frames, sk.JOINT_INDEX[name]], at, ax) for name, ax in chosen.items()}
    return ControlSpec.from_json({"length": length, "joints": spec, "meta": {
        **meta, "use": "inbetween", "source_frames": frames, "at": at, "transform": transform}})


@dataclass(frozen=True)
class MotionEdit:
    """An edit of a motion clip: what to keep, the control that keeps it, how to join.

    original (T, 22, 3) float32 in the model's frame; keep (T, 22) bool (True = kept from the
    original); window: the regenerated frames (inclusive) or None (joint-only edit).
    """
    control: ControlSpec
    original: np.ndarray
    keep: np.ndarray
    window: tuple[int, int] | None
    blend: int
    transform: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> int:
        return int(self.original.shape[0])

    def apply(self, generated: np.ndarray) -> np.ndarray:
        """Composite: kept joints/frames from the original, the rest generated, the joins blended.

        generated (T, 22, 3) or (N, T, 22, 3) -> same shape, float32. Over the first and last
        ``blend`` regenerated frames of the window the result crossfades from the original motion
        into the generated one (smoothstep weights), so positions *and* velocities carry on from
        the kept part: pasting the kept part back alone leaves the model's change of speed at
        the border (benchmarks/motion_uses.py measures both).
        """
        g = np.asarray(generated, dtype=np.float64)
        single = g.ndim == 3
        g = g[None] if single else g
        if g.shape[1:] != self.original.shape:
            raise ValueError(f"generated: expected shape (N, {self.length}, 22, 3), got {np.asarray(generated).shape}")
        out = g.copy()
        if self.window is not None and self.blend > 0:
            a, b = self.window
            weight = np.zeros(self.length)                              # share of the original, per frame
            for border, step in ((a - 1, 1), (b + 1, -1)):
                if not 0 <= border < self.length:
                    continue
                for i in range(1, self.blend + 1):
                    f = border + step * i
                    if not a <= f <= b:
                        break
                    t = i / (self.blend + 1)
                    weight[f] = max(weight[f], 1.0 - (3 * t * t - 2 * t ** 3))
            w = weight[None, :, None, None]
            out = w * self.original[None] + (1.0 - w) * g
        out[:, self.keep] = self.original[self.keep]
        return (out[0] if single else out).astype(np.float32)

    def join_report(self, composited: np.ndarray) -> dict[str, Any]:
        """How seamless the joins are, per border of the window: the largest joint step (m per
        frame) across it and the largest joint acceleration (second difference, m per frame²)
        around it, against the original's and the composite's own 99th percentiles (a seamless
        join is no faster or jerkier than the rest). composited (T, 22, 3) or (N, T, 22, 3)."""
        c = np.asarray(composited, dtype=np.float64)
        c = c[0] if c.ndim == 4 else c

        def steps(x: np.ndarray) -> np.ndarray:
            return np.linalg.norm(np.diff(x, axis=0), axis=-1).max(-1)            # (T-1,)

        def accels(x: np.ndarray) -> np.ndarray:
            return np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=-1).max(-1)  # (T-2,), centred at 1..T-2

        joins = []
        if self.window is not None:
            a, b = self.window
            for k in (a - 1, b):
                if 0 <= k < self.length - 1:
                    around = [f - 1 for f in (k, k + 1) if 1 <= f <= self.length - 2]
                    joins.append({"frames": [k, k + 1], "max_step_m": float(steps(c[k:k + 2])[0]),
                                  "max_accel_m": float(accels(c)[around].max()) if around else None})
        return {"joins": joins,
                "original_p99_step_m": float(np.percentile(steps(self.original), 99)),
                "original_p99_accel_m": float(np.percentile(accels(self.original), 99)) if self.length > 2 else None,
                "composite_p99_accel_m": float(np.percentile(accels(c), 99)) if self.length > 2 else None,
                "kept_frames": int(self.keep.any(1).sum()), "regenerated_frames": int((~self.keep).any(1).sum())}


def edit_motion(motion: Any, window: tuple[int, int] | None = None, *, keep_joints: Iterable[str | int] = (),
                start: int = 0, end: int | None = None, every: int = 1, blend: int = 6,
                retarget: bool = True) -> MotionEdit:
    """Keep source frames ``start..end`` (the clip, <= 196 frames, frame ``start`` -> 0) outside
    ``window`` (clip frames ``(a, b)`` inclusive, regenerated) and ``keep_joints`` at every frame.

    The control keys every kept joint (xyz) every ``every`` frames and always next to the
    window, so the joins are pinned. With only ``keep_joints`` (no window) the other joints are
    regenerated over the whole clip ("keep the legs, new arms").
    """
    src, meta = motion_joints(motion)
    n = len(src)
    start = _check_frame(start, "start", 0, n - 1)
    end = min(n - 1, start + sk.MAX_FRAMES - 1) if end is None else _check_frame(end, "end", start, n - 1)
    length = end - start + 1
    if not sk.MIN_FRAMES <= length <= sk.MAX_FRAMES:
        raise ValueError(f"end: the clip {start}..{end} is {length} frames; an edit needs "
                         f"{sk.MIN_FRAMES}..{sk.MAX_FRAMES} frames ({sk.MIN_FRAMES / sk.FPS}-{sk.MAX_FRAMES / sk.FPS} s)")
    every = _check_frame(every, "every", 1, sk.MAX_FRAMES)
    blend = _check_frame(blend, "blend", 0, sk.MAX_FRAMES)
    kept_joints = [sk.joint_index(j) for j in ([keep_joints] if isinstance(keep_joints, (str, int)) else keep_joints)]
    keep = np.zeros((length, sk.NUM_JOINTS), dtype=bool)
    if window is not None:
        if not isinstance(window, (tuple, list)) or len(window) != 2:
            raise ValueError(f"window: must be (first, last) clip frames to regenerate, got {window!r}")
        a = _check_frame(window[0], "window[0]", 0, length - 1)
        b = _check_frame(window[1], "window[1]", a, length - 1)
        if a == 0 and b == length - 1 and not kept_joints:
            raise ValueError("window: covers the whole clip and no joint is kept: nothing of the motion is kept")
        keep[:a] = True
        keep[b + 1:] = True
        window = (a, b)
    elif not kept_joints:
        raise ValueError("edit: give a window to regenerate and/or keep_joints to keep")
    keep[:, kept_joints] = True
    if keep.all():
        raise ValueError("edit: every joint of every frame is kept: nothing to regenerate")
    placed, transform = model_frame(src[start:end + 1], origin=0, retarget=retarget)
    key = np.zeros(length, dtype=bool)
    key[::every] = True
    key[-1] = True
    if window is not None:
        key[[f for f in (window[0] - 1, window[1] + 1) if 0 <= f < length]] = True
    spec: dict[str, list] = {}
    for j, name in enumerate(sk.JOINT_NAMES):
        frames = np.flatnonzero(keep[:, j] & key)
        if len(frames):
            spec[name] = _keyframes(placed[frames, j], frames, "xyz")
    control = ControlSpec.from_json({"length": length, "joints": spec, "meta": {
        **meta, "use": "edit", "source_frames": [int(start), int(end)], "window": list(window) if window else None,
        "keep_joints": [sk.JOINT_NAMES[j] for j in kept_joints], "transform": transform}})
    return MotionEdit(control, placed.astype(np.float32), keep, window, blend, transform)
