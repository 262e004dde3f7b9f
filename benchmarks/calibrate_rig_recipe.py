"""Measure the body proportions our hand-tuned joint maps give, for the generic placement recipe.

    .venv/bin/python benchmarks/calibrate_rig_recipe.py [--mocap ../shared/mocap] [--per-rig 20]

The Bandai and CMU/DAZ maps (``omni.io.bvh_maps``) place the 22 SMPL joints on our two
training rigs by hand. ``omni.io.rig_recipe`` places them on any other rig from its body parts
with the proportions measured here (means over takes of both rigs, then over the two rigs):
pelvis height above the hip joints in thigh lengths, spine1..3 as fractions of the
pelvis->neck arc, head distance beyond the neck in pelvis->neck arcs, the collar's distance
from the spine axis as a share of the shoulder's, and the neck's height above the shoulders
in shoulder widths. Prints JSON (and writes it to ``--out``, default docs/results/rig_recipe.json).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from omni.io.bvh_maps import BANDAI_MAP, DAZ_MAP, blend_matrix  # noqa: E402
from omni.io.bvh_reader import read_bvh  # noqa: E402
from omni.motion.skeleton import JOINT_INDEX as J  # noqa: E402


def proportions(joints: np.ndarray) -> dict[str, float]:
    """The recipe's proportions on mapped joints (F, 22, 3), any units."""
    def d(a: str, b: str) -> float:
        return float(np.linalg.norm(joints[:, J[a]] - joints[:, J[b]], axis=-1).mean())

    hip_mid = 0.5 * (joints[:, J["left_hip"]] + joints[:, J["right_hip"]])
    shoulder_mid = 0.5 * (joints[:, J["left_shoulder"]] + joints[:, J["right_shoulder"]])
    up = shoulder_mid - hip_mid
    up /= np.linalg.norm(up, axis=-1, keepdims=True)
    thigh = 0.5 * (d("left_hip", "left_knee") + d("right_hip", "right_knee"))
    segs = [d("pelvis", "spine1"), d("spine1", "spine2"), d("spine2", "spine3"), d("spine3", "neck")]
    arc = float(sum(segs))
    pelvis, neck = joints[:, J["pelvis"]], joints[:, J["neck"]]
    axis = (neck - pelvis) / np.linalg.norm(neck - pelvis, axis=-1, keepdims=True)

    def lateral(name: str) -> float:
        v = joints[:, J[name]] - pelvis
        return float(np.linalg.norm(v - (v * axis).sum(-1, keepdims=True) * axis, axis=-1).mean())

    cum = np.cumsum(segs) / arc
    return {
        "pelvis_above_hips_in_thighs": float(((pelvis - hip_mid) * up).sum(-1).mean() / thigh),
        "spine1_fraction": float(cum[0]), "spine2_fraction": float(cum[1]), "spine3_fraction": float(cum[2]),
        "head_beyond_neck_in_spine_arcs": d("neck", "head") / arc,
        "collar_lateral_share": 0.5 * (lateral("left_collar") / lateral("left_shoulder")
                                       + lateral("right_collar") / lateral("right_shoulder")),
        "neck_above_shoulders_in_widths": float(((neck - shoulder_mid) * up).sum(-1).mean()
                                                / d("left_shoulder", "right_shoulder")),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", default=str(Path(__file__).resolve().parents[2] / "shared" / "mocap"))
    ap.add_argument("--per-rig", type=int, default=20, help="takes per rig, spread over the sorted list")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "results" / "rig_recipe.json"))
    args = ap.parse_args(argv)
    root = Path(args.mocap)
    rigs = {"bandai": (sorted((root / "bandai").rglob("*.bvh.gz")), BANDAI_MAP),
            "daz": (sorted((root / "cmu" / "bvh").glob("*.bvh.gz")), DAZ_MAP)}
    per_rig = {}
    for name, (files, mapping) in rigs.items():
        picked = [files[i] for i in np.linspace(0, len(files) - 1, min(args.per_rig, len(files))).round().astype(int)]
        rows = []
        for f in picked:
            bvh = read_bvh(f)
            rows.append(proportions(np.einsum("ij,fjc->fic", blend_matrix(bvh, mapping, str(f)), bvh.forward_kinematics())))
        per_rig[name] = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]} | {"takes": len(rows)}
    keys = [k for k in per_rig["bandai"] if k != "takes"]
    result = {"per_rig": per_rig, "recipe": {k: round(float(np.mean([per_rig[r][k] for r in per_rig])), 3) for k in keys}}
    text = json.dumps(result, indent=2)
    print(text)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
