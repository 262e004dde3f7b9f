"""Contacts with a scene: a surface point → keyframes with the body's right offset from it.

* :func:`sit_on` — the pelvis ``SIT_PELVIS_OFFSET`` above the seat under (x, z); with a facing,
  the knees forward of it and both feet planted on the floor in front of the chair (a seated
  pose, not a squat or a walk in the air), so the person sits *on* the chair facing out of it.
  Before the first seated frame a *descent* (``SIT_DESCENT_SECONDS``) lowers the pelvis from the
  height of the walk that brings the person there (``SIT_START_PELVIS_HEIGHT``) in front of the
  seat onto it, eased in and out, the feet already planted: our
  training clips hold no sitting at all, so without it the pelvis keyed onto the seat from one
  frame to the next drops 38 cm in ~5 frames (1.1 m/s) and the feet keep walking in the air.
* :func:`stand_on` — a foot joint ``STAND_FOOT_OFFSET`` above the tread under (x, z).
* :func:`touch` — a wrist (or any joint) ``TOUCH_OFFSET`` off the surface along its normal: on
  the top surface under (x, z), or at the surface point nearest to (x, y, z).

Each returns control ``"joints"`` entries (``{joint: [[frame, x, y, z], ...]}``) held over a
frame range; :func:`contact_keyframes` turns the ``"contacts"`` list of a scene preset
(:mod:`omni.scene_presets`) or a timeline (:mod:`omni.long_motion`) into them, validating every
field (:func:`parse_contacts` validates one without a scene), and :func:`contact_guidance` gives
the guidance settings its kinds need (:data:`CONTACT_GUIDANCE`, the one place they are set).

Offsets (metres): the official demo keys the pelvis at 0.58 m over a standard 0.45 m seat
(0.13 m); the foot joints of our real clips reach y ≈ 0.001 m when planted (5th percentile), so a
foot on a tread is keyed 2 cm above it, clear of the mesh; the wrist joint sits ≈ 4 cm above the
palm's contact surface.
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from omni.motion.skeleton import FPS, JOINT_NAMES, joint_index

__all__ = ["sit_on", "stand_on", "touch", "contact_keyframes", "parse_contacts", "contact_guidance", "hold_frames",
           "SIT_PELVIS_OFFSET", "SIT_DESCENT_SECONDS", "SIT_STAND_KNEE_HEIGHT", "SIT_START_PELVIS_HEIGHT",
           "STAND_FOOT_OFFSET", "TOUCH_OFFSET", "CONTACT_TYPES", "CONTACT_GUIDANCE"]

SIT_PELVIS_OFFSET: float = 0.13
SIT_KNEE_FORWARD: float = 0.38     # seated knees: a thigh's length forward of the pelvis,
SIT_KNEE_HALF_WIDTH: float = 0.10  # hip width apart,
SIT_KNEE_DROP: float = 0.05        # a little below the pelvis
SIT_FOOT_FORWARD: float = 0.44     # foot joints (toes): ankles under the knees, a foot's length on
SIT_FOOT_HALF_WIDTH: float = 0.12
# Standing knees, where the descent's knee keys start: the median knee height over the floor of
# our real clips (every 5th clip of the built dataset). Unkeyed on the way down, the knees bent
# into a kneel (0.2 m over the floor a few frames before the seat, the chair preset at seed 10).
SIT_STAND_KNEE_HEIGHT: float = 0.50
HIP_OFFSET: tuple[float, float] = (0.07, -0.075)   # hip joints from the pelvis (left, up): real clips' median
HEAD_ABOVE_PELVIS: float = 0.646   # median head-over-pelvis height of our real clips (upright trunk)
SIT_LEAN_DEG: float = 10.0         # trunk lean of the seated pose
SIT_DESCENT_LEAN_DEG: float = 40.0  # extra forward lean midway down (stand-to-sit trunk flexion)
SIT_DESCENT_SECONDS: float = 1.2   # stand-to-sit of healthy adults: ~1-1.5 s
SIT_STAND_FORWARD: float = 0.25    # the standing pelvis before the descent, forward of the seat centre
# Where the descent starts, the pelvis height of the walk arriving there. The model before v3 walked
# to the chair at 0.89-0.93 m (keyed at 0.95 m its pelvis rose 5 cm in two frames before going
# down: the pop where the sit began), so this was 0.90; the v3 model walks there at 0.95 m, as the
# real clips do (chair preset seed 10: 0.946-0.949 m over frames 78-84), and from 0.90 its pelvis
# dropped 3.3 cm in two frames (vertical acceleration 4.8 m/s², 5.9x the walk's 95th percentile);
# from 0.95 the ease goes only down (1.7 m/s² at most, tests/test_scene.py).
SIT_START_PELVIS_HEIGHT: float = 0.95
STAND_FOOT_OFFSET: float = 0.02
TOUCH_OFFSET: float = 0.04
CONTACT_TYPES: tuple[str, ...] = ("sit", "stand", "touch")
# The guidance a contact needs (``generate`` overrides; measured on the scene presets with
# benchmarks/scene_constraints.py, which take theirs from here, as do the studio's scene card and
# the timeline). The guidance's early exit watches keyframes and constraint hinges, not bones, so a
# body keyed into a pose the walking prior does not make is met by stretching the unkeyed bones:
# * sit: bone weight 30 (the spine between the keyed head height and the lowered pelvis), 400
#   iterations on the last step and polish smoothness 1.0 on the keyed joints (the chair preset:
#   pelvis sinking ~0.5 m/s instead of 1.1 m/s, knees ~80 degrees, feet no longer walking in the
#   air; a studio sit with the defaults: contact error ~14 cm, bone CV ~19 %);
# * stand (a foot on a tread): bone weight 30 (stairs: bone CV 17 -> 3-6 %, contact 11 -> 3 cm);
# * touch: the defaults (the armrest preset meets its wrist within 1.3 cm with them).
CONTACT_GUIDANCE: dict[str, dict[str, float | int]] = {
    "sit": {"guidance_iters_late": 400, "guidance_bone_weight": 30.0, "guidance_polish_accel": 1.0},
    "stand": {"guidance_bone_weight": 30.0},
    "touch": {},
}
_KEYS = ("type", "at", "frames", "time", "every", "joint", "facing_deg", "descent_s")


def hold_frames(first: int, last: int, every: int = 2) -> list[int]:
    """``first, first + every, ...`` and always ``last``."""
    if last < first:
        raise ValueError(f"frames: the end {last} comes before the start {first}")
    if every < 1:
        raise ValueError(f"every: must be at least 1, got {every}")
    out = list(range(first, last + 1, every))
    return out if out[-1] == last else out + [last]


def _round(p: Sequence[float | None]) -> list[float | None]:
    return [None if v is None else round(float(v), 4) for v in p]


def _ease(s: float) -> float:
    """Smoothstep: 0 → 1 with zero speed at both ends."""
    return s * s * (3.0 - 2.0 * s)


def sit_on(scene: Any, x: float, z: float, frames: Sequence[int], facing_deg: float | None = None,
           descent_frames: int | None = None, every: int = 2) -> dict[str, list[list[float | None]]]:
    """Pelvis on the seat under (x, z) over ``frames``, after a descent of ``descent_frames``
    (default ``SIT_DESCENT_SECONDS``; cut short at frame 0; 0 = none) onto it, keyed every
    ``every`` frames.

    ``facing_deg`` (yaw from +z towards +x: the way the seated person looks) adds the knees and
    the planted feet of the seated pose, and makes the descent start standing in front of the
    seat; without it the descent keys the pelvis height only. ValueError when there is no seat."""
    hit = scene.surface_below(x, z)
    if hit is None:
        raise ValueError(f"sit: there is nothing to sit on at x {x:g}, z {z:g} m")
    frames = [int(f) for f in frames]
    first = min(frames)
    if descent_frames is None:
        descent_frames = int(round(SIT_DESCENT_SECONDS * FPS))
    descent = max(0, min(int(descent_frames), first))
    # keyed every ``every`` frames as the hold, always the standing start; never a seated frame
    path = [f for f in hold_frames(first - descent, first - 1, every) if f not in frames] if descent else []
    pelvis = hit.point + np.array([0.0, SIT_PELVIS_OFFSET, 0.0])
    out: dict[str, list[list[float | None]]] = {"pelvis": []}
    if facing_deg is None:
        stand_y = SIT_START_PELVIS_HEIGHT
        for f in path:
            e = _ease((f - (first - descent)) / descent)
            out["pelvis"].append([f, None, round(stand_y + e * (pelvis[1] - stand_y), 4), None])
        out["pelvis"] += [[f, *_round(pelvis)] for f in frames]
        return out
    a = math.radians(float(facing_deg))
    fwd, left = np.array([math.sin(a), 0.0, math.cos(a)]), np.array([math.cos(a), 0.0, -math.sin(a)])
    feet = {}
    for name, side in (("left_foot", 1.0), ("right_foot", -1.0)):
        spot = pelvis + SIT_FOOT_FORWARD * fwd + side * SIT_FOOT_HALF_WIDTH * left
        ground = scene.surface_below(float(spot[0]), float(spot[2]), y_from=float(hit.point[1]) - 0.05)
        feet[name] = np.array([spot[0], (ground.point[1] if ground is not None else 0.0) + STAND_FOOT_OFFSET, spot[2]])
    floor = min(p[1] for p in feet.values()) - STAND_FOOT_OFFSET
    stand = pelvis + SIT_STAND_FORWARD * fwd
    stand[1] = floor + SIT_START_PELVIS_HEIGHT
    for f in path:
        e = _ease((f - (first - descent)) / descent)
        out["pelvis"].append([f, *_round(stand + e * (pelvis - stand))])
    out["pelvis"] += [[f, *_round(pelvis)] for f in frames]
    for name, side in (("left_knee", 1.0), ("right_knee", -1.0)):
        knee = pelvis + SIT_KNEE_FORWARD * fwd + side * SIT_KNEE_HALF_WIDTH * left - [0.0, SIT_KNEE_DROP, 0.0]
        # on the way down the knees keep about their standing height (keyed in height only: where
        # they go forward follows from the keyed hips and feet and the bones' lengths)
        stand_y = floor + SIT_STAND_KNEE_HEIGHT
        out[name] = [[f, None, round(stand_y + _ease((f - (first - descent)) / descent) * (knee[1] - stand_y), 4),
                      None] for f in path] + [[f, *_round(knee)] for f in frames]
    standing_on = sorted(set(path) | set(frames))
    # The head's height (y only): the trunk leans forward on the way down and sits upright. Our
    # walking prior otherwise keeps the head near standing height over the lowered pelvis
    # (measured: the head 10 cm too high, spine bones +15-35 %; the scene preset's stronger
    # guidance_bone_weight then pulls the spine down to its lengths).
    height = {f: row[2] for f, row in zip([r[0] for r in out["pelvis"]], out["pelvis"])}

    def lean(f: int) -> float:
        if f >= first:
            return SIT_LEAN_DEG
        s = (f - (first - descent)) / descent
        return SIT_LEAN_DEG * _ease(s) + SIT_DESCENT_LEAN_DEG * math.sin(math.pi * s)
    out["head"] = [[f, None, round(height[f] + HEAD_ABOVE_PELVIS * math.cos(math.radians(lean(f))), 4), None]
                   for f in standing_on]
    for name, spot in feet.items():      # planted from the start of the descent on
        out[name] = [[f, *_round(spot)] for f in standing_on]
    # The hips turn the body out of the chair: our walking prior reaches the seat facing it
    # and, with the pelvis alone keyed, sits down the wrong way round (measured: hips facing the
    # backrest, legs crossed to the keyed knees and feet).
    rows = {f: row for f, row in zip([r[0] for r in out["pelvis"]], out["pelvis"])}
    for name, side in (("left_hip", 1.0), ("right_hip", -1.0)):
        off = side * HIP_OFFSET[0] * left + np.array([0.0, HIP_OFFSET[1], 0.0])
        out[name] = [[f, *_round(np.array(rows[f][1:]) + off)] for f in standing_on]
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


def parse_contacts(contacts: Any, length: int, where: str = "contacts") -> list[dict[str, Any]]:
    """Validate the ``"contacts"`` list of a motion of ``length`` frames without a scene (the
    surfaces are found by :func:`contact_keyframes`): every contact as ``{"type", "at", "frames":
    [first, last], "every"}`` plus its ``"joint"`` (stand / touch) or ``"facing_deg"`` and
    ``"descent_s"`` (sit), times turned into frames. ValueError naming the field
    (``contacts[1].at: ...``)."""
    if not isinstance(contacts, Sequence) or isinstance(contacts, str):
        raise ValueError(f"{where}: must be a list of contacts")
    out = []
    for i, c in enumerate(contacts):
        at_ = f"{where}[{i}]"
        if not isinstance(c, Mapping):
            raise ValueError(f"{at_}: a contact must be an object")
        unknown = [k for k in c if k not in _KEYS]
        if unknown:
            raise ValueError(f"{at_}: unknown field(s) {', '.join(map(str, unknown))}; expected {', '.join(_KEYS)}")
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
        row: dict[str, Any] = {"type": kind, "at": point, "frames": [first, last], "every": every}
        if kind == "sit":
            if "joint" in c:
                raise ValueError(f"{at_}.joint: a sit keys the pelvis, knees, hips, feet and head")
            descent = c.get("descent_s", SIT_DESCENT_SECONDS)
            if isinstance(descent, bool) or not isinstance(descent, (int, float)) or not 0 <= descent <= 5:
                raise ValueError(f"{at_}.descent_s: must be 0..5 seconds, got {descent!r}")
            row["descent_s"] = float(descent)
            row["facing_deg"] = None if c.get("facing_deg") is None else _num(c["facing_deg"], f"{at_}.facing_deg")
        else:
            for key in ("descent_s", "facing_deg"):
                if key in c:
                    raise ValueError(f"{at_}.{key}: only a sit has a {'descent' if key == 'descent_s' else 'facing'}")
            try:
                row["joint"] = JOINT_NAMES[joint_index(c.get("joint", "left_foot" if kind == "stand" else "right_wrist"))]
            except ValueError as err:
                raise ValueError(f"{at_}.joint: {err}") from None
        out.append(row)
    return out


def contact_keyframes(scene: Any, contacts: Any, length: int, where: str = "contacts"
                      ) -> dict[str, list[list[float]]]:
    """The ``"contacts"`` list → control ``"joints"`` (one keyframe list per joint, frames sorted).

    Contact: ``{"type": "sit" | "stand" | "touch", "at": [x, z] | [x, y, z] (touch),
    "frames": [first, last] | "time": [s0, s1], "every": 2, "joint": (stand / touch),
    "facing_deg": (sit), "descent_s": (sit, default ``SIT_DESCENT_SECONDS``)}``: a sit's frames
    are the seated ones, its descent comes before them. ValueError naming the field
    (``contacts[1].at: ...``), as :func:`parse_contacts`, or the contact (nothing to sit on).
    """
    merged: dict[str, dict[int, list[float]]] = {}
    for i, c in enumerate(parse_contacts(contacts, length, where)):
        at_ = f"{where}[{i}]"
        frames = hold_frames(c["frames"][0], c["frames"][1], c["every"])
        point = c["at"]
        try:
            if c["type"] == "sit":
                keys = sit_on(scene, point[0], point[1], frames, c["facing_deg"], int(round(c["descent_s"] * FPS)),
                              c["every"])
            elif c["type"] == "stand":
                keys = stand_on(scene, point[0], point[1], frames, c["joint"])
            else:
                keys = touch(scene, point, frames, c["joint"])
        except ValueError as err:
            raise ValueError(f"{at_}: {err}") from None
        for name, rows in keys.items():
            slot = merged.setdefault(name, {})
            for row in rows:
                if row[0] in slot:
                    raise ValueError(f"{at_}: {name} frame {row[0]} is already keyed by an earlier contact")
                slot[row[0]] = row
    return {name: [slot[f] for f in sorted(slot)] for name, slot in merged.items()}


def contact_guidance(kinds: Iterable[str], preset: str | None = None) -> dict[str, float | int]:
    """The ``generate`` guidance overrides a motion with contacts of these ``kinds`` needs: the
    :data:`CONTACT_GUIDANCE` of each kind, the larger value where two kinds set the same one.

    With a sampling ``preset`` named: none when its guidance rule does not take them all (the
    ``paper`` preset's official rule has no bone term and stays the official method exactly)."""
    out: dict[str, float | int] = {}
    for kind in kinds:
        if kind not in CONTACT_GUIDANCE:
            raise ValueError(f"contact type: must be one of {', '.join(CONTACT_TYPES)}, got {kind!r}")
        for key, value in CONTACT_GUIDANCE[kind].items():
            out[key] = max(out.get(key, value), value)
    if out and preset is not None:
        from omni.sampling import SAMPLING_PRESETS

        try:
            SAMPLING_PRESETS[preset].with_overrides(**out)
        except (KeyError, ValueError):   # a preset generate() refuses anyway, or a rule without these fields
            return {}
    return out
