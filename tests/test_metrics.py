"""Known-answer tests of omni.eval.metrics (spec §6)."""
from __future__ import annotations

import numpy as np
import pytest

from omni.eval import metrics as M
from omni.motion.skeleton import JOINT_INDEX


def _standing(n: int = 1, t: int = 10) -> np.ndarray:
    """Joints [n, t, 22, 3]: everything 1 m up and static, feet in the air (no contact)."""
    j = np.zeros((n, t, 22, 3))
    j[..., 1] = 1.0
    return j


# ----------------------------------------------------------------------------- control
def test_motion_equal_to_control_has_zero_errors():
    rng = np.random.default_rng(0)
    joints = rng.normal(size=(4, 30, 22, 3))
    mask = rng.random((4, 30, 22, 3)) < 0.1
    mask[:, 0, 0, :] = True  # every sample has at least one key
    err = M.keyframe_errors(joints, joints.copy(), mask)
    assert err.shape == (4, 30, 22)
    assert np.all(err == 0)
    out = M.control_metrics(joints, joints.copy(), mask)
    assert out == {k: 0.0 for k in M.CONTROL_METRIC_NAMES}


def test_control_metrics_known_answer_and_per_sample_average():
    joints = _standing(2, 8)
    target = joints.copy()
    mask = np.zeros_like(joints, dtype=bool)
    lw, rw = JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]
    # sample 0: two keys, one 0.3 m off, one exact
    mask[0, 2, lw] = True
    mask[0, 5, rw] = True
    target[0, 2, lw, 0] += 0.3
    # sample 1: one key, 0.6 m off
    mask[1, 3, 0] = True
    target[1, 3, 0, 2] -= 0.6
    per = M.control_metrics_per_sample(joints, target, mask)
    np.testing.assert_allclose(per[0], [1.0, 0.0, 0.5, 0.0, 0.15])
    np.testing.assert_allclose(per[1], [1.0, 1.0, 1.0, 1.0, 0.6])
    out = M.control_metrics(joints, target, mask)
    assert out["traj_fail_20cm"] == pytest.approx(1.0)
    assert out["traj_fail_50cm"] == pytest.approx(0.5)
    assert out["kps_fail_20cm"] == pytest.approx(0.75)
    assert out["kps_fail_50cm"] == pytest.approx(0.5)
    assert out["avg_err"] == pytest.approx((0.15 + 0.6) / 2)


def test_per_axis_mask_ignores_uncontrolled_axes():
    joints = _standing(1, 4)
    target = joints.copy()
    target[0, 1, 0] += [0.3, 0.0, 0.4]  # 0.5 m away in x-z, exact in y
    mask = np.zeros_like(joints, dtype=bool)
    mask[0, 1, 0, 1] = True  # only the height is controlled
    assert M.control_metrics(joints, target, mask)["avg_err"] == 0.0
    mask[0, 1, 0, :] = [True, False, True]
    err = M.keyframe_errors(joints, target, mask)
    assert err[0, 1, 0] == pytest.approx(0.5)
    assert err.sum() == pytest.approx(0.5)


def test_control_validation():
    j = _standing(1, 4)
    with pytest.raises(ValueError, match="joints"):
        M.keyframe_errors(j[..., :2], j, np.zeros_like(j, dtype=bool))
    with pytest.raises(ValueError, match="target"):
        M.keyframe_errors(j, j[:, :3], np.zeros_like(j, dtype=bool))
    with pytest.raises(ValueError, match="mask"):
        M.keyframe_errors(j, j, np.zeros_like(j))  # float mask
    with pytest.raises(ValueError, match="mask"):
        M.keyframe_errors(j, j, np.zeros((1, 4, 22, 1), dtype=bool))
    with pytest.raises(ValueError, match="no controlled joint-frame"):
        M.control_metrics(j, j, np.zeros_like(j, dtype=bool))


# ----------------------------------------------------------------------------- skating
def _sliding_left_foot(speed: float, t: int = 10, lift_from: int | None = None) -> np.ndarray:
    """Left foot 1 cm above the floor sliding along x at ``speed`` m/s (20 fps)."""
    j = _standing(1, t)
    lf = JOINT_INDEX["left_foot"]
    j[0, :, lf, 0] = np.arange(t) * speed / 20.0
    j[0, :, lf, 1] = 0.01
    if lift_from is not None:
        j[0, lift_from:, lf, 1] = 0.2
    return j


def test_skating_sliding_foot_known_answers():
    # 1 m/s, contact only for frames 0..4 -> pairs 0..3 skate (box averages 0.6, 0.8, 1, 1 > 0.5)
    assert M.foot_skating_ratio(_sliding_left_foot(1.0, lift_from=5))[0] == pytest.approx(4 / 9)
    # always in contact -> all 9 pairs skate
    assert M.foot_skating_ratio(_sliding_left_foot(1.0))[0] == pytest.approx(1.0)
    # 0.6 m/s: the zero-padded 5-frame average is 0.36, 0.48 on pairs 0, 1 -> only pairs 2, 3
    assert M.foot_skating_ratio(_sliding_left_foot(0.6, lift_from=5))[0] == pytest.approx(2 / 9)
    # too slow, or not touching the floor: no skating
    assert M.foot_skating_ratio(_sliding_left_foot(0.4))[0] == 0.0
    assert M.foot_skating_ratio(_standing())[0] == 0.0


def test_skating_respects_lengths_and_right_foot():
    j = _sliding_left_foot(1.0)
    # 5 frames -> 4 pairs, all in contact and fast: ratio 1 (vs 1.0 with all frames too)
    assert M.foot_skating_ratio(j, lengths=[5])[0] == pytest.approx(1.0)
    # lift the foot after frame 5: the crop of 5 frames still skates fully, the whole clip 4/9
    j2 = _sliding_left_foot(1.0, lift_from=5)
    both = np.concatenate([j2, j2])
    np.testing.assert_allclose(M.foot_skating_ratio(both, lengths=[5, 10]), [1.0, 4 / 9])
    # the right foot sliding counts too, and both feet sliding counts once (OR)
    rf, lf = JOINT_INDEX["right_foot"], JOINT_INDEX["left_foot"]
    j3 = _sliding_left_foot(1.0, lift_from=5)
    j3[0, :, rf] = j3[0, :, lf]
    assert M.foot_skating_ratio(j3)[0] == pytest.approx(4 / 9)


def test_skating_validation():
    with pytest.raises(ValueError, match="lengths"):
        M.foot_skating_ratio(_standing(2, 10), lengths=[5])
    with pytest.raises(ValueError, match="lengths"):
        M.foot_skating_ratio(_standing(1, 10), lengths=[11])
    with pytest.raises(ValueError, match="joints"):
        M.foot_skating_ratio(np.zeros((10, 22, 3)))


# ----------------------------------------------------------------------------- FID
def test_fid_of_set_with_itself_is_zero():
    emb = np.random.default_rng(1).normal(size=(300, 16))
    assert abs(M.fid(emb, emb)) < 1e-6


def test_fid_of_shifted_gaussians_is_squared_shift():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(4000, 8))
    delta = np.array([1.0, -2.0, 0.5, 0, 0, 0, 0, 3.0])
    # the same cloud shifted: exactly |delta|^2
    assert M.fid(a, a + delta) == pytest.approx(float(delta @ delta), rel=1e-6)
    # an independent draw: approximately, up to sampling noise
    b = rng.normal(size=(4000, 8)) + delta
    assert M.fid(a, b) == pytest.approx(float(delta @ delta), abs=0.15)


def test_frechet_distance_diagonal_closed_form():
    mu1, mu2 = np.array([0.0, 1.0]), np.array([2.0, 1.0])
    s1, s2 = np.diag([1.0, 4.0]), np.diag([9.0, 1.0])
    # |dmu|^2 + sum (s1 + s2 - 2 sqrt(s1 s2)) = 4 + (1 + 9 - 6) + (4 + 1 - 4) = 9
    assert M.frechet_distance(mu1, s1, mu2, s2) == pytest.approx(9.0)
    with pytest.raises(ValueError, match="mu2"):
        M.frechet_distance(mu1, s1, np.zeros(3), s2)
    with pytest.raises(ValueError, match="sigma"):
        M.frechet_distance(mu1, s1, mu2, np.eye(3))


def test_fid_singular_covariance_uses_eps_fallback():
    # fewer samples than dimensions: singular covariances, still a finite, ~0 distance
    emb = np.random.default_rng(3).normal(size=(5, 32))
    assert np.isfinite(M.fid(emb, emb))
    assert abs(M.fid(emb, emb)) < 1e-2
    with pytest.raises(ValueError, match="emb_b"):
        M.fid(emb, emb[:, :4])
    with pytest.raises(ValueError, match="emb_a"):
        M.fid(emb[:1], emb)


# ----------------------------------------------------------------------------- matching
def test_r_precision_and_matching_of_aligned_embeddings():
    emb = np.random.default_rng(4).normal(size=(64, 12)) * 5
    np.testing.assert_allclose(M.r_precision(emb, emb.copy()), [1.0, 1.0, 1.0])
    assert M.matching_score(emb, emb.copy()) == pytest.approx(0.0, abs=1e-6)
    offset = np.zeros(12)
    offset[3] = 2.0
    assert M.matching_score(emb, emb + offset) == pytest.approx(2.0, abs=1e-6)


def test_r_precision_known_ranking():
    # 1-D: texts at 0, 10, 30; motions at 4, 20, 31 -> text 0: own motion (4) nearest (top1);
    # text 1 (10): distances 6, 10, 21 -> own motion 2nd (top2); text 2 (30): 26, 10, 1 -> top1.
    text = np.array([[0.0], [10.0], [30.0]])
    motion = np.array([[4.0], [20.0], [31.0]])
    np.testing.assert_allclose(M.r_precision(text, motion), [2 / 3, 1.0, 1.0])
    assert M.matching_score(text, motion) == pytest.approx((4 + 10 + 1) / 3)


def test_r_precision_uses_full_batches_only():
    # 40 rows with batch 32: only the first 32 count (drop_last); the last 8 are shuffled garbage
    rng = np.random.default_rng(5)
    emb = rng.normal(size=(40, 6)) * 10
    motion = emb.copy()
    motion[32:] = motion[32:][::-1]
    np.testing.assert_allclose(M.r_precision(emb, motion, batch=32), [1, 1, 1])
    assert M.r_precision(emb, motion, batch=40)[0] < 1.0


def test_matching_validation():
    a = np.zeros((4, 3))
    with pytest.raises(ValueError, match="motion_emb"):
        M.r_precision(a, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="top_k"):
        M.r_precision(a, a, top_k=0)


def test_diversity():
    assert M.diversity(np.ones((50, 4)), times=10) == 0.0
    emb = np.random.default_rng(6).normal(size=(5000, 256))
    d = M.diversity(emb, times=300, seed=1)
    assert d == pytest.approx(np.sqrt(2 * 256), rel=0.02)  # E|x-y| for N(0, I) pairs
    assert d == M.diversity(emb, times=300, seed=1)
    with pytest.raises(ValueError, match="times"):
        M.diversity(np.zeros((300, 4)), times=300)
