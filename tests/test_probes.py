"""Kinematic prompt probes (omni.eval.probes) on real clips, noise and frozen motion; user prompts."""
from __future__ import annotations

import numpy as np
import pytest

from omni.eval import probes as P
from omni.eval.prompts import USER_PROMPTS


def test_labels_follow_mirroring():
    assert P.action_label("dataset-2", "wave-left-hand", mirrored=True) == "wave_right"
    assert P.action_label("dataset-2", "walk-turn-right") == "turn_right"
    assert P.action_label("dataset-1", "walk-left", mirrored=True) == "walk_right"
    assert P.action_label("cmu", "jump, balance") == "jump" and P.action_label("cmu", "run/jog") == "run"
    assert P.action_label("dataset-1", "guide") is None
    assert set(P.PROBES) == set(P.ACTION_LABELS) == set(USER_PROMPTS)


def test_probes_pass_on_real_test_clips(real_clips):
    labels = {label for label, _ in real_clips.values()}
    assert {"walk", "run", "dash", "walk_back", "walk_left", "walk_right", "turn_left", "turn_right", "wave_left",
            "wave_right", "raise_both", "raise_left", "raise_right", "bow", "bye", "jump"} <= labels
    for cid, (label, joints) in real_clips.items():
        res = P.run_probe(label, joints)
        assert res.passed, (cid, label, res.failed, res.values)


def test_probes_fail_on_noise_and_frozen_motion(real_clips, probe_data):
    from omni.motion.normalization import FeatureNorm

    norm = FeatureNorm.from_dir(probe_data)
    for i, (cid, (label, joints)) in enumerate(real_clips.items()):
        for name, motion in P.adversarial_motions(joints, norm, seed=i).items():
            assert motion.shape == joints.shape
            res = P.run_probe(label, motion)
            assert not res.passed, (cid, label, name, res.values)


def test_probes_tell_sides_and_directions_apart(real_clips):
    """The probes see *which* hand and *which* way: the opposite label fails on each clip."""
    opposite = {"wave_right": "wave_left", "wave_left": "wave_right", "raise_left": "raise_right",
                "raise_right": "raise_left", "turn_left": "turn_right", "turn_right": "turn_left",
                "walk_left": "walk_right", "walk_right": "walk_left", "walk_back": "walk", "walk": "walk_back",
                "raise_both": "raise_left", "bow": "walk", "run": "bow"}
    checked = 0
    for cid, (label, joints) in real_clips.items():
        if label in opposite:
            assert not P.run_probe(opposite[label], joints).passed, (cid, label)
            checked += 1
    assert checked >= 16


def test_probe_features_measure_known_motion():
    """A synthetic body gliding 1 m/s along +z (its facing) and turning left 90 degrees."""
    from omni.pipeline import default_norms

    fnorm, _ = default_norms()
    rest = fnorm.mean[4:67].reshape(21, 3)
    pose = np.concatenate([[[0.0, float(fnorm.mean[3]), 0.0]], rest])   # the rest pose, facing +z
    t = np.arange(100)
    walk = np.repeat(pose[None], 100, 0)
    walk[..., 2] += t[:, None] * 0.05                                  # 1 m/s at 20 fps
    f = P.motion_features(walk)
    assert f["forward_speed"] == pytest.approx(1.0, abs=0.02)
    assert abs(f["lateral_speed"]) < 1e-6 and abs(f["turn_deg"]) < 1e-6 and f["steps_per_s"] == 0
    angle = np.radians(np.linspace(0, 90, 100))
    rot = np.stack([np.stack([np.cos(angle), np.zeros(100), np.sin(angle)], -1), np.tile([0.0, 1.0, 0.0], (100, 1)),
                    np.stack([-np.sin(angle), np.zeros(100), np.cos(angle)], -1)], -2)   # yaw to the left
    turned = np.einsum("tij,nj->tni", rot, pose)
    # heading change between the mean headings of the first and last 5 frames (95 of 99 steps), smoothed
    assert P.motion_features(turned)["turn_deg"] == pytest.approx(90.0 * 95 / 99, abs=1.0)
    with pytest.raises(ValueError, match="joints"):
        P.motion_features(np.zeros((10, 21, 3)))
    with pytest.raises(ValueError, match="label"):
        P.run_probe("moonwalk", walk)


def test_user_prompts_are_not_caption_templates():
    from omni.data import captions as C

    phrases = set()
    for table in list(C.CONTENT_PHRASES.values()) + [C.CMU_PHRASES]:
        for options in table.values():
            for p in options:
                phrases |= {p.format(pos=pos).lower() for pos in ("his", "her", "their")}
    multi_word = [p for p in phrases if len(p.split()) >= 2]
    captions = set()
    for dataset, content, style in C.all_labels():
        for mirrored in (False, True):
            captions |= {c.lower().rstrip(".") for c in C.captions_for(content, style, dataset, mirrored=mirrored,
                                                                       n=12)}
    for label, prompts in USER_PROMPTS.items():
        assert len(prompts) >= 3 and len(set(prompts)) == len(prompts), label
        for prompt in prompts:
            low = prompt.lower()
            assert low not in captions, prompt
            assert not [p for p in multi_word if p in low or C.swap_sides(p) in low], prompt
