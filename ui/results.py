"""Run and result cells: generate / cancel with streamed progress, the 3D result and its metrics.

``render()`` builds both cells (``RunCell``, ``ResultCell``); ``record_views`` turns a finished
run (a history entry) into the result cell's values; ``generate_ui`` is the streaming handler.
Per-session cancel flags live in ``SessionRuns`` (one run per browser session at a time).
"""
from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from typing import Any

import gradio as gr
import numpy as np

from omni.control import ControlSpec
from omni.motion.skeleton import FPS
from ui.figures import preview_figure, trajectory_figure
from ui.runner import MAX_VARIATIONS, Cancelled, Progress, make_request, run_generation

KF_COLUMNS = ["variation", "joint", "frame", "seconds", "axes", "error (cm)"]


class SessionRuns:
    """Cancel flags of the runs in flight, by session; refuses a second run in one session."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._runs: dict[str, threading.Event] = {}

    def start(self, session: str) -> threading.Event:
        with self._lock:
            if session in self._runs and not self._runs[session].is_set():
                raise gr.Error("A run is already in progress in this tab: wait for it or press Cancel.")
            ev = self._runs[session] = threading.Event()
            return ev

    def cancel(self, session: str) -> bool:
        with self._lock:
            ev = self._runs.get(session)
        if ev is None or ev.is_set():
            return False
        ev.set()
        return True

    def finish(self, session: str, ev: threading.Event) -> None:
        with self._lock:
            if self._runs.get(session) is ev:
                del self._runs[session]


@dataclass
class RunCell:
    run: gr.Button
    cancel: gr.Button
    progress: gr.HTML
    live: gr.Plot


@dataclass
class ResultCell:
    models: list[gr.Model3D]
    metrics: gr.Markdown
    keyframes: gr.Dataframe
    trajectories: gr.Plot
    files: gr.File

    @property
    def details(self) -> list[gr.components.Component]:
        return [self.metrics, self.keyframes, self.trajectories, self.files]

    @property
    def outputs(self) -> list[gr.components.Component]:
        return [*self.models, *self.details]


def progress_html(step: int, total: int, note: str = "") -> str:
    pct = 0 if total <= 0 else round(100 * step / total)
    return (f"<div class='omni-progress' data-step='{step}' data-total='{total}'>"
            f"<div class='omni-bar'><div style='width:{pct}%'></div></div>"
            f"<span>denoising step {step} / {total} {note}</span></div>")


def render_run() -> RunCell:
    with gr.Row():
        run = gr.Button("Generate motion", variant="primary", elem_id="omni-generate", scale=3)
        cancel = gr.Button("Cancel", variant="stop", elem_id="omni-cancel", scale=1)
    progress = gr.HTML("<div class='omni-progress idle'>ready</div>", elem_id="omni-progress")
    live = gr.Plot(label="Live preview of the controlled joints", elem_id="omni-live")
    return RunCell(run, cancel, progress, live)


def render_result() -> ResultCell:
    with gr.Row(equal_height=True):
        models = [gr.Model3D(label=f"Variation {i + 1}", visible=(i == 0), height=420, clear_color=(0.06, 0.09, 0.16, 1.0),
                             camera_position=(-60, 70, 5.5), elem_id=f"omni-model-{i + 1}", interactive=False)
                  for i in range(MAX_VARIATIONS)]
    with gr.Row(equal_height=False):
        with gr.Column(scale=2):
            metrics = gr.Markdown("Run a generation to see its metrics.", elem_id="omni-metrics")
            keyframes = gr.Dataframe(headers=KF_COLUMNS, label="Per-keyframe error", interactive=False,
                                     max_height=240, elem_id="omni-kf-errors")
        with gr.Column(scale=3):
            trajectories = gr.Plot(label="Trajectories vs targets", elem_id="omni-trajectories")
    files = gr.File(label="Downloads: GLB, BVH, joints .npy, control JSON, metrics JSON", file_count="multiple",
                    interactive=False, elem_id="omni-downloads")
    return ResultCell(models, metrics, keyframes, trajectories, files)


def _cm(v: Any) -> str:
    return "–" if v is None else f"{100 * float(v):.1f}"


def metrics_markdown(rec: dict[str, Any]) -> str:
    req = rec["request"]
    lines = [f"**Run {rec['run_id']}** · “{req['prompt'] or '(no text)'}” · {req['length'] / FPS:g} s · "
             f"seed {req['seed']} · preset `{req['preset']}` · {rec['seconds']:.1f} s",
             "", "| variation | keyframes | mean error (cm) | max error (cm) | foot skating ratio |",
             "|---|---|---|---|---|"]
    for i, m in enumerate(rec["metrics"]):
        lines.append(f"| {i + 1} | {m.get('num_keyframes', 0)} | {_cm(m.get('mean_error_m'))} | "
                     f"{_cm(m.get('max_error_m'))} | {m.get('foot_skating_ratio', 0):.3f} |")
    return "\n".join(lines)


def keyframe_rows(rec: dict[str, Any]) -> list[list[Any]]:
    return [[i + 1, e["joint"], e["frame"], round(e["frame"] / FPS, 2), e["axes"], round(100 * e["error_m"], 2)]
            for i, errs in enumerate(rec["keyframe_errors"]) for e in errs]


def record_figure(rec: dict[str, Any]) -> Any:
    joints = np.load(rec["npy"])
    control = json.loads(open(rec["control_json"], encoding="utf-8").read())
    target = mask = None
    if control.get("joints"):
        target, mask = ControlSpec.from_json(control).to_targets(joints.shape[1])
    return trajectory_figure(joints, target, mask)


def model_updates(rec: dict[str, Any] | None) -> list[Any]:
    """Values for ``ResultCell.models``: one GLB per variation, the other slots hidden."""
    if rec is None:
        return [gr.skip()] * MAX_VARIATIONS
    n = len(rec["glb"])
    return [gr.update(value=rec["glb"][i] if i < n else None, visible=i < n) for i in range(MAX_VARIATIONS)]


def detail_views(rec: dict[str, Any]) -> list[Any]:
    """Values for ``ResultCell.details`` (metrics, keyframe table, trajectories, downloads)."""
    files = [*rec["glb"], *rec["bvh"], rec["npy"], rec["control_json"], rec["metrics_json"]]
    return [metrics_markdown(rec), keyframe_rows(rec), record_figure(rec), files]


def record_views(rec: dict[str, Any]) -> list[Any]:
    """Values for ``ResultCell.outputs`` from a history entry (``RunRecord.to_state()``)."""
    return [*model_updates(rec), *detail_views(rec)]


def generate_ui(pipeline: Any, runs: SessionRuns, prompt: str, length_seconds: Any, seed: Any, num_samples: Any,
                preset: str, cfg_scale: Any, guidance_iters: Any, guidance_lr: Any, control: dict[str, Any] | None,
                history: list[dict[str, Any]], session: str, run_cell: RunCell, result: ResultCell,
                history_outputs: Any, steps: int | None = None) -> Any:
    """Streaming handler body: yields ``{component: value}`` updates; raises gr.Error on bad input."""
    try:
        req = make_request(prompt, control, length_seconds, seed, preset, num_samples, cfg_scale,
                           guidance_iters, guidance_lr, steps=steps)
    except ValueError as e:
        raise gr.Error(f"Cannot generate: {e}") from None
    cancel = runs.start(session)
    target = mask = None
    if req.control:
        target, mask = ControlSpec.from_json(req.control).to_targets(req.length)
    try:
        yield {run_cell.progress: progress_html(0, 0, "· queued"), run_cell.run: gr.update(interactive=False)}
        for event in run_generation(pipeline, req, cancel):
            if isinstance(event, Progress):
                update = {run_cell.progress: progress_html(event.step, event.total)}
                if event.preview is not None:
                    update[run_cell.live] = preview_figure(event.preview, target, mask, event.step, event.total)
                yield update
            else:
                rec = event.to_state()
                history = [rec, *history][:20]
                # Model3D ignores values streamed by a generator (gradio 6.33): the models are
                # set by a follow-up event from the history (see ui.studio).
                yield {run_cell.progress: progress_html(1, 1, f"· done in {event.seconds:.1f} s"),
                       run_cell.run: gr.update(interactive=True),
                       **dict(zip(result.details, detail_views(rec))), **history_outputs(history)}
    except Cancelled:
        yield {run_cell.progress: "<div class='omni-progress cancelled'>cancelled</div>",
               run_cell.run: gr.update(interactive=True)}
    except ValueError as e:  # pipeline-side validation the UI did not catch
        raise gr.Error(f"Cannot generate: {e}") from None
    finally:
        runs.finish(session, cancel)


def cancel_ui(runs: SessionRuns, session: str) -> str:
    if runs.cancel(session):
        return "<div class='omni-progress cancelled'>cancelling…</div>"
    return "<div class='omni-progress idle'>nothing to cancel</div>"


def api_generate(pipeline: Any, runs: SessionRuns, prompt: str, control: str, length_seconds: float, seed: int,
                 preset: str, session: str, progress: Any = None, steps: int | None = None) -> Any:
    """Body of the ``/generate`` endpoint: yields (None, None, progress JSON) then (GLB, BVH, metrics JSON)."""
    try:
        req = make_request(prompt, control, length_seconds, seed, preset, steps=steps)
    except ValueError as e:
        raise gr.Error(f"Cannot generate: {e}") from None
    cancel = runs.start(session)
    try:
        for event in run_generation(pipeline, req, cancel):
            if isinstance(event, Progress):
                if progress is not None:
                    progress((event.step, event.total), desc="denoising")
                yield None, None, json.dumps({"status": "running", "step": event.step, "total": event.total})
            else:
                yield event.glb[0], event.bvh[0], json.dumps({"status": "done", **event.summary()})
    except Cancelled:
        raise gr.Error("generation cancelled") from None
    except ValueError as e:
        raise gr.Error(f"Cannot generate: {e}") from None
    finally:
        runs.finish(session, cancel)
