"""OmniControlPipeline on a random tiny model: shapes, result fields, progress, cancel, seeds."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from omni.control import ControlSpec
from omni.pipeline import PRESETS, GenerationCancelled, OmniControlPipeline, default_norms

CONTROL = {"length": 60, "joints": {"pelvis": [[10, 0.1, 0.9, 0.4], [40, 0.3, 0.85, 1.2]],
                                    "right_wrist": [{"frame": 30, "y": 1.3}]}}


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # small tensors; see tests/test_guidance.py
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def pipe() -> OmniControlPipeline:
    return OmniControlPipeline.random_init(device="cpu")


def test_generate_shapes_and_fields(pipe):
    calls = []
    res = pipe.generate("a person walks forward", control=CONTROL, num_samples=2, preset="fast",
                        progress=lambda s, n, j: calls.append((s, n, j.shape)))
    assert res.joints.shape == (2, 60, 22, 3) and res.joints.dtype == np.float32
    assert res.features.shape == (2, 60, 263)
    assert res.length == 60 and res.fps == 20 and isinstance(res.control, ControlSpec)
    assert res.target.shape == res.target_mask.shape == (60, 22, 3)
    steps = PRESETS["fast"].steps
    assert [c[0] for c in calls] == list(range(1, steps + 1)) and all(c[1] == steps for c in calls)
    assert all(c[2] == (2, 60, 22, 3) for c in calls)
    assert len(res.keyframe_errors) == 2 and len(res.keyframe_errors[0]) == 3
    row = next(r for r in res.keyframe_errors[0] if r["joint"] == "right_wrist")
    assert row["frame"] == 30 and row["axes"] == "y"
    for m in res.metrics:
        assert m["num_keyframes"] == 3 and m["max_error_m"] < 0.05 and 0 <= m["foot_skating_ratio"] <= 1
    s = res.settings
    assert (s["steps"], s["sampler"], s["cfg_scale"], s["seed"], s["preset"]) == (10, "ddim", 2.5, 0, "fast")
    assert s["guidance"]["rule"] == "lbfgs" and s["timing"]["total_s"] > 0
    # padded to 196 frames for a model without padding masks, as the official sampler does
    assert s["model_frames"] == 196
    data = json.loads(res.to_json())
    assert data["metrics"][0]["num_keyframes"] == 3 and data["control"]["length"] == 60
    # the joints are the decoded features
    from omni.motion.representation import features_to_joints
    np.testing.assert_allclose(features_to_joints(res.features), res.joints, atol=1e-5)


def test_seeds_and_overrides(pipe):
    a = pipe.generate("a person jumps", length=30, seed=3, steps=4, cfg_scale=1.0)
    b = pipe.generate("a person jumps", length=30, seed=3, steps=4, cfg_scale=1.0)
    c = pipe.generate("a person jumps", length=30, seed=4, steps=4, cfg_scale=1.0)
    assert np.array_equal(a.joints, b.joints) and not np.allclose(a.joints, c.joints)
    assert a.settings["steps"] == 4 and a.control is None and not a.target_mask.any()
    assert a.metrics[0]["num_keyframes"] == 0 and a.metrics[0]["mean_error_m"] is None
    d = pipe.generate("a person jumps", length=30, seed=3, steps=4, sampler="ddim")
    assert d.settings["sampler"] == "ddim" and not np.allclose(a.joints, d.joints)


def test_cancel(pipe):
    seen = []
    with pytest.raises(GenerationCancelled):
        pipe.generate("walk", control=CONTROL, steps=5, progress=lambda s, n, j: seen.append(s) or s < 2)
    assert seen == [1, 2]


@pytest.mark.parametrize("kwargs, field", [
    ({"text": 5}, "text"),
    ({"length": 300}, "length"),
    ({"length": 120, "control": CONTROL}, "length: 120 frames conflicts with control.length 60"),
    ({"seed": -1}, "seed"),
    ({"num_samples": 0}, "num_samples"),
    ({"preset": "turbo"}, "preset"),
    ({"steps": 0}, "steps"),
    ({"progress": 3}, "progress"),
    ({"cfg_scale": float("nan")}, "cfg_scale"),
    ({"sampler": "euler"}, "sampler"),
    ({"warp": 2}, "warp: unknown option"),
    ({"guidance_rule": "sgd"}, "guidance options"),
    ({"control": {"joints": {"elbow": [[1, 0, 1, 0]]}}}, "joints.elbow"),
])
def test_bad_input_names_the_argument(pipe, kwargs, field):
    kwargs = {"text": "walk", **kwargs}
    with pytest.raises(ValueError, match=field.replace("(", r"\(")):
        pipe.generate(**kwargs)


def test_from_pretrained_errors_and_round_trip(tmp_path, pipe):
    with pytest.raises(ValueError, match="no checkpoint folder"):
        OmniControlPipeline.from_pretrained(tmp_path / "missing")
    from omni.checkpoint import save_checkpoint
    save_checkpoint(tmp_path / "ck", pipe.model, pipe.config, pipe.feature_norm, pipe.hint_norm)
    loaded = OmniControlPipeline.from_pretrained(tmp_path / "ck", device="cpu")
    a = pipe.generate("walk", length=24, steps=3)
    b = loaded.generate("walk", length=24, steps=3)
    np.testing.assert_allclose(a.joints, b.joints, atol=1e-5)
    assert b.settings["checkpoint"] == str(tmp_path / "ck")


def test_default_norms_are_human_scale(reference_dir):
    """The computed fallback stats are near HumanML3D's real ones (heights within 15 cm, std 1e-3)."""
    fn, hn = default_norms()
    real_raw = np.load(reference_dir / "omnicontrol" / "Mean_raw.npy").reshape(22, 3)
    real_std = np.load(reference_dir / "humanml3d" / "Std.npy")
    assert abs(fn.mean[3] - np.load(reference_dir / "humanml3d" / "Mean.npy")[3]) < 0.15
    trunk_legs = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 15]     # the rest pose's arms hang down
    assert np.abs(hn.mean[trunk_legs, 1] - real_raw[trunk_legs, 1]).max() < 0.15
    np.testing.assert_allclose(fn.std, real_std, atol=1e-3)


def test_generate_batch(pipe):
    """The evaluation harness' batched entry point: per-sample texts and hints, normalised x0."""
    target = torch.zeros(2, 40, 22, 3)
    mask = torch.zeros(2, 40, 22, 3, dtype=torch.bool)
    target[0, [10, 30], 0] = torch.tensor([0.2, 0.9, 0.8])
    mask[0, [10, 30], 0] = True
    hint = pipe.hint_norm.normalize(target) * mask
    x = pipe.generate_batch(["walk", "jump"], hint, mask, lengths=torch.tensor([40, 40]), seed=0,
                            preset="fast", steps=5)
    assert x.shape == (2, 40, 263)
    from omni.guidance import keyframe_errors
    err = keyframe_errors(pipe.decode(x), target, mask)[mask.any(-1)]
    assert err.max() < 0.05
    with pytest.raises(ValueError, match="hint"):
        pipe.generate_batch(["walk"], hint, mask)


def test_a_sample_does_not_depend_on_its_batch_mates(pipe):
    """Same seed, same motion whatever num_samples is: variation i is the single run with seed + i
    (per-sample noise, one L-BFGS problem and one polish per sample)."""
    kw = dict(control=CONTROL, preset="fast", steps=6)
    one = pipe.generate("a person walks forward", seed=5, num_samples=1, **kw)
    three = pipe.generate("a person walks forward", seed=5, num_samples=3, **kw)
    third = pipe.generate("a person walks forward", seed=7, num_samples=1, **kw)
    # bit for bit: L-BFGS turns a 1e-7 rounding difference into millimetres, so "close" would hide
    # a batched computation
    assert np.array_equal(three.joints[0], one.joints[0])
    assert np.array_equal(three.joints[2], third.joints[0])
    assert not np.allclose(three.joints[0], three.joints[1], atol=1e-2)   # the variations differ
    assert three.settings["sample_seeds"] == [5, 6, 7]
    for m1, m3 in zip(one.metrics, three.metrics):
        assert m1["max_error_m"] == m3["max_error_m"]


def test_generate_batch_sample_does_not_depend_on_its_batch_mates(pipe):
    target = torch.zeros(3, 40, 22, 3)
    mask = torch.zeros(3, 40, 22, 3, dtype=torch.bool)
    target[:, [10, 30], 0] = torch.tensor([0.2, 0.9, 0.8])
    mask[:, [10, 30], 0] = True
    mask[2] = False   # a batch-mate with no keyframes at all
    hint = pipe.hint_norm.normalize(target) * mask
    kw = dict(seed=2, preset="fast", steps=5)
    alone = pipe.generate_batch(["walk"], hint[:1], mask[:1], **kw)
    batch = pipe.generate_batch(["walk", "jump", "wave"], hint, mask, **kw)
    assert torch.equal(batch[0], alone[0])
