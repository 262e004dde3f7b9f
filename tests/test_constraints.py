"""Inequality and region constraints: JSON validation, conflicts, hinge geometry, the guidance
hook (a satisfied constraint costs nothing; the fixed-step rules use it too), and the issue's
tests on the shipped model — a ceiling keeps the head below it in every frame, a keep-out box is
never entered."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from omni.constraints import Constraint, ConstraintSet, WorldTransform, coerce_constraints
from omni.control import ControlSpec, validate_control
from omni.guidance import GUIDANCE_PRESETS, SpatialGuidance
from omni.pipeline import OmniControlPipeline, default_norms


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)   # small tensors on a shared machine (see tests/test_guidance.py)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def shipped() -> OmniControlPipeline:
    return OmniControlPipeline.from_pretrained()


def _errors(constraints, joints=None, length=120) -> list[str]:
    return validate_control({"length": length, "joints": joints or {}, "constraints": constraints})


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize("bad, field", [
    ([{"type": "over", "joint": "head"}], "constraints[0].type"),
    ([{"type": "below", "joint": "head", "axis": "w", "value": 1.0}], "constraints[0].axis"),
    ([{"type": "below", "joint": "nose", "axis": "y", "value": 1.0}], "constraints[0].joint"),
    ([{"type": "below", "axis": "y", "value": 1.0}], "constraints[0]: give exactly one of 'joint' or 'joints'"),
    ([{"type": "below", "joint": "head", "axis": "y", "value": 7.0}], "constraints[0].value"),
    ([{"type": "below", "joint": "head", "axis": "y"}], "constraints[0]: below needs value"),
    ([{"type": "below", "joint": "head", "axis": "y", "value": 1.0, "frames": [50, 20]}], "constraints[0].frames"),
    ([{"type": "below", "joint": "head", "axis": "y", "value": 1.0, "time": [0, 12.0]}], "constraints[0].time[1]"),
    ([{"type": "below", "joint": "head", "axis": "y", "value": 1.0, "margin": -0.1}], "constraints[0].margin"),
    ([{"type": "inside_box", "joint": "pelvis", "min": [0, 1, 0], "max": [1, 0.5, 1]}], "constraints[0].max[1]"),
    ([{"type": "outside_cylinder", "joints": "all", "center": [0, 0], "radius": 0}], "constraints[0].radius"),
    ([{"type": "inside_cylinder", "joint": "pelvis", "center": [0, 0, 0], "radius": 1}], "constraints[0].center"),
    ([{"type": "below", "joint": "head", "axis": "y", "value": 1.0, "colour": "red"}], "constraints[0]: unknown field"),
    ([{"type": "below", "joint": "head", "axis": "y", "value": 1.0, "when": "soon"}], "constraints[0].when"),
    ({"type": "below"}, "constraints: must be a list"),
])
def test_bad_constraints_name_the_field(bad, field):
    errors = _errors(bad)
    assert errors and any(e.startswith(field) for e in errors), errors


def test_round_trip_and_time_ranges():
    raw = [{"type": "below", "joint": "head", "axis": "y", "value": 1.4, "time": [1.0, 3.0]},
           {"type": "outside_box", "joints": "all", "min": [0.3, 0, 1.2], "max": [1.1, 2.5, 1.8]},
           {"type": "inside_cylinder", "joints": ["pelvis", "left_foot"], "center": [0, 1.5], "radius": 1.2,
            "y": [0, 2], "frames": [10, None], "margin": 0.02}]
    spec = ControlSpec.from_json({"length": 120, "joints": {}, "constraints": raw})
    head, box, cyl = spec.constraints
    assert (head.first, head.last) == (20, 60) and box.frame_range(120) == (0, 119) and cyl.frame_range(120) == (10, 119)
    assert len(box.joints) == 22 and cyl.joints == (0, 10) and cyl.margin == 0.02
    again = ControlSpec.from_json(spec.to_dict())
    assert again.constraints == spec.constraints
    with pytest.raises(ValueError, match="too short for constraints"):
        ControlSpec.from_json({"constraints": raw[:1]}).resolve_length(40)


def test_conflicts_are_reported_not_solved():
    below = {"type": "below", "joint": "head", "axis": "y", "value": 1.3, "frames": [0, 60]}
    errors = _errors([below], joints={"head": [{"frame": 30, "y": 1.6}]})
    assert len(errors) == 1 and "contradicts the keyframe joints.head frame 30" in errors[0], errors
    # a keyframe after the constraint's range, or on a free axis, is fine
    assert _errors([below], joints={"head": [{"frame": 90, "y": 1.6}, {"frame": 30, "x": 0.2}]}) == []
    keep_out = {"type": "outside_box", "joint": "pelvis", "min": [-0.5, 0, 1], "max": [0.5, 2, 2]}
    assert "contradicts" in _errors([keep_out], joints={"pelvis": [[40, 0.0, 0.9, 1.5]]})[0]
    both = [{"type": "above", "joint": "head", "axis": "y", "value": 1.5},
            {"type": "below", "joint": "head", "axis": "y", "value": 1.2, "frames": [50, 80]}]
    errors = _errors(both)
    assert len(errors) == 1 and errors[0].startswith("constraints[1]: contradicts constraints[0]"), errors


# ----------------------------------------------------------------------------- geometry
def _depth(c: Constraint, points) -> np.ndarray:
    return c.signed_depth(torch.tensor(points, dtype=torch.float64)[:, None]).numpy()[:, 0]


def test_signed_depth_of_every_region():
    (below, inside, outside, pillar, ring) = coerce_constraints([
        {"type": "below", "joint": "head", "axis": "y", "value": 1.4},
        {"type": "inside_box", "joint": "head", "min": [0, 0, 0], "max": [1, 1, 1]},
        {"type": "outside_box", "joint": "head", "min": [0, 0, 0], "max": [1, 1, 1]},
        {"type": "outside_cylinder", "joint": "head", "center": [0, 0], "radius": 0.5, "y": [0, 2]},
        {"type": "inside_cylinder", "joint": "head", "center": [0, 0], "radius": 0.5}])
    np.testing.assert_allclose(_depth(below, [[0, 1.5, 0], [0, 1.2, 0]]), [0.1, -0.2])
    # outside a stay-in box: Euclidean distance to it; inside: minus the depth to the nearest face
    np.testing.assert_allclose(_depth(inside, [[1.3, 1.4, 0.5], [0.5, 0.9, 0.5]]), [0.5, -0.1], atol=1e-9)
    # inside a keep-out box: distance to its nearest face; outside: negative
    np.testing.assert_allclose(_depth(outside, [[0.5, 0.9, 0.5], [1.2, 0.5, 0.5]]), [0.1, -0.2], atol=1e-9)
    np.testing.assert_allclose(_depth(pillar, [[0.1, 1.0, 0.0], [0.1, 2.5, 0.0], [1.0, 1.0, 0.0]]),
                               [0.4, -0.5, -0.5], atol=1e-6)
    np.testing.assert_allclose(_depth(ring, [[0.8, 5.0, 0.0], [0.3, -3.0, 0.0]]), [0.3, -0.2], atol=1e-6)


def test_satisfied_constraints_cost_nothing():
    """Clear by more than the margin: zero loss, zero gradient — and guidance returns exactly
    what it returns without the constraint."""
    fn, hn = default_norms()
    torch.manual_seed(0)
    mu = torch.randn(1, 40, 263) * 0.3
    target = torch.zeros(1, 40, 22, 3)
    mask = torch.zeros(1, 40, 22, 3, dtype=torch.bool)
    target[0, 30, 0] = torch.tensor([0.2, 0.8, 0.5])
    mask[0, 30, 0] = True
    cset = ConstraintSet([{"type": "below", "joints": "all", "axis": "y", "value": 2.9}])
    loss_fn = cset.loss(40, 40)
    x = mu.clone().requires_grad_(True)
    joints = SpatialGuidance(GUIDANCE_PRESETS["fast"], fn, hn).decode(x)
    assert float(joints.detach()[..., 1].max()) < 2.9 - 0.01
    loss, worst = loss_fn(joints, True)
    loss.sum().backward()
    assert float(loss.detach()) == 0.0 and float(worst) == 0.0 and float(x.grad.abs().max()) == 0.0
    cfg = GUIDANCE_PRESETS["fast"]
    plain = SpatialGuidance(cfg, fn, hn)(mu, 0, 0.01, target, mask)
    hooked = SpatialGuidance(cfg, fn, hn, extra_loss=loss_fn)(mu, 0, 0.01, target, mask)
    assert torch.equal(plain, hooked)


@pytest.mark.parametrize("rule", ["lbfgs", "official"])
def test_guidance_rules_push_out_of_a_violation(rule):
    """Both the default rule and the paper's fixed step act on a constraint alone (no keyframe)."""
    fn, hn = default_norms()
    torch.manual_seed(1)
    mu = torch.randn(1, 40, 263) * 0.3
    target, mask = torch.zeros(1, 40, 22, 3), torch.zeros(1, 40, 22, 3, dtype=torch.bool)
    guide0 = SpatialGuidance(GUIDANCE_PRESETS["fast"], fn, hn)
    head_y = float(guide0.decode(mu)[0, 1:, 15, 1].max())   # the official rule never moves frame 0
    cset = ConstraintSet([{"type": "below", "joint": "head", "axis": "y", "value": head_y - 0.2, "margin": 0.0}])
    cfg = GUIDANCE_PRESETS["fast"] if rule == "lbfgs" else GUIDANCE_PRESETS["paper"]
    guide = SpatialGuidance(cfg, fn, hn, extra_loss=cset.loss(40, 40))
    out = guide(mu, 0, torch.tensor(0.5), target, mask, iterations=50)
    after = float(guide.decode(out)[0, 1:, 15, 1].max())
    assert after < head_y - 0.1, (head_y, after)


def test_world_transform_round_trip_and_placed_windows():
    tf = WorldTransform.from_heading(np.pi / 2, (1.0, 0.0, 2.0))
    np.testing.assert_allclose(tf.apply(np.array([[0.0, 1.0, 1.0]])), [[2.0, 1.0, 2.0]], atol=1e-12)
    p = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_allclose(tf.invert(tf.apply(p)), p, atol=1e-12)
    # A window starting at global frame 100, placed by tf: a world-frame keep-out box applies
    # to its local frames through the transform, and only to the constraint's global frames.
    cset = ConstraintSet([{"type": "outside_box", "joint": "pelvis", "min": [1.5, 0, 1.5], "max": [2.5, 2, 2.5],
                           "frames": [110, 120]}]).placed(100, tf, 300)
    local = torch.zeros(1, 40, 22, 3, dtype=torch.float64)
    local[0, :, 0] = torch.tensor([0.0, 0.9, 1.0], dtype=torch.float64)  # → world (2, 0.9, 2): inside
    loss, worst = cset.loss(40, 40)(local, True)
    assert float(worst) == pytest.approx(0.5 + 0.01)
    assert float(loss) == pytest.approx(11 * 0.51 ** 2)           # frames 110..120 only
    rows = cset.report(local.numpy())[0]
    assert rows[0]["frames"] == [110, 120] and rows[0]["frames_violated"] == 11


def test_scene_constraint_needs_a_scene():
    with pytest.raises(ValueError, match="constraints\\[0\\]: no_penetration needs a scene"):
        ConstraintSet([{"type": "no_penetration", "joints": "all"}])


# ----------------------------------------------------------------------------- on the shipped model
def test_ceiling_keeps_the_head_below_in_every_frame(shipped):
    free = shipped.generate("a person walks forward", length=100, preset="fast", seed=3)
    assert free.joints[0, :, 15, 1].max() > 1.4                   # the head is higher without it
    res = shipped.generate("a person walks forward", length=100, preset="fast", seed=3, control={
        "joints": {}, "constraints": [{"type": "below", "joint": "head", "axis": "y", "value": 1.3}]})
    assert res.joints[0, :, 15, 1].max() <= 1.3
    row = res.constraint_report[0][0]
    assert row["frames_violated"] == 0 and row["max_depth_m"] == 0.0 and row["worst_frame"] is None
    assert res.metrics[0]["constraint_frames_violated"] == 0
    assert res.metrics[0]["bone_length_cv"] < 0.05                 # the neck did not collapse


def test_keep_out_box_is_never_entered(shipped):
    box = {"type": "outside_box", "joints": "all", "min": [-0.6, 0.0, 0.9], "max": [0.6, 2.5, 1.5]}
    control = {"length": 120, "joints": {"pelvis": [[110, 0.0, 0.9, 2.6]]}}
    free = shipped.generate("a person walks forward", control=control, preset="fast", seed=2)
    inside = ((free.joints[0] > np.array(box["min"])) & (free.joints[0] < np.array(box["max"]))).all(-1)
    assert inside.any()                       # walking straight to the key crosses the box
    res = shipped.generate("a person walks forward", control={**control, "constraints": [box]}, preset="fast", seed=2)
    j = res.joints[0]
    inside = ((j > np.array(box["min"])) & (j < np.array(box["max"]))).all(-1)
    assert not inside.any()
    assert res.constraint_report[0][0]["frames_violated"] == 0
    assert res.metrics[0]["max_error_m"] < 0.03                  # and the keyframe is still met
