"""Preset gallery: one JSON per preset in ``examples/`` (prompt + control + settings).

Preset file::

    {"name": "pelvis_circle", "title": "Pelvis circle", "description": "...",
     "category": "official demo" | "mocap styles", "prompt": "...",
     "control": <control JSON, see omni.control> | null,
     "settings": {"length_seconds": 9.8, "seed": 10, "preset": "default", "num_samples": 1,
                  "overrides": {"guidance_bone_weight": 30.0}}}   # optional: Advanced fields it sets

``overrides`` (:func:`omni.preset_file.parse_overrides`) must each be one of the studio's Advanced
fields (``ui.knobs.KNOBS``), which loading the preset fills in, so what it runs with is on screen.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omni.preset_file import parse_overrides
from ui.control_model import parse_control_text, seconds_to_frames
from ui.knobs import KNOBS
from ui.runner import MAX_VARIATIONS, PRESETS

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples"
CATEGORIES = ("official demo", "mocap styles")


@dataclass(frozen=True)
class Preset:
    name: str
    title: str
    description: str
    category: str
    prompt: str
    control: dict[str, Any] | None
    length_seconds: float
    seed: int
    preset: str
    num_samples: int
    knobs: dict[str, str]   # Advanced field name -> its value as typed in the studio (UI units)


def parse_preset(obj: Any, where: str = "preset") -> Preset:
    """Validate one preset dict; ValueError naming the file and field."""
    if not isinstance(obj, dict):
        raise ValueError(f"{where}: expected a JSON object")
    for key in ("name", "title", "prompt", "settings"):
        if key not in obj:
            raise ValueError(f"{where}.{key}: is missing")
    s = obj["settings"]
    if not isinstance(s, dict):
        raise ValueError(f"{where}.settings: expected an object")
    try:
        length = seconds_to_frames(s.get("length_seconds"), f"{where}.settings.length_seconds")
        control = parse_control_text(json.dumps(obj["control"]) if obj.get("control") else None, length)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
    preset = s.get("preset", "default")
    if preset not in PRESETS:
        raise ValueError(f"{where}.settings.preset: {preset!r} is not one of {', '.join(PRESETS)}")
    n = s.get("num_samples", 1)
    if not isinstance(n, int) or not 1 <= n <= MAX_VARIATIONS:
        raise ValueError(f"{where}.settings.num_samples: must be 1–{MAX_VARIATIONS}")
    seed = s.get("seed", 0)
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"{where}.settings.seed: must be a non-negative integer")
    knobs = {}
    for key, value in parse_overrides(s.get("overrides", {}), preset, f"{where}.settings.overrides").items():
        knob = next((k for k in KNOBS if k.override == key and k.applies_to(preset)), None)
        if knob is None:
            raise ValueError(f"{where}.settings.overrides.{key}: not one of the studio's Advanced fields")
        knobs[knob.name] = f"{value / knob.scale:g}"
    category = obj.get("category", "mocap styles")
    if category not in CATEGORIES:
        raise ValueError(f"{where}.category: {category!r} is not one of {', '.join(CATEGORIES)}")
    return Preset(name=str(obj["name"]), title=str(obj["title"]), description=str(obj.get("description", "")),
                  category=category, prompt=str(obj["prompt"]), control=control,
                  length_seconds=length / 20, seed=seed, preset=preset, num_samples=n,
                  knobs=knobs)


def load_presets(folder: Path = EXAMPLES_DIR) -> list[Preset]:
    """Every ``*.json`` in ``folder``, sorted by category then file name."""
    out = []
    for path in sorted(folder.glob("*.json")):
        try:
            obj = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise ValueError(f"{path.name}: malformed JSON at line {e.lineno}: {e.msg}") from None
        out.append(parse_preset(obj, path.name))
    return sorted(out, key=lambda p: (CATEGORIES.index(p.category), p.name))
