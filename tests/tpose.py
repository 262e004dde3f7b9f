"""The exported rigs' rest (bind) pose must be a T-pose facing +z: one check shared by the BVH, GLB
and Blender tests. Written out bone by bone (not from ``skeleton.TPOSE_DIRECTIONS``) so it tests
the constant too."""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

# (parent joint, child joint, expected unit direction) in our frame: y up, the person's left +x.
TPOSE_BONES: tuple[tuple[str, str, tuple[float, float, float]], ...] = (
    *((a, b, (0.0, 1.0, 0.0)) for a, b in (("pelvis", "spine1"), ("spine1", "spine2"), ("spine2", "spine3"),
                                            ("spine3", "neck"), ("neck", "head"))),
    *((f"{s}_{a}", f"{s}_{b}", (0.0, -1.0, 0.0)) for s in ("left", "right")
      for a, b in (("hip", "knee"), ("knee", "ankle"))),
    *((f"{s}_ankle", f"{s}_foot", (0.0, 0.0, 1.0)) for s in ("left", "right")),
    *((f"{s}_{a}", f"{s}_{b}", (x, 0.0, 0.0)) for s, x in (("left", 1.0), ("right", -1.0))
      for a, b in (("collar", "shoulder"), ("shoulder", "elbow"), ("elbow", "wrist"))),
)


def tpose_deviations(rest: Mapping[str, np.ndarray]) -> dict[str, float]:
    """Degrees between each bone of ``rest`` (joint name -> rest position (3,), metres, our frame)
    and its T-pose direction, plus ``facing``: the angle of the hip line (right -> left hip) from
    +x seen from above (a rig facing +z has its hips across x)."""
    out = {}
    for a, b, want in TPOSE_BONES:
        bone = np.asarray(rest[b], float) - np.asarray(rest[a], float)
        cos = bone @ np.array(want) / np.linalg.norm(bone)
        out[f"{a}->{b}"] = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    across = np.asarray(rest["left_hip"], float) - np.asarray(rest["right_hip"], float)
    out["facing"] = float(np.degrees(np.arctan2(abs(across[2]), across[0])))
    return out


def assert_tpose(rest: Mapping[str, np.ndarray], tol_deg: float = 2.0, what: str = "rest pose") -> None:
    bad = {k: round(v, 1) for k, v in tpose_deviations(rest).items() if v > tol_deg}
    assert not bad, f"{what} is not a T-pose facing +z (degrees off): {bad}"
