"""The timeline card: several prompts in a row, one motion of up to 60 s (``omni.long_motion``).

Segments are rows of a table (prompt, seconds): add one, remove / move the selected row, or
resize it by editing its seconds. Keyframes and constraints of the whole timeline are one JSON in
*global* time; **Place the editor's keyframes at a segment** copies the controls cell's keyframes
(what the sketcher and the table made, in that segment's own time) into it, shifted to the
segment's start; **Stretch the sketch over these seconds** maps the sketcher's path (its first to
its last keyed frame) onto any stretch of global time, so one drawn path can guide a whole 60 s
timeline. A **scene** (an example or an uploaded mesh) goes with the timeline: it shows in the
result's GLB and ``no_penetration`` constraints in the JSON use it (**Keep the body out of the
scene** adds one for every joint); **Add the contact** puts a sit / stand / touch on its surfaces
at global seconds into the JSON's ``contacts`` (``omni.scene_contacts``), and the windows that
hold one run with the guidance its kind needs, as the scene presets. The run streams its progress over every window and shows the
motion, its seams, the segments' probes and the constraints' report.

API (``gradio_client``): ``/generate_long(timeline JSON, seed, preset, scene file, example name)``
streams status JSON, then (GLB, BVH, report JSON); the scene (optional: an uploaded mesh or one of
room / low_doorway / stairs, validated as ``/scene_generate``'s) is merged into the GLB, its
``no_penetration`` constraints use it and the report holds its penetration;
``/validate_timeline(timeline JSON)`` → ``{"ok", "errors", "seconds"}``.
"""
from __future__ import annotations

import html
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gradio as gr

from omni.long_motion import (MAX_TOTAL_FRAMES, MIN_SEGMENT_FRAMES, Timeline, generate_long, plan_windows,
                              validate_timeline)
from omni.motion import skeleton as sk
from omni.motion.skeleton import FPS
from omni.scene import SCENE_SUFFIXES
from ui.errors import note_user_error, user_error
from ui.scene_card import EXAMPLES as SCENE_EXAMPLES
from ui.scene_card import api_scene, load_scene_file
from ui.api_stream import api_updates

CONCURRENCY_ID = "omni-generate"          # the studio's one generation queue (ui.studio)
SEGMENT_COLUMNS = ["prompt", "seconds"]
DEFAULT_SEGMENTS = [["a man is walking at a normal pace", 8.0], ["a man is waving his right hand", 6.0],
                    ["a person is walking and turns to their left", 8.0]]
MAX_TIMELINE_CHARS = 256 * 1024
CONTROL_FIELDS = ("joints", "constraints", "contacts")   # of the card's global controls JSON
_PALETTE = ("#f59e0b", "#60a5fa", "#34d399", "#f472b6", "#a78bfa", "#fb7185")


# ----------------------------------------------------------------------------------- engine side
@dataclass(frozen=True)
class TimelineRequest:
    """A run of a whole timeline, shaped like ``ui.runner.RunRequest`` for the run lifecycle
    (``ui.lifecycle.Run``) and the exporter (``ui.runner.export_result``)."""
    prompt: str
    control: dict[str, Any] | None
    length: int
    seed: int
    timeline: dict[str, Any] = field(default_factory=dict)
    num_samples: int = 1
    preset: str = "fast"
    steps: int | None = None
    overrides: dict[str, Any] = field(default_factory=dict)

    @property
    def length_seconds(self) -> float:
        return self.length / FPS

    def generate_kwargs(self) -> dict[str, Any]:
        return {"seed": self.seed, "preset": self.preset, "steps": self.steps}


class TimelinePipeline:
    """``generate(prompt, progress, should_stop, **kw)`` that makes the request's whole timeline
    with ``omni.long_motion.generate_long`` on the studio's pipeline (the engine)."""

    def __init__(self, inner: Any, timeline: Timeline, scene: Any = None) -> None:
        self.inner, self.timeline, self.scene = inner, timeline, scene

    def generate(self, _prompt: str, *, progress: Any = None, should_stop: Any = None, seed: int = 0,
                 preset: str = "fast", steps: int | None = None) -> Any:
        result = generate_long(self.inner, self.timeline, seed=seed, preset=preset, steps=steps, scene=self.scene,
                               progress=progress, should_stop=should_stop)
        result.settings["seams"] = result.seams
        result.settings["probes"] = result.probes
        result.settings["constraint_report"] = result.constraint_report
        if self.scene is not None:
            from omni.commands.generate_scene import scene_penetration

            result.settings["penetration"] = scene_penetration(self.scene, result.joints[0])
        result.scene = self.scene     # shown in the GLB (ui.runner.export_result)
        return result

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def parse_timeline_text(text: Any) -> Timeline:
    if not isinstance(text, str) or not text.strip():
        raise ValueError("timeline: empty; give {\"segments\": [{\"prompt\": ..., \"seconds\": ...}, ...]}")
    if len(text) > MAX_TIMELINE_CHARS:
        raise ValueError(f"timeline: {len(text) // 1024} kB is more than {MAX_TIMELINE_CHARS // 1024} kB")
    if not text.lstrip().startswith("{"):
        raise ValueError("timeline: must be a JSON object")
    return Timeline.from_json(text)


def make_timeline_request(tl: Timeline, seed: Any, preset: Any, steps: int | None = None) -> TimelineRequest:
    from ui.runner import MAX_SEED, _int

    if preset not in ("fast", "default", "paper"):
        raise ValueError(f"preset: {preset!r} is not one of fast, default, paper")
    data = tl.to_json()
    control = data if (tl.joints or tl.constraints or tl.contacts) else None
    return TimelineRequest(prompt=" · ".join(s.prompt for s in tl.segments)[:500], control=control,
                           length=tl.total_frames, seed=_int(seed if seed is not None else 0, "seed", 0, MAX_SEED),
                           timeline=data, preset=preset, steps=steps)


def start_timeline_run(engine: Any, session: str, tl: Timeline, seed: Any, preset: Any, scene: Any = None) -> Any:
    from ui.lifecycle import Run

    request = make_timeline_request(tl, seed, preset, engine.steps)
    run = Run(TimelinePipeline(engine.pipeline, tl, scene), request, engine.slots, engine.store)
    return engine.sessions.start(session, run, 1)


# ----------------------------------------------------------------------------------- table <-> JSON
def _rows(table: Any) -> list[list[Any]]:
    if table is None:
        return []
    if hasattr(table, "values") and hasattr(table, "columns"):      # a pandas DataFrame
        return [list(r) for r in table.values.tolist()]
    if isinstance(table, dict) and "data" in table:
        return [list(r) for r in table["data"]]
    return [list(r) for r in table]


def segments_from_table(table: Any) -> list[dict[str, Any]]:
    """Table rows → segment dicts; blank rows are skipped; ValueError naming the row."""
    out = []
    for i, row in enumerate(_rows(table)):
        prompt = "" if row[0] is None else str(row[0])
        secs = row[1] if len(row) > 1 else None
        if not prompt.strip() and (secs is None or str(secs).strip() == ""):
            continue
        try:
            seconds = float(secs)
        except (TypeError, ValueError):
            raise ValueError(f"segment {i + 1}: seconds {secs!r} is not a number") from None
        out.append({"prompt": prompt, "seconds": seconds})
    if not out:
        raise ValueError("segments: add at least one segment (a prompt and its seconds)")
    return out


def timeline_text(table: Any, controls: Any, overlap: Any = None) -> str:
    """The timeline JSON of the card: segments from the table + the global controls JSON."""
    data: dict[str, Any] = {"segments": segments_from_table(table)}
    text = (controls or "").strip()
    if text:
        try:
            extra = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"keyframes & constraints: malformed JSON at line {e.lineno}: {e.msg}") from None
        if not isinstance(extra, dict):
            raise ValueError("keyframes & constraints: expected an object with joints, constraints and / or contacts")
        unknown = [k for k in extra if k not in CONTROL_FIELDS]
        if unknown:
            raise ValueError(f"keyframes & constraints: unknown field(s) {', '.join(map(str, unknown))}; "
                             f"expected {', '.join(CONTROL_FIELDS)}")
        data.update(extra)
    if overlap not in (None, ""):
        data["overlap_seconds"] = float(overlap)
    return json.dumps(data)


def place_editor_keyframes(controls: Any, editor_control: dict[str, Any], start_frame: int) -> str:
    """The global controls JSON with ``editor_control``'s keyframes added ``start_frame`` later."""
    text = (controls or "").strip()
    data = json.loads(text) if text else {}
    if not isinstance(data, dict):
        raise ValueError("keyframes & constraints: expected a JSON object")
    joints = data.setdefault("joints", {})
    for name, kfs in editor_control.get("joints", {}).items():
        rows = joints.setdefault(name, [])
        have = {(r[0] if isinstance(r, list) else r.get("frame")) for r in rows}
        for k in kfs:
            k = dict(k) if isinstance(k, dict) else {"frame": k[0], "x": k[1], "y": k[2], "z": k[3]}
            if "time" in k:
                k["frame"] = int(round(float(k.pop("time")) * FPS))
            k["frame"] = int(k["frame"]) + int(start_frame)
            if k["frame"] in have:
                raise ValueError(f"{name}: global frame {k['frame']} already has a keyframe")
            rows.append({a: v for a, v in k.items() if v is not None})
    return json.dumps(data, indent=1)


def place_sketch(controls: Any, sketch_value: Any, start_s: Any, end_s: Any, total_frames: int) -> tuple[str, int]:
    """The global controls JSON with the sketcher's keyframes stretched over ``start_s``–``end_s``
    seconds of the timeline (the sketch's first keyed frame → ``start_s``, its last → ``end_s``):
    a path drawn once can span a whole 60 s timeline. Returns (JSON, keyframes placed);
    ValueError naming the field."""
    from ui.control_model import parse_sketch

    try:
        a, b = (int(round(float(v) * FPS)) for v in (start_s, end_s))
    except (TypeError, ValueError):
        raise ValueError(f"sketch time range: {start_s!r}–{end_s!r} s is not two numbers") from None
    if not 0 <= a < b <= total_frames - 1:
        raise ValueError(f"sketch time range: {start_s}–{end_s} s must lie within the timeline "
                         f"(0–{(total_frames - 1) / FPS:g} s), start before end")
    _, joints = parse_sketch(sketch_value, sk.MAX_FRAMES)
    if not joints:
        raise ValueError("the sketcher has no keyframes: draw a path first")
    frames = [k["frame"] for kfs in joints.values() for k in kfs]
    f0, f1 = min(frames), max(frames)
    scale = (b - a) / (f1 - f0) if f1 > f0 else 0.0
    placed: dict[str, list[dict[str, Any]]] = {}
    for name, kfs in joints.items():
        by_frame = {int(round(a + (k["frame"] - f0) * scale)): k for k in kfs}   # squeezed: the last wins
        placed[name] = [{**k, "frame": f - a} for f, k in sorted(by_frame.items())]
    n = sum(len(v) for v in placed.values())
    return place_editor_keyframes(controls, {"joints": placed}, a), n


def add_contact(controls: Any, kind: Any, point: Any, facing: Any, joint: Any, start_s: Any, end_s: Any,
                total_frames: int) -> str:
    """The global controls JSON with one contact more (``omni.scene_contacts``: a sit facing
    ``facing`` degrees, a stand / touch of ``joint``) at ``point`` ("x, z" metres) over
    ``start_s``–``end_s`` global seconds; ValueError naming the field."""
    from omni.scene_contacts import parse_contacts

    try:
        x, z = (float(v) for v in str(point).replace(";", ",").split(","))
    except ValueError:
        raise ValueError(f"contact point: {str(point)[:40]!r} is not 'x, z' in metres") from None
    try:
        span = [float(start_s), float(end_s)]
    except (TypeError, ValueError):
        raise ValueError(f"contact time range: {start_s!r}–{end_s!r} s is not two numbers") from None
    contact: dict[str, Any] = {"type": kind, "at": [x, z], "time": span}
    if kind == "sit":
        contact["facing_deg"] = float(facing or 0.0)
    else:
        contact["joint"] = joint
    try:
        parse_contacts([contact], total_frames, "contact")
    except ValueError as err:
        raise ValueError(str(err).replace("contact[0]", "contact", 1)) from None
    data = _controls_with_list(controls, "contacts")
    data["contacts"].append(contact)
    return json.dumps(data, indent=1)


def _controls_with_list(controls: Any, key: str) -> dict[str, Any]:
    """The global controls JSON (blank: ``{}``) as an object with a list under ``key``."""
    text = (controls or "").strip()
    try:
        data = json.loads(text) if text else {}
    except json.JSONDecodeError as e:
        raise ValueError(f"keyframes & constraints: malformed JSON at line {e.lineno}: {e.msg}") from None
    if not isinstance(data, dict) or not isinstance(data.get(key, []), list):
        raise ValueError(f"keyframes & constraints: expected an object whose {key} are a list")
    data.setdefault(key, [])
    return data


KEEP_OUT = {"type": "no_penetration", "joints": "all", "radius": 0.03}


def add_keep_out(controls: Any) -> str:
    """The global controls JSON with :data:`KEEP_OUT` (every joint 3 cm clear of the scene) once."""
    data = _controls_with_list(controls, "constraints")
    if KEEP_OUT not in data["constraints"]:
        data["constraints"].append(dict(KEEP_OUT))
    return json.dumps(data, indent=1)


def timeline_scene(example: Any, upload: Any) -> Any:
    """The timeline's scene: an uploaded file, else the chosen example, else None."""
    if upload:
        return load_scene_file(upload, Path(str(upload)).name)
    if example in (None, "", "none"):
        return None
    return load_scene_file(example)


def timeline_figure(tl: Timeline | None) -> Any:
    """Segments as coloured bars over time, keyframes as ticks, constraint ranges as lines."""
    import plotly.graph_objects as go

    fig = go.Figure()
    if tl is not None:
        for i, s in enumerate(tl.segments):
            fig.add_trace(go.Bar(x=[s.frames / FPS], y=["segments"], base=[s.start / FPS], orientation="h",
                                 marker_color=_PALETTE[i % len(_PALETTE)], name=f"{i + 1}: {s.prompt[:40]}",
                                 text=[f"{i + 1}. {s.prompt[:28]}"], textposition="inside",
                                 hovertext=f"{s.prompt} · {s.start / FPS:g}–{s.end / FPS:g} s"))
        keys = [(k.frame / FPS, name) for name, kfs in tl.joints.items() for k in kfs]
        if keys:
            fig.add_trace(go.Scatter(x=[t for t, _ in keys], y=["keyframes"] * len(keys), mode="markers",
                                     marker=dict(symbol="line-ns-open", size=14, color="#e5e7eb"),
                                     hovertext=[f"{n} @ {t:g} s" for t, n in keys], name="keyframes"))
        for c in tl.constraints:
            a, b = c.frame_range(tl.total_frames)
            fig.add_trace(go.Scatter(x=[a / FPS, b / FPS], y=["constraints"] * 2, mode="lines",
                                     line=dict(width=6, color="#f87171"), name=c.type, hovertext=c.describe()))
        for c in tl.contacts:
            a, b = c["frames"]
            fig.add_trace(go.Scatter(x=[a / FPS, b / FPS], y=["contacts"] * 2, mode="lines",
                                     line=dict(width=6, color="#34d399"), name=c["type"],
                                     hovertext=f"{c['type']} at {c['at']} · {a / FPS:g}–{b / FPS:g} s"))
    fig.update_layout(height=180, margin=dict(l=10, r=10, t=10, b=30), barmode="stack", showlegend=False,
                      paper_bgcolor="rgba(0,0,0,0)", plot_bgcolor="rgba(0,0,0,0)",
                      xaxis=dict(title="seconds", range=[0, max(tl.total_frames / FPS if tl else 10, 1)]))
    return fig


def report_markdown(summary: dict[str, Any]) -> str:
    s = summary.get("settings", {})
    seams = s.get("seams") or {}
    f = lambda v: "–" if v is None else f"{v:.2f}"  # noqa: E731
    lines = [f"**{summary['length_seconds']:g} s** in {len(s.get('windows', []))} windows · "
             f"{summary['seconds']:.1f} s to make",
             "", "| seams (±10 frames of a join vs inside) | near joins | inside | ratio (target ≤ 1.3) |",
             "|---|---|---|---|",
             f"| acceleration m/s² | {f(seams.get('accel_seam_m_s2'))} | {f(seams.get('accel_inside_m_s2'))} | "
             f"{f(seams.get('accel_ratio'))} {'✓' if seams.get('accel_within_target') else '✗'} |",
             f"| foot skating | {f(seams.get('skating_seam'))} | {f(seams.get('skating_inside'))} | "
             f"{f(seams.get('skating_ratio'))} {'✓' if seams.get('skating_within_target') else '✗'} |"]
    m = (summary.get("metrics") or [{}])[0]
    if m.get("num_keyframes"):
        lines.append(f"\nkeyframes: {m['num_keyframes']}, max error {m['max_error_m'] * 100:.1f} cm")
    for p in s.get("probes", []):
        lines.append(f"\nsegment {p['segment'] + 1} ({html.escape(p['prompt'][:60])}): probe **{p['label']}** "
                     f"{'passed ✓' if p['passed'] else 'failed ✗ — ' + html.escape(', '.join(p['failed']))}")
    for rows in s.get("constraint_report", [])[:1]:
        for r in rows:
            lines.append(f"\nconstraint {r['constraint']} ({r['type']}): {r['frames_violated']} frames violated, "
                         f"deepest {r['max_depth_m'] * 100:.1f} cm")
    return "\n".join(lines)


def state_text(state: Any, windows: int) -> str:
    from ui.results import progress_html

    if state.phase == "waiting":
        return progress_html("waiting", "waiting for a free slot…")
    if state.phase == "running":
        if not state.total:
            return progress_html("running", "starting…")
        per = max(state.total // max(windows, 1), 1)
        w = min((state.step - 1) // per + 1, windows)
        return progress_html("running", f"window {w} / {windows} · step {state.step} / {state.total}",
                             state.step, state.total)
    if state.phase == "exporting":
        return progress_html("running", "writing GLB / BVH / MP4 / GIF…", state.total, state.total)
    if state.phase == "done":
        return progress_html("done", "✓ done", 1, 1)
    if state.phase == "cancelled":
        return progress_html("cancelled", "cancelled")
    return progress_html("error", f"⚠ Cannot generate: {state.error}")


# ----------------------------------------------------------------------------------- the card
class TimelineCard:
    """``build_studio(cards=[TimelineCard()])`` (a new instance per studio)."""

    title = "Timeline · long motions"
    subtitle = (f"several prompts in a row, up to {MAX_TOTAL_FRAMES // FPS} s: each segment at least "
                f"{MIN_SEGMENT_FRAMES / FPS:g} s; keyframes and constraints in global time")

    def render(self, ctx: Any) -> None:
        with gr.Row(equal_height=False, elem_classes="omni-wrap-row"):
            with gr.Column(scale=3, min_width=320):
                self.table = gr.Dataframe(value=DEFAULT_SEGMENTS, headers=SEGMENT_COLUMNS, datatype=["str", "number"],
                                          column_count=(2, "fixed"), interactive=True, label="Segments (click a row to select it)",
                                          elem_id="omni-timeline-table")
                with gr.Row(elem_classes="omni-wrap-row"):
                    self.add = gr.Button("+ Add segment", size="sm", elem_id="omni-timeline-add")
                    self.up = gr.Button("▲ Move up", size="sm", elem_id="omni-timeline-up")
                    self.down = gr.Button("▼ Move down", size="sm", elem_id="omni-timeline-down")
                    self.remove = gr.Button("✕ Remove", size="sm", elem_id="omni-timeline-remove")
                self.selected = gr.Number(value=1, precision=0, minimum=1, label="Selected segment",
                                          elem_id="omni-timeline-selected", min_width=120)
                initial = parse_timeline_text(timeline_text(DEFAULT_SEGMENTS, ""))
                self.status = gr.Markdown(f"{len(initial.segments)} segment(s), {initial.total_frames / FPS:g} s",
                                          elem_id="omni-timeline-status")
            with gr.Column(scale=3, min_width=320):
                self.figure = gr.Plot(value=timeline_figure(initial), label="Timeline", elem_id="omni-timeline-figure")
                self.controls = gr.Code(value="", language="json", lines=6, elem_id="omni-timeline-controls",
                                        label="Keyframes, constraints & contacts (global time): "
                                              "{\"joints\": …, \"constraints\": […], \"contacts\": […]}")
                with gr.Row(elem_classes="omni-wrap-row"):
                    self.place = gr.Button("Place the editor's keyframes at the selected segment", size="sm",
                                           elem_id="omni-timeline-place")
                    self.overlap = gr.Slider(0.5, 3.0, value=2.0, step=0.1, label="Window overlap (s)", min_width=160)
                with gr.Row(elem_classes="omni-wrap-row"):      # the sketcher in global time
                    self.sketch_from = gr.Number(value=0.0, label="Sketch from (s)", min_width=100,
                                                 elem_id="omni-timeline-sketch-from")
                    self.sketch_to = gr.Number(value=10.0, label="to (s)", min_width=100, elem_id="omni-timeline-sketch-to")
                    self.place_sketch = gr.Button("Stretch the sketch over these seconds", size="sm",
                                                  elem_id="omni-timeline-place-sketch")
                with gr.Row(elem_classes="omni-wrap-row"):      # a scene for the whole timeline
                    self.scene = gr.Dropdown(["none", *SCENE_EXAMPLES], value="none", label="Scene",
                                             elem_id="omni-timeline-scene", min_width=140)
                    self.scene_file = gr.File(label="…or a scene mesh (.glb .gltf .obj .ply)", file_types=list(SCENE_SUFFIXES),
                                              type="filepath", height=100, elem_id="omni-timeline-scene-upload")
                    self.keep_out = gr.Button("Keep the body out of the scene", size="sm", elem_id="omni-timeline-keep-out")
                with gr.Row(elem_classes="omni-wrap-row"):      # a contact on the scene, in global time
                    self.c_kind = gr.Radio(["sit", "stand", "touch"], value="sit", label="Contact", min_width=160)
                    self.c_point = gr.Textbox(label="at x, z (m)", placeholder="1.0, 1.2", min_width=100,
                                              elem_id="omni-timeline-contact-point")
                    self.c_facing = gr.Number(value=0.0, label="Facing ° (sit)", min_width=90)
                    self.c_joint = gr.Dropdown(["left_foot", "right_foot", "left_wrist", "right_wrist", "head"],
                                               value="right_wrist", label="Joint (stand / touch)", min_width=120)
                    self.c_from = gr.Number(value=4.0, label="From (s)", min_width=80, elem_id="omni-timeline-contact-from")
                    self.c_to = gr.Number(value=6.0, label="To (s)", min_width=80, elem_id="omni-timeline-contact-to")
                    self.add_contact = gr.Button("Add the contact", size="sm", elem_id="omni-timeline-add-contact")
                self.scene_info = gr.Markdown("No scene: the timeline runs on an empty floor.",
                                              elem_id="omni-timeline-scene-info")
        with gr.Row(elem_classes="omni-run-row"):
            self.run = gr.Button("Generate the timeline", variant="primary", elem_id="omni-timeline-run")
            self.cancel = gr.Button("Cancel", elem_id="omni-timeline-cancel")
        self.progress = gr.HTML("", elem_id="omni-timeline-progress")
        with gr.Row(equal_height=False):
            self.model = gr.Model3D(label="Timeline motion", height=340, clear_color=(0.06, 0.09, 0.16, 1.0),
                                    elem_id="omni-timeline-model", interactive=False)
            with gr.Column():
                self.report = gr.Markdown("", elem_id="omni-timeline-report")
                self.files = gr.File(label="Downloads", file_count="multiple", interactive=False)
        self.fresh = gr.State(None)

    # ------------------------------------------------------------------ events
    def listen(self, ctx: Any) -> None:
        from ui.control_model import table_to_control
        from ui.studio import session_of

        engine, pc, editor = ctx.engine, ctx.prompt, ctx.editor
        quick = dict(api_visibility="private", show_progress="hidden")
        ok = lambda m: f"<span class='omni-ok'>✓ {html.escape(m)}</span>"  # noqa: E731
        bad = lambda m: f"<span class='omni-err'>⚠ {html.escape(m)}</span>"  # noqa: E731

        def refresh(table: Any, controls: str, overlap: Any) -> list[Any]:
            try:
                tl = parse_timeline_text(timeline_text(table, controls, overlap))
            except ValueError as e:
                return [gr.skip(), bad(str(e))]
            n = sum(len(v) for v in tl.joints.values())
            return [timeline_figure(tl), ok(f"{len(tl.segments)} segment(s), {tl.total_frames / FPS:g} s; "
                                            f"{n} keyframe(s), {len(tl.constraints)} constraint(s), "
                                            f"{len(tl.contacts)} contact(s)")]

        views = [self.figure, self.status]
        for ev in (self.table.change, self.controls.change, self.overlap.release):
            ev(refresh, [self.table, self.controls, self.overlap], views, **quick)

        def on_select(evt: gr.SelectData) -> Any:
            idx = evt.index[0] if isinstance(evt.index, (list, tuple)) else evt.index
            return int(idx) + 1

        self.table.select(on_select, None, self.selected, **quick)

        def edit(table: Any, selected: Any, action: str) -> list[Any]:
            rows = [r for r in _rows(table) if any(str(c).strip() for c in r if c is not None)]
            i = int(selected or 1) - 1
            if action == "add":
                rows.append(["a person stands still", 3.0])
                return [rows, len(rows)]
            if not 0 <= i < len(rows):
                return [gr.skip(), gr.skip()]
            if action == "remove" and len(rows) > 1:
                rows.pop(i)
                i = min(i, len(rows) - 1)
            elif action == "up" and i > 0:
                rows[i - 1], rows[i] = rows[i], rows[i - 1]
                i -= 1
            elif action == "down" and i < len(rows) - 1:
                rows[i + 1], rows[i] = rows[i], rows[i + 1]
                i += 1
            return [rows, i + 1]

        for button, action in ((self.add, "add"), (self.up, "up"), (self.down, "down"), (self.remove, "remove")):
            button.click(lambda t, s, a=action: edit(t, s, a), [self.table, self.selected],
                         [self.table, self.selected], **quick)

        def on_place(table: Any, selected: Any, controls: str, ed_table: Any, unit: str, length_s: Any) -> list[Any]:
            try:
                segs = segments_from_table(table)
                i = int(selected or 1) - 1
                if not 0 <= i < len(segs):
                    raise ValueError(f"selected segment: {i + 1} is not one of 1..{len(segs)}")
                start = int(round(sum(s["seconds"] for s in segs[:i]) * FPS))
                frames = int(round(float(length_s) * FPS))
                control = table_to_control(ed_table, frames, unit)
                if not control["joints"]:
                    raise ValueError("the controls cell has no keyframes to place")
                text = place_editor_keyframes(controls, control, start)
            except (ValueError, TypeError) as e:
                return [gr.skip(), bad(str(e))]
            n = sum(len(v) for v in control["joints"].values())
            return [text, ok(f"placed {n} keyframe(s) at segment {i + 1} (from {start / FPS:g} s)")]

        self.place.click(on_place, [self.table, self.selected, self.controls, editor.table, editor.time_unit,
                                    pc.length], [self.controls, self.status], **quick)

        def on_place_sketch(table: Any, controls: str, sketch: Any, t0: Any, t1: Any) -> list[Any]:
            try:
                total = parse_timeline_text(timeline_text(table, "")).total_frames
                text, n = place_sketch(controls, sketch, t0, t1, total)
            except (ValueError, TypeError) as e:
                return [gr.skip(), bad(str(e))]
            return [text, ok(f"stretched the sketch's {n} keyframe(s) over {float(t0):g}–{float(t1):g} s")]

        self.place_sketch.click(on_place_sketch, [self.table, self.controls, editor.sketcher, self.sketch_from,
                                                  self.sketch_to], [self.controls, self.status], **quick)

        def on_keep_out(controls: str) -> list[Any]:
            try:
                return [add_keep_out(controls), ok("every joint keeps 3 cm clear of the scene")]
            except ValueError as e:
                return [gr.skip(), bad(str(e))]

        self.keep_out.click(on_keep_out, self.controls, [self.controls, self.status], **quick)

        def on_add_contact(table: Any, controls: str, kind: Any, point: Any, facing: Any, joint: Any, t0: Any,
                           t1: Any) -> list[Any]:
            try:
                total = parse_timeline_text(timeline_text(table, "")).total_frames
                text = add_contact(controls, kind, point, facing, joint, t0, t1, total)
            except (ValueError, TypeError) as e:
                return [gr.skip(), bad(str(e))]
            return [text, ok(f"{kind} at ({point}) over {float(t0):g}–{float(t1):g} s: placed on the scene's "
                             f"surfaces when the timeline runs")]

        self.add_contact.click(on_add_contact, [self.table, self.controls, self.c_kind, self.c_point, self.c_facing,
                                                self.c_joint, self.c_from, self.c_to], [self.controls, self.status],
                               **quick)

        def on_scene(example: Any, upload: Any, request: gr.Request) -> str:
            try:
                scene = timeline_scene(example, upload)
            except (ValueError, OSError) as e:
                msg = note_user_error("timeline scene", session_of(request), str(e).replace(str(upload), Path(str(upload)).name))
                return bad(msg)
            if scene is None:
                return "No scene: the timeline runs on an empty floor."
            return ok(f"scene {scene.name}: {len(scene.parts)} part(s), {len(scene.faces)} triangles — in the result's "
                      f"GLB; no_penetration constraints use it")

        for ev in (self.scene.change, self.scene_file.change):
            ev(on_scene, [self.scene, self.scene_file], self.scene_info, **quick)

        async def on_run(table, controls, overlap, scene, scene_file, seed, preset, request: gr.Request):
            session = session_of(request)
            try:
                tl = parse_timeline_text(timeline_text(table, controls, overlap))
                run = start_timeline_run(engine, session, tl, seed, preset, timeline_scene(scene, scene_file))
            except ValueError as e:
                msg = note_user_error("timeline", session, e)
                yield {self.progress: bad(f"Cannot generate: {msg}")}
                return
            windows = len(plan_windows(tl))
            async for state in run.updates(min_interval_s=0.1):
                upd: dict[Any, Any] = {self.progress: state_text(state, windows)}
                if state.phase == "done" and state.record is not None:
                    rec = state.record
                    upd.update({self.fresh: rec.glb[0], self.files: [*rec.glb, *rec.bvh, *rec.mp4, *rec.gif, rec.npy, rec.metrics_json],
                                self.report: report_markdown(rec.summary())})
                yield upd

        ev = self.run.click(on_run, [self.table, self.controls, self.overlap, self.scene, self.scene_file, pc.seed, pc.preset],
                            [self.progress, self.fresh, self.files, self.report],
                            concurrency_limit=engine.slots.size, concurrency_id=CONCURRENCY_ID, trigger_mode="once",
                            api_visibility="private", show_progress="hidden")
        # Model3D ignores values streamed by a generator (as in ui.studio): set it afterwards.
        ev.then(lambda glb: glb if glb else gr.skip(), self.fresh, self.model, **quick)

        def on_cancel(request: gr.Request) -> str:
            from ui.results import progress_html

            n = engine.sessions.cancel_session(session_of(request))
            return progress_html("cancelled", "cancelled") if n else progress_html("idle", "nothing to cancel")

        self.cancel.click(on_cancel, None, self.progress, queue=False, api_visibility="private")
        self.cancel.click(None, None, None, cancels=[ev], api_visibility="private")
        _wire_api(engine)


def _wire_api(engine: Any) -> None:
    """``/generate_long`` and ``/validate_timeline`` (see the module docstring)."""
    from ui.studio import session_of

    with gr.Column(visible=False):
        a_tl = gr.Textbox(label="timeline")
        a_seed = gr.Number(label="seed", value=0, precision=0)
        a_preset = gr.Textbox(label="preset", value="fast")
        a_scene = gr.File(label="scene", type="filepath")
        a_example = gr.Textbox(label="example", value="")
        o_glb, o_bvh, o_json = gr.File(label="glb"), gr.File(label="bvh"), gr.Textbox(label="report")
        b_gen = gr.Button("generate_long")

    async def api_generate_long(timeline: str, seed: int, preset: str, scene: str | None = None, example: str = "",
                                request: gr.Request = None):
        """Generate a timeline (JSON, see omni.long_motion), optionally in a scene (an uploaded mesh, or an example:
        room / low_doorway / stairs): streams status JSON, then (GLB with the scene, BVH, report JSON)."""
        session = session_of(request)
        try:
            tl = parse_timeline_text(timeline)
            run = start_timeline_run(engine, session, tl, seed, preset, api_scene(scene, example, required=False))
        except (ValueError, OSError) as e:
            text = str(e) if not scene else str(e).replace(str(scene), Path(str(scene)).name)
            raise user_error("api /generate_long", session, f"Cannot generate: {text}") from None
        async for out in api_updates(run, "api /generate_long", session):
            yield out

    b_gen.click(api_generate_long, [a_tl, a_seed, a_preset, a_scene, a_example], [o_glb, o_bvh, o_json],
                api_name="generate_long",
                concurrency_limit=engine.slots.size, concurrency_id=CONCURRENCY_ID)

    def api_validate_timeline(timeline: str) -> str:
        """Validate a timeline JSON: {"ok", "errors", "seconds"} as a JSON string."""
        if not isinstance(timeline, str) or len(timeline) > MAX_TIMELINE_CHARS:
            errors = [f"timeline: must be JSON text of at most {MAX_TIMELINE_CHARS // 1024} kB"]
        else:
            errors = validate_timeline(timeline) if timeline.lstrip().startswith("{") else [
                "timeline: must be a JSON object"]
        seconds = None if errors else Timeline.from_json(timeline).total_frames / FPS
        return json.dumps({"ok": not errors, "errors": errors, "seconds": seconds})

    gr.api(api_validate_timeline, api_name="validate_timeline", concurrency_limit=None)


__all__ = ["TimelineCard", "TimelinePipeline", "TimelineRequest", "timeline_text", "segments_from_table",
           "place_editor_keyframes", "place_sketch", "add_keep_out", "add_contact", "timeline_scene", "timeline_figure"]
