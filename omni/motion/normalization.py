"""Feature statistics (Mean/Std) and hint statistics (Mean_raw/Std_raw) (spec §1.5).

* :class:`FeatureNorm` normalises 263-d features: ``x = (f - Mean) / Std``.
* :class:`HintNorm` normalises global joint positions (22 x 3) for the control signal.
* :func:`compute_feature_stats` reproduces HumanML3D ``cal_mean_variance.ipynb``: per-dimension
  mean, and per-dimension std replaced by its **group mean** within each of the 7 feature groups
  (so Std takes 7 distinct values). ``feat_bias`` divides the root groups (rot vel, linear vel,
  root y) and the foot contacts, as T2M's ``Text2MotionDataset`` does with ``opt.feat_bias``:

  - ``feat_bias=1`` (default): HumanML3D ``Std.npy`` (the notebook divides every group by 1.0),
    used for the model, sampling and guidance.
  - ``feat_bias=25``: the evaluator's ``t2m_std.npy`` convention. Measured on the reference files:
    t2m_std / Std ≈ 1/24.9, 1/25.0, 1/25.1, 1/25.3 on those four groups and ≈ 1.00 on ric, rot6d
    and local velocity (the residual is the slightly different data they were computed on).

* :func:`compute_hint_stats`: no script in OmniControl computes ``Mean_raw/Std_raw``; we define
  them as the per-coordinate mean and (population) std of global joint positions over every frame
  of every clip, in the representation's frame (each clip starts at the xz origin facing +z;
  the official pelvis mean is (0.0004, 0.939, 0.314), std (0.525, 0.154, 0.926)).
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, TypeVar

import numpy as np
import torch

from . import skeleton as sk

__all__ = ["FeatureNorm", "HintNorm", "compute_feature_stats", "compute_hint_stats"]

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)

# Groups divided by feat_bias in the T2M convention (root_rot_vel, root_lin_vel, root_y, contacts).
_BIASED_GROUPS = ("root_rot_vel", "root_lin_vel", "root_y", "foot_contact")


def _check_stat(arr: np.ndarray, name: str, shape: tuple[int, ...], positive: bool) -> np.ndarray:
    arr = np.asarray(arr)
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    if arr.size == int(np.prod(shape)) and arr.shape != shape:
        arr = arr.reshape(shape)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")
    if positive and (arr <= 0).any():
        idx = np.unravel_index(int(np.argmax(arr <= 0)), shape)
        raise ValueError(f"{name} must be > 0 everywhere; entry {tuple(int(i) for i in idx)} is {arr[idx]}")
    # A private float32 copy; treat it as immutable (torch copies of it are cached per device).
    return arr.astype(np.float32)


def _load(path: Path, name: str) -> np.ndarray:
    file = path / name
    if not file.is_file():
        raise ValueError(f"statistics file {file} not found")
    try:
        return np.load(file, allow_pickle=False)
    except Exception as exc:  # corrupt/truncated .npy
        raise ValueError(f"cannot read statistics file {file}: {exc}") from exc


class _AffineNorm:
    """Shared ``(x - mean) / std`` for numpy or torch, following the input's dtype and device."""

    _shape: tuple[int, ...]
    mean: np.ndarray
    std: np.ndarray

    def _stats_like(self, x: ArrayT) -> tuple[ArrayT, ArrayT]:
        if isinstance(x, torch.Tensor):
            dtype = x.dtype if torch.is_floating_point(x) else torch.float32
            # Cached per (dtype, device): guidance normalises every iteration, and a fresh
            # host-to-device copy each time would dominate on GPU.
            cache = self.__dict__.setdefault("_tensor_cache", {})
            key = (dtype, x.device)
            if key not in cache:
                cache[key] = tuple(
                    torch.from_numpy(a.copy()).to(device=x.device, dtype=dtype) for a in (self.mean, self.std)
                )
            return cache[key]
        if isinstance(x, np.ndarray):
            dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.float32
            return self.mean.astype(dtype), self.std.astype(dtype)
        raise ValueError(f"input must be a numpy array or torch tensor, got {type(x).__name__}")

    def _check_input(self, x: ArrayT, what: str) -> None:
        nd = len(self._shape)
        if not isinstance(x, (np.ndarray, torch.Tensor)):
            raise ValueError(f"{what} must be a numpy array or torch tensor, got {type(x).__name__}")
        if tuple(x.shape[-nd:]) != self._shape:
            raise ValueError(f"{what} must have trailing shape {self._shape}, got {tuple(x.shape)}")

    def normalize(self, x: ArrayT) -> ArrayT:
        """(..., *shape) -> (..., *shape): ``(x - mean) / std``."""
        self._check_input(x, "x")
        mean, std = self._stats_like(x)
        return (x - mean) / std

    def denormalize(self, x: ArrayT) -> ArrayT:
        """(..., *shape) -> (..., *shape): ``x * std + mean``."""
        self._check_input(x, "x")
        mean, std = self._stats_like(x)
        return x * std + mean


class FeatureNorm(_AffineNorm):
    """HumanML3D feature normalisation. mean, std: (263,)."""

    _shape = (sk.FEATURE_DIM,)

    def __init__(self, mean: np.ndarray, std: np.ndarray) -> None:
        self.mean = _check_stat(mean, "mean", self._shape, positive=False)
        self.std = _check_stat(std, "std", self._shape, positive=True)

    @classmethod
    def from_dir(cls, path: str | Path) -> "FeatureNorm":
        """Read ``Mean.npy`` and ``Std.npy`` from a dataset or checkpoint folder."""
        path = Path(path)
        return cls(_load(path, "Mean.npy"), _load(path, "Std.npy"))

    def save(self, path: str | Path) -> None:
        """Write ``Mean.npy`` / ``Std.npy`` (float32) into ``path``."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        np.save(path / "Mean.npy", self.mean)
        np.save(path / "Std.npy", self.std)


class HintNorm(_AffineNorm):
    """Normalisation of global joint positions for hints. mean_raw, std_raw: (22, 3) or (66,)."""

    _shape = (sk.NUM_JOINTS, 3)

    def __init__(self, mean_raw: np.ndarray, std_raw: np.ndarray) -> None:
        self.mean = _check_stat(mean_raw, "mean_raw", self._shape, positive=False)
        self.std = _check_stat(std_raw, "std_raw", self._shape, positive=True)

    @classmethod
    def from_dir(cls, path: str | Path) -> "HintNorm":
        """Read ``Mean_raw.npy`` and ``Std_raw.npy`` (66,) from a dataset or checkpoint folder."""
        path = Path(path)
        return cls(_load(path, "Mean_raw.npy"), _load(path, "Std_raw.npy"))

    def save(self, path: str | Path) -> None:
        """Write ``Mean_raw.npy`` / ``Std_raw.npy`` as (66,) float32, the official layout."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        np.save(path / "Mean_raw.npy", self.mean.reshape(-1))
        np.save(path / "Std_raw.npy", self.std.reshape(-1))


def _stack(arrays: Iterable[np.ndarray], name: str, trailing: tuple[int, ...]) -> np.ndarray:
    arrays = list(arrays)
    if not arrays:
        raise ValueError(f"{name} is empty")
    for i, a in enumerate(arrays):
        a = np.asarray(a)
        if a.ndim != 1 + len(trailing) or a.shape[1:] != trailing or a.shape[0] == 0:
            raise ValueError(f"{name}[{i}] must have shape (T>0, {', '.join(map(str, trailing))}), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"{name}[{i}] contains NaN or inf")
    return np.concatenate([np.asarray(a, dtype=np.float64) for a in arrays], axis=0)


def compute_feature_stats(
    features_list: Iterable[np.ndarray], feat_bias: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and group-averaged Std over all frames of all clips. list of (T_i, 263) -> ((263,), (263,)).

    HumanML3D ``mean_variance``: ``Std[g] = Std[g].mean() / b`` for each group g of
    ``skeleton.FEATURE_GROUPS``, with ``b = feat_bias`` for the root and contact groups and 1 for
    ric / rot6d / local velocity. ``feat_bias=1`` gives ``Std.npy``, ``25`` the T2M evaluator's.
    Raises ValueError if a group has zero spread (the std would divide by zero).
    """
    if not (isinstance(feat_bias, (int, float)) and np.isfinite(feat_bias) and feat_bias > 0):
        raise ValueError(f"feat_bias must be a positive number, got {feat_bias!r}")
    data = _stack(features_list, "features_list", (sk.FEATURE_DIM,))
    mean = data.mean(axis=0)
    std = data.std(axis=0)
    for name, sl in sk.FEATURE_GROUPS:
        value = std[sl].mean()
        if value <= 0:
            raise ValueError(f"feature group {name} (dims {sl.start}:{sl.stop}) has zero std")
        std[sl] = value / (feat_bias if name in _BIASED_GROUPS else 1.0)
    return mean.astype(np.float32), std.astype(np.float32)


def compute_hint_stats(joints_list: Iterable[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-coordinate mean and std of global joints over all frames. list of (T_i, 22, 3) -> ((22, 3), (22, 3)).

    Raises ValueError if any coordinate has zero std.
    """
    data = _stack(joints_list, "joints_list", (sk.NUM_JOINTS, 3))
    mean = data.mean(axis=0)
    std = data.std(axis=0)
    if (std <= 0).any():
        j, c = np.argwhere(std <= 0)[0]
        raise ValueError(f"joint {sk.JOINT_NAMES[j]} coordinate {'xyz'[c]} has zero std")
    return mean.astype(np.float32), std.astype(np.float32)
