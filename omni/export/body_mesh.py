"""A simple skinned body for the GLB rig: one capsule per bone plus a head and two hands.

Built with trimesh in the rig's bind pose (:func:`bind_positions`). Every vertex is weighted
fully to one joint, the bone's parent (whose rotation orients the bone), so a rigid bone is
reproduced exactly by linear blend skinning and nothing needs tuning. Joints whose bone length
varies over a take (their translation is animated) keep their capsule at the rest length; the
spheres at the joints hide the small gaps that leaves.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from omni.motion.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS

# Capsule radius (m) of the bone that ends at each joint: a rough adult build, so the body reads
# as a person in any viewer without hiding the skeleton's pose.
_BONE_RADIUS: dict[str, float] = {
    "left_hip": 0.07, "right_hip": 0.07, "spine1": 0.10, "left_knee": 0.065, "right_knee": 0.065,
    "spine2": 0.11, "left_ankle": 0.05, "right_ankle": 0.05, "spine3": 0.11, "left_foot": 0.04,
    "right_foot": 0.04, "neck": 0.05, "left_collar": 0.05, "right_collar": 0.05, "head": 0.045,
    "left_shoulder": 0.05, "right_shoulder": 0.05, "left_elbow": 0.045, "right_elbow": 0.045,
    "left_wrist": 0.038, "right_wrist": 0.038,
}
# Spheres centred on a joint, weighted to it (rotation-invariant, so any leaf orientation works).
_JOINT_SPHERES: dict[str, float] = {"head": 0.10, "left_wrist": 0.045, "right_wrist": 0.045}
# Tessellation: latitude / longitude sections of a capsule (about 80 vertices each).
_CAPSULE_COUNT = (8, 10)
SIDES = ("center", "left", "right")


@dataclass(frozen=True)
class SkinnedPart:
    """The body's triangles of one material (one glTF primitive).

    positions, normals (V, 3) float32 in the bind pose (m); indices (F * 3,) uint32;
    joints (V, 4) uint16 indices into ``JOINT_NAMES``; weights (V, 4) float32 summing to 1.
    """
    side: str
    positions: np.ndarray
    normals: np.ndarray
    indices: np.ndarray
    joints: np.ndarray
    weights: np.ndarray


def side_of(name: str) -> str:
    return "left" if name.startswith("left_") else "right" if name.startswith("right_") else "center"


def bind_positions(offsets: np.ndarray) -> np.ndarray:
    """Joint positions (22, 3) of the bind pose: every rotation identity, feet on y = 0.

    offsets (22, 3): each joint's offset from its parent (``PoseSolve.offsets``); the pelvis
    goes to x = z = 0 at the height that puts the lowest joint on the floor.
    """
    offsets = np.asarray(offsets, dtype=np.float64)
    if offsets.shape != (NUM_JOINTS, 3) or not np.isfinite(offsets).all():
        raise ValueError(f"offsets must be finite with shape ({NUM_JOINTS}, 3), got {offsets.shape}")
    pos = np.zeros((NUM_JOINTS, 3))
    for j in range(1, NUM_JOINTS):  # parents precede children in JOINT_NAMES order
        pos[j] = pos[PARENTS[j]] + offsets[j]
    pos[:, 1] -= pos[:, 1].min()
    return pos


def _capsule(a: np.ndarray, b: np.ndarray, radius: float) -> trimesh.Trimesh:
    """A capsule whose axis runs from ``a`` to ``b`` (3,)."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    mesh = trimesh.creation.capsule(height=max(length, 1e-4), radius=radius, count=list(_CAPSULE_COUNT))
    lo, hi = mesh.bounds[:, 2]
    mesh.apply_translation([0.0, 0.0, -(lo + hi) / 2])   # centre it, whatever trimesh's convention
    turn = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis / length if length > 1e-9 else [0.0, 1.0, 0.0])
    mesh.apply_transform(turn)
    mesh.apply_translation((a + b) / 2)
    return mesh


def capsule_body(bind: np.ndarray) -> list[SkinnedPart]:
    """The body in the bind pose ``bind`` (22, 3) m, as one part per side (center / left / right)."""
    pieces: dict[str, list[tuple[trimesh.Trimesh, int]]] = {s: [] for s in SIDES}
    for c in range(1, NUM_JOINTS):
        name = JOINT_NAMES[c]
        pieces[side_of(name)].append((_capsule(bind[PARENTS[c]], bind[c], _BONE_RADIUS[name]), PARENTS[c]))
    for name, radius in _JOINT_SPHERES.items():
        j = JOINT_INDEX[name]
        sphere = trimesh.creation.icosphere(subdivisions=2, radius=radius)
        sphere.apply_translation(bind[j])
        pieces[side_of(name)].append((sphere, j))
    parts = []
    for side in SIDES:
        meshes = [m for m, _ in pieces[side]]
        merged = trimesh.util.concatenate(meshes)
        owner = np.concatenate([np.full(len(m.vertices), j, np.uint16) for m, j in pieces[side]])
        joints = np.zeros((len(owner), 4), np.uint16)
        joints[:, 0] = owner
        weights = np.zeros((len(owner), 4), np.float32)
        weights[:, 0] = 1.0
        parts.append(SkinnedPart(side, merged.vertices.astype(np.float32), merged.vertex_normals.astype(np.float32),
                                 merged.faces.reshape(-1).astype(np.uint32), joints, weights))
    return parts
