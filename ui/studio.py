"""Assemble the studio: notebook-like cells prompt → controls → generate → result → history.

``build_studio(pipeline)`` returns the ``gr.Blocks``; ``launch_options()`` the theme / CSS to
pass to ``launch`` (Gradio 6 takes them there). The pipeline is created once by ``app.py``
(or a test) and shared; everything per user lives in ``gr.State`` / per-session flags.
"""
from __future__ import annotations

import json
import os
from functools import partial
from pathlib import Path
from typing import Any

import gradio as gr

from omni.motion.skeleton import FPS, MAX_FRAMES, MIN_FRAMES
from ui import editor as ed_mod
from ui import history as hist_mod
from ui.control_model import table_to_control, validation_report
from ui.presets import CATEGORIES, Preset, load_presets
from ui.results import (SessionRuns, api_generate, cancel_ui, generate_ui, model_updates, render_result,
                        render_run)
from ui.runner import MAX_VARIATIONS, PRESETS, output_root

STATIC = Path(__file__).resolve().parents[1] / "static"
# Runs of /generate and of the Generate button share one concurrency group: the model is one.
CONCURRENCY_ID = "omni-generate"
DEFAULT_SECONDS = 6.0


def launch_options() -> dict[str, Any]:
    return {"theme": gr.themes.Soft(primary_hue="orange", secondary_hue="slate"),
            "css_paths": [STATIC / "studio.css"]}


def _cell(title: str, subtitle: str) -> None:
    gr.Markdown(f"### {title}\n<span class='omni-sub'>{subtitle}</span>", elem_classes="omni-cell-title")


def _session(request: gr.Request | None) -> str:
    return getattr(request, "session_hash", None) or "anonymous"


def build_studio(pipeline: Any, model_note: str = "", concurrency_limit: int | None = None,
                 presets: list[Preset] | None = None, steps: int | None = None) -> gr.Blocks:
    """The whole studio as a ``gr.Blocks`` bound to one shared ``pipeline``.

    ``steps`` overrides every preset's number of denoising steps (tests, slow machines).
    """
    presets = load_presets() if presets is None else presets
    limit = concurrency_limit or int(os.environ.get("OMNI_CONCURRENCY", "1"))
    runs = SessionRuns()
    exports = output_root() / "exports"
    with gr.Blocks(title="OmniControl Studio", analytics_enabled=False) as demo:
        gr.HTML("<div class='omni-header'><h1>OmniControl Studio</h1><p>Text-to-motion diffusion with spatial "
                "control of any joint at any time (OmniControl, ICLR 2024). Type what the body should do, "
                f"sketch where a joint should be and when, and generate.</p><p class='omni-model'>{model_note}</p></div>")

        # ---- cell 1: prompt and settings --------------------------------------------------
        with gr.Group(elem_classes="omni-cell"):
            _cell("1 · Prompt", "what the body should do, how long, and how carefully to sample")
            with gr.Row(elem_classes="omni-presets"):
                buttons: list[tuple[gr.Button, Preset]] = []
                for cat in CATEGORIES:
                    with gr.Column(min_width=300):
                        gr.Markdown(f"**Presets · {cat}**", elem_classes="omni-sub")
                        with gr.Row(elem_classes="omni-chips"):
                            for p in (q for q in presets if q.category == cat):
                                buttons.append((gr.Button(p.title, size="sm", elem_classes="omni-chip",
                                                          elem_id=f"preset-{p.name}"), p))
            prompt = gr.Textbox(label="Prompt", value="a person walks forward", lines=2, max_length=500,
                                elem_id="omni-prompt", placeholder="e.g. a person walks in a circle, then waves")
            with gr.Row():
                length = gr.Slider(MIN_FRAMES / FPS, MAX_FRAMES / FPS, value=DEFAULT_SECONDS, step=0.05, label="Length (s)",
                                   elem_id="omni-length")
                seed = gr.Number(value=0, precision=0, minimum=0, label="Seed", elem_id="omni-seed")
                num = gr.Slider(1, MAX_VARIATIONS, value=1, step=1, label="Variations", elem_id="omni-variations")
                preset = gr.Radio(list(PRESETS), value="fast", label="Quality preset", elem_id="omni-preset", min_width=280)
            with gr.Accordion("Advanced (blank = the preset's value)", open=False):
                with gr.Row():
                    cfg = gr.Number(value=None, minimum=0, maximum=20, label="CFG scale (text)")
                    iters = gr.Number(value=None, precision=0, minimum=0, maximum=1000, label="Guidance iterations per step")
                    strength = gr.Number(value=None, minimum=0, maximum=10, label="Guidance strength (step size)")

        # ---- cell 2: controls --------------------------------------------------------------
        with gr.Group(elem_classes="omni-cell"):
            _cell("2 · Controls", "where joints should be and when · metres, y up, the motion starts at the origin facing +z")
            editor = ed_mod.render(round(DEFAULT_SECONDS * FPS))
        ed_mod.listen(editor, length, exports)

        # ---- cell 3: generate --------------------------------------------------------------
        with gr.Group(elem_classes="omni-cell"):
            _cell("3 · Generate", "progress of every denoising step; the preview shows the current estimate")
            run_cell = render_run()

        # ---- cell 4: result ----------------------------------------------------------------
        with gr.Group(elem_classes="omni-cell"):
            _cell("4 · Result", "skeleton with bones, control targets (green) and floor; drag to orbit, scroll to zoom")
            result = render_result()

        # ---- cell 5: history ---------------------------------------------------------------
        with gr.Group(elem_classes="omni-cell"):
            _cell("5 · History", "go back to an earlier run, compare two, reload their settings")
            history = hist_mod.render()

        settings_outputs = [prompt, length, seed, num, preset, cfg, iters, strength, *editor.views]
        hist_mod.listen(history, result.outputs, settings_outputs)

        def load_preset(p: Preset) -> list[Any]:
            views = ed_mod.sync_views(p.control, round(p.length_seconds * FPS),
                                      message=ed_mod.ok(f"preset “{p.title}” loaded — {p.description}"))
            return [p.prompt, p.length_seconds, p.seed, p.num_samples, p.preset, None, None, None, *views]

        for button, p in buttons:
            button.click(partial(load_preset, p), None, settings_outputs, api_visibility="private")

        def on_generate(prompt_v, length_v, seed_v, num_v, preset_v, cfg_v, iters_v, strength_v, table_v,
                        unit_v, history_v, request: gr.Request):
            frames = round(float(length_v) * FPS) if isinstance(length_v, (int, float)) else MAX_FRAMES
            try:
                control = table_to_control(table_v, frames, unit_v)
            except ValueError as e:
                raise gr.Error(f"Fix the keyframes first: {e}") from None
            yield from generate_ui(pipeline, runs, prompt_v, length_v, seed_v, num_v, preset_v, cfg_v, iters_v,
                                   strength_v, control if control["joints"] else None, history_v,
                                   _session(request), run_cell, result, history.outputs, steps=steps)

        gen_outputs = [run_cell.progress, run_cell.live, run_cell.run, *result.details, history.state,
                       history.table, history.pick, history.pick_b]
        gen_event = run_cell.run.click(
            on_generate, [prompt, length, seed, num, preset, cfg, iters, strength, editor.table, editor.time_unit,
                          history.state], gen_outputs, concurrency_limit=limit, concurrency_id=CONCURRENCY_ID,
            trigger_mode="once", api_visibility="private", show_progress="hidden")
        gen_event.then(lambda h: model_updates(h[0] if h else None), history.state, result.models,
                       api_visibility="private", show_progress="hidden")
        def on_cancel(request: gr.Request) -> str:
            return cancel_ui(runs, _session(request))

        run_cell.cancel.click(on_cancel, None, run_cell.progress, api_visibility="private", queue=False)
        # The flag stops the sampler; `cancels` also drops a run that is still waiting in the queue.
        run_cell.cancel.click(None, None, None, cancels=[gen_event], api_visibility="private")

        # ---- API (named endpoints, documented in README) -------------------------------------
        with gr.Column(visible=False):
            a_prompt = gr.Textbox(label="prompt")
            a_control = gr.Textbox(label="control")
            a_length = gr.Number(label="length_seconds", value=6.0)
            a_seed = gr.Number(label="seed", value=0, precision=0)
            a_preset = gr.Textbox(label="preset", value="default")
            a_glb = gr.File(label="glb")
            a_bvh = gr.File(label="bvh")
            a_metrics = gr.Textbox(label="metrics")
            a_button = gr.Button("api")

        def generate(prompt: str, control: str, length_seconds: float, seed: int, preset: str,
                     request: gr.Request, progress=gr.Progress()):
            """Generate a motion. control: control JSON (may be empty). Streams progress JSON, then (GLB, BVH, metrics JSON)."""
            yield from api_generate(pipeline, runs, prompt, control, length_seconds, seed, preset,
                                    _session(request), progress, steps=steps)

        a_button.click(generate, [a_prompt, a_control, a_length, a_seed, a_preset], [a_glb, a_bvh, a_metrics],
                       api_name="generate", concurrency_limit=limit, concurrency_id=CONCURRENCY_ID)

        def validate_control(control: str) -> str:
            """Validate a control JSON: returns {"ok": bool, "errors": [...]} as a JSON string."""
            return json.dumps(validation_report(control))

        gr.api(validate_control, api_name="validate_control", concurrency_limit=None)
    demo.queue(max_size=int(os.environ.get("OMNI_QUEUE_SIZE", "32")), default_concurrency_limit=limit)
    return demo
