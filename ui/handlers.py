"""The streaming handlers of the Generate button and of ``/generate`` (async generators).

Both follow ``ui.lifecycle``: validate, start a ``Run`` for the session, stream its newest state,
and cancel it whatever way the handler ends. User errors never raise into the page: the
progress line says what to fix, a toast repeats it, and Generate is usable again at once.
"""
from __future__ import annotations

import json
from collections.abc import AsyncIterator, Callable
from typing import Any

import gradio as gr

from omni.control import ControlSpec
from ui.errors import note_user_error, user_error
from ui.figures import preview_figure
from ui.lifecycle import CANCELLED, DONE, EXPORTING, FAILED, RUNNING, WAITING, Engine, RunState, UserError
from ui.results import (BUSY_LABEL, GENERATE_LABEL, ResultCell, RunCell, detail_views, progress_html)
from ui.runner import RunRequest
from ui.history import MAX_HISTORY

UI_MIN_INTERVAL_S = 0.1   # at most ~10 progress updates a second per tab


def ready_button() -> Any:
    return gr.update(value=GENERATE_LABEL, interactive=True)


def busy_button() -> Any:
    return gr.update(value=BUSY_LABEL, interactive=False)


def state_html(state: RunState) -> str:
    if state.phase == WAITING:
        return progress_html("waiting", "waiting for a free slot… (other runs are computing)")
    if state.phase == RUNNING:
        if state.total == 0:
            return progress_html("running", "starting…")
        return progress_html("running", f"denoising step {state.step} / {state.total}", state.step, state.total)
    if state.phase == EXPORTING:
        return progress_html("running", "writing GLB / BVH / MP4 / GIF…", state.total, state.total)
    if state.phase == DONE:
        rec = state.record
        steps = rec.settings.get("steps", state.total) if rec else state.total
        secs = f" in {rec.seconds:.1f} s" if rec else ""
        return progress_html("done", f"✓ done: {steps} denoising steps{secs}", 1, 1)
    if state.phase == CANCELLED:
        return progress_html("cancelled", "cancelled — ready for the next run")
    return progress_html("error", f"⚠ Cannot generate: {state.error}")


def error_updates(run_cell: RunCell, where: str, session: str, message: str) -> dict[Any, Any]:
    """A user error: one log line, a toast, the message in the progress line, Generate usable."""
    note_user_error(where, session, message)
    gr.Warning(message)
    return {run_cell.progress: progress_html("error", f"⚠ {message}"), run_cell.run: ready_button()}


async def generate_ui(engine: Engine, session: str, make: Callable[[], RunRequest], run_cell: RunCell,
                      result: ResultCell, fresh: gr.State, history: list[dict[str, Any]],
                      history_outputs: Callable[[list[dict[str, Any]]], dict[Any, Any]]) -> AsyncIterator[dict]:
    """The Generate button: yields ``{component: value}`` updates until the run ends.

    ``make()`` builds the validated request (ValueError → an error line, nothing starts).
    ``fresh`` receives the finished run's record (a follow-up event shows it in the 3D view); it is
    cleared when the run starts, so a cancelled or failed run never re-shows an older result.
    """
    try:
        request = make()
        run = engine.start(session, request, limit=1)
    except (ValueError, UserError) as e:
        yield error_updates(run_cell, "generate", session, f"Cannot generate: {e}")
        return
    target = mask = None
    if request.control:
        target, mask = ControlSpec.from_json(request.control).to_targets(request.length)
    shown_preview = -1
    async for state in run.updates(min_interval_s=UI_MIN_INTERVAL_S):
        update: dict[Any, Any] = {run_cell.progress: state_html(state)}
        if state.phase in (WAITING, RUNNING) and shown_preview < 0:
            update.update({run_cell.run: busy_button(), fresh: None})
            shown_preview = 0
        if state.phase == RUNNING and state.preview is not None and state.preview_step != shown_preview:
            shown_preview = state.preview_step
            update[run_cell.live] = preview_figure(state.preview, target, mask, state.preview_step, state.total)
        if state.phase == DONE and state.record is not None:
            rec = state.record.to_state()
            history = [rec, *history][:MAX_HISTORY]
            update.update({run_cell.run: ready_button(), fresh: rec,
                           **dict(zip(result.details, detail_views(rec))), **history_outputs(history)})
        elif state.phase == CANCELLED:
            update[run_cell.run] = ready_button()
        elif state.phase == FAILED:
            update.update(error_updates(run_cell, "generate", session, f"Cannot generate: {state.error}"))
        yield update


def cancel_ui(engine: Engine, session: str, run_cell: RunCell) -> dict[Any, Any]:
    """The Cancel button (not queued): stops this tab's runs and gives the page back at once."""
    n = engine.sessions.cancel_session(session)
    text = "cancelled — ready for the next run" if n else "nothing to cancel"
    return {run_cell.progress: progress_html("cancelled" if n else "idle", text), run_cell.run: ready_button()}


async def api_generate(engine: Engine, session: str, make: Callable[[], RunRequest],
                       progress: Any = None) -> AsyncIterator[tuple[Any, Any, str]]:
    """``/generate``: yields (None, None, status JSON) while it runs, then (GLB, BVH, metrics JSON).

    Status JSON: ``{"status": "queued"}``, ``{"status": "running", "step": i, "total": N}``;
    the last output is ``{"status": "done", ...the run summary}``. Errors raise ``gr.Error``.
    """
    try:
        request = make()
        run = engine.start(session, request)
    except (ValueError, UserError) as e:
        raise user_error("api /generate", session, f"Cannot generate: {e}") from None
    async for state in run.updates():
        if state.phase == WAITING:
            yield None, None, json.dumps({"status": "queued"})
        elif state.phase == RUNNING:
            if progress is not None and state.total:
                progress((state.step, state.total), desc="denoising")
            yield None, None, json.dumps({"status": "running", "step": state.step, "total": state.total,
                                          "queued_s": round(state.queued_s, 3)})
        elif state.phase == DONE and state.record is not None:
            rec = state.record
            yield rec.glb[0], rec.bvh[0], json.dumps({"status": "done", "queued_s": round(state.queued_s, 3),
                                                      **rec.summary()})
        elif state.phase == CANCELLED:
            raise user_error("api /generate", session, "generation cancelled")
        elif state.phase == FAILED:
            raise user_error("api /generate", session, f"Cannot generate: {state.error}")
