"""Write the example scenes (``omni.scene_library``) and their presets into ``examples/scenes/``.

    .venv/bin/python scripts/build_scenes.py

The GLBs are static meshes (one node per part); the preset JSONs name them and place their
contacts on the meshes' own surfaces (the armrest point is computed from the chair's placement).
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from omni.scene_library import ARMREST_HEIGHT, CHAIR, EXAMPLE_SCENES  # noqa: E402
from omni.scene_presets import SCENES_DIR  # noqa: E402

def clear_all_but(*contact_joints: str) -> list[dict]:
    """Every joint 3 cm clear of the mesh, except the contact joints (keyed a little closer to
    their surface: 2 cm for a foot, 4 cm for a wrist), which only must not enter it."""
    from omni.motion.skeleton import JOINT_NAMES

    return [{"type": "no_penetration", "joints": [j for j in JOINT_NAMES if j not in contact_joints], "radius": 0.03},
            {"type": "no_penetration", "joints": list(contact_joints), "radius": 0.0}]


LEGS = ["left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_foot", "right_foot"]
UPPER = ["pelvis", "spine1", "spine2", "spine3", "neck", "head", "left_collar", "right_collar", "left_shoulder",
         "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist"]
# Sitting: the legs pass the seat's plane on the way down, so they are kept out of the chair on the
# late steps only (pushed out from the start, a knee ends up under the seat and holds the pelvis up).
SEATED_CLEAR = [{"type": "no_penetration", "joints": LEGS, "radius": 0.03, "when": "late"},
                {"type": "no_penetration", "joints": UPPER, "radius": 0.03}]


def armrest_point() -> list[float]:
    """World (x, z) of the middle of the chair's armrest on its local +x side."""
    a = math.radians(CHAIR["yaw_deg"])
    lx, lz = 0.255, -0.015
    return [round(CHAIR["x"] + math.cos(a) * lx + math.sin(a) * lz, 4),
            round(CHAIR["z"] - math.sin(a) * lx + math.cos(a) * lz, 4)]


PRESETS = {
    "chair_sit": {
        "name": "scene_chair_sit", "title": "Walk to the chair and sit (room)",
        "description": ("The official 'walk to a chair and sit' demo in a real room: the person stops in front of the "
                        "armchair, turns out of it and lowers themselves onto the seat over 1.2 s (its height read from "
                        "the mesh), feet planted, then stays seated; no joint enters the furniture."),
        "scene": "room.glb", "prompt": "a person walks towards a chair, sits down and stays seated",
        # held every frame; the guidance a sit needs comes with the contact (omni.scene_contacts.CONTACT_GUIDANCE)
        "contacts": [{"type": "sit", "at": [CHAIR["x"], CHAIR["z"]], "frames": [110, 195], "every": 1,
                      "facing_deg": round(CHAIR["yaw_deg"], 2)}],
        "control": {"constraints": SEATED_CLEAR},
        "settings": {"length_seconds": 9.8, "seed": 10, "preset": "fast"}},
    "armrest": {
        "name": "scene_armrest", "title": "Hand on an armrest (room)",
        "description": ("The official 'hand on an armrest' demo on a real chair: the right wrist rests on the armrest's "
                        f"top ({ARMREST_HEIGHT:g} m, read from the mesh) while the body stays out of the chair."),
        "scene": "room.glb", "prompt": "a person puts their hands on the armrest",
        "contacts": [{"type": "touch", "at": armrest_point(), "frames": [90, 160], "every": 5, "joint": "right_wrist"}],
        "control": {"constraints": clear_all_but("right_wrist")},
        "settings": {"length_seconds": 9.8, "seed": 10, "preset": "fast"}},
    "low_ceiling": {
        "name": "scene_low_ceiling", "title": "Head under a low ceiling (doorway)",
        "description": ("The official 'head under a low ceiling' demo through a real low passage (ceiling 1.45 m): the "
                        "pelvis walks through its middle and the head, shoulders and arms keep clear of the stone."),
        "scene": "low_doorway.glb", "prompt": "a person slowly and cautiously walks forward",
        "contacts": [],
        "control": {"joints": {"pelvis": [{"frame": 40, "x": 0.0, "z": 1.0}, {"frame": 110, "x": 0.0, "z": 2.5},
                                          {"frame": 180, "x": 0.0, "z": 3.8}]},
                    "constraints": [{"type": "no_penetration", "joint": "head", "radius": 0.1},
                                    {"type": "no_penetration", "joints": ["neck", "left_shoulder", "right_shoulder",
                                                                          "left_collar", "right_collar", "spine3"],
                                     "radius": 0.06},
                                    {"type": "no_penetration", "joints": "all", "radius": 0.03}]},
        # the head pushed under the lintel is met by stretching unkeyed bones unless they are weighted
        "settings": {"length_seconds": 9.8, "seed": 10, "preset": "fast", "overrides": {"guidance_bone_weight": 30.0}}},
    "stairs_up": {
        "name": "scene_stairs_up", "title": "Walk up the stairs (stairs)",
        "description": "Feet on the treads of four 15 cm steps (heights read from the mesh), body clear of the stone.",
        "scene": "stairs.glb", "prompt": "a person walks up the stairs",
        "contacts": [{"type": "stand", "at": [0.1, 1.35], "frames": [60, 64], "joint": "left_foot"},
                     {"type": "stand", "at": [-0.1, 1.65], "frames": [78, 82], "joint": "right_foot"},
                     {"type": "stand", "at": [0.1, 1.95], "frames": [96, 100], "joint": "left_foot"},
                     {"type": "stand", "at": [-0.1, 2.25], "frames": [114, 118], "joint": "right_foot"}],
        "control": {"constraints": clear_all_but("left_foot", "right_foot")},
        "settings": {"length_seconds": 8.0, "seed": 10, "preset": "fast"}},
}


def main() -> int:
    SCENES_DIR.mkdir(parents=True, exist_ok=True)
    for name, build in EXAMPLE_SCENES.items():
        path = build().write_glb(SCENES_DIR / f"{name}.glb")
        print(f"wrote {path.relative_to(ROOT)} ({path.stat().st_size:,} bytes)")
    for name, preset in PRESETS.items():
        path = SCENES_DIR / f"{name}.json"
        path.write_text(json.dumps(preset, indent=1) + "\n")
        print(f"wrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
