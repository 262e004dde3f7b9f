"""The trajectory sketcher: a ``gr.HTML`` whose markup, style and script live in ``static/``.

Value contract: see ``static/template.html`` and ``ui/control_model.py`` (a JSON string).
The script fires a custom ``sketch`` event after each edit: ``sketcher.sketch(fn, ...)``.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import gradio as gr
import numpy as np

from omni.motion.representation import TARGET_OFFSETS
from omni.motion.skeleton import JOINT_NAMES, PARENTS

STATIC = Path(__file__).resolve().parents[1] / "static"


@lru_cache(maxsize=1)
def _assets() -> tuple[str, str, str]:
    return tuple((STATIC / n).read_text(encoding="utf-8") for n in ("template.html", "style.css", "sketcher.js"))


def diagram_positions() -> list[list[float]]:
    """Front-view (x, y) metres of each joint for the clickable body diagram, pelvis at y = 0.

    The rest pose (``TARGET_OFFSETS``) hangs the arms along the torso and puts the feet in
    front of the ankles; the arms are spread and the feet dropped so every joint is clickable.
    """
    rest = np.zeros((len(JOINT_NAMES), 3))
    for j in range(1, len(JOINT_NAMES)):
        rest[j] = rest[PARENTS[j]] + TARGET_OFFSETS[j]
    pos = rest[:, :2].copy()
    for j, name in enumerate(JOINT_NAMES):
        side = 1.0 if name.startswith("left_") else -1.0
        depth = {"shoulder": 1, "elbow": 2, "wrist": 3}.get(name.split("_")[-1], 0)
        if depth and name.split("_")[0] in ("left", "right"):
            pos[j, 0] += side * 0.09 * depth
            pos[j, 1] += 0.06 * depth
        if name.endswith("_foot"):
            pos[j] += [side * 0.06, -0.06]
    return np.round(pos, 4).tolist()


def build_sketcher(value: str) -> gr.HTML:
    """Create the sketcher component (call inside a Blocks context)."""
    template, css, js = _assets()
    return gr.HTML(value=value, html_template=template, css_template=css, js_on_load=js,
                   skeleton={"names": list(JOINT_NAMES), "parents": list(PARENTS),
                             "diagram": diagram_positions()},
                   elem_id="omni-sketcher", apply_default_css=False)
