"""Scene presets: a prompt in a scene, with contacts and constraints taken from its mesh.

One JSON per preset in ``examples/scenes/`` beside the scene GLBs it names::

    {"name": "scene_chair_sit", "title": "...", "description": "...",
     "scene": "room.glb",                                     # relative to the preset file
     "prompt": "a person walks towards a chair, sits down and stays seated",
     "contacts": [{"type": "sit", "at": [1.0, 1.2], "frames": [100, 195], "facing_deg": -140}],
     "control": {"joints": {...}, "constraints": [{"type": "no_penetration", ...}]},   # optional
     "settings": {"length_seconds": 9.8, "seed": 10, "preset": "fast",
                  "overrides": {"guidance_bone_weight": 30.0}}}        # optional generate() options

``contacts`` become keyframes on the mesh's own surfaces (:mod:`omni.scene_contacts`) and bring
the guidance their kinds need (``omni.scene_contacts.CONTACT_GUIDANCE``: a sit, a foot on a
tread), the same settings a contact made in the studio gets; ``overrides`` add to them and win.
The ``control`` adds keyframes and constraints (:mod:`omni.constraints`) as usual. ``generate``
runs it; ``scene_terms=False`` drops the scene constraints (``no_penetration``) and keeps the
rest, which is how ``benchmarks/scene_constraints.py`` measures what they do.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from omni.constraints import SCENE_TYPES, ConstraintSet
from omni.control import ControlSpec
from omni.motion.skeleton import FPS, MAX_FRAMES, MIN_FRAMES

__all__ = ["ScenePreset", "load_scene_preset", "load_scene_presets", "SCENES_DIR"]

SCENES_DIR = Path(__file__).resolve().parents[1] / "examples" / "scenes"
_KEYS = ("name", "title", "description", "scene", "prompt", "contacts", "control", "settings")
_SETTINGS = ("length_seconds", "seed", "preset", "overrides")


@dataclass(frozen=True)
class ScenePreset:
    name: str
    title: str
    description: str
    scene_path: Path
    prompt: str
    contacts: tuple[Mapping[str, Any], ...]
    control: Mapping[str, Any]
    length: int
    seed: int
    preset: str
    overrides: Mapping[str, Any] = None  # type: ignore[assignment]

    def scene(self) -> Any:
        from omni.scene import Scene

        return Scene.load(self.scene_path)

    def control_spec(self, scene: Any, scene_terms: bool = True) -> ControlSpec:
        """The control: contact keyframes on ``scene`` + the preset's own keyframes and
        constraints (without the scene ones when ``scene_terms`` is False)."""
        from omni.scene_contacts import contact_keyframes

        joints = {k: list(v) for k, v in dict(self.control.get("joints", {})).items()}
        for name, rows in contact_keyframes(scene, list(self.contacts), self.length).items():
            have = {int(r[0] if isinstance(r, list) else r.get("frame", -1)) for r in joints.get(name, [])}
            clash = [r[0] for r in rows if r[0] in have]
            if clash:
                raise ValueError(f"{self.name}.contacts: {name} frame {clash[0]} is also keyed in control.joints")
            joints[name] = joints.get(name, []) + rows
        constraints = [c for c in self.control.get("constraints", [])
                       if scene_terms or c.get("type") not in SCENE_TYPES]
        data: dict[str, Any] = {"length": self.length, "joints": joints}
        if constraints:
            data["constraints"] = constraints
        try:
            return ControlSpec.from_json(data)
        except ValueError as err:
            raise ValueError(f"{self.name}: {err}") from None

    def guidance_overrides(self, preset: str | None = None) -> dict[str, Any]:
        """``generate`` overrides of the preset run with the sampling ``preset`` (default its own):
        the guidance its contacts need (:func:`omni.scene_contacts.contact_guidance`), then its own
        ``overrides``."""
        from omni.scene_contacts import contact_guidance

        kinds = [c.get("type") for c in self.contacts]
        return {**contact_guidance(kinds, preset or self.preset), **(self.overrides or {})}

    def generate(self, pipe: Any, scene: Any = None, scene_terms: bool = True, **kwargs: Any) -> Any:
        """Run the preset on ``pipe`` (``kwargs`` go to ``generate``: preset, seed, steps... and win
        over the preset's own settings)."""
        scene = self.scene() if scene is None else scene
        kwargs.setdefault("seed", self.seed)
        kwargs.setdefault("preset", self.preset)
        for key, value in self.guidance_overrides(kwargs["preset"]).items():
            kwargs.setdefault(key, value)
        return pipe.generate(self.prompt, control=self.control_spec(scene, scene_terms),
                             constraints=ConstraintSet((), scene=scene), **kwargs)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "title": self.title, "description": self.description,
                "scene": self.scene_path.name, "prompt": self.prompt, "contacts": [dict(c) for c in self.contacts],
                "control": dict(self.control),
                "settings": {"length_seconds": self.length / FPS, "seed": self.seed, "preset": self.preset,
                             **({"overrides": dict(self.overrides)} if self.overrides else {})}}


def load_scene_preset(path: str | Path) -> ScenePreset:
    """Read and validate one preset file (its scene must exist beside it)."""
    p = Path(path)
    if not p.suffix:
        p = SCENES_DIR / f"{p.name}.json"
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError:
        raise ValueError(f"scene preset {p.name}: not found") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"scene preset {p.name}: malformed JSON at line {e.lineno}: {e.msg}") from None
    where = p.name
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a JSON object")
    unknown = [k for k in data if k not in _KEYS]
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {', '.join(unknown)}; expected {', '.join(_KEYS)}")
    for key in ("name", "title", "scene", "prompt"):
        if not isinstance(data.get(key), str) or not data[key]:
            raise ValueError(f"{where}.{key}: must be non-empty text")
    scene_path = (p.parent / data["scene"]).resolve()
    if scene_path.parent != p.parent.resolve() or not scene_path.is_file():
        raise ValueError(f"{where}.scene: {data['scene']!r} is not a scene file beside the preset")
    settings = data.get("settings", {})
    if not isinstance(settings, Mapping) or [k for k in settings if k not in _SETTINGS]:
        raise ValueError(f"{where}.settings: expected an object with {', '.join(_SETTINGS)}")
    seconds = settings.get("length_seconds", MAX_FRAMES / FPS)
    length = int(round(float(seconds) * FPS)) if isinstance(seconds, (int, float)) else -1
    if not MIN_FRAMES <= length <= MAX_FRAMES:
        raise ValueError(f"{where}.settings.length_seconds: must be {MIN_FRAMES / FPS}..{MAX_FRAMES / FPS} s")
    preset = settings.get("preset", "fast")
    if preset not in ("fast", "default", "paper"):
        raise ValueError(f"{where}.settings.preset: {preset!r} is not fast, default or paper")
    seed = settings.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"{where}.settings.seed: must be a non-negative integer")
    overrides = settings.get("overrides", {})
    if not isinstance(overrides, Mapping):
        raise ValueError(f"{where}.settings.overrides: expected an object of generate() options")
    contacts = data.get("contacts", [])
    control = data.get("control", {}) or {}
    if not isinstance(contacts, list) or not isinstance(control, Mapping):
        raise ValueError(f"{where}: contacts must be a list and control an object")
    return ScenePreset(name=data["name"], title=data["title"], description=str(data.get("description", "")),
                       scene_path=scene_path, prompt=data["prompt"], contacts=tuple(contacts), control=control,
                       length=length, seed=seed, preset=preset, overrides=dict(overrides))


def load_scene_presets(folder: str | Path = SCENES_DIR) -> list[ScenePreset]:
    """Every preset ``*.json`` of ``folder``, by file name."""
    return [load_scene_preset(p) for p in sorted(Path(folder).glob("*.json"))]
