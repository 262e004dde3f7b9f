"""The HumanML3D motion core against the official reference arrays (spec §1)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from omni.motion import (
    FEATURE_GROUPS, JOINT_NAMES, MIRROR, PARENTS, RAW_OFFSETS, TARGET_BONE_LENGTHS, TARGET_OFFSETS,
    FeatureNorm, HintNorm, compute_feature_stats, compute_hint_stats, features_to_joints,
    forward_kinematics_np, get_offsets, inverse_kinematics_np, joints_to_features, mirror_joints,
    recover_root,
)
from omni.motion import quaternion as Q


@pytest.fixture(scope="module")
def ref(reference_dir):
    h = reference_dir / "humanml3d"
    return {
        "features": np.load(h / "new_joint_vecs_012314.npy"),
        "joints": np.load(h / "new_joints_012314.npy"),
    }


def _yaw_quat(angle: float) -> np.ndarray:
    return np.array([np.cos(angle / 2), 0.0, np.sin(angle / 2), 0.0])


def _random_quats(n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return Q.qnormalize(torch.randn(n, 4, generator=g, dtype=torch.float64))


# --------------------------------------------------------------------------- features -> joints
def test_features_to_joints_matches_reference_numpy(ref):
    out = features_to_joints(ref["features"])
    assert isinstance(out, np.ndarray) and out.dtype == np.float32 and out.shape == (170, 22, 3)
    assert np.abs(out - ref["joints"]).max() <= 1e-5
    out64 = features_to_joints(ref["features"].astype(np.float64))
    assert out64.dtype == np.float64 and np.abs(out64 - ref["joints"]).max() <= 1e-5


def test_features_to_joints_torch_batched_float64(ref):
    f = torch.from_numpy(ref["features"])
    other = f.clone()
    other[:, 0] += 0.01  # a different trajectory in the same batch
    batch = torch.stack([f, other, f]).double()
    out = features_to_joints(batch)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float64 and out.shape == (3, 170, 22, 3)
    assert (out[0] - torch.from_numpy(ref["joints"]).double()).abs().max() <= 1e-5
    assert torch.allclose(out[1], features_to_joints(other.double()), atol=1e-12)
    assert (out[1] - out[0]).abs().max() > 0.1  # the turned copy really differs
    # extra leading dims work too
    out2 = features_to_joints(batch.float().reshape(3, 1, 170, 263))
    assert out2.shape == (3, 1, 170, 22, 3)


def test_yaw_plane_rotation_is_recover_from_rics_quaternion_product(ref):
    """features_to_joints rotates by the root's yaw as a plane rotation; HumanML3D writes it
    qrot(qinv(r_rot), v). Same product: equal to float64 rounding on the reference clip, with a
    big yaw added so every quadrant is visited; ric_to_joints on dims 0..66 is the same function."""
    from omni.motion.representation import ric_to_joints

    f = torch.from_numpy(ref["features"]).double().clone()
    f[:, 0] += 0.05                                               # ~0.1 rad more turn per frame
    ang = torch.cumsum(torch.cat([torch.zeros(1, dtype=f.dtype), f[:-1, 0]]), 0)   # recover_root_rot_pos
    r_rot = torch.stack([ang.cos(), torch.zeros_like(ang), ang.sin(), torch.zeros_like(ang)], -1)
    vel = torch.zeros(len(f), 3, dtype=f.dtype)
    vel[1:, [0, 2]] = f[:-1, 1:3]
    r_pos = torch.cumsum(Q.qrot(Q.qinv(r_rot), vel), 0)
    r_pos[:, 1] = f[:, 3]
    local = f[:, 4:67].reshape(-1, 21, 3)
    official = Q.qrot(Q.qinv(r_rot)[:, None, :].expand(-1, 21, -1), local)
    official = torch.cat([r_pos[:, None], official + (r_pos * torch.tensor([1.0, 0.0, 1.0]))[:, None]], 1)
    ours = features_to_joints(f)
    assert float((ours - official).abs().max()) < 1e-12
    assert torch.equal(ric_to_joints(f[:, :67]), ours)


def test_recover_root_is_root_joint(ref):
    r_rot, r_pos = recover_root(ref["features"])
    assert r_rot.shape == (170, 4) and r_pos.shape == (170, 3)
    assert np.allclose(r_rot[0], [1, 0, 0, 0]) and np.allclose(np.linalg.norm(r_rot, axis=-1), 1)
    assert np.abs(r_pos - ref["joints"][:, 0]).max() <= 1e-5


def test_features_to_joints_gradient(ref):
    f = torch.from_numpy(ref["features"][:60]).double().requires_grad_(True)
    joints = features_to_joints(f)
    loss = (joints[-1, 20] - torch.tensor([1.0, 1.0, 1.0], dtype=torch.float64)).pow(2).sum()
    loss.backward()
    g = f.grad
    assert torch.all(g[:, 67:] == 0)
    assert g[:-1, 0].abs().sum() > 0 and g[:-1, 1:3].abs().sum() > 0  # root rotation / velocity
    assert g[-1, 4 + 19 * 3 : 4 + 20 * 3].abs().sum() > 0  # left wrist's own ric entries
    # finite-difference check of one entry
    eps = 1e-6
    with torch.no_grad():
        fp, fm = f.detach().clone(), f.detach().clone()
        fp[10, 0] += eps
        fm[10, 0] -= eps
        def L(x):
            return (features_to_joints(x)[-1, 20] - 1.0).pow(2).sum()
        fd = (L(fp) - L(fm)) / (2 * eps)
    assert torch.isclose(g[10, 0], fd, rtol=1e-5, atol=1e-8)


# features_to_joints speed (a 32 x 196-frame batch): benchmarks/bench_kernels.py, not a timed test.


# --------------------------------------------------------------------------- joints -> features
def test_target_offsets_from_reference_clip(ref):
    j0 = ref["joints"][0].astype(np.float64)
    lengths = np.array([0.0] + [np.linalg.norm(j0[i] - j0[PARENTS[i]]) for i in range(1, 22)])
    assert np.abs(lengths - TARGET_BONE_LENGTHS).max() <= 1e-5
    assert np.allclose(np.linalg.norm(TARGET_OFFSETS, axis=-1), TARGET_BONE_LENGTHS)
    assert np.allclose(TARGET_OFFSETS, RAW_OFFSETS * TARGET_BONE_LENGTHS[:, None])


def test_joints_to_features_matches_reference(ref):
    feats = joints_to_features(ref["joints"])
    assert feats.shape == (169, 263) and feats.dtype == np.float32
    diff = np.abs(feats[:100] - ref["features"][:100])
    assert diff.max() <= 1e-4, f"max diff {diff.max()} at dim {diff.max(0).argmax()}"
    assert np.array_equal(feats[:100, 259:], ref["features"][:100, 259:])
    assert abs(feats[0, 0] - 0.10637) < 1e-4  # the frame-0 identity-root quirk is reproduced


def test_joints_to_features_invariant_to_pose_of_input(ref):
    """Origin, heading and skeleton scale of the input are normalised away."""
    j = ref["joints"][:80].astype(np.float64)
    q = np.broadcast_to(_yaw_quat(1.1), j.shape[:-1] + (4,))
    moved = Q.qrot_np(q, j) * 1.3 + np.array([2.0, 0.5, -3.0])
    a, b = joints_to_features(j), joints_to_features(moved)
    assert np.abs(a - b).max() <= 1e-4


def test_round_trip_features_joints_features(ref):
    j1 = features_to_joints(ref["features"].astype(np.float64))
    f2 = joints_to_features(j1)
    j2 = features_to_joints(f2.astype(np.float64))
    # the representation is self-consistent: joints survive even where the smoothed yaw differs
    assert np.abs(j2 - j1[:169]).max() <= 1e-4
    assert np.abs(f2[:100] - ref["features"][:100]).max() <= 1e-4


def test_ik_fk_round_trip(ref):
    j = ref["joints"][:50].astype(np.float64)
    for smooth in (False, True):
        quats = inverse_kinematics_np(j, smooth_forward=smooth)
        assert quats.shape == (50, 22, 4)
        assert np.allclose(np.linalg.norm(quats, axis=-1), 1.0)
        assert np.allclose(quats[0, 0], [1, 0, 0, 0])  # frame-0 identity root
        rebuilt = forward_kinematics_np(quats, j[:, 0], get_offsets(j[0]))
        assert np.abs(rebuilt - j).max() <= 1e-5


def test_mirror_joints(ref):
    j = ref["joints"]
    m = mirror_joints(j)
    assert m.shape == j.shape
    assert np.allclose(mirror_joints(m), j)
    li, ri = JOINT_NAMES.index("left_wrist"), JOINT_NAMES.index("right_wrist")
    assert MIRROR[li] == ri
    assert np.allclose(m[:, li], j[:, ri] * np.array([-1, 1, 1]))
    mt = mirror_joints(torch.from_numpy(j))
    assert isinstance(mt, torch.Tensor) and np.allclose(mt.numpy(), m)
    # The mirrored motion encodes as the mirror image: the turns change sign and the decoded
    # joints are the mirrored ones. Not exact, because retargeting to the (slightly asymmetric)
    # target skeleton swaps which leg sets the scale and which hip/shoulder lengths set facing.
    fm, f = joints_to_features(m[:60]), joints_to_features(j[:60])
    assert abs(f[1:, 0].sum()) > 1.0  # this clip really turns
    assert abs(fm[1:, 0].sum() + f[1:, 0].sum()) < 0.03
    assert np.abs(fm[:, 3] - f[:, 3]).max() < 0.005
    assert np.abs(mirror_joints(features_to_joints(f)) - features_to_joints(fm)).max() < 0.06


# --------------------------------------------------------------------------- quaternions
def test_quaternion_identities():
    q, r = _random_quats(64, 1), _random_quats(64, 2)
    v = torch.randn(64, 3, dtype=torch.float64)
    m = Q.quat_to_matrix(q)
    assert torch.allclose(Q.qrot(q, v), (m @ v[..., None])[..., 0], atol=1e-12)
    assert torch.allclose(Q.qrot(Q.qinv(q), Q.qrot(q, v)), v, atol=1e-12)
    assert torch.allclose(Q.qmul(q, Q.qinv(q)), torch.tensor([1.0, 0, 0, 0], dtype=torch.float64).expand(64, 4), atol=1e-12)
    assert torch.allclose(Q.quat_to_matrix(Q.qmul(q, r)), m @ Q.quat_to_matrix(r), atol=1e-12)
    assert torch.allclose(Q.qrot(Q.qmul(q, r), v), Q.qrot(q, Q.qrot(r, v)), atol=1e-12)
    # a yaw quaternion turns +z towards +x (HumanML3D: y up, right-handed)
    yaw = torch.from_numpy(_yaw_quat(np.pi / 2))
    assert torch.allclose(Q.qrot(yaw, torch.tensor([0.0, 0, 1], dtype=torch.float64)), torch.tensor([1.0, 0, 0], dtype=torch.float64), atol=1e-12)


def test_qbetween_maps_a_to_b():
    g = torch.Generator().manual_seed(3)
    a = torch.randn(100, 3, generator=g, dtype=torch.float64)
    b = torch.randn(100, 3, generator=g, dtype=torch.float64)
    b[0] = -a[0] * 2.0  # antiparallel
    b[1] = a[1] * 0.5  # parallel
    a[2], b[2] = torch.tensor([1.0, 0, 0]), torch.tensor([-1.0, 0, 0])  # antiparallel along x
    q = Q.qbetween(a, b)
    assert torch.isfinite(q).all()
    assert torch.allclose(torch.linalg.norm(q, dim=-1), torch.ones(100, dtype=torch.float64))
    an, bn = a / a.norm(dim=-1, keepdim=True), b / b.norm(dim=-1, keepdim=True)
    assert torch.allclose(Q.qrot(q, an), bn, atol=1e-10)
    assert np.allclose(Q.qbetween_np(a.numpy(), b.numpy()), q.numpy())


def test_cont6d_and_matrix_round_trips():
    q = _random_quats(200, 4)
    c = Q.quat_to_cont6d(q)
    m = Q.quat_to_matrix(q)
    assert torch.allclose(c, torch.cat([m[..., 0], m[..., 1]], -1))  # first two COLUMNS
    assert torch.allclose(Q.cont6d_to_matrix(c), m, atol=1e-12)
    back = Q.cont6d_to_quat(c)
    assert torch.allclose(back * torch.sign(back[:, :1]), q * torch.sign(q[:, :1]), atol=1e-10)
    half_turns = torch.tensor([[0.0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0.6, 0.8, 0]], dtype=torch.float64)
    assert torch.allclose(Q.quat_to_matrix(Q.matrix_to_quat(Q.quat_to_matrix(half_turns))), Q.quat_to_matrix(half_turns), atol=1e-12)
    # numpy twins agree with torch and keep float64
    cn = Q.quat_to_cont6d_np(q.numpy())
    assert cn.dtype == np.float64 and np.allclose(cn, c.numpy())
    assert np.allclose(Q.cont6d_to_matrix_np(cn), m.numpy())


def test_qfix_makes_sequence_continuous():
    q = _random_quats(1, 5).expand(30, 1, 4).clone()
    q = q + 0.01 * torch.randn(30, 1, 4, dtype=torch.float64)
    flipped = q * torch.where(torch.rand(30, 1, 1) < 0.5, -1.0, 1.0).double()
    fixed = Q.qfix(flipped)
    assert ((fixed[1:] * fixed[:-1]).sum(-1) > 0).all()
    assert torch.allclose(fixed.abs(), flipped.abs())
    assert np.allclose(Q.qfix_np(flipped.numpy()), fixed.numpy())


# --------------------------------------------------------------------------- normalisation
def test_feature_norm_round_trip_and_from_dir(reference_dir, ref):
    norm = FeatureNorm.from_dir(reference_dir / "humanml3d")
    x = ref["features"]
    z = norm.normalize(x)
    assert z.dtype == np.float32 and np.allclose(norm.denormalize(z), x, atol=1e-5)
    assert np.allclose(z, (x - np.load(reference_dir / "humanml3d/Mean.npy")) / np.load(reference_dir / "humanml3d/Std.npy"))
    zt = norm.normalize(torch.from_numpy(x).double()[None])
    assert zt.dtype == torch.float64 and zt.shape == (1, 170, 263)
    assert torch.allclose(norm.denormalize(zt)[0], torch.from_numpy(x).double(), atol=1e-6)


def test_hint_norm_from_dir_and_shapes(reference_dir, ref, tmp_path):
    hn = HintNorm.from_dir(reference_dir / "omnicontrol")
    assert hn.mean.shape == (22, 3) and np.allclose(hn.mean[0], [0.0004, 0.9386, 0.3145], atol=1e-4)
    j = torch.from_numpy(ref["joints"])
    h = hn.normalize(j)
    assert torch.allclose(hn.denormalize(h), j, atol=1e-5)
    hn.save(tmp_path)
    assert np.load(tmp_path / "Std_raw.npy").shape == (66,)
    assert np.array_equal(HintNorm.from_dir(tmp_path).std, hn.std)


def test_reference_std_structure_and_feat_bias(reference_dir):
    """Std.npy has one value per group; the evaluator's t2m_std is the feat_bias=25 variant."""
    std = np.load(reference_dir / "humanml3d/Std.npy")
    t2m = np.load(reference_dir / "omnicontrol/t2m_std.npy")
    assert len(np.unique(std)) == 7
    for name, sl in FEATURE_GROUPS:
        assert len(np.unique(std[sl])) == 1
        ratio = std[sl][0] / t2m[sl][0]
        if name in ("root_rot_vel", "root_lin_vel", "root_y", "foot_contact"):
            assert 24.5 < ratio < 25.5, name
        else:
            assert 0.99 < ratio < 1.01, name


def test_compute_feature_stats_groups(ref):
    f = ref["features"]
    mean, std = compute_feature_stats([f[:100], f[100:]])
    assert np.allclose(mean, f.mean(0), atol=1e-6)
    per_dim = f.astype(np.float64).std(0)
    assert len(np.unique(std)) == 7
    for _, sl in FEATURE_GROUPS:
        assert np.allclose(std[sl], per_dim[sl].mean(), rtol=1e-5)
    _, std25 = compute_feature_stats([f], feat_bias=25)
    assert np.allclose(std25[:4], std[:4] / 25) and np.allclose(std25[259:], std[259:] / 25)
    assert np.allclose(std25[4:259], std[4:259])


def test_compute_hint_stats(ref):
    j = ref["joints"]
    mean, std = compute_hint_stats([j[:70], j[70:]])
    assert mean.shape == (22, 3) and std.shape == (22, 3)
    assert np.allclose(mean, j.mean(0), atol=1e-6) and np.allclose(std, j.std(0), atol=1e-6)


# --------------------------------------------------------------------------- bad input
def test_bad_inputs_raise_value_error(ref):
    with pytest.raises(ValueError, match="263"):
        features_to_joints(np.zeros((10, 262), np.float32))
    bad = ref["features"].copy()
    bad[5, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        features_to_joints(bad)
    with pytest.raises(ValueError, match="zero frames"):
        features_to_joints(torch.zeros(0, 263))
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        joints_to_features(np.zeros((10, 21, 3)))
    jn = ref["joints"].copy()
    jn[3, 15, 1] = np.inf
    with pytest.raises(ValueError, match="frame 3, joint head"):
        joints_to_features(jn)
    with pytest.raises(ValueError, match="at least 2 frames"):
        joints_to_features(ref["joints"][:1])
    collapsed = ref["joints"][:5].copy()
    collapsed[2, 20] = collapsed[2, 18]  # wrist on elbow
    with pytest.raises(ValueError, match="left_wrist coincides with its parent at frame 2"):
        joints_to_features(collapsed)
    with pytest.raises(ValueError, match="mean must have shape"):
        FeatureNorm(np.zeros(262), np.ones(263))
    with pytest.raises(ValueError, match="std must be > 0"):
        FeatureNorm(np.zeros(263), np.zeros(263))
    with pytest.raises(ValueError, match="std_raw contains NaN"):
        HintNorm(np.zeros(66), np.full(66, np.nan))
    with pytest.raises(ValueError, match="trailing shape"):
        FeatureNorm(np.zeros(263), np.ones(263)).normalize(np.zeros((4, 66)))
    with pytest.raises(ValueError, match="zero std"):
        compute_feature_stats([np.zeros((10, 263))])
    with pytest.raises(ValueError, match="features_list\\[1\\]"):
        compute_feature_stats([ref["features"], np.zeros((3, 5))])
    with pytest.raises(ValueError, match="not found"):
        FeatureNorm.from_dir("/nonexistent-dir")
    with pytest.raises(ValueError, match="mirror|shape"):
        mirror_joints(np.zeros((4, 21, 3)))


def test_joint_features_of_the_lower_body():
    """The features of the legs and root: 4 root + 8 joints x (3 ric + 6 rot6d) + 9 x 3 local
    velocities + the 4 foot contacts; the upper body's are not among them."""
    from omni.motion import skeleton as sk

    legs = sk.joint_features(sk.LOWER_BODY)
    assert len(legs) == 4 + 8 * 9 + 9 * 3 + 4 == 107 and len(set(legs)) == 107
    assert set(range(259, 263)) <= set(legs) and set(range(4)) <= set(legs)
    wrist = sk.JOINT_INDEX["right_wrist"]
    assert not set(sk.joint_features((wrist,), root=False)) & set(legs)
