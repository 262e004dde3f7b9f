"""Run and result cells: Generate / Cancel with streamed progress, the 3D result and its metrics.

``render_run`` / ``render_result`` build the cells; ``record_views`` turns a finished run (a
history entry) into the result cell's values. The streaming handlers themselves are in
``ui.handlers`` (they follow ``ui.lifecycle``'s design).
"""
from __future__ import annotations

import html
import json
from dataclasses import dataclass
from typing import Any

import gradio as gr
import numpy as np

from omni.control import ControlSpec
from omni.motion.skeleton import FPS
from ui.figures import trajectory_figure

KF_COLUMNS = ["var.", "joint", "frame", "s", "axes", "error (cm)"]
GENERATE_LABEL = "Generate motion"
BUSY_LABEL = "Generating…"

# Per-variation metrics shown under the result, in order; a column appears when the engine
# reports its key. (key, header, formatter)
METRIC_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("num_keyframes", "keyframes", "int"),
    ("mean_error_m", "mean error (cm)", "cm"),
    ("max_error_m", "max error (cm)", "cm"),
    ("keyframe_spike_share", "keyframes with a spike", "pct"),
    ("max_keyframe_accel_m", "max jump at a keyframe (cm/frame²)", "cm"),
    ("neighbor_error_m", "error ±1 frame (cm)", "cm"),
    ("bone_length_cv", "bone-length variation", "pct"),
    ("mean_acceleration", "mean accel. (m/s²)", "f1"),
    ("foot_skating_ratio", "foot skating", "f3"),
    ("glide_share", "frames gliding (body moves, no foot still)", "pct"),
)


@dataclass
class RunCell:
    run: gr.Button
    cancel: gr.Button
    progress: gr.HTML
    live: gr.Plot


@dataclass
class ResultCell:
    pick: gr.Radio
    model: gr.Model3D
    metrics: gr.Markdown
    keyframes: gr.Dataframe
    trajectories: gr.Plot
    files: gr.File

    @property
    def details(self) -> list[gr.components.Component]:
        return [self.pick, self.metrics, self.keyframes, self.trajectories, self.files]

    @property
    def outputs(self) -> list[gr.components.Component]:
        return [*self.details, self.model]


# ---------------------------------------------------------------------- progress line
def progress_html(kind: str, text: str, step: int = 0, total: int = 0) -> str:
    """The progress line: a bar (when there are steps) and one escaped message."""
    bar = ""
    if total > 0:
        pct = round(100 * min(step, total) / total)
        bar = f"<div class='omni-bar'><div style='width:{pct}%'></div></div>"
    return (f"<div class='omni-progress {kind}' data-step='{step}' data-total='{total}'>{bar}"
            f"<span>{html.escape(text)}</span></div>")


IDLE_HTML = progress_html("idle", "ready")


def render_run() -> RunCell:
    with gr.Row(elem_classes="omni-run-row"):
        run = gr.Button(GENERATE_LABEL, variant="primary", elem_id="omni-generate", scale=3, min_width=160)
        cancel = gr.Button("Cancel", variant="stop", elem_id="omni-cancel", scale=1, min_width=100)
    progress = gr.HTML(IDLE_HTML, elem_id="omni-progress")
    live = gr.Plot(label="Live preview of the controlled joints (top view)", elem_id="omni-live")
    return RunCell(run, cancel, progress, live)


def render_result() -> ResultCell:
    pick = gr.Radio(["Variation 1"], value="Variation 1", label="Show variation", visible=False,
                    elem_id="omni-variation-pick")
    model = gr.Model3D(label="Result", height=420, clear_color=(0.06, 0.09, 0.16, 1.0),
                       camera_position=(-60, 70, 5.5), elem_id="omni-model", interactive=False)
    with gr.Row(equal_height=False, elem_classes="omni-wrap-row"):
        with gr.Column(scale=2, min_width=300):
            metrics = gr.Markdown("Run a generation to see its metrics.", elem_id="omni-metrics")
            keyframes = gr.Dataframe(headers=KF_COLUMNS, label="Per-keyframe error", interactive=False,
                                     max_height=240, elem_id="omni-kf-errors", wrap=True)
        with gr.Column(scale=3, min_width=300):
            trajectories = gr.Plot(label="Trajectories vs targets", elem_id="omni-trajectories")
    files = gr.File(label="Downloads: GLB rig, BVH, MP4, GIF, joints .npy, control JSON, metrics JSON", file_count="multiple",
                    interactive=False, elem_id="omni-downloads")
    return ResultCell(pick, model, metrics, keyframes, trajectories, files)


# ---------------------------------------------------------------------- result views
def _format(value: Any, kind: str) -> str:
    if value is None:
        return "–"
    v = float(value)
    return {"int": f"{int(v)}", "cm": f"{100 * v:.1f}", "pct": f"{100 * v:.0f} %",
            "f1": f"{v:.1f}", "f3": f"{v:.3f}"}[kind]


def _md(text: str) -> str:
    """User text inside Markdown: HTML-escaped, and no Markdown / table syntax."""
    out = text.replace("\\", "\\\\")
    for ch in "`*_[]|#~":
        out = out.replace(ch, "\\" + ch)
    return html.escape(out, quote=False)      # < > & as text: no tag ever reaches the page


def metrics_markdown(rec: dict[str, Any]) -> str:
    """Run header, then one row per measure and one column per variation: the keyframe error
    stands beside the spike and neighbour measures, so a teleport cannot hide behind 0.0 cm."""
    req = rec["request"]
    prompt = _md(req["prompt"]) or "(no text)"
    lines = [f"**Run {rec['run_id'][-8:]}** · “{prompt}” · {req['length'] / FPS:g} s · seed {req['seed']} · "
             f"preset `{req['preset']}` · {rec['seconds']:.1f} s"]
    settings = rec.get("settings") or {}
    for i, used in enumerate(settings.get("retrieved") or [] if settings.get("init") == "retrieval" else []):
        kind = f"{_md(str(used['kind']))}, " if used.get("kind") else ""
        how = "laid onto the route" if used.get("walked") else ("mirrored" if used.get("mirrored") else "as recorded")
        if used.get("legs_kept") and not used.get("walked"):
            how += ", its standing legs kept" if used.get("stands") else ", its stepping legs kept"
        strength = settings.get("init_strength_used", settings.get("init_strength", 0))
        detail = (f"; its motion faster than {float(used['edit_hz']):g} Hz is the clip's (the model's edit is slower)"
                  if used.get("edit_hz") else "")
        lines.append(f"\nVariation {i + 1} started from a real clip ({kind}{how}): “{_md(str(used.get('caption', '')))}”, "
                     f"noised to {100 * float(strength):.0f} % of the steps and made new by the model{detail}.")
    metrics = rec["metrics"]
    columns = [c for c in METRIC_COLUMNS if any(c[0] in m for m in metrics)]
    lines += ["", "| measure | " + " | ".join(f"var. {i + 1}" for i in range(len(metrics))) + " |",
              "|---" * (len(metrics) + 1) + "|"]
    for key, header, kind in columns:
        lines.append(f"| {header} | " + " | ".join(_format(m.get(key), kind) for m in metrics) + " |")
    for i, m in enumerate(metrics):
        share = m.get("keyframe_spike_share")
        if share:
            lines.append(f"\n⚠ Variation {i + 1}: {100 * share:.0f} % of its keyframes are met by a jump "
                         f"(up to {_format(m.get('max_keyframe_accel_m'), 'cm')} cm/frame²), "
                         "not by a smooth motion — the keyframe error alone would hide this.")
    return "\n".join(lines)


def keyframe_rows(rec: dict[str, Any]) -> list[list[Any]]:
    return [[i + 1, e["joint"], e["frame"], round(e["frame"] / FPS, 2), e["axes"], round(100 * e["error_m"], 2)]
            for i, errs in enumerate(rec["keyframe_errors"]) for e in errs]


def record_figure(rec: dict[str, Any]) -> Any:
    joints = np.load(rec["npy"], allow_pickle=False)
    with open(rec["control_json"], encoding="utf-8") as f:
        control = json.load(f)
    target = mask = None
    if control.get("joints"):
        target, mask = ControlSpec.from_json({k: v for k, v in control.items() if k != "text"}).to_targets(joints.shape[1])
    return trajectory_figure(joints, target, mask)


def variation_choices(rec: dict[str, Any]) -> list[str]:
    return [f"Variation {i + 1}" for i in range(len(rec["glb"]))]


def variation_index(rec: dict[str, Any], choice: str | None) -> int:
    choices = variation_choices(rec)
    return choices.index(choice) if choice in choices else 0


def model_value(rec: dict[str, Any] | None, choice: str | None = None) -> Any:
    """The GLB the 3D view shows for ``choice`` (``gr.skip()`` without a run)."""
    if rec is None:
        return gr.skip()
    return rec["glb"][variation_index(rec, choice)]


def detail_views(rec: dict[str, Any]) -> list[Any]:
    """Values for ``ResultCell.details`` (variation picker, metrics, keyframe table, trajectories, downloads)."""
    choices = variation_choices(rec)
    files = [*rec["glb"], *rec["bvh"], *rec.get("mp4", []), *rec.get("gif", []), rec["npy"], rec["control_json"],
             rec["metrics_json"]]
    return [gr.update(choices=choices, value=choices[0], visible=len(choices) > 1),
            metrics_markdown(rec), keyframe_rows(rec), record_figure(rec), files]


def record_views(rec: dict[str, Any]) -> list[Any]:
    """Values for ``ResultCell.outputs`` from a history entry (``RunRecord.to_state()``)."""
    return [*detail_views(rec), model_value(rec)]
