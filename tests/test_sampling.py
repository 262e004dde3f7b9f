"""One typed sampling configuration per preset (issue 10 defect 13): a configuration holds only
what its sampler and guidance rule read, refuses the rest by name, and every field it holds
changes the result."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from omni.guidance import (GUIDANCE_PRESETS, RULE_CONFIGS, AdamGuidance, LbfgsGuidance, OfficialGuidance,
                           RuleGuidance, SpatialGuidance, make_guidance)
from omni.pipeline import PRESETS, default_norms
from omni.sampling import SAMPLING_PRESETS, SamplingConfig


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_presets_are_typed_and_paper_is_the_official_method() -> None:
    assert PRESETS is SAMPLING_PRESETS and set(PRESETS) == {"fast", "default", "paper"}
    assert all(isinstance(c, SamplingConfig) for c in PRESETS.values())
    paper = PRESETS["paper"]
    assert (paper.steps, paper.sampler, paper.cfg_scale, paper.init, paper.realism) == (1000, "ddpm", 2.5, "noise", True)
    assert type(paper.guidance) is OfficialGuidance
    # the engine reads each preset's typed guidance itself (one declaration, no flat copy)
    for name in PRESETS:
        assert PRESETS[name].guidance is GUIDANCE_PRESETS[name], name
    assert type(PRESETS["default"].guidance) is type(PRESETS["fast"].guidance) is LbfgsGuidance
    assert (PRESETS["default"].sampler, PRESETS["default"].steps) == ("ddim", 20)
    assert (PRESETS["fast"].sampler, PRESETS["fast"].steps) == ("ddim", 10)


def test_a_config_refuses_what_its_rule_ignores() -> None:
    with pytest.raises(TypeError, match="lr"):
        LbfgsGuidance(lr=0.1)                                   # L-BFGS has no step size
    with pytest.raises(TypeError, match="smooth_frames"):
        OfficialGuidance(smooth_frames=2.0)
    with pytest.raises(ValueError, match="lr: the 'lbfgs' guidance rule does not read it"):
        PRESETS["default"].guidance.replace(lr=0.1)
    with pytest.raises(ValueError, match=r"lr: the 'lbfgs' rule does not read it \(only adam, normalized do\)"):
        make_guidance("lbfgs", lr=0.2)                          # flat settings (a JSON object) too
    with pytest.raises(ValueError, match="scale: the 'adam' rule does not read it"):
        make_guidance("adam", scale=5.0)
    with pytest.raises(ValueError, match="warp: unknown guidance setting"):
        make_guidance("adam", warp=5.0)
    with pytest.raises(ValueError, match="rule: must be one of"):
        make_guidance("sgd")
    with pytest.raises(ValueError, match="AdamGuidance.lr must be a positive number"):
        AdamGuidance(lr=0.0)                                    # issue 10 defect 1's message, named
    with pytest.raises(ValueError, match="LbfgsGuidance.iters_late must be a non-negative int"):
        LbfgsGuidance(iters_late=-1)
    default = PRESETS["default"]
    for overrides, message in [
        ({"guidance_lr": 0.1}, "guidance_lr: the 'lbfgs' guidance rule does not read lr"),
        ({"guidance_strength": 5.0}, "guidance_strength: the 'lbfgs' guidance rule does not read scale"),
        ({"sampler": "ddpm", "eta": 0.5}, "eta: only the DDIM sampler reads it"),
        ({"init": "noise", "init_strength": 0.3}, "init_strength: only a retrieval start reads it"),
        ({"guidance": None, "guidance_tol": 0.01}, "guidance_tol: spatial guidance is disabled"),
        ({"guidance_rule": "adam"}, "guidance options"),     # the preset's smoothing is L-BFGS's own
        ({"cfg_scale": float("inf")}, "cfg_scale"),
        ({"sampler": "euler"}, "sampler"),
        ({"warp": 1}, "warp: unknown option"),
        ({"init": "noise", "still_legs": False}, "still_legs: only a retrieval start reads it"),
        ({"still_legs": 1}, "still_legs: must be True or False"),
        ({"init": "noise", "gait_legs": False}, "gait_legs: only a retrieval start reads it"),
        ({"init": "noise", "free_init_strength": 0.3}, "free_init_strength: only a retrieval start reads it"),
        ({"free_init_strength": 0.0}, "free_init_strength: must be a number in"),
        ({"gait_legs": "yes"}, "gait_legs: must be True or False"),
        ({"init": "noise", "free_edit_hz": None}, "free_edit_hz: only a retrieval start reads it"),
        ({"free_edit_hz": 10.0}, "free_edit_hz: must be None or a frequency in Hz below the Nyquist"),
        ({"free_edit_hz": True}, "free_edit_hz: must be None or a frequency"),
    ]:
        with pytest.raises(ValueError, match=message):
            default.with_overrides(**overrides)
    with pytest.raises(ValueError, match="guidance_smooth_frames: the 'official' guidance rule does not read"):
        PRESETS["paper"].with_overrides(guidance_smooth_frames=2.0)
    with pytest.raises(ValueError, match="steps"):
        SamplingConfig(steps=0, guidance=None)


def test_overrides_make_a_new_validated_config() -> None:
    paper = PRESETS["paper"].with_overrides(steps=12, guidance_strength=10.0, guidance_iters_late=20)
    assert (paper.steps, paper.guidance.scale, paper.guidance.iters_late) == (12, 10.0, 20)
    assert PRESETS["paper"].guidance.scale == 20.0                             # presets are frozen
    as_written = PRESETS["paper"].with_overrides(guidance_rule="paper")        # Eq. 3/4: same fields
    assert as_written.guidance.rule == "paper" and as_written.guidance.scale == 20.0
    ddim = PRESETS["fast"].with_overrides(sampler="ddim", eta=0.5, realism=np.bool_(False))
    assert (ddim.sampler, ddim.eta, ddim.realism) == ("ddim", 0.5, False)
    adam = PRESETS["fast"].with_overrides(guidance={"rule": "adam", "lr": 0.02})
    assert isinstance(adam.guidance, AdamGuidance) and adam.guidance.lr == 0.02
    assert PRESETS["fast"].with_overrides(guidance="none").guidance is None
    assert make_guidance(**GUIDANCE_PRESETS["paper"].to_dict()) == GUIDANCE_PRESETS["paper"]
    with pytest.raises(ValueError, match="smooth_frames: the 'official' guidance rule does not read it"):
        GUIDANCE_PRESETS["default"].with_rule("official")       # a switch never drops a setting


# Each rule's own fields, a changed value, and the rule's base config for the check below.
CHANGES = {
    "official": {"scale": 5.0, "min_variance": 0.5, "divide_by_keyframes": False},
    "paper": {"scale": 5.0, "min_variance": 1e-4, "divide_by_keyframes": False},
    "adam": {"lr": 0.2, "lr_late": 0.01, "lr_decay": 0.1},
    "normalized": {"lr": 0.2, "lr_late": 0.01, "lr_decay": 0.1},
    "lbfgs": {"smooth_frames": 4.0, "bone_weight": 2.0, "despike_frames": 1.5, "contact_weight": 10.0,
              "fill_gaps": 9, "warm_start": True, "root_height_scale": 0.3},
}
BASE = {"lbfgs": {"bone_weight": 1.0}}
# the fields every rule reads, changed so that they act on one of the two steps guided below
# (t = 2 late, t = 7 early with T_s = 5): K_e, K_l, T_s 8 (t = 7 turns late), frame 0 (a pelvis
# keyframe sits there), a tolerance every start already meets, no guidance above t = 3
COMMON = {"iters_early": 1, "iters_late": 2, "late_threshold": 8, "zero_frame0": False, "tol": 10.0,
          "skip_above": 3}


def _guided(cfg: RuleGuidance, norms, mu, target, mask) -> torch.Tensor:
    """μ guided at a late step (t = 2) and an early one (t = 7), side by side."""
    g = SpatialGuidance(cfg, *norms)
    # a start for the contact term's planted feet: μ with its toes on the floor and still
    reference = mu.clone()
    reference[..., 4:67] = torch.as_tensor((-norms[0].mean[4:67] / norms[0].std[4:67]), dtype=mu.dtype)
    return torch.cat([g(mu, t, 1e-3, target, mask, reference=reference) for t in (2, 7)])


@pytest.mark.parametrize("rule", list(RULE_CONFIGS))
def test_every_field_of_a_rule_changes_the_result(rule: str) -> None:
    """No field is decoration: each one a rule's typed config holds moves the guided μ (the
    polish and x_t fields act in the pipeline: tests/test_pipeline.py, test_evaluator.py)."""
    assert set(CHANGES[rule]) == set(RULE_CONFIGS[rule].field_names()) - set(RuleGuidance.field_names())
    norms = default_norms()
    torch.manual_seed(3)
    mu = torch.randn(1, 30, 263) * 0.3
    target = torch.zeros(1, 30, 22, 3)
    mask = torch.zeros(1, 30, 22, 3, dtype=torch.bool)
    mask[0, [0, 10, 20], 0, 0::2] = True     # a pelvis path on the floor (its height free) ...
    mask[0, 25, 21] = True                   # ... and a wrist
    target[0, :, 0] = torch.tensor([0.3, 0.9, 0.5])
    target[0, 25, 21] = torch.tensor([0.2, 1.4, 0.8])
    # lbfgs: with rigid bones near the keys (the root height then moves with the skeleton)
    base = RULE_CONFIGS[rule](iters_early=6, iters_late=10, late_threshold=5, zero_frame0=True, **BASE.get(rule, {}))
    ref = _guided(base, norms, mu, target, mask)
    assert ((ref - mu).abs().flatten(1).max(1).values > 1e-6).all(), rule
    for field, value in {**CHANGES[rule], **COMMON}.items():
        changed = _guided(dataclasses.replace(base, **{field: value}), norms, mu, target, mask)
        assert (changed - ref).abs().max() > 1e-7, (rule, field)
