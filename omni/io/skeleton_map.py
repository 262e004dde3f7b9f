"""Choose the joint map of a BVH: a given one, a naming convention, or the topology fallback.

Order (``resolve_joint_map``): ``joint_map=`` when given (a dict, a JSON file, or the name of
a built-in convention / ``"topology"``); else the best naming convention whose required names
are all in the file (:mod:`omni.io.rig_names`: hand-tuned maps for our training rigs and
SMPL, the placement recipe of :mod:`omni.io.rig_recipe` for the others); else the topology
fallback (:mod:`omni.io.rig_topology`). The choice comes back with its reason and the map
itself, in the ``joint_map=`` format, so a user can check it and override it.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from omni.io.bvh_maps import HOW_TO, JointSpec, blend_matrix, load_map
from omni.io.bvh_reader import Bvh
from omni.io.rig_names import CONVENTION_NAMES, NameMatch, convention, describe, match_conventions
from omni.io.rig_recipe import Landmarks, calibration_frames, named_axis, place_joints
from omni.io.rig_topology import find_landmarks

TOPOLOGY = "topology"


@dataclass(frozen=True)
class MapChoice:
    """The joint map used for one file and why.

    ``weights`` (22, J): SMPL joint i = weights[i] @ source joint positions.
    """
    name: str                       # convention name, "topology" or "custom"
    title: str
    reason: str
    mapping: dict[str, JointSpec]
    weights: np.ndarray
    details: dict[str, Any] = field(default_factory=dict)


def _recipe_landmarks(bvh: Bvh, match: NameMatch, positions: np.ndarray) -> Landmarks:
    p = match.parts

    def pair(part: str) -> tuple[int | None, int | None]:
        return (p[part][0], p[part][1]) if part in p else (None, None)

    axis, neck_at = named_axis(bvh, (p["hip"][0], p["hip"][1]), p["neck"][0], p["head"][0], positions)
    return Landmarks(hip=pair("hip"), knee=pair("knee"), ankle=pair("ankle"), foot=pair("foot"),
                     collar=pair("collar"), shoulder=pair("shoulder"), elbow=pair("elbow"),
                     wrist=pair("wrist"), axis=axis, neck=neck_at)


def _from_match(bvh: Bvh, match: NameMatch, positions: np.ndarray, runner_up: NameMatch | None) -> MapChoice:
    conv, where = match.convention, bvh.path or "BVH"
    names = f"{match.found}/{match.listed} of its names are in the file"
    if match.mapping is not None:
        mapping = dict(match.mapping)
        how = "its hand-tuned map"
    else:
        mapping = place_joints(bvh, _recipe_landmarks(bvh, match, positions), positions)
        missing = [part for part in ("foot", "collar") if part not in match.parts]
        how = "its body-part names placed by the recipe" + (f" (no {' / '.join(missing)} names: placed from the "
                                                             "hierarchy)" if missing else "")
    reason = f"{conv.title}: {names}; {how}"
    if runner_up is not None:
        reason += f"; next best: {runner_up.convention.name} ({runner_up.found}/{runner_up.listed})"
    return MapChoice(conv.name, conv.title, reason, mapping, blend_matrix(bvh, mapping, where),
                     {"match": describe(match)})


def _topology(bvh: Bvh, positions: np.ndarray, why: str) -> MapChoice:
    landmarks, evidence = find_landmarks(bvh, positions)
    mapping = place_joints(bvh, landmarks, positions)
    ends = evidence["limb_ends"]
    reason = (f"{why}; limbs found from the hierarchy: feet {ends['left_foot']} / {ends['right_foot']}, hands "
              f"{ends['left_hand']} / {ends['right_hand']}, head {ends['head']}; {evidence['left_right']}")
    if "warning" in evidence:
        reason += f"; warning: {evidence['warning']}"
    return MapChoice(TOPOLOGY, "topology fallback (hierarchy + geometry)", reason, mapping,
                     blend_matrix(bvh, mapping, bvh.path or "BVH"), {"topology": evidence})


def resolve_joint_map(bvh: Bvh, joint_map: Mapping[str, JointSpec] | str | os.PathLike | None = None,
                      positions: np.ndarray | None = None) -> MapChoice:
    """The joint map for ``bvh`` (see the module docstring).

    positions: (F, J, 3) calibration frames (default: up to 64 frames of the take).
    Raises ``ValueError`` naming the file: a malformed or incomplete ``joint_map``, or a skeleton
    neither a convention nor the topology fallback can map (with the closest convention's
    missing names, the fallback's reason and the file's joint names).
    """
    where = bvh.path or "BVH"
    if positions is None:
        positions = bvh.forward_kinematics(calibration_frames(bvh))
    if isinstance(joint_map, str) and not Path(joint_map).is_file() and joint_map.strip().lower() in (*CONVENTION_NAMES, TOPOLOGY):
        name = joint_map.strip().lower()
        if name == TOPOLOGY:
            return _topology(bvh, positions, "joint_map='topology' was requested")
        match = next(m for m in match_conventions(bvh) if m.convention.name == name)
        if not match.applies:
            raise ValueError(f"{where}: joint_map={name!r} ({convention(name).title}) does not fit: the file lacks "
                             f"{', '.join(match.missing)}. Source joints: {', '.join(bvh.joint_names)}")
        choice = _from_match(bvh, match, positions, None)
        return MapChoice(choice.name, choice.title, f"joint_map={name!r} was requested; {choice.reason}",
                         choice.mapping, choice.weights, choice.details)
    if joint_map is not None:
        mapping = load_map(joint_map)
        source = f"the JSON file {joint_map}" if isinstance(joint_map, (str, os.PathLike)) else "the given dict"
        return MapChoice("custom", "custom joint map", f"joint_map= from {source}", mapping,
                         blend_matrix(bvh, mapping, where))
    matches = match_conventions(bvh)
    applicable = [m for m in matches if m.applies]
    failures = []
    for i, match in enumerate(applicable):
        try:
            return _from_match(bvh, match, positions, applicable[i + 1] if i + 1 < len(applicable) else None)
        except ValueError as err:   # names fit but the geometry does not (e.g. head above no neck)
            failures.append(f"{match.convention.name}: {err}")
    closest = max(matches, key=lambda m: m.found) if not applicable else None
    if applicable:
        why = f"the matching conventions failed ({'; '.join(failures)})"
    elif closest.found == 0:
        why = "no joint name of any built-in convention is in the file"
    else:
        why = (f"no naming convention fits (closest, {closest.convention.name}, lacks "
               f"{', '.join(closest.missing[:8])}{' ...' if len(closest.missing) > 8 else ''})")
    try:
        return _topology(bvh, positions, why)
    except ValueError as err:
        raise ValueError(
            f"{where}: cannot map this skeleton to the 22 SMPL joints: {why}, and the topology fallback "
            f"failed: {str(err).replace(where + ': ', '').split(' Pass joint_map=')[0]} Source joints: "
            f"{', '.join(bvh.joint_names)}. {HOW_TO}"
        ) from None
