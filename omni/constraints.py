"""Inequality and region constraints: where a joint may *not* be, over a time range.

A keyframe says "be exactly here"; a constraint says "stay on this side": under a ceiling, above a
floor, inside a stay-in area, out of a keep-out box or pillar, out of a scene's furniture. They
live in the control JSON beside ``"joints"`` (same units, frame, limits and error style as the
keyframes, see :mod:`omni.control`)::

    "constraints": [
      {"type": "below", "joint": "head", "axis": "y", "value": 1.4, "time": [1.0, 8.0]},
      {"type": "above", "joints": ["left_wrist", "right_wrist"], "axis": "y", "value": 0.3},
      {"type": "inside_box", "joint": "pelvis", "min": [-1, 0, -0.5], "max": [1, 2, 4]},
      {"type": "outside_box", "joints": "all", "min": [0.3, 0, 1.2], "max": [1.1, 2.5, 1.8],
       "frames": [0, 195]},
      {"type": "inside_cylinder", "joint": "pelvis", "center": [0, 1.5], "radius": 1.2},
      {"type": "outside_cylinder", "joints": "all", "center": [0.6, 2.0], "radius": 0.25,
       "y": [0, 2.5]},
      {"type": "no_penetration", "joints": ["left_knee", "right_knee"], "radius": 0.05}
    ]

* ``joint`` / ``joints``: a name or index, a list of them, or ``"all"`` (the 22 joints).
* ``frames`` ``[first, last]`` (inclusive) or ``time`` ``[start_s, end_s]`` (→ ``round(t·20)``);
  neither = the whole motion.
* ``when``: ``"always"`` (default) or ``"late"`` — only on the late denoising steps (the
  guidance's ``t < late_threshold``), once the pose has formed: for joints that must first get
  to the right side of a thin surface (sitting: the legs pass a seat's plane on the way down,
  and pushed out through the nearest face from the start they end up under the seat).
* ``margin`` (metres, default :data:`DEFAULT_MARGIN`): guidance aims this far inside the allowed
  side; a joint that clears the bound by the margin costs exactly nothing (hinge loss), so
  satisfied constraints never pull the motion. Violations are measured against the bound itself.
* Cylinders stand upright (axis ``y``); ``y`` ``[bottom, top]`` bounds them (default: infinite).
* ``no_penetration``: the signed distance of each joint to the scene mesh (:mod:`omni.scene`)
  must stay ≥ ``radius`` (the body's thickness around that joint; default 0); it needs a
  scene, given with :class:`ConstraintSet` (``ConstraintSet(constraints, scene=...)``).

Guidance (:class:`ConstraintLoss`, the ``extra_loss`` of :class:`omni.guidance.SpatialGuidance`):
per constrained joint-frame the hinge ``h = max(0, d + margin)`` with ``d`` the signed
violation (metres, > 0 on the forbidden side: the depth under a floor, the distance outside a
stay-in box, the distance to the nearest exit of a keep-out box...). The L-BFGS rule adds
``Σ h²`` to its squared keyframe distances (the same units), the fixed-step rules ``Σ h`` to
their distance sums; the early exit waits until ``max h ≤ tol``. No bone term of its own: measured, one on the
pushed frames stiffens the skeleton against the keyframes (a pelvis keyed onto a seat stays
11 cm up), and the guidance's rigid-skeleton polish, which includes these hinges, restores the
bones afterwards (a head under a ceiling: neck within 4 % of its length).

Reports (:meth:`ConstraintSet.report`) read like keyframe errors: per constraint the maximum
depth of violation (metres), the frames violated, the worst frame and joint.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import torch

from omni.control import XZ_LIMIT, Y_RANGE, _number
from omni.motion.skeleton import FPS, JOINT_NAMES, MAX_FRAMES, NUM_JOINTS, joint_index

__all__ = ["Constraint", "ConstraintSet", "ConstraintLoss", "parse_constraints", "constraint_conflicts",
           "CONSTRAINT_TYPES", "DEFAULT_MARGIN", "MAX_CONSTRAINTS", "WorldTransform"]

CONSTRAINT_TYPES: tuple[str, ...] = ("above", "below", "inside_box", "outside_box", "inside_cylinder",
                                     "outside_cylinder", "no_penetration")
SCENE_TYPES: tuple[str, ...] = ("no_penetration",)
DEFAULT_MARGIN: float = 0.01      # metres: the fast preset's keyframe tolerance, so its early exit
                                  # (max hinge ≤ tol) implies the bound itself holds
MAX_MARGIN: float = 0.2
MAX_CONSTRAINTS: int = 64
MAX_FRAMES_ANY: int = 60 * FPS    # constraints of a long timeline (omni.long_motion) reach 60 s
_AXES = ("x", "y", "z")
_FIELDS: dict[str, tuple[str, ...]] = {
    "above": ("axis", "value"), "below": ("axis", "value"),
    "inside_box": ("min", "max"), "outside_box": ("min", "max"),
    "inside_cylinder": ("center", "radius", "y"), "outside_cylinder": ("center", "radius", "y"),
    "no_penetration": ("radius",),
}
_REQUIRED: dict[str, tuple[str, ...]] = {
    "above": ("axis", "value"), "below": ("axis", "value"),
    "inside_box": ("min", "max"), "outside_box": ("min", "max"),
    "inside_cylinder": ("center", "radius"), "outside_cylinder": ("center", "radius"),
    "no_penetration": (),
}
_COMMON = ("type", "joint", "joints", "frames", "time", "margin", "when")
WHEN = ("always", "late")


# ---------------------------------------------------------------------------- the constraint
@dataclass(frozen=True)
class Constraint:
    """One validated constraint. Frames are inclusive; ``last=None`` runs to the motion's end.

    ``axis`` / ``value``: above / below; ``lo`` / ``hi`` (x, y, z): boxes; ``center`` (x, z),
    ``radius`` and ``y_range`` (bottom, top or None): cylinders; ``radius``: no_penetration.
    """
    type: str
    joints: tuple[int, ...]
    first: int = 0
    last: int | None = None
    margin: float = DEFAULT_MARGIN
    axis: int | None = None
    value: float | None = None
    lo: tuple[float, float, float] | None = None
    hi: tuple[float, float, float] | None = None
    center: tuple[float, float] | None = None
    radius: float = 0.0
    y_range: tuple[float, float] | None = None
    when: str = "always"

    @property
    def needs_scene(self) -> bool:
        return self.type in SCENE_TYPES

    def frame_range(self, length: int) -> tuple[int, int]:
        """(first, last) inclusive, clipped to a motion of ``length`` frames."""
        return self.first, (length - 1 if self.last is None else min(self.last, length - 1))

    def shifted(self, offset: int) -> "Constraint":
        """The same constraint ``offset`` frames later (timeline segments → global time)."""
        return replace(self, first=self.first + offset, last=None if self.last is None else self.last + offset)

    def describe(self) -> str:
        names = "all joints" if len(self.joints) == NUM_JOINTS else ", ".join(JOINT_NAMES[j] for j in self.joints)
        when = f"frames {self.first}..{'end' if self.last is None else self.last}"
        if self.type in ("above", "below"):
            what = f"{_AXES[self.axis]} {'≥' if self.type == 'above' else '≤'} {self.value:g} m"
        elif self.type.endswith("box"):
            what = f"{self.type.split('_')[0]} box {list(self.lo)}..{list(self.hi)} m"
        elif self.type.endswith("cylinder"):
            what = f"{self.type.split('_')[0]} cylinder at {list(self.center)} r {self.radius:g} m"
        else:
            what = f"out of the scene (clearance {self.radius:g} m)"
        return f"{names}: {what}, {when}"

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.type}
        if len(self.joints) == NUM_JOINTS:
            out["joints"] = "all"
        elif len(self.joints) == 1:
            out["joint"] = JOINT_NAMES[self.joints[0]]
        else:
            out["joints"] = [JOINT_NAMES[j] for j in self.joints]
        if self.first != 0 or self.last is not None:
            out["frames"] = [self.first, self.last]       # null: to the end of the motion
        if self.type in ("above", "below"):
            out.update(axis=_AXES[self.axis], value=self.value)
        elif self.type.endswith("box"):
            out.update(min=list(self.lo), max=list(self.hi))
        elif self.type.endswith("cylinder"):
            out.update(center=list(self.center), radius=self.radius)
            if self.y_range is not None:
                out["y"] = list(self.y_range)
        elif self.radius:
            out["radius"] = self.radius
        if self.margin != DEFAULT_MARGIN:
            out["margin"] = self.margin
        if self.when != "always":
            out["when"] = self.when
        return out

    # ------------------------------------------------------------------ geometry
    def signed_depth(self, points: torch.Tensor, sdf: Callable[[torch.Tensor], torch.Tensor] | None = None,
                     margin: float = 0.0) -> torch.Tensor:
        """Signed violation ``[..., J]`` (metres, > 0 = on the forbidden side) of world-frame
        ``points [..., J, 3]`` (this constraint's joints), with the bound moved ``margin``
        towards the allowed side. ``sdf(points [..., 3]) -> [...]`` for no_penetration."""
        p, m = points, float(margin)
        if self.type == "above":
            return (self.value + m) - p[..., self.axis]
        if self.type == "below":
            return p[..., self.axis] - (self.value - m)
        if self.type in ("inside_box", "outside_box"):
            lo = p.new_tensor(self.lo)
            hi = p.new_tensor(self.hi)
            if self.type == "inside_box":   # distance outside the box shrunk by the margin
                out = torch.maximum(lo + m - p, p - (hi - m))                      # [..., J, 3]
                return _outside_distance(out)
            # keep-out: distance to the nearest face of the box grown by the margin (> 0 inside)
            return torch.minimum(p - (lo - m), (hi + m) - p).min(-1).values
        if self.type in ("inside_cylinder", "outside_cylinder"):
            c = p.new_tensor(self.center)
            r = torch.sqrt(((p[..., [0, 2]] - c) ** 2).sum(-1) + 1e-12)           # [..., J]
            if self.type == "inside_cylinder":
                radial = r - (self.radius - m)
                if self.y_range is None:
                    return radial
                vertical = torch.maximum((self.y_range[0] + m) - p[..., 1], p[..., 1] - (self.y_range[1] - m))
                return _outside_distance(torch.stack([radial, vertical], -1))
            inside = (self.radius + m) - r
            if self.y_range is None:
                return inside
            return torch.minimum(inside, torch.minimum(p[..., 1] - (self.y_range[0] - m),
                                                       (self.y_range[1] + m) - p[..., 1]))
        if sdf is None:
            raise ValueError(f"constraint {self.type}: needs a scene")
        return (self.radius + m) - sdf(p)


def _outside_distance(d: torch.Tensor) -> torch.Tensor:
    """Per-axis signed excess ``d [..., K]`` (> 0 outside) → the signed distance to the region:
    Euclidean outside (> 0), minus the depth to the nearest face inside (< 0)."""
    out = torch.sqrt((d.clamp(min=0) ** 2).sum(-1) + 1e-18)
    inside = d.max(-1).values
    return torch.where(inside > 0, out, inside)


# ---------------------------------------------------------------------------- parsing
def _check_axis_value(axis: int, v: float, where: str, errors: list[str]) -> None:
    if axis == 1 and not Y_RANGE[0] <= v <= Y_RANGE[1]:
        errors.append(f"{where}: {v} m is outside [{Y_RANGE[0]:g}, {Y_RANGE[1]:g}] m")
    elif axis != 1 and abs(v) > XZ_LIMIT:
        errors.append(f"{where}: {v} m is beyond ±{XZ_LIMIT:g} m")


def _vector(v: Any, n: int, where: str, errors: list[str], axes: Sequence[int]) -> tuple[float, ...] | None:
    if not isinstance(v, Sequence) or isinstance(v, str) or len(v) != n:
        errors.append(f"{where}: must be a list of {n} numbers, got {v!r}")
        return None
    before = len(errors)
    out = tuple(_number(x, f"{where}[{i}]", errors) for i, x in enumerate(v))
    if len(errors) > before:
        return None
    for i, (a, x) in enumerate(zip(axes, out)):
        _check_axis_value(a, x, f"{where}[{i}]", errors)
    return out if len(errors) == before else None


def _joints(c: Mapping[str, Any], where: str, errors: list[str]) -> tuple[int, ...] | None:
    if ("joint" in c) == ("joints" in c):
        errors.append(f"{where}: give exactly one of 'joint' or 'joints'")
        return None
    key = "joint" if "joint" in c else "joints"
    raw = c[key]
    if isinstance(raw, str) and raw.strip().lower() == "all":
        return tuple(range(NUM_JOINTS))
    items = [raw] if key == "joint" or isinstance(raw, (str, int)) else raw
    if not isinstance(items, Sequence) or isinstance(items, str) or not items:
        errors.append(f"{where}.{key}: must be a joint name, a list of names or \"all\", got {raw!r}")
        return None
    out: list[int] = []
    for i, name in enumerate(items):
        try:
            j = joint_index(name)
        except ValueError as err:
            errors.append(f"{where}.{key}" + (f"[{i}]" if key == "joints" else "") + f": {err}")
            continue
        if j in out:
            errors.append(f"{where}.{key}[{i}]: joint {JOINT_NAMES[j]!r} is given twice")
            continue
        out.append(j)
    return tuple(out) if len(out) == len(items) else None


def _frames(c: Mapping[str, Any], where: str, n: int, errors: list[str]) -> tuple[int, int | None] | None:
    if "frames" in c and "time" in c:
        errors.append(f"{where}: give at most one of 'frames' or 'time'")
        return None
    if "frames" not in c and "time" not in c:
        return 0, None
    key = "frames" if "frames" in c else "time"
    raw = c[key]
    if not isinstance(raw, Sequence) or isinstance(raw, str) or len(raw) != 2:
        errors.append(f"{where}.{key}: must be [start, end], got {raw!r}")
        return None
    before = len(errors)
    vals: list[int | None] = []
    for i, v in enumerate(raw):
        if v is None and i == 1:          # [start, null]: to the end of the motion
            vals.append(None)
            continue
        x = _number(v, f"{where}.{key}[{i}]", errors)
        if x is None:
            continue
        if key == "time":
            f = int(round(x * FPS))
            if not 0 <= f <= n - 1:
                errors.append(f"{where}.time[{i}]: {x} s is outside the motion (length {n} frames = {n / FPS} s)")
                continue
        else:
            if not x.is_integer():
                errors.append(f"{where}.frames[{i}]: {v} is not a whole frame number")
                continue
            f = int(x)
            if not 0 <= f <= n - 1:
                errors.append(f"{where}.frames[{i}]: {f} is outside the motion (frames 0..{n - 1})")
                continue
        vals.append(f)
    if len(errors) > before:
        return None
    first, last = vals
    if last is not None and last < first:
        errors.append(f"{where}.{key}: the end {raw[1]} comes before the start {raw[0]}")
        return None
    return first, last


def _parse_one(c: Any, where: str, n: int, errors: list[str]) -> Constraint | None:
    if not isinstance(c, Mapping):
        errors.append(f"{where}: a constraint must be an object with a 'type', got {c!r}")
        return None
    kind = c.get("type")
    if kind not in CONSTRAINT_TYPES:
        errors.append(f"{where}.type: must be one of {', '.join(CONSTRAINT_TYPES)}, got {kind!r}")
        return None
    allowed = (*_COMMON, *_FIELDS[kind])
    unknown = [k for k in c if k not in allowed]
    if unknown:
        errors.append(f"{where}: unknown field(s) {', '.join(map(str, unknown))} for {kind}; "
                      f"expected {', '.join(allowed)}")
    missing = [k for k in _REQUIRED[kind] if k not in c]
    if missing:
        errors.append(f"{where}: {kind} needs {', '.join(missing)}")
        return None
    before = len(errors)
    joints = _joints(c, where, errors)
    frames = _frames(c, where, n, errors)
    margin = DEFAULT_MARGIN
    if "margin" in c:
        m = _number(c["margin"], f"{where}.margin", errors)
        if m is not None and not 0 <= m <= MAX_MARGIN:
            errors.append(f"{where}.margin: {m} m is outside [0, {MAX_MARGIN:g}] m")
        margin = m if m is not None else margin
    when = c.get("when", "always")
    if when not in WHEN:
        errors.append(f"{where}.when: must be one of {', '.join(WHEN)}, got {when!r}")
    fields: dict[str, Any] = {"when": when}
    if kind in ("above", "below"):
        axis = c["axis"]
        if axis not in _AXES:
            errors.append(f"{where}.axis: must be 'x', 'y' or 'z', got {axis!r}")
        else:
            v = _number(c["value"], f"{where}.value", errors)
            if v is not None:
                _check_axis_value(_AXES.index(axis), v, f"{where}.value", errors)
            fields.update(axis=_AXES.index(axis), value=v)
    elif kind.endswith("box"):
        lo = _vector(c["min"], 3, f"{where}.min", errors, (0, 1, 2))
        hi = _vector(c["max"], 3, f"{where}.max", errors, (0, 1, 2))
        if lo is not None and hi is not None:
            for a, (x0, x1) in enumerate(zip(lo, hi)):
                if not x1 > x0:
                    errors.append(f"{where}.max[{a}]: {x1} m must be greater than min[{a}] {x0} m")
        fields.update(lo=lo, hi=hi)
    elif kind.endswith("cylinder"):
        center = _vector(c["center"], 2, f"{where}.center", errors, (0, 2))
        r = _number(c["radius"], f"{where}.radius", errors)
        if r is not None and not 0 < r <= XZ_LIMIT:
            errors.append(f"{where}.radius: {r} m must be in (0, {XZ_LIMIT:g}] m")
        y_range = None
        if c.get("y") is not None:
            y_range = _vector(c["y"], 2, f"{where}.y", errors, (1, 1))
            if y_range is not None and not y_range[1] > y_range[0]:
                errors.append(f"{where}.y: the top {y_range[1]} m must be above the bottom {y_range[0]} m")
        fields.update(center=center, radius=r, y_range=y_range)
    else:
        r = _number(c.get("radius", 0.0), f"{where}.radius", errors)
        if r is not None and not 0 <= r <= 0.5:
            errors.append(f"{where}.radius: {r} m is outside [0, 0.5] m")
        fields.update(radius=r if r is not None else 0.0)
    if len(errors) > before or joints is None or frames is None:
        return None
    return Constraint(type=kind, joints=joints, first=frames[0], last=frames[1], margin=float(margin), **fields)


def parse_constraints(raw: Any, length: int | None, errors: list[str], where: str = "constraints"
                      ) -> tuple[Constraint, ...]:
    """Validate a JSON list of constraints for a motion of ``length`` frames (None → 196).

    Appends every problem to ``errors`` (each naming its field, e.g.
    ``constraints[2].max[1]: 0.5 m must be greater than min[1] 0.8 m``); returns the valid ones.
    """
    n = MAX_FRAMES if length is None else int(length)
    if not isinstance(raw, Sequence) or isinstance(raw, (str, bytes)):
        errors.append(f"{where}: must be a list of constraint objects, got {type(raw).__name__}")
        return ()
    if len(raw) > MAX_CONSTRAINTS:
        errors.append(f"{where}: {len(raw)} constraints is more than {MAX_CONSTRAINTS}")
        return ()
    out = [_parse_one(c, f"{where}[{i}]", n, errors) for i, c in enumerate(raw)]
    return tuple(c for c in out if c is not None)


def coerce_constraints(obj: Any, length: int | None = None, where: str = "constraints") -> tuple[Constraint, ...]:
    """Constraints from a list of dicts / :class:`Constraint` objects; ValueError naming the field."""
    if obj is None:
        return ()
    if isinstance(obj, Constraint):
        return (obj,)
    if isinstance(obj, Sequence) and not isinstance(obj, (str, bytes)) and all(isinstance(c, Constraint) for c in obj):
        return tuple(obj)
    errors: list[str] = []
    out = parse_constraints(obj, length, errors, where)
    if errors:
        raise ValueError("; ".join(errors))
    return out


# ---------------------------------------------------------------------------- conflicts
def _interval_of(c: Constraint) -> dict[int, tuple[float, float]]:
    """Axis → [lo, hi] that a joint must stay within for ``c`` (only for the "stay within" kinds)."""
    inf = math.inf
    if c.type == "above":
        return {c.axis: (c.value, inf)}
    if c.type == "below":
        return {c.axis: (-inf, c.value)}
    if c.type == "inside_box":
        return {a: (c.lo[a], c.hi[a]) for a in range(3)}
    if c.type == "inside_cylinder":
        out = {0: (c.center[0] - c.radius, c.center[0] + c.radius), 2: (c.center[1] - c.radius, c.center[1] + c.radius)}
        if c.y_range is not None:
            out[1] = c.y_range
        return out
    return {}


def _overlap(a: Constraint, b: Constraint, length: int) -> tuple[int, int] | None:
    a0, a1 = a.frame_range(length)
    b0, b1 = b.frame_range(length)
    lo, hi = max(a0, b0), min(a1, b1)
    return (lo, hi) if lo <= hi else None


def _point_depth(c: Constraint, p: Sequence[float | None]) -> float | None:
    """Violation depth of a keyframe point (None = free axis) when it is decidable, else None."""
    have = [v is not None for v in p]
    if c.type in ("above", "below"):
        if not have[c.axis]:
            return None
        v = float(p[c.axis])
        return c.value - v if c.type == "above" else v - c.value
    if c.type == "inside_box":
        excess = [max(c.lo[a] - p[a], p[a] - c.hi[a]) for a in range(3) if have[a]]
        return max(excess) if excess else None
    if c.type == "outside_box":
        if not all(have):
            return None
        return min(min(p[a] - c.lo[a], c.hi[a] - p[a]) for a in range(3))
    if c.type in ("inside_cylinder", "outside_cylinder"):
        if not (have[0] and have[2]):
            return None
        r = math.hypot(p[0] - c.center[0], p[2] - c.center[1])
        if c.type == "inside_cylinder":
            radial = r - c.radius
            if c.y_range is not None and have[1]:
                return max(radial, c.y_range[0] - p[1], p[1] - c.y_range[1])
            return radial
        inside = c.radius - r
        if c.y_range is None:
            return inside
        if not have[1]:
            return None
        return min(inside, p[1] - c.y_range[0], c.y_range[1] - p[1])
    return None


def constraint_conflicts(keyframes: Iterable[Mapping[str, Any]], constraints: Sequence[Constraint], length: int,
                         where: str = "constraints", labels: Sequence[str] | None = None) -> list[str]:
    """Contradictions a motion can never satisfy, each naming both fields.

    ``keyframes``: :meth:`omni.control.ControlSpec.keyframes` rows (``joint``, ``joint_index``,
    ``frame``, ``target`` with None for free axes, plus an optional ``where`` label). Checked: a
    keyframe on the forbidden side of a constraint that applies to its joint and frame (by more
    than 1 mm), and two "stay within" constraints of one joint (above / below / inside) whose
    allowed intervals on an axis do not intersect over a common frame. ``labels``: the field
    name of each constraint (default ``constraints[i]``).
    """
    name = (lambda i: labels[i]) if labels is not None else (lambda i: f"{where}[{i}]")
    out: list[str] = []
    for row in keyframes:
        for i, c in enumerate(constraints):
            if row["joint_index"] not in c.joints or c.needs_scene:
                continue
            f0, f1 = c.frame_range(length)
            if not f0 <= row["frame"] <= f1:
                continue
            d = _point_depth(c, row["target"])
            if d is not None and d > 1e-3:
                label = row.get("where") or f"joints.{row['joint']} frame {row['frame']}"
                out.append(f"{name(i)}: contradicts the keyframe {label} (it lies {d * 100:.1f} cm on the "
                           f"forbidden side of {c.describe()})")
    for i, a in enumerate(constraints):
        ia = _interval_of(a)
        if not ia:
            continue
        for k in range(i + 1, len(constraints)):
            b = constraints[k]
            ib = _interval_of(b)
            common = set(a.joints) & set(b.joints)
            if not ib or not common or _overlap(a, b, length) is None:
                continue
            for axis in set(ia) & set(ib):
                lo, hi = max(ia[axis][0], ib[axis][0]), min(ia[axis][1], ib[axis][1])
                if lo > hi:
                    frames = _overlap(a, b, length)
                    out.append(f"{name(k)}: contradicts {name(i)} for {JOINT_NAMES[min(common)]} on frames "
                               f"{frames[0]}..{frames[1]} (no {_AXES[axis]} satisfies both)")
                    break
    return out


# ---------------------------------------------------------------------------- frames of a window
@dataclass(frozen=True)
class WorldTransform:
    """Rigid yaw + translation from a generation window's own frame to the world:
    ``world = local @ rotation.T + translation`` (``rotation`` 3×3 about y, ``translation`` (3,))."""
    rotation: np.ndarray
    translation: np.ndarray

    @classmethod
    def identity(cls) -> "WorldTransform":
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_heading(cls, yaw: float, origin: Sequence[float]) -> "WorldTransform":
        """Local +z turned by ``yaw`` radians about +y (towards +x), local origin at ``origin``."""
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        return cls(rot, np.asarray(origin, dtype=np.float64))

    def apply(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points) @ self.rotation.T + self.translation

    def invert(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points) - self.translation) @ self.rotation

    def apply_torch(self, points: torch.Tensor) -> torch.Tensor:
        rot = torch.as_tensor(self.rotation, dtype=points.dtype, device=points.device)
        t = torch.as_tensor(self.translation, dtype=points.dtype, device=points.device)
        return points @ rot.T + t


# ---------------------------------------------------------------------------- guidance loss
class ConstraintLoss:
    """The guidance's ``extra_loss``: hinge penalties of a :class:`ConstraintSet` on one window.

    ``__call__(joints [B, F, 22, 3], squared) -> (loss [B], worst [B])``: ``joints`` in the
    window's own frame (model frames ``F``; frame ``t`` is global frame ``offset + t``, only
    ``t < length`` are real), ``loss`` the summed hinge (squared for L-BFGS), ``worst`` the
    largest hinge value (metres, detached) for the early exit.
    """

    def __init__(self, cset: "ConstraintSet", frames: int, length: int, offset: int = 0,
                 transform: WorldTransform | None = None, total_length: int | None = None) -> None:
        self.constraints = cset.constraints
        self.transform = transform
        total = offset + length if total_length is None else int(total_length)
        self._sdf = cset.scene.sdf_grid().query if cset.scene is not None else None
        # Per constraint: the window frames it applies to (bool [F]).
        g = offset + np.arange(frames)
        self._active = []
        for c in self.constraints:
            f0, f1 = c.frame_range(total)
            self._active.append(torch.from_numpy((g >= f0) & (g <= f1) & (np.arange(frames) < length)))
        self.calls = 0
        self.late = True     # until told otherwise (begin), every constraint applies

    def begin(self, t: int, late: bool) -> None:
        """Called by the guidance once per diffusion step: ``late`` enables ``when="late"`` terms."""
        self.late = bool(late)

    @property
    def empty(self) -> bool:
        return not any(bool(a.any()) for a in self._active)

    def hinges(self, joints: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Per constraint: (hinge [B, F_active, J] ≥ 0, frame indices [F_active])."""
        world = self.transform.apply_torch(joints) if self.transform is not None else joints
        out = []
        for c, active in zip(self.constraints, self._active):
            idx = torch.nonzero(active).flatten().to(joints.device)
            if len(idx) == 0 or (c.when == "late" and not self.late):
                continue
            pts = world[:, idx][:, :, list(c.joints)]                   # [B, F_active, J, 3]
            out.append((torch.relu(c.signed_depth(pts, self._sdf, c.margin)), idx))
        return out

    def __call__(self, joints: torch.Tensor, squared: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        self.calls += 1
        b = joints.shape[0]
        loss = joints.new_zeros(b)
        worst = joints.new_zeros(b)
        for h, _ in self.hinges(joints):
            loss = loss + (h ** 2 if squared else h).flatten(1).sum(1)
            worst = torch.maximum(worst, h.detach().flatten(1).max(1).values)
        return loss, worst.detach()


# ---------------------------------------------------------------------------- the set
@dataclass(frozen=True)
class ConstraintSet:
    """Constraints plus the scene the ``no_penetration`` ones measure against.

    ``offset`` / ``transform`` / ``total_length`` place a generation *window* inside a longer
    motion (:mod:`omni.long_motion`): the window's frame ``t`` is global frame ``offset + t`` of a
    ``total_length``-frame motion, and its joints map to the world by ``transform``. A plain
    generation leaves them at 0 / None / None (its own frames and world).
    """
    constraints: tuple[Constraint, ...] = ()
    scene: Any = None   # omni.scene.Scene
    offset: int = 0
    transform: WorldTransform | None = None
    total_length: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "constraints", coerce_constraints(self.constraints, MAX_FRAMES_ANY))
        for i, c in enumerate(self.constraints):
            if c.needs_scene and self.scene is None:
                raise ValueError(f"constraints[{i}]: {c.type} needs a scene "
                                 "(ConstraintSet(constraints, scene=omni.scene.Scene.load(path)))")

    def __len__(self) -> int:
        return len(self.constraints)

    def __bool__(self) -> bool:
        return bool(self.constraints)

    @classmethod
    def gather(cls, *parts: Any, scene: Any = None) -> "ConstraintSet | None":
        """One set from any mix of ConstraintSets, Constraint lists and JSON lists (None skipped);
        the scene and window placement are those of the first ConstraintSet given. None when
        there is no constraint at all."""
        items: list[Constraint] = []
        placed: ConstraintSet | None = None
        for part in parts:
            if part is None:
                continue
            if isinstance(part, ConstraintSet):
                items += part.constraints
                scene = scene if scene is not None else part.scene
                placed = placed or part
            else:
                items += coerce_constraints(part, MAX_FRAMES_ANY)
        if len(items) > MAX_CONSTRAINTS:
            raise ValueError(f"constraints: {len(items)} constraints is more than {MAX_CONSTRAINTS}")
        if not items:
            return None
        if placed is not None:
            return replace(placed, constraints=tuple(items), scene=scene)
        return cls(tuple(items), scene=scene)

    def placed(self, offset: int, transform: WorldTransform | None, total_length: int) -> "ConstraintSet":
        """This set seen from a window starting at global frame ``offset`` (see the class doc)."""
        return replace(self, offset=int(offset), transform=transform, total_length=int(total_length))

    def check_length(self, length: int, where: str = "constraints") -> None:
        """ValueError when a constraint starts at or after the end of a ``length``-frame motion."""
        total = self.total_length if self.total_length is not None else self.offset + length
        for i, c in enumerate(self.constraints):
            if c.first >= total:
                raise ValueError(f"{where}[{i}].frames: starts at frame {c.first}, beyond the motion "
                                 f"(length {total} frames)")

    def loss(self, frames: int, length: int) -> ConstraintLoss:
        """The guidance term for a window of ``frames`` model frames, ``length`` of them real."""
        return ConstraintLoss(self, frames, length, self.offset, self.transform, self.total_length)

    def to_json(self) -> list[dict[str, Any]]:
        return [c.to_json() for c in self.constraints]

    def scene_conflicts(self, keyframes: Iterable[Mapping[str, Any]], where: str = "constraints") -> list[str]:
        """Keyframes (``ControlSpec.keyframes()`` rows, world frame, all three axes given) that lie
        closer to the scene than a ``no_penetration`` constraint on their joint and frame allows:
        a contact keyed inside a clearance can never be met (e.g. a foot 2 cm over a tread with a
        3 cm clearance). Exact signed distance."""
        out: list[str] = []
        if self.scene is None:
            return out
        rows = [r for r in keyframes if all(v is not None for v in r["target"])]
        if not rows:
            return out
        sd = self.scene.signed_distance(np.array([r["target"] for r in rows], dtype=np.float64))
        total = self.total_length if self.total_length is not None else max(r["frame"] for r in rows) + 1
        for i, c in enumerate(self.constraints):
            if not c.needs_scene:
                continue
            f0, f1 = c.frame_range(total)
            for r, d in zip(rows, sd):
                if r["joint_index"] in c.joints and f0 <= r["frame"] <= f1 and d < c.radius - 1e-3:
                    label = r.get("where") or f"joints.{r['joint']} frame {r['frame']}"
                    out.append(f"{where}[{i}]: contradicts the keyframe {label}: it lies {d * 100:.1f} cm from the "
                               f"scene, inside the {c.radius * 100:.1f} cm clearance (lower the radius for "
                               f"{r['joint']} or move the keyframe)")
        return out

    def report(self, joints: np.ndarray) -> list[list[dict[str, Any]]]:
        """Per sample, per constraint: how far and how often it is violated. ``joints``
        ``(N, T, 22, 3)`` or ``(T, 22, 3)`` in this set's frame (a window's own frame when placed;
        frames are reported in global time). No margin: the bound itself. ``no_penetration``
        uses the exact signed distance to the mesh (:meth:`omni.scene.Scene.signed_distance`).

        Row: ``{"constraint", "type", "joints", "frames", "max_depth_m", "frames_violated",
        "worst_frame", "worst_joint"}`` (worst_* None when never violated; ``frames`` the
        inclusive range checked, None when it lies outside these joints' frames).
        """
        j = np.asarray(joints, dtype=np.float64)
        if j.ndim == 3:
            j = j[None]
        n, t = j.shape[:2]
        if self.transform is not None:
            j = self.transform.apply(j)
        total = self.total_length if self.total_length is not None else self.offset + t
        exact = None
        if self.scene is not None:
            def exact(p: torch.Tensor) -> torch.Tensor:
                flat = p.detach().cpu().numpy().reshape(-1, 3)
                return torch.from_numpy(self.scene.signed_distance(flat).reshape(p.shape[:-1]))
        out = []
        for i in range(n):
            rows = []
            world = torch.from_numpy(j[i])
            for k, c in enumerate(self.constraints):
                g0, g1 = c.frame_range(total)
                f0, f1 = max(g0, self.offset), min(g1, self.offset + t - 1)
                row: dict[str, Any] = {"constraint": k, "type": c.type,
                                       "joints": [JOINT_NAMES[x] for x in c.joints] if len(c.joints) < NUM_JOINTS
                                       else "all", "frames": [f0, f1] if f0 <= f1 else None,
                                       "max_depth_m": 0.0, "frames_violated": 0,
                                       "worst_frame": None, "worst_joint": None}
                if f0 <= f1:
                    pts = world[f0 - self.offset:f1 - self.offset + 1][:, list(c.joints)]
                    depth = c.signed_depth(pts, exact, 0.0).clamp(min=0).numpy()
                    violated = depth > 0
                    row.update(max_depth_m=float(depth.max()), frames_violated=int(violated.any(-1).sum()))
                    if violated.any():
                        ff, jj = np.unravel_index(int(depth.argmax()), depth.shape)
                        row.update(worst_frame=int(f0 + ff), worst_joint=JOINT_NAMES[c.joints[jj]])
                rows.append(row)
            out.append(rows)
        return out


def summary_metrics(rows: list[dict[str, Any]]) -> dict[str, float | int]:
    """One sample's constraint rows → ``{"constraint_max_depth_m", "constraint_frames_violated"}``."""
    return {"constraint_max_depth_m": max((r["max_depth_m"] for r in rows), default=0.0),
            "constraint_frames_violated": max((r["frames_violated"] for r in rows), default=0)}
