"""Write the gallery's "Walk to a chair and sit" preset (examples/walk_to_chair_sit.json).

    .venv/bin/python scripts/make_chair_preset.py [--out examples/walk_to_chair_sit.json]

The official demo keys the pelvis alone at a seat point (1.0, 0.58, 1.2) from frame 90. Our
training data holds no sitting at all, so from those keys the walking prior dropped a walking
body onto the seat in four frames and stood up again. The preset keys instead the whole sit a
sit contact makes (:func:`omni.scene_contacts.sit_on`) on the armchair of the room scene, whose
seat puts the pelvis at the demo's point: a descent with the feet planted, the knees, hips and
head, seated to the last frame (the prompt says "stays seated"), run with a sit's guidance
(``CONTACT_GUIDANCE["sit"]``, in the preset's ``overrides``). tests/test_scene.py checks that the
file is what this script writes.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SEAT_XZ = (1.0, 1.2)      # the official demo's seat point (x, z); its pelvis height follows from the seat
FIRST_SEATED = 90         # the official demo's first seated frame
LENGTH_SECONDS = 9.8
SEED = 10


def chair_preset() -> dict:
    from omni.motion.skeleton import FPS
    from omni.scene_contacts import contact_guidance, contact_keyframes
    from omni.scene_presets import load_scene_preset

    room = load_scene_preset("chair_sit")          # the same armchair, facing out of it as there
    length = int(round(LENGTH_SECONDS * FPS))
    sit = {"type": "sit", "at": list(SEAT_XZ), "frames": [FIRST_SEATED, length - 1],
           "facing_deg": room.contacts[0]["facing_deg"]}
    joints = contact_keyframes(room.scene(), [sit], length)
    return {
        "name": "walk_to_chair_sit",
        "title": "Walk to a chair and sit",
        "description": ("Official demo 2's seat point (the pelvis at 1.0, 0.58, 1.2 from frame 90), keyed as a whole "
                        "sit: a 1.2 s descent with the feet planted, then seated to the end (our data holds no "
                        "sitting, so the pelvis alone dropped a walking body onto the seat). Written by "
                        "scripts/make_chair_preset.py."),
        "category": "official demo",
        "prompt": "a person walks towards a chair, sits down and stays seated",
        "control": {"length": length, "joints": joints},
        "settings": {"length_seconds": LENGTH_SECONDS, "seed": SEED, "preset": "default", "num_samples": 1,
                     "overrides": contact_guidance(["sit"], "default")},
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "examples" / "walk_to_chair_sit.json")
    args = ap.parse_args()
    args.out.write_text(json.dumps(chair_preset(), indent=1) + "\n", encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
