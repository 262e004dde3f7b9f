"""The "bring your own motion" card: upload a BVH / .npy, see what was detected, and use the motion.

Three uses, each a small preset-like card (library: ``omni.control`` builders, ``omni.motion_use``):

* **Follow** its path / keep its joints: chosen joints and axes over a time range, as keyframes
  at a chosen density, written into the control editor (then Generate as usual).
* **In-between** its poses: the poses at two times become the ends of a new motion (editor).
* **Edit** it: keep it outside a time window (and/or on chosen joints) and regenerate the rest
  with the prompt of cell 1; the run streams here and the kept part is put back exactly.

API (``gradio_client``): ``/import_motion(file, joint_map)`` -> (preview GLB, report JSON);
``/motion_control(file, use JSON)`` -> control JSON; ``/use_motion(file, use JSON, prompt, seed,
preset)`` -> (GLB, BVH, metrics JSON), streamed like ``/generate``.

Uploads are size-limited (``MAX_MOTION_BYTES``; the server's own limit is ``app.MAX_UPLOAD``);
messages name the uploaded file, never a server path.
"""
from __future__ import annotations

import dataclasses
import html
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gradio as gr
import numpy as np

from omni.control_from_motion import model_frame
from omni.export import write_glb, write_npy
from omni.motion.skeleton import FPS, JOINT_NAMES, MAX_FRAMES
from omni.motion_use import MotionUse
from ui.errors import note_user_error, user_error
from ui.api_stream import api_updates

MAX_MOTION_BYTES: int = 16 * 2**20
MOTION_TYPES: list[str] = [".bvh", ".gz", ".npy"]
CONCURRENCY_ID = "omni-generate"          # the studio's one generation queue (ui.studio)


# ----------------------------------------------------------------------------------- engine side

class EditingPipeline:
    """The studio's pipeline with a ``MotionEdit`` applied to every result: the kept part of the
    motion is put back exactly and the joins are crossfaded (``MotionEdit.apply``). The metrics and
    keyframe errors stay those of the generation itself (how well it met the kept part)."""

    def __init__(self, inner: Any, edit: Any) -> None:
        self.inner, self.edit = inner, edit

    def generate(self, *args: Any, **kwargs: Any) -> Any:
        result = self.inner.generate(*args, **kwargs)
        joints = self.edit.apply(result.joints)
        settings = dict(result.settings, motion_edit=self.edit.join_report(joints[0]))
        return dataclasses.replace(result, joints=joints, settings=settings)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def _public(message: str, path: str | None, name: str) -> str:
    """A message with the server's path of an upload replaced by the file's own name."""
    text = str(message)
    if path:
        text = text.replace(str(path), name)
    return text


def import_upload(path: Any, joint_map: str | None, store: Any, name: str | None = None) -> dict[str, Any]:
    """Import an uploaded file; returns the card's state (joints saved beside the outputs).

    ``{"npy", "glb", "name", "frames", "seconds", "report"}``; ValueError with a public message.
    """
    from omni.io import load_motion

    if not path:
        raise ValueError("upload a .bvh / .bvh.gz or a joints / features .npy first")
    p = Path(str(path))
    name = name or p.name
    size = p.stat().st_size
    if size > MAX_MOTION_BYTES:
        raise ValueError(f"{name}: {size / 2**20:.1f} MB is more than the {MAX_MOTION_BYTES // 2**20} MB limit "
                         "(gzip a BVH: .bvh.gz files are read directly)")
    options: dict[str, Any] = {}
    text = (joint_map or "").strip()
    if text:
        if text.startswith("{"):
            try:
                options["joint_map"] = json.loads(text)
            except json.JSONDecodeError as e:
                raise ValueError(f"joint map: malformed JSON at line {e.lineno}: {e.msg}") from None
        else:
            options["joint_map"] = text          # a convention name ("mixamo", "topology", ...)
    try:
        motion = load_motion(p, **options) if options else load_motion(p)
    except ValueError as e:
        raise ValueError(_public(str(e), str(p), name)) from None
    report = json.loads(_public(json.dumps(motion.report.to_dict()), str(p), name))
    report["source"] = name
    folder = store.new_folder("exports")
    try:
        npy = write_npy(folder / "motion.npy", motion.joints)
        placed, _ = model_frame(motion.joints[:MAX_FRAMES * 3], origin=0)
        glb = write_glb(folder / "motion.glb", placed.astype(np.float32), fps=FPS)
    except ValueError as e:   # imported, but not a body we can show (e.g. a zero-length bone)
        shutil.rmtree(folder, ignore_errors=True)
        raise ValueError(f"{name}: {_public(str(e), str(p), name)}") from None
    return {"npy": str(npy), "glb": str(glb), "name": name, "frames": motion.num_frames,
            "seconds": round(motion.duration, 2), "report": report,
            "summary": _public(motion.report.summary(), str(p), name)}


def _motion(state: dict[str, Any] | None) -> np.ndarray:
    if not state or not state.get("npy"):
        raise ValueError("upload a motion first")
    return np.load(state["npy"], allow_pickle=False)


def build_use(state: dict[str, Any] | None, use: dict[str, Any]) -> tuple[dict[str, Any], Any]:
    """(control dict, MotionEdit | None) for the uploaded motion; ValueError naming the field."""
    motion = _motion(state)
    spec, edit = MotionUse.from_dict(use).build(motion)
    control = spec.to_dict()
    control.setdefault("meta", {})["source"] = state.get("name", "upload")
    return control, edit


def report_markdown(state: dict[str, Any]) -> str:
    r = state["report"]
    lines = [f"**{html.escape(state['name'])}** · {state['seconds']:g} s · {state['frames']} frames at 20 fps",
             "", "| detected | |", "|---|---|",
             f"| joint map | `{r['joint_map']}` — {html.escape(r['joint_map_reason'])} |",
             f"| units | {html.escape(str(r['units']))} (body height {r['height_m']:.2f} m) |",
             f"| up axis | {r['up_axis']}{' (rotated to +y)' if r['up_axis'] != '+y' else ''} |",
             f"| frame rate | {r['fps_in']:g} fps → 20 fps |",
             f"| leading T-pose | {str(r['tpose_frames']) + ' frames dropped' if r['tpose_frames'] else 'none'} |",
             f"| floor | {html.escape(r['floor'])} |"]
    lines += [f"| note | {html.escape(n)} |" for n in r.get("notes", [])]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------- the card

@dataclass
class _Views:
    upload: gr.File
    joint_map: gr.Textbox
    reimport: gr.Button
    report: gr.Markdown
    preview: gr.Model3D
    mapping: gr.Code
    state: gr.State
    f_joints: gr.Dropdown
    f_axes: gr.Radio
    f_from: gr.Number
    f_to: gr.Textbox
    f_every: gr.Slider
    f_apply: gr.Button
    i_a: gr.Number
    i_b: gr.Textbox
    i_length: gr.Textbox
    i_apply: gr.Button
    e_from: gr.Number
    e_to: gr.Textbox
    e_win_a: gr.Textbox
    e_win_b: gr.Textbox
    e_keep: gr.Dropdown
    e_run: gr.Button
    e_progress: gr.HTML
    e_model: gr.Model3D
    e_files: gr.File
    e_report: gr.Markdown
    e_fresh: gr.State


class MotionImportCard:
    """``build_studio(cards=[MotionImportCard()])`` (a new instance per studio)."""

    title = "Bring your own motion"
    subtitle = ("upload a BVH (any rig: Mixamo, CMU, LAFAN1, SMPL, Biped, Unreal, ...) or a joints / features .npy; "
                "follow its path, in-between its poses, or edit it")

    def render(self, ctx: Any) -> None:
        with gr.Row(equal_height=False, elem_classes="omni-wrap-row"):
            with gr.Column(scale=2, min_width=300):
                upload = gr.File(label=f"Motion file (.bvh, .bvh.gz, .npy; ≤ {MAX_MOTION_BYTES // 2**20} MB)",
                                 file_types=MOTION_TYPES, type="filepath", height=110, elem_id="omni-motion-upload")
                with gr.Accordion("Joint map override (JSON or a convention name)", open=False):
                    joint_map = gr.Textbox(label="joint_map", lines=3, placeholder='mixamo · topology · {"pelvis": "Hips", ...}',
                                           elem_id="omni-motion-jointmap")
                    reimport = gr.Button("Re-import with this map", size="sm")
                    mapping = gr.Code(label="the map used (copy, edit, paste above)", language="json", lines=6)
            with gr.Column(scale=3, min_width=320):
                preview = gr.Model3D(label="Uploaded motion (model frame: starts at the origin facing +z)", height=300,
                                     clear_color=(0.06, 0.09, 0.16, 1.0), elem_id="omni-motion-preview", interactive=False)
        report = gr.Markdown("No motion yet: upload one above.", elem_id="omni-motion-report")
        state = gr.State(None)
        with gr.Tabs():
            with gr.Tab("Follow its path / keep joints", elem_id="omni-motion-tab-follow"):
                gr.Markdown("Chosen joints of the upload become keyframes: `pelvis` + `xz` walks its path; "
                            "the wrists + `xyz` keep its hands.", elem_classes="omni-hint")
                with gr.Row(elem_classes="omni-wrap-row"):
                    f_joints = gr.Dropdown(list(JOINT_NAMES), value=["pelvis"], multiselect=True, label="Joints",
                                           elem_id="omni-motion-follow-joints")
                    f_axes = gr.Radio(["xz", "xyz", "y"], value="xz", label="Axes", min_width=160)
                with gr.Row(elem_classes="omni-wrap-row"):
                    f_from = gr.Number(value=0.0, label="From (s)", min_width=90)
                    f_to = gr.Textbox(value="", label="To (s, blank = up to 9.8 s)", min_width=90,
                                      elem_id="omni-motion-follow-to")
                    f_every = gr.Slider(1, 40, value=5, step=1, label="A keyframe every N frames", min_width=200)
                f_apply = gr.Button("Use as control", variant="secondary", elem_id="omni-motion-follow")
            with gr.Tab("In-between its poses", elem_id="omni-motion-tab-inbetween"):
                gr.Markdown("Its poses at two times become the first and last pose of a new motion.",
                            elem_classes="omni-hint")
                with gr.Row(elem_classes="omni-wrap-row"):
                    i_a = gr.Number(value=0.0, label="First pose at (s)", min_width=90)
                    i_b = gr.Textbox(value="", label="Last pose at (s, blank = the end)", min_width=90)
                    i_length = gr.Textbox(value="", label="New motion length (s, blank = the same)", min_width=90)
                i_apply = gr.Button("Use as control", variant="secondary", elem_id="omni-motion-inbetween")
            with gr.Tab("Edit it", elem_id="omni-motion-tab-edit"):
                gr.Markdown("Keep the upload outside a window (and the chosen joints throughout) and regenerate the "
                            "rest with the prompt and settings of cell 1.", elem_classes="omni-hint")
                with gr.Row(elem_classes="omni-wrap-row"):
                    e_from = gr.Number(value=0.0, label="Clip from (s)", min_width=90, elem_id="omni-motion-clip-from")
                    # Text, not gr.Number, for the optional times: blank must stay blank, never become 0.
                    e_to = gr.Textbox(value="", label="Clip to (s, blank = up to 9.8 s)", min_width=90,
                                      elem_id="omni-motion-clip-to")
                    e_win_a = gr.Textbox(value="", label="Regenerate from (s in the clip)", min_width=90,
                                         elem_id="omni-motion-window-from")
                    e_win_b = gr.Textbox(value="", label="Regenerate to (s in the clip)", min_width=90,
                                         elem_id="omni-motion-window-to")
                e_keep = gr.Dropdown(list(JOINT_NAMES), value=[], multiselect=True, label="Keep these joints throughout")
                e_run = gr.Button("Generate the edit", variant="primary", elem_id="omni-motion-edit")
                e_progress = gr.HTML("", elem_id="omni-motion-edit-progress")
                with gr.Row(equal_height=False):
                    e_model = gr.Model3D(label="Edited motion", height=300, clear_color=(0.06, 0.09, 0.16, 1.0),
                                         elem_id="omni-motion-edit-model", interactive=False)
                    with gr.Column():
                        e_report = gr.Markdown("", elem_id="omni-motion-edit-report")
                        e_files = gr.File(label="Downloads", file_count="multiple", interactive=False)
                e_fresh = gr.State(None)
        self.v = _Views(upload, joint_map, reimport, report, preview, mapping, state, f_joints, f_axes, f_from, f_to,
                        f_every, f_apply, i_a, i_b, i_length, i_apply, e_from, e_to, e_win_a, e_win_b, e_keep, e_run,
                        e_progress, e_model, e_files, e_report, e_fresh)

    # ------------------------------------------------------------------ events
    def listen(self, ctx: Any) -> None:
        from ui import editor as ed_mod
        from ui.studio import session_of

        v, engine, pc, editor = self.v, ctx.engine, ctx.prompt, ctx.editor
        quick = dict(api_visibility="private", show_progress="hidden")

        def on_import(path: Any, joint_map: str, request: gr.Request) -> list[Any]:
            try:
                st = import_upload(path, joint_map, engine.store, _upload_name(path))
            except (ValueError, OSError) as e:
                msg = note_user_error("motion upload", session_of(request), e)
                return [f"<span class='omni-err'>⚠ {html.escape(msg)}</span>", None, None, ""]
            mapping = st["report"].get("mapping")
            return [report_markdown(st), st["glb"], st, json.dumps(mapping, indent=1) if mapping else ""]

        outs = [v.report, v.preview, v.state, v.mapping]
        v.upload.upload(on_import, [v.upload, v.joint_map], outs, **quick)
        v.reimport.click(on_import, [v.upload, v.joint_map], outs, **quick)

        def to_editor(st: dict | None, use: dict[str, Any], what: str) -> list[Any]:
            try:
                control, _ = build_use(st, _optional_seconds(use))
            except ValueError as e:   # the editor's status line says what to fix; nothing else changes
                return [*[gr.skip()] * (len(editor.views) - 1), ed_mod.err(str(e)), gr.skip()]
            n = sum(len(k) for k in control["joints"].values())
            views = ed_mod.sync_views(control, control["length"],
                                      message=ed_mod.ok(f"{what} of {st['name']}: {n} keyframe(s) — press Generate"))
            return [*views, control["length"] / FPS]

        def on_follow(st, joints, axes, start, end, every):
            use = {"use": "follow", "joints": list(joints or []) or ["pelvis"], "axes": axes, "start": start or 0.0,
                   "every": int(every), "end": end}
            return to_editor(st, use, "follow")

        def on_inbetween(st, a, b, length):
            return to_editor(st, {"use": "inbetween", "start": a or 0.0, "end": b, "length": length}, "in-between")

        ed_outs = [*editor.views, pc.length]
        v.f_apply.click(on_follow, [v.state, v.f_joints, v.f_axes, v.f_from, v.f_to, v.f_every], ed_outs, **quick)
        v.i_apply.click(on_inbetween, [v.state, v.i_a, v.i_b, v.i_length], ed_outs, **quick)

        async def on_edit(st, start, end, win_a, win_b, keep, prompt, seed, num, preset, request: gr.Request):
            session = session_of(request)
            use: dict[str, Any] = {"use": "edit", "start": start or 0.0, "keep_joints": list(keep or []), "end": end}
            try:
                use = _optional_seconds(use)
                a, b = (_optional_seconds({"window": w})["window"] for w in (win_a, win_b))
                if a is not None or b is not None:
                    use["window"] = [0.0 if a is None else a, b if b is not None else a]
                control, edit = build_use(st, use)
                run = _start_run(engine, session, control, edit, prompt, seed, preset, num)
            except ValueError as e:
                msg = note_user_error("motion edit", session, e)
                yield {v.e_progress: f"<span class='omni-err'>⚠ {html.escape(msg)}</span>"}
                return
            async for state in run.updates(min_interval_s=0.1):
                upd: dict[Any, Any] = {v.e_progress: _state_text(state)}
                if state.phase == "done" and state.record is not None:
                    rec = state.record
                    upd.update({v.e_fresh: rec.glb[0], v.e_files: [*rec.glb, *rec.bvh, *rec.mp4, *rec.gif, rec.npy, rec.control_json,
                                                                   rec.metrics_json],
                                v.e_report: _edit_markdown(rec.settings.get("motion_edit", {}), rec.metrics)})
                yield upd

        ev = v.e_run.click(on_edit, [v.state, v.e_from, v.e_to, v.e_win_a, v.e_win_b, v.e_keep, pc.prompt, pc.seed,
                                     pc.num, pc.preset], [v.e_progress, v.e_fresh, v.e_files, v.e_report],
                           concurrency_limit=engine.slots.size, concurrency_id=CONCURRENCY_ID, trigger_mode="once",
                           api_visibility="private", show_progress="hidden")
        # Model3D ignores values streamed by a generator (as in ui.studio): set it afterwards.
        ev.then(lambda glb: glb if glb else gr.skip(), v.e_fresh, v.e_model, **quick)
        _wire_api(engine)


def _optional_seconds(use: dict[str, Any]) -> dict[str, Any]:
    """Text boxes of optional times -> numbers; blank ones are dropped (the MotionUse default)."""
    out = {}
    for key, value in use.items():
        if isinstance(value, str) and key not in ("use", "axes"):
            if not value.strip():
                continue
            try:
                value = float(value)
            except ValueError:
                raise ValueError(f"motion_use.{key}: {value!r} is not a number of seconds") from None
        if value is not None:
            out[key] = value
    if "window" in use and "window" not in out:
        out["window"] = None
    return out


def _upload_name(path: Any) -> str:
    """The uploaded file's own name (gradio keeps it as the last path component)."""
    return Path(str(path)).name if path else "upload"


def _state_text(state: Any) -> str:
    if state.phase == "waiting":
        return "<span class='omni-sub'>waiting for a free slot…</span>"
    if state.phase == "running":
        return f"<span class='omni-sub'>denoising step {state.step} / {state.total}</span>"
    if state.phase == "exporting":
        return "<span class='omni-sub'>writing GLB / BVH / MP4 / GIF…</span>"
    if state.phase == "done":
        return "<span class='omni-ok'>✓ done: the kept part is the upload's, the rest generated</span>"
    if state.phase == "cancelled":
        return "<span class='omni-sub'>cancelled</span>"
    return f"<span class='omni-err'>⚠ Cannot generate: {html.escape(str(state.error))}</span>"


def _edit_markdown(report: dict[str, Any], metrics: list[dict[str, Any]]) -> str:
    if not report:
        return ""
    joins = ", ".join(f"{j['max_step_m'] * 100:.1f} cm (frames {j['frames'][0]}→{j['frames'][1]})"
                      for j in report.get("joins", [])) or "none (joints-only edit)"
    err = metrics[0].get("mean_error_m") if metrics else None
    return (f"kept {report['kept_frames']} frames, regenerated {report['regenerated_frames']}  \n"
            f"largest step at the joins: {joins}; the upload's own 99th-percentile step "
            f"{report['original_p99_step_m'] * 100:.1f} cm  \n"
            f"generation met the kept part to {'–' if err is None else f'{err * 100:.1f} cm'} on average")


def _start_run(engine: Any, session: str, control: dict[str, Any], edit: Any, prompt: Any, seed: Any,
               preset: Any, num: Any = 1) -> Any:
    """Start a studio run with ``control`` (an edit composites its result). ValueError on bad input."""
    from ui.lifecycle import Run
    from ui.runner import make_request

    request = make_request(prompt, control, control["length"] / FPS, seed if seed is not None else 0, preset,
                           num if num is not None else 1, steps=engine.steps)
    pipeline = engine.pipeline if edit is None else EditingPipeline(engine.pipeline, edit)
    run = Run(pipeline, request, engine.slots, engine.store)
    return engine.sessions.start(session, run, 1)


def _wire_api(engine: Any) -> None:
    """``/import_motion``, ``/motion_control``, ``/use_motion`` (see the module docstring)."""
    from ui.studio import session_of

    with gr.Column(visible=False):
        a_file = gr.File(label="motion", type="filepath")
        a_map = gr.Textbox(label="joint_map", value="")
        a_use = gr.Textbox(label="use")
        a_prompt = gr.Textbox(label="prompt")
        a_seed = gr.Number(label="seed", value=0, precision=0)
        a_preset = gr.Textbox(label="preset", value="default")
        o_glb, o_bvh = gr.File(label="glb"), gr.File(label="bvh")
        o_text, o_report = gr.Textbox(label="json"), gr.Textbox(label="report")
        b_import, b_control, b_use = gr.Button("import"), gr.Button("control"), gr.Button("use")

    def api_import(path: str, joint_map: str, request: gr.Request = None) -> tuple[str, str]:
        """Import a motion file: (preview GLB in the model frame, import report JSON)."""
        try:
            st = import_upload(path, joint_map, engine.store, _upload_name(path))
        except (ValueError, OSError) as e:
            raise user_error("api /import_motion", session_of(request), f"Cannot import: {e}") from None
        return st["glb"], json.dumps({"frames": st["frames"], "seconds": st["seconds"], **st["report"]})

    def api_control(path: str, use: str, request: gr.Request = None) -> str:
        """The control JSON of one use of a motion file (use: MotionUse JSON)."""
        try:
            st = import_upload(path, "", engine.store, _upload_name(path))
            control, _ = build_use(st, _use_json(use))
        except (ValueError, OSError) as e:
            raise user_error("api /motion_control", session_of(request), f"Cannot use the motion: {e}") from None
        return json.dumps(control)

    async def api_use(path: str, use: str, prompt: str, seed: int, preset: str, request: gr.Request = None):
        """Generate from one use of a motion file; streams status JSON, then (GLB, BVH, metrics JSON)."""
        session = session_of(request)
        try:
            st = import_upload(path, "", engine.store, _upload_name(path))
            control, edit = build_use(st, _use_json(use))
            run = _start_run(engine, session, control, edit, prompt, seed, preset)
        except (ValueError, OSError) as e:
            raise user_error("api /use_motion", session, f"Cannot use the motion: {e}") from None
        async for out in api_updates(run, "api /use_motion", session):
            yield out

    b_import.click(api_import, [a_file, a_map], [o_glb, o_report], api_name="import_motion")
    b_control.click(api_control, [a_file, a_use], o_text, api_name="motion_control")
    b_use.click(api_use, [a_file, a_use, a_prompt, a_seed, a_preset], [o_glb, o_bvh, o_text], api_name="use_motion",
                concurrency_limit=engine.slots.size, concurrency_id=CONCURRENCY_ID)


def _use_json(text: Any) -> dict[str, Any]:
    if isinstance(text, dict):
        return text
    try:
        data = json.loads(text or "")
    except json.JSONDecodeError as e:
        raise ValueError(f"use: malformed JSON at line {e.lineno}: {e.msg}") from None
    if not isinstance(data, dict):
        raise ValueError("use: expected a JSON object such as {\"use\": \"follow\", \"joints\": [\"pelvis\"]}")
    return data
