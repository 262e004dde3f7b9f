"""Gallery preset files (``examples/*.json``): a prompt, a control and the settings it was made with.

    {"name": "pelvis_circle", "title": "Pelvis circle", "description": "...", "category": "official demo",
     "prompt": "a person ...",
     "control": <control JSON, see omni.control> | null,
     "settings": {"length_seconds": 9.8, "seed": 10, "preset": "default", "num_samples": 1,
                  "overrides": {"guidance_bone_weight": 30.0}}}     # optional generate() options

The studio's gallery (``ui.presets``) shows these files; the CLI takes one wherever it takes a
control file (``--control`` tells them apart by content, ``--preset-file`` insists on a preset).
The preset's length is its own (``settings.length_seconds``), so a control without a ``length``
is checked against it; a control whose ``length`` disagrees with the settings is an error.
``overrides`` are the guidance a control needs beyond its sampling preset's (a sit's keys: the
``omni.scene_contacts.CONTACT_GUIDANCE`` a sit contact gets), applied wherever the preset runs;
command-line flags and the studio's Advanced fields win over them.
Every error names the file and the field, e.g.
``pelvis_circle.json: settings.seed: must be a non-negative integer, got -1``.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from omni.control import ControlSpec
from omni.motion.skeleton import FPS, MAX_FRAMES, MIN_FRAMES

__all__ = ["PresetFile", "PRESET_KEYS", "SETTINGS_KEYS", "is_preset_file", "parse_overrides", "parse_preset_file",
           "load_preset_file", "load_control_or_preset"]

PRESET_KEYS = ("name", "title", "description", "category", "prompt", "control", "settings")
SETTINGS_KEYS = ("length_seconds", "seed", "preset", "num_samples", "overrides")
MAX_PRESET_BYTES = 1 << 20     # the largest gallery file is ~10 kB; a megabyte is no preset


@dataclass(frozen=True)
class PresetFile:
    """A validated preset file. ``length`` in frames (20 fps); ``control`` None = text only."""
    name: str
    title: str
    prompt: str
    control: ControlSpec | None
    length: int
    seed: int
    preset: str
    num_samples: int
    description: str = ""
    category: str = ""
    overrides: Mapping[str, float | int] = field(default_factory=dict)   # generate() options

    @property
    def length_seconds(self) -> float:
        return self.length / FPS

    def overrides_for(self, preset: str) -> dict[str, float | int]:
        """The ``overrides`` to run with the sampling ``preset``: all of them, or none when that
        preset has no field for one (``paper``: the official rule stays the official method)."""
        from omni.sampling import SAMPLING_PRESETS

        try:
            SAMPLING_PRESETS[preset].with_overrides(**self.overrides)
        except (KeyError, ValueError):
            return {}
        return dict(self.overrides)


def is_preset_file(data: Any) -> bool:
    """A preset, not a control: a JSON object with ``prompt`` and ``settings`` (a control has
    neither: its top-level fields are ``length, joints, text, meta, constraints``)."""
    return isinstance(data, Mapping) and "prompt" in data and "settings" in data


def _read(path: Path, what: str) -> Any:
    if not path.is_file():
        raise ValueError(f"{what}: file {path} not found")
    if path.stat().st_size > MAX_PRESET_BYTES:
        raise ValueError(f"{path.name}: {path.stat().st_size} bytes is too large for a control or preset file")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ValueError(f"{path.name}: not UTF-8 text") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{path.name}: malformed JSON at line {err.lineno} column {err.colno}: {err.msg}") from None
    except RecursionError:
        raise ValueError(f"{path.name}: JSON is nested too deeply") from None


def _integer(value: Any, where: str, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        bound = f"an integer in {lo}..{hi}" if hi is not None else f"an integer ≥ {lo}"
        raise ValueError(f"{where}: must be {bound}, got {value!r}")
    return value


def parse_overrides(overrides: Any, preset: str, where: str = "overrides") -> dict[str, float | int]:
    """A preset's ``settings.overrides``: ``{generate() guidance or sampling option: number}``,
    each one accepted by the sampling ``preset`` (one it has no field for does nothing and is an
    error). ValueError naming the option."""
    from omni.sampling import SAMPLING_PRESETS

    if not isinstance(overrides, Mapping):
        raise ValueError(f"{where}: expected an object of generate() options, got {type(overrides).__name__}")
    out: dict[str, float | int] = {}
    for key, value in overrides.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{where}.{key}: must be a number, got {value!r}")
        try:
            SAMPLING_PRESETS[preset].with_overrides(**{key: value})
        except (ValueError, TypeError) as err:
            raise ValueError(f"{where}.{key}: {err}") from None
        out[str(key)] = value
    return out


def parse_preset_file(data: Any, where: str = "preset") -> PresetFile:
    """Validate a preset object (``where`` names it in errors, e.g. the file name)."""
    from omni.pipeline import MAX_SAMPLES, PRESETS

    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
    unknown = [k for k in data if k not in PRESET_KEYS]
    if unknown:
        raise ValueError(f"{where}: {unknown[0]}: unknown field; expected one of {', '.join(PRESET_KEYS)}")
    for key in ("name", "title", "prompt", "settings"):
        if key not in data:
            raise ValueError(f"{where}: {key}: is missing")
    for key in ("name", "title", "prompt", "description", "category"):
        if key in data and not isinstance(data[key], str):
            raise ValueError(f"{where}: {key}: must be a string, got {type(data[key]).__name__}")
    settings = data["settings"]
    if not isinstance(settings, Mapping):
        raise ValueError(f"{where}: settings: expected an object, got {type(settings).__name__}")
    unknown = [k for k in settings if k not in SETTINGS_KEYS]
    if unknown:
        raise ValueError(f"{where}: settings.{unknown[0]}: unknown field; expected one of {', '.join(SETTINGS_KEYS)}")
    seconds = settings.get("length_seconds")
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds) \
            or not MIN_FRAMES <= round(seconds * FPS) <= MAX_FRAMES:
        raise ValueError(f"{where}: settings.length_seconds: must be a number of seconds in "
                         f"{MIN_FRAMES / FPS:g}..{MAX_FRAMES / FPS:g}, got {seconds!r}")
    length = int(round(seconds * FPS))
    seed = _integer(settings.get("seed", 0), f"{where}: settings.seed", 0)
    num = _integer(settings.get("num_samples", 1), f"{where}: settings.num_samples", 1, MAX_SAMPLES)
    preset = settings.get("preset", "default")
    if preset not in PRESETS:
        raise ValueError(f"{where}: settings.preset: must be one of {', '.join(PRESETS)}, got {preset!r}")
    overrides = parse_overrides(settings.get("overrides", {}), preset, f"{where}: settings.overrides")
    control = None
    if data.get("control") is not None:
        try:
            control = ControlSpec.from_json(dict(data["control"]) if isinstance(data["control"], Mapping)
                                            else data["control"])
            control.resolve_length(length)
        except ValueError as err:
            raise ValueError(f"{where}: control: {err}") from None
    return PresetFile(name=data["name"], title=data["title"], prompt=data["prompt"], control=control,
                      length=length, seed=seed, preset=preset, num_samples=num,
                      description=data.get("description", ""), category=data.get("category", ""),
                      overrides=overrides)


def load_preset_file(path: str | Path) -> PresetFile:
    """Read and validate a preset file; ``ValueError`` naming the file and field."""
    path = Path(path)
    data = _read(path, "preset file")
    if not is_preset_file(data):
        raise ValueError(f"{path.name}: not a preset file (a preset has 'prompt' and 'settings'; "
                         "a control file goes to --control)")
    return parse_preset_file(data, path.name)


def load_control_or_preset(path: str | Path) -> tuple[ControlSpec | None, PresetFile | None]:
    """A control file or a preset file, told apart by content: ``(control, None)`` or
    ``(preset.control, preset)``."""
    path = Path(path)
    data = _read(path, "control")
    if is_preset_file(data):
        preset = parse_preset_file(data, path.name)
        return preset.control, preset
    try:
        return ControlSpec.from_json(data), None
    except ValueError as err:
        raise ValueError(f"{path.name}: {err}") from None
