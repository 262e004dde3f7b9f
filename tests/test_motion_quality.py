"""What a viewer sees (issue 9): teleport metrics, foot cleanup, spike-free pipeline output."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from omni.eval.metrics import foot_skating_ratio
from omni.eval.smoothness import (bone_length_cv, keyframe_spike_metrics, mean_acceleration, second_difference,
                                  spike_thresholds)
from omni.motion.foot_cleanup import (PLANTED_TOE_MAX_M, REACH_SHARE, SWING_SPEED, FootCleanupConfig, clean_feet,
                                     detect_contacts, two_bone_ik)
from omni.motion.representation import TARGET_BONE_LENGTHS

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]


def _walk(reference_dir: Path) -> np.ndarray:
    return np.load(reference_dir / "humanml3d" / "new_joints_012314.npy").astype(np.float64)


def test_teleport_metrics_flag_a_one_frame_spike_and_pass_smooth_motion(reference_dir: Path):
    real = _walk(reference_dir)[:100]
    t = 50
    target = np.zeros_like(real)
    mask = np.zeros(real.shape, dtype=bool)
    target[t, 21] = real[t, 21]
    mask[t, 21] = True
    smooth = keyframe_spike_metrics(real, target, mask)[0]
    assert smooth["keyframe_spike_share"] == 0.0 and smooth["neighbor_excess_share"] == 0.0
    # the same motion with the right wrist teleported 60 cm up on the keyframe frame only
    spiky = real.copy()
    spiky[t, 21, 1] += 0.6
    target[t, 21] = spiky[t, 21]
    bad = keyframe_spike_metrics(spiky, target, mask)[0]
    assert bad["keyframe_spike_share"] == 1.0 and bad["max_keyframe_accel_m"] > 1.0
    assert bad["neighbor_error_m"] > 0.5 and bad["neighbor_excess_share"] == 1.0
    assert bad["bone_jump_m"] > 0.2  # the forearm stretches for one frame
    assert bone_length_cv(real)[0] < 1e-4 < bone_length_cv(spiky)[0]
    assert mean_acceleration(spiky)[0] > mean_acceleration(real)[0]
    assert second_difference(real).shape == (1, 100, 22)
    none = keyframe_spike_metrics(real, target, np.zeros_like(mask))[0]
    assert none["num_keyframes"] == 0 and none["keyframe_spike_share"] is None


def test_spike_thresholds_follow_the_issue():
    thr = spike_thresholds()
    assert thr.min() >= 0.03  # at least 3 cm allowed
    assert thr[10] > thr[0] and thr[21] > thr[15]  # feet and wrists move faster than pelvis/head


def test_two_bone_ik_keeps_bone_lengths():
    hip = np.zeros((5, 3))
    knee = np.tile([0.0, -0.38, 0.15], (5, 1))  # clearly in front of every hip-ankle line
    ankle = np.stack([[0.1 * i, -0.7, 0.1] for i in range(5)])
    new_knee = two_bone_ik(hip, knee, ankle, 0.39, 0.43)
    assert np.allclose(np.linalg.norm(new_knee - hip, axis=-1), 0.39, atol=1e-6)
    assert np.allclose(np.linalg.norm(ankle - new_knee, axis=-1), 0.43, atol=1e-6)
    assert (new_knee[:, 2] > 0).all()  # bends towards the pole (the original knee), not backwards


def test_foot_cleanup_locks_a_sliding_foot_and_keeps_controls(reference_dir: Path):
    real = _walk(reference_dir)[:120].astype(np.float32)
    sliding = real.copy()
    # the left toe and ankle slide on the floor at 0.7 m/s over frames 40..60 (70 cm)
    drift = np.clip((np.arange(120) - 40) / 20.0, 0.0, 1.0)[:, None] * np.array([0.0, 0.0, 0.7])
    for j in (7, 10):
        sliding[:, j] = real[40, j] + drift
    sliding[:, 10, 1] = 0.02
    before = foot_skating_ratio(sliding[None])[0]
    cleaned, contacts = clean_feet(sliding)
    after = foot_skating_ratio(cleaned[None])[0]
    assert contacts["left"].any() and after < before
    # no jump where the slide begins: the toe stays pinned where it touched down (pinned to the
    # segment's median instead, it jumped ~35 cm) on the floor, while the hip can reach it; then
    # the lock gives way, the toe catching up no faster than a real swing
    step = np.linalg.norm(np.diff(cleaned[:, 10], axis=0), axis=-1)
    reach = REACH_SHARE * (TARGET_BONE_LENGTHS[4] + TARGET_BONE_LENGTHS[7])
    hip_to_locked_ankle = np.linalg.norm(cleaned[40, 7] - cleaned[:, 1], axis=-1)
    held = np.arange(40, int(np.argmax(hip_to_locked_ankle[40:] > reach)) + 40 - 1)
    assert len(held) >= 5 and step[held].max() < 1e-6 and np.all(cleaned[held, 10, 1] <= PLANTED_TOE_MAX_M + 1e-6)
    assert step[30:80].max() <= SWING_SPEED / 20 + 0.01, step[30:80].max()
    # thigh and shin keep the skeleton's lengths where the leg was locked (the synthetic slide
    # stretches the raw leg; once the lock gives way the toe follows it)
    thigh = np.linalg.norm(cleaned[:, 4] - cleaned[:, 1], axis=-1)
    assert np.allclose(thigh[held], TARGET_BONE_LENGTHS[4], atol=2e-3)
    shin = np.linalg.norm(cleaned[:, 7] - cleaned[:, 4], axis=-1)
    assert np.allclose(shin[held], TARGET_BONE_LENGTHS[7], atol=2e-3)
    # a lock the hip cannot reach (the body walks 1 m away from a planted foot) gives way instead
    # of stretching the leg: thigh and shin keep the skeleton's lengths on every frame
    far = real.copy()
    far[:, [10, 7], 1] = np.minimum(far[:, [10, 7], 1], [0.02, 0.08])
    far[50:, :, 2] += np.linspace(0.0, 1.0, 70)[:, None]           # the body moves on ...
    far[50:, [7, 10]] = far[50, [7, 10]]                            # ... the left foot stays behind
    stretched, _ = clean_feet(far, config=FootCleanupConfig(anchor_root=False))
    hip_to_ankle = np.linalg.norm(stretched[50:, 7] - stretched[50:, 1], axis=-1)
    assert hip_to_ankle.max() <= TARGET_BONE_LENGTHS[4] + TARGET_BONE_LENGTHS[7] + 1e-4
    moved = np.abs(stretched[:, 7] - far[:, 7]).sum(-1) > 1e-4
    for j, p in ((4, 1), (7, 4)):
        bone = np.linalg.norm(stretched[:, j] - stretched[:, p], axis=-1)
        assert moved.any() and np.allclose(bone[moved], TARGET_BONE_LENGTHS[j], atol=2e-3), (j, bone[moved].min(), bone[moved].max())
    # a controlled left foot stays exactly where it was
    mask = np.zeros(sliding.shape, dtype=bool)
    mask[45:55, 10] = True
    pinned, _ = clean_feet(sliding, control_mask=mask)
    assert np.array_equal(pinned[45:55, 10], sliding[45:55, 10])
    assert np.array_equal(pinned[:, :4], sliding[:, :4])  # pelvis and hips never move
    # a foot keyed every 2nd frame (a held foot, a sit) is held between its keys too: the frames
    # between are the network's, not pulled towards a lock and back every other frame
    every_other = np.zeros(sliding.shape, dtype=bool)
    every_other[40:61:2, 10] = True
    held_foot, _ = clean_feet(sliding, control_mask=every_other)
    assert np.array_equal(held_foot[40:61, [4, 7, 10]], sliding[40:61, [4, 7, 10]])
    lone = np.zeros(sliding.shape, dtype=bool)            # keys 5 frames apart: the lock acts between
    lone[[40, 46, 52, 58], 10] = True
    assert not np.array_equal(clean_feet(sliding, control_mask=lone)[0][40:59, 10], sliding[40:59, 10])
    with pytest.raises(ValueError, match="joints"):
        clean_feet(np.zeros((10, 21, 3)))
    assert not detect_contacts(sliding + np.array([0, 2.0, 0]))["left"].any()  # feet in the air: no contact


def test_foot_cleanup_stops_a_glide_and_keeps_a_real_walk(reference_dir: Path, real_clips: dict):
    """Root over the feet: a standing pose gliding 1 cm a frame (0.2 m/s) with both feet on the
    floor stands after the cleanup; a real walk keeps its travel; with a control nothing but the
    legs moves (the glide stays, the controlled joint stays on its target)."""
    from omni.motion.foot_cleanup import anchor_root

    real = _walk(reference_dir)[:120]
    stand = int(np.argmin(real[:, [10, 11], 1].max(-1)))            # both toes nearest the floor
    pose = real[stand] - [0.0, real[stand][:, 1].min(), 0.0]
    glide = np.stack([pose + [0.0, 0.0, 0.01 * f] for f in range(100)])
    cleaned, contacts = clean_feet(glide)
    assert contacts["left"].all() and contacts["right"].all()
    assert np.abs(cleaned[:, 0, [0, 2]] - glide[0, 0, [0, 2]]).max() < 0.01          # it stands
    body = [j for j in range(22) if j not in (4, 5, 7, 8, 10, 11)]                # all but the IK'd legs
    assert np.allclose(cleaned[:, body, 1], glide[:, body, 1], atol=1e-5)            # heights kept
    travelled = 0
    for label, joints in real_clips.values():        # real walks and runs keep their travel (±10 %)
        if label in ("walk", "run", "dash", "walk_back"):
            walked = np.linalg.norm(joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]])
            kept, _ = clean_feet(joints)
            assert walked > 1.0 and abs(np.linalg.norm(kept[-1, 0, [0, 2]] - kept[0, 0, [0, 2]]) - walked) < 0.1 * walked
            travelled += 1
    assert travelled >= 4
    mask = np.zeros(glide.shape, dtype=bool)
    mask[50, 21] = True
    pinned, _ = clean_feet(glide, control_mask=mask)
    assert np.array_equal(pinned[:, :4], glide[:, :4].astype(np.float32)) and np.array_equal(pinned[50, 21], glide[50, 21].astype(np.float32))
    off, _ = clean_feet(glide, config=FootCleanupConfig(anchor_root=False))
    assert np.array_equal(off[:, 0], glide[:, 0].astype(np.float32))
    # the correction is a pure horizontal shift of the whole body, its total kept by the smoothing
    shifted = anchor_root(glide, contacts, smooth_frames=2.0)
    assert np.allclose(shifted - shifted[:, :1], glide - glide[:, :1])
    assert np.allclose(shifted[-1, 0, 2], glide[0, 0, 2] + 0.01 * 2, atol=0.011)
    with pytest.raises(ValueError, match="anchor_root"):
        FootCleanupConfig(anchor_root=1)


def test_foot_cleanup_puts_planted_feet_on_the_floor_and_lifts_a_shuffle(reference_dir: Path):
    """A standing pose floating 8 cm (the network's post-kick stance) comes down onto the floor
    as a whole without a control (anchor_height) and by leg IK with one; a foot slid 30 cm
    along the floor between two stances (a step drawn without lifting) clears the floor."""
    from omni.motion.foot_cleanup import SWING_LIFT_SHARE, anchor_height

    real = _walk(reference_dir)[:120]
    stand = int(np.argmin(real[:, [10, 11], 1].max(-1)))
    pose = real[stand] - [0.0, real[stand][:, 1].min(), 0.0]
    # knees bent a little, so the feet can come down without stretching the legs
    floating = np.repeat((pose + [0.0, 0.08, 0.0])[None], 60, 0)
    said = np.zeros((60, 263))
    said[:, 259:263] = 1.0                  # the model's foot-contact channels say: planted
    down, contacts = clean_feet(floating, said)
    assert contacts["left"].all() and contacts["right"].all()
    assert np.all(down[:, [10, 11], 1].min(-1) <= PLANTED_TOE_MAX_M + 1e-6)
    assert np.allclose(down[:, 0, 1], floating[:, 0, 1] - (floating[0, [10, 11], 1].min() - PLANTED_TOE_MAX_M), atol=1e-4)
    sunk = anchor_height(floating - [0.0, 0.2, 0.0], contacts)
    assert np.allclose(sunk[:, [10, 11], 1].min(-1), 0.0, atol=1e-6)           # a sunk body comes up
    mask = np.zeros(floating.shape, dtype=bool)
    mask[30, 21] = True
    lowered, _ = clean_feet(floating, said, control_mask=mask)
    assert np.array_equal(lowered[:, 0], floating[:, 0].astype(np.float32))     # the body stays ...
    assert lowered[:, [10, 11], 1].max() < floating[:, [10, 11], 1].min() - 0.03   # ... the feet come down
    # the left foot slides 30 cm on the floor over frames 20..24 (1.5 m/s, within reach), stands
    # before and after
    shuffle = np.repeat(pose[None], 50, 0).astype(np.float64)
    slide = np.clip((np.arange(50) - 20) / 4.0, 0.0, 1.0)[:, None] * np.array([0.0, 0.0, 0.3])
    for j in (7, 10):
        shuffle[:, j] += slide
    stepped, _ = clean_feet(shuffle, config=FootCleanupConfig(anchor_root=False))
    assert stepped[20:25, 10, 1].max() - PLANTED_TOE_MAX_M >= 0.9 * SWING_LIFT_SHARE * 0.3
    assert abs(stepped[-1, 10, 2] - shuffle[-1, 10, 2]) < 0.03      # it lands where it went (as far as the hip reaches)


@pytest.fixture(scope="module")
def tiny_pipe():
    from omni.pipeline import OmniControlPipeline

    return OmniControlPipeline.random_init(seed=0)


def test_pipeline_reports_teleport_metrics_and_cleanup(tiny_pipe):
    control = {"length": 40, "joints": {"right_wrist": [[20, 0.3, 1.4, 0.3]], "left_foot": [[10, 0.1, 0.0, 0.2]]}}
    res = tiny_pipe.generate("a person waves", control=control, preset="fast", seed=0, foot_cleanup=True)
    m = res.metrics[0]
    for key in ("keyframe_spike_share", "max_keyframe_accel_m", "neighbor_error_m", "bone_length_cv",
                "mean_acceleration"):
        assert key in m and m[key] is not None and np.isfinite(m[key])
    assert res.settings["foot_cleanup"] is True
    # the controlled left foot was not moved by the cleanup: its error is the guidance's own
    plain = tiny_pipe.generate("a person waves", control=control, preset="fast", seed=0)
    assert np.allclose(res.joints[0, 10, 10], plain.joints[0, 10, 10])
    with pytest.raises(ValueError, match="foot_cleanup"):
        tiny_pipe.generate("x", preset="fast", foot_cleanup="yes")


def test_rigid_polish_makes_bones_rigid_and_keeps_keyframes():
    """The polish step on a random network's motion: bone CV falls below the 2 % target while the
    keyframes stay met (within 1 cm of where guidance left them)."""
    from omni.guidance import GUIDANCE_PRESETS, SpatialGuidance, keyframe_errors
    from omni.pipeline import default_norms

    fn, hn = default_norms()
    g = SpatialGuidance(GUIDANCE_PRESETS["default"], fn, hn)
    x0 = torch.randn(1, 60, 263, generator=torch.Generator().manual_seed(0)) * 0.3
    joints = g.decode(x0)
    target = joints.detach().clone()
    mask = torch.zeros(1, 60, 22, 3, dtype=torch.bool)
    mask[0, 30, 21] = True
    before = bone_length_cv(joints.detach().numpy())[0]
    out = g.polish(x0, target, mask)
    after_joints = g.decode(out)
    assert before > 0.05 and bone_length_cv(after_joints.detach().numpy())[0] < 0.02
    assert float(keyframe_errors(after_joints, target, mask).max()) < 0.01
    assert torch.equal(out[..., 67:], x0[..., 67:])  # only the decoded features move
    assert torch.equal(SpatialGuidance(GUIDANCE_PRESETS["paper"], fn, hn).polish(x0, target, mask), x0)


def test_spline_lowpass_gain_and_ends():
    """spline_lowpass at 6 Hz: a 1 Hz sine passes (gain ≥ 0.99 away from the ends), 6 Hz is
    halved, 9 Hz falls below 0.2, and a still pose plus a straight walk pass exactly, ends included."""
    from omni.guidance import spline_lowpass

    t = torch.arange(196, dtype=torch.float64)
    inner = slice(30, 166)

    def gain(hz: float) -> float:
        x = torch.sin(2 * torch.pi * hz * t / 20)[None, :, None]
        y = spline_lowpass(x, 6.0)
        return float(y[0, inner, 0].abs().max() / x[0, inner, 0].abs().max())

    assert gain(1.0) >= 0.99 and 0.45 <= gain(6.0) <= 0.55 and gain(9.0) < 0.2
    ramp = (0.3 + 0.01 * t)[None, :, None].repeat(1, 1, 2)
    assert torch.allclose(spline_lowpass(ramp, 6.0), ramp, atol=1e-9)


def test_polish_lowpass_removes_a_tremor_and_keeps_keys(reference_dir: Path):
    """polish_lowpass_hz on a real walk with a ±1 cm frame-to-frame tremor added to its joints:
    the tremor is gone (acceleration back within 15 % of the clean walk's, 3x above it before),
    a wrist key is still met after the polish, the features past 66 are untouched; None keeps
    the tremor (only the L-BFGS polish runs)."""
    from omni.guidance import GUIDANCE_PRESETS, SpatialGuidance, keyframe_errors
    from omni.motion.representation import joints_to_features
    from omni.pipeline import default_norms

    fn, hn = default_norms()
    walk = _walk(reference_dir)[:101]
    feats = joints_to_features(walk)                                    # (100, 263)
    tremor = feats.copy()
    tremor[:, 4:67] += 0.01 * (-1.0) ** np.arange(100)[:, None]        # ric joints ±1 cm per frame
    x0 = torch.as_tensor(fn.normalize(tremor), dtype=torch.float32)[None]
    cfg = GUIDANCE_PRESETS["default"]
    assert cfg.polish_lowpass_hz == 6.0
    g = SpatialGuidance(cfg, fn, hn)
    target = g.decode(torch.as_tensor(fn.normalize(feats), dtype=torch.float32)[None]).detach()
    clean = mean_acceleration(target.numpy()[0])[0]
    mask = torch.zeros(1, 100, 22, 3, dtype=torch.bool)
    mask[0, 50, 21] = True
    assert mean_acceleration(g.decode(x0).detach().numpy()[0])[0] > 3 * clean
    out = g.polish(x0, target, mask)
    joints = g.decode(out).detach()
    assert abs(mean_acceleration(joints.numpy()[0])[0] / clean - 1) < 0.15
    assert float(keyframe_errors(joints, target, mask).max()) < 0.01
    assert torch.equal(out[..., 67:], x0[..., 67:])
    raw = SpatialGuidance(cfg.replace(polish_lowpass_hz=None), fn, hn)
    assert mean_acceleration(raw.decode(raw.polish(x0, target, mask)).detach().numpy()[0])[0] > 2.5 * clean
    for bad in (0.0, -1.0, 10.0, "6"):
        with pytest.raises(ValueError, match="polish_lowpass_hz"):
            cfg.replace(polish_lowpass_hz=bad)


def test_a_kinked_first_frame_is_straightened(reference_dir: Path):
    """polish_first_frame: a real walk whose first frame has the right ankle 12 cm off (as the
    network leaves a retrieved start) gets frame 0 continued from frames 1 and 2 (the ankle back
    within 5 cm: a swinging ankle continued linearly, 3.4 cm); the real walk itself, and every
    sample of a batch without a kink, is unchanged."""
    from omni.guidance import GUIDANCE_PRESETS, SpatialGuidance
    from omni.motion.representation import joints_to_features
    from omni.motion.skeleton import JOINT_INDEX
    from omni.pipeline import default_norms

    fn, hn = default_norms()
    cfg = GUIDANCE_PRESETS["default"]
    assert cfg.polish_first_frame
    g = SpatialGuidance(cfg, fn, hn)
    feats = joints_to_features(_walk(reference_dir)[:61])
    clean = torch.as_tensor(fn.normalize(feats), dtype=torch.float32)[None]
    ankle = JOINT_INDEX["right_ankle"]
    kinked = feats.copy()
    kinked[0, 4 + 3 * (ankle - 1)] += 0.12                       # ric x of the right ankle, frame 0
    bad = torch.as_tensor(fn.normalize(kinked), dtype=torch.float32)[None]
    batch = torch.cat([clean, bad])
    out = g.straighten_first_frame(batch)
    assert torch.equal(out[0], clean[0]) and torch.equal(out[1, 1:], bad[0, 1:])
    want, got, before = (g.decode(x)[0, 0, ankle] for x in (clean, out[1:], bad))
    assert float((before - want).norm()) > 0.1 and float((got - want).norm()) < 0.05
    off = SpatialGuidance(cfg.replace(polish_first_frame=False, polish_iters=0, polish_lowpass_hz=None), fn, hn)
    assert not off.config.polishes
    with pytest.raises(ValueError, match="polish_first_frame"):
        cfg.replace(polish_first_frame=1)
