"""The scene card: a room, a doorway, stairs — or your own mesh — and motions that respect it.

* Pick an example scene or upload a GLB / glTF / OBJ / PLY (closed meshes, metres, y up,
  ≤ ``omni.scene.MAX_SCENE_BYTES``); it shows in 3D and as a top view.
* Click the top view: the surface under that point becomes a contact — **sit** (pelvis on the
  seat, facing a direction), **stand** (a foot on the tread) or **touch** (a wrist on the top) —
  added to the controls cell's keyframes with the right offset (``omni.scene_contacts``); the run
  uses the guidance its kind needs (``omni.scene_contacts.CONTACT_GUIDANCE``, as the scene presets)
  while its keyframes stay in the table.
* **Keep these joints out of the scene** (``no_penetration`` with a clearance) and **Generate in
  this scene**: the prompt and settings of cell 1, the keyframes of cell 2, the scene's
  constraints; the result GLB has the scene merged in, with a penetration report.
* Scene presets (``examples/scenes/*.json``) fill all of it in one click.

API (``gradio_client``): ``/scene_generate(scene file or example name, prompt, control JSON,
seed, preset)`` streams status JSON, then (GLB, report JSON).
"""
from __future__ import annotations

import html
from dataclasses import replace
from pathlib import Path
from typing import Any

import gradio as gr
import numpy as np

from omni.constraints import ConstraintSet
from omni.motion.skeleton import FPS, JOINT_NAMES, MAX_FRAMES
from omni.scene import MAX_SCENE_BYTES, SCENE_SUFFIXES, Scene
from omni.scene_presets import SCENES_DIR, load_scene_presets
from ui.errors import note_user_error, user_error
from ui.api_stream import api_updates

CONCURRENCY_ID = "omni-generate"          # the studio's one generation queue (ui.studio)
EXAMPLES = ("room", "low_doorway", "stairs")
TOP_VIEW_RES = 0.025                      # metres per pixel of the top view
TOP_VIEW_PIXELS = 420                     # the top view is scaled up to about this width
_CACHE: dict[str, Scene] = {}             # path -> loaded scene (a few, they are small)
_CACHE_MAX = 8


# ----------------------------------------------------------------------------------- engine side
def load_scene_file(path: Any, name: str | None = None) -> Scene:
    """A scene from an example name or an uploaded path (cached); ValueError naming the file."""
    if not path:
        raise ValueError("choose an example scene or upload a .glb / .gltf / .obj / .ply")
    text = str(path)
    if text in EXAMPLES:
        p, name = SCENES_DIR / f"{text}.glb", f"{text}.glb"
    else:
        p = Path(text)
    name = name or p.name
    key = f"{p}:{p.stat().st_mtime_ns if p.exists() else 0}"
    if key not in _CACHE:
        if p.suffix.lower() not in SCENE_SUFFIXES:
            raise ValueError(f"scene {name}: must be one of {', '.join(SCENE_SUFFIXES)}")
        scene = Scene.load(p, name=name)
        while len(_CACHE) >= _CACHE_MAX:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = scene
    return _CACHE[key]


def api_scene(upload: Any, example: Any, required: bool = True) -> Scene | None:
    """The scene an API call names: an ``example`` (one of :data:`EXAMPLES`) or an ``upload``ed
    mesh (size-checked before it is read), not both; None when neither is given and ``required``
    is False. ValueError naming the field; an upload's server path is replaced by its file name."""
    example = "" if example is None else example
    if not isinstance(example, str):
        raise ValueError(f"example: expected a scene name, got {type(example).__name__}")
    if example and upload:
        raise ValueError("scene / example: give an example scene or a scene file, not both")
    if example:
        if example not in EXAMPLES:
            raise ValueError(f"example: {example[:80]!r} is not one of {', '.join(EXAMPLES)}")
        return load_scene_file(example)
    if not upload:
        if required:
            load_scene_file(None)        # raises: choose an example or upload a mesh
        return None
    path = Path(str(upload))
    try:
        if path.stat().st_size > MAX_SCENE_BYTES:
            raise ValueError(f"scene {path.name}: more than the {MAX_SCENE_BYTES // 2**20} MB limit")
        return load_scene_file(upload, path.name)
    except (ValueError, OSError) as e:
        raise ValueError(str(e).replace(str(upload), path.name)) from None


class ScenePipeline:
    """The studio's pipeline generating in ``scene``: its ``no_penetration`` constraints measure
    against it and the result carries it (merged into the GLB by ``ui.runner.export_result``)."""

    def __init__(self, inner: Any, scene: Scene) -> None:
        self.inner, self.scene = inner, scene

    def generate(self, *args: Any, **kwargs: Any) -> Any:
        from omni.commands.generate_scene import scene_penetration

        result = self.inner.generate(*args, constraints=ConstraintSet((), scene=self.scene), **kwargs)
        settings = dict(result.settings, scene=self.scene.summary(),
                        penetration=scene_penetration(self.scene, result.joints[0]),
                        constraint_report=result.constraint_report)
        result = replace(result, settings=settings)
        result.scene = self.scene
        return result

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def start_scene_run(engine: Any, session: str, scene: Scene, prompt: Any, control: Any, length_seconds: Any,
                    seed: Any, preset: Any, overrides: dict[str, Any] | None = None) -> Any:
    """Start a studio run in ``scene``; ValueError on bad input (before anything starts)."""
    from ui.lifecycle import Run
    from ui.runner import make_request

    request = make_request(prompt, control, length_seconds, seed if seed is not None else 0, preset,
                           steps=engine.steps)
    if overrides:
        request = replace(request, overrides={**request.overrides, **overrides})
    run = Run(ScenePipeline(engine.pipeline, scene), request, engine.slots, engine.store)
    return engine.sessions.start(session, run, 1)


def kept_contact_kinds(added: Any, control: dict[str, Any], tol: float = 0.01) -> list[str]:
    """The kinds of the contacts added from the top view (``[{"type", "keys": {joint: [[frame,
    x, y, z], ...]}}, ...]``) whose keyframes are all still in ``control`` (same frame, each keyed
    axis within ``tol`` metres): a contact edited or deleted in the table gives its guidance up."""
    have = {(name, int(k["frame"])): k for name, kfs in (control or {}).get("joints", {}).items() for k in kfs}

    def kept(name: str, row: list[Any]) -> bool:
        k = have.get((name, int(row[0])))
        return k is not None and all(v is None or (k.get(a) is not None and abs(float(k[a]) - v) <= tol)
                                     for a, v in zip("xyz", row[1:]))

    return [r["type"] for r in added or [] if all(kept(name, row) for name, rows in r["keys"].items() for row in rows)]


def top_view(scene: Scene) -> tuple[np.ndarray, dict[str, float]]:
    """A top-down image of the scene's heights (x to the right, z up, the start marked) and how
    its pixels map to metres: ``{"x0", "z1", "res"}`` (x = x0 + col·res, z = z1 − row·res)."""
    lo, hi = scene.bounds
    lo = np.minimum(lo, [-0.5, 0, -0.5]) - 0.3
    hi = np.maximum(hi, [0.5, 0, 0.5]) + 0.3
    heights, xs, zs = scene.height_map(TOP_VIEW_RES, (lo, hi))
    # sqrt of height up to 1.2 m: seats, treads and table tops stand out, walls saturate
    t = np.sqrt(np.clip(heights / 1.2, 0.0, 1.0))[::-1]        # row 0 = the largest z
    rgb = np.stack([0.15 + 0.8 * t, 0.25 + 0.55 * t, 0.45 + 0.25 * t], -1)
    rgb[heights[::-1] <= 0] = (0.10, 0.12, 0.17)
    img = (np.clip(rgb, 0, 1) * 255).astype(np.uint8)
    zoom = max(1, TOP_VIEW_PIXELS // img.shape[1])
    img = np.repeat(np.repeat(img, zoom, 0), zoom, 1)
    res = TOP_VIEW_RES / zoom
    meta = {"x0": float(xs[0]) - TOP_VIEW_RES / 2 + res / 2, "z1": float(zs[-1]) + TOP_VIEW_RES / 2 - res / 2,
            "res": res}
    r, c = int(round((meta["z1"] - 0.0) / res)), int(round((0.0 - meta["x0"]) / res))   # the start
    img[max(r - 3, 0):r + 4, max(c - 3, 0):c + 4] = (255, 255, 255)
    return img, meta


def pixel_to_point(meta: dict[str, float], col: float, row: float) -> tuple[float, float]:
    return round(meta["x0"] + col * meta["res"], 3), round(meta["z1"] - row * meta["res"], 3)


def penetration_markdown(summary: dict[str, Any]) -> str:
    s = summary.get("settings", {})
    pen = s.get("penetration", {})
    m = (summary.get("metrics") or [{}])[0]
    lines = [f"**In {html.escape(s.get('scene', {}).get('name', 'the scene'))}:** "
             f"{pen.get('frames_penetrating', 0)} frame(s) with a joint inside the mesh, deepest "
             f"{pen.get('max_depth_m', 0.0) * 100:.1f} cm" + (f" ({pen['worst_joint']}, frame {pen['worst_frame']})"
                                                             if pen.get("worst_joint") else "")]
    if m.get("num_keyframes"):
        lines.append(f"keyframes (contacts included): {m['num_keyframes']}, max error {m['max_error_m'] * 100:.1f} cm")
    for rows in s.get("constraint_report", [])[:1]:
        for r in rows:
            lines.append(f"constraint {r['constraint']} ({r['type']}, {r['joints'] if isinstance(r['joints'], str) else len(r['joints'])} "
                         f"joints): {r['frames_violated']} frames violated, deepest {r['max_depth_m'] * 100:.1f} cm")
    g = s.get("guidance") or {}
    if "bone_weight" in g:     # a sit / stand made here raises these (omni.scene_contacts.CONTACT_GUIDANCE)
        lines.append(f"guidance: bone weight {g['bone_weight']:g} · polish smoothness {g.get('polish_accel', 0):g} · "
                     f"{g.get('iters_late', 0)} iterations on the last steps")
    return "  \n".join(lines)


# ----------------------------------------------------------------------------------- the card
class SceneCard:
    """``build_studio(cards=[SceneCard()])`` (a new instance per studio)."""

    title = "Scene"
    subtitle = ("a room, a doorway, stairs or your own mesh: contacts on its surfaces, joints kept out of it, "
                "the motion shown inside it")

    def render(self, ctx: Any) -> None:
        self.presets = load_scene_presets()
        with gr.Row(elem_classes="omni-presets"):
            self.preset_buttons = [(gr.Button(p.title, size="sm", elem_classes="omni-chip",
                                              elem_id=f"scene-preset-{p.name}"), p) for p in self.presets]
        with gr.Row(equal_height=False, elem_classes="omni-wrap-row"):
            with gr.Column(scale=2, min_width=300):
                self.example = gr.Dropdown(list(EXAMPLES), value=None, label="Example scene", elem_id="omni-scene-example")
                self.upload = gr.File(label=f"…or your own mesh (.glb .gltf .obj .ply, ≤ {MAX_SCENE_BYTES // 2**20} MB, "
                                            "closed surfaces, metres, y up)", file_types=list(SCENE_SUFFIXES),
                                      type="filepath", height=140, elem_id="omni-scene-upload")
                self.info = gr.Markdown("No scene yet.", elem_id="omni-scene-info")
            with gr.Column(scale=3, min_width=320):
                self.preview = gr.Model3D(label="Scene", height=280, clear_color=(0.06, 0.09, 0.16, 1.0),
                                          elem_id="omni-scene-preview", interactive=False)
        with gr.Row(equal_height=False, elem_classes="omni-wrap-row"):
            with gr.Column(scale=3, min_width=300):
                self.top = gr.Image(label="Top view (click a surface; x →, z ↑, white: the start)", interactive=False,
                                    height=320, elem_id="omni-scene-top")
            with gr.Column(scale=2, min_width=280):
                self.point = gr.Textbox(label="Surface point (x, z) m", elem_id="omni-scene-point")
                self.contact = gr.Radio(["sit", "stand", "touch"], value="sit", label="Contact")
                with gr.Row(elem_classes="omni-wrap-row"):
                    self.c_joint = gr.Dropdown(["left_foot", "right_foot", "left_wrist", "right_wrist", "head"],
                                               value="right_wrist", label="Joint (stand / touch)", min_width=140)
                    self.c_facing = gr.Number(value=0.0, label="Facing ° (sit; 0 = +z)", min_width=100,
                                               elem_id="omni-scene-facing")
                with gr.Row(elem_classes="omni-wrap-row"):
                    self.c_from = gr.Number(value=4.0, label="From (s)", min_width=90)
                    self.c_to = gr.Number(value=5.5, label="To (s)", min_width=90)   # within the default 6 s
                self.c_add = gr.Button("Add contact keyframes to the controls", size="sm", elem_id="omni-scene-add")
                self.clear_joints = gr.Dropdown(["all", *JOINT_NAMES], value=["all"], multiselect=True,
                                                label="Keep these joints out of the scene", elem_id="omni-scene-clear")
                self.radius = gr.Number(value=0.03, label="Clearance (m)", minimum=0, maximum=0.5, min_width=100)
        self.run = gr.Button("Generate in this scene", variant="primary", elem_id="omni-scene-run")
        self.progress = gr.HTML("", elem_id="omni-scene-progress")
        with gr.Row(equal_height=False):
            self.model = gr.Model3D(label="Motion in the scene", height=340, clear_color=(0.06, 0.09, 0.16, 1.0),
                                    elem_id="omni-scene-model", interactive=False)
            with gr.Column():
                self.report = gr.Markdown("", elem_id="omni-scene-report")
                self.files = gr.File(label="Downloads", file_count="multiple", interactive=False)
        self.state = gr.State(None)          # {"path", "name", "meta"} of the current scene
        self.extra = gr.State(None)          # a preset's constraints and overrides, until edited
        self.contacts = gr.State([])         # contacts added from the top view: {"type", "keys"}
        self.fresh = gr.State(None)

    # ------------------------------------------------------------------ events
    def listen(self, ctx: Any) -> None:
        from ui import editor as ed_mod
        from ui.control_model import table_to_control
        from ui.studio import session_of

        engine, pc, editor = ctx.engine, ctx.prompt, ctx.editor
        quick = dict(api_visibility="private", show_progress="hidden")
        bad = lambda m: f"<span class='omni-err'>⚠ {html.escape(m)}</span>"  # noqa: E731

        def open_scene(path: Any, name: str | None) -> list[Any]:
            scene = load_scene_file(path, name)
            folder = engine.store.new_folder("exports")
            glb = scene.write_glb(folder / "scene.glb")
            img, meta = top_view(scene)
            s = scene.summary()
            lo, hi = s["bounds_m"]
            info = (f"**{html.escape(Path(str(name or path)).name)}** · {s['triangles']:,} triangles · parts: "
                    f"{html.escape(', '.join(s['parts']))}  \nx {lo[0]:g}..{hi[0]:g} m, y {lo[1]:g}..{hi[1]:g} m, "
                    f"z {lo[2]:g}..{hi[2]:g} m")
            return [info, str(glb), img, {"path": str(path), "name": name or Path(str(path)).name, "meta": meta}]

        outs = [self.info, self.preview, self.top, self.state]

        def on_example(name: str | None, request: gr.Request) -> list[Any]:
            if not name:
                return [gr.skip()] * 4
            return open_scene(name, f"{name}.glb")

        def on_upload(path: Any, request: gr.Request) -> list[Any]:
            if not path:
                return [gr.skip()] * 4
            name = Path(str(path)).name
            try:
                size = Path(str(path)).stat().st_size
                if size > MAX_SCENE_BYTES:
                    raise ValueError(f"scene {name}: {size / 2**20:.1f} MB is more than the "
                                     f"{MAX_SCENE_BYTES // 2**20} MB limit")
                return open_scene(path, name)
            except (ValueError, OSError) as e:
                msg = note_user_error("scene upload", session_of(request), str(e).replace(str(path), name))
                return [bad(msg), None, None, None]

        self.example.change(on_example, self.example, outs, **quick)
        self.upload.upload(on_upload, self.upload, outs, **quick)

        def on_click(st: Any, evt: gr.SelectData) -> str:
            if not st:
                return ""
            col, row = evt.index[0], evt.index[1]
            x, z = pixel_to_point(st["meta"], col, row)
            return f"{x:g}, {z:g}"

        self.top.select(on_click, self.state, self.point, **quick)

        def on_add(st, point, kind, joint, facing, t0, t1, table, unit, length_s, added) -> list[Any]:
            from omni.scene_contacts import contact_keyframes

            try:
                if not st:
                    raise ValueError("choose a scene first")
                try:
                    x, z = (float(v) for v in str(point).replace(";", ",").split(","))
                except ValueError:
                    raise ValueError("surface point: click the top view or type x, z in metres") from None
                frames = int(round(float(length_s) * FPS))
                contact: dict[str, Any] = {"type": kind, "at": [x, z], "time": [float(t0 or 0), float(t1 or 0)]}
                if kind == "sit":
                    contact["facing_deg"] = float(facing or 0.0)
                else:
                    contact["joint"] = joint
                keys = contact_keyframes(load_scene_file(st["path"], st["name"]), [contact], frames)
                control = table_to_control(table, frames, unit)
                for name, rows in keys.items():
                    have = {k["frame"] for k in control["joints"].get(name, [])}
                    control["joints"].setdefault(name, []).extend(
                        {"frame": r[0], "x": r[1], "y": r[2], "z": r[3]} for r in rows if r[0] not in have)
                n = sum(len(v) for v in keys.values())
                return [*ed_mod.sync_views(control, frames, message=ed_mod.ok(
                    f"{kind} at ({x:g}, {z:g}): {n} keyframe(s) on the surface")), [*(added or []), {"type": kind, "keys": keys}]]
            except (ValueError, TypeError) as e:
                return [*[gr.skip()] * (len(editor.views) - 1), ed_mod.err(str(e)), gr.skip()]

        self.c_add.click(on_add, [self.state, self.point, self.contact, self.c_joint, self.c_facing, self.c_from,
                                  self.c_to, editor.table, editor.time_unit, pc.length, self.contacts],
                         [*editor.views, self.contacts], **quick)

        def on_preset(p: Any) -> list[Any]:
            scene = p.scene()
            control = p.control_spec(scene).to_dict()
            constraints = control.pop("constraints", [])
            views = ed_mod.sync_views(control, p.length)
            opened = open_scene(str(p.scene_path), p.scene_path.name)
            joints = sorted({j for c in constraints for j in
                             ([c["joint"]] if "joint" in c else c["joints"] if isinstance(c["joints"], list) else ["all"])})
            if "all" in joints or set(joints) >= set(JOINT_NAMES):
                joints = ["all"]
            return [*opened, p.prompt, p.length / FPS, p.seed, p.preset, *views,
                    {"constraints": constraints, "overrides": p.guidance_overrides()}, joints or ["all"],
                    f"**Scene preset “{html.escape(p.title)}”** — {html.escape(p.description)}", []]

        preset_outs = [*outs, pc.prompt, pc.length, pc.seed, pc.preset, *editor.views, self.extra, self.clear_joints,
                       self.report, self.contacts]
        for button, p in self.preset_buttons:
            button.click(lambda p=p: on_preset(p), None, preset_outs, **quick)
        # Choosing joints by hand replaces a preset's own constraints.
        self.clear_joints.input(lambda: None, None, self.extra, **quick)

        async def on_run(st, extra, joints, radius, table, unit, prompt, length_s, seed, preset, added,
                         request: gr.Request):
            from omni.scene_contacts import contact_guidance

            session = session_of(request)
            try:
                if not st:
                    raise ValueError("choose a scene first")
                scene = load_scene_file(st["path"], st["name"])
                frames = int(round(float(length_s) * FPS))
                control = table_to_control(table, frames, unit)
                # a sit / stand made here runs with the guidance the scene presets use for one
                overrides = contact_guidance(kept_contact_kinds(added, control), preset)
                if extra:
                    constraints = list(extra["constraints"])
                    overrides.update(extra["overrides"])
                else:
                    chosen = list(joints or [])
                    constraints = [] if not chosen else [
                        {"type": "no_penetration", "joints": "all" if "all" in chosen else chosen,
                         "radius": float(radius or 0.0)}]
                if constraints:
                    control["constraints"] = constraints
                run = start_scene_run(engine, session, scene, prompt, control if (control["joints"] or constraints)
                                      else None, length_s, seed, preset, overrides)
            except (ValueError, OSError) as e:
                msg = note_user_error("scene generate", session, e)
                yield {self.progress: bad(f"Cannot generate: {msg}")}
                return
            from ui.timeline import state_text

            async for state in run.updates(min_interval_s=0.1):
                upd: dict[Any, Any] = {self.progress: state_text(state, 1)}
                if state.phase == "done" and state.record is not None:
                    rec = state.record
                    upd.update({self.fresh: rec.glb[0], self.files: [*rec.glb, *rec.bvh, *rec.mp4, *rec.gif, rec.npy, rec.metrics_json],
                                self.report: penetration_markdown(rec.summary())})
                yield upd

        ev = self.run.click(on_run, [self.state, self.extra, self.clear_joints, self.radius, editor.table,
                                     editor.time_unit, pc.prompt, pc.length, pc.seed, pc.preset, self.contacts],
                            [self.progress, self.fresh, self.files, self.report],
                            concurrency_limit=engine.slots.size, concurrency_id=CONCURRENCY_ID, trigger_mode="once",
                            api_visibility="private", show_progress="hidden")
        ev.then(lambda glb: glb if glb else gr.skip(), self.fresh, self.model, **quick)
        _wire_api(engine)


def _wire_api(engine: Any) -> None:
    """``/scene_generate`` (see the module docstring)."""
    from ui.studio import session_of

    with gr.Column(visible=False):
        a_scene = gr.File(label="scene", type="filepath")
        a_example = gr.Textbox(label="example", value="")
        a_prompt = gr.Textbox(label="prompt")
        a_control = gr.Textbox(label="control")
        a_length = gr.Number(label="length_seconds", value=MAX_FRAMES / FPS)
        a_seed = gr.Number(label="seed", value=0, precision=0)
        a_preset = gr.Textbox(label="preset", value="fast")
        o_glb, o_json = gr.File(label="glb"), gr.Textbox(label="report")
        b = gr.Button("scene_generate")

    async def api_scene_generate(scene: str | None, example: str, prompt: str, control: str, length_seconds: float,
                                 seed: int, preset: str, request: gr.Request = None):
        """Generate in a scene (an uploaded mesh, or an example: room / low_doorway / stairs); the control may hold
        constraints (no_penetration for the scene). Streams status JSON, then (GLB with the scene, report JSON)."""
        session = session_of(request)
        try:
            loaded = api_scene(scene, example)
            run = start_scene_run(engine, session, loaded, prompt, control or None, length_seconds, seed, preset)
        except (ValueError, OSError) as e:
            text = str(e) if not scene else str(e).replace(str(scene), Path(str(scene)).name)
            raise user_error("api /scene_generate", session, f"Cannot generate: {text}") from None
        async for out in api_updates(run, "api /scene_generate", session, with_bvh=False):
            yield out

    b.click(api_scene_generate, [a_scene, a_example, a_prompt, a_control, a_length, a_seed, a_preset], [o_glb, o_json],
            api_name="scene_generate", concurrency_limit=engine.slots.size, concurrency_id=CONCURRENCY_ID)
