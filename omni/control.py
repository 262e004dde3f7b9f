"""User-facing spatial control: the ``ControlSpec`` JSON format, its validation and builders.

JSON format (metres, HumanML3D frame: y up, floor at y = 0, the motion starts at the x–z origin
facing +z; 20 fps)::

    {
      "length": 196,                       # optional, frames, 24..196 (default: the generator's)
      "joints": {                          # any of the 22 joint names, or an index "0".."21"
        "pelvis": [[0, 0.0, 0.9, 0.0], [60, 0.5, 0.9, 2.0]],       # [frame, x, y, z]
        "right_wrist": [{"time": 6.0, "y": 1.2},                   # time in seconds -> round(t*20)
                        {"frame": 30, "x": 0.1, "z": 0.5}]         # any subset of x, y, z
      },
      "text": "a person walks",            # optional passthrough
      "meta": {...},                       # optional passthrough (any JSON object)
      "constraints": [...]                 # optional: above / below / inside / outside regions
    }                                      # over time ranges (see omni.constraints)

A missing axis (or ``null`` in the list form) is *free*: only the given axes are constrained, so
``{"frame": 50, "y": 1.0}`` bounds the height only. Limits: ``|x|, |z| ≤ 20 m``, ``y ∈ [−1, 3] m``,
frames ``0..length−1`` (length defaults to 196 when the spec gives none), no duplicate frame per
joint, at least one keyframe per listed joint and one axis per keyframe.

Every error names its field, e.g.
``joints.right_wrist[2].time: 12.0 s is beyond the motion (length 196 frames = 9.8 s)``;
:func:`validate_control` returns all of them, :meth:`ControlSpec.from_json` raises ``ValueError``.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from omni.motion.skeleton import (CONTROLLABLE_JOINTS, FPS, JOINT_NAMES, MAX_FRAMES, MIN_FRAMES,
                                  NUM_JOINTS, joint_index)

__all__ = ["Keyframe", "ControlSpec", "validate_control", "parse_joints", "circle", "line", "spiral", "hold",
           "inbetween", "combine", "AXES", "XZ_LIMIT", "Y_RANGE"]

AXES: tuple[str, str, str] = ("x", "y", "z")
XZ_LIMIT: float = 20.0          # metres: far beyond any HumanML3D motion, catches unit mistakes
Y_RANGE: tuple[float, float] = (-1.0, 3.0)
_TOP_KEYS = ("length", "joints", "text", "meta", "constraints")
_MAX_PATH_CHARS = 4096            # PATH_MAX on Linux: longer text is never a file name


@dataclass(frozen=True)
class Keyframe:
    """One keyframe of one joint: ``frame`` and the constrained axes (``None`` = free), metres."""
    frame: int
    x: float | None = None
    y: float | None = None
    z: float | None = None

    @property
    def axes(self) -> tuple[str, ...]:
        return tuple(a for a in AXES if getattr(self, a) is not None)

    def to_json(self) -> list | dict:
        if len(self.axes) == 3:
            return [self.frame, self.x, self.y, self.z]
        return {"frame": self.frame, **{a: getattr(self, a) for a in self.axes}}


@dataclass(frozen=True)
class ControlSpec:
    """Validated control: ``joints`` maps canonical joint names to keyframes sorted by frame."""
    joints: Mapping[str, tuple[Keyframe, ...]] = field(default_factory=dict)
    length: int | None = None
    text: str | None = None
    meta: Mapping[str, Any] | None = None
    constraints: tuple = ()   # omni.constraints.Constraint, validated with the keyframes

    # ------------------------------------------------------------------ parsing
    @classmethod
    def from_json(cls, obj: "str | Path | Mapping[str, Any] | ControlSpec") -> "ControlSpec":
        """Parse a JSON string, a path to a ``.json`` file, a dict (or return a ControlSpec as is)."""
        if isinstance(obj, ControlSpec):
            return obj
        spec, errors = _parse(obj)
        if errors:
            raise ValueError("; ".join(errors))
        assert spec is not None
        return spec

    from_dict = from_json

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.length is not None:
            out["length"] = self.length
        out["joints"] = {name: [k.to_json() for k in kfs] for name, kfs in self.joints.items()}
        if self.text is not None:
            out["text"] = self.text
        if self.meta is not None:
            out["meta"] = dict(self.meta)
        if self.constraints:
            out["constraints"] = [c.to_json() for c in self.constraints]
        return out

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    # ------------------------------------------------------------------ queries
    @property
    def num_keyframes(self) -> int:
        return sum(len(k) for k in self.joints.values())

    @property
    def is_empty(self) -> bool:
        return self.num_keyframes == 0

    def keyframes(self) -> list[dict[str, Any]]:
        """Flat listing: ``[{"joint": name, "joint_index": j, "frame": f, "axes": "xz", "target": [x|None, y, z]}]``."""
        return [{"joint": name, "joint_index": joint_index(name), "frame": k.frame,
                 "axes": "".join(k.axes), "target": [k.x, k.y, k.z]}
                for name, kfs in self.joints.items() for k in kfs]

    def resolve_length(self, length: int | None = None) -> int:
        """The motion length to use: an explicit ``length`` must agree with the spec's own."""
        if length is not None:
            _check_length(length, "length")
            if self.length is not None and int(length) != self.length:
                raise ValueError(f"length: {length} frames conflicts with control.length {self.length}")
            n = int(length)
        else:
            n = self.length if self.length is not None else MAX_FRAMES
        last = max((k.frame for kfs in self.joints.values() for k in kfs), default=-1)
        if last >= n:
            raise ValueError(f"length: {n} frames is too short for the control's keyframe at frame {last}")
        for i, c in enumerate(self.constraints):
            end = c.first if c.last is None else c.last
            if end >= n:
                raise ValueError(f"length: {n} frames is too short for constraints[{i}] (up to frame {end})")
        return n

    def to_targets(self, length: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(target [T, 22, 3] float32 metres, 0 where free; mask [T, 22, 3] bool)``."""
        n = self.resolve_length(length)
        target = np.zeros((n, NUM_JOINTS, 3), np.float32)
        mask = np.zeros((n, NUM_JOINTS, 3), bool)
        for name, kfs in self.joints.items():
            j = joint_index(name)
            for k in kfs:
                for a, axis in enumerate(AXES):
                    v = getattr(k, axis)
                    if v is not None:
                        target[k.frame, j, a] = v
                        mask[k.frame, j, a] = True
        return target, mask

    def to_hint(self, hint_norm: Any, length: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(hint [T, 22, 3] float32 normalised with Mean_raw/Std_raw, 0 where free; mask [T, 22, 3])``."""
        target, mask = self.to_targets(length)
        hint = np.asarray(hint_norm.normalize(target), dtype=np.float32) * mask
        return hint.astype(np.float32), mask


# ---------------------------------------------------------------------- validation
def validate_control(obj: Any) -> list[str]:
    """All validation errors of a control (JSON string, path, dict); ``[]`` when valid."""
    if isinstance(obj, ControlSpec):
        obj = obj.to_dict()
    return _parse(obj)[1]


def _check_length(length: Any, name: str) -> None:
    if isinstance(length, bool) or not isinstance(length, (int, np.integer)):
        raise ValueError(f"{name}: must be an integer number of frames, got {length!r}")
    if not MIN_FRAMES <= int(length) <= MAX_FRAMES:
        raise ValueError(f"{name}: {length} frames is outside {MIN_FRAMES}..{MAX_FRAMES} "
                         f"({MIN_FRAMES / FPS}-{MAX_FRAMES / FPS} s at {FPS} fps)")


def _load(obj: Any) -> tuple[Any, list[str]]:
    """JSON text / path / dict -> python object, or errors."""
    if isinstance(obj, Mapping):
        return obj, []
    if isinstance(obj, (bytes, bytearray)):
        obj = obj.decode("utf-8", errors="replace")
    if isinstance(obj, Path) or (isinstance(obj, str) and obj.strip()[:1] not in ("{", "[", "")):
        # Text that is not JSON may be a path; text no file system accepts as one (too long,
        # NUL bytes, unreadable) is "neither" too, never an OSError.
        try:
            if isinstance(obj, str) and (len(obj) > _MAX_PATH_CHARS or "\0" in obj or "\n" in obj):
                raise ValueError("not a path")
            path = Path(obj)
            if not path.is_file():
                raise ValueError("not a file")
            obj = path.read_text(encoding="utf-8")
        except (OSError, ValueError):   # UnicodeDecodeError is a ValueError
            return None, [f"control: {str(obj)[:80]!r} is neither JSON nor an existing file (readable, UTF-8)"]
    if not isinstance(obj, str):
        return None, [f"control: expected a JSON object, string or path, got {type(obj).__name__}"]
    if not obj.strip():
        return None, ["control: empty JSON"]
    try:
        return json.loads(obj), []
    except json.JSONDecodeError as err:
        return None, [f"control: malformed JSON at line {err.lineno} column {err.colno}: {err.msg}"]
    except RecursionError:   # "[[[[..." 50 000 deep: the decoder's recursion, not ours
        return None, ["control: JSON is nested too deeply"]


def _number(v: Any, where: str, errors: list[str]) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        errors.append(f"{where}: must be a number, got {v!r}")
        return None
    if not math.isfinite(float(v)):
        errors.append(f"{where}: {v} is not finite")
        return None
    return float(v)


def _parse(obj: Any) -> tuple[ControlSpec | None, list[str]]:
    data, errors = _load(obj)
    if errors:
        return None, errors
    if not isinstance(data, Mapping):
        return None, [f"control: expected a JSON object, got {type(data).__name__}"]
    errors += [f"{k}: unknown field; expected one of {', '.join(_TOP_KEYS)}" for k in data if k not in _TOP_KEYS]
    length = data.get("length")
    if length is not None:
        if isinstance(length, float) and length.is_integer():
            length = int(length)
        try:
            _check_length(length, "length")
        except ValueError as err:
            errors.append(str(err))
            length = None
    n = length if length is not None else MAX_FRAMES
    text = data.get("text")
    if text is not None and not isinstance(text, str):
        errors.append(f"text: must be a string, got {type(text).__name__}")
    meta = data.get("meta")
    if meta is not None and not isinstance(meta, Mapping):
        errors.append(f"meta: must be an object, got {type(meta).__name__}")
    joints = parse_joints(data.get("joints", {}), n, errors)
    constraints: tuple = ()
    if data.get("constraints") is not None:
        from omni.constraints import constraint_conflicts, parse_constraints

        constraints = parse_constraints(data["constraints"], n, errors)
        if not errors:
            rows = [{**row, "where": f"joints.{row['joint']} frame {row['frame']}"}
                    for row in ControlSpec(joints=joints).keyframes()]
            errors += constraint_conflicts(rows, constraints, n)
    if errors:
        return None, errors
    return ControlSpec(joints=joints, length=length, text=text, meta=dict(meta) if meta is not None else None,
                       constraints=constraints), []


def parse_joints(joints_raw: Any, n: int, errors: list[str], where: str = "joints"
                 ) -> dict[str, tuple[Keyframe, ...]]:
    """The ``"joints"`` object of a control for a motion of ``n`` frames: canonical joint name →
    keyframes sorted by frame. Appends every problem to ``errors`` (each naming its field);
    ``n`` may exceed 196 for a long timeline (:mod:`omni.long_motion`)."""
    joints: dict[str, tuple[Keyframe, ...]] = {}
    if not isinstance(joints_raw, Mapping):
        errors.append(f"{where}: must be an object mapping joint names to keyframe lists, got {type(joints_raw).__name__}")
        joints_raw = {}
    for key, kfs in joints_raw.items():
        at = f"{where}.{key}"
        try:
            name = JOINT_NAMES[joint_index(key)]
        except ValueError as err:
            errors.append(f"{at}: {err}")
            continue
        if name in joints:
            errors.append(f"{at}: joint {name!r} is given twice")
            continue
        if not isinstance(kfs, Sequence) or isinstance(kfs, str):
            errors.append(f"{at}: must be a list of keyframes, got {type(kfs).__name__}")
            continue
        if len(kfs) == 0:
            errors.append(f"{at}: has no keyframes")
            continue
        if len(kfs) > n:   # at most one per frame: also bounds the work (and the errors) of a huge list
            errors.append(f"{at}: {len(kfs):,} keyframes for a {n}-frame motion (at most one per frame)")
            continue
        parsed: dict[int, Keyframe] = {}
        for i, kf in enumerate(kfs):
            k = _parse_keyframe(kf, f"{at}[{i}]", n, errors)
            if k is None:
                continue
            if k.frame in parsed:
                errors.append(f"{at}[{i}].frame: duplicate frame {k.frame}")
                continue
            parsed[k.frame] = k
        joints[name] = tuple(parsed[f] for f in sorted(parsed))
    return joints


def _parse_keyframe(kf: Any, where: str, n: int, errors: list[str]) -> Keyframe | None:
    before = len(errors)
    values: dict[str, float | None] = {}
    if isinstance(kf, Sequence) and not isinstance(kf, str):
        if len(kf) != 4:
            errors.append(f"{where}: a list keyframe must be [frame, x, y, z], got {len(kf)} values")
            return None
        frame_raw, time_raw = kf[0], None
        for axis, v in zip(AXES, kf[1:]):
            values[axis] = None if v is None else _number(v, f"{where}.{axis}", errors)
    elif isinstance(kf, Mapping):
        unknown = [k for k in kf if k not in ("frame", "time", *AXES)]
        if unknown:
            errors.append(f"{where}: unknown field(s) {', '.join(map(str, unknown))}; expected frame or time, x, y, z")
        if ("frame" in kf) == ("time" in kf):
            errors.append(f"{where}: give exactly one of 'frame' or 'time'")
            return None
        frame_raw, time_raw = kf.get("frame"), kf.get("time")
        for axis in AXES:
            v = kf.get(axis)
            values[axis] = None if v is None else _number(v, f"{where}.{axis}", errors)
    else:
        errors.append(f"{where}: a keyframe must be [frame, x, y, z] or an object, got {kf!r}")
        return None
    if time_raw is not None:
        t = _number(time_raw, f"{where}.time", errors)
        frame = None
        if t is not None:
            frame = int(round(t * FPS)) if abs(t) * FPS <= 10 * n else -1   # 1e308 s: beyond, not an OverflowError
            if frame < 0 or frame > n - 1:
                errors.append(f"{where}.time: {t} s is beyond the motion (length {n} frames = {n / FPS} s)")
                frame = None
    else:
        frame = None
        f = _number(frame_raw, f"{where}.frame", errors)
        if f is not None:
            if not f.is_integer():
                errors.append(f"{where}.frame: {frame_raw} is not a whole frame number")
            elif not 0 <= f <= n - 1:
                errors.append(f"{where}.frame: {int(f)} is outside the motion (frames 0..{n - 1})")
            else:
                frame = int(f)
    for axis in ("x", "z"):
        v = values.get(axis)
        if v is not None and abs(v) > XZ_LIMIT:
            errors.append(f"{where}.{axis}: {v} m is beyond ±{XZ_LIMIT:g} m")
    y = values.get("y")
    if y is not None and not Y_RANGE[0] <= y <= Y_RANGE[1]:
        errors.append(f"{where}.y: {y} m is outside [{Y_RANGE[0]:g}, {Y_RANGE[1]:g}] m")
    if len(errors) == before and all(v is None for v in values.values()):
        errors.append(f"{where}: has no axis (give at least one of x, y, z)")
    if len(errors) > before or frame is None:
        return None
    return Keyframe(frame=frame, **values)


# ---------------------------------------------------------------------- builders
def _frames(start: int, end: int | None, length: int, every: int) -> np.ndarray:
    end = length - 1 if end is None else end
    if not 0 <= start <= end <= length - 1:
        raise ValueError(f"frames: need 0 <= start <= end <= {length - 1}, got start={start}, end={end}")
    if every < 1:
        raise ValueError(f"every: must be >= 1, got {every}")
    return np.arange(start, end + 1, every)


def _from_points(joint: str | int, frames: np.ndarray, points: np.ndarray, length: int,
                 text: str | None = None) -> ControlSpec:
    """Build and validate a spec from ``points [N, 3]`` (NaN = free axis) at ``frames [N]``."""
    name = JOINT_NAMES[joint_index(joint)]
    kfs = []
    for f, p in zip(frames, points):
        vals = {a: (None if np.isnan(v) else round(float(v), 6)) for a, v in zip(AXES, p)}
        kfs.append({"frame": int(f), **{a: v for a, v in vals.items() if v is not None}})
    return ControlSpec.from_json({"length": length, "joints": {name: kfs},
                                  **({"text": text} if text else {})})


def circle(joint: str | int = "pelvis", radius: float = 0.8, height: float = 0.8, *, start: int = 0,
           end: int | None = None, length: int = MAX_FRAMES, turns: float = 1.0,
           center: tuple[float, float] | None = None, every: int = 1) -> ControlSpec:
    """Horizontal circle at ``height`` (official ``circle``): starts at the origin, centre at
    ``(0, radius)`` in x–z unless ``center`` is given; one turn over frames ``start..end``."""
    fr = _frames(start, end, length, every)
    n = (length - 1 if end is None else end) - start + 1
    theta = -np.pi / 2 + 2 * np.pi * turns * (fr - start) / n
    cx, cz = (0.0, radius) if center is None else center
    pts = np.stack([cx + radius * np.cos(theta), np.full_like(theta, height),
                    cz + radius * np.sin(theta)], -1)
    return _from_points(joint, fr, pts, length)


def line(joint: str | int, start_point: Sequence[float | None], end_point: Sequence[float | None], *,
         start: int = 0, end: int | None = None, length: int = MAX_FRAMES, every: int = 1) -> ControlSpec:
    """Straight line from ``start_point`` to ``end_point`` over frames ``start..end`` (official
    ``straight*``); ``None`` coordinates are free."""
    fr = _frames(start, end, length, every)
    a = np.array([np.nan if v is None else v for v in start_point], float)
    b = np.array([np.nan if v is None else v for v in end_point], float)
    if a.shape != (3,) or b.shape != (3,):
        raise ValueError("start_point/end_point: must be (x, y, z)")
    s = (fr - fr[0]) / max(fr[-1] - fr[0], 1)
    return _from_points(joint, fr, a + s[:, None] * (b - a), length)


def spiral(joint: str | int = "pelvis", radius: float = 0.3, height: float = 0.9, turns: float = 3.0,
           forward_speed: float = 0.02, *, start: int = 0, end: int | None = None,
           length: int = MAX_FRAMES, every: int = 1) -> ControlSpec:
    """Official ``spiral_forward``: a vertical x–y circle of ``radius`` around ``height`` while
    moving forward ``forward_speed`` m/frame along +z, ``turns`` times over the range."""
    fr = _frames(start, end, length, every)
    n = (length - 1 if end is None else end) - start + 1
    theta = -np.pi / 2 + 2 * np.pi * turns * (fr - start) / n
    pts = np.stack([radius * np.cos(theta), radius * np.sin(theta) + height,
                    (fr - start) * forward_speed], -1)
    return _from_points(joint, fr, pts, length)


def hold(joint: str | int, point: Sequence[float | None], start: int, end: int, *,
         length: int = MAX_FRAMES, every: int = 1) -> ControlSpec:
    """Hold ``point`` (x, y, z; ``None`` = free) over frames ``start..end−1`` (end exclusive, like
    the official ``control[90:110] = point``)."""
    if end <= start:
        raise ValueError(f"end: must be > start ({start}), got {end}")
    fr = _frames(start, end - 1, length, every)
    p = np.array([np.nan if v is None else v for v in point], float)
    if p.shape != (3,):
        raise ValueError("point: must be (x, y, z)")
    return _from_points(joint, fr, np.repeat(p[None], len(fr), 0), length)


def inbetween(joints_motion: np.ndarray, joints: Iterable[str | int] = CONTROLLABLE_JOINTS, *,
              frames: Sequence[int] | None = None) -> ControlSpec:
    """In-betweening (official ``motion_inbetweening``): ``joints_motion [T, 22, 3]`` metres; keys
    the given joints at the first and last frame (or at ``frames``); length = T."""
    m = np.asarray(joints_motion, dtype=np.float64)
    if m.ndim != 3 or m.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints_motion: expected shape (T, 22, 3), got {m.shape}")
    length = m.shape[0]
    _check_length(length, "joints_motion length")
    fr = np.array([0, length - 1] if frames is None else list(frames), int)
    specs = [_from_points(j, fr, m[fr, joint_index(j)], length) for j in joints]
    return combine(*specs)


def combine(*specs: ControlSpec) -> ControlSpec:
    """Union of specs (same length); keyframes of one joint at the same frame merge their axes,
    a conflicting value for the same axis is an error."""
    if not specs:
        raise ValueError("combine: needs at least one ControlSpec")
    lengths = {s.length for s in specs if s.length is not None}
    if len(lengths) > 1:
        raise ValueError(f"combine: specs have different lengths {sorted(lengths)}")
    merged: dict[str, dict[int, dict[str, float]]] = {}
    for s in specs:
        for name, kfs in s.joints.items():
            for k in kfs:
                slot = merged.setdefault(name, {}).setdefault(k.frame, {})
                for a in k.axes:
                    v = getattr(k, a)
                    if a in slot and slot[a] != v:
                        raise ValueError(f"combine: joints.{name} frame {k.frame} axis {a} has two values "
                                         f"({slot[a]} and {v})")
                    slot[a] = v
    texts = [s.text for s in specs if s.text]
    joints = {name: tuple(Keyframe(frame=f, **vals) for f, vals in sorted(by_frame.items()))
              for name, by_frame in merged.items()}
    return ControlSpec(joints=joints, length=lengths.pop() if lengths else None,
                       text=texts[0] if texts else None,
                       constraints=tuple(c for s in specs for c in s.constraints))


# Builders that take a motion (an imported take or joints): follow it, in-between its poses, edit
# it. They live in omni/control_from_motion.py, which builds on ControlSpec: resolved lazily
# (PEP 562) so either module can be imported first.
_MOTION_BUILDERS = ("follow_motion", "inbetween_motion", "edit_motion", "MotionEdit")
__all__ += list(_MOTION_BUILDERS)


def __getattr__(name: str) -> Any:
    if name in _MOTION_BUILDERS:
        from omni import control_from_motion

        return getattr(control_from_motion, name)
    raise AttributeError(f"module 'omni.control' has no attribute {name!r}")
