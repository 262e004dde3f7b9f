"""Plotly figures for the studio: constraint preview, live denoising preview, result trajectories."""
from __future__ import annotations

from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from omni.control import ControlSpec
from omni.motion.skeleton import FPS, JOINT_INDEX, JOINT_NAMES

PALETTE = ["#f97316", "#38bdf8", "#84cc16", "#ec4899", "#eab308", "#a855f7", "#14b8a6", "#f43f5e"]
_LAYOUT = dict(margin=dict(l=10, r=10, t=36, b=10), paper_bgcolor="rgba(0,0,0,0)", font=dict(size=11),
               legend=dict(orientation="h", y=-0.05))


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


def preview_figure(joints: np.ndarray, target: np.ndarray | None, mask: np.ndarray | None,
                   step: int, total: int) -> go.Figure:
    """Top view of the current x0 estimate (sample 0) of the controlled joints (pelvis if none)."""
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
    fig.update_layout(**_LAYOUT, height=300, title=dict(text=f"Denoising step {step}/{total}: current estimate (top view)", x=0.02),
                      xaxis=dict(title="x (m)", autorange="reversed"), yaxis=dict(title="z (m)", scaleanchor="x"))
    return fig


def trajectory_figure(joints: np.ndarray, target: np.ndarray | None, mask: np.ndarray | None,
                      fps: int = FPS) -> go.Figure:
    """x, y, z over time of each controlled joint (all variations) against its targets.

    joints (N, T, 22, 3); target / mask (T, 22, 3).
    """
    js = _controlled(mask) or [0]
    fig = make_subplots(rows=1, cols=3, subplot_titles=("x (m)", "y (m, up)", "z (m, forward)"))
    t = np.arange(joints.shape[1]) / fps
    for j in js:
        name = JOINT_NAMES[j]
        for a in range(3):
            for n in range(joints.shape[0]):
                fig.add_trace(go.Scatter(x=t, y=joints[n, :, j, a], mode="lines", legendgroup=name,
                                         name=name if n == 0 else f"{name} v{n + 1}", showlegend=(a == 0),
                                         line=dict(color=_color(name), width=2, dash="solid" if n == 0 else "dot")),
                              row=1, col=a + 1)
            if mask is not None and mask[:, j, a].any():
                f = np.flatnonzero(mask[:, j, a])
                fig.add_trace(go.Scatter(x=f / fps, y=target[f, j, a], mode="markers", legendgroup=name,
                                         name=f"{name} target", showlegend=(a == 0),
                                         marker=dict(color=_color(name), size=7, symbol="x")), row=1, col=a + 1)
    fig.update_layout(**_LAYOUT, height=300, title=dict(text="Controlled joints vs targets (× = target)", x=0.02))
    fig.update_xaxes(title_text="time (s)")
    return fig
