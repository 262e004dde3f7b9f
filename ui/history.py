"""Run history cell: every finished run of this session (``gr.State``), show / reload / compare.

Entries are ``RunRecord.to_state()`` dicts, newest first, at most ``MAX_HISTORY`` per session.
The state is per browser session (gradio keeps one copy per tab), so no one sees another's runs.
Handlers never raise: a missing pick is a toast, and every other widget keeps its value.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gradio as gr

from ui.results import metrics_markdown, record_views

MAX_HISTORY = 20
PROMPT_CHARS = 28   # the table's prompt column is cut to this, so the numbers stay on screen
# The error columns come right after the prompt: they are what one compares.
HISTORY_COLUMNS = ["run", "prompt", "mean err (cm)", "spikes", "skating", "preset", "s", "seed", "var."]
HISTORY_WIDTHS = ["9%", "27%", "12%", "10%", "10%", "10%", "7%", "8%", "7%"]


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

    @property
    def components(self) -> list[Any]:
        return [self.state, self.table, self.pick, self.pick_b]


def label(rec: dict[str, Any]) -> str:
    prompt = rec["request"]["prompt"] or "(no text)"
    return f"{rec['run_id'][-6:]} · {prompt[:40]}"


def _short(text: str) -> str:
    return text if len(text) <= PROMPT_CHARS else text[:PROMPT_CHARS - 1] + "…"


def history_rows(history: list[dict[str, Any]]) -> list[list[Any]]:
    rows = []
    for r in history:
        req, m = r["request"], r["metrics"][0] if r["metrics"] else {}
        err, spikes = m.get("mean_error_m"), m.get("keyframe_spike_share")
        rows.append([r["run_id"][-6:], _short(req["prompt"] or "(no text)"),
                     "–" if err is None else round(100 * err, 1),
                     "–" if spikes is None else f"{100 * spikes:.0f} %",
                     round(m.get("foot_skating_ratio", 0.0), 3), req["preset"], req["length"] / 20, req["seed"],
                     req["num_samples"]])
    return rows


def find(history: list[dict[str, Any]], choice: str | None) -> dict[str, Any] | None:
    for r in history or []:
        if label(r) == choice:
            return r
    return None


def render() -> HistoryCell:
    state = gr.State([])
    table = gr.Dataframe(headers=HISTORY_COLUMNS, value=[], interactive=False, label="Runs in this session (newest first)",
                         max_height=220, column_widths=HISTORY_WIDTHS, wrap=True, elem_id="omni-history")
    with gr.Row(elem_classes="omni-wrap-row"):
        pick = gr.Dropdown([], label="Run", scale=3, min_width=200, elem_id="omni-history-pick")
        show = gr.Button("Show result", scale=1, min_width=120, elem_id="omni-history-show")
        reload = gr.Button("Reload its settings", scale=1, min_width=120, elem_id="omni-history-reload")
    with gr.Accordion("Compare two runs", open=False):
        with gr.Row(elem_classes="omni-wrap-row"):
            pick_b = gr.Dropdown([], label="Compare with", scale=3, min_width=200)
            compare = gr.Button("Compare", scale=1, min_width=120)
        with gr.Row(elem_classes="omni-wrap-row"):
            models = [gr.Model3D(label=f"Run {c}", height=320, clear_color=(0.06, 0.09, 0.16, 1.0), interactive=False,
                                 min_width=280) for c in "AB"]
        compare_md = gr.Markdown()
    return HistoryCell(state, table, pick, show, reload, pick_b, compare, models, compare_md)


def _nothing_picked(n: int) -> list[Any]:
    gr.Warning("Pick a run from the history first.")
    return [gr.skip()] * n


def on_show(history: list[dict[str, Any]], choice: str | None, n_outputs: int) -> list[Any]:
    """``[record, *ResultCell.outputs]`` of the picked run."""
    r = find(history, choice)
    return [r, *record_views(r)] if r is not None else _nothing_picked(n_outputs)


def on_compare(history: list[dict[str, Any]], a: str | None, b: str | None) -> list[Any]:
    ra, rb = find(history, a), find(history, b)
    if ra is None or rb is None:
        return _nothing_picked(3)
    md = f"**A** — {metrics_markdown(ra)}\n\n**B** — {metrics_markdown(rb)}"
    return [ra["glb"][0], rb["glb"][0], md]


def on_reload(history: list[dict[str, Any]], choice: str | None, n_outputs: int) -> list[Any]:
    """Settings of an earlier run → the input cells (prompt, length, seed, ..., editor views)."""
    from ui.editor import ok, sync_views
    from ui.knobs import KNOBS

    r = find(history, choice)
    if r is None:
        return _nothing_picked(n_outputs)
    req = r["request"]
    views = sync_views(req["control"], req["length"], message=ok(f"settings of run {r['run_id'][-6:]} reloaded"))
    o = dict(req.get("overrides", {}))
    if req.get("steps") is not None:
        o["steps"] = req["steps"]
    knobs = []
    for k in KNOBS:
        v = o.get(k.override)
        knobs.append("" if v is None else f"{v / k.scale:g}")
    cleanup = req.get("foot_cleanup")
    return [req["prompt"], req["length"] / 20, req["seed"], req["num_samples"], req["preset"],
            gr.skip() if cleanup is None else bool(cleanup), *knobs, *views]


def listen(h: HistoryCell, result_outputs: list[Any], input_outputs: list[Any]) -> None:
    quick = dict(api_visibility="private", show_progress="hidden")
    h.show.click(lambda hist, c: on_show(hist, c, len(result_outputs)), [h.state, h.pick], result_outputs, **quick)
    h.reload.click(lambda hist, c: on_reload(hist, c, len(input_outputs)), [h.state, h.pick], input_outputs, **quick)
    h.compare.click(on_compare, [h.state, h.pick, h.pick_b], [*h.compare_models, h.compare_md], **quick)
