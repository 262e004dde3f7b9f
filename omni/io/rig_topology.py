"""Find the legs, arms, spine and head of a rig with unknown joint names, from its structure.

1. **End effectors.** Every leaf of the hierarchy gets a *persistence*: walking up from it,
   its branch ends at the first joint where a sibling branch reaches further (a finger ends at
   the wrist, a heel at the ankle, an eye at the head; the longest finger carries on up the
   arm). The five most persistent leaves are the two feet, the two hands and the head.
2. **Which is which.** Of the five, the three whose common ancestor is deepest are the arms
   and the head (they branch off the chest); the head's chain is the shortest of the three. The
   other two are the legs; their common ancestor is the base of the spine.
3. **Joints along each limb.** Joints a limb never bends at over the take (twist bones,
   zero-length helpers) are merged; the two consecutive bones with the largest total length
   are the thigh and shin (upper arm and forearm); the joint after the ankle is the ball of
   the foot (else the foot's tip), the joint between the chest and the shoulder the clavicle.
4. **Left and right** from the lateral axis ``up x forward``: up is the spine's direction,
   forward the direction the feet point (or, without feet bones, the way the knees bend).

Everything is measured over calibration frames of the take (bone lengths are pose-invariant;
bends need motion), so the rest pose's orientation and the channel conventions do not matter.
"""
from __future__ import annotations

from itertools import combinations
from typing import Any

import numpy as np

from omni.io.bvh_maps import HOW_TO
from omni.io.bvh_reader import Bvh
from omni.io.rig_recipe import Landmarks, ancestors, lca, path_down

BEND_DEG = 5.0               # a joint bending less than this over the whole take is a pass-through
HEAD_TIP_COS = 0.6           # the head chain stops where a bone turns away (eyes, jaw)
MIN_EFFECTOR_GAP = 1.3       # 5th / 6th persistence below this: the five limbs are uncertain


def _bone_lengths(bvh: Bvh, positions: np.ndarray) -> np.ndarray:
    out = np.zeros(bvh.num_joints)
    for j, p in enumerate(bvh.parents):
        if p >= 0:
            out[j] = float(np.median(np.linalg.norm(positions[:, j] - positions[:, p], axis=-1)))
    return out


def persistence(bvh: Bvh, bone: np.ndarray) -> dict[int, float]:
    """Leaf -> length of the branch it ends (see the module docstring); the longest is inf."""
    reach = np.zeros(bvh.num_joints)
    leaf = np.arange(bvh.num_joints)
    pers: dict[int, float] = {}
    for j in range(bvh.num_joints - 1, -1, -1):      # parents precede children in file order
        kids = bvh.children(j)
        if not kids:
            continue
        ranked = sorted(kids, key=lambda c: (bone[c] + reach[c], -c), reverse=True)
        winner = ranked[0]
        reach[j], leaf[j] = bone[winner] + reach[winner], leaf[winner]
        for c in ranked[1:]:
            pers[int(leaf[c])] = float(bone[c] + reach[c])
    root = int(np.flatnonzero(bvh.parents < 0)[0])
    pers[int(leaf[root])] = float("inf")
    return pers


def _segments(chain: list[int], positions: np.ndarray, eps: float) -> list[int]:
    """The articulating joints of ``chain`` (its first and last always kept): coincident joints
    and joints that bend < 5° over the take are merged into their bone."""
    kept = [chain[0]]
    for k in range(1, len(chain)):
        j = chain[k]
        if float(np.median(np.linalg.norm(positions[:, j] - positions[:, kept[-1]], axis=-1))) <= eps:
            continue
        if k == len(chain) - 1 or len(kept) < 2:
            kept.append(j)
            continue
        a = positions[:, j] - positions[:, kept[-1]]
        b = positions[:, chain[k + 1]] - positions[:, j]
        cos = (a * b).sum(-1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12)
        if np.degrees(np.arccos(np.clip(cos, -1, 1))).max() >= BEND_DEG:
            kept.append(j)
    if kept[-1] != chain[-1]:
        kept[-1] = chain[-1]
    return kept


def _two_long_bones(nodes: list[int], positions: np.ndarray, bvh: Bvh, what: str) -> int:
    """Index k in ``nodes`` such that nodes[k]->[k+1]->[k+2] are the two longest consecutive bones."""
    if len(nodes) < 3:
        raise ValueError(f"{bvh.path or 'BVH'}: the {what} chain ({', '.join(bvh.joint_names[j] for j in nodes)}) "
                         f"has fewer than two bones. {HOW_TO}")
    seg = [float(np.median(np.linalg.norm(positions[:, b] - positions[:, a], axis=-1))) for a, b in zip(nodes, nodes[1:])]
    return int(np.argmax([seg[k] + seg[k + 1] for k in range(len(seg) - 1)]))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def find_landmarks(bvh: Bvh, positions: np.ndarray) -> tuple[Landmarks, dict[str, Any]]:
    """Body parts of ``bvh`` from its hierarchy and calibration frames (F, J, 3).

    Returns the landmarks and a JSON-able description of the evidence (for the import report).
    Raises ``ValueError`` naming the file and what could not be found.
    """
    where = bvh.path or "BVH"
    names = bvh.joint_names
    bone = _bone_lengths(bvh, positions)
    pers = persistence(bvh, bone)
    ranked = sorted(pers, key=lambda leaf: pers[leaf], reverse=True)
    if len(ranked) < 5:
        raise ValueError(f"{where}: cannot find two legs, two arms and a head: the skeleton has only "
                         f"{len(ranked)} end(s) ({', '.join(names[j] for j in ranked)}). {HOW_TO}")
    effectors = ranked[:5]
    gap = pers[ranked[4]] / pers[ranked[5]] if len(ranked) > 5 and pers[ranked[5]] > 0 else float("inf")
    depth = {j: len(ancestors(bvh, j)) for j in range(bvh.num_joints)}
    triple = max(combinations(effectors, 3), key=lambda t: (depth[lca(bvh, *t)], -sum(t)))
    chest = lca(bvh, *triple)
    legs = [e for e in effectors if e not in triple]
    base = lca(bvh, *legs)
    if depth[chest] <= depth[base]:
        raise ValueError(f"{where}: cannot tell the legs from the arms: the five limb ends "
                         f"({', '.join(names[j] for j in effectors)}) branch off the same joint. {HOW_TO}")
    if base not in ancestors(bvh, chest):
        base = lca(bvh, base, chest)

    def length_from(top: int, leaf: int) -> float:
        return float(sum(bone[j] for j in path_down(bvh, top, leaf)[1:]))

    head_leaf = min(triple, key=lambda t: length_from(chest, t))
    arms = [t for t in triple if t != head_leaf]
    scale = float(np.median(bone[bone > 0])) if (bone > 0).any() else 1.0
    eps = 1e-3 * scale * 10

    def leg_parts(leaf: int) -> tuple[int, int, int, int]:
        chain = path_down(bvh, base, leaf)
        nodes = _segments(chain, positions, eps)
        k = _two_long_bones(nodes, positions, bvh, "leg")
        hip, knee, ankle = nodes[k], nodes[k + 1], nodes[k + 2]
        after = nodes[k + 3:]          # articulating joints past the ankle: the ball, then the tip
        if not after:
            raise ValueError(f"{where}: cannot place the foot: nothing below the ankle {names[ankle]!r}. {HOW_TO}")
        return hip, knee, ankle, after[0] if len(after) >= 2 else after[-1]

    def arm_parts(leaf: int) -> tuple[int | None, int, int, int]:
        chain = path_down(bvh, chest, leaf)
        nodes = _segments(chain, positions, eps)
        k = _two_long_bones(nodes, positions, bvh, "arm")
        shoulder, elbow, wrist = nodes[k], nodes[k + 1], nodes[k + 2]
        between = nodes[1:k]
        return (between[0] if between else None), shoulder, elbow, wrist

    head_chain = path_down(bvh, chest, head_leaf)[1:]
    for k in range(2, len(head_chain)):
        prev = positions[:, head_chain[k - 1]] - positions[:, head_chain[k - 2]]
        cur = positions[:, head_chain[k]] - positions[:, head_chain[k - 1]]
        if float((_unit(prev) * _unit(cur)).sum(-1).mean()) < HEAD_TIP_COS:
            head_chain = head_chain[:k]
            break
    axis = tuple(path_down(bvh, base, chest) + head_chain)

    leg_a, leg_b = leg_parts(legs[0]), leg_parts(legs[1])
    arm_a, arm_b = arm_parts(arms[0]), arm_parts(arms[1])
    up = _unit(positions[:, chest] - positions[:, base])                      # (F, 3)

    def flat(v: np.ndarray) -> np.ndarray:
        return v - (v * up).sum(-1, keepdims=True) * up

    forward = flat(positions[:, leg_a[3]] - positions[:, leg_a[2]]) + flat(positions[:, leg_b[3]] - positions[:, leg_b[2]])
    forward_from = "the feet point forward"
    thigh = float(np.median(np.linalg.norm(positions[:, leg_a[0]] - positions[:, leg_a[1]], axis=-1)))
    if float(np.linalg.norm(forward, axis=-1).mean()) < 0.05 * thigh:
        forward = sum(flat(positions[:, leg[1]] - 0.5 * (positions[:, leg[0]] + positions[:, leg[2]])) for leg in (leg_a, leg_b))
        forward_from = "the knees bend forward"
    left_axis = _unit(np.cross(up, _unit(forward)))
    leg_side = float(((positions[:, leg_a[0]] - positions[:, leg_b[0]]) * left_axis).sum(-1).mean())
    arm_side = float(((positions[:, arm_a[1]] - positions[:, arm_b[1]]) * left_axis).sum(-1).mean())
    if leg_side < 0:
        leg_a, leg_b = leg_b, leg_a
    if arm_side < 0:
        arm_a, arm_b = arm_b, arm_a
    lm = Landmarks(hip=(leg_a[0], leg_b[0]), knee=(leg_a[1], leg_b[1]), ankle=(leg_a[2], leg_b[2]),
                   foot=(leg_a[3], leg_b[3]), collar=(arm_a[0], arm_b[0]), shoulder=(arm_a[1], arm_b[1]),
                   elbow=(arm_a[2], arm_b[2]), wrist=(arm_a[3], arm_b[3]), axis=axis, neck=None)
    evidence = {
        "limb_ends": {"left_foot": names[legs[0] if leg_side >= 0 else legs[1]],
                      "right_foot": names[legs[1] if leg_side >= 0 else legs[0]],
                      "left_hand": names[arms[0] if arm_side >= 0 else arms[1]],
                      "right_hand": names[arms[1] if arm_side >= 0 else arms[0]], "head": names[head_leaf]},
        "spine_base": names[base], "chest": names[chest],
        "centre_line": [names[j] for j in axis],
        "left_right": f"{forward_from}; the left leg is {abs(leg_side):.3g} and the left shoulder "
                      f"{abs(arm_side):.3g} file units to the left of the right ones",
        "limb_end_margin": round(gap, 2) if np.isfinite(gap) else None,
    }
    if gap < MIN_EFFECTOR_GAP:
        evidence["warning"] = (f"the 5th limb end ({names[ranked[4]]}) is barely longer than the next branch "
                               f"({names[ranked[5]]}): check the map")
    return lm, evidence
