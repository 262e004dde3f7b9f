"""Contacts with a scene: a surface point → keyframes with the body's right offset from it.

* :func:`sit_on` — the pelvis ``SIT_PELVIS_OFFSET`` above the seat under (x, z); with a facing,
  the knees forward of it (a seated pose, not a squat), so the person sits *on* the chair
  facing out of it.
* :func:`stand_on` — a foot joint ``STAND_FOOT_OFFSET`` above the tread under (x, z).
* :func:`touch` — a wrist (or any joint) ``TOUCH_OFFSET`` off the surface along its normal: on
  the top surface under (x, z), or at the surface point nearest to (x, y, z).

Each returns control ``"joints"`` entries (``{joint: [[frame, x, y, z], ...]}``) held over a
frame range; :func:`contact_keyframes` turns the ``"contacts"`` list of a scene preset
(:mod:`omni.scene_presets`) into them, validating every field.

Offsets (metres): the official demo keys the pelvis at 0.58 m over a standard 0.45 m seat
(0.13 m); the foot joints of our real clips reach y ≈ 0.001 m when planted (5th percentile), so a
foot on a tread is keyed 2 cm above it, clear of the mesh; the wrist joint sits ≈ 4 cm above the
palm's contact surface.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from omni.motion.skeleton import FPS, JOINT_NAMES, joint_index

__all__ = ["sit_on", "stand_on", "touch", "contact_keyframes", "hold_frames", "SIT_PELVIS_OFFSET",
           "STAND_FOOT_OFFSET", "TOUCH_OFFSET", "CONTACT_TYPES"]

SIT_PELVIS_OFFSET: float = 0.13
SIT_KNEE_FORWARD: float = 0.38     # seated knees: a thigh's length forward of the pelvis,
SIT_KNEE_HALF_WIDTH: float = 0.10  # hip width apart,
SIT_KNEE_DROP: float = 0.05        # a little below the pelvis
STAND_FOOT_OFFSET: float = 0.02
TOUCH_OFFSET: float = 0.04
CONTACT_TYPES: tuple[str, ...] = ("sit", "stand", "touch")
_KEYS = ("type", "at", "frames", "time", "every", "joint", "facing_deg")


def hold_frames(first: int, last: int, every: int = 2) -> list[int]:
    """``first, first + every, ...`` and always ``last``."""
    if last < first:
        raise ValueError(f"frames: the end {last} comes before the start {first}")
    if every < 1:
        raise ValueError(f"every: must be at least 1, got {every}")
    out = list(range(first, last + 1, every))
    return out if out[-1] == last else out + [last]


def _round(p: Sequence[float]) -> list[float]:
    return [round(float(v), 4) for v in p]


def sit_on(scene: Any, x: float, z: float, frames: Sequence[int], facing_deg: float | None = None
           ) -> dict[str, list[list[float]]]:
    """Pelvis on the seat under (x, z) over ``frames``; ``facing_deg`` (yaw from +z towards +x:
    the way the seated person looks) adds the knees. ValueError when there is no seat there."""
    hit = scene.surface_below(x, z)
    if hit is None:
        raise ValueError(f"sit: there is nothing to sit on at x {x:g}, z {z:g} m")
    pelvis = hit.point + np.array([0.0, SIT_PELVIS_OFFSET, 0.0])
    out = {"pelvis": [[int(f), *_round(pelvis)] for f in frames]}
    if facing_deg is not None:
        a = math.radians(float(facing_deg))
        fwd, left = np.array([math.sin(a), 0.0, math.cos(a)]), np.array([math.cos(a), 0.0, -math.sin(a)])
        for name, side in (("left_knee", 1.0), ("right_knee", -1.0)):
            knee = pelvis + SIT_KNEE_FORWARD * fwd + side * SIT_KNEE_HALF_WIDTH * left - [0.0, SIT_KNEE_DROP, 0.0]
            out[name] = [[int(f), *_round(knee)] for f in frames]
    return out


def stand_on(scene: Any, x: float, z: float, frames: Sequence[int], joint: str = "left_foot"
             ) -> dict[str, list[list[float]]]:
    """A foot joint on the tread under (x, z) over ``frames``."""
    name = JOINT_NAMES[joint_index(joint)]
    hit = scene.surface_below(x, z)
    if hit is None:
        raise ValueError(f"stand: there is nothing to stand on at x {x:g}, z {z:g} m (use the floor: no contact)")
    foot = hit.point + np.array([0.0, STAND_FOOT_OFFSET, 0.0])
    return {name: [[int(f), *_round(foot)] for f in frames]}


def touch(scene: Any, at: Sequence[float], frames: Sequence[int], joint: str = "right_wrist"
          ) -> dict[str, list[list[float]]]:
    """A joint ``TOUCH_OFFSET`` off the surface: ``at`` (x, z) → the top surface there, (x, y, z)
    → the nearest surface point; the offset follows the surface's outward normal."""
    name = JOINT_NAMES[joint_index(joint)]
    if len(at) == 2:
        hit = scene.surface_below(float(at[0]), float(at[1]))
        if hit is None:
            raise ValueError(f"touch: there is no surface at x {at[0]:g}, z {at[1]:g} m")
    else:
        hit = scene.closest_surface(at)
    p = hit.point + TOUCH_OFFSET * hit.normal
    return {name: [[int(f), *_round(p)] for f in frames]}


def _num(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ValueError(f"{where}: must be a number, got {v!r}")
    return float(v)


def contact_keyframes(scene: Any, contacts: Any, length: int, where: str = "contacts"
                      ) -> dict[str, list[list[float]]]:
    """The ``"contacts"`` list → control ``"joints"`` (one keyframe list per joint, frames sorted).

    Contact: ``{"type": "sit" | "stand" | "touch", "at": [x, z] | [x, y, z] (touch),
    "frames": [first, last] | "time": [s0, s1], "every": 2, "joint": (stand / touch),
    "facing_deg": (sit)}``. ValueError naming the field (``contacts[1].at: ...``).
    """
    if not isinstance(contacts, Sequence) or isinstance(contacts, str):
        raise ValueError(f"{where}: must be a list of contacts")
    merged: dict[str, dict[int, list[float]]] = {}
    for i, c in enumerate(contacts):
        at_ = f"{where}[{i}]"
        if not isinstance(c, Mapping):
            raise ValueError(f"{at_}: a contact must be an object")
        unknown = [k for k in c if k not in _KEYS]
        if unknown:
            raise ValueError(f"{at_}: unknown field(s) {', '.join(unknown)}; expected {', '.join(_KEYS)}")
        kind = c.get("type")
        if kind not in CONTACT_TYPES:
            raise ValueError(f"{at_}.type: must be one of {', '.join(CONTACT_TYPES)}, got {kind!r}")
        at = c.get("at")
        sizes = (2, 3) if kind == "touch" else (2,)
        if not isinstance(at, Sequence) or isinstance(at, str) or len(at) not in sizes:
            raise ValueError(f"{at_}.at: must be [x, z]" + (" or [x, y, z]" if kind == "touch" else "") + f", got {at!r}")
        point = [_num(v, f"{at_}.at[{k}]") for k, v in enumerate(at)]
        if ("frames" in c) == ("time" in c):
            raise ValueError(f"{at_}: give exactly one of 'frames' or 'time'")
        rng = c.get("frames", c.get("time"))
        if not isinstance(rng, Sequence) or isinstance(rng, str) or len(rng) != 2:
            raise ValueError(f"{at_}.{'frames' if 'frames' in c else 'time'}: must be [start, end]")
        first, last = (int(round(_num(v, f"{at_}.time[{k}]") * FPS)) if "time" in c else int(_num(v, f"{at_}.frames[{k}]"))
                       for k, v in enumerate(rng))
        if not 0 <= first <= last <= length - 1:
            raise ValueError(f"{at_}: frames {first}..{last} must lie within 0..{length - 1} in this order")
        every = c.get("every", 2)
        if isinstance(every, bool) or not isinstance(every, int) or not 1 <= every <= 60:
            raise ValueError(f"{at_}.every: must be a whole number of frames in 1..60, got {every!r}")
        frames = hold_frames(first, last, every)
        try:
            if kind == "sit":
                facing = None if c.get("facing_deg") is None else _num(c["facing_deg"], f"{at_}.facing_deg")
                keys = sit_on(scene, point[0], point[1], frames, facing)
            elif kind == "stand":
                keys = stand_on(scene, point[0], point[1], frames, c.get("joint", "left_foot"))
            else:
                keys = touch(scene, point, frames, c.get("joint", "right_wrist"))
        except ValueError as err:
            raise ValueError(f"{at_}: {err}") from None
        for name, rows in keys.items():
            slot = merged.setdefault(name, {})
            for row in rows:
                if row[0] in slot:
                    raise ValueError(f"{at_}: {name} frame {row[0]} is already keyed by an earlier contact")
                slot[row[0]] = row
    return {name: [slot[f] for f in sorted(slot)] for name, slot in merged.items()}
