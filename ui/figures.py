"""Plotly figures for the studio: constraint preview, live denoising preview, result trajectories."""
from __future__ import annotations

from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from omni.control import ControlSpec
from omni.motion.skeleton import FPS, JOINT_INDEX, JOINT_NAMES

PALETTE = ["#f97316", "#38bdf8", "#84cc16", "#ec4899", "#eab308", "#a855f7", "#14b8a6", "#f43f5e"]
_LAYOUT = dict(margin=dict(l=10, r=10, t=56, b=10), paper_bgcolor="rgba(0,0,0,0)", font=dict(size=11),
               legend=dict(orientation="h", y=-0.05))
# Legends above the plot area (below the title): never on top of an axis title.
_LEGEND_TOP = dict(orientation="h", x=0, xanchor="left", y=1.0, yanchor="bottom", font=dict(size=10))
PREVIEW_MARGIN_M = 1.0   # live preview: margin around the targets and the start
PREVIEW_REACH_M = 3.0    # ...and how far beyond that the (noisy) estimate may widen the view


def _color(name: str) -> str:
    return PALETTE[JOINT_INDEX[name] % len(PALETTE)]


def constraints_figure(control: dict[str, Any] | None, length: int) -> go.Figure:
    """3D preview of every keyframe (y up) with the floor, the start position and the facing.

    Free axes are drawn at 0 (x/z) or on the floor (y) with open markers, so a height-only
    keyframe still shows where in time it is.
    """
    fig = go.Figure()
    spec = ControlSpec.from_json(control) if control else None
    pts = np.zeros((0, 3))
    if spec is not None:
        by_joint: dict[str, list[dict[str, Any]]] = {}
        for k in spec.keyframes():
            by_joint.setdefault(k["joint"], []).append(k)
        for name, kfs in by_joint.items():
            xyz = np.array([[0.0 if v is None else v for v in k["target"]] for k in kfs])
            full = [len(k["axes"]) == 3 for k in kfs]
            text = [f"{name} · frame {k['frame']} ({k['frame'] / FPS:.2f} s) · axes {k['axes']}" for k in kfs]
            fig.add_trace(go.Scatter3d(
                x=xyz[:, 0], y=xyz[:, 2], z=xyz[:, 1], mode="lines+markers", name=name, text=text,
                hoverinfo="text", line=dict(color=_color(name), width=4),
                marker=dict(size=4, color=_color(name), symbol=["circle" if f else "circle-open" for f in full])))
            pts = np.concatenate([pts, xyz])
    ext = max(2.0, float(np.abs(pts[:, [0, 2]]).max()) + 0.8 if len(pts) else 2.0)
    g = np.array([-ext, ext])
    fig.add_trace(go.Mesh3d(x=[g[0], g[1], g[1], g[0]], y=[g[0], g[0], g[1], g[1]], z=[0, 0, 0, 0],
                            i=[0, 0], j=[1, 2], k=[2, 3], color="#94a3b8", opacity=0.25, name="floor",
                            hoverinfo="skip", showlegend=False))
    fig.add_trace(go.Scatter3d(x=[0, 0], y=[0, 0.6], z=[0, 0], mode="lines", line=dict(color="#0f172a", width=6),
                               name="start · facing +z", hoverinfo="name"))
    fig.add_trace(go.Cone(x=[0], y=[0.6], z=[0], u=[0], v=[0.25], w=[0], sizemode="absolute", sizeref=0.2,
                          colorscale=[[0, "#0f172a"], [1, "#0f172a"]], showscale=False, hoverinfo="skip"))
    fig.add_trace(go.Scatter3d(x=[0], y=[0], z=[0], mode="markers", marker=dict(size=6, color="#0f172a"),
                               name="start", hoverinfo="name", showlegend=False))
    n = 0 if spec is None else spec.num_keyframes
    fig.update_layout(**_LAYOUT, height=360, title=dict(text=f"Constraints: {n} keyframe(s), {length / FPS:g} s", x=0.02),
                      scene=dict(xaxis_title="x (m)", yaxis_title="z (m, forward)", zaxis_title="y (m, up)",
                                 aspectmode="manual", aspectratio=dict(x=1, y=1, z=0.45),
                                 camera=dict(eye=dict(x=-0.85, y=-0.95, z=0.5))))
    return fig


def _controlled(mask: np.ndarray | None) -> list[int]:
    return [] if mask is None else [int(j) for j in np.flatnonzero(mask.any((0, 2)))]


def _preview_box(joints: np.ndarray, js: list[int], target: np.ndarray | None,
                 mask: np.ndarray | None) -> tuple[list[float], list[float]]:
    """x and z ranges of the live preview: the targets (and start) with a margin, plus the
    estimate where it stays within a few metres of them. Early denoising estimates are noise
    tens of metres wide; autoscaling to them squeezes a 2 m path into a dot."""
    pts = [np.zeros((1, 2))]
    if mask is not None and target is not None:
        for j in js:
            f = np.flatnonzero(mask[:, j, 0] | mask[:, j, 2])
            if len(f):
                pts.append(target[f, j][:, [0, 2]])
    anchor = np.concatenate(pts)
    lo, hi = anchor.min(0) - PREVIEW_MARGIN_M, anchor.max(0) + PREVIEW_MARGIN_M
    est = joints[0][:, js][:, :, [0, 2]].reshape(-1, 2)
    est = est[np.isfinite(est).all(1)]
    if len(est):
        q_lo, q_hi = np.percentile(est, 2, axis=0), np.percentile(est, 98, axis=0)
        lo = np.minimum(lo, np.maximum(q_lo, lo - PREVIEW_REACH_M))
        hi = np.maximum(hi, np.minimum(q_hi, hi + PREVIEW_REACH_M))
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1.0)   # square, at least 2 m
    return [centre[0] + half, centre[0] - half], [centre[1] - half, centre[1] + half]   # x reversed: +x left


def preview_figure(joints: np.ndarray, target: np.ndarray | None, mask: np.ndarray | None,
                   step: int, total: int) -> go.Figure:
    """Top view of the current x0 estimate (sample 0) of the controlled joints (pelvis if none).

    joints (N, T, 22, 3) metres; target / mask (T, 22, 3) or None.
    """
    fig = go.Figure()
    js = _controlled(mask) or [0]
    for j in js:
        name = JOINT_NAMES[j]
        fig.add_trace(go.Scatter(x=joints[0, :, j, 0], y=joints[0, :, j, 2], mode="lines", name=name,
                                 line=dict(color=_color(name), width=2)))
        if mask is not None and mask[:, j].any():
            f = np.flatnonzero(mask[:, j].any(-1))
            tx = np.where(mask[f, j, 0], target[f, j, 0], joints[0, f, j, 0])
            tz = np.where(mask[f, j, 2], target[f, j, 2], joints[0, f, j, 2])
            fig.add_trace(go.Scatter(x=tx, y=tz, mode="markers", name=f"{name} target", showlegend=False,
                                     marker=dict(color=_color(name), size=8, symbol="x")))
    xr, zr = _preview_box(joints, js, target, mask)
    fig.update_layout(**{**_LAYOUT, "legend": _LEGEND_TOP}, height=320,
                      title=dict(text=f"Step {step}/{total}: current estimate (top view)", x=0.02, y=0.98),
                      # Equal metres on both axes by shrinking the plot area, never by widening a range.
                      xaxis=dict(title="x (m)", range=xr, constrain="domain"),
                      yaxis=dict(title="z (m, forward)", range=zr, scaleanchor="x", constrain="domain"))
    return fig


def trajectory_figure(joints: np.ndarray, target: np.ndarray | None, mask: np.ndarray | None,
                      fps: int = FPS) -> go.Figure:
    """x, y, z over time (three stacked rows) of each controlled joint, all variations, vs targets.

    joints (N, T, 22, 3); target / mask (T, 22, 3). The legend sits above the plots, clear of
    every axis label, and the rows fit a phone's width.
    """
    js = _controlled(mask) or [0]
    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.04)
    t = np.arange(joints.shape[1]) / fps
    for j in js:
        name = JOINT_NAMES[j]
        for a in range(3):
            for n in range(joints.shape[0]):
                fig.add_trace(go.Scatter(x=t, y=joints[n, :, j, a], mode="lines", legendgroup=name,
                                         name=name if n == 0 else f"{name} v{n + 1}",
                                         showlegend=(a == 0 and (n == 0 or len(js) == 1)),
                                         line=dict(color=_color(name), width=2, dash="solid" if n == 0 else "dot")),
                              row=a + 1, col=1)
            if mask is not None and mask[:, j, a].any():
                f = np.flatnonzero(mask[:, j, a])
                fig.add_trace(go.Scatter(x=f / fps, y=target[f, j, a], mode="markers", legendgroup=name,
                                         name="target (×)", showlegend=(a == 0 and j == js[0]),
                                         marker=dict(color=_color(name), size=7, symbol="x")), row=a + 1, col=1)
    for a, label in enumerate(("x (m)", "y (m, up)", "z (m, fwd)")):
        fig.update_yaxes(title_text=label, row=a + 1, col=1, title_standoff=4)
    fig.update_xaxes(title_text="time (s)", row=3, col=1)
    fig.update_layout(**{**_LAYOUT, "legend": _LEGEND_TOP, "margin": dict(l=10, r=10, t=70, b=40)}, height=460,
                      title=dict(text="Controlled joints vs targets", x=0.02, y=0.985))
    return fig
