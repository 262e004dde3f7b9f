"""HumanML3D 263-d features <-> global joint positions (spec §1.3, §1.4).

* :func:`features_to_joints` is HumanML3D's ``recover_from_ric``: torch, batched,
  differentiable, numpy in -> numpy out. It runs inside every guidance iteration, so it is
  fully vectorised (cumsum over time, no Python loops).
* :func:`joints_to_features` is HumanML3D's ``process_file`` (numpy, offline): retarget to
  the target skeleton, floor, origin, face +z, foot contacts, smoothed IK, 6-D rotations,
  local velocities.
* :func:`inverse_kinematics_np` / :func:`forward_kinematics_np` reproduce HumanML3D's
  ``common/skeleton.py`` ``Skeleton`` methods and are reused by the BVH exporter.
"""
from __future__ import annotations

from typing import Sequence, TypeVar

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d

from . import skeleton as sk
from .quaternion import qbetween_np, qfix_np, qinv_np, qmul_np, qrot_np, quat_to_cont6d_np

__all__ = [
    "TARGET_BONE_LENGTHS", "TARGET_OFFSETS", "features_to_joints", "recover_root", "ric_to_joints",
    "joints_to_features", "uniform_skeleton", "get_offsets", "inverse_kinematics_np",
    "forward_kinematics_np", "inverse_kinematics", "forward_kinematics", "mirror_joints",
    "foot_contacts",
]

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)

# Bone length (metres) from each joint to its parent in HumanML3D's target skeleton.
# HumanML3D retargets every clip to the first frame of clip 000021, which we do not have;
# since every HumanML3D clip is already retargeted to it, the bone lengths of any clip are the
# target's. These are |j[i] - j[parent[i]]| of frame 0 of
# shared/reference/humanml3d/new_joints_012314.npy (constant over its 170 frames to 1.3e-6;
# tests/test_motion.py recomputes them). Index 0 (the root) has no bone.
TARGET_BONE_LENGTHS: np.ndarray = np.array(
    [
        0.0, 0.10307388, 0.10988342, 0.13156822, 0.39362320, 0.39018810, 0.14319031,
        0.43243300, 0.42564330, 0.05736470, 0.14338168, 0.14941874, 0.21936000, 0.13748682,
        0.14338280, 0.10303930, 0.13161400, 0.12298430, 0.25683990, 0.26309190, 0.26601190,
        0.26987630,
    ],
    dtype=np.float64,
)
TARGET_OFFSETS: np.ndarray = sk.RAW_OFFSETS * TARGET_BONE_LENGTHS[:, None]
"""(22, 3) target skeleton: raw offset direction x bone length (HumanML3D ``tgt_offsets``)."""

_NUM_RIC = (sk.NUM_JOINTS - 1) * 3  # 63


# --------------------------------------------------------------------------- validation
def _as_tensor(x: np.ndarray | torch.Tensor, name: str) -> tuple[torch.Tensor, bool]:
    """Return a floating tensor view of ``x`` and whether the caller gave numpy."""
    if isinstance(x, torch.Tensor):
        if not torch.is_floating_point(x):
            x = x.float()
        return x, False
    if isinstance(x, np.ndarray):
        dtype = np.float64 if x.dtype == np.float64 else np.float32
        if not np.issubdtype(x.dtype, np.number):
            raise ValueError(f"{name} must be a numeric array, got dtype {x.dtype}")
        return torch.from_numpy(np.ascontiguousarray(x, dtype=dtype)), True
    raise ValueError(f"{name} must be a numpy array or torch tensor, got {type(x).__name__}")


def _check_features(f: torch.Tensor, check_finite: bool) -> None:
    if f.ndim < 2 or f.shape[-1] != sk.FEATURE_DIM:
        raise ValueError(
            f"features must have shape (..., T, {sk.FEATURE_DIM}), got {tuple(f.shape)}"
        )
    if f.shape[-2] == 0:
        raise ValueError("features have zero frames (T = 0)")
    if check_finite and not bool(torch.isfinite(f[..., :67]).all()):
        raise ValueError("features contain NaN or inf")


def _check_joints_np(joints: np.ndarray, name: str = "joints", min_frames: int = 1) -> np.ndarray:
    if isinstance(joints, torch.Tensor):
        joints = joints.detach().cpu().numpy()
    if not isinstance(joints, np.ndarray):
        raise ValueError(f"{name} must be a numpy array, got {type(joints).__name__}")
    if joints.ndim != 3 or joints.shape[1:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"{name} must have shape (T, {sk.NUM_JOINTS}, 3), got {joints.shape}")
    if joints.shape[0] < min_frames:
        raise ValueError(f"{name} needs at least {min_frames} frames, got {joints.shape[0]}")
    if not np.issubdtype(joints.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {joints.dtype}")
    joints = joints.astype(np.float64)
    if not np.isfinite(joints).all():
        bad = np.argwhere(~np.isfinite(joints))[0]
        raise ValueError(
            f"{name} contain NaN or inf (first at frame {bad[0]}, joint {sk.JOINT_NAMES[bad[1]]})"
        )
    return joints


# --------------------------------------------------------------------------- features -> joints
def recover_root(
    features: np.ndarray | torch.Tensor, check_finite: bool = True
) -> tuple[ArrayT, ArrayT]:
    """Root yaw quaternion and root position from features (``recover_root_rot_pos``).

    features (..., T, 263) -> (r_rot (..., T, 4) as (cos θ, 0, sin θ, 0), r_pos (..., T, 3)).
    θ_t is the cumulative sum of the previous frames' feature 0 (a half angle); the root xz
    is the cumulative sum of the facing-frame velocities rotated back to world; y = f[t, 3].
    """
    f, was_numpy = _as_tensor(features, "features")
    _check_features(f, check_finite)
    r_rot, r_pos = _recover_root(f)
    if was_numpy:
        return r_rot.numpy(), r_pos.numpy()
    return r_rot, r_pos


def _recover_root(f: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    r_rot, r_pos, _ = _root_yaw_and_position(f)
    return r_rot, r_pos


def _root_yaw_and_position(f: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
    """``recover_root_rot_pos`` on ``f [..., T, >=4]``: (r_rot, r_pos, (cos 2θ, sin 2θ)).

    The root quaternion is a pure yaw ``(cos θ, 0, sin θ, 0)``, so HumanML3D's
    ``qrot(qinv(r_rot), v)`` is the plane rotation ``x' = x cos 2θ − z sin 2θ,
    z' = z cos 2θ + x sin 2θ`` (y unchanged); written out it is the same product, minus the
    cross products with zeros, and a guidance iteration decodes ~1.7x faster (measured)."""
    # Built with cat/stack, never in-place writes, so autograd flows into f[..., 0:4].
    zero = torch.zeros_like(f[..., :1, 0])
    ang = torch.cumsum(torch.cat([zero, f[..., :-1, 0]], dim=-1), dim=-1)
    cos, sin = torch.cos(ang), torch.sin(ang)
    zeros_t = torch.zeros_like(ang)
    r_rot = torch.stack([cos, zeros_t, sin, zeros_t], dim=-1)
    cos2, sin2 = 1.0 - 2.0 * sin * sin, 2.0 * cos * sin   # qinv(r_rot) rotates by −2θ about y
    vx = torch.cat([zero, f[..., :-1, 1]], dim=-1)
    vz = torch.cat([zero, f[..., :-1, 2]], dim=-1)
    x = torch.cumsum(vx * cos2 - vz * sin2, dim=-1)
    z = torch.cumsum(vz * cos2 + vx * sin2, dim=-1)
    r_pos = torch.stack([x, f[..., 3], z], dim=-1)
    return r_rot, r_pos, (cos2, sin2)


def ric_to_joints(ric: torch.Tensor) -> torch.Tensor:
    """Un-normalised features 0..66 (root + ric) ``[..., T, 67]`` → joints ``[..., T, 22, 3]``.

    :func:`features_to_joints` without the checks, for hot loops that already hold only the
    dimensions the decoder reads (spatial guidance optimises exactly these). Differentiable."""
    _, r_pos, (cos2, sin2) = _root_yaw_and_position(ric)
    lx, ly, lz = ric[..., 4 : 4 + _NUM_RIC].unflatten(-1, (sk.NUM_JOINTS - 1, 3)).unbind(-1)
    cos2, sin2 = cos2[..., None], sin2[..., None]
    x = lx * cos2 - lz * sin2 + r_pos[..., 0, None]
    z = lz * cos2 + lx * sin2 + r_pos[..., 2, None]
    positions = torch.stack([x, ly, z], dim=-1)
    return torch.cat([r_pos[..., None, :], positions], dim=-2)


def features_to_joints(features: ArrayT, check_finite: bool = True) -> ArrayT:
    """HumanML3D ``recover_from_ric``: un-normalised features -> global joint positions.

    features (..., T, 263) float32/float64, torch or numpy -> joints (..., T, 22, 3) of the same
    kind, dtype and device. Differentiable; only dims 0..66 are read, so gradients w.r.t.
    dims 67..262 are exactly zero. ``check_finite=False`` skips the NaN/inf check (a device
    sync) in hot loops that already know their input is finite.
    """
    f, was_numpy = _as_tensor(features, "features")
    _check_features(f, check_finite)
    joints = ric_to_joints(f[..., : 4 + _NUM_RIC])
    return joints.numpy() if was_numpy else joints


# --------------------------------------------------------------------------- skeleton helpers
def get_offsets(joints_frame: np.ndarray, raw_offsets: np.ndarray = sk.RAW_OFFSETS) -> np.ndarray:
    """Bone offsets of one pose: raw direction x |joint - parent|. (22, 3) -> (22, 3).

    HumanML3D ``Skeleton.get_offsets_joints``.
    """
    joints_frame = np.asarray(joints_frame, dtype=np.float64)
    if joints_frame.shape != (sk.NUM_JOINTS, 3):
        raise ValueError(f"joints_frame must have shape (22, 3), got {joints_frame.shape}")
    parents = np.array(sk.PARENTS[1:])
    lengths = np.linalg.norm(joints_frame[1:] - joints_frame[parents], axis=-1)
    offsets = np.array(raw_offsets, dtype=np.float64, copy=True)
    offsets[1:] *= lengths[:, None]
    return offsets


def _forward_direction(
    joints: np.ndarray, across_pairs: tuple[tuple[int, int], tuple[int, int]]
) -> np.ndarray:
    """Unit forward = normalise(y × normalise(Σ (p[a] - p[b]))). (T, 22, 3) -> (T, 3)."""
    (a1, b1), (a2, b2) = across_pairs
    across = (joints[:, a1] - joints[:, b1]) + (joints[:, a2] - joints[:, b2])
    norm = np.linalg.norm(across, axis=-1)
    if (norm < 1e-9).any():
        t = int(np.argmax(norm < 1e-9))
        raise ValueError(
            f"joints: cannot find the facing direction at frame {t}: the hip and shoulder "
            "vectors cancel out (degenerate pose)"
        )
    across = across / norm[:, None]
    return np.cross(np.array([[0.0, 1.0, 0.0]]), across, axis=-1)


def facing_yaw(joints: np.ndarray) -> np.ndarray:
    """Facing yaw, radians from +z towards +x, of poses ``(..., 22, 3)`` → ``(...)``: the
    HumanML3D rule (forward = up × (hips + shoulders across)), as the data were canonicalised."""
    r_hip, l_hip, r_sh, l_sh = sk.FACE_JOINTS
    across = (joints[..., r_hip, :] - joints[..., l_hip, :]) + (joints[..., r_sh, :] - joints[..., l_sh, :])
    return np.arctan2(across[..., 2], -across[..., 0])


def rotate_yaw(points: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Rotate ``points`` ``(T, ..., 3)`` about +y by ``angle`` radians (a scalar or ``(T,)``;
    positive turns +z towards +x)."""
    angle = np.broadcast_to(np.asarray(angle, dtype=np.float64), points.shape[:1])
    c = np.cos(angle).reshape((-1,) + (1,) * (points.ndim - 2))
    s = np.sin(angle).reshape(c.shape)
    out = np.array(points, dtype=np.float64, copy=True)
    x, z = points[..., 0], points[..., 2]
    out[..., 0], out[..., 2] = x * c + z * s, -x * s + z * c
    return out


def inverse_kinematics_np(
    joints: np.ndarray,
    face_joint_idx: Sequence[int] = sk.FACE_JOINTS,
    smooth_forward: bool = False,
) -> np.ndarray:
    """Per-joint local rotations of a 22-joint motion (HumanML3D ``inverse_kinematics_np``).

    joints (T, 22, 3) -> quat_params (T, 22, 4): ``[:, 0]`` is the root yaw taking the forward
    direction to +z, ``[:, j]`` rotates the raw offset of ``j`` (in its parent chain's frame)
    onto the bone parent->j. Faithful quirks: ``face_joint_idx`` is unpacked as
    ``l_hip, r_hip, sdr_r, sdr_l`` (so with FACE_JOINTS the hip term is left-right while the
    shoulder term is right-left), and frame 0's root rotation is forced to identity.
    ``smooth_forward`` Gaussian-filters the forward vector (σ = 20 frames, mode 'nearest').
    """
    joints = _check_joints_np(joints)
    if len(face_joint_idx) != 4:
        raise ValueError(f"face_joint_idx must have 4 joints, got {len(face_joint_idx)}")
    l_hip, r_hip, sdr_r, sdr_l = (sk.joint_index(int(i)) for i in face_joint_idx)
    forward = _forward_direction(joints, ((r_hip, l_hip), (sdr_r, sdr_l)))
    if smooth_forward:
        forward = gaussian_filter1d(forward, 20, axis=0, mode="nearest")
    forward = forward / np.linalg.norm(forward, axis=-1, keepdims=True)
    n = len(joints)
    root_quat = qbetween_np(forward, np.array([[0.0, 0.0, 1.0]]).repeat(n, axis=0))
    root_quat[0] = np.array([1.0, 0.0, 0.0, 0.0])

    parents = np.array(sk.PARENTS)
    bones = joints[:, 1:] - joints[:, parents[1:]]
    lengths = np.linalg.norm(bones, axis=-1)
    if (lengths < 1e-9).any():
        t, j = np.argwhere(lengths < 1e-9)[0]
        raise ValueError(
            f"joints: joint {sk.JOINT_NAMES[j + 1]} coincides with its parent at frame {t}"
        )
    quat_params = np.zeros((n, sk.NUM_JOINTS, 4))
    quat_params[:, 0] = root_quat
    for chain in sk.KINEMATIC_CHAINS:
        # Every chain (arms included) starts from the root rotation, not its parent's.
        R = root_quat
        for j in range(len(chain) - 1):
            child = chain[j + 1]
            u = np.broadcast_to(sk.RAW_OFFSETS[child], (n, 3))
            v = joints[:, child] - joints[:, chain[j]]
            v = v / np.linalg.norm(v, axis=-1, keepdims=True)
            R_loc = qmul_np(qinv_np(R), qbetween_np(u, v))
            quat_params[:, child] = R_loc
            R = qmul_np(R, R_loc)
    return quat_params


def forward_kinematics_np(
    quat_params: np.ndarray,
    root_pos: np.ndarray,
    offsets: np.ndarray = TARGET_OFFSETS,
    do_root_R: bool = True,
) -> np.ndarray:
    """Global joints from local rotations (HumanML3D ``forward_kinematics_np``).

    quat_params (T, 22, 4), root_pos (T, 3), offsets (22, 3) or (T, 22, 3) -> joints (T, 22, 3).
    """
    quat_params = np.asarray(quat_params, dtype=np.float64)
    root_pos = np.asarray(root_pos, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.float64)
    if quat_params.ndim != 3 or quat_params.shape[1:] != (sk.NUM_JOINTS, 4):
        raise ValueError(f"quat_params must have shape (T, 22, 4), got {quat_params.shape}")
    n = len(quat_params)
    if root_pos.shape != (n, 3):
        raise ValueError(f"root_pos must have shape ({n}, 3), got {root_pos.shape}")
    if offsets.shape == (sk.NUM_JOINTS, 3):
        offsets = np.broadcast_to(offsets, (n, sk.NUM_JOINTS, 3))
    elif offsets.shape != (n, sk.NUM_JOINTS, 3):
        raise ValueError(f"offsets must have shape (22, 3) or ({n}, 22, 3), got {offsets.shape}")
    for name, arr in (("quat_params", quat_params), ("root_pos", root_pos), ("offsets", offsets)):
        if not np.isfinite(arr).all():
            raise ValueError(f"{name} contain NaN or inf")
    joints = np.zeros((n, sk.NUM_JOINTS, 3))
    joints[:, 0] = root_pos
    identity = np.broadcast_to(np.array([1.0, 0.0, 0.0, 0.0]), (n, 4))
    for chain in sk.KINEMATIC_CHAINS:
        R = quat_params[:, 0] if do_root_R else identity
        for i in range(1, len(chain)):
            R = qmul_np(R, quat_params[:, chain[i]])
            joints[:, chain[i]] = qrot_np(R, offsets[:, chain[i]]) + joints[:, chain[i - 1]]
    return joints


inverse_kinematics = inverse_kinematics_np
forward_kinematics = forward_kinematics_np


def uniform_skeleton(positions: np.ndarray, target_offsets: np.ndarray = TARGET_OFFSETS) -> np.ndarray:
    """Retarget a motion to ``target_offsets`` (HumanML3D ``uniform_skeleton``).

    IK on the raw positions (no smoothing), root trajectory scaled by target/source leg
    length (|offset| of knee 5 + ankle 8, taken from frame 0), FK with the target offsets.
    (T, 22, 3) -> (T, 22, 3).
    """
    positions = _check_joints_np(positions, "positions")
    target_offsets = np.asarray(target_offsets, dtype=np.float64)
    if target_offsets.shape != (sk.NUM_JOINTS, 3):
        raise ValueError(f"target_offsets must have shape (22, 3), got {target_offsets.shape}")
    src_offsets = get_offsets(positions[0])
    i1, i2 = sk.LEG_LENGTH_JOINTS
    src_leg = np.abs(src_offsets[i1]).max() + np.abs(src_offsets[i2]).max()
    tgt_leg = np.abs(target_offsets[i1]).max() + np.abs(target_offsets[i2]).max()
    if src_leg < 1e-9:
        raise ValueError("positions: the right leg has zero length at frame 0")
    quat_params = inverse_kinematics_np(positions, sk.FACE_JOINTS, smooth_forward=False)
    return forward_kinematics_np(quat_params, positions[:, 0] * (tgt_leg / src_leg), target_offsets)


def foot_contacts(positions: np.ndarray, threshold: float = sk.FOOT_CONTACT_THRESHOLD) -> tuple[np.ndarray, np.ndarray]:
    """Binary contacts: squared frame-to-frame displacement below ``threshold``.

    positions (T, 22, 3) -> (feet_l (T-1, 2) for joints 7, 10; feet_r (T-1, 2) for 8, 11).
    """
    positions = _check_joints_np(positions, "positions", min_frames=2)
    disp_l = ((positions[1:, list(sk.FOOT_LEFT)] - positions[:-1, list(sk.FOOT_LEFT)]) ** 2).sum(-1)
    disp_r = ((positions[1:, list(sk.FOOT_RIGHT)] - positions[:-1, list(sk.FOOT_RIGHT)]) ** 2).sum(-1)
    return (disp_l < threshold).astype(np.float64), (disp_r < threshold).astype(np.float64)


# --------------------------------------------------------------------------- joints -> features
def joints_to_features(
    joints: np.ndarray,
    feet_threshold: float = sk.FOOT_CONTACT_THRESHOLD,
    target_offsets: np.ndarray = TARGET_OFFSETS,
) -> np.ndarray:
    """HumanML3D ``process_file``: global joints -> 263-d features. (T, 22, 3) -> (T-1, 263) float32.

    Input: metres, y up, any position/heading, any skeleton with the 22-joint topology.
    """
    positions = _check_joints_np(joints, min_frames=2)
    if not (isinstance(feet_threshold, (int, float)) and feet_threshold > 0):
        raise ValueError(f"feet_threshold must be a positive number, got {feet_threshold!r}")
    positions = uniform_skeleton(positions, target_offsets)

    # Floor, origin, face +z (process_file unpacks face joints in the correct order here).
    positions[:, :, 1] -= positions[:, :, 1].min()
    positions = positions - positions[0, 0] * np.array([1.0, 0.0, 1.0])
    r_hip, l_hip, sdr_r, sdr_l = sk.FACE_JOINTS
    forward_init = _forward_direction(positions[:1], ((r_hip, l_hip), (sdr_r, sdr_l)))
    forward_init = forward_init / np.linalg.norm(forward_init, axis=-1, keepdims=True)
    root_quat_init = qbetween_np(forward_init, np.array([[0.0, 0.0, 1.0]]))  # (1, 4)
    positions = qrot_np(np.broadcast_to(root_quat_init[:, None], positions.shape[:-1] + (4,)), positions)
    global_positions = positions

    feet_l, feet_r = foot_contacts(global_positions, feet_threshold)

    quat_params = qfix_np(inverse_kinematics_np(global_positions, sk.FACE_JOINTS, smooth_forward=True))
    cont6d = quat_to_cont6d_np(quat_params)  # (T, 22, 6)
    r_rot = quat_params[:, 0]
    velocity = qrot_np(r_rot[1:], global_positions[1:, 0] - global_positions[:-1, 0])
    r_velocity = qmul_np(r_rot[1:], qinv_np(r_rot[:-1]))

    # "rifke": remove the root's xz and turn every frame into its own facing frame.
    local = global_positions - global_positions[:, :1] * np.array([1.0, 0.0, 1.0])
    n, j = local.shape[:2]
    local = qrot_np(np.broadcast_to(r_rot[:, None], (n, j, 4)), local)

    root_y = local[:, 0, 1:2]
    rot_vel = np.arcsin(np.clip(r_velocity[:, 2:3], -1.0, 1.0))
    lin_vel = velocity[:, [0, 2]]
    ric = local[:, 1:].reshape(n, -1)
    rot6d = cont6d[:, 1:].reshape(n, -1)
    local_vel = qrot_np(
        np.broadcast_to(r_rot[:-1, None], (n - 1, j, 4)), global_positions[1:] - global_positions[:-1]
    ).reshape(n - 1, -1)
    data = np.concatenate(
        [rot_vel, lin_vel, root_y[:-1], ric[:-1], rot6d[:-1], local_vel, feet_l, feet_r], axis=-1
    )
    return data.astype(np.float32)


def mirror_joints(joints: ArrayT) -> ArrayT:
    """Left/right mirror: swap joints with skeleton.MIRROR and negate x. (..., 22, 3) -> same."""
    if not isinstance(joints, (np.ndarray, torch.Tensor)):
        raise ValueError(f"joints must be a numpy array or torch tensor, got {type(joints).__name__}")
    if joints.ndim < 2 or tuple(joints.shape[-2:]) != (sk.NUM_JOINTS, 3):
        raise ValueError(f"joints must have shape (..., 22, 3), got {tuple(joints.shape)}")
    mirrored = joints[..., list(sk.MIRROR), :]
    if isinstance(joints, torch.Tensor):
        flip = torch.tensor([-1.0, 1.0, 1.0], dtype=joints.dtype, device=joints.device)
    else:
        flip = np.array([-1.0, 1.0, 1.0], dtype=joints.dtype if np.issubdtype(joints.dtype, np.floating) else np.float64)
    return mirrored * flip
