"""How to use an imported motion, in seconds: one typed, validated config for the CLI, API and studio.

    use = MotionUse.from_dict({"use": "follow", "joints": ["pelvis"], "axes": "xz",
                               "start": 0.0, "end": 6.0, "every": 5})
    control, edit = use.build(load_motion("walk.bvh"))    # edit is a MotionEdit for use="edit"

Fields (times in seconds of the imported motion at 20 fps; ``every`` / ``count`` / ``blend`` in
frames):

=============  ==========================================================================
use            ``follow`` | ``inbetween`` | ``edit``
joints         follow: joints to key (default pelvis); inbetween: joints of the poses (all)
axes           follow / inbetween: axes to key, a subset of ``xyz`` (``xz``: a ground path)
start, end     the part of the motion used (default: from 0, as long as the model allows)
every, count   follow: a keyframe every N frames, or N keyframes in all (the density)
at             follow: where that part starts in the new motion
times          inbetween: the poses' times (default: ``start`` and ``end``)
length         follow / inbetween: the new motion's length (default: just long enough;
               an in-between with a length spreads its poses over it)
window         edit: ``[from, to]`` seconds of the clip (relative to ``start``) to regenerate
keep_joints    edit: joints kept over the whole clip
blend          edit: frames over which each join is crossfaded (default 6)
retarget       put the motion on the model's skeleton first (default true)
=============  ==========================================================================
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Mapping

from omni.control import ControlSpec
from omni.control_from_motion import MotionEdit, edit_motion, follow_motion, inbetween_motion, motion_joints
from omni.motion import skeleton as sk

USES: tuple[str, ...] = ("follow", "inbetween", "edit")
_FIELDS = ("use", "joints", "axes", "start", "end", "every", "count", "at", "times", "length", "window",
           "keep_joints", "blend", "retarget")


def _frames(seconds: float) -> int:
    return int(round(seconds * sk.FPS))


@dataclass(frozen=True)
class MotionUse:
    """One use of a motion (see the module docstring for the fields)."""
    use: str
    joints: tuple[str, ...] | None = None
    axes: str = "xyz"
    start: float = 0.0
    end: float | None = None
    every: int = 1
    count: int | None = None
    at: float = 0.0
    times: tuple[float, ...] | None = None
    length: float | None = None
    window: tuple[float, float] | None = None
    keep_joints: tuple[str, ...] = ()
    blend: int = 6
    retarget: bool = True

    # ------------------------------------------------------------------ parsing
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "MotionUse":
        """Validate a JSON-like dict; ``ValueError`` naming the field (``motion_use.window: ...``)."""
        if not isinstance(data, Mapping):
            raise ValueError(f"motion_use: expected an object, got {type(data).__name__}")
        unknown = [k for k in data if k not in _FIELDS]
        if unknown:
            raise ValueError(f"motion_use.{unknown[0]}: unknown field; expected {', '.join(_FIELDS)}")
        use = data.get("use")
        if use not in USES:
            raise ValueError(f"motion_use.use: must be one of {', '.join(USES)}, got {use!r}")

        def seconds(name: str, value: Any, allow_none: bool = True) -> float | None:
            if value is None and allow_none:
                return None
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"motion_use.{name}: must be a non-negative number of seconds, got {value!r}")
            return float(value)

        def whole(name: str, value: Any, lo: int, allow_none: bool = False) -> int | None:
            if value is None and allow_none:
                return None
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            if isinstance(value, bool) or not isinstance(value, int) or value < lo:
                raise ValueError(f"motion_use.{name}: must be a whole number >= {lo}, got {value!r}")
            return value

        def names(name: str, value: Any) -> tuple[str, ...] | None:
            if value is None:
                return None
            if isinstance(value, str):
                value = [v for v in value.replace(",", " ").split() if v]
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, (str, int)) and not isinstance(v, bool)
                                                               for v in value):
                raise ValueError(f"motion_use.{name}: must be a list of joint names, got {value!r}")
            try:
                return tuple(sk.JOINT_NAMES[sk.joint_index(v)] for v in value)
            except ValueError as err:
                raise ValueError(f"motion_use.{name}: {err}") from None

        def pair(name: str, value: Any) -> tuple[float, ...] | None:
            if value is None:
                return None
            if not isinstance(value, (list, tuple)) or not value:
                raise ValueError(f"motion_use.{name}: must be a list of seconds, got {value!r}")
            return tuple(seconds(f"{name}[{i}]", v, allow_none=False) for i, v in enumerate(value))

        axes = data.get("axes", "xyz")
        if not isinstance(axes, str) or not axes or any(a not in "xyz" for a in axes.lower()):
            raise ValueError(f"motion_use.axes: must be a non-empty subset of 'xyz', got {axes!r}")
        window = pair("window", data.get("window"))
        if window is not None and len(window) != 2:
            raise ValueError(f"motion_use.window: must be [from, to] seconds, got {list(window)}")
        if window is not None and window[1] < window[0]:
            raise ValueError(f"motion_use.window: 'to' ({window[1]} s) is before 'from' ({window[0]} s)")
        retarget = data.get("retarget", True)
        if not isinstance(retarget, bool):
            raise ValueError(f"motion_use.retarget: must be true or false, got {retarget!r}")
        out = cls(use=use, joints=names("joints", data.get("joints")), axes=axes.lower(),
                  start=seconds("start", data.get("start", 0.0), allow_none=False), end=seconds("end", data.get("end")),
                  every=whole("every", data.get("every", 1), 1), count=whole("count", data.get("count"), 1, True),
                  at=seconds("at", data.get("at", 0.0), allow_none=False), times=pair("times", data.get("times")),
                  length=seconds("length", data.get("length")), window=window,
                  keep_joints=names("keep_joints", data.get("keep_joints")) or (),
                  blend=whole("blend", data.get("blend", 6), 0), retarget=retarget)
        if out.end is not None and out.end < out.start:
            raise ValueError(f"motion_use.end: {out.end} s is before start ({out.start} s)")
        if use == "edit" and window is None and not out.keep_joints:
            raise ValueError("motion_use.window: an edit needs a window to regenerate and/or keep_joints to keep")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items() if v is not None}

    # ------------------------------------------------------------------ building
    def build(self, motion: Any) -> tuple[ControlSpec, MotionEdit | None]:
        """The control for ``motion`` (and, for an edit, the :class:`MotionEdit` to apply).

        Errors name the field and the motion's duration (``motion_use.end: 12.0 s is beyond
        the motion (8.45 s)``).
        """
        joints, _ = motion_joints(motion)
        last = len(joints) - 1
        duration = last / sk.FPS

        def frame(name: str, t: float) -> int:
            f = _frames(t)
            if f > last:
                raise ValueError(f"motion_use.{name}: {t:g} s is beyond the motion ({duration:.2f} s)")
            return f

        start = frame("start", self.start)
        end = None if self.end is None else frame("end", self.end)
        try:
            if self.use == "follow":
                length = None if self.length is None else _frames(self.length)
                return follow_motion(motion, self.joints or ("pelvis",), self.axes, start=start, end=end,
                                     every=self.every, count=self.count, at=_frames(self.at), length=length,
                                     retarget=self.retarget), None
            if self.use == "inbetween":
                times = self.times or (self.start, self.end if self.end is not None else min(last, sk.MAX_FRAMES - 1) / sk.FPS)
                frames = [frame(f"times[{i}]", t) for i, t in enumerate(times)]
                at = None
                length = None if self.length is None else _frames(self.length)
                if length is not None and len(frames) > 1:
                    span = max(frames[-1] - frames[0], 1)
                    at = [round((f - frames[0]) * (length - 1) / span) for f in frames]
                return inbetween_motion(motion, frames, at=at, joints=self.joints, axes=self.axes, length=length,
                                        retarget=self.retarget), None
            window = None
            if self.window is not None:
                window = (_frames(self.window[0]), _frames(self.window[1]))
            edit = edit_motion(motion, window, keep_joints=self.keep_joints, start=start, end=end, every=self.every,
                               blend=self.blend, retarget=self.retarget)
            return edit.control, edit
        except ValueError as err:
            raise ValueError(f"motion_use ({self.use}): {err}") from None
