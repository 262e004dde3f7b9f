"""Pure conversions between the studio's editors and the control JSON (no gradio here).

Three editors show one control: the keyframe table (a ``gr.Dataframe``), the control JSON box
(import/export, the ``omni.control`` format) and the sketcher (``static/sketcher.js``). The
table is the source of truth; the others are converted to and from it here.

Keyframe table: columns ``TABLE_COLUMNS`` = joint, frame, s (seconds), x, y, z. A blank x/y/z cell
is a free axis. ``time_unit`` says which of frame / seconds is read (the other is recomputed).

Sketcher value (a JSON string, written by JS, never trusted)::

    {"version": 1, "length": 196, "fps": 20, "active": "pelvis",
     "joints": {"pelvis": [{"frame": 0, "x": 0.0, "y": 0.9, "z": 0.0}, ...], ...}}

``x``/``y``/``z`` may be ``null`` (free). Python → JS uses the same shape.
"""
from __future__ import annotations

import json
import math
from typing import Any

from omni.control import AXES, ControlSpec, validate_control
from omni.motion.skeleton import FPS, JOINT_NAMES, MAX_FRAMES, MIN_FRAMES, joint_index

TABLE_COLUMNS: list[str] = ["joint", "frame", "s", "x", "y", "z"]
MAX_CONTROL_BYTES: int = 512 * 1024   # a dense 196-frame, 22-joint control is ~150 kB
MAX_KEYFRAMES: int = MAX_FRAMES * len(JOINT_NAMES)
SKETCH_VERSION: int = 1


def seconds_to_frames(seconds: Any, field: str = "length_seconds") -> int:
    """Motion length in seconds → frames (20 fps), checked against 1.2–9.8 s."""
    try:
        s = float(seconds)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: {seconds!r} is not a number of seconds") from None
    if not math.isfinite(s):
        raise ValueError(f"{field}: must be finite, got {seconds!r}")
    if not MIN_FRAMES / FPS - 1 <= s <= MAX_FRAMES / FPS + 1:     # before rounding: 1e308 s is no frame count
        raise ValueError(f"{field}: {s:g} s is outside {MIN_FRAMES / FPS:g}–{MAX_FRAMES / FPS:g} s")
    frames = int(round(s * FPS))
    if not MIN_FRAMES <= frames <= MAX_FRAMES:
        raise ValueError(f"{field}: {s:g} s is outside {MIN_FRAMES / FPS:g}–{MAX_FRAMES / FPS:g} s")
    return frames


def _cell_number(value: Any, where: str, optional: bool) -> float | None:
    if _is_blank(value):
        if optional:
            return None
        raise ValueError(f"{where}: is empty")
    if isinstance(value, bool):
        raise ValueError(f"{where}: {value!r} is not a number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {value!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{where}: {value!r} is not finite")
    return v


def _is_blank(value: Any) -> bool:
    return (value is None or (isinstance(value, str) and not value.strip())
            or (isinstance(value, float) and math.isnan(value)))


def _rows(table: Any) -> list[list[Any]]:
    """Accept a pandas DataFrame, a gradio Dataframe payload dict or a list of rows."""
    if table is None:
        return []
    if hasattr(table, "values") and hasattr(table, "columns"):
        return [list(r) for r in table.values.tolist()]
    if isinstance(table, dict) and "data" in table:
        return [list(r) for r in table["data"]]
    if isinstance(table, (list, tuple)):
        rows = []
        for i, r in enumerate(table, start=1):
            if not isinstance(r, (list, tuple)):
                raise ValueError(f"keyframe row {i}: expected a row of cells, got {type(r).__name__}")
            rows.append(list(r))
        return rows
    raise ValueError(f"keyframes table: unsupported value of type {type(table).__name__}")


def table_to_control(table: Any, length: int, time_unit: str = "frame") -> dict[str, Any]:
    """Keyframe rows → control dict ``{"length", "joints"}``; ValueError naming row and column.

    Blank rows are skipped; a row with a joint but no x/y/z is an error (nothing to control).
    """
    if time_unit not in ("frame", "seconds"):
        raise ValueError(f"time_unit: expected 'frame' or 'seconds', got {time_unit!r}")
    joints: dict[str, list[dict[str, Any]]] = {}
    rows = _rows(table)
    if len(rows) > MAX_KEYFRAMES:
        raise ValueError(f"keyframes table: {len(rows)} rows is more than the {MAX_KEYFRAMES} allowed")
    for i, row in enumerate(rows, start=1):
        row = (row + [None] * 6)[:6]
        name = "" if row[0] is None else str(row[0]).strip()
        if all(_is_blank(c) for c in row):
            continue  # an empty row the user added but did not fill
        where = f"keyframe row {i}"
        if not name:
            raise ValueError(f"{where}, joint: is empty (pick one of the 22 joints)")
        try:
            canon = JOINT_NAMES[joint_index(name)]
        except ValueError as e:
            raise ValueError(f"{where}, joint: {e}") from None
        if time_unit == "frame":
            f = _cell_number(row[1], f"{where}, frame", False)
        else:
            f = _cell_number(row[2], f"{where}, seconds", False) * FPS
        if not math.isfinite(f) or abs(f) > 10 * MAX_FRAMES:
            raise ValueError(f"{where}, {time_unit}: {row[1 if time_unit == 'frame' else 2]!r} is outside the motion")
        if abs(f - round(f)) > 1e-6 and time_unit == "frame":
            raise ValueError(f"{where}, frame: {row[1]!r} is not a whole frame number")
        frame = int(round(f))
        if not 0 <= frame < length:
            raise ValueError(f"{where}, {time_unit}: frame {frame} is outside the motion "
                             f"(0–{length - 1}, i.e. 0–{(length - 1) / FPS:g} s); shorten the time or lengthen the motion")
        kf: dict[str, Any] = {"frame": frame}
        for a, axis in enumerate(AXES):
            v = _cell_number(row[3 + a], f"{where}, {axis}", True)
            if v is not None:
                kf[axis] = v
        if len(kf) == 1:
            raise ValueError(f"{where}: {canon} at frame {frame} has no x, y or z (type at least one coordinate)")
        joints.setdefault(canon, []).append(kf)
    for kfs in joints.values():
        kfs.sort(key=lambda k: k["frame"])
    control = {"length": int(length), "joints": joints}
    errors = validate_control(control) if joints else []
    if errors:
        raise ValueError("; ".join(errors))
    return control


def control_to_table(control: dict[str, Any] | ControlSpec | None) -> list[list[Any]]:
    """Control → keyframe rows (frame and seconds both filled, free axes blank)."""
    if control is None:
        return []
    spec = ControlSpec.from_json(control)
    rows = []
    for k in spec.keyframes():
        x, y, z = k["target"]
        rows.append([k["joint"], k["frame"], round(k["frame"] / FPS, 3), x, y, z])
    return rows


def check_control_text(text: Any, length: int | None = None) -> tuple[dict[str, Any] | None, list[str]]:
    """The one check of a control string, shared by ``/generate`` and ``/validate_control``.

    Returns ``(control dict or None for "text only", errors)``. ``length`` (frames) is the motion
    length: a control without its own length gets it, one with a different length is an error
    that says which to change.
    """
    if text is None:
        return None, []
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    if not isinstance(text, str):
        return None, [f"control: expected a JSON string, got {type(text).__name__}"]
    if len(text.encode("utf-8")) > MAX_CONTROL_BYTES:
        return None, [f"control: {len(text.encode('utf-8')) // 1024} kB is larger than the "
                      f"{MAX_CONTROL_BYTES // 1024} kB limit"]
    if not text.strip():
        return None, []
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as e:
        return None, [f"control: malformed JSON at line {e.lineno}, column {e.colno}: {e.msg}"]
    except RecursionError:
        return None, ["control: JSON is nested too deeply"]
    if isinstance(obj, dict) and not obj.get("joints") and set(obj) <= {"length", "joints", "text", "meta"} \
            and obj.get("joints") in (None, {}):
        own = obj.get("length")   # "text only" ({"joints": {}}); a length it gives must still be one
        if own is not None and (isinstance(own, bool) or not isinstance(own, int) or not MIN_FRAMES <= own <= MAX_FRAMES):
            return None, [f"control.length: {own!r} is not a frame count in {MIN_FRAMES}..{MAX_FRAMES} "
                          f"({MIN_FRAMES / FPS:g}-{MAX_FRAMES / FPS:g} s at {FPS} fps)"]
        return None, []
    if isinstance(obj, dict) and length is not None and "length" not in obj:
        obj = {**obj, "length": int(length)}
    errors = validate_control(obj)
    if errors:
        return None, errors
    if length is not None and int(obj["length"]) != int(length):
        return None, [f"control.length: {obj['length']} frames differs from the motion length {length} "
                      f"frames ({length / FPS:g} s); set the length to {obj['length'] / FPS:g} s or edit the JSON"]
    return ControlSpec.from_json(obj).to_dict(), []


def parse_control_text(text: Any, length: int | None = None) -> dict[str, Any] | None:
    """The JSON box / an upload / the API's control string → validated control dict, or None if empty.

    ValueError with every problem otherwise (see ``check_control_text``).
    """
    control, errors = check_control_text(text, length)
    if errors:
        raise ValueError("; ".join(errors))
    return control


def validation_report(text: Any, length_seconds: Any = None) -> dict[str, Any]:
    """``{"ok", "errors", "keyframes", "length_frames"}`` for ``/validate_control``; never raises.

    With ``length_seconds`` it checks exactly what ``/generate`` will check for that length
    (keyframes inside the motion, a matching ``length``); without it, the control on its own.
    An empty control is valid (``/generate`` runs text only).
    """
    length = None
    if length_seconds not in (None, ""):
        try:
            length = seconds_to_frames(length_seconds)
        except ValueError as e:
            return {"ok": False, "errors": [str(e)], "keyframes": 0, "length_frames": None}
    control, errors = check_control_text(text, length)
    keyframes = 0 if control is None else sum(len(v) for v in control["joints"].values())
    frames = length if length is not None else (control or {}).get("length")
    return {"ok": not errors, "errors": errors, "keyframes": keyframes, "length_frames": frames}


def control_to_sketch(control: dict[str, Any] | None, length: int, active: str = "pelvis") -> str:
    """Control → the sketcher's JSON value (see module docstring)."""
    joints: dict[str, list[dict[str, Any]]] = {}
    if control:
        for k in ControlSpec.from_json(control).keyframes():
            x, y, z = k["target"]
            joints.setdefault(k["joint"], []).append({"frame": k["frame"], "x": x, "y": y, "z": z})
    try:
        active = JOINT_NAMES[joint_index(active)]
    except ValueError:
        active = "pelvis"
    return json.dumps({"version": SKETCH_VERSION, "length": int(length), "fps": FPS,
                       "active": active, "joints": joints})


def parse_sketch(value: Any, length: int) -> tuple[str, dict[str, list[dict[str, Any]]]]:
    """Sketcher JSON → (active joint, {joint: keyframes}); defensive: the browser is untrusted.

    Points are snapped to whole frames and clipped to the motion; duplicates on one frame keep
    the last; non-numeric coordinates, unknown joints or oversized payloads raise ValueError.
    """
    if not isinstance(value, str) or not value.strip():
        raise ValueError("sketch: empty value from the sketcher")
    if len(value) > MAX_CONTROL_BYTES:
        raise ValueError("sketch: payload is too large")
    try:
        obj = json.loads(value)
    except json.JSONDecodeError as e:
        raise ValueError(f"sketch: malformed JSON ({e.msg})") from None
    except RecursionError:
        raise ValueError("sketch: JSON is nested too deeply") from None
    if not isinstance(obj, dict) or not isinstance(obj.get("joints", {}), dict):
        raise ValueError("sketch: expected an object with a 'joints' mapping")
    if obj.get("version", SKETCH_VERSION) != SKETCH_VERSION:
        raise ValueError(f"sketch.version: expected {SKETCH_VERSION}, got {obj.get('version')!r}")
    try:
        active = JOINT_NAMES[joint_index(str(obj.get("active", "pelvis")))]
    except ValueError as e:
        raise ValueError(f"sketch.active: {e}") from None
    out: dict[str, list[dict[str, Any]]] = {}
    for name, points in obj.get("joints", {}).items():
        try:
            canon = JOINT_NAMES[joint_index(str(name))]
        except ValueError as e:
            raise ValueError(f"sketch.joints: {e}") from None
        if not isinstance(points, list):
            raise ValueError(f"sketch.joints.{canon}: expected a list of points")
        by_frame: dict[int, dict[str, Any]] = {}
        for i, p in enumerate(points):
            if not isinstance(p, dict):
                raise ValueError(f"sketch.joints.{canon}[{i}]: expected an object")
            f = _cell_number(p.get("frame"), f"sketch.joints.{canon}[{i}].frame", False)
            frame = min(max(int(round(f)), 0), length - 1)
            kf: dict[str, Any] = {"frame": frame}
            for axis in AXES:
                v = _cell_number(p.get(axis), f"sketch.joints.{canon}[{i}].{axis}", True)
                if v is not None:
                    kf[axis] = round(v, 4)
            if len(kf) > 1:
                by_frame[frame] = kf
        if by_frame:
            out[canon] = [by_frame[f] for f in sorted(by_frame)]
    return active, out


def sketch_to_control(value: Any, length: int) -> dict[str, Any]:
    """Sketcher JSON → validated control dict (all joints drawn in the sketcher)."""
    _, joints = parse_sketch(value, length)
    control = {"length": int(length), "joints": joints}
    errors = validate_control(control) if joints else []
    if errors:
        raise ValueError("; ".join(errors))
    return control
