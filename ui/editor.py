"""The controls cell: joint/time pickers, keyframe table, sketcher, 3D preview, JSON import/export.

``render()`` builds the components and returns them in an ``Editor``; ``listen(editor, length)``
wires the events. The keyframe table is the source of truth; every handler returns the full
set of synced views (``Editor.views``) so the editors never disagree.
"""
from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gradio as gr

from omni.motion.skeleton import FPS, JOINT_NAMES, MAX_FRAMES, MIN_FRAMES
from omni.control import AXES
from ui.control_model import (MAX_CONTROL_BYTES, TABLE_COLUMNS, control_to_sketch, control_to_table,
                              parse_control_text, seconds_to_frames, sketch_to_control, table_to_control)
from ui.figures import constraints_figure
from ui.outputs import OutputStore
from ui.presets import parse_preset

# The keyframe table must show all six columns in its half of the page: narrow number columns.
TABLE_WIDTHS = ["31%", "15%", "12%", "14%", "14%", "14%"]


@dataclass
class Editor:
    joints: gr.Dropdown
    time_unit: gr.Radio
    time: gr.Number
    x: gr.Textbox
    y: gr.Textbox
    z: gr.Textbox
    add: gr.Button
    clear: gr.Button
    table: gr.Dataframe
    sketcher: gr.HTML
    code: gr.Code
    apply_json: gr.Button
    upload: gr.File
    export: gr.Button
    exported: gr.File
    preview: gr.Plot
    status: gr.Markdown

    @property
    def views(self) -> list[gr.components.Component]:
        return [self.table, self.sketcher, self.code, self.preview, self.status]


def ok(msg: str) -> str:
    return f"<span class='omni-ok'>✓ {html.escape(msg, quote=False)}</span>"


def err(msg: str) -> str:
    return f"<span class='omni-err'>⚠ {html.escape(msg, quote=False)}</span>"


def sync_views(control: dict[str, Any] | None, length: int, active: str | None = None,
               message: str | None = None) -> tuple[Any, ...]:
    """Values for ``Editor.views`` from one control (None = text only).

    ``active``: the joint the sketcher edits (default: the control's first joint, else pelvis).
    """
    if active is None:
        active = next(iter(control["joints"]), "pelvis") if control else "pelvis"
    n = 0 if not control else sum(len(v) for v in control["joints"].values())
    text = json.dumps(control if control else {"length": length, "joints": {}}, indent=1)
    status = message or (ok(f"{n} keyframe(s) on {len(control['joints'])} joint(s)") if n
                         else ok("no spatial control: text only"))
    return (control_to_table(control), control_to_sketch(control, length, active), text,
            constraints_figure(control, length), status)


def _frames(length_seconds: Any) -> int:
    try:
        return seconds_to_frames(length_seconds)
    except ValueError:
        return MAX_FRAMES


def render(initial_length: int = MAX_FRAMES) -> Editor:
    from ui.sketcher import build_sketcher

    table0, sketch0, code0, fig0, status0 = sync_views(None, initial_length)
    with gr.Row(equal_height=False, elem_classes="omni-wrap-row"):
        with gr.Column(scale=3, min_width=300):
            gr.Markdown("**Add keyframes** — pick one or more joints, a time and any of x / y / z "
                        "(leave an axis empty to keep it free).", elem_classes="omni-hint")
            joints = gr.Dropdown(list(JOINT_NAMES), value=["pelvis"], multiselect=True, label="Joints",
                                 elem_id="omni-joints")
            with gr.Row():
                time_unit = gr.Radio(["frame", "seconds"], value="frame", label="Time unit", min_width=140)
                time = gr.Number(value=0, label="Time", precision=None, min_width=90, elem_id="omni-time")
            with gr.Row(elem_classes="omni-xyz"):
                # Text, not gr.Number: a blank box must stay blank (= free axis), never become 0.
                x = gr.Textbox(value="", label="x (m)", placeholder="free", min_width=70, elem_id="omni-x")
                y = gr.Textbox(value="0.9", label="y (m, up)", placeholder="free", min_width=70, elem_id="omni-y")
                z = gr.Textbox(value="", label="z (m, fwd)", placeholder="free", min_width=70, elem_id="omni-z")
            with gr.Row():
                add = gr.Button("Add keyframe(s)", variant="secondary", elem_id="omni-add-key")
                clear = gr.Button("Clear all", variant="stop", size="sm", elem_id="omni-clear-keys")
            table = gr.Dataframe(value=table0, headers=TABLE_COLUMNS, column_count=6, type="array",
                                 datatype=["str", "number", "number", "number", "number", "number"],
                                 interactive=True, label="Keyframes (blank x / y / z = free axis)",
                                 column_widths=TABLE_WIDTHS, max_height=260, elem_id="omni-table")
        with gr.Column(scale=5, min_width=300):
            sketcher = build_sketcher(sketch0)
    with gr.Row(equal_height=False, elem_classes="omni-wrap-row"):
        with gr.Column(scale=3, min_width=300):
            preview = gr.Plot(value=fig0, label="3D preview of all constraints", elem_id="omni-constraints")
        with gr.Column(scale=2, min_width=300):
            with gr.Accordion("Control JSON (import / export)", open=False, elem_id="omni-json-box"):
                code = gr.Code(value=code0, language="json", label="control JSON", lines=10, elem_id="omni-json")
                with gr.Row():
                    apply_json = gr.Button("Apply JSON", size="sm", elem_id="omni-apply-json")
                    export = gr.Button("Export JSON", size="sm", elem_id="omni-export-json")
                upload = gr.File(label="Import a control or preset .json (its length is taken)", file_types=[".json"],
                                 type="filepath", height=90, elem_id="omni-upload")
                exported = gr.File(label="Exported control", interactive=False, height=70, elem_id="omni-exported")
            status = gr.Markdown(status0, elem_id="omni-control-status")
    return Editor(joints, time_unit, time, x, y, z, add, clear, table, sketcher, code, apply_json,
                  upload, export, exported, preview, status)


# ---------------------------------------------------------------------- handlers (plain functions)
def _no_change(message: str) -> tuple[Any, ...]:
    """Keep every view, show ``message`` in the status line."""
    return gr.skip(), gr.skip(), gr.skip(), gr.skip(), message


def on_table(table: Any, time_unit: str, length_seconds: Any) -> tuple[Any, ...]:
    length = _frames(length_seconds)
    try:
        control = table_to_control(table, length, time_unit)
    except ValueError as e:
        return _no_change(err(str(e)))
    return sync_views(control if control["joints"] else None, length)


def on_sketch(value: Any, length_seconds: Any) -> tuple[Any, ...]:
    length = _frames(length_seconds)
    try:
        control = sketch_to_control(value, length)
    except ValueError as e:
        return _no_change(err(f"sketch ignored: {e}"))
    views = sync_views(control if control["joints"] else None, length)
    # The sketcher already shows this state: do not echo it back (it would reset the selection).
    return views[0], gr.skip(), views[2], views[3], views[4]


def _axis(value: Any, axis: str) -> float | None:
    """A keyframe box: blank = free axis, else a finite number (ValueError naming the box)."""
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{axis}: {value!r} is not a number (leave it blank for a free axis)") from None
    if not math.isfinite(v):
        raise ValueError(f"{axis}: {value!r} is not finite")
    return v


def on_add(table: Any, joints: list[str] | None, time_unit: str, time: Any, x: Any, y: Any, z: Any,
           length_seconds: Any) -> tuple[Any, ...]:
    length = _frames(length_seconds)
    if not joints:
        return _no_change(err("pick at least one joint to add a keyframe to"))
    try:
        xyz = [_axis(v, a) for v, a in zip((x, y, z), AXES)]
    except ValueError as e:
        return _no_change(err(str(e)))
    if all(v is None for v in xyz):
        return _no_change(err("type at least one of x, y, z for the new keyframe"))
    rows = [list(r) for r in (table or []) if any(c not in (None, "") for c in r)]
    if time is None or (isinstance(time, str) and not time.strip()):
        return _no_change(err(f"time: type the {time_unit} of the new keyframe"))
    frame, seconds = (time, None) if time_unit == "frame" else (None, time)
    if time_unit == "seconds" and isinstance(time, (int, float)):
        frame = round(float(time) * FPS)
    new = [[j, frame, seconds, *xyz] for j in joints]
    kept = [r for r in rows if not any(r[0] == j and r[1] == frame for j in joints)]  # replace same joint+frame
    try:
        control = table_to_control(kept + new, length, "frame")
    except ValueError as e:
        return _no_change(err(str(e)))
    return sync_views(control, length, active=joints[0])


def on_clear(length_seconds: Any) -> tuple[Any, ...]:
    return sync_views(None, _frames(length_seconds), message=ok("cleared: text only"))


def _imported(text: str, length_seconds: Any, what: str) -> tuple[Any, ...]:
    """A control JSON from the box or a file → views + the motion length (the file's own, if it has one)."""
    try:
        obj = json.loads(text)
    except json.JSONDecodeError:
        obj = None                           # parse_control_text reports where the syntax error is
    if isinstance(obj, dict) and isinstance(obj.get("length"), int) and MIN_FRAMES <= obj["length"] <= MAX_FRAMES:
        length = obj["length"]               # the file says how long the motion is: take it
    else:
        length = _frames(length_seconds)
    try:
        control = parse_control_text(text, length)
    except ValueError as e:
        return (*_no_change(err(f"{what}: {e}")), gr.skip())
    seconds = length / FPS
    views = sync_views(control, length, message=ok(f"{what}: {_count(control)} keyframe(s), {seconds:g} s"))
    return (*views, seconds)


def _count(control: dict[str, Any] | None) -> int:
    return 0 if not control else sum(len(v) for v in control["joints"].values())


def on_json(text: Any, length_seconds: Any) -> tuple[Any, ...]:
    return _imported(text if isinstance(text, str) else "", length_seconds, "JSON applied")


def on_upload(path: Any, length_seconds: Any) -> tuple[Any, ...]:
    """A control file, or a gallery preset file (prompt + control + settings: its control and length)."""
    if not path:
        return (*_no_change(gr.skip()), gr.skip())
    p = Path(path)
    size = p.stat().st_size
    if size > MAX_CONTROL_BYTES:
        return (*_no_change(err(f"upload: {p.name} is {size // 1024} kB, more than the "
                                f"{MAX_CONTROL_BYTES // 1024} kB limit")), gr.skip())
    text = p.read_bytes().decode("utf-8", errors="replace")
    try:
        obj = json.loads(text)
    except json.JSONDecodeError:
        obj = None
    if isinstance(obj, dict) and "settings" in obj and "joints" not in obj:
        try:
            preset = parse_preset(obj, p.name)
        except ValueError as e:
            return (*_no_change(err(f"upload: {e}")), gr.skip())
        length = round(preset.length_seconds * FPS)
        control = {"length": length, "joints": {}} if preset.control is None else {**preset.control, "length": length}
        return _imported(json.dumps(control), preset.length_seconds, f"preset file “{preset.title}”")
    return _imported(text, length_seconds, f"imported {p.name}")


def on_export(table: Any, time_unit: str, length_seconds: Any, store: OutputStore) -> tuple[Any, str]:
    """(file or skip, status): the table as a control JSON file of its own."""
    length = _frames(length_seconds)
    try:
        control = table_to_control(table, length, time_unit)
    except ValueError as e:
        return gr.skip(), err(f"cannot export: {e}")
    path = store.new_folder("exports") / "control.json"   # one folder per export: users never overwrite each other
    path.write_text(json.dumps(control, indent=1))
    return str(path), ok(f"exported {_count(control)} keyframe(s)")


def listen(ed: Editor, length_seconds: gr.Slider, store: OutputStore) -> None:
    views = ed.views
    quick = dict(api_visibility="private", show_progress="hidden")
    ed.table.input(on_table, [ed.table, ed.time_unit, length_seconds], views, **quick)
    ed.sketcher.sketch(on_sketch, [ed.sketcher, length_seconds], views, trigger_mode="always_last", **quick)
    ed.add.click(on_add, [ed.table, ed.joints, ed.time_unit, ed.time, ed.x, ed.y, ed.z, length_seconds], views, **quick)
    ed.clear.click(on_clear, [length_seconds], views, **quick)
    ed.apply_json.click(on_json, [ed.code, length_seconds], [*views, length_seconds], **quick)
    ed.upload.upload(on_upload, [ed.upload, length_seconds], [*views, length_seconds], **quick)
    # The user changed the length: re-check the keyframes (frames beyond the motion become a visible
    # error). Only user changes: a preset, an import or a reload set the length and the views together.
    length_seconds.input(on_table, [ed.table, ed.time_unit, length_seconds], views, trigger_mode="always_last",
                           **quick)
    ed.export.click(lambda t, u, s: on_export(t, u, s, store), [ed.table, ed.time_unit, length_seconds],
                    [ed.exported, ed.status], **quick)
