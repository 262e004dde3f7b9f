"""Evaluation metrics of OmniControl / T2M, as pure numpy functions (spec §6).

Everything here mirrors the official ``data_loaders/humanml/utils/metrics.py`` and
``eval/eval_humanml.py`` numerically, but with our conventions: joints are batch-first
``[N, T, 22, 3]`` in metres (y up) and control masks are explicit booleans ``[N, T, 22, 3]``
(per joint, frame and axis) instead of "zero means uncontrolled".
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy import linalg
from scipy.ndimage import uniform_filter1d

from omni.motion.skeleton import FPS, NUM_JOINTS, SKATING_JOINTS

CONTROL_METRIC_NAMES: tuple[str, ...] = (
    "traj_fail_20cm", "traj_fail_50cm", "kps_fail_20cm", "kps_fail_50cm", "avg_err",
)
"""Order of ``calculate_trajectory_error``'s 5-vector; paper: Traj. err = traj_fail_50cm,
Loc. err = kps_fail_50cm, Avg. err = avg_err."""


# ----------------------------------------------------------------------------- validation
def _as_array(x, name: str, ndim: int | None = None, dtype=np.float64) -> np.ndarray:
    """Convert ``x`` (numpy, torch or nested lists) to an ndarray, checking dimensionality."""
    if hasattr(x, "detach"):  # torch tensors without importing torch here
        x = x.detach().cpu().numpy()
    try:
        arr = np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: cannot convert to an array ({err})") from None
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name}: expected {ndim} dimensions, got shape {arr.shape}")
    return arr


def _check_joints(x, name: str) -> np.ndarray:
    arr = _as_array(x, name, ndim=4)
    if arr.shape[2:] != (NUM_JOINTS, 3):
        raise ValueError(f"{name}: expected shape [N, T, {NUM_JOINTS}, 3], got {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"{name}: empty array of shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


def _check_embeddings(x, name: str, min_rows: int = 1) -> np.ndarray:
    arr = _as_array(x, name, ndim=2)
    if arr.shape[0] < min_rows or arr.shape[1] == 0:
        raise ValueError(f"{name}: expected [N >= {min_rows}, D >= 1] embeddings, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


# ----------------------------------------------------------------------------- control
def keyframe_errors(joints, target, mask) -> np.ndarray:
    """Per joint-frame control error (official ``control_l2``).

    joints, target: [N, T, 22, 3] metres; mask: [N, T, 22, 3] bool (controlled axes).
    Returns err [N, T, 22]: ``‖(joints − target) · mask‖₂`` over the 3 axes, so only the
    controlled axes count and uncontrolled joint-frames are exactly 0.
    """
    joints = _check_joints(joints, "joints")
    target = _check_joints(target, "target")
    if target.shape != joints.shape:
        raise ValueError(f"target: shape {target.shape} does not match joints {joints.shape}")
    mask = _check_mask(mask, joints.shape)
    # Where a target is NaN/garbage outside the mask it must not leak in: use where, not *.
    diff = np.where(mask, joints - target, 0.0)
    return np.linalg.norm(diff, axis=-1)


def _check_mask(mask, shape: tuple[int, ...]) -> np.ndarray:
    if hasattr(mask, "detach"):
        mask = mask.detach().cpu().numpy()
    mask = np.asarray(mask)
    if mask.dtype != np.bool_:
        raise ValueError(f"mask: expected a boolean array, got dtype {mask.dtype}")
    if mask.shape != tuple(shape):
        raise ValueError(f"mask: shape {mask.shape} does not match joints {tuple(shape)}")
    return mask


def trajectory_error(err, key_mask) -> np.ndarray:
    """Official ``calculate_trajectory_error(strict=True)`` for ONE sample.

    err: [T, 22] keyframe errors (0 where uncontrolled); key_mask: [T, 22] bool, the
    controlled joint-frames (a joint-frame counts once however many axes are controlled).
    Returns the 5-vector of ``CONTROL_METRIC_NAMES``.
    """
    err = np.asarray(err, dtype=np.float64)
    key_mask = np.asarray(key_mask, dtype=bool)
    if err.shape != key_mask.shape:
        raise ValueError(f"key_mask: shape {key_mask.shape} does not match err {err.shape}")
    n_keys = int(key_mask.sum())
    if n_keys == 0:
        raise ValueError("mask: a sample has no controlled joint-frame; control metrics are undefined")
    return np.array([
        1.0 - float((err <= 0.2).all()),   # strict: the trajectory fails if ANY key fails
        1.0 - float((err <= 0.5).all()),
        float((err > 0.2).sum()) / n_keys,
        float((err > 0.5).sum()) / n_keys,
        float(err.sum()) / n_keys,
    ])


def control_metrics_per_sample(joints, target, mask) -> np.ndarray:
    """The 5 control metrics for each sample: [N, 5] (columns ``CONTROL_METRIC_NAMES``).

    joints, target: [N, T, 22, 3] metres; mask: [N, T, 22, 3] bool. Every sample needs at
    least one controlled joint-frame (ValueError otherwise).
    """
    err = keyframe_errors(joints, target, mask)
    key_mask = np.asarray(mask).any(-1)
    out = np.empty((err.shape[0], len(CONTROL_METRIC_NAMES)))
    for i in range(err.shape[0]):
        try:
            out[i] = trajectory_error(err[i], key_mask[i])
        except ValueError as e:
            raise ValueError(f"{e} (sample {i})") from None
    return out


def control_metrics(joints, target, mask) -> dict[str, float]:
    """Control metrics averaged over samples, exactly as the official ``evaluate_control``.

    joints, target: [N, T, 22, 3] metres; mask: [N, T, 22, 3] bool.
    Returns ``{traj_fail_20cm, traj_fail_50cm, kps_fail_20cm, kps_fail_50cm, avg_err}``;
    per-sample values (keys counted per sample) are averaged with equal weight.
    """
    per = control_metrics_per_sample(joints, target, mask)
    return {k: float(v) for k, v in zip(CONTROL_METRIC_NAMES, per.mean(axis=0))}


# ----------------------------------------------------------------------------- skating
def foot_skating_ratio(
    joints,
    lengths=None,
    fps: int = FPS,
    height_thresh: float = 0.05,
    vel_thresh: float = 0.5,
) -> np.ndarray:
    """Foot skating ratio per sample (official ``calculate_skating_ratio``).

    joints: [N, T, 22, 3] metres, y up. lengths: optional [N] ints; None uses all T frames
    (the official protocol: all 196 generated frames, padded tail included), otherwise
    frames ``[:lengths[i]]``. For feet 10 and 11: horizontal speed over frame pairs,
    its 5-frame box average (``uniform_filter1d(size=5, mode='constant')``), contact =
    height below ``height_thresh`` at t and t+1; skating = contact ∧ v > vel_thresh ∧
    v̄ > vel_thresh, OR over the feet, divided by the number of frame pairs. Returns [N].
    """
    joints = _check_joints(joints, "joints")
    n, t = joints.shape[:2]
    if fps <= 0:
        raise ValueError(f"fps: must be positive, got {fps}")
    if lengths is None:
        lens = np.full(n, t, dtype=np.int64)
    else:
        lens = _as_array(lengths, "lengths", ndim=1, dtype=np.int64)
        if lens.shape[0] != n:
            raise ValueError(f"lengths: {lens.shape[0]} entries for {n} motions")
        if (lens < 2).any() or (lens > t).any():
            raise ValueError(f"lengths: every length must be in 2..{t}, got {lens.tolist()}")
    if t < 2:
        raise ValueError(f"joints: need at least 2 frames to measure skating, got {t}")
    feet = joints[:, :, list(SKATING_JOINTS), :]  # [N, T, 2, 3]
    ratios = np.empty(n)
    for i in range(n):
        f = feet[i, : lens[i]]  # [L, 2, 3]
        vel = np.linalg.norm(f[1:, :, [0, 2]] - f[:-1, :, [0, 2]], axis=-1) * fps  # [L-1, 2]
        vel_avg = uniform_filter1d(vel, size=5, axis=0, mode="constant", origin=0)
        height = f[:, :, 1]
        contact = (height[:-1] < height_thresh) & (height[1:] < height_thresh)
        skating = contact & (vel > vel_thresh) & (vel_avg > vel_thresh)
        ratios[i] = skating.any(axis=1).sum() / skating.shape[0]
    return ratios


# ----------------------------------------------------------------------------- FID
def activation_stats(emb) -> tuple[np.ndarray, np.ndarray]:
    """Mean [D] and covariance [D, D] (``np.cov(rowvar=False)``) of embeddings emb [N, D], N ≥ 2."""
    emb = _check_embeddings(emb, "emb", min_rows=2)
    return emb.mean(axis=0), np.atleast_2d(np.cov(emb, rowvar=False))


def frechet_distance(mu1, sigma1, mu2, sigma2, eps: float = 1e-6) -> float:
    """Fréchet distance between N(mu1, sigma1) and N(mu2, sigma2) (official code).

    mu*: [D]; sigma*: [D, D]. ``sqrtm(sigma1 @ sigma2)``; when it is not finite (or has a
    large imaginary part, which the official code reports as an error) the product is
    recomputed with ``eps`` added to both diagonals.
    """
    mu1, mu2 = np.atleast_1d(_as_array(mu1, "mu1")), np.atleast_1d(_as_array(mu2, "mu2"))
    s1, s2 = np.atleast_2d(_as_array(sigma1, "sigma1")), np.atleast_2d(_as_array(sigma2, "sigma2"))
    if mu1.ndim != 1 or mu1.shape != mu2.shape:
        raise ValueError(f"mu2: shape {mu2.shape} does not match mu1 {mu1.shape} (both must be [D])")
    d = mu1.shape[0]
    if s1.shape != (d, d) or s2.shape != (d, d):
        raise ValueError(f"sigma1/sigma2: expected [{d}, {d}], got {s1.shape} and {s2.shape}")
    diff = mu1 - mu2
    with warnings.catch_warnings():  # singular products are expected (few samples); handled below
        warnings.simplefilter("ignore", linalg.LinAlgWarning)
        covmean = linalg.sqrtm(s1.dot(s2))
    if not np.isfinite(covmean).all() or (
        np.iscomplexobj(covmean) and not np.allclose(np.diagonal(covmean).imag, 0, atol=1e-3)
    ):
        offset = np.eye(d) * eps
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", linalg.LinAlgWarning)
            covmean = linalg.sqrtm((s1 + offset).dot(s2 + offset))
    if np.iscomplexobj(covmean):
        if not np.allclose(np.diagonal(covmean).imag, 0, atol=1e-3):
            raise ValueError(f"sigma1/sigma2: sqrtm has imaginary component {np.max(np.abs(covmean.imag)):.3g}")
        covmean = covmean.real
    return float(diff.dot(diff) + np.trace(s1) + np.trace(s2) - 2.0 * np.trace(covmean))


def fid(emb_a, emb_b) -> float:
    """FID between two embedding sets emb_a [N, D] and emb_b [M, D] (N, M ≥ 2)."""
    a = _check_embeddings(emb_a, "emb_a", min_rows=2)
    b = _check_embeddings(emb_b, "emb_b", min_rows=2)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"emb_b: dimension {b.shape[1]} does not match emb_a {a.shape[1]}")
    return frechet_distance(*activation_stats(a), *activation_stats(b))


# ----------------------------------------------------------------------------- matching
def euclidean_distance_matrix(a, b) -> np.ndarray:
    """Pairwise Euclidean distances [N, M] between rows of a [N, D] and b [M, D] (official form)."""
    d = -2.0 * a @ b.T + np.sum(a * a, axis=1, keepdims=True) + np.sum(b * b, axis=1)
    return np.sqrt(np.maximum(d, 0.0))  # clip tiny negative round-off that would give NaN


def _matching_batches(text_emb, motion_emb, batch: int):
    t = _check_embeddings(text_emb, "text_emb")
    m = _check_embeddings(motion_emb, "motion_emb")
    if t.shape != m.shape:
        raise ValueError(f"motion_emb: shape {m.shape} does not match text_emb {t.shape}")
    if batch < 1:
        raise ValueError(f"batch: must be >= 1, got {batch}")
    n = t.shape[0]
    # The official loaders use drop_last: only full batches count (one batch when N < batch).
    n_used = n if n < batch else (n // batch) * batch
    for s in range(0, n_used, batch):
        e = min(s + batch, n_used)
        yield euclidean_distance_matrix(t[s:e], m[s:e])


def r_precision(text_emb, motion_emb, top_k: int = 3, batch: int = 32) -> np.ndarray:
    """R-precision top-1..top_k (official ``evaluate_matching_score``).

    text_emb, motion_emb: [N, D], row i of each is a pair. Per batch of ``batch`` rows a
    text-to-motion distance matrix is ranked; returns [top_k], the fraction of texts whose
    own motion is among the k nearest (cumulative in k).
    """
    if top_k < 1:
        raise ValueError(f"top_k: must be >= 1, got {top_k}")
    counts = np.zeros(top_k)
    total = 0
    for dist in _matching_batches(text_emb, motion_emb, batch):
        size = dist.shape[0]
        ranks = np.argsort(dist, axis=1)
        hit = ranks == np.arange(size)[:, None]  # hit[i, r]: own motion at rank r
        cum = np.cumsum(hit, axis=1) > 0
        # k beyond the batch size: the own motion is certainly among all of them.
        cum = np.concatenate([cum, np.ones((size, max(0, top_k - size)), bool)], axis=1)
        counts += cum[:, :top_k].sum(axis=0)
        total += size
    return counts / total


def matching_score(text_emb, motion_emb, batch: int = 32) -> float:
    """Mean distance between paired text and motion embeddings ([N, D] each), per batch as official."""
    total, score = 0, 0.0
    for dist in _matching_batches(text_emb, motion_emb, batch):
        score += float(np.trace(dist))
        total += dist.shape[0]
    return score / total


def diversity(emb, times: int = 300, seed: int | None = 0) -> float:
    """Official ``calculate_diversity``: mean L2 distance of ``times`` random pairs.

    emb: [N, D] with N > times. The two index sets are independent draws without replacement.
    """
    emb = _check_embeddings(emb, "emb")
    if times < 1:
        raise ValueError(f"times: must be >= 1, got {times}")
    if emb.shape[0] <= times:
        raise ValueError(f"emb: diversity with times={times} needs more than {times} samples, got {emb.shape[0]}")
    rng = np.random.default_rng(seed)
    first = rng.choice(emb.shape[0], times, replace=False)
    second = rng.choice(emb.shape[0], times, replace=False)
    return float(np.linalg.norm(emb[first] - emb[second], axis=1).mean())
