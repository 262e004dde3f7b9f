"""The controls cell: joint/time pickers, keyframe table, sketcher, 3D preview, JSON import/export.

``render()`` builds the components and returns them in an ``Editor``; ``listen(editor, length)``
wires the events. The keyframe table is the source of truth; every handler returns the full
set of synced views (``Editor.views``) so the editors never disagree.
"""
from __future__ import annotations

import json
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gradio as gr

from omni.motion.skeleton import FPS, JOINT_NAMES, MAX_FRAMES
from ui.control_model import (MAX_CONTROL_BYTES, TABLE_COLUMNS, control_to_sketch, control_to_table,
                              parse_control_text, seconds_to_frames, sketch_to_control, table_to_control)
from ui.figures import constraints_figure


@dataclass
class Editor:
    joints: gr.Dropdown
    time_unit: gr.Radio
    time: gr.Number
    x: gr.Number
    y: gr.Number
    z: gr.Number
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
    return f"<span class='omni-ok'>✓ {msg}</span>"


def err(msg: str) -> str:
    return f"<span class='omni-err'>⚠ {msg}</span>"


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
    with gr.Row(equal_height=False):
        with gr.Column(scale=3, min_width=320):
            gr.Markdown("**Add keyframes** — pick one or more joints, a time and any of x / y / z "
                        "(leave an axis empty to keep it free).", elem_classes="omni-hint")
            joints = gr.Dropdown(list(JOINT_NAMES), value=["pelvis"], multiselect=True, label="Joints",
                                 elem_id="omni-joints")
            with gr.Row():
                time_unit = gr.Radio(["frame", "seconds"], value="frame", label="Time unit", min_width=140)
                time = gr.Number(value=0, label="Time", precision=None, min_width=90, elem_id="omni-time")
            with gr.Row():
                x = gr.Number(value=None, label="x (m)", min_width=70)
                y = gr.Number(value=0.9, label="y (m, up)", min_width=70)
                z = gr.Number(value=None, label="z (m, fwd)", min_width=70)
            with gr.Row():
                add = gr.Button("Add keyframe(s)", variant="secondary", elem_id="omni-add-key")
                clear = gr.Button("Clear all", variant="stop", size="sm")
            table = gr.Dataframe(value=table0, headers=TABLE_COLUMNS, column_count=6, type="array",
                                 datatype=["str", "number", "number", "number", "number", "number"],
                                 interactive=True, label="Keyframes (blank x / y / z = free axis)",
                                 max_height=260, elem_id="omni-table")
        with gr.Column(scale=5, min_width=420):
            sketcher = build_sketcher(sketch0)
    with gr.Row(equal_height=False):
        with gr.Column(scale=3):
            preview = gr.Plot(value=fig0, label="3D preview of all constraints", elem_id="omni-constraints")
        with gr.Column(scale=2):
            with gr.Accordion("Control JSON (import / export)", open=False):
                code = gr.Code(value=code0, language="json", label="control JSON", lines=10, elem_id="omni-json")
                with gr.Row():
                    apply_json = gr.Button("Apply JSON", size="sm")
                    export = gr.Button("Export JSON", size="sm")
                upload = gr.File(label="Import a control .json", file_types=[".json"], type="filepath", height=90)
                exported = gr.File(label="Exported control", interactive=False, height=70)
            status = gr.Markdown(status0, elem_id="omni-control-status")
    return Editor(joints, time_unit, time, x, y, z, add, clear, table, sketcher, code, apply_json,
                  upload, export, exported, preview, status)


# ---------------------------------------------------------------------- handlers (plain functions)
def on_table(table: Any, time_unit: str, length_seconds: Any) -> tuple[Any, ...]:
    length = _frames(length_seconds)
    try:
        control = table_to_control(table, length, time_unit)
    except ValueError as e:
        return gr.skip(), gr.skip(), gr.skip(), gr.skip(), err(str(e))
    return sync_views(control if control["joints"] else None, length)


def on_sketch(value: Any, length_seconds: Any) -> tuple[Any, ...]:
    length = _frames(length_seconds)
    try:
        control = sketch_to_control(value, length)
    except ValueError as e:
        return gr.skip(), gr.skip(), gr.skip(), gr.skip(), err(f"sketch ignored: {e}")
    views = sync_views(control if control["joints"] else None, length)
    # The sketcher already shows this state: do not echo it back (it would reset the selection).
    return views[0], gr.skip(), views[2], views[3], views[4]


def on_add(table: Any, joints: list[str] | None, time_unit: str, time: Any, x: Any, y: Any, z: Any,
           length_seconds: Any) -> tuple[Any, ...]:
    length = _frames(length_seconds)
    if not joints:
        return gr.skip(), gr.skip(), gr.skip(), gr.skip(), err("pick at least one joint to add a keyframe to")
    if all(v is None for v in (x, y, z)):
        return gr.skip(), gr.skip(), gr.skip(), gr.skip(), err("type at least one of x, y, z for the new keyframe")
    rows = [list(r) for r in (table or []) if any(c not in (None, "") for c in r)]
    frame, seconds = (time, None) if time_unit == "frame" else (None, time)
    if time_unit == "seconds" and isinstance(time, (int, float)):
        frame = round(float(time) * FPS)
    new = [[j, frame, seconds, x, y, z] for j in joints]
    kept = [r for r in rows if not any(r[0] == j and r[1] == frame for j in joints)]  # replace same joint+frame
    try:
        control = table_to_control(kept + new, length, "frame")
    except ValueError as e:
        return gr.skip(), gr.skip(), gr.skip(), gr.skip(), err(str(e))
    return sync_views(control, length, active=joints[0])


def on_clear(length_seconds: Any) -> tuple[Any, ...]:
    return sync_views(None, _frames(length_seconds), message=ok("cleared: text only"))


def on_json(text: Any, length_seconds: Any) -> tuple[Any, ...]:
    length = _frames(length_seconds)
    try:
        control = parse_control_text(text, length)
    except ValueError as e:
        return gr.skip(), gr.skip(), gr.skip(), gr.skip(), err(str(e))
    return sync_views(control, length, message=ok("JSON applied"))


def on_upload(path: Any, length_seconds: Any) -> tuple[Any, ...]:
    if not path:
        return gr.skip(), gr.skip(), gr.skip(), gr.skip(), gr.skip()
    p = Path(path)
    if p.stat().st_size > MAX_CONTROL_BYTES:
        return gr.skip(), gr.skip(), gr.skip(), gr.skip(), err(
            f"upload: {p.name} is {p.stat().st_size // 1024} kB, more than the {MAX_CONTROL_BYTES // 1024} kB limit")
    text = p.read_bytes().decode("utf-8", errors="replace")
    try:
        obj = json.loads(text)
        if isinstance(obj, dict) and "control" in obj and "joints" not in obj:
            text = json.dumps(obj["control"] or {"joints": {}})  # a preset file: take its control
    except json.JSONDecodeError:
        pass  # on_json reports the position of the syntax error
    return on_json(text, length_seconds)


def on_export(table: Any, time_unit: str, length_seconds: Any, out_dir: Path) -> Any:
    length = _frames(length_seconds)
    try:
        control = table_to_control(table, length, time_unit)
    except ValueError as e:
        raise gr.Error(f"cannot export: {e}") from None
    out_dir = out_dir / uuid.uuid4().hex[:12]   # one folder per export: users never overwrite each other
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "control.json"
    path.write_text(json.dumps(control, indent=1))
    return str(path)


def listen(ed: Editor, length_seconds: gr.Number, export_dir: Path) -> None:
    views = ed.views
    ed.table.input(on_table, [ed.table, ed.time_unit, length_seconds], views, api_visibility="private")
    ed.sketcher.sketch(on_sketch, [ed.sketcher, length_seconds], views, api_visibility="private",
                       trigger_mode="always_last")
    ed.add.click(on_add, [ed.table, ed.joints, ed.time_unit, ed.time, ed.x, ed.y, ed.z, length_seconds], views,
                 api_visibility="private")
    ed.clear.click(on_clear, [length_seconds], views, api_visibility="private")
    ed.apply_json.click(on_json, [ed.code, length_seconds], views, api_visibility="private")
    ed.upload.upload(on_upload, [ed.upload, length_seconds], views, api_visibility="private")
    # A new length re-checks the keyframes (frames beyond the motion become a visible error).
    length_seconds.change(on_table, [ed.table, ed.time_unit, length_seconds], views, api_visibility="private")
    ed.export.click(lambda t, u, s: on_export(t, u, s, export_dir), [ed.table, ed.time_unit, length_seconds],
                    ed.exported, api_visibility="private")
