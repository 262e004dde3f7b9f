"""Assemble the studio: notebook-like cells prompt → controls → [cards] → generate → result → history.

``build_studio(pipeline)`` returns the ``gr.Blocks``; ``launch_options()`` the theme / CSS to pass
to ``launch`` (Gradio 6 takes them there). The pipeline is created once by ``app.py`` (or a test)
and shared through one ``ui.lifecycle.Engine``; everything per user lives in ``gr.State`` and in
the engine's per-session runs.

Adding a card (e.g. an upload that turns a motion into controls): write ``ui/<card>.py`` with
``render(ctx: StudioContext)`` (components, inside its own cell) and ``listen(ctx)`` (events that
write ``ctx.editor.views`` or ``ctx.settings``), and pass it to ``build_studio(cards=[...])``
(``app.py`` lists the shipped ones). Cards sit between the controls and Generate.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Protocol

import gradio as gr

from omni.motion.skeleton import DEFAULT_SECONDS, FPS, MAX_FRAMES, MIN_FRAMES
from ui import editor as ed_mod
from ui import history as hist_mod
from ui.control_model import table_to_control, validation_report
from ui.editor import Editor
from ui.errors import note_user_error, user_error
from ui.handlers import api_generate, cancel_ui, generate_ui
from ui.knobs import KNOB_BY_NAME, KNOBS, PRESETS, preset_summary
from ui.lifecycle import Engine
from ui.outputs import OutputStore
from ui.presets import CATEGORIES, Preset, load_presets
from ui.results import model_value, render_result, render_run
from ui.runner import MAX_VARIATIONS, make_request, run_videos

STATIC = Path(__file__).resolve().parents[1] / "static"
# Runs of /generate and of the Generate button share one queue: the model is one.
CONCURRENCY_ID = "omni-generate"
CACHE_CLEANUP = (3600, 24 * 3600)   # gradio's copies of served files: checked hourly, kept a day
MAX_QUEUED_PER_SESSION = 4          # /generate jobs one client session may have queued or running


def launch_options() -> dict[str, Any]:
    return {"theme": gr.themes.Soft(primary_hue="orange", secondary_hue="slate"),
            "css_paths": [STATIC / "studio.css"]}


def _cell(title: str, subtitle: str) -> None:
    gr.Markdown(f"### {title}\n<span class='omni-sub'>{subtitle}</span>", elem_classes="omni-cell-title")


def session_of(request: gr.Request | None) -> str:
    """The browser tab's (or API client's) session; a request without one is its own session."""
    import uuid

    return getattr(request, "session_hash", None) or f"anon-{uuid.uuid4().hex[:8]}"


@dataclass
class PromptCell:
    buttons: list[tuple[gr.Button, Preset]]
    note: gr.Markdown
    prompt: gr.Textbox
    length: gr.Slider
    seed: gr.Number
    num: gr.Slider
    preset: gr.Radio
    cleanup: gr.Checkbox
    summary: gr.Markdown
    knobs: list[gr.Textbox]

    @property
    def settings(self) -> list[Any]:
        """What a preset / a reload sets: prompt, length, seed, variations, preset, cleanup, knobs."""
        return [self.prompt, self.length, self.seed, self.num, self.preset, self.cleanup, *self.knobs]


@dataclass
class StudioContext:
    """What a card may read and write."""
    engine: Engine
    prompt: PromptCell
    editor: Editor


class Card(Protocol):
    title: str
    subtitle: str

    def render(self, ctx: StudioContext) -> None: ...

    def listen(self, ctx: StudioContext) -> None: ...


def _knob_updates(preset: str, clear: bool) -> list[Any]:
    """Knob boxes for ``preset``: only the ones that act on it are shown; placeholders = its values."""
    out = []
    for k in KNOBS:
        value = k.preset_value(preset)
        upd: dict[str, Any] = dict(visible=k.applies_to(preset), placeholder="" if value is None else f"{value:g}")
        if clear and not k.applies_to(preset):
            upd["value"] = ""
        out.append(gr.update(**upd))
    return out


def render_prompt_cell(presets: list[Preset], engine: Engine) -> PromptCell:
    with gr.Row(elem_classes="omni-presets"):
        buttons: list[tuple[gr.Button, Preset]] = []
        for cat in CATEGORIES:
            with gr.Column(min_width=240, elem_classes="omni-preset-group"):
                gr.Markdown(f"**Presets · {cat}**", elem_classes="omni-sub")
                with gr.Row(elem_classes="omni-chips"):
                    for p in (q for q in presets if q.category == cat):
                        buttons.append((gr.Button(p.title, size="sm", elem_classes="omni-chip",
                                                  elem_id=f"preset-{p.name}"), p))
    note = gr.Markdown("", elem_id="omni-preset-note")
    prompt = gr.Textbox(label="Prompt", value="a person walks forward", lines=2, max_length=500,
                        elem_id="omni-prompt", placeholder="e.g. a person walks in a circle, then waves")
    with gr.Row(elem_classes="omni-wrap-row"):
        length = gr.Slider(MIN_FRAMES / FPS, MAX_FRAMES / FPS, value=DEFAULT_SECONDS, step=0.05, label="Length (s)",
                           elem_id="omni-length", min_width=200)
        seed = gr.Number(value=0, precision=0, minimum=0, label="Seed", elem_id="omni-seed", min_width=100)
        num = gr.Slider(1, MAX_VARIATIONS, value=1, step=1, label="Variations", elem_id="omni-variations",
                        min_width=160, info="variation i is the run with seed + i − 1 on its own")
        preset = gr.Radio(list(PRESETS), value="fast", label="Quality preset", elem_id="omni-preset", min_width=220)
    cleanup = gr.Checkbox(value=True, label="Foot-contact cleanup (lock planted feet, keep controlled joints on target)",
                          visible=engine.supports_foot_cleanup, elem_id="omni-foot-cleanup")
    with gr.Accordion("Advanced (blank = the preset's value)", open=False, elem_id="omni-advanced"):
        summary = gr.Markdown(preset_summary("fast"), elem_id="omni-preset-summary")
        with gr.Row(elem_classes="omni-wrap-row"):
            boxes = []
            for k, upd in zip(KNOBS, _knob_updates("fast", clear=False)):
                # Text, not gr.Number: blank must stay blank ("the preset's value"), never become 0.
                boxes.append(gr.Textbox(value="", label=k.label, info=k.info, placeholder=upd["placeholder"],
                                        visible=upd["visible"], min_width=150, elem_id=f"omni-knob-{k.name}"))
    return PromptCell(buttons, note, prompt, length, seed, num, preset, cleanup, summary, boxes)


def build_studio(pipeline: Any, model_note: str = "", concurrency_limit: int | None = None,
                 presets: list[Preset] | None = None, steps: int | None = None,
                 store: OutputStore | None = None, cards: Sequence[Card] = ()) -> gr.Blocks:
    """The whole studio as a ``gr.Blocks`` bound to one shared ``pipeline``.

    ``steps`` overrides every preset's number of denoising steps (tests, slow machines);
    ``concurrency_limit`` defaults to ``$OMNI_CONCURRENCY`` (1).
    """
    presets = load_presets() if presets is None else presets
    limit = concurrency_limit or int(os.environ.get("OMNI_CONCURRENCY", "1"))
    engine = Engine(pipeline, limit, store or OutputStore(), steps=steps)
    with gr.Blocks(title="OmniControl Studio", analytics_enabled=False, delete_cache=CACHE_CLEANUP) as demo:
        demo.engine = engine   # tests and the load benchmark look at the slots
        gr.HTML("<div class='omni-header'><h1>OmniControl Studio</h1><p>Text-to-motion diffusion with spatial "
                "control of any joint at any time (OmniControl, ICLR 2024). Type what the body should do, "
                f"sketch where a joint should be and when, and generate.</p><p class='omni-model'>{model_note}</p></div>")

        with gr.Group(elem_classes="omni-cell"):
            _cell("1 · Prompt", "what the body should do, how long, and how carefully to sample")
            pc = render_prompt_cell(presets, engine)
        with gr.Group(elem_classes="omni-cell"):
            _cell("2 · Controls", "where joints should be and when · metres, y up, the motion starts at the origin facing +z")
            editor = ed_mod.render(round(DEFAULT_SECONDS * FPS))
        ed_mod.listen(editor, pc.length, engine.store)
        ctx = StudioContext(engine, pc, editor)
        for card in cards:
            with gr.Group(elem_classes="omni-cell"):
                _cell(card.title, card.subtitle)
                card.render(ctx)
            card.listen(ctx)
        with gr.Group(elem_classes="omni-cell"):
            _cell("3 · Generate", "progress of every denoising step; the preview shows the current estimate")
            run_cell = render_run()
        with gr.Group(elem_classes="omni-cell"):
            _cell("4 · Result", "skeleton with bones, control targets (green) and floor; drag to orbit, scroll to zoom")
            result = render_result()
        with gr.Group(elem_classes="omni-cell"):
            _cell("5 · History", "go back to an earlier run, compare two, reload their settings")
            history = hist_mod.render()
        shown = gr.State(None)      # the run the result cell shows (for the variation picker)
        fresh = gr.State(None)      # the GLB of a run that just finished (set into the 3D view)

        settings_outputs = [*pc.settings, *editor.views]
        hist_mod.listen(history, [shown, *result.outputs], settings_outputs)
        _wire_prompt(pc, editor, settings_outputs)
        _wire_run(demo, engine, pc, editor, run_cell, result, history, shown, fresh, limit)
        _wire_api(demo, engine, limit)
    demo.queue(max_size=int(os.environ.get("OMNI_QUEUE_SIZE", "32")), default_concurrency_limit=limit)
    return demo


def _wire_prompt(pc: PromptCell, editor: Editor, settings_outputs: list[Any]) -> None:
    quick = dict(api_visibility="private", show_progress="hidden")

    def load_preset(p: Preset) -> list[Any]:
        frames = round(p.length_seconds * FPS)
        views = ed_mod.sync_views(p.control, frames)
        note = f"**Preset “{p.title}”** — {p.description}" if p.description else f"**Preset “{p.title}”**"
        if p.knobs:
            note += " (Advanced: " + ", ".join(f"{KNOB_BY_NAME[k].label.lower()} {v}" for k, v in p.knobs.items()) + ")"
        return [note, p.prompt, p.length_seconds, p.seed, p.num_samples, p.preset, gr.skip(),
                *[gr.update(value=p.knobs.get(k.name, "")) for k in KNOBS], *views]

    for button, p in pc.buttons:
        button.click(partial(load_preset, p), None, [pc.note, *settings_outputs], **quick)
    # The preset note stays until the prompt is edited by hand.
    pc.prompt.input(lambda: "", None, pc.note, **quick)

    def on_preset(preset: str) -> list[Any]:
        return [preset_summary(preset), *_knob_updates(preset, clear=True)]

    pc.preset.change(on_preset, pc.preset, [pc.summary, *pc.knobs], **quick)


def _wire_run(demo: gr.Blocks, engine: Engine, pc: PromptCell, editor: Editor, run_cell: Any, result: Any,
              history: Any, shown: gr.State, fresh: gr.State, limit: int) -> None:
    inputs = {*pc.settings, editor.table, editor.time_unit, history.state}

    async def on_generate(data: dict, request: gr.Request):
        session = session_of(request)
        preset = data[pc.preset]

        def make():
            length_v = data[pc.length]
            frames = round(float(length_v) * FPS) if isinstance(length_v, (int, float)) else MAX_FRAMES
            try:
                control = table_to_control(data[editor.table], frames, data[editor.time_unit])
            except ValueError as e:
                raise ValueError(f"fix the keyframes first: {e}") from None
            knobs = {k.name: data[box] for k, box in zip(KNOBS, pc.knobs) if preset in PRESETS and k.applies_to(preset)}
            return make_request(data[pc.prompt], control if control["joints"] else None, length_v, data[pc.seed],
                                preset, data[pc.num], knobs, steps=engine.steps,
                                foot_cleanup=bool(data[pc.cleanup]) if engine.supports_foot_cleanup else None)

        async for update in generate_ui(engine, session, make, run_cell, result, fresh, data[history.state],
                                        history.outputs):
            yield update

    outputs = [run_cell.progress, run_cell.live, run_cell.run, fresh, *result.details, *history.components]
    gen_event = run_cell.run.click(on_generate, inputs, outputs, concurrency_limit=limit,
                                   concurrency_id=CONCURRENCY_ID, trigger_mode="once", api_visibility="private",
                                   show_progress="hidden")
    # Model3D ignores values streamed by a generator (gradio 6.33): a follow-up sets the new run's GLB.
    gen_event.then(lambda rec: (model_value(rec), rec) if rec else (gr.skip(), gr.skip()), fresh,
                   [result.model, shown], api_visibility="private", show_progress="hidden")

    def on_cancel(request: gr.Request) -> dict:
        return cancel_ui(engine, session_of(request), run_cell)

    # Not queued: the page is usable again at once, whatever the run is doing. The token stops the
    # sampler; `cancels` also drops a run still waiting in gradio's queue.
    run_cell.cancel.click(on_cancel, None, [run_cell.progress, run_cell.run], queue=False,
                          api_visibility="private", show_progress="hidden")
    run_cell.cancel.click(None, None, None, cancels=[gen_event], api_visibility="private")
    result.pick.input(model_value, [shown, result.pick], result.model, api_visibility="private",
                      show_progress="hidden")

    def on_unload(request: gr.Request) -> None:
        engine.sessions.cancel_session(session_of(request))   # a closed tab stops its runs

    demo.unload(on_unload)


def queued_jobs(demo: gr.Blocks, session: str) -> int:
    """Events of ``session`` waiting in or running from gradio's queue (0 if gradio hides them)."""
    queue = getattr(demo, "_queue", None)
    return len(getattr(queue, "pending_event_ids_session", {}).get(session, ()))


def _field_of(message: str, params: Sequence[str]) -> str:
    """The API parameter a validation message is about (its leading ``field:``)."""
    head = message.split(":", 1)[0].strip().split(".")[0].split("[")[0]
    if head in params:
        return head
    return "control" if head in ("joints", "control", "constraints", "length") else params[0]


def _wire_api(demo: gr.Blocks, engine: Engine, limit: int) -> None:
    with gr.Column(visible=False):
        a_prompt = gr.Textbox(label="prompt")
        a_control = gr.Textbox(label="control")
        a_length = gr.Number(label="length_seconds", value=6.0)
        a_seed = gr.Number(label="seed", value=0, precision=0)
        a_preset = gr.Textbox(label="preset", value="default")
        extra = [gr.Checkbox(label="foot_cleanup", value=True)] if engine.supports_foot_cleanup else []
        a_glb = gr.File(label="glb")
        a_bvh = gr.File(label="bvh")
        a_metrics = gr.Textbox(label="metrics")
        a_button = gr.Button("api")

    async def generate(prompt: str, control: str, length_seconds: float, seed: int, preset: str,
                       foot_cleanup: bool = True, request: gr.Request = None, progress=gr.Progress()):
        """Generate a motion. control: control JSON (may be empty). Streams status JSON, then (GLB, BVH, metrics JSON)."""
        session = session_of(request)

        def make():
            return make_request(prompt, control, length_seconds, seed, preset, steps=engine.steps,
                                foot_cleanup=foot_cleanup if engine.supports_foot_cleanup else None)

        async for out in api_generate(engine, session, make, progress):
            yield out

    params = ["prompt", "control", "length_seconds", "seed", "preset", *(["foot_cleanup"] if extra else [])]

    def admit(prompt: str, control: str, length_seconds: float, seed: int, preset: str, foot_cleanup: bool = True,
              request: gr.Request = None) -> list[dict]:
        """Before a job joins the queue: the session's queue share, then the request itself, so a bad
        request or a flood from one client never waits in (or fills) the queue."""
        session = session_of(request)
        message = None
        if queued_jobs(demo, session) >= MAX_QUEUED_PER_SESSION:
            message = (f"this session already has {MAX_QUEUED_PER_SESSION} jobs queued or running; "
                       "wait for one to finish")
        else:
            try:
                make_request(prompt, control, length_seconds, seed, preset, steps=engine.steps,
                             foot_cleanup=foot_cleanup if engine.supports_foot_cleanup else None)
            except ValueError as e:
                message = str(e)
        if message is None:
            return [gr.validate(True, "")] * len(params)
        note_user_error("api /generate (refused before queueing)", session, message)
        bad = _field_of(message, params)
        return [gr.validate(p != bad, message if p == bad else "") for p in params]

    a_button.click(generate, [a_prompt, a_control, a_length, a_seed, a_preset, *extra], [a_glb, a_bvh, a_metrics],
                   api_name="generate", concurrency_limit=limit, concurrency_id=CONCURRENCY_ID, validator=admit)

    def validate_control(control: str, length_seconds: float | None = None) -> str:
        """Validate a control JSON: {"ok", "errors", "keyframes", "length_frames"} as a JSON string.

        length_seconds (optional): the motion length /generate will get; then exactly what
        /generate checks is checked (keyframes inside the motion, a matching "length").
        """
        import json

        report = validation_report(control, length_seconds)
        if not report["ok"]:
            note_user_error("api /validate_control", "-", "; ".join(report["errors"]))
        return json.dumps(report)

    gr.api(validate_control, api_name="validate_control", concurrency_limit=None)

    with gr.Column(visible=False):
        v_run = gr.Textbox(label="run_id")
        v_variation = gr.Number(label="variation", value=1, precision=0)
        v_mp4, v_gif = gr.File(label="mp4"), gr.File(label="gif")
        v_button = gr.Button("video")

    def video(run_id: str, variation: int = 1, request: gr.Request = None) -> tuple[str, str]:
        """The rendered videos of a finished run: (MP4, GIF) of variation ``variation`` (1-based).
        run_id: the ``run_id`` of /generate's metrics JSON."""
        try:
            return run_videos(engine.store, run_id, variation)
        except ValueError as e:
            raise user_error("api /video", session_of(request), e) from None

    v_button.click(video, [v_run, v_variation], [v_mp4, v_gif], api_name="video", concurrency_limit=None)
