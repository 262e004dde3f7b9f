"""Spatial guidance (spec §4): the paper preset, step rules, per-axis masks, early exit, and the
issue's convergence test on a random tiny model (5 pelvis + 3 right-wrist keyframes)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from omni.diffusion import ClassifierFreeDenoiser, GaussianDiffusion, sample
from omni.guidance import (GUIDANCE_PRESETS, AdamGuidance, LbfgsGuidance, SpatialGuidance, keyframe_errors,
                           make_guidance, training_guidance)
from omni.model import CMDM, ModelConfig
from omni.pipeline import default_norms

T = 120


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Small tensors: one intra-op thread is faster, and on the shared 2-core machine two
    threads spin against other jobs (measured 3 s vs 60 s for the convergence test)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def norms():
    return default_norms()


def _targets(b: int = 1):
    """5 pelvis + 3 right-wrist keyframes of a walk forward (metres)."""
    target = torch.zeros(b, T, 22, 3)
    mask = torch.zeros(b, T, 22, 3, dtype=torch.bool)
    for f in (20, 45, 70, 95, 119):
        target[:, f, 0] = torch.tensor([0.3 * np.sin(f / 30), 0.9, 1.0 * f / 20])
        mask[:, f, 0] = True
    for f in (30, 60, 100):
        target[:, f, 21] = torch.tensor([-0.4, 1.3, 1.0 * f / 20 + 0.3])
        mask[:, f, 21] = True
    return target, mask


@pytest.fixture(scope="module")
def setup(norms):
    fn, hn = norms
    with torch.random.fork_rng():
        torch.manual_seed(0)
        model = CMDM(ModelConfig.tiny()).eval()
        text = torch.randn(1, 384)
    target, mask = _targets()
    hint = hn.normalize(target) * mask
    return model, text, hint, target, mask


@pytest.mark.parametrize("spike_free", [False, True])
def test_default_guidance_converges(setup, norms, spike_free):
    """The issue's test: 50 respaced steps, CFG 2.5, random tiny model. Sample 0 is guided,
    sample 1 (same noise, same hint for the network) is not: one batched run gives both.
    Without the spike-free terms L-BFGS meets every key within 2 cm (5 cm max); with them
    (the default) within 4 cm / 8 cm on this random network whose own motion is 3.6 m away —
    and without a single teleport (second difference at the keys below the real threshold)."""
    from omni.eval.smoothness import second_difference, spike_thresholds

    model, text, hint, target, mask = setup
    den = ClassifierFreeDenoiser(model, text.expand(2, -1), hint.expand(2, -1, -1, -1),
                                 mask.expand(2, -1, -1, -1), scale=2.5)
    cfg = GUIDANCE_PRESETS["default"]
    if not spike_free:
        cfg = cfg.replace(smooth_frames=0.0, bone_weight=0.0, despike_frames=0.0)
    g = SpatialGuidance(cfg, *norms)
    guide_mask = torch.cat([mask, torch.zeros_like(mask)])
    noise = torch.randn(1, T, 263, generator=torch.Generator().manual_seed(0)).expand(2, -1, -1)
    x = sample(den, (2, T, 263), GaussianDiffusion().respace(50), noise=noise,
               guide_fn=g.guide_fn(target.expand(2, -1, -1, -1), guide_mask),
               generator=torch.Generator().manual_seed(1))
    err = keyframe_errors(g.decode(x), target.expand(2, -1, -1, -1), mask.expand(2, -1, -1, -1))
    ours, base = err[0][mask[0].any(-1)], err[1][mask[0].any(-1)]
    print(f"\n50 respaced steps, random tiny model: unguided mean {base.mean():.3f} m; "
          f"default (L-BFGS) mean {ours.mean():.4f} / max {ours.max():.4f} m, "
          f"{g.stats.total_iterations} iterations")
    assert base.mean() > 0.3
    if not spike_free:
        assert ours.mean() < 0.02 and ours.max() < 0.05
        return
    assert ours.mean() < 0.04 and ours.max() < 0.08
    frames, joints = torch.nonzero(mask[0].any(-1), as_tuple=True)
    d2 = second_difference(g.decode(x[:1]).numpy())[0][frames.numpy(), joints.numpy()]
    assert (d2 <= spike_thresholds()[joints.numpy()]).all(), d2

def test_better_rules_beat_plain_gradient_steps(norms):
    """Same start, same 100 iterations at a late step: the official (plain gradient) rule barely
    moves the root (ill-conditioned), Adam and L-BFGS get close."""
    torch.manual_seed(4)
    mu = torch.randn(1, T, 263) * 0.5
    target, mask = _targets()
    errs = {}
    for name, cfg in {"official": GUIDANCE_PRESETS["paper"],
                      "adam": AdamGuidance(lr=0.05, lr_decay=0.1),
                      "lbfgs": LbfgsGuidance()}.items():
        g = SpatialGuidance(cfg, *norms)
        errs[name] = float(keyframe_errors(g.decode(g(mu, 5, 1e-4, target, mask, iterations=100)),
                                           target, mask)[mask.any(-1)].mean())
    print("\nmean keyframe error after 100 iterations:", errs)
    assert errs["adam"] < 0.5 * errs["official"]
    assert errs["lbfgs"] < 0.01 < errs["official"]


def test_paper_preset_values():
    p = GUIDANCE_PRESETS["paper"]
    assert (p.rule, p.iters_early, p.iters_late, p.late_threshold) == ("official", 10, 500, 10)
    assert (p.scale, p.min_variance, p.zero_frame0, p.variable, p.tol) == (20.0, 0.01, True, "mu", None)
    assert p.iterations(9) == 500 and p.iterations(10) == 10


def test_official_step_rule(norms):
    """One official iteration equals μ − 20·max(Σ, 0.01)/V·∇Σ‖·‖ with frame 0 zeroed."""
    fn, hn = norms
    torch.manual_seed(1)
    mu = torch.randn(2, 30, 263) * 0.3
    target, mask = torch.zeros(2, 30, 22, 3), torch.zeros(2, 30, 22, 3, dtype=torch.bool)
    mask[0, [0, 5, 9], 0] = True          # sample 0: pelvis 3 keys, wrist 2 -> V = 3
    mask[0, [4, 8], 21] = True
    mask[1, 7, 10] = True                 # sample 1: V = 1
    target[mask] = 0.7
    for variance, expect in ((1e-4, 0.01), (0.5, 0.5)):
        g = SpatialGuidance(GUIDANCE_PRESETS["paper"], fn, hn)
        out = g(mu, 100, variance, target, mask, iterations=1)
        x = mu.clone().requires_grad_(True)
        loss = keyframe_errors(g.decode(x), target, mask).sum()
        grad, = torch.autograd.grad(loss, x)
        grad[:, 0] = 0
        v = torch.tensor([3.0, 1.0]).reshape(2, 1, 1)
        assert torch.allclose(out, mu - 20 * expect / v * grad, atol=1e-6)
        assert torch.equal(out[:, 0], mu[:, 0])            # frame 0 untouched
        assert torch.equal(out[..., 67:], mu[..., 67:])    # only features 0..66 move
    # the paper variant: min(Σ, 0.01) and the loss normalised by the number of keys
    g = SpatialGuidance(GUIDANCE_PRESETS["paper"].with_rule("paper"), fn, hn)
    out = g(mu, 100, 0.5, target, mask, iterations=1)
    x = mu.clone().requires_grad_(True)
    per = keyframe_errors(g.decode(x), target, mask).flatten(1).sum(1) / torch.tensor([5.0, 1.0])
    grad, = torch.autograd.grad(per.sum(), x)
    grad[:, 0] = 0
    assert torch.allclose(out, mu - 20 * 0.01 / torch.tensor([3.0, 1.0]).reshape(2, 1, 1) * grad, atol=1e-6)


def test_per_axis_control_moves_only_that_axis(norms):
    fn, hn = norms
    torch.manual_seed(2)
    mu = torch.randn(1, 40, 263) * 0.2
    g = SpatialGuidance(LbfgsGuidance(iters_early=30, zero_frame0=False), fn, hn)
    before = g.decode(mu)
    target = before.clone()
    target[0, 20:30, 15, 1] -= 0.4     # head 40 cm lower (a low ceiling) ...
    target[0, 20:30, 15, 0] += 0.3     # ... and 30 cm to the side, but only y is constrained
    mask = torch.zeros(1, 40, 22, 3, dtype=torch.bool)
    mask[0, 20:30, 15, 1] = True
    after = g.decode(g(mu, 5, 1e-4, target, mask))
    err = (after - target)[0, 20:30, 15].abs()
    assert err[:, 1].max() < 0.01                       # y reached
    assert (err[:, 0] - 0.3).abs().max() < 0.05          # x not pulled towards its (free) target
    assert keyframe_errors(after, target, mask).max() < 0.01


def test_early_exit_stops(norms):
    fn, hn = norms
    mu = torch.zeros(1, 30, 263)
    g = SpatialGuidance(AdamGuidance(iters_early=200, tol=0.02), fn, hn)
    j = g.decode(mu)
    mask = torch.zeros(1, 30, 22, 3, dtype=torch.bool)
    mask[0, 10, 21] = True
    target = j.clone()
    target[0, 10, 21, 0] += 0.05
    g(mu, 50, 1e-3, target, mask)
    assert 0 < g.stats.calls[-1]["iterations"] < 200
    assert g.stats.calls[-1]["max_error_after"] <= 0.02
    # already within tolerance: no iteration at all, output unchanged
    out = g(mu, 50, 1e-3, j, mask)
    assert g.stats.calls[-1]["iterations"] == 0 and torch.equal(out, mu)


def test_warm_start_resumes_from_the_last_correction(norms):
    """LbfgsGuidance.warm_start: a network that re-predicts the same uncorrected motion every
    step (as ours largely does) starts the next step's guidance from the last step's correction:
    its error before guidance is then the last step's error after, not the full offset again."""
    fn, hn = norms
    mu = torch.zeros(1, 40, 263)
    cfg = make_guidance("lbfgs", iters_early=3, iters_late=3, late_threshold=0, smooth_frames=4.0, tol=None)
    target, mask = _targets()
    target, mask = target[:, :40], mask[:, :40]
    cold, warm = SpatialGuidance(cfg, fn, hn), SpatialGuidance(cfg.replace(warm_start=True), fn, hn)
    for _ in range(3):
        cold(mu, 30, 1e-3, target, mask)
        warm(mu, 30, 1e-3, target, mask)
    c, w = cold.stats.calls, warm.stats.calls
    assert all(x["max_error_before"] == pytest.approx(c[0]["max_error_before"]) for x in c)   # cold: from scratch
    assert w[1]["max_error_before"] == pytest.approx(w[0]["max_error_after"], rel=1e-4)
    assert w[2]["max_error_after"] < w[1]["max_error_after"] < c[2]["max_error_after"]
    with pytest.raises(ValueError, match="warm_start"):
        cfg.replace(warm_start=1)


def test_no_keyframes_is_a_no_op_and_bad_input(norms):
    g = SpatialGuidance(GUIDANCE_PRESETS["paper"], *norms)
    mu = torch.randn(1, 24, 263)
    empty = torch.zeros(1, 24, 22, 3, dtype=torch.bool)
    assert torch.equal(g(mu, 0, 1e-4, torch.zeros(1, 24, 22, 3), empty), mu)
    with pytest.raises(ValueError, match="mask"):
        g(mu, 0, 1e-4, torch.zeros(1, 24, 22, 3), empty.float())
    with pytest.raises(ValueError, match="rule"):
        make_guidance("sgd")
    with pytest.raises(ValueError, match="iters_late"):
        AdamGuidance(iters_late=-1)
    with pytest.raises(ValueError, match="config must be a RuleGuidance"):
        SpatialGuidance({"rule": "lbfgs"}, *norms)


def test_training_guidance(norms):
    fn, hn = norms
    torch.manual_seed(3)
    x_t = torch.randn(2, 30, 263) * 0.2
    mask = torch.zeros(2, 30, 22, 3, dtype=torch.bool)
    mask[:, [5, 15, 25], 0] = True
    target = torch.zeros(2, 30, 22, 3)
    target[:, :, 0] = torch.tensor([0.2, 0.9, 0.5])
    hint = hn.normalize(target) * mask
    g = SpatialGuidance(AdamGuidance(), fn, hn)
    before = keyframe_errors(g.decode(x_t), target, mask).sum()
    out = training_guidance(x_t, torch.tensor([10, 500]), hint, mask, fn, hn)
    after = keyframe_errors(g.decode(out), target, mask).sum()
    assert after < before and torch.equal(out[:, 0], x_t[:, 0])
    # one iteration by hand: flat 0.5 * max(Σ, 0.01), no 1/V (t[0] = 10 -> Σ < 0.01 -> 0.01)
    one = training_guidance(x_t, torch.tensor([10, 500]), hint, mask, fn, hn, iters=(1, 1))
    x = x_t.clone().requires_grad_(True)
    grad, = torch.autograd.grad(keyframe_errors(g.decode(x), target, mask).sum(), x)
    grad[:, 0] = 0
    assert torch.allclose(one, x_t - 0.5 * 0.01 * grad, atol=1e-6)


def test_contact_weight_keeps_a_planted_foot_planted(norms, reference_dir):
    """A real walk's pelvis pulled 30 cm sideways moves the root, and the features carry every
    joint relative to the root: without the contact term the planted feet slide with it, with it
    (the walk itself as the reference for which feet are planted) they stay."""
    from omni.motion import skeleton as sk
    from omni.motion.representation import joints_to_features

    fn, hn = norms
    walk = np.load(reference_dir / "humanml3d" / "new_joints_012314.npy").astype(np.float64)[:61]
    mu = torch.as_tensor(fn.normalize(joints_to_features(walk)), dtype=torch.float32)[None]   # [1, 60, 263]
    base = LbfgsGuidance(iters_early=60, zero_frame0=False, smooth_frames=8.0)
    plain = SpatialGuidance(base, fn, hn)
    start = plain.decode(mu)
    target, mask = start.clone(), torch.zeros(1, 60, 22, 3, dtype=torch.bool)
    target[0, 30, 0, 0] += 0.3
    mask[0, 30, 0] = True
    planted = SpatialGuidance(base.replace(contact_weight=10.0), fn, hn).planted_feet(mu, mask)[0]
    assert planted.any(-1).float().mean() > 0.5                  # a walk has a foot down most of the time
    slide = {}
    for weight in (0.0, 10.0):
        g = SpatialGuidance(base.replace(contact_weight=weight), fn, hn)
        out = g.decode(g(mu, 5, 1e-4, target, mask, reference=mu))
        assert keyframe_errors(out, target, mask).max() < 0.02, weight
        feet = out[0, :, [*sk.FOOT_LEFT, *sk.FOOT_RIGHT]]
        step = (feet[1:] - feet[:-1]).norm(dim=-1)               # [59, 4]
        slide[weight] = float(step[planted > 0].mean())          # how far planted joints move a frame
    assert slide[10.0] < 0.5 * slide[0.0], slide
    assert SpatialGuidance(base, fn, hn).planted_feet(mu, mask) is None       # off by default
    kicked = mask.clone()
    kicked[0, 40, sk.FOOT_LEFT[1]] = True                       # a keyed leg moves as its keys say
    weights = SpatialGuidance(base.replace(contact_weight=10.0), fn, hn).planted_feet(mu, kicked)[0]
    assert (weights[:, :2] == 0).all() and torch.equal(weights[:, 2:], planted[:, 2:])


def test_a_path_keyed_every_other_frame_is_filled():
    """fill_short_gaps: a one-frame hole between keys is keyed by interpolation, per axis, and a
    dense path's end is continued; a sparse key stays alone."""
    from omni.guidance import fill_short_gaps

    target = torch.zeros(1, 12, 22, 3)
    mask = torch.zeros(1, 12, 22, 3, dtype=torch.bool)
    mask[0, [0, 2, 4], 0, 1] = True                  # pelvis y every other frame
    target[0, [0, 2, 4], 0, 1] = torch.tensor([0.8, 1.0, 0.9])
    mask[0, [2, 9], 21] = True                       # a wrist keyed at 2 and 9: far apart
    target[0, [2, 9], 21] = 1.2
    t, m = fill_short_gaps(target, mask, 1)
    # the path's end continues one frame (linearly), not further
    assert m[0, :6, 0, 1].all() and not m[0, 6:, 0, 1].any() and not m[0, :, 0, [0, 2]].any()
    assert t[0, 1, 0, 1] == pytest.approx(0.9) and t[0, 3, 0, 1] == pytest.approx(0.95)
    assert t[0, 5, 0, 1] == pytest.approx(0.85)
    assert torch.equal(m[0, :, 21], mask[0, :, 21]) and torch.equal(t[0, :, 21], target[0, :, 21])


def test_root_height_scale_moves_the_limb_before_the_body(norms, reference_dir):
    """LbfgsGuidance.root_height_scale: a foot key 40 cm above a real walk's foot is met in both
    cases, but plain L-BFGS lifts the whole body towards it (the root height moves every joint)
    while the scaled correction lifts the leg; a sample whose pelvis height is keyed is not
    scaled (the body must move there)."""
    from omni.motion.representation import joints_to_features

    fn, hn = norms
    walk = np.load(reference_dir / "humanml3d" / "new_joints_012314.npy").astype(np.float64)[:61]
    mu = torch.as_tensor(fn.normalize(joints_to_features(walk)), dtype=torch.float32)[None]   # [1, 60, 263]
    # rigid bones near the key: plain L-BFGS then finds lifting the whole body cheapest
    base = LbfgsGuidance(iters_early=60, zero_frame0=False, smooth_frames=4.0, bone_weight=1.0, tol=0.005)
    start = SpatialGuidance(base, fn, hn).decode(mu)
    target, mask = start.clone(), torch.zeros(1, 60, 22, 3, dtype=torch.bool)
    target[0, 30, 10, 1] += 0.4
    mask[0, 30, 10] = True
    rise = {}
    for scale in (1.0, 0.3):
        g = SpatialGuidance(base.replace(root_height_scale=scale), fn, hn)
        out = g.decode(g(mu, 5, 1e-4, target, mask))
        assert keyframe_errors(out, target, mask).max() < 0.01, scale
        rise[scale] = float(out[0, 30, 0, 1] - start[0, 30, 0, 1])
    assert rise[0.3] < 0.6 * rise[1.0] and rise[1.0] > 0.02, rise      # measured: 1.3 vs 2.6 cm
    pelvis = mask.clone()
    pelvis[0, 10, 0] = True                                      # the pelvis height is keyed too
    outs = [SpatialGuidance(base.replace(root_height_scale=s), fn, hn)(mu, 5, 1e-4, target, pelvis) for s in (1.0, 0.3)]
    assert torch.equal(outs[0], outs[1])
    with pytest.raises(ValueError, match="root_height_scale"):
        base.replace(root_height_scale=0.0)


def test_bone_lengths_are_each_joint_to_its_parent():
    """bone_lengths (a slice and one index_select, for speed) against the skeleton's parents
    one bone at a time, values and gradients; and a real clip's bones match the skeleton's."""
    from omni.guidance import bone_lengths
    from omni.motion.representation import TARGET_BONE_LENGTHS
    from omni.motion.skeleton import PARENTS

    torch.manual_seed(0)
    joints = torch.randn(2, 5, 22, 3, dtype=torch.float64, requires_grad=True)
    got = bone_lengths(joints)
    want = torch.stack([torch.linalg.vector_norm(joints[:, :, j] - joints[:, :, PARENTS[j]], dim=-1)
                        for j in range(1, 22)], -1)
    assert got.shape == (2, 5, 21) and torch.equal(got, want)
    g_got, = torch.autograd.grad(got.pow(2).sum(), joints)
    g_want, = torch.autograd.grad(want.pow(2).sum(), joints)
    assert torch.allclose(g_got, g_want, atol=1e-12)
    rest = torch.zeros(1, 1, 22, 3, dtype=torch.float64)   # a chain laid out along x with the skeleton's lengths
    for j in range(1, 22):
        rest[0, 0, j] = rest[0, 0, PARENTS[j]] + torch.tensor([float(TARGET_BONE_LENGTHS[j]), 0.0, 0.0])
    assert torch.allclose(bone_lengths(rest)[0, 0], torch.as_tensor(TARGET_BONE_LENGTHS[1:], dtype=torch.float64))
