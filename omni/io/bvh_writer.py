"""BVH writing: export a 22-joint HumanML3D motion so any BVH reader reproduces its joints.

``write_bvh`` names the joints ``skeleton.JOINT_NAMES`` (metres, y up), solves one rotation per
joint (inverse kinematics on the 22-joint tree) and adds position channels only where a bone is
not rigid, so reading the file back gives the joints to < 1 mm (tests/test_bvh.py). The rest
pose (every rotation zero) is a T-pose facing +z (``skeleton.TPOSE_DIRECTIONS``) with the take's
own mean bone lengths, the bind pose retargeting tools expect; the GLB rig shares it.
"""
from __future__ import annotations

import gzip
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_WRITE_ORDER = ("Zrotation", "Xrotation", "Yrotation")  # R = Rz @ Rx @ Ry on every joint
_POS_CHANNELS = ("Xposition", "Yposition", "Zposition")
_RIGID_TOL = 5e-5  # metres: below this a bone is reproduced by rotation alone (<= 0.35 mm over 7 bones)


def write_bvh(path: str | os.PathLike, joints: np.ndarray, fps: float = 20) -> Path:
    """Write a 22-joint motion as a BVH file (metres, y up) that Blender imports.

    Joint names come from ``skeleton.JOINT_NAMES``. Offsets: each bone's mean length along its
    T-pose direction ``skeleton.TPOSE_DIRECTIONS``; the children of the two branching joints
    (pelvis: hips + spine1, spine3: neck + collars) get offsets from their actual configuration in
    the branching joint's frame (y along the spine child, x across left -> right child), so that
    one rotation per joint reproduces all of its children and the spine and neck stand upright.
    The root has 6 channels, the other joints 3 (``Zrotation Xrotation Yrotation``); a joint
    whose bone is not rigid (its length changes over the take, or a branching triplet deforms,
    by more than 0.05 mm) also gets position channels so the round trip stays exact. Leaves end
    with an End Site. The file is written to a temporary file and renamed, so a failure never
    leaves a half-written file; a ``.gz`` suffix writes gzip.

    Args:
        path: output file.
        joints: (T, 22, 3) world positions in metres.
        fps: frames per second (> 0).

    Returns:
        The written path.
    """
    from omni.motion import skeleton as sk  # local import keeps the parser dependency-free

    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"joints must have shape (T, {sk.NUM_JOINTS}, 3), got {joints.shape}")
    if joints.shape[0] < 1:
        raise ValueError("joints has zero frames")
    if not np.isfinite(joints).all():
        t, j = np.argwhere(~np.isfinite(joints).all(-1))[0]
        raise ValueError(f"joints: NaN or inf at frame {t}, joint {sk.JOINT_NAMES[j]}")
    if not (isinstance(fps, (int, float, np.number)) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    offsets, channels, motion, end_sites = _solve_bvh_pose(joints)
    text = _format_bvh(offsets, channels, motion, end_sites, 1.0 / float(fps))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            data = text.encode("utf-8")
            fh.write(gzip.compress(data) if path.suffix == ".gz" else data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


@dataclass(frozen=True)
class PoseSolve:
    """One rest skeleton plus per-frame joint rotations that reproduce a 22-joint motion.

    Forward kinematics: ``world_rot[j] = world_rot[parent] @ local_rot[j]`` and
    ``pos[c] = pos[parent] + world_rot[parent] @ local_t[c]`` (``local_t[:, 0]`` is the root's
    world position). ``local_t[:, c] == offsets[c]`` for a rigid bone; ``needs_pos[c]`` marks the
    bones where it is not (their translation must be animated too). The rest pose (all
    rotations identity) places joint ``c`` at the sum of ``offsets`` along its chain: a T-pose
    facing +z (``skeleton.TPOSE_DIRECTIONS``).

    Shapes: offsets (22, 3) m, local_rot (22, T, 3, 3), local_t (T, 22, 3) m, needs_pos (22,)
    bool (always true for the root), end_sites (22, 3) m (zero for non-leaves).
    """
    offsets: np.ndarray
    local_rot: np.ndarray
    local_t: np.ndarray
    needs_pos: np.ndarray
    end_sites: np.ndarray


def _solve_bvh_pose(joints: np.ndarray) -> tuple[np.ndarray, list[tuple[str, ...]], np.ndarray, np.ndarray]:
    """BVH channels of :func:`solve_pose`: joints (T, 22, 3) -> offsets (22, 3), channels per
    joint, motion (T, C) [degrees / metres], end-site offsets (22, 3) (zero for non-leaves)."""
    from omni.motion import skeleton as sk

    pose = solve_pose(joints)
    channels: list[tuple[str, ...]] = []
    columns: list[np.ndarray] = []
    for j in range(sk.NUM_JOINTS):
        chans = (_POS_CHANNELS if pose.needs_pos[j] else ()) + _WRITE_ORDER
        channels.append(chans)
        if pose.needs_pos[j]:
            columns.append(pose.local_t[:, j])
        columns.append(np.rad2deg(_matrix_to_zxy(pose.local_rot[j])))
    return pose.offsets, channels, np.concatenate(columns, axis=1), pose.end_sites


def solve_pose(joints: np.ndarray) -> PoseSolve:
    """Inverse kinematics on the 22-joint tree (one rotation per joint moves all its children).

    joints (T, 22, 3) world positions in metres (finite; no bone of zero length, else
    ValueError) -> :class:`PoseSolve`. Shared by the BVH writer and the GLB rig
    (``omni.export.glb``), so both files carry the same skeleton and rotations.
    """
    from omni.motion import skeleton as sk
    from omni.motion.quaternion import qbetween_np, quat_to_matrix_np

    joints = np.asarray(joints, dtype=np.float64)
    n, parents = len(joints), np.array(sk.PARENTS)
    children = [[c for c in range(sk.NUM_JOINTS) if parents[c] == j] for j in range(sk.NUM_JOINTS)]
    bones = joints - joints[:, np.maximum(parents, 0)]  # (T, 22, 3); row 0 unused
    lengths = np.linalg.norm(bones, axis=-1)
    if (lengths[:, 1:] < 1e-6).any():
        t, j = np.argwhere(lengths[:, 1:] < 1e-6)[0]
        raise ValueError(
            f"joints: {sk.JOINT_NAMES[j + 1]} coincides with its parent "
            f"{sk.JOINT_NAMES[parents[j + 1]]} at frame {t}"
        )
    world = np.zeros((sk.NUM_JOINTS, n, 3, 3))
    local = np.zeros((sk.NUM_JOINTS, n, 3, 3))
    rest_dirs = sk.TPOSE_DIRECTIONS  # the rest (bind) pose every rotation is measured from
    offsets = rest_dirs * lengths.mean(0)[:, None]
    offsets[0] = 0.0
    for j in range(sk.NUM_JOINTS):  # parents precede children in JOINT_NAMES order
        kids = children[j]
        parent_rot = world[parents[j]] if j > 0 else np.broadcast_to(np.eye(3), (n, 3, 3))
        if len(kids) >= 2:
            world[j] = _branch_frame(bones, kids, rest_dirs)
            # The children's configuration in this frame, averaged: exact for a rigid triplet.
            for c in kids:
                offsets[c] = np.einsum("tba,tb->ta", world[j], bones[:, c]).mean(0)
        elif len(kids) == 1:
            c = kids[0]
            rest = np.broadcast_to(rest_dirs[c], (n, 3))
            target = np.einsum("tba,tb->ta", parent_rot, bones[:, c])
            swing = quat_to_matrix_np(qbetween_np(rest, target / lengths[:, c, None]))
            world[j] = parent_rot @ swing
        else:
            world[j] = parent_rot  # leaves: zero local rotation
        local[j] = np.swapaxes(parent_rot, -1, -2) @ world[j]
    # Any bone the rotations + fixed offsets cannot reproduce gets position channels.
    needs_pos = np.zeros(sk.NUM_JOINTS, dtype=bool)
    needs_pos[0] = True
    local_t = np.zeros((n, sk.NUM_JOINTS, 3))
    for c in range(1, sk.NUM_JOINTS):
        local_t[:, c] = np.einsum("tba,tb->ta", world[parents[c]], bones[:, c])
        needs_pos[c] = np.abs(local_t[:, c] - offsets[c]).max() > _RIGID_TOL
    local_t[:, 0] = joints[:, 0]
    end_sites = np.zeros((sk.NUM_JOINTS, 3))
    for j in range(sk.NUM_JOINTS):
        if not children[j]:
            # The tip of a leaf bone: half its length further along its rest direction.
            end_sites[j] = rest_dirs[j] * 0.5 * lengths[:, j].mean()
    return PoseSolve(offsets, local, local_t, needs_pos, end_sites)


def _branch_frame(bones: np.ndarray, kids: list[int], raw: np.ndarray) -> np.ndarray:
    """World rotation (T, 3, 3) of a branching joint: y along the child whose rest direction is
    vertical (spine1 / neck), x along (left child - right child) made orthogonal to y."""
    primary = max(kids, key=lambda c: abs(raw[c, 1]))
    left = max(kids, key=lambda c: raw[c, 0])
    right = min(kids, key=lambda c: raw[c, 0])
    y = bones[:, primary] / np.linalg.norm(bones[:, primary], axis=-1, keepdims=True)
    across = bones[:, left] - bones[:, right]
    x = across - (across * y).sum(-1, keepdims=True) * y
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    degenerate = norm[:, 0] < 1e-9
    if degenerate.any():
        # Left and right children on the spine's line (synthetic or collapsed poses): the twist about
        # the spine is undetermined, so take the world x axis (z when the spine lies along x) made
        # orthogonal to y. The children's offsets still come out of this frame, so FK stays exact.
        fallback = np.where(np.abs(y[:, :1]) > 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
        f = fallback - (fallback * y).sum(-1, keepdims=True) * y
        x = np.where(degenerate[:, None], f, x)
        norm = np.linalg.norm(x, axis=-1, keepdims=True)
    x = x / norm
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def _matrix_to_zxy(m: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotation matrices -> (T, 3) radians (z, x, y) with m = Rz(z) @ Rx(x) @ Ry(y)."""
    sx = np.clip(m[:, 2, 1], -1.0, 1.0)
    x = np.arcsin(sx)
    z = np.arctan2(-m[:, 0, 1], m[:, 1, 1])
    y = np.arctan2(-m[:, 2, 0], m[:, 2, 2])
    lock = np.abs(sx) > 1.0 - 1e-9  # gimbal lock (x = ±90°): put all of the yaw into z
    if lock.any():
        y = np.where(lock, 0.0, y)
        z = np.where(lock, np.arctan2(m[:, 1, 0], m[:, 0, 0]), z)
    return np.stack([z, x, y], axis=-1)


def _format_bvh(offsets: np.ndarray, channels: list[tuple[str, ...]], motion: np.ndarray,
                end_sites: np.ndarray, frame_time: float) -> str:
    from omni.motion import skeleton as sk

    children = [[c for c in range(sk.NUM_JOINTS) if sk.PARENTS[c] == j] for j in range(sk.NUM_JOINTS)]
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        out.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {sk.JOINT_NAMES[j]}")
        out.append(f"{pad}{{")
        out.append(f"{pad}  OFFSET {' '.join(f'{v:.6f}' for v in offsets[j])}")
        out.append(f"{pad}  CHANNELS {len(channels[j])} {' '.join(channels[j])}")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            out.extend([f"{pad}  End Site", f"{pad}  {{",
                        f"{pad}    OFFSET {' '.join(f'{v:.6f}' for v in end_sites[j])}", f"{pad}  }}"])
        out.append(f"{pad}}}")

    emit(0, 0)
    out += ["MOTION", f"Frames: {len(motion)}", f"Frame Time: {frame_time:.8f}"]
    # The hierarchy is written depth-first, so reorder the motion columns to match.
    order = _depth_first(children)
    starts = np.concatenate([[0], np.cumsum([len(c) for c in channels])])
    cols = np.concatenate([np.arange(starts[j], starts[j + 1]) for j in order])
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in motion[:, cols])
    return "\n".join(out) + "\n" + body + "\n"


def _depth_first(children: list[list[int]]) -> list[int]:
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order
