"""Long motions from a timeline of prompts: up to 60 s, generated window by window.

    from omni.long_motion import Timeline, generate_long
    tl = Timeline.from_json({"segments": [
        {"prompt": "a person walks forward", "seconds": 10},
        {"prompt": "a person waves the right hand", "seconds": 8},
        {"prompt": "a person walks in a circle", "seconds": 12,
         "control": {"joints": {"pelvis": [{"time": 11.9, "x": 0.0, "z": 0.0}]}}}]})
    res = generate_long(pipe, tl, seed=0, preset="fast")
    res.joints          # (1, 600, 22, 3) metres, world frame; res.seams: the join report

Timeline JSON (validated like a control spec; every error names its field)::

    {"segments": [{"prompt": str (≤ 500 chars), "seconds": s | "frames": n | "end": s,
                   "start": s (optional: must equal the previous segment's end),
                   "control": {"joints": ..., "constraints": ..., "contacts": ...} (optional, times local
                               to the segment),
                   "probe": action label (optional, omni.eval.probes: checked on the segment)}, ...],
     "joints": {...}, "constraints": [...],  # optional, global time (as omni.control / omni.constraints)
     "contacts": [...],                      # optional, global time (omni.scene_contacts: sit / stand /
                                             # touch on the scene's surfaces; generate_long needs a scene)
     "overlap_seconds": 1.0, "continuity": "all" | "controllable" | "pelvis"}   # optional

Segments are contiguous, at least ``MIN_SEGMENT_FRAMES`` long, ``MAX_TOTAL_FRAMES`` (60 s) in all.

How (measured in ``benchmarks/long_motion.py``, numbers in ``docs/results/long_motion.json``):
each segment's frames are cut into **windows** of about equal length (at most 196 frames),
generated one after the other by :meth:`omni.pipeline.OmniControlPipeline.generate` with the
segment's prompt. A window after the first starts ``overlap`` frames *before* its new frames:
those overlap frames are the motion made so far, given as dense keyframes on the
``continuity`` joints (all axes; ``keyed_share`` of them), so the network's hint branch and
spatial guidance make the window continue it. Every window is generated in its own frame —
the model always starts at the x–z origin facing +z — and placed in the world by a yaw +
translation (:class:`omni.constraints.WorldTransform`) that puts the window's frame 0 on the
motion's pelvis and heading at that frame: the root trajectory and the heading carry across.
Each window is generated ``lookahead`` frames past its end and those are dropped (a clip's last
frames are its least reliable, and the next window starts from them); keyframes in the
lookahead already steer it. The timeline's keyframes are moved into each window's frame (a
keyframe on only one of x / z cannot be rotated into a single axis and becomes an equality
constraint in the world); constraints and scenes are evaluated in the world through the same
transform. A contact becomes keyframes on the scene's surfaces when the run starts, and the windows
that hold its keyframes run with the guidance its kind needs (``omni.scene_contacts.contact_guidance``,
the settings of the scene presets). Over the overlap the new window is cross-faded in (smoothstep weights), and a light
low-pass (``seam_sigma``) is blended in around each join, away from keyframes: where the keyed
overlap ends the window leaves a kink that the model damps out over a few frames.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from omni.constraints import (Constraint, ConstraintSet, WorldTransform, coerce_constraints, constraint_conflicts,
                              parse_constraints)
from omni.control import ControlSpec, Keyframe, parse_joints
from omni.motion import skeleton as sk
from omni.motion.representation import facing_yaw

__all__ = ["Segment", "Timeline", "Window", "LongMotionResult", "generate_long", "plan_windows", "seam_report",
           "validate_timeline", "MAX_TOTAL_FRAMES", "MIN_SEGMENT_FRAMES", "DEFAULT_OVERLAP_FRAMES",
           "CONTINUITY_JOINTS"]

MAX_TOTAL_FRAMES: int = 60 * sk.FPS        # 60 s
MIN_SEGMENT_FRAMES: int = sk.MIN_FRAMES    # 1.2 s: the shortest motion the model makes
MAX_SEGMENTS: int = 32
MAX_PROMPT_CHARS: int = 500                # as the studio
DEFAULT_OVERLAP_FRAMES: int = 40           # 2 s (benchmarks/long_motion.py: the smoothest joins)
MIN_OVERLAP_FRAMES, MAX_OVERLAP_FRAMES = 2, 60
DEFAULT_CONTINUITY: str = "all"
DEFAULT_KEYED_SHARE: float = 1.0           # share of an overlap that is keyed (the rest only cross-faded)
DEFAULT_LOOKAHEAD_FRAMES: int = 10         # generated past a window's end and dropped: a clip's last frames
                                           # are its least reliable, and the next window starts from them
MAX_LOOKAHEAD_FRAMES = 60
DEFAULT_SEAM_SIGMA: float = 2.0            # frames: low-pass blended in around each join (0 = off)
CONTINUITY_JOINTS: dict[str, tuple[int, ...]] = {
    "all": tuple(range(sk.NUM_JOINTS)),
    "controllable": sk.CONTROLLABLE_JOINTS,
    "pelvis": (0,),
}
SEAM_RADIUS: int = 10                      # frames either side of a join
SEAM_TARGET: float = 1.3                   # seam / inside ratio the issue asks for
_TOP_KEYS = ("segments", "joints", "constraints", "contacts", "overlap_seconds", "continuity", "meta")
_CONTROL_KEYS = ("joints", "constraints", "contacts")
_SEGMENT_KEYS = ("prompt", "seconds", "frames", "start", "end", "control", "probe")


# ---------------------------------------------------------------------------- the timeline
@dataclass(frozen=True)
class Segment:
    """One prompt over ``frames`` frames starting at global frame ``start``."""
    prompt: str
    start: int
    frames: int
    probe: str | None = None

    @property
    def end(self) -> int:
        return self.start + self.frames


@dataclass(frozen=True)
class Timeline:
    """Validated timeline: segments, global keyframes (joint → keyframes, global frames), global
    constraints and contacts (``omni.scene_contacts.parse_contacts`` rows, global frames; segment
    controls already shifted into global time)."""
    segments: tuple[Segment, ...]
    joints: Mapping[str, tuple[Keyframe, ...]] = field(default_factory=dict)
    constraints: tuple[Constraint, ...] = ()
    overlap: int = DEFAULT_OVERLAP_FRAMES
    continuity: str = DEFAULT_CONTINUITY
    contacts: tuple[Mapping[str, Any], ...] = ()

    @property
    def total_frames(self) -> int:
        return self.segments[-1].end

    @property
    def joins(self) -> list[int]:
        """Global frames where one segment ends and the next begins."""
        return [s.start for s in self.segments[1:]]

    @classmethod
    def from_json(cls, obj: Any) -> "Timeline":
        """Parse a dict, JSON text or a path (or return a Timeline as is); ValueError naming fields."""
        if isinstance(obj, Timeline):
            return obj
        tl, errors = _parse(obj)
        if errors:
            raise ValueError("; ".join(errors))
        return tl

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"segments": [{"prompt": s.prompt, "start": s.start / sk.FPS, "seconds": s.frames / sk.FPS,
                                             **({"probe": s.probe} if s.probe else {})} for s in self.segments],
                               "joints": {n: [k.to_json() for k in kfs] for n, kfs in self.joints.items()},
                               "overlap_seconds": self.overlap / sk.FPS, "continuity": self.continuity}
        if self.constraints:
            out["constraints"] = [c.to_json() for c in self.constraints]
        if self.contacts:
            out["contacts"] = [{k: v for k, v in c.items() if v is not None} for c in self.contacts]
        return out

    def with_contact_keys(self, scene: Any) -> tuple["Timeline", list[tuple[str, int, int]]]:
        """The timeline with its contacts placed on ``scene``'s surfaces as keyframes, and each
        contact's ``(type, first keyed frame, last keyed frame)`` (a sit's descent included).
        ValueError naming the contact (nothing to sit on there, a frame keyed twice)."""
        from omni.scene_contacts import contact_keyframes

        if not self.contacts:
            return self, []
        if scene is None:
            raise ValueError("contacts: a contact needs a scene (its surfaces place the keyframes)")
        joints = {name: {k.frame: k for k in kfs} for name, kfs in self.joints.items()}
        spans = []
        for i, c in enumerate(self.contacts):
            keys = contact_keyframes(scene, [c], self.total_frames, where=f"contacts[{i}]")
            frames = [row[0] for rows in keys.values() for row in rows]
            spans.append((c["type"], min(frames), max(frames)))
            for name, rows in keys.items():
                slot = joints.setdefault(name, {})
                for f, x, y, z in rows:
                    if f in slot:
                        raise ValueError(f"contacts[{i}]: {name} frame {f} is already keyed (by the timeline's "
                                         f"keyframes or an earlier contact)")
                    slot[f] = Keyframe(frame=f, x=x, y=y, z=z)
        keyed = {name: tuple(slot[f] for f in sorted(slot)) for name, slot in joints.items()}
        return replace(self, joints=keyed), spans

    def targets(self) -> tuple[np.ndarray, np.ndarray]:
        """Global ``(target [T, 22, 3] metres, mask [T, 22, 3] bool)``."""
        spec = ControlSpec(joints=self.joints)
        n = self.total_frames
        target = np.zeros((n, sk.NUM_JOINTS, 3), np.float32)
        mask = np.zeros((n, sk.NUM_JOINTS, 3), bool)
        for row in spec.keyframes():
            for a, v in enumerate(row["target"]):
                if v is not None:
                    target[row["frame"], row["joint_index"], a] = v
                    mask[row["frame"], row["joint_index"], a] = True
        return target, mask


def _load(obj: Any) -> tuple[Any, list[str]]:
    if isinstance(obj, Mapping):
        return obj, []
    if isinstance(obj, Path) or (isinstance(obj, str) and obj.strip()[:1] != "{"):
        path = Path(str(obj))
        try:
            if len(str(obj)) > 4096 or not path.is_file():
                raise ValueError("not a file")
            if path.stat().st_size > 4 * 2**20:
                return None, [f"timeline: {path.name} is larger than 4 MB"]
            obj = path.read_text(encoding="utf-8")
        except (OSError, ValueError):
            return None, [f"timeline: {str(obj)[:80]!r} is neither JSON nor an existing file (readable, UTF-8)"]
    if not isinstance(obj, str):
        return None, [f"timeline: expected a JSON object, string or path, got {type(obj).__name__}"]
    try:
        return json.loads(obj), []
    except json.JSONDecodeError as err:
        return None, [f"timeline: malformed JSON at line {err.lineno} column {err.colno}: {err.msg}"]
    except RecursionError:   # '{"a": [[[[...' 100 000 deep: the decoder's recursion, as omni.control
        return None, ["timeline: JSON is nested too deeply"]


def _seconds(v: Any, where: str, errors: list[str]) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        errors.append(f"{where}: must be a number of seconds, got {v!r}")
        return None
    return float(v)


def _parse_segment(raw: Any, where: str, start: int, errors: list[str]) -> tuple[Segment | None, Any]:
    if not isinstance(raw, Mapping):
        errors.append(f"{where}: a segment must be an object with a prompt and a duration, got {raw!r}")
        return None, None
    before = len(errors)
    unknown = [k for k in raw if k not in _SEGMENT_KEYS]
    if unknown:
        errors.append(f"{where}: unknown field(s) {', '.join(map(str, unknown))}; expected {', '.join(_SEGMENT_KEYS)}")
    prompt = raw.get("prompt")
    if not isinstance(prompt, str):
        errors.append(f"{where}.prompt: must be text, got {type(prompt).__name__}")
    elif len(prompt) > MAX_PROMPT_CHARS:
        errors.append(f"{where}.prompt: {len(prompt)} characters is more than {MAX_PROMPT_CHARS}")
    elif "\x00" in prompt:
        errors.append(f"{where}.prompt: contains a NUL character")
    if "start" in raw:
        s = _seconds(raw["start"], f"{where}.start", errors)
        if s is not None:
            f = int(round(s * sk.FPS))
            if f < start:
                errors.append(f"{where}.start: {s:g} s overlaps the previous segment, which ends at {start / sk.FPS:g} s")
            elif f > start:
                errors.append(f"{where}.start: {s:g} s leaves a gap after the previous segment, which ends at "
                              f"{start / sk.FPS:g} s (segments must be contiguous)")
    given = [k for k in ("seconds", "frames", "end") if k in raw]
    frames = None
    if len(given) != 1:
        errors.append(f"{where}: give exactly one of 'seconds', 'frames' or 'end'")
    elif given[0] == "frames":
        v = raw["frames"]
        if isinstance(v, bool) or not isinstance(v, int):
            errors.append(f"{where}.frames: must be a whole number of frames, got {v!r}")
        else:
            frames = v
    else:
        s = _seconds(raw[given[0]], f"{where}.{given[0]}", errors)
        if s is not None:
            frames = int(round(s * sk.FPS)) - (start if given[0] == "end" else 0)
    if frames is not None:
        if frames <= 0:
            errors.append(f"{where}: has zero or negative length ({frames / sk.FPS:g} s)")
        elif frames < MIN_SEGMENT_FRAMES:
            errors.append(f"{where}: {frames / sk.FPS:g} s is shorter than the minimum {MIN_SEGMENT_FRAMES / sk.FPS:g} s")
    probe = raw.get("probe")
    if probe is not None:
        from omni.eval.probes import ACTION_LABELS

        if probe not in ACTION_LABELS:
            errors.append(f"{where}.probe: {probe!r} is not one of {', '.join(ACTION_LABELS)}")
    if len(errors) > before or frames is None:
        return None, None
    return Segment(prompt=prompt.strip(), start=start, frames=frames, probe=probe), raw.get("control")


def _parse(obj: Any) -> tuple[Timeline | None, list[str]]:
    data, errors = _load(obj)
    if errors:
        return None, errors
    if not isinstance(data, Mapping):
        return None, [f"timeline: expected a JSON object, got {type(data).__name__}"]
    errors += [f"{k}: unknown field; expected one of {', '.join(_TOP_KEYS)}" for k in data if k not in _TOP_KEYS]
    raw_segments = data.get("segments")
    if not isinstance(raw_segments, Sequence) or isinstance(raw_segments, str) or not raw_segments:
        return None, errors + ["segments: must be a non-empty list of segments"]
    if len(raw_segments) > MAX_SEGMENTS:
        return None, errors + [f"segments: {len(raw_segments)} segments is more than {MAX_SEGMENTS}"]
    segments: list[Segment] = []
    controls: list[tuple[int, Any]] = []
    start = 0
    for i, raw in enumerate(raw_segments):
        seg, control = _parse_segment(raw, f"segments[{i}]", start, errors)
        if seg is None:
            return None, errors      # later starts depend on this one's end
        segments.append(seg)
        controls.append((i, control))
        start = seg.end
    if start > MAX_TOTAL_FRAMES:
        errors.append(f"segments: {start / sk.FPS:g} s in all is more than the {MAX_TOTAL_FRAMES / sk.FPS:g} s limit")
        return None, errors
    n = start
    overlap = DEFAULT_OVERLAP_FRAMES
    if "overlap_seconds" in data:
        s = _seconds(data["overlap_seconds"], "overlap_seconds", errors)
        if s is not None:
            overlap = int(round(s * sk.FPS))
            if not MIN_OVERLAP_FRAMES <= overlap <= MAX_OVERLAP_FRAMES:
                errors.append(f"overlap_seconds: {s:g} s is outside {MIN_OVERLAP_FRAMES / sk.FPS:g}.."
                              f"{MAX_OVERLAP_FRAMES / sk.FPS:g} s")
    continuity = data.get("continuity", DEFAULT_CONTINUITY)
    if continuity not in CONTINUITY_JOINTS:
        errors.append(f"continuity: must be one of {', '.join(CONTINUITY_JOINTS)}, got {continuity!r}")
    joints = {name: {k.frame: (k, f"joints.{name}") for k in kfs}
              for name, kfs in parse_joints(data.get("joints", {}), n, errors).items()}
    constraints = list(_constraints_of(data.get("constraints"), n, "constraints", errors))
    contacts = list(_contacts_of(data.get("contacts"), n, "contacts", errors))
    labels = [f"constraints[{i}]" for i in range(len(constraints))]
    for i, control in controls:
        if control is None:
            continue
        seg, where = segments[i], f"segments[{i}].control"
        if not isinstance(control, Mapping):
            errors.append(f"{where}: must be an object with joints and / or constraints")
            continue
        extra = [k for k in control if k not in _CONTROL_KEYS]
        if extra:
            errors.append(f"{where}: unknown field(s) {', '.join(map(str, extra))}; expected {', '.join(_CONTROL_KEYS)}")
        for c in _contacts_of(control.get("contacts"), seg.frames, f"{where}.contacts", errors):
            contacts.append({**c, "frames": [c["frames"][0] + seg.start, c["frames"][1] + seg.start]})
        for name, kfs in parse_joints(control.get("joints", {}), seg.frames, errors, f"{where}.joints").items():
            slot = joints.setdefault(name, {})
            for k in kfs:
                g = Keyframe(frame=k.frame + seg.start, x=k.x, y=k.y, z=k.z)
                if g.frame in slot:
                    errors.append(f"{where}.joints.{name}: frame {g.frame} (global) is already keyed by "
                                  f"{slot[g.frame][1]}")
                    continue
                slot[g.frame] = (g, f"{where}.joints.{name}")
        for k, c in enumerate(_constraints_of(control.get("constraints"), seg.frames, f"{where}.constraints", errors)):
            last = seg.end - 1 if c.last is None else c.last + seg.start   # "to the end" of the segment
            constraints.append(replace(c, first=c.first + seg.start, last=last))
            labels.append(f"{where}.constraints[{k}]")
    if errors:
        return None, errors
    keyed = {name: tuple(slot[f][0] for f in sorted(slot)) for name, slot in joints.items()}
    rows = [{**row, "where": f"{joints[row['joint']][row['frame']][1]} frame {row['frame']}"}
            for row in ControlSpec(joints=keyed).keyframes()]
    errors += constraint_conflicts(rows, constraints, n, labels=labels)
    if errors:
        return None, errors
    return Timeline(segments=tuple(segments), joints=keyed, constraints=tuple(constraints), overlap=overlap,
                    continuity=continuity, contacts=tuple(contacts)), []


def _constraints_of(raw: Any, n: int, where: str, errors: list[str]) -> tuple[Constraint, ...]:
    return () if raw is None else parse_constraints(raw, n, errors, where)


def _contacts_of(raw: Any, n: int, where: str, errors: list[str]) -> list[dict[str, Any]]:
    from omni.scene_contacts import parse_contacts

    if raw is None:
        return []
    try:
        return parse_contacts(raw, n, where)
    except ValueError as err:
        errors.append(str(err))
        return []


def validate_timeline(obj: Any) -> list[str]:
    """Every validation error of a timeline (``[]`` when valid)."""
    return _parse(obj)[1]


# ---------------------------------------------------------------------------- windows
@dataclass(frozen=True)
class Window:
    """Frames ``start..end-1`` generated at once with one prompt; ``start..new-1`` are the overlap
    (the motion so far, as controls), ``new..end-1`` the frames it adds."""
    start: int
    new: int
    end: int
    segment: int
    prompt: str

    @property
    def length(self) -> int:
        return self.end - self.start

    @property
    def overlap(self) -> int:
        return self.new - self.start


def plan_windows(timeline: Timeline, overlap: int | None = None, window: int = sk.MAX_FRAMES) -> list[Window]:
    """Cut every segment into windows of ≤ ``window`` frames (overlap included), each with the
    segment's prompt: as few pieces as fit, all of about the same length (so no window is a
    sliver that must turn towards a keyframe it could not see coming). A piece too short for the
    model borrows more overlap."""
    ov = timeline.overlap if overlap is None else int(overlap)
    out: list[Window] = []
    for k, seg in enumerate(timeline.segments):
        first_cap = window if seg.start == 0 else window - min(ov, seg.start)
        cap = window - ov
        rest = max(seg.frames - first_cap, 0)
        pieces = 1 + math.ceil(rest / cap)
        size = math.ceil(seg.frames / pieces)
        p = seg.start
        while p < seg.end:
            o = 0 if p == 0 else min(ov, p)
            q = min(seg.end, p + size, p + window - o)
            if q - p + o < sk.MIN_FRAMES:               # too short for the model: more overlap
                o = min(p, sk.MIN_FRAMES - (q - p))
            out.append(Window(start=p - o, new=p, end=q, segment=k, prompt=seg.prompt))
            p = q
    return out


def heading_of(pose: np.ndarray) -> float:
    """Facing yaw (radians from +z towards +x) of one pose ``(22, 3)``."""
    return float(facing_yaw(pose))


def _smoothstep(n: int) -> np.ndarray:
    """``n`` weights rising from ~0 to ~1 (excluding the ends), smooth at both ends."""
    x = (np.arange(n) + 1.0) / (n + 1.0)
    return x * x * (3.0 - 2.0 * x)


# ---------------------------------------------------------------------------- the result
@dataclass
class LongMotionResult:
    """What :func:`generate_long` made. Arrays numpy; the fields a :class:`GenerationResult`
    has (joints, target, target_mask, keyframe_errors, metrics, settings, fps, length, text,
    control, constraint_report) mean the same here, over the whole timeline."""
    joints: np.ndarray                      # (1, T, 22, 3) world frame
    timeline: Timeline
    windows: list[Window]
    target: np.ndarray                      # (T, 22, 3)
    target_mask: np.ndarray
    keyframe_errors: list[list[dict[str, Any]]]
    metrics: list[dict[str, Any]]
    constraint_report: list[list[dict[str, Any]]]
    seams: dict[str, Any]
    probes: list[dict[str, Any]]
    settings: dict[str, Any]
    fps: int = sk.FPS
    control: Any = None

    @property
    def length(self) -> int:
        return int(self.joints.shape[1])

    @property
    def text(self) -> str:
        return " · ".join(s.prompt for s in self.timeline.segments)

    def to_json(self, indent: int | None = 2) -> str:
        from omni.pipeline import _json_default

        return json.dumps({"timeline": self.timeline.to_json(), "length": self.length, "fps": self.fps,
                           "windows": [w.__dict__ for w in self.windows], "keyframe_errors": self.keyframe_errors,
                           "metrics": self.metrics, "constraint_report": self.constraint_report,
                           "seams": self.seams, "probes": self.probes, "settings": self.settings},
                          indent=indent, default=_json_default)


# ---------------------------------------------------------------------------- generation
def _keyed_frames(w: Window, share: float) -> int:
    """How many of a window's overlap frames are keyed (the rest is only cross-faded)."""
    return 0 if not w.overlap else max(1, min(w.overlap, int(round(w.overlap * share))))


def _window_control(timeline: Timeline, motion: np.ndarray, w: Window, tf: WorldTransform,
                    target: np.ndarray, mask: np.ndarray, keyed: int, lookahead: int = 0
                    ) -> tuple[ControlSpec, list[Constraint]]:
    """The window's control in its own frame: the first ``keyed`` overlap frames on the
    continuity joints, then the timeline's keyframes of the new frames; single x / z keyframes
    become world equalities."""
    keys: dict[str, dict[int, Keyframe]] = {}
    continuity = CONTINUITY_JOINTS[timeline.continuity]
    if keyed:
        local = tf.invert(motion[w.start:w.start + keyed])           # (keyed, 22, 3)
        for j in continuity:
            name = sk.JOINT_NAMES[j]
            keys[name] = {f: Keyframe(f, *(float(v) for v in local[f, j])) for f in range(keyed)}
    equalities: list[Constraint] = []
    for g in range(w.new, min(w.end + lookahead, len(target))):   # keys in the lookahead steer early
        for j in np.nonzero(mask[g].any(-1))[0]:
            m, t = mask[g, j], target[g, j]
            f = g - w.start
            if m[0] != m[2]:          # one horizontal axis: no single local axis holds it
                a = 0 if m[0] else 2
                equalities += [Constraint(type=kind, joints=(int(j),), first=g, last=g, margin=0.0, axis=a,
                                          value=float(t[a])) for kind in ("above", "below")]
                m = np.array([False, m[1], False])
            if not m.any():
                continue
            p = tf.invert(np.where(m, t, 0.0)[None])[0]                # x, z rotate together; y is y
            keys.setdefault(sk.JOINT_NAMES[j], {})[f] = Keyframe(
                f, x=float(p[0]) if m[0] else None, y=float(t[1]) if m[1] else None, z=float(p[2]) if m[2] else None)
    spec = ControlSpec(joints={n: tuple(kf[f] for f in sorted(kf)) for n, kf in keys.items()})   # the window length (+ lookahead) is given to generate
    return spec, equalities


def generate_long(pipe: Any, timeline: Any, *, seed: int = 0, preset: str = "fast", steps: int | None = None,
                  scene: Any = None, constraints: Any = None, overlap: int | None = None,
                  continuity: str | None = None, keyed_share: float = DEFAULT_KEYED_SHARE,
                  lookahead: int = DEFAULT_LOOKAHEAD_FRAMES, seam_sigma: float = DEFAULT_SEAM_SIGMA,
                  progress: Callable[[int, int, np.ndarray], bool | None] | None = None,
                  should_stop: Callable[[], bool] | None = None, **overrides: Any) -> LongMotionResult:
    """Generate the whole ``timeline`` (a :class:`Timeline`, dict, JSON or path) as one motion.

    ``pipe``: an :class:`omni.pipeline.OmniControlPipeline` (its ``generate`` is the engine);
    ``scene``: an :class:`omni.scene.Scene` for ``no_penetration`` constraints and the timeline's
    contacts (placed on its surfaces; the windows holding a contact's keyframes get the guidance
    its kind needs, :func:`omni.scene_contacts.contact_guidance`); ``constraints``:
    more constraints in global time; ``overlap`` (frames) / ``continuity`` override the
    timeline's; ``progress(step, total, preview (1, T_so_far, 22, 3))`` runs once per denoising
    step over the whole run (``False`` cancels); ``should_stop`` as for ``generate``;
    ``overrides`` go to every window's ``generate`` (``cfg_scale``, ``guidance_*``, ...).
    """
    from omni.pipeline import OmniControlPipeline
    from omni.sampling import SAMPLING_PRESETS

    tl = Timeline.from_json(timeline)
    if overlap is not None:
        if isinstance(overlap, bool) or not isinstance(overlap, int) or not MIN_OVERLAP_FRAMES <= overlap <= MAX_OVERLAP_FRAMES:
            raise ValueError(f"overlap: must be {MIN_OVERLAP_FRAMES}..{MAX_OVERLAP_FRAMES} frames, got {overlap!r}")
        tl = replace(tl, overlap=overlap)
    if continuity is not None:
        if continuity not in CONTINUITY_JOINTS:
            raise ValueError(f"continuity: must be one of {', '.join(CONTINUITY_JOINTS)}, got {continuity!r}")
        tl = replace(tl, continuity=continuity)
    if progress is not None and not callable(progress):
        raise ValueError("progress: must be callable(step, total, preview_joints) or None")
    if isinstance(keyed_share, bool) or not isinstance(keyed_share, (int, float)) or not 0 < keyed_share <= 1:
        raise ValueError(f"keyed_share: must be in (0, 1], got {keyed_share!r}")
    if isinstance(seam_sigma, bool) or not isinstance(seam_sigma, (int, float)) or not 0 <= seam_sigma <= 10:
        raise ValueError(f"seam_sigma: must be 0..10 frames, got {seam_sigma!r}")
    if isinstance(lookahead, bool) or not isinstance(lookahead, int) or not 0 <= lookahead <= MAX_LOOKAHEAD_FRAMES:
        raise ValueError(f"lookahead: must be 0..{MAX_LOOKAHEAD_FRAMES} frames, got {lookahead!r}")
    if "num_samples" in overrides or "length" in overrides or "control" in overrides:
        raise ValueError("num_samples / length / control: a timeline makes one motion; its segments set the "
                         "length and its joints / constraints the control")
    from omni.scene_contacts import contact_guidance

    tl, contact_spans = tl.with_contact_keys(scene)
    n = tl.total_frames
    extra = coerce_constraints(constraints, n) if constraints is not None else ()
    cset = ConstraintSet.gather(list(tl.constraints) + list(extra), scene=scene) if (tl.constraints or extra) else None
    if cset is not None:
        cset.check_length(n)
        conflicts = cset.scene_conflicts(ControlSpec(joints=tl.joints).keyframes())
        if conflicts:
            raise ValueError("; ".join(conflicts))
    target, mask = tl.targets()
    windows = plan_windows(tl, window=sk.MAX_FRAMES - lookahead)
    motion = np.zeros((n, sk.NUM_JOINTS, 3), np.float64)
    per_window: list[dict[str, Any]] = []
    state = {"done": 0, "total": 0, "window_total": 0}   # denoising steps over the whole run
    t0 = time.perf_counter()
    for wi, w in enumerate(windows):
        if w.overlap == 0:
            tf = WorldTransform.identity()
        else:
            anchor = motion[w.start]
            tf = WorldTransform.from_heading(heading_of(anchor), (anchor[0, 0], 0.0, anchor[0, 2]))
        keyed = _keyed_frames(w, keyed_share)
        spec, equalities = _window_control(tl, motion, w, tf, target, mask, keyed, lookahead)
        window_set = None
        if cset is not None or equalities:
            base = cset if cset is not None else ConstraintSet((), scene=scene)
            window_set = ConstraintSet.gather(base, equalities).placed(w.start, tf, n)

        def on_step(step: int, total: int, preview: np.ndarray, _w: Window = w, _tf: WorldTransform = tf) -> Any:
            state["window_total"] = total
            if state["total"] == 0:   # every window runs the same sampler: len(windows) × its steps
                state["total"] = total * len(windows)
            if progress is None:
                return None
            so_far = np.concatenate([motion[:_w.start], _tf.apply(preview[0][:_w.length])], 0)[None].astype(np.float32)
            return progress(state["done"] + step, state["total"], so_far)

        kinds = [kind for kind, a, b in contact_spans if a < w.end + lookahead and b >= w.start]
        guidance = contact_guidance(kinds, preset)
        options = {**guidance, **overrides}     # a sit / stand in this window: the scene presets' guidance
        preset_init = SAMPLING_PRESETS[preset].init if preset in SAMPLING_PRESETS else None  # generate() names a bad preset
        if w.overlap and options.get("init", preset_init) != "noise":
            # a continuation's overlap keys say where the motion has been, not what to do next:
            # the prompt alone picks its retrieval start (measured: the control's fit picked a
            # dance for "walking" and lost the segment probes, benchmarks/long_motion.py)
            options.setdefault("init_fit", False)
        res = pipe.generate(w.prompt, control=spec if spec.joints else None, length=w.length + lookahead,
                            seed=int(seed) + wi, num_samples=1, preset=preset, steps=steps,
                            progress=on_step, should_stop=should_stop, constraints=window_set, **options)
        state["done"] += state["window_total"]
        world = tf.apply(res.joints[0, :w.length].astype(np.float64))   # the lookahead is dropped
        overlap_error = None
        if w.overlap:
            old = motion[w.start:w.new]
            overlap_error = float(np.linalg.norm(world[:keyed] - old[:keyed], axis=-1).mean())
            # Keep the keyed frames (met to the tolerance), fade the new window in over the free rest:
            # both continue the same state, and the kink where the keys end is under a ~0 weight.
            a = np.zeros((w.overlap, 1, 1))
            a[keyed:, 0, 0] = _smoothstep(w.overlap - keyed)
            motion[w.start:w.new] = (1.0 - a) * old + a * world[:w.overlap]
        motion[w.new:w.end] = world[w.overlap:]
        per_window.append({"window": wi, "frames": [w.start, w.end], "new": w.new, "segment": w.segment,
                           "overlap_error_m": overlap_error, "contact_guidance": guidance,
                           "guidance_iterations": res.settings.get("guidance_iterations", 0),
                           "seconds": res.settings.get("timing", {}).get("total_s")})
    joins = [w.new for w in windows if w.overlap]
    if seam_sigma > 0:
        motion = smooth_seams(motion, joins, mask, seam_sigma)
    joints = motion.astype(np.float32)[None]
    kf_errors, metrics = OmniControlPipeline._control_report(joints, target, mask, None)  # the pipeline's report
    report: list[list[dict[str, Any]]] = []
    if cset is not None:
        from omni.constraints import summary_metrics

        report = cset.report(joints)
        metrics[0].update(summary_metrics(report[0]))
    seams = seam_report(joints[0], joins, segment_joins=tl.joins)
    probes = segment_probes(joints[0], tl)
    settings = {"preset": preset, "seed": int(seed), "steps": steps, "overlap_frames": tl.overlap,
                "keyed_share": float(keyed_share), "lookahead_frames": lookahead, "seam_sigma": float(seam_sigma),
                "continuity": tl.continuity, "windows": per_window, "length": n,
                "timing": {"total_s": round(time.perf_counter() - t0, 3)},
                **({"scene": getattr(scene, "name", "scene")} if scene is not None else {}),
                **({"contacts": [dict(c) for c in tl.contacts]} if tl.contacts else {}),
                **({"constraints": cset.to_json()} if cset is not None else {})}
    return LongMotionResult(joints=joints, timeline=tl, windows=windows, target=target, target_mask=mask,
                            keyframe_errors=kf_errors, metrics=metrics, constraint_report=report, seams=seams,
                            probes=probes, settings=settings)


# ---------------------------------------------------------------------------- seams
def smooth_seams(motion: np.ndarray, joins: Sequence[int], mask: np.ndarray, sigma: float,
                 radius: int = SEAM_RADIUS) -> np.ndarray:
    """``motion (T, 22, 3)`` with a Gaussian low-pass (``sigma`` frames) blended in around each
    join: full weight within ``radius / 2`` frames, a cosine taper to none at ``1.5 · radius``.
    A window leaves its own dynamics where its keyed overlap ends (a kink the model then damps
    out over a few frames); the low-pass removes it. Bones keep their lengths (the smoothed bone
    directions are chained from the pelvis with the original lengths), and joints keep their
    keyframes (``mask`` ``(T, 22, 3)``: the weight falls to 0 at a keyframe of that joint,
    Gaussian, 2 frames)."""
    from scipy.ndimage import gaussian_filter1d

    t = np.arange(len(motion))
    weight = np.zeros(len(motion))
    for g in joins:
        d = np.abs(t - g)
        w = np.where(d <= radius / 2, 1.0, 0.5 * (1 + np.cos(np.pi * np.clip((d - radius / 2) / radius, 0, 1))))
        weight = np.maximum(weight, w)
    keyed = mask.any(-1)                                                  # (T, 22)
    near = np.zeros(keyed.shape)
    for j in np.nonzero(keyed.any(0))[0]:
        frames = np.nonzero(keyed[:, j])[0]
        dist = np.abs(t[:, None] - frames[None]).min(1)
        near[:, j] = np.exp(-0.5 * (dist / 2.0) ** 2)
    w = (weight[:, None] * (1.0 - near))[..., None]                       # (T, 22, 1)
    low = gaussian_filter1d(motion, sigma, axis=0, mode="nearest")
    blended = motion + w * (low - motion)
    # Averaging positions shortens a limb that swings; keep every bone's length: walk the chain
    # from the pelvis with the smoothed bone directions and the original lengths.
    out = blended.copy()
    for j in range(1, sk.NUM_JOINTS):
        p = sk.PARENTS[j]
        d = blended[:, j] - blended[:, p]
        length = np.linalg.norm(motion[:, j] - motion[:, p], axis=-1, keepdims=True)
        out[:, j] = out[:, p] + d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9) * length
    k = near[..., None]                                                   # keyframed joints stay on target
    return k * motion + (1.0 - k) * out


def per_frame_acceleration(joints: np.ndarray, fps: int = sk.FPS) -> np.ndarray:
    """``(T,)`` m/s²: mean over joints of |p[t-1] − 2p[t] + p[t+1]|·fps² (NaN at both ends)."""
    j = np.asarray(joints, dtype=np.float64)
    out = np.full(j.shape[0], np.nan)
    out[1:-1] = np.linalg.norm(j[2:] - 2 * j[1:-1] + j[:-2], axis=-1).mean(-1) * fps * fps
    return out


def per_frame_skating(joints: np.ndarray, fps: int = sk.FPS, height: float = 0.05, speed: float = 0.5) -> np.ndarray:
    """``(T,)`` 0/1: frame t → t+1 skates (the official skating ratio's rule, per frame: a foot
    below ``height`` at t and t+1 sliding faster than ``speed``, also on its 5-frame average);
    NaN on the last frame. The mean over all frames is :func:`omni.eval.metrics.foot_skating_ratio`."""
    from scipy.ndimage import uniform_filter1d

    f = np.asarray(joints, dtype=np.float64)[:, list(sk.SKATING_JOINTS)]
    vel = np.linalg.norm(f[1:, :, [0, 2]] - f[:-1, :, [0, 2]], axis=-1) * fps
    avg = uniform_filter1d(vel, size=5, axis=0, mode="constant", origin=0)
    contact = (f[:-1, :, 1] < height) & (f[1:, :, 1] < height)
    out = np.full(f.shape[0], np.nan)
    out[:-1] = (contact & (vel > speed) & (avg > speed)).any(1)
    return out


def seam_report(joints: np.ndarray, joins: Sequence[int], radius: int = SEAM_RADIUS,
                segment_joins: Sequence[int] = ()) -> dict[str, Any]:
    """Acceleration and foot skating within ±``radius`` frames of each join vs everywhere else.

    ``joints (T, 22, 3)``; ``joins``: the frames where a window's new frames begin. Returns the
    means near the joins (``seam``) and away from them (``inside``), their ratios, whether each
    ratio is within :data:`SEAM_TARGET`, and the same per join. ``segment_joins`` are listed too
    (they are a subset of the window joins)."""
    accel = per_frame_acceleration(joints)
    skate = per_frame_skating(joints)
    t = len(accel)
    near = np.zeros(t, bool)
    per_join = []
    for g in joins:
        lo, hi = max(g - radius, 0), min(g + radius + 1, t)
        near[lo:hi] = True
        per_join.append({"frame": int(g), "segment_join": int(g) in set(segment_joins),
                         "accel_m_s2": _nanmean(accel[lo:hi]), "skating": _nanmean(skate[lo:hi])})
    inside = ~near

    def ratio(x: np.ndarray) -> tuple[float | None, float | None, float | None]:
        s, i = _nanmean(x[near]), _nanmean(x[inside])
        if s is None or i is None:
            return s, i, None
        if i == 0:
            return s, i, 1.0 if s == 0 else math.inf
        return s, i, s / i

    a_s, a_i, a_r = ratio(accel)
    s_s, s_i, s_r = ratio(skate)
    for row in per_join:
        row["accel_ratio"] = None if a_i in (None, 0) or row["accel_m_s2"] is None else row["accel_m_s2"] / a_i
    return {"radius_frames": radius, "target_ratio": SEAM_TARGET, "joins": [int(g) for g in joins],
            "accel_seam_m_s2": a_s, "accel_inside_m_s2": a_i, "accel_ratio": a_r,
            "skating_seam": s_s, "skating_inside": s_i, "skating_ratio": s_r,
            "accel_within_target": a_r is not None and a_r <= SEAM_TARGET,
            "skating_within_target": s_r is not None and s_r <= SEAM_TARGET,
            "per_join": per_join}


def _nanmean(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else None


def segment_probes(joints: np.ndarray, timeline: Timeline) -> list[dict[str, Any]]:
    """The prompt probe (:func:`omni.eval.probes.run_probe`) of every segment that names one."""
    from omni.eval.probes import run_probe

    out = []
    for i, seg in enumerate(timeline.segments):
        if seg.probe is None:
            continue
        res = run_probe(seg.probe, joints[seg.start:seg.end])
        out.append({"segment": i, "prompt": seg.prompt, **res.to_dict()})
    return out
