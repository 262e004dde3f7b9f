"""Joint maps: where each of the 22 SMPL joints sits on a source skeleton, and the hand-tuned ones.

A *joint map* says where each of the 22 SMPL joints (``skeleton.JOINT_NAMES``) sits on the
source skeleton. Each entry is one of

* ``"SourceJoint"`` -- the world position of that source joint (End Sites are joints named
  ``<parent>_End``, e.g. ``"lFoot_End"``);
* ``{"lerp": ["A", "B"], "t": 0.3}`` -- ``A + t * (B - A)``; ``t`` outside [0, 1] extrapolates
  (``{"lerp": ["Neck", "Head"], "t": 2}`` is one neck->head bone length beyond the head joint);
* ``{"weights": {"A": 0.5, "B": 0.5}}`` -- an affine combination (weights must sum to 1).

As JSON (a file passed as ``joint_map="my_map.json"``)::

    {"pelvis": {"lerp": ["Hips", "Spine"], "t": 0.3}, "left_hip": "UpperLeg_L", ...,
     "head": {"lerp": ["Neck", "Head"], "t": 2.0}, "left_foot": "Toes_L", ...}

Every import reports the map it used in this format (``ImportReport.mapping``), so a user can
copy it, fix one entry and pass it back as ``joint_map=``.

The hand-tuned maps here (Bandai Namco and CMU/DAZ naming, the two rigs our model is trained
on; SMPL / AMASS and SMPL-X, whose joints *are* the 22) place the joints like SMPL's: pelvis
~7 cm above the hip joints, spine1..spine3 along the source spine up to the chest, the neck at
the base of the neck, the head one neck->head length above the source head joint (the head's
centre), the feet at the toe/ball. Blends stay inside one source bone, so a rigid source bone
gives a rigid SMPL bone (and ``write_bvh`` needs no position channels). Other conventions are
placed by :mod:`omni.io.rig_recipe` from named body parts (:mod:`omni.io.rig_names`) or the
hierarchy itself (:mod:`omni.io.rig_topology`).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from omni.io.bvh_reader import Bvh
from omni.motion import skeleton as sk

JointSpec = Any  # str | {"lerp": [a, b], "t": float} | {"weights": {name: float}}

BANDAI_MAP: dict[str, JointSpec] = {
    "pelvis": {"lerp": ["Hips", "Spine"], "t": 0.3},
    "left_hip": "UpperLeg_L", "right_hip": "UpperLeg_R",
    "spine1": "Spine",
    "left_knee": "LowerLeg_L", "right_knee": "LowerLeg_R",
    "spine2": {"lerp": ["Spine", "Chest"], "t": 0.7},
    "left_ankle": "Foot_L", "right_ankle": "Foot_R",
    "spine3": "Chest",
    "left_foot": "Toes_L", "right_foot": "Toes_R",
    "neck": "Neck",
    "left_collar": "Shoulder_L", "right_collar": "Shoulder_R",
    "head": {"lerp": ["Neck", "Head"], "t": 2.0},
    "left_shoulder": "UpperArm_L", "right_shoulder": "UpperArm_R",
    "left_elbow": "LowerArm_L", "right_elbow": "LowerArm_R",
    "left_wrist": "Hand_L", "right_wrist": "Hand_R",
}

DAZ_MAP: dict[str, JointSpec] = {
    "pelvis": {"lerp": ["hip", "abdomen"], "t": 0.5},
    "left_hip": "lThigh", "right_hip": "rThigh",
    "spine1": "abdomen",
    "left_knee": "lShin", "right_knee": "rShin",
    "spine2": {"lerp": ["abdomen", "chest"], "t": 0.7},
    "left_ankle": "lFoot", "right_ankle": "rFoot",
    "spine3": "chest",
    "left_foot": "lFoot_End", "right_foot": "rFoot_End",  # CMU/DAZ has no toe joint
    "neck": "neck",
    "left_collar": "lCollar", "right_collar": "rCollar",
    "head": {"lerp": ["neck", "head"], "t": 2.0},
    "left_shoulder": "lShldr", "right_shoulder": "rShldr",
    "left_elbow": "lForeArm", "right_elbow": "rForeArm",
    "left_wrist": "lHand", "right_wrist": "rHand",
}
CMU_MAP = DAZ_MAP  # our CMU takes use the DAZ naming (the name the map had first)

# SMPL as exported from AMASS / the SMPL add-ons (``Pelvis, L_Hip, ...``, ``m_avg_*`` once the
# prefix is stripped): the 22 joints are SMPL's own, so the map is the identity.
SMPL_NAMES: tuple[str, ...] = (
    "Pelvis", "L_Hip", "R_Hip", "Spine1", "L_Knee", "R_Knee", "Spine2", "L_Ankle", "R_Ankle",
    "Spine3", "L_Foot", "R_Foot", "Neck", "L_Collar", "R_Collar", "Head", "L_Shoulder",
    "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist",
)
SMPL_MAP: dict[str, JointSpec] = dict(zip(sk.JOINT_NAMES, SMPL_NAMES))
# SMPL-X names (and our own BVH export, omni.io.bvh_writer): the identity with our names.
SMPLX_MAP: dict[str, JointSpec] = {n: n for n in sk.JOINT_NAMES}

HOW_TO = (
    "Pass joint_map= a dict (or the path of a JSON file) mapping each of the 22 SMPL joints "
    f"({', '.join(sk.JOINT_NAMES)}) to a source joint name, or to {{\"lerp\": [\"A\", \"B\"], \"t\": 0.5}} "
    "or {\"weights\": {\"A\": 0.5, \"B\": 0.5}}; see omni.io.bvh_maps for the format."
)


def source_names(spec: JointSpec) -> list[str]:
    """The source joints one map entry reads (empty for a malformed entry)."""
    if isinstance(spec, str):
        return [spec]
    if isinstance(spec, Mapping) and "lerp" in spec and isinstance(spec["lerp"], (list, tuple)):
        return [s for s in spec["lerp"] if isinstance(s, str)]
    if isinstance(spec, Mapping) and isinstance(spec.get("weights"), Mapping):
        return [s for s in spec["weights"] if isinstance(s, str)]
    return []


def rename_sources(spec: JointSpec, rename: Mapping[str, str]) -> JointSpec:
    """The same entry with its source joint names replaced through ``rename`` (others kept)."""
    if isinstance(spec, str):
        return rename.get(spec, spec)
    if isinstance(spec, Mapping) and "lerp" in spec:
        return {"lerp": [rename.get(s, s) for s in spec["lerp"]], "t": spec.get("t", 0.5)}
    if isinstance(spec, Mapping) and "weights" in spec:
        return {"weights": {rename.get(s, s): w for s, w in spec["weights"].items()}}
    return spec


def spec_weights(smpl_name: str, spec: JointSpec, where: str) -> dict[str, float]:
    """Validate one map entry and turn it into {source joint: weight} (weights sum to 1)."""
    if isinstance(spec, str):
        return {spec: 1.0}
    if isinstance(spec, Mapping) and "lerp" in spec:
        pair, t = spec.get("lerp"), spec.get("t", 0.5)
        if (not isinstance(pair, (list, tuple)) or len(pair) != 2
                or not all(isinstance(p, str) for p in pair)):
            raise ValueError(f"{where}: joint_map[{smpl_name!r}]['lerp'] must be two source joint names")
        if not isinstance(t, (int, float)) or isinstance(t, bool) or not np.isfinite(t):
            raise ValueError(f"{where}: joint_map[{smpl_name!r}]['t'] must be a finite number, got {t!r}")
        a, b = pair
        weights = {a: 1.0 - float(t)}
        weights[b] = weights.get(b, 0.0) + float(t)
        return weights
    if isinstance(spec, Mapping) and "weights" in spec:
        w = spec["weights"]
        if not isinstance(w, Mapping) or not w or not all(
                isinstance(k, str) and isinstance(v, (int, float)) and np.isfinite(v) for k, v in w.items()):
            raise ValueError(f"{where}: joint_map[{smpl_name!r}]['weights'] must map source joint names to numbers")
        if abs(sum(w.values()) - 1.0) > 1e-6:
            raise ValueError(f"{where}: joint_map[{smpl_name!r}]['weights'] must sum to 1, got {sum(w.values())}")
        return {k: float(v) for k, v in w.items()}
    raise ValueError(
        f"{where}: joint_map[{smpl_name!r}] must be a source joint name, "
        f"{{'lerp': [a, b], 't': 0.5}} or {{'weights': {{a: 0.5, b: 0.5}}}}, got {spec!r}"
    )


def load_map(joint_map: Mapping[str, JointSpec] | str | os.PathLike) -> dict[str, JointSpec]:
    """A joint map given as a dict or as the path of a JSON file (ValueError naming the file)."""
    if isinstance(joint_map, (str, os.PathLike)):
        p = Path(joint_map)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ValueError(f"{p}: cannot read joint_map JSON file ({exc})") from exc
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p}: joint_map is not valid JSON (line {exc.lineno}: {exc.msg})") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{p}: joint_map JSON must be an object of the 22 SMPL joint names")
        return data
    if isinstance(joint_map, Mapping):
        return dict(joint_map)
    raise ValueError(f"joint_map must be a dict, a JSON file path or a convention name, got {type(joint_map).__name__}")


def blend_matrix(bvh: Bvh, mapping: Mapping[str, JointSpec], where: str) -> np.ndarray:
    """(22, J) float64: row i is SMPL joint i as an affine combination of the BVH's J joints.

    Raises ``ValueError`` listing unknown SMPL names, unmapped SMPL joints and source joints
    the file does not have (with the file's joint names and how to write a map).
    """
    unknown = [k for k in mapping if k not in sk.JOINT_INDEX]
    if unknown:
        raise ValueError(f"{where}: joint_map has unknown SMPL joints {unknown}; expected {', '.join(sk.JOINT_NAMES)}")
    unmapped = [n for n in sk.JOINT_NAMES if n not in mapping]
    bad_sources = sorted({s for n in sk.JOINT_NAMES if n in mapping
                          for s in spec_weights(n, mapping[n], where) if s not in bvh.joint_names})
    if unmapped or bad_sources:
        parts = []
        if unmapped:
            parts.append(f"unmapped SMPL joints: {', '.join(unmapped)}")
        if bad_sources:
            parts.append(f"source joints not in the file: {', '.join(bad_sources)}")
        raise ValueError(
            f"{where}: cannot map this skeleton ({'; '.join(parts)}). Source joints: "
            f"{', '.join(bvh.joint_names)}. {HOW_TO}"
        )
    weights = np.zeros((sk.NUM_JOINTS, bvh.num_joints))
    for i, name in enumerate(sk.JOINT_NAMES):
        for src, w in spec_weights(name, mapping[name], where).items():
            weights[i, bvh.joint_names.index(src)] += w
    return weights
