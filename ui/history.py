"""Run history cell: every finished run of this session (``gr.State``), show / reload / compare.

Entries are ``RunRecord.to_state()`` dicts, newest first, at most 20 per session.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gradio as gr

from ui.results import metrics_markdown, record_views

HISTORY_COLUMNS = ["run", "prompt", "length (s)", "seed", "preset", "variations", "mean err (cm)", "skating"]


@dataclass
class HistoryCell:
    state: gr.State
    table: gr.Dataframe
    pick: gr.Dropdown
    show: gr.Button
    reload: gr.Button
    pick_b: gr.Dropdown
    compare: gr.Button
    compare_models: list[gr.Model3D]
    compare_md: gr.Markdown

    def outputs(self, history: list[dict[str, Any]]) -> dict[Any, Any]:
        """Updates of the history widgets for a new history list."""
        choices = [label(r) for r in history]
        first = choices[0] if choices else None
        second = choices[1] if len(choices) > 1 else first
        return {self.state: history, self.table: history_rows(history),
                self.pick: gr.update(choices=choices, value=first),
                self.pick_b: gr.update(choices=choices, value=second)}


def label(rec: dict[str, Any]) -> str:
    prompt = rec["request"]["prompt"] or "(no text)"
    return f"{rec['run_id'][-6:]} · {prompt[:40]}"


def history_rows(history: list[dict[str, Any]]) -> list[list[Any]]:
    rows = []
    for r in history:
        req, m = r["request"], r["metrics"][0] if r["metrics"] else {}
        err = m.get("mean_error_m")
        rows.append([r["run_id"][-6:], req["prompt"], req["length"] / 20, req["seed"], req["preset"],
                     req["num_samples"], "–" if err is None else round(100 * err, 1),
                     round(m.get("foot_skating_ratio", 0.0), 3)])
    return rows


def find(history: list[dict[str, Any]], choice: str | None) -> dict[str, Any]:
    for r in history or []:
        if label(r) == choice:
            return r
    raise gr.Error("Pick a run from the history first.")


def render() -> HistoryCell:
    state = gr.State([])
    table = gr.Dataframe(headers=HISTORY_COLUMNS, value=[], interactive=False, label="Runs in this session (newest first)",
                         max_height=220, elem_id="omni-history")
    with gr.Row():
        pick = gr.Dropdown([], label="Run", scale=3, elem_id="omni-history-pick")
        show = gr.Button("Show result", scale=1)
        reload = gr.Button("Reload its settings", scale=1)
    with gr.Accordion("Compare two runs", open=False):
        with gr.Row():
            pick_b = gr.Dropdown([], label="Compare with", scale=3)
            compare = gr.Button("Compare", scale=1)
        with gr.Row():
            models = [gr.Model3D(label=f"Run {c}", height=320, clear_color=(0.06, 0.09, 0.16, 1.0), interactive=False)
                      for c in "AB"]
        compare_md = gr.Markdown()
    return HistoryCell(state, table, pick, show, reload, pick_b, compare, models, compare_md)


def on_compare(history: list[dict[str, Any]], a: str, b: str) -> list[Any]:
    ra, rb = find(history, a), find(history, b)
    md = f"**A** — {metrics_markdown(ra)}\n\n**B** — {metrics_markdown(rb)}"
    return [ra["glb"][0], rb["glb"][0], md]


def on_reload(history: list[dict[str, Any]], choice: str) -> list[Any]:
    """Settings of an earlier run → the input cells (prompt, length, seed, ..., table, sketch)."""
    from ui.editor import sync_views, ok

    r = find(history, choice)
    req = r["request"]
    views = sync_views(req["control"], req["length"], message=ok(f"settings of run {r['run_id'][-6:]} reloaded"))
    o = req.get("overrides", {})
    return [req["prompt"], req["length"] / 20, req["seed"], req["num_samples"], req["preset"],
            o.get("cfg_scale"), o.get("guidance_iters"), o.get("guidance_lr"), *views]


def listen(h: HistoryCell, result_outputs: list[Any], input_outputs: list[Any]) -> None:
    h.show.click(lambda hist, c: record_views(find(hist, c)), [h.state, h.pick], result_outputs,
                 api_visibility="private")
    h.reload.click(on_reload, [h.state, h.pick], input_outputs, api_visibility="private")
    h.compare.click(on_compare, [h.state, h.pick, h.pick_b], [*h.compare_models, h.compare_md],
                    api_visibility="private")

