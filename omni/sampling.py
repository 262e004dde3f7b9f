"""One typed sampling configuration per preset: steps, sampler, CFG, start, realism and the
spatial-guidance rule with its own parameters (:class:`omni.guidance.RuleGuidance`).

A configuration refuses what it would ignore, so a setting that changes nothing cannot be made:
``eta`` is DDIM's (DDPM never reads it), ``init_strength`` belongs to a retrieval start, and a
guidance field belongs to the rules that read it (the L-BFGS presets have no step size, the
official rule no smoothing). :meth:`SamplingConfig.with_overrides` applies
``OmniControlPipeline.generate``'s keyword overrides (``OVERRIDES``) and names the keyword that
does not apply.

| preset  | sampler | steps | cfg | guidance | start |
|---|---|---|---|---|---|
| fast    | DDIM | 10   | 2.5 | L-BFGS, K 3 / 100 (last 2 steps), tol 1 cm, spike-free | auto |
| default | DDIM | 20   | 2.5 | L-BFGS, K 5 / 100 (last 2 steps), tol 5 mm, spike-free | auto |
| paper   | DDPM | 1000 | 2.5 | the official rule exactly: K_e 10, K_l 500, T_s 10, τ = 20·max(Σ, 0.01)/V | noise |
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Literal

from omni.guidance import GUIDANCE_PRESETS, RuleGuidance, make_guidance
from omni.motion.skeleton import FPS

__all__ = ["SamplingConfig", "SAMPLING_PRESETS", "OVERRIDES", "SAMPLERS", "INITS", "DEFAULT_INIT_STRENGTH",
           "DEFAULT_FREE_INIT_STRENGTH", "DEFAULT_FREE_EDIT_HZ"]

SAMPLERS = ("ddpm", "ddim")
INITS = ("noise", "retrieval", "auto")   # auto: retrieval when the model ships a bank, else noise
DEFAULT_INIT_STRENGTH = 0.5              # a retrieval start is noised to this share of the steps
# ... and a sample with no control at all (nothing to reach, only the prompt's clip to remake):
# measured side by side (quality report, 22 labels x 16 samples) 0.5 / 0.3 / 0.2: probes 0.909 /
# 0.920 / 0.943, worst label 0.69 / 0.69 / 0.75, FID 0.135 / 0.134 / 0.133, R@3 0.930 / 0.922 /
# 0.926; a control keeps 0.5: at 0.2 in-betweening's error beside its keys 6.4 -> 15.0 cm
# (benchmarks/control_quality.py default_strength0.2)
DEFAULT_FREE_INIT_STRENGTH = 0.2
# ... whose network edit of the clip (x0 − the clip) is low-passed to this frequency (Hz): the
# clip's own faster motion stays. Whole, the edit damps a real wave's flicks and adds a 3-4 Hz
# tremor to resting hands. User prompts, 22 labels x 4 x 8 seeds: probes 0.913 whole, 0.940 at
# 1 Hz, 0.957 at 0.5, 0.959 at 0.25 (wave both hands 0.38 / 0.69 / 0.94 / 0.94); 0.5 keeps more
# of the network's own edit at the same gain. Side by side: docs/RESULTS.md (benchmarks/retrieval.py
# --edit-off).
DEFAULT_FREE_EDIT_HZ: float | None = 0.5
MAX_STEPS = 1000

# generate() override -> the guidance field it sets (None: a SamplingConfig field or a run option)
OVERRIDES: dict[str, str | None] = {
    "cfg_scale": None, "sampler": None, "eta": None, "guidance": None,
    "guidance_rule": "rule", "guidance_iters": "iters_early", "guidance_iters_late": "iters_late",
    "guidance_late_threshold": "late_threshold", "guidance_lr": "lr", "guidance_strength": "scale",
    "guidance_tol": "tol", "guidance_variable": "variable", "zero_frame0": "zero_frame0",
    "guidance_smooth_frames": "smooth_frames", "guidance_bone_weight": "bone_weight",
    "guidance_despike_frames": "despike_frames", "guidance_polish_iters": "polish_iters",
    "guidance_polish_accel": "polish_accel", "guidance_polish_lowpass_hz": "polish_lowpass_hz",
    "guidance_polish_first_frame": "polish_first_frame", "guidance_contact_weight": "contact_weight",
    "guidance_fill_gaps": "fill_gaps", "guidance_warm_start": "warm_start",
    "guidance_root_height_scale": "root_height_scale",
    "realism": None, "foot_cleanup": None, "init": None, "init_strength": None, "free_init_strength": None,
    "free_edit_hz": None, "init_fit": None,
    "route_legs": None, "still_legs": None, "gait_legs": None,
}
# SamplingConfig fields only a retrieval start reads, with their defaults (the only values they may
# have with init="noise", where they do nothing)
RETRIEVAL_ONLY: dict[str, float | bool | None] = {
    "init_strength": DEFAULT_INIT_STRENGTH, "free_init_strength": DEFAULT_FREE_INIT_STRENGTH,
    "free_edit_hz": DEFAULT_FREE_EDIT_HZ, "init_fit": True, "route_legs": True, "still_legs": True, "gait_legs": True}


def _real(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float))


# ... and what each may be: (test, what the error says it must be)
_RETRIEVAL_VALUES: dict[str, tuple[Any, str]] = {
    "init_strength": (lambda v: _real(v) and 0 < v <= 1, "a number in (0, 1]"),
    "free_init_strength": (lambda v: _real(v) and 0 < v <= 1, "a number in (0, 1]"),
    "free_edit_hz": (lambda v: v is None or (_real(v) and 0 < v < FPS / 2),
                     f"None or a frequency in Hz below the Nyquist frequency {FPS / 2:g}"),
    **{name: (lambda v: isinstance(v, bool), "True or False")
       for name in ("init_fit", "route_legs", "still_legs", "gait_legs")},
}
assert _RETRIEVAL_VALUES.keys() == RETRIEVAL_ONLY.keys()
_OWN = ("cfg_scale", "sampler", "eta", "realism", "init", "init_strength", "free_init_strength", "free_edit_hz",
        "init_fit", "route_legs", "still_legs", "gait_legs")   # SamplingConfig fields


def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class SamplingConfig:
    """How one motion is sampled. ``guidance`` None: no spatial guidance (realism only)."""
    steps: int
    guidance: RuleGuidance | None
    sampler: Literal["ddpm", "ddim"] = "ddpm"
    cfg_scale: float = 2.5
    eta: float = 0.0                    # DDIM only: 0 deterministic, 1 DDPM's variance
    init: Literal["noise", "retrieval", "auto"] = "auto"
    init_strength: float = DEFAULT_INIT_STRENGTH   # retrieval / auto only
    free_init_strength: float = DEFAULT_FREE_INIT_STRENGTH   # the same for a sample without any control
    # retrieval / auto: a sample without any control keeps its clip's motion faster than this (Hz;
    # None: the network's whole output)
    free_edit_hz: float | None = DEFAULT_FREE_EDIT_HZ
    init_fit: bool = True               # retrieval / auto: the control, not only the prompt, picks the clip
    # retrieval / auto: a start that is a real walk laid onto the pelvis route keeps its legs (they
    # are inpainted while the network makes the rest of the body for the prompt around them),
    # whether the walk is the prompt's own kind of motion or borrowed from another
    route_legs: bool = True
    # retrieval / auto: a sample with no control whose start stands in place (its feet travel at
    # most omni.pipeline.STILL_FEET_M) keeps the start's legs the same way: a standing person's
    # legs are still, the network's tremble by millimetres
    still_legs: bool = True
    # retrieval / auto: a sample with no control whose start is a gait (its pelvis faster than
    # omni.retrieval.GAIT_SPEED_M_S: a walk, a run) keeps the start's legs and root the same way:
    # remade from the half-noised start, the network's stance feet slid (a sprint's skating 0.03
    # -> 0.69, its feet alternating 3.4 -> 0.2 times a second, at init strength 0.5)
    gait_legs: bool = True
    realism: bool = True                # False: the network sees no hint (spatial guidance still acts)

    def __post_init__(self) -> None:
        s = self.steps
        if isinstance(s, bool) or not isinstance(s, int) or not 1 <= s <= MAX_STEPS:
            raise ValueError(f"steps: must be an integer in 1..{MAX_STEPS}, got {s!r}")
        _number(self.cfg_scale, "cfg_scale")
        if self.sampler not in SAMPLERS:
            raise ValueError(f"sampler: must be 'ddpm' or 'ddim', got {self.sampler!r}")
        if isinstance(self.eta, bool) or not isinstance(self.eta, (int, float)) or not 0 <= self.eta <= 1:
            raise ValueError(f"eta: must be in [0, 1], got {self.eta!r}")
        if self.eta and self.sampler != "ddim":
            raise ValueError(f"eta: only the DDIM sampler reads it (sampler is {self.sampler!r})")
        if self.init not in INITS:
            raise ValueError(f"init: must be one of {', '.join(INITS)}, got {self.init!r}")
        for name, default in RETRIEVAL_ONLY.items():
            value = getattr(self, name)
            valid, must_be = _RETRIEVAL_VALUES[name]
            if not valid(value):
                raise ValueError(f"{name}: must be {must_be}, got {value!r}")
            if self.init == "noise" and value != default:
                raise ValueError(f"{name}: only a retrieval start reads it (init is 'noise')")
        if not isinstance(self.realism, bool):
            raise ValueError(f"realism: must be True or False, got {self.realism!r}")
        if self.guidance is not None and not isinstance(self.guidance, RuleGuidance):
            raise ValueError(f"guidance: must be a RuleGuidance or None, got {type(self.guidance).__name__}")

    # ------------------------------------------------------------------ overrides
    def with_overrides(self, steps: int | None = None, **overrides: Any) -> "SamplingConfig":
        """A copy with ``generate()``'s overrides applied (``foot_cleanup`` is a run option and
        ignored here). ValueError naming the keyword that is unknown, invalid or does nothing."""
        import numpy as np

        unknown = sorted(set(overrides) - set(OVERRIDES))
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown option; expected one of {', '.join(OVERRIDES)}")
        own = {k: overrides[k] for k in _OWN if k in overrides}
        if isinstance(own.get("realism"), np.bool_):
            own["realism"] = bool(own["realism"])
        if steps is not None:
            if isinstance(steps, np.integer):
                steps = int(steps)
            own["steps"] = steps
        if own.get("init") == "noise":   # a noise start keeps the retrieval fields at their defaults
            own = {**RETRIEVAL_ONLY, **own}
        guidance = self.guidance
        if "guidance" in overrides:
            guidance = _guidance(overrides["guidance"])
        changes = {(k, f): overrides[k] for k, f in OVERRIDES.items() if f and k in overrides}
        if changes:
            if guidance is None:
                raise ValueError(f"{next(iter(changes))[0]}: spatial guidance is disabled (guidance=None)")
            guidance = _apply(guidance, changes)
        return replace(self, guidance=guidance, **own)

    # ------------------------------------------------------------------ views
    def to_dict(self) -> dict[str, Any]:
        return {"steps": self.steps, "sampler": self.sampler, "cfg_scale": self.cfg_scale, "eta": self.eta,
                "init": self.init, "init_strength": self.init_strength, "free_init_strength": self.free_init_strength,
                "free_edit_hz": self.free_edit_hz, "init_fit": self.init_fit,
                "route_legs": self.route_legs, "still_legs": self.still_legs, "gait_legs": self.gait_legs,
                "realism": self.realism,
                "guidance": None if self.guidance is None else self.guidance.to_dict()}


def _guidance(value: Any) -> RuleGuidance | None:
    """``guidance=`` of generate(): a preset name, ``'none'`` / None, a dict (``rule`` plus that
    rule's settings, default rule ``'lbfgs'``), a :class:`RuleGuidance`."""
    if value is None or (isinstance(value, str) and value.lower() == "none"):
        return None
    if isinstance(value, str):
        if value not in SAMPLING_PRESETS:
            raise ValueError(f"guidance: a preset name must be one of {', '.join(SAMPLING_PRESETS)}, got {value!r}")
        return SAMPLING_PRESETS[value].guidance
    if isinstance(value, RuleGuidance):
        return value
    if isinstance(value, dict):
        try:
            return make_guidance(**value)
        except (TypeError, ValueError) as err:
            raise ValueError(f"guidance: {err}") from None
    raise ValueError(f"guidance: must be a preset name, dict, RuleGuidance or None, got {value!r}")


def _apply(guidance: RuleGuidance, changes: dict[tuple[str, str], Any]) -> RuleGuidance:
    """Guidance overrides: a new ``rule`` keeps the fields both rules read; every other field
    must be one the (new) rule reads."""
    flat = {f: v for (_, f), v in changes.items()}
    try:
        if "rule" in flat:
            guidance = guidance.with_rule(flat.pop("rule"))
        for key, field in changes:
            if field != "rule" and field not in guidance.field_names():
                raise ValueError(f"{key}: the {guidance.rule!r} guidance rule does not read {field} "
                                 f"(it reads {', '.join(guidance.field_names())})")
        return guidance.replace(**flat)
    except (TypeError, ValueError) as err:
        raise ValueError(f"guidance options: {err}") from None


SAMPLING_PRESETS: dict[str, SamplingConfig] = {
    # DDIM 10 (5 network calls from a retrieval start) instead of DDPM 20 (10), for the same
    # reason as the default's DDIM: the quality report's prompt probes (22 labels x 4 user prompts
    # x 2 seeds; `python -m omni quality --preset fast [--option sampler=ddpm --steps 20]`) 81 -> 87 %
    # (the kick 62 -> 100 %), ~25 % faster; keys as met, but the in-between's feet change sides
    # less (0.59 -> 0.12 / s; benchmarks/control_quality.py fast_ddpm20,fast).
    "fast": SamplingConfig(steps=10, sampler="ddim", guidance=GUIDANCE_PRESETS["fast"], init="auto"),
    # DDIM 20 (from a retrieval start at 0.5: 10 network calls) instead of DDPM 50 (25 calls):
    # every call damps what the undertrained network knows least (a retrieved high kick's foot
    # 0.9 m up: 0.34 m after DDPM 50, 0.47 m after DDIM 20). Side by side (the model of
    # 2026-12-21): the quality report's prompt probes (`python -m omni quality [--option
    # sampler=ddpm --steps 50]`) 79 -> 85 %, acceleration ratio to real 1.005 -> 0.98; controls as
    # met, half the time (benchmarks/control_quality.py ddpm50,default; DDIM 10 lost the
    # in-between's gait). The price: it stays nearer the retrieved clip (benchmarks/retrieval.py
    # --samplers ddpm50: novelty 0.37 -> 0.24 m, diversity 0.19 -> 0.17 m, skating 0.12 -> 0.17).
    # From pure noise (no bank; benchmarks/sampler_sweep.py) probes 0.69 (DDPM 50) vs 0.62.
    "default": SamplingConfig(steps=20, sampler="ddim", guidance=GUIDANCE_PRESETS["default"], init="auto"),
    "paper": SamplingConfig(steps=1000, guidance=GUIDANCE_PRESETS["paper"], init="noise"),
}
