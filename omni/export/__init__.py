"""Exporters: the GLB rig (``omni.export.glb``, body in ``omni.export.body_mesh``), MP4 / GIF renders
(``omni.export.video``), BVH (re-exported from ``omni.io.bvh``), NPY."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from omni.export.glb import atomic_path, build_gltf, write_glb


def write_npy(path: str | os.PathLike, joints: np.ndarray) -> Path:
    """Save joints (T, 22, 3) or (N, T, 22, 3) float32 metres to ``path`` atomically."""
    arr = np.asarray(joints, dtype=np.float32)
    if arr.ndim not in (3, 4) or arr.shape[-2:] != (22, 3):
        raise ValueError(f"joints must have shape (T, 22, 3) or (N, T, 22, 3), got {arr.shape}")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, arr)
    return Path(path)


__all__ = ["atomic_path", "build_gltf", "write_glb", "write_npy"]
