"""Quaternion maths in HumanML3D's conventions (``common/quaternion.py``), torch and numpy.

Quaternions are ``(w, x, y, z)`` in the last dimension; every function broadcasts over the
leading dimensions. The torch functions are differentiable (no in-place writes on inputs);
each numpy twin (suffix ``_np``) runs the torch function on a CPU view of the array and
returns numpy in the input's float precision (HumanML3D does the same, but casts to
float32; we keep float64 when given float64).

Conventions (identical to HumanML3D):

* ``qmul(q, r)`` is the Hamilton product ``q ⊗ r`` (apply ``r`` first, then ``q``).
* ``qrot(q, v) = v + 2 (w (u × v) + u × (u × v))`` with ``u = q.xyz`` (``q`` unit).
* ``qinv`` negates ``xyz`` (the inverse of a unit quaternion).
* ``qbetween(a, b)`` is the shortest-arc rotation taking direction ``a`` onto ``b``.
* "cont6d" is the first two **columns** of the rotation matrix, concatenated
  ``[R[:, 0], R[:, 1]]`` (``quaternion_to_cont6d_np``).
"""
from __future__ import annotations

import functools
from typing import Callable

import numpy as np
import torch

__all__ = [
    "qmul", "qinv", "qrot", "qbetween", "qnormalize", "qfix",
    "quat_to_matrix", "matrix_to_quat", "quat_to_cont6d", "cont6d_to_matrix", "cont6d_to_quat",
    "qmul_np", "qinv_np", "qrot_np", "qbetween_np", "qnormalize_np", "qfix_np",
    "quat_to_matrix_np", "matrix_to_quat_np", "quat_to_cont6d_np", "cont6d_to_matrix_np",
    "cont6d_to_quat_np",
]

_EPS = 1e-12


def _check_last(x: torch.Tensor, size: int, name: str) -> None:
    if x.shape[-1] != size:
        raise ValueError(f"{name} must have last dimension {size}, got shape {tuple(x.shape)}")


def _cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Broadcasting cross product over the last dimension (size 3)."""
    a, b = torch.broadcast_tensors(a, b)
    return torch.linalg.cross(a, b, dim=-1)


# --------------------------------------------------------------------------- torch versions
def qinv(q: torch.Tensor) -> torch.Tensor:
    """Conjugate ``(w, -x, -y, -z)``; the inverse of a unit quaternion. (..., 4) -> (..., 4)."""
    _check_last(q, 4, "q")
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def qmul(q: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``q ⊗ r``. (..., 4) x (..., 4) -> (..., 4), broadcasting."""
    _check_last(q, 4, "q")
    _check_last(r, 4, "r")
    q0, q1, q2, q3 = q.unbind(-1)
    r0, r1, r2, r3 = r.unbind(-1)
    return torch.stack(
        (
            q0 * r0 - q1 * r1 - q2 * r2 - q3 * r3,
            q0 * r1 + q1 * r0 + q2 * r3 - q3 * r2,
            q0 * r2 - q1 * r3 + q2 * r0 + q3 * r1,
            q0 * r3 + q1 * r2 - q2 * r1 + q3 * r0,
        ),
        dim=-1,
    )


def qrot(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4), broadcasting."""
    _check_last(q, 4, "q")
    _check_last(v, 3, "v")
    u = q[..., 1:]
    uv = _cross(u, v)
    uuv = _cross(u, uv)
    return v + 2.0 * (q[..., :1] * uv + uuv)


def qnormalize(q: torch.Tensor) -> torch.Tensor:
    """Scale quaternions to unit length. (..., 4) -> (..., 4)."""
    _check_last(q, 4, "q")
    return q / torch.linalg.norm(q, dim=-1, keepdim=True)


def qbetween(v0: torch.Tensor, v1: torch.Tensor) -> torch.Tensor:
    """Shortest-arc unit quaternion rotating direction ``v0`` onto ``v1``. (..., 3) -> (..., 4).

    Same formula as HumanML3D (``w = |v0||v1| + v0·v1``, ``xyz = v0 × v1``). HumanML3D returns
    NaN for exactly opposite vectors; we return a half turn about an axis orthogonal to ``v0``.
    """
    _check_last(v0, 3, "v0")
    _check_last(v1, 3, "v1")
    v0, v1 = torch.broadcast_tensors(v0, v1)
    xyz = _cross(v0, v1)
    w = torch.sqrt((v0 ** 2).sum(-1, keepdim=True) * (v1 ** 2).sum(-1, keepdim=True)) + (
        v0 * v1
    ).sum(-1, keepdim=True)
    q = torch.cat([w, xyz], dim=-1)
    norm = torch.linalg.norm(q, dim=-1, keepdim=True)
    scale = torch.sqrt((v0 ** 2).sum(-1, keepdim=True) * (v1 ** 2).sum(-1, keepdim=True))
    degenerate = norm <= 1e-9 * torch.clamp(scale, min=_EPS)
    if bool(degenerate.any()):
        # Antiparallel: rotate by pi about (v0 × x) or, if v0 ∥ x, about (v0 × y).
        ex = v0.new_tensor([1.0, 0.0, 0.0]).expand_as(v0)
        ey = v0.new_tensor([0.0, 1.0, 0.0]).expand_as(v0)
        axis = _cross(v0, ex)
        small = torch.linalg.norm(axis, dim=-1, keepdim=True) <= 1e-6 * torch.linalg.norm(
            v0, dim=-1, keepdim=True
        )
        axis = torch.where(small, _cross(v0, ey), axis)
        alt = torch.cat([torch.zeros_like(w), axis], dim=-1)
        q = torch.where(degenerate, alt, q)
        norm = torch.linalg.norm(q, dim=-1, keepdim=True)
    return q / norm


def qfix(q: torch.Tensor) -> torch.Tensor:
    """Flip signs along time (dim 0) so consecutive quaternions have a non-negative dot product.

    (T, ..., 4) -> (T, ..., 4). Same rotations; makes ``q[t+1] ⊗ q[t]⁻¹`` continuous, which
    the root angular velocity (arcsin of its y) relies on. HumanML3D's ``qfix``.
    """
    _check_last(q, 4, "q")
    if q.shape[0] < 2:
        return q.clone()
    dots = (q[1:] * q[:-1]).sum(-1)
    flips = torch.cumsum((dots < 0).to(torch.int64), dim=0) % 2
    sign = torch.cat([torch.ones_like(flips[:1]), 1 - 2 * flips], dim=0).to(q.dtype)
    return q * sign[..., None]


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of (not necessarily unit) quaternions. (..., 4) -> (..., 3, 3)."""
    _check_last(q, 4, "q")
    r, i, j, k = q.unbind(-1)
    two_s = 2.0 / (q * q).sum(-1)
    o = torch.stack(
        (
            1 - two_s * (j * j + k * k), two_s * (i * j - k * r), two_s * (i * k + j * r),
            two_s * (i * j + k * r), 1 - two_s * (i * i + k * k), two_s * (j * k - i * r),
            two_s * (i * k - j * r), two_s * (j * k + i * r), 1 - two_s * (i * i + j * j),
        ),
        dim=-1,
    )
    return o.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(m: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (w >= 0) of rotation matrices. (..., 3, 3) -> (..., 4).

    Picks, per matrix, the best-conditioned of the four candidate formulas (Shepperd's
    method), so it is accurate for every rotation, including half turns.
    """
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"m must have trailing shape (3, 3), got {tuple(m.shape)}")
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    q_abs = torch.sqrt(
        torch.clamp(
            torch.stack(
                (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22),
                dim=-1,
            ),
            min=0.0,
        )
    )
    cands = torch.stack(
        (
            torch.stack((q_abs[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01), dim=-1),
            torch.stack((m21 - m12, q_abs[..., 1] ** 2, m10 + m01, m02 + m20), dim=-1),
            torch.stack((m02 - m20, m10 + m01, q_abs[..., 2] ** 2, m12 + m21), dim=-1),
            torch.stack((m10 - m01, m20 + m02, m21 + m12, q_abs[..., 3] ** 2), dim=-1),
        ),
        dim=-2,
    )  # (..., 4 candidates, 4)
    cands = cands / (2.0 * torch.clamp(q_abs[..., None], min=0.1))
    best = q_abs.argmax(dim=-1)
    q = torch.gather(cands, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    q = torch.where(q[..., :1] < 0, -q, q)
    return qnormalize(q)


def quat_to_cont6d(q: torch.Tensor) -> torch.Tensor:
    """HumanML3D 6-D rotation: first two matrix columns ``[R[:,0], R[:,1]]``. (..., 4) -> (..., 6)."""
    m = quat_to_matrix(q)
    return torch.cat([m[..., 0], m[..., 1]], dim=-1)


def cont6d_to_matrix(c: torch.Tensor) -> torch.Tensor:
    """Gram-Schmidt the two stored columns back into a rotation matrix. (..., 6) -> (..., 3, 3)."""
    _check_last(c, 6, "cont6d")
    x = c[..., 0:3] / torch.linalg.norm(c[..., 0:3], dim=-1, keepdim=True)
    z = _cross(x, c[..., 3:6])
    z = z / torch.linalg.norm(z, dim=-1, keepdim=True)
    y = _cross(z, x)
    return torch.stack([x, y, z], dim=-1)


def cont6d_to_quat(c: torch.Tensor) -> torch.Tensor:
    """6-D rotation -> unit quaternion (w >= 0). (..., 6) -> (..., 4)."""
    return matrix_to_quat(cont6d_to_matrix(c))


# --------------------------------------------------------------------------- numpy versions
def _numpy_twin(fn: Callable[..., torch.Tensor]) -> Callable[..., np.ndarray]:
    """Wrap a torch function so it takes and returns numpy arrays (float64 kept, else float32)."""

    @functools.wraps(fn)
    def wrapper(*arrays: np.ndarray) -> np.ndarray:
        tensors = []
        for a in arrays:
            a = np.asarray(a)
            dtype = np.float64 if a.dtype == np.float64 else np.float32
            tensors.append(torch.from_numpy(np.ascontiguousarray(a, dtype=dtype)))
        if len({t.dtype for t in tensors}) > 1:
            tensors = [t.double() for t in tensors]
        with torch.no_grad():
            return fn(*tensors).numpy()

    wrapper.__name__ = fn.__name__ + "_np"
    wrapper.__qualname__ = wrapper.__name__
    wrapper.__doc__ = f"numpy version of :func:`{fn.__name__}`.\n\n{fn.__doc__}"
    return wrapper


qinv_np = _numpy_twin(qinv)
qmul_np = _numpy_twin(qmul)
qrot_np = _numpy_twin(qrot)
qnormalize_np = _numpy_twin(qnormalize)
qbetween_np = _numpy_twin(qbetween)
qfix_np = _numpy_twin(qfix)
quat_to_matrix_np = _numpy_twin(quat_to_matrix)
matrix_to_quat_np = _numpy_twin(matrix_to_quat)
quat_to_cont6d_np = _numpy_twin(quat_to_cont6d)
cont6d_to_matrix_np = _numpy_twin(cont6d_to_matrix)
cont6d_to_quat_np = _numpy_twin(cont6d_to_quat)
