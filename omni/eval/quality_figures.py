"""The quality report's PNG: controlled trajectories against their targets, and filmstrips.

Top: one column per control setting example — the controlled joint's path seen from above
(generated, the real clip the control was cut from, the targets), and below it a zoom on the
keyframe with the largest second difference: the offset from that keyframe's target per
constrained axis, frame by frame, so a one-frame teleport shows as a V that touches zero only at
the key. Bottom: for a few labels, stick figures of a generated sample (user-style prompt) and
of a real clip, evenly spaced in time and re-centred on the pelvis, seen from the front-left.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from omni.motion import skeleton as sk

from .smoothness import second_difference

FILMSTRIP_LABELS = ("walk", "run", "walk_back", "turn_left", "wave_right", "raise_both", "bow", "kick")
CONTROL_EXAMPLES = ("sparse_1", "sparse_5", "dense_25", "inbetween")
FILMSTRIP_FRAMES = 5
ZOOM_FRAMES = 12         # the zoomed panel shows +-12 frames around the worst keyframe
VIEW_DEG = 35.0          # camera yaw: 0 = looking along -z at the body's front
POSE_SPACING_M = 0.75
AXIS_COLOURS = {"x": "tab:red", "y": "tab:green", "z": "tab:blue"}


def _worst_key(example: dict[str, Any]) -> tuple[int, int]:
    """(joint, frame) of the keyframe with the largest second difference of the generated motion."""
    keyed = example["mask"].any(-1)                                    # (T, 22)
    d2 = second_difference(example["joints"])[0]                       # (T, 22)
    frames, joints = np.nonzero(keyed)
    k = int(np.argmax(d2[frames, joints]))
    return int(joints[k]), int(frames[k])


def _short(text: str, n: int = 48) -> str:
    return text if len(text) <= n else text[:n - 3] + "..."


def _path_panel(ax: Any, example: dict[str, Any], joint: int) -> None:
    """Top view (x-z) of the controlled joint: generated, real, and the keyframe targets."""
    gen, real = example["joints"][:, joint], example["real"][:, joint]
    keyed = np.nonzero(example["mask"][:, joint].any(-1))[0]
    ax.plot(real[:, 0], real[:, 2], color="0.6", lw=1.2, ls="--", label="real clip")
    ax.plot(gen[:, 0], gen[:, 2], color="tab:purple", lw=1.5, label="generated")
    tgt = example["target"][keyed, joint]
    ax.scatter(tgt[:, 0], tgt[:, 2], s=10 if len(keyed) > 40 else 28, color="black", zorder=5, label="targets")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"{example['setting']}: {sk.JOINT_NAMES[joint]} ({len(keyed)} keys), top view\n"
                 f"\"{_short(example['text'])}\"", fontsize=9)


def _zoom_panel(ax: Any, example: dict[str, Any], joint: int, frame: int) -> None:
    """Offset from the keyframe's target, per axis, in cm, within +-ZOOM_FRAMES of it."""
    n = len(example["joints"])
    lo, hi = max(0, frame - ZOOM_FRAMES), min(n, frame + ZOOM_FRAMES + 1)
    rel = np.arange(lo, hi) - frame
    tgt = example["target"][frame, joint]
    axes = example["mask"][frame, joint]
    for a, name in enumerate("xyz"):
        if not axes[a]:
            continue
        ax.plot(rel, (example["real"][lo:hi, joint, a] - tgt[a]) * 100, color=AXIS_COLOURS[name], lw=1, ls="--",
                alpha=0.6)
        ax.plot(rel, (example["joints"][lo:hi, joint, a] - tgt[a]) * 100, color=AXIS_COLOURS[name], lw=1.6,
                marker=".", label=name)
    keyed = np.nonzero(example["mask"][lo:hi, joint].any(-1))[0]
    ax.scatter(keyed + lo - frame, np.zeros(len(keyed)), s=22, color="black", zorder=5)
    ax.axvline(0, color="0.8", lw=1)
    ax.set_xlabel(f"frames from keyframe {frame}")
    ax.set_ylabel("offset from its target (cm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best", title="solid: generated\ndashed: real", title_fontsize=7, ncol=3)
    ax.set_title("zoom on the key with the largest 2nd difference", fontsize=9)


def _project(joints: np.ndarray) -> np.ndarray:
    """(T, 22, 3) -> (T, 22, 2): horizontal screen axis from a camera yawed by VIEW_DEG, height."""
    a = np.radians(VIEW_DEG)
    horizontal = joints[..., 0] * np.cos(a) + joints[..., 2] * np.sin(a)
    return np.stack([horizontal, joints[..., 1]], -1)


def _strip(ax: Any, joints: np.ndarray, colour: str) -> None:
    picks = np.linspace(0, len(joints) - 1, FILMSTRIP_FRAMES).round().astype(int)
    pts = _project(joints[picks])                                      # (K, 22, 2)
    for k, pose in enumerate(pts):
        centre = k * POSE_SPACING_M
        shift = centre - pose[0, 0]                                    # re-centred on the pelvis
        shade = 0.4 + 0.6 * (k + 1) / len(pts)
        for chain in sk.KINEMATIC_CHAINS:
            ax.plot(pose[list(chain), 0] + shift, pose[list(chain), 1], color=colour, alpha=shade, lw=2)
        head = sk.JOINT_INDEX["head"]
        ax.scatter([pose[head, 0] + shift], [pose[head, 1]], s=16, color=colour, alpha=shade)
        ax.text(centre, -0.17, f"{picks[k] / sk.FPS:.1f} s", ha="center", va="top", fontsize=7, color="0.3")
    ax.axhline(0.0, color="0.75", lw=1)
    ax.set_xlim(-0.5, (len(pts) - 1) * POSE_SPACING_M + 0.5)
    ax.set_ylim(-0.35, 2.1)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([0, 1, 2])
    ax.tick_params(labelsize=7)


def render_figure(figure: dict[str, Any], result: dict[str, Any], path: str | Path) -> Path:
    """Draw the report figure to ``path`` (PNG); ``figure`` from :func:`omni.eval.quality.run_quality`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_setting = {ex["setting"]: ex for ex in figure.get("control", [])}
    controls = [by_setting[s] for s in CONTROL_EXAMPLES if s in by_setting]
    controls += [ex for s, ex in by_setting.items() if s not in CONTROL_EXAMPLES][:len(CONTROL_EXAMPLES) - len(controls)]
    labels = [lab for lab in FILMSTRIP_LABELS if lab in figure.get("generated", {})]
    labels += [lab for lab in figure.get("generated", {}) if lab not in labels][:max(0, 4 - len(labels))]
    strip_rows = (len(labels) + 1) // 2
    heights = ([3.4, 2.9] if controls else []) + [2.3] * strip_rows
    fig = plt.figure(figsize=(17, sum(heights) + 0.8), dpi=90)
    grid = fig.add_gridspec(max(len(heights), 1), 1, height_ratios=heights or [1], hspace=0.62,
                            top=1 - 1.0 / fig.get_figheight())
    r = 0
    if controls:
        top = grid[0].subgridspec(1, len(CONTROL_EXAMPLES), wspace=0.3)
        zoom = grid[1].subgridspec(1, len(CONTROL_EXAMPLES), wspace=0.3)
        for i, ex in enumerate(controls):
            joint, frame = _worst_key(ex)
            _path_panel(fig.add_subplot(top[0, i]), ex, joint)
            _zoom_panel(fig.add_subplot(zoom[0, i]), ex, joint, frame)
        r = 2
    probes = result.get("probes", {})
    for row in range(strip_rows):
        sub = grid[r + row].subgridspec(1, 4, wspace=0.08)
        for half, lab in enumerate(labels[2 * row:2 * row + 2]):
            gen_ax, real_ax = fig.add_subplot(sub[0, 2 * half]), fig.add_subplot(sub[0, 2 * half + 1])
            p = probes.get(lab, {})
            rate = p.get("generated_pass_rate")
            _strip(gen_ax, figure["generated"][lab], "tab:blue")
            gen_ax.set_title(f"{lab}: generated (probe {'–' if rate is None else f'{100 * rate:.0f} %'} of samples)"
                             f"\n\"{_short(p.get('prompts', [''])[0], 40)}\"", fontsize=9, loc="left")
            if lab in figure.get("real", {}):
                _strip(real_ax, figure["real"][lab], "0.35")
                real_ax.set_title(f"{lab}: a real clip\n", fontsize=9, loc="left")
            else:
                real_ax.set_axis_off()
                real_ax.set_title(f"{lab}: no real clip in the data", fontsize=9, loc="left")
    fig.suptitle(f"Quality report: {result.get('checkpoint')} (preset {result['config']['preset']})", fontsize=13,
                 y=1 - 0.25 / fig.get_figheight())
    fig.savefig(path, format="png", bbox_inches="tight")
    plt.close(fig)
    return Path(path)
