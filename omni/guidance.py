"""Spatial guidance (spec §4): the only place gradients run while sampling.

The posterior mean μ_t (normalised features ``[B, T, 263]``) is decoded *as if it were clean*
(``features_to_joints(denormalise(μ_t))``), compared with the keyframe targets (metres) and
pushed towards them by gradient steps w.r.t. μ_t. Everything is vectorised: all samples, frames
and the 22 joints at once, selected by the boolean mask ``[B, T, 22, 3]`` (per joint, frame *and
axis*, so "only y under a ceiling" or "only x–z on a floor path" are just masks).

Update rules (one typed config each, :class:`RuleGuidance`):

* ``'official'`` — the released code, quirks included (spec §4, §9.1/9.4):
  loss = Σ_{b,n,j} ‖(P − H)·m‖₂ (an *unsquared, unnormalised* sum of per-joint distances);
  ``μ ← μ − 20·Σ̃_t/V_b · ∇`` with ``Σ̃_t = max(Σ_t, 0.01)`` (a clamp from *below*; the code
  decides it from sample 0, which only matters at training time where t differs per sample) and
  ``V_b`` = the **max** per-joint keyframe count of sample b (not the total); the gradient of
  all 263 features of frame 0 is zeroed (``grad[..., 0] = 0`` on the frame axis). A sample
  without keyframes gets step 0 here (the official code divides by 0 and produces NaN).
* ``'paper'`` — Eq. 3/4 and appendix A.2 as written: the loss is normalised by Σσ (number of
  controlled joint-frames) and ``τ = 20·min(Σ_t, 0.01)/V`` (min instead of max).
* ``'adam'`` — ours: Adam on μ_t (fresh moments at each diffusion step) with learning rate
  ``lr`` in normalised-feature units. Adam's per-coordinate scaling fixes the conditioning
  problem of the plain gradient (root velocities have Std ≈ 0.017 while ric positions have
  0.12, and a pelvis position depends on the cumulative sum of all earlier velocities), which
  is why the official rule stalls far from the keyframes on 50 respaced steps.
* ``'normalized'`` — ours: per-sample normalised gradient steps ``μ ← μ − lr·g/‖g‖``.
* ``'lbfgs'`` — ours, the default: L-BFGS with a strong-Wolfe line search on the *squared*
  distances (smooth, so the quasi-Newton model fits). The decoder is nearly linear in the
  guided features, and L-BFGS reaches sub-centimetre keyframes in ~20-50 iterations where
  plain gradient steps need thousands. ``iters_*`` count L-BFGS iterations (each ~1.2
  function evaluations); ``lr`` is unused; each sample is optimised on its own (history,
  line search, ``tol`` early exit), so a sample never depends on its batch-mates.

Measured (benchmarks/bench_sampling.py --rules: random tiny model, 50 respaced DDPM steps,
CFG 2.5, 5 pelvis + 3 right-wrist keys, 120 frames; mean keyframe error, unguided 3.89 m):
official rule 1.72 m (5400 iterations), paper-as-written rule 3.89 m, Adam 0.26 m (770),
L-BFGS default 0.0028 m (469 evaluations).

Iterations per diffusion step follow the K_e / K_l / T_s schedule (``t < late_threshold`` →
``iters_late``), where ``t`` is the index of the (possibly respaced) diffusion. ``tol`` (metres)
stops early once every keyframe of a sample is within it (converged samples stop moving).
Only features 0..66 ever receive gradient (the decoder reads nothing else).

``extra_loss`` (optional, ours): a callable ``(joints [B, T, 22, 3], squared) -> (loss [B],
worst [B] metres)`` whose loss is added to the keyframe objective — squared terms inside the
L-BFGS closure, plain ones in the fixed-step rules — and whose ``worst`` joins the keyframe
errors in the early exit; its optional ``begin(t, late)`` is told each call's diffusion index
(``late``: ``t < late_threshold``). :mod:`omni.constraints` supplies it for inequality, region
and scene constraints; without it (every preset, ``paper`` included) nothing changes.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from functools import lru_cache
from typing import Any, ClassVar, Literal

import numpy as np
import torch

from omni.lbfgs import minimize
from omni.motion.representation import TARGET_BONE_LENGTHS, ric_to_joints
from omni.motion.skeleton import FOOT_CONTACT, FOOT_LEFT, FOOT_RIGHT, FPS, PARENTS

__all__ = ["RuleGuidance", "OfficialGuidance", "PaperRuleGuidance", "AdamGuidance", "NormalizedGuidance",
           "LbfgsGuidance", "RULE_CONFIGS", "GUIDANCE_PRESETS", "make_guidance", "SpatialGuidance", "GuidanceStats",
           "training_guidance", "keyframe_errors", "bone_lengths", "temporal_smoother", "despike", "keyframe_window",
           "fill_short_gaps", "spline_lowpass"]

RULES = ("official", "paper", "adam", "normalized", "lbfgs")
GUIDED_FEATURES = 67  # features_to_joints reads only dims 0..66 (root + ric)
ROOT_HEIGHT_FEATURE = 3  # HumanML3D: root angular velocity, x-z velocity, then the root height
_PARENTS = torch.tensor(PARENTS[1:])   # the parent of joints 1..21 (joint 0, the root, has none)
_CONTACT_JOINTS = [*FOOT_LEFT, *FOOT_RIGHT]   # the joints of the four foot-contact features, in order
_LEGS = ([1, 4, *FOOT_LEFT], [2, 5, *FOOT_RIGHT])   # hip, knee, ankle, toe: left, right
PLANT_STEP_M = 0.01     # a planted foot joint moves less than this per frame (0.2 m/s) ...
PLANT_HEIGHT_M = 0.12   # ... and is this close to the floor (an ankle stands ~8 cm up)
LOWPASS_ORDER = 4       # spline_lowpass: the difference order k (gain falls as f^-2k past the cutoff)


def _check_int(owner: str, name: str, v: Any, allow_none: bool = False) -> None:
    if allow_none and v is None:
        return
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise ValueError(f"{owner}.{name} must be a non-negative int, got {v!r}")


def _check_number(owner: str, name: str, v: Any, positive: bool = False, allow_none: bool = False) -> None:
    if allow_none and v is None:
        return
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (positive and v == 0):
        raise ValueError(f"{owner}.{name} must be a {'positive' if positive else 'non-negative'} number, got {v!r}")


# ---------------------------------------------------------------------- one typed config per rule
@dataclass(frozen=True)
class RuleGuidance:
    """How spatial guidance updates μ_t: one update rule (the subclass) holding only the fields
    that rule reads, so a setting that would change nothing cannot be given
    (``LbfgsGuidance(lr=0.1)`` is a ``TypeError``, ``.replace(lr=0.1)`` and
    ``make_guidance("lbfgs", lr=0.1)`` a ``ValueError``). :class:`SpatialGuidance` reads it.

    The fields every rule reads:
    iters_early (K_e) / iters_late (K_l): iterations per diffusion step, K_l when
    ``t < late_threshold`` (T_s, in the sampler's own — possibly respaced — indices).
    zero_frame0: zero the gradient of every feature of frame 0 (official).
    variable: 'mu' guides the posterior mean after the network (official inference);
    'x_t' guides the noisy input before the network (the official training-time placement).
    tol: early-exit tolerance in metres (None → always run all iterations).
    skip_above: do not guide while ``t > skip_above`` (None → guide every step).
    polish_iters: after the last denoising step, L-BFGS on the clean motion minimising the
    keyframe error + Σ over every frame of (bone length − the skeleton's)² + a pull towards the
    model's output: every bone rigid (real clips: CV 1e-6), keyframes kept. 0 = off (official).
    polish_stay: weight of Σ (Δ feature)² (normalised units) in the polish objective; measured:
    1e-3 leaves bone CV at 0.6-1 %, 1e-4 at 0.2-0.3 % (lift-box, walk) with keyframes 1 mm.
    polish_accel: weight of Σ (second difference)² of the *controlled* joints (any keyframe in
    the sample) in the polish: a dense path met to ±1 cm with per-frame residuals still jitters
    by 4 cm of second difference; the targets are smooth, so smoothness and accuracy agree.
    Measured (pelvis circle, lift box): 0 -> every dense key spikes; 1.0 -> 2.1 cm / 4.6 mm
    errors; 0.1 with 60 iterations -> 1 % spikes, 1.5 cm / 2.2 mm. (Weighting it by the local
    key density instead smoothed away the real curvature a long motion's overlap keys carry:
    a lone wrist key next to them missed by 4-8 cm, measured.)
    polish_lowpass_hz: before the polish, the finished motion's root and joint features pass a
    zero-phase low-pass with this cutoff (:func:`spline_lowpass`; None = off, official). The
    network leaves a millimetre frame-to-frame tremor in every joint, strongest above 5 Hz, where
    real motion has almost no energy: it doubles the jerk and, now and then, kinks a wrist by a
    few centimetres for one frame. The polish then re-meets the keys.
    polish_first_frame: before the low-pass, a first frame that kinks (:meth:`SpatialGuidance.
    straighten_first_frame`) is continued from frames 1 and 2 instead. False = off (official).
    """
    rule: ClassVar[str] = ""
    iters_early: int = 10
    iters_late: int = 500
    late_threshold: int = 10
    zero_frame0: bool = True
    variable: Literal["mu", "x_t"] = "mu"
    tol: float | None = None
    skip_above: int | None = None
    polish_iters: int = 0
    polish_stay: float = 1e-4
    polish_accel: float = 0.1
    polish_lowpass_hz: float | None = None
    polish_first_frame: bool = False

    def __post_init__(self) -> None:
        self._validate(type(self).__name__)

    def _validate(self, owner: str) -> None:
        for name in ("iters_early", "iters_late", "late_threshold", "polish_iters"):
            _check_int(owner, name, getattr(self, name))
        _check_int(owner, "skip_above", self.skip_above, allow_none=True)
        for name in ("zero_frame0", "polish_first_frame"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{owner}.{name} must be True or False, got {getattr(self, name)!r}")
        if self.variable not in ("mu", "x_t"):
            raise ValueError(f"{owner}.variable must be 'mu' or 'x_t', got {self.variable!r}")
        if self.tol is not None and not (isinstance(self.tol, (int, float)) and not isinstance(self.tol, bool)
                                         and math.isfinite(self.tol) and self.tol > 0):
            raise ValueError(f"{owner}.tol must be a positive number of metres, got {self.tol!r}")
        for name in ("polish_stay", "polish_accel"):
            _check_number(owner, name, getattr(self, name))
        _check_number(owner, "polish_lowpass_hz", self.polish_lowpass_hz, positive=True, allow_none=True)
        if self.polish_lowpass_hz is not None and self.polish_lowpass_hz >= FPS / 2:
            raise ValueError(f"{owner}.polish_lowpass_hz must be below the Nyquist frequency {FPS / 2} Hz, "
                             f"got {self.polish_lowpass_hz!r}")

    @property
    def polishes(self) -> bool:
        """Whether a finished motion is polished at all (low-pass and/or L-BFGS)."""
        return self.polish_iters > 0 or self.polish_lowpass_hz is not None or self.polish_first_frame

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def iterations(self, t: int) -> int:
        """K for diffusion index ``t`` (0 when ``t > skip_above``)."""
        if self.skip_above is not None and t > self.skip_above:
            return 0
        return self.iters_late if t < self.late_threshold else self.iters_early

    def replace(self, **changes: Any) -> "RuleGuidance":
        """A copy with ``changes``; ValueError naming a field this rule does not read."""
        unknown = [k for k in changes if k not in self.field_names()]
        if unknown:
            raise ValueError(f"{unknown[0]}: the {self.rule!r} guidance rule does not read it; "
                             f"its settings are {', '.join(self.field_names())}")
        return replace(self, **changes)

    def with_rule(self, rule: str) -> "RuleGuidance":
        """The same settings under another rule: the fields both read carry over; a field only
        this rule reads must be at its default (a switch never drops a setting silently)."""
        cls = _rule_class(rule)
        dropped = [f.name for f in fields(self) if f.name not in cls.field_names()
                   and getattr(self, f.name) != f.default]
        if dropped:
            raise ValueError(f"{dropped[0]}: the {rule!r} guidance rule does not read it")
        return cls(**{k: v for k, v in asdict(self).items() if k in cls.field_names()})

    def to_dict(self) -> dict[str, Any]:
        return {"rule": self.rule, **asdict(self)}


@dataclass(frozen=True)
class OfficialGuidance(RuleGuidance):
    """The released code's rule: ``μ ← μ − scale·max(Σ_t, min_variance)/V · ∇`` (V: the most
    keyframes of one joint; ``divide_by_keyframes=False`` drops it, as training does).
    scale: the numerator (20; 0.5 at training time); min_variance: the 0.01 of max(Σ_t, 0.01)."""
    rule: ClassVar[str] = "official"
    scale: float = 20.0
    min_variance: float = 0.01
    divide_by_keyframes: bool = True

    def _validate(self, owner: str) -> None:
        super()._validate(owner)
        for name in ("scale", "min_variance"):
            _check_number(owner, name, getattr(self, name), positive=True)
        if not isinstance(self.divide_by_keyframes, bool):
            raise ValueError(f"{owner}.divide_by_keyframes must be True or False, got {self.divide_by_keyframes!r}")


@dataclass(frozen=True)
class PaperRuleGuidance(OfficialGuidance):
    """Eq. 3/4 as written: the loss normalised by Σσ, ``τ = scale·min(Σ_t, min_variance)/V``."""
    rule: ClassVar[str] = "paper"


@dataclass(frozen=True)
class AdamGuidance(RuleGuidance):
    """Adam on μ_t with learning rate ``lr`` (normalised-feature units; ``lr_late`` on the late
    steps, None → lr), decayed geometrically to ``lr_decay``·lr at the last of the K iterations
    of a step (1 = constant): decay lets Adam settle instead of oscillating at ~lr around the
    keyframes."""
    rule: ClassVar[str] = "adam"
    lr: float = 0.05
    lr_late: float | None = None
    lr_decay: float = 1.0

    def _validate(self, owner: str) -> None:
        super()._validate(owner)
        _check_number(owner, "lr", self.lr, positive=True)
        _check_number(owner, "lr_late", self.lr_late, positive=True, allow_none=True)
        _check_number(owner, "lr_decay", self.lr_decay, positive=True)
        if self.lr_decay > 1:
            raise ValueError(f"{owner}.lr_decay must be in (0, 1], got {self.lr_decay!r}")

    def step_size(self, t: int) -> float:
        return self.lr_late if (self.lr_late is not None and t < self.late_threshold) else self.lr


@dataclass(frozen=True)
class NormalizedGuidance(AdamGuidance):
    """Normalised gradient steps ``μ ← μ − lr·g/‖g‖`` (``lr_late``, ``lr_decay`` as Adam's)."""
    rule: ClassVar[str] = "normalized"


@dataclass(frozen=True)
class LbfgsGuidance(RuleGuidance):
    """L-BFGS on squared keyframe distances (no step size), with the spike-free terms (ours;
    0 = the official per-frame correction).

    smooth_frames: the correction is a Gaussian-smoothed displacement (σ in frames, capped at
    half the median gap between keyframes so dense controls stay exact), so a keyframe pulls
    its neighbours along instead of teleporting one frame.
    bone_weight: + weight · Σ (bone length − the skeleton's)² in the objective, on frames within
    ~smooth_frames of a keyframe, so a pulled wrist drags its elbow instead of stretching the
    forearm.
    despike_frames: before each correction, low-pass μ's guided features (Gaussian σ in frames)
    inside a window of ±smooth_frames around the keyframes. The realism branch of an
    undertrained model meets a hint by bending one frame; this removes the kink it leaves, and
    the smooth correction then meets the keyframe again without one.
    contact_weight: + weight · Σ over the frames where the network's clean estimate plants a
    foot (its foot-contact features) of that foot's world displacement² to the next frame, in
    the guidance and the polish. Spatial guidance meets a pelvis target by moving the root, and
    the features carry every joint relative to the root, so without it the planted feet slide
    with the root: a dense pelvis path turned a real walk into a glide (measured).
    fill_gaps: up to this many unkeyed frames between two keys of a joint's axis are keyed too,
    linearly interpolated (:func:`fill_short_gaps`), in the guidance and the polish.
    warm_start: each step's correction starts from the previous step's (per sample) instead of
    from zero. The network re-predicts the motion from its prior at every step, largely
    ignoring the corrected input (measured: a walk's pelvis keys 0.5-1.3 m off before every
    step's guidance, 0.36 m after its 5 iterations), so a cold start spends every step
    re-finding the same displacement and only the last steps' 100 iterations meet the keys.
    root_height_scale: the root-height feature's share of the correction variable (a
    preconditioner; 1 = plain) on samples whose pelvis height no key sets. With rigid bones
    near the keys (``bone_weight``), plain L-BFGS meets a foot or wrist key largely by lifting
    the whole skeleton (every height at once, the root's included: no bone changes length):
    the README kick (left foot 1 m up) rose the pelvis 21 cm (0.95 -> 1.16 m) and took the
    standing foot 13 cm off the floor. With the root's height slow to move, the limb reaches instead; a key only a
    body rise can reach still gets one (L-BFGS learns the curvature)."""
    rule: ClassVar[str] = "lbfgs"
    smooth_frames: float = 0.0
    bone_weight: float = 0.0
    despike_frames: float = 0.0
    contact_weight: float = 0.0
    fill_gaps: int = 0
    warm_start: bool = False
    root_height_scale: float = 1.0

    def _validate(self, owner: str) -> None:
        super()._validate(owner)
        for name in ("smooth_frames", "bone_weight", "despike_frames", "contact_weight"):
            _check_number(owner, name, getattr(self, name))
        _check_number(owner, "root_height_scale", self.root_height_scale, positive=True)
        _check_int(owner, "fill_gaps", self.fill_gaps)
        if not isinstance(self.warm_start, bool):
            raise ValueError(f"{owner}.warm_start must be True or False, got {self.warm_start!r}")


RULE_CONFIGS: dict[str, type[RuleGuidance]] = {
    c.rule: c for c in (OfficialGuidance, PaperRuleGuidance, AdamGuidance, NormalizedGuidance, LbfgsGuidance)}
# field -> the rules that read it, for the fields not every rule reads (error messages)
_RULE_ONLY: dict[str, tuple[str, ...]] = {
    name: tuple(r for r, c in RULE_CONFIGS.items() if name in c.field_names())
    for c in RULE_CONFIGS.values() for name in c.field_names() if name not in RuleGuidance.field_names()}


def _rule_class(rule: Any) -> type[RuleGuidance]:
    if rule not in RULE_CONFIGS:
        raise ValueError(f"rule: must be one of {', '.join(RULES)}, got {rule!r}")
    return RULE_CONFIGS[rule]


def make_guidance(rule: str = "lbfgs", **settings: Any) -> RuleGuidance:
    """The typed config of ``rule`` from flat settings (a JSON object's fields); ValueError
    naming a setting the rule does not read or an unknown one."""
    cls = _rule_class(rule)
    for name in settings:
        if name not in cls.field_names():
            if name in _RULE_ONLY:
                raise ValueError(f"{name}: the {rule!r} rule does not read it (only {', '.join(_RULE_ONLY[name])} do)")
            raise ValueError(f"{name}: unknown guidance setting; the {rule!r} rule's are {', '.join(cls.field_names())}")
    return cls(**settings)


# The spike-free settings of the default / fast presets (benchmarks/control_quality.py).
# contact_weight stays 0: measured side by side (benchmarks/control_quality.py `contacts10`), it
# halved nothing a viewer sees (pelvis circle skating unchanged, a tired walk's feet alternate more
# but skate more, the README kick skates less).
# warm_start measured (benchmarks/control_quality.py --settings cold_start,warm_start, 2 seeds):
# keyframe error pelvis circle 1.42 -> 0.85 cm, lift box 0.21 -> 0.05, in-between 0.83 -> 0.58, no spikes.
# polish_iters 60 -> 150 (the v3 model; the polish had not converged where a key needs the body
# re-posed to reach it with rigid bones): the 30 s timeline's wave key (wrist at 1.6 m) 3.4 -> 1.6 cm,
# the bench_sampling walk 0.79 -> 0.69 cm and bone CV 0.85 -> 0.66 %, about the same time.
# root_height_scale 0.3 (benchmarks/control_quality.py --settings root_height_plain,default): the README
# kick's pelvis rose 21 cm and its standing foot left the floor with 1.0; with 0.3 both stay, keys as met.
# polish_lowpass_hz 6 (the usual cutoff for human motion capture): the network leaves a mm-scale
# frame-to-frame tremor in every joint, 1-60x the real clips' spectrum above 5.6 Hz; text-only
# wave / dance / walk (2 seeds): jerk 203 -> 96 m/s³, acceleration 6.9 -> 4.7 m/s²; real clips
# through the same filter move 0.05 cm rms. Side by side: benchmarks/retrieval.py --lowpass-off,
# benchmarks/control_quality.py lowpass_off.
SPIKE_FREE = {"smooth_frames": 8.0, "bone_weight": 1.0, "despike_frames": 1.5, "polish_iters": 150, "fill_gaps": 1,
              "warm_start": True, "root_height_scale": 0.3, "polish_lowpass_hz": 6.0, "polish_first_frame": True}
GUIDANCE_PRESETS: dict[str, RuleGuidance] = {
    # The official inference exactly (use with T = 1000 DDPM steps): K_e 10, K_l 500, T_s 10,
    # τ = 20·max(Σ_t, 0.01)/V, frame-0 gradient zeroed, guiding μ_t, no early exit.
    "paper": OfficialGuidance(iters_early=10, iters_late=500, late_threshold=10, scale=20.0, min_variance=0.01,
                              zero_frame0=True, variable="mu", tol=None),
    # Ours for 20-50 respaced steps (chosen by measurement, benchmarks/bench_sampling.py and
    # benchmarks/control_quality.py): L-BFGS, 5 iterations per step, 100 on the last 2 steps, stop
    # at 5 mm; the correction is smooth over ±8 frames, keeps bones rigid near the keyframes and
    # removes the realism branch's one-frame kinks (no teleports). The last 3 steps instead
    # (control_quality.py --settings default,late3, 6 scenarios x 2 seeds, 2026-12-22) met keys
    # tighter (pelvis circle 0.55 -> 0.15 cm, in-between 0.32 -> 0.16, lift box 0.12 -> 0.07), but
    # a scene's "late" terms then start one step earlier, before the legs have folded: the chair
    # sit's legs entered the chair's 3 cm clearance by 2.8 cm (2.6 mm with 2; preset seed, 0 on
    # seeds 1 and 2 either way). Both meet keys well under 1 cm.
    "default": LbfgsGuidance(iters_early=5, iters_late=100, late_threshold=2, zero_frame0=False, tol=0.005,
                             **SPIKE_FREE),
    # Previews (10-20 steps): L-BFGS, 3 iterations per step, up to 100 on the last 2 steps, stop at
    # 1 cm; spike-free as default. (100 on the last step only: the bench_sampling walk's keys
    # spiked 29 % of the time, 14 % with the last two, for 12 % more time.)
    "fast": LbfgsGuidance(iters_early=3, iters_late=100, late_threshold=2, zero_frame0=False, tol=0.01,
                          **SPIKE_FREE),
}


@dataclass
class GuidanceStats:
    """Per-call record: iterations actually run and the max keyframe error (m) before / after."""
    calls: list[dict[str, float]] = field(default_factory=list)

    @property
    def total_iterations(self) -> int:
        return int(sum(c["iterations"] for c in self.calls))


def _stats_tensors(norm: Any, name: str, device: torch.device, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    mean, std = getattr(norm, "mean", None), getattr(norm, "std", None)
    if mean is None or std is None:
        raise ValueError(f"{name}: needs .mean and .std")
    return (torch.as_tensor(mean, dtype=dtype, device=device), torch.as_tensor(std, dtype=dtype, device=device))


def bone_lengths(joints: torch.Tensor) -> torch.Tensor:
    """``[B, T, 22, 3]`` joints → ``[B, T, 21]`` bone lengths (each joint to its parent), metres.

    The children are joints 1..21 in order, so a slice; the parents one ``index_select``: the
    guidance and polish objectives call this on every evaluation, and two fancy-index gathers
    (and their scatter-add backward) cost 1.8x as much (the same numbers, bit for bit)."""
    return torch.linalg.vector_norm(joints[:, :, 1:] - joints.index_select(2, _PARENTS.to(joints.device)), dim=-1)


def temporal_smoother(mask: torch.Tensor, sigma: float) -> torch.Tensor:
    """Per-sample ``[B, T, T]`` Gaussian (peak 1) spreading a correction over neighbouring frames.

    σ_b = min(``sigma``, half the median gap between sample b's keyframe frames): one or two
    keyframes get the full width, dense control (every frame) gets the identity, so smoothing
    never stops a dense target from being met exactly. ``mask`` bool ``[B, T, 22, 3]``.
    """
    b, n = mask.shape[:2]
    frames = torch.arange(n, dtype=torch.float64)
    out = torch.empty(b, n, n, dtype=torch.float64)
    keyed = mask.detach().cpu().flatten(2).any(-1)  # [B, T]
    for i in range(b):
        f = torch.nonzero(keyed[i]).flatten().to(torch.float64)
        s = float(sigma)
        if len(f) > 1:
            s = min(s, 0.5 * float(torch.median(f[1:] - f[:-1])))
        if s < 0.5:
            out[i] = torch.eye(n, dtype=torch.float64)
        else:
            out[i] = torch.exp(-0.5 * ((frames[:, None] - frames[None, :]) / s) ** 2)
    return out


def _lowpass_matrix(n: int, sigma: float) -> torch.Tensor:
    """``[T, T]`` row-normalised Gaussian low-pass (σ in frames); edge rows renormalise."""
    frames = torch.arange(n, dtype=torch.float64)
    w = torch.exp(-0.5 * ((frames[:, None] - frames[None, :]) / sigma) ** 2)
    return w / w.sum(1, keepdim=True)


@lru_cache(maxsize=64)
def _spline_lowpass_matrix(n: int, cutoff_hz: float, fps: int, order: int) -> torch.Tensor:
    d = torch.eye(n, dtype=torch.float64)
    for _ in range(order):
        d = d[1:] - d[:-1]
    lam = 1.0 / (2.0 - 2.0 * math.cos(2.0 * math.pi * cutoff_hz / fps)) ** order
    return torch.linalg.inv(torch.eye(n, dtype=torch.float64) + lam * d.T @ d)


def spline_lowpass(x: torch.Tensor, cutoff_hz: float, fps: int = FPS, order: int = LOWPASS_ORDER) -> torch.Tensor:
    """Zero-phase low-pass of ``x [B, T, F]`` along time: the smoothing spline
    argmin_y |y − x|² + λ |Δᵏ y|², λ = 1 / s(f_c)ᵏ, whose gain at frequency f is
    1 / (1 + (s(f) / s(f_c))ᵏ) with s(f) = 2 − 2 cos(2π f / fps): half at the cutoff, ~1 below
    it. No padding: exact at the ends, and polynomials of degree < k (a still pose, a steady
    walk) pass unchanged. Measured at 6 Hz (the usual cutoff for human motion capture) on 80
    real test clips: positions move 0.05 cm rms, mean acceleration keeps 94 %."""
    if x.shape[1] <= order:
        return x
    low = _spline_lowpass_matrix(int(x.shape[1]), float(cutoff_hz), int(fps), int(order)).to(x)
    return torch.einsum("st,btf->bsf", low, x)


def despike(features: torch.Tensor, mask: torch.Tensor, sigma: float, window: float) -> torch.Tensor:
    """Low-pass ``features [B, T, F]`` along time with σ = ``sigma`` frames, blended in only near
    keyframes: weight exp(−d²/2·window²), d = distance to the nearest keyframe frame of the sample
    (``mask`` bool ``[B, T, 22, 3]``). Samples without keyframes are returned unchanged."""
    low = _lowpass_matrix(features.shape[1], sigma).to(features)
    smoothed = torch.einsum("st,btf->bsf", low, features)
    weight = keyframe_window(mask, window).to(features)  # [B, T]
    return features + weight[..., None] * (smoothed - features)


def root_height_share(scale: float, base: torch.Tensor) -> torch.Tensor:
    """``[1, 1, F]`` per-feature shares of a correction of ``base [B, T, F]``: ``scale`` on the
    root height (feature 3), 1 elsewhere (:attr:`LbfgsGuidance.root_height_scale`)."""
    share = torch.ones(1, 1, base.shape[-1], dtype=base.dtype, device=base.device)
    share[..., ROOT_HEIGHT_FEATURE] = scale
    return share


def keyframe_window(mask: torch.Tensor, width: float) -> torch.Tensor:
    """``[B, T]`` float64 in [0, 1]: exp(−d²/2·width²), d = frames to the sample's nearest
    keyframe (``mask`` bool ``[B, T, 22, 3]``); all zeros for a sample without keyframes."""
    keyed = mask.detach().flatten(2).any(-1).cpu()  # [B, T]
    n = keyed.shape[1]
    frames = torch.arange(n, dtype=torch.float64)
    dist = (frames[:, None] - frames[None, :]).abs().expand(keyed.shape[0], n, n)
    dist = torch.where(keyed[:, None, :], dist, torch.full_like(dist, float("inf")))
    return torch.exp(-0.5 * (dist.min(-1).values / width) ** 2)


def fill_short_gaps(target: torch.Tensor, mask: torch.Tensor, gap: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A path keyed every other frame is a path: per joint and axis, up to ``gap`` unkeyed frames
    between two keys are keyed too, linearly interpolated (``target`` metres / ``mask`` bool
    ``[B, T, 22, 3]``). Guidance pulling only every other frame left a 3-5 cm zig-zag on a dense
    pelvis circle (measured); sparse keys are untouched. The presets use ``gap`` 1, not wider:
    filling the spiral preset's keys every 4th frame removed its zig-zag but forced its ±20 cm
    pelvis bob onto every frame, and the bones stretched (CV 8 % -> 19 %, measured).
    A dense path's ends are continued the same way (linearly, from its two end keys, up to
    ``gap`` frames): the circle preset's last frame, unkeyed, let the pelvis pop up 6 cm."""
    keyed = mask.permute(0, 2, 3, 1).reshape(-1, mask.shape[1]).cpu().numpy()       # [B·22·3, T]
    values = target.permute(0, 2, 3, 1).reshape(-1, mask.shape[1]).detach().cpu().numpy().copy()
    filled = keyed.copy()
    for row in np.flatnonzero(keyed.any(1)):
        frames = np.flatnonzero(keyed[row])
        for a, b in zip(frames[:-1], frames[1:]):
            if 1 < b - a <= gap + 1:
                span = np.arange(a + 1, b)
                values[row, span] = values[row, a] + (values[row, b] - values[row, a]) * (span - a) / (b - a)
                filled[row, span] = True
        t = keyed.shape[1]
        for end, inner, step in ((frames[-1], frames[-2] if len(frames) > 1 else None, 1),
                                 (frames[0], frames[1] if len(frames) > 1 else None, -1)):
            if inner is None or abs(end - inner) > gap + 1:
                continue                                   # a sparse key: nothing to continue
            span = np.arange(end + step, end + step * (gap + 1), step)
            span = span[(span >= 0) & (span < t)]
            slope = (values[row, end] - values[row, inner]) / (end - inner)
            values[row, span] = values[row, end] + slope * (span - end)
            filled[row, span] = True
    shape = (mask.shape[0], mask.shape[2], mask.shape[3], mask.shape[1])
    out_t = torch.as_tensor(values.reshape(shape), dtype=target.dtype).permute(0, 3, 1, 2).to(target.device)
    out_m = torch.as_tensor(filled.reshape(shape)).permute(0, 3, 1, 2).to(mask.device)
    return out_t * out_m, out_m


def keyframe_errors(joints: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per joint-frame distance over the constrained axes: ``[B, T, 22]`` metres (0 where free).

    ``joints``, ``target`` ``[B, T, 22, 3]``; ``mask`` bool ``[B, T, 22, 3]``, or the same as
    0 / 1 in the joints' dtype (what the objectives pass: no conversion on every evaluation).
    """
    diff = (joints - target) * mask
    # sqrt(0) has an infinite derivative; where nothing is controlled the distance is exactly 0
    # and contributes no gradient (torch's norm backward treats 0 the same way).
    return torch.linalg.vector_norm(diff, dim=-1)


class SpatialGuidance:
    """Guide normalised features towards metre-space keyframes.

    ``feature_norm`` (HumanML3D Mean/Std, ``.mean``/``.std`` ``(263,)``) de-normalises μ before
    decoding; ``hint_norm`` (``(22, 3)``) is only needed to decode normalised hints
    (:meth:`targets_from_hint`). ``stats`` records what each call did.
    """

    def __init__(self, config: RuleGuidance, feature_norm: Any, hint_norm: Any = None,
                 extra_loss: Any = None) -> None:
        if not isinstance(config, RuleGuidance):
            raise ValueError(f"config must be a RuleGuidance (e.g. GUIDANCE_PRESETS['default']), "
                             f"got {type(config).__name__}")
        if extra_loss is not None and not callable(extra_loss):
            raise ValueError("extra_loss: must be callable(joints, squared) -> (loss [B], worst [B]) or None")
        self.config, self.feature_norm, self.hint_norm = config, feature_norm, hint_norm
        self.extra_loss = extra_loss   # constraint terms (omni.constraints.ConstraintLoss) or None
        self.stats = GuidanceStats()
        self._warm: dict[int, torch.Tensor] = {}   # sample -> last correction (LbfgsGuidance.warm_start)
        # decode() runs once per guidance iteration (thousands per sample): keep the
        # de-normalisation tensors per (device, dtype) instead of re-uploading them each time.
        self._feature_stats: dict[tuple[torch.device, torch.dtype], tuple[torch.Tensor, torch.Tensor]] = {}

    # ------------------------------------------------------------------ pieces
    def decode(self, mu: torch.Tensor) -> torch.Tensor:
        """Normalised ``[B, T, 263]`` (or just features 0..66, ``[B, T, 67]``, the only ones the
        decoder reads) → joints ``[B, T, 22, 3]`` metres (differentiable)."""
        key = (mu.device, mu.dtype)
        if key not in self._feature_stats:
            mean, std = _stats_tensors(self.feature_norm, "feature_norm", mu.device, mu.dtype)
            self._feature_stats[key] = mean[:GUIDED_FEATURES], std[:GUIDED_FEATURES]
        mean, std = self._feature_stats[key]
        # No finiteness check in the hot loop: it forces a device sync per iteration, and a
        # non-finite μ would show up in the keyframe errors the sampler reports anyway.
        return ric_to_joints(mu[..., :GUIDED_FEATURES] * std + mean)

    def targets_from_hint(self, hint: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Normalised hint ``[B, T, 22, 3]`` → metres, zero where ``mask`` is False."""
        if self.hint_norm is None:
            raise ValueError("hint_norm: required to de-normalise hints")
        mean, std = _stats_tensors(self.hint_norm, "hint_norm", hint.device, hint.dtype)
        return (hint * std.reshape(22, 3) + mean.reshape(22, 3)) * mask

    @staticmethod
    def _check(mu: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        if mu.dim() != 3:
            raise ValueError(f"mu: expected [B, T, 263], got {tuple(mu.shape)}")
        b, n = mu.shape[:2]
        if tuple(target.shape) != (b, n, 22, 3):
            raise ValueError(f"target: expected {(b, n, 22, 3)}, got {tuple(target.shape)}")
        if tuple(mask.shape) != (b, n, 22, 3):
            raise ValueError(f"mask: expected {(b, n, 22, 3)}, got {tuple(mask.shape)}")
        if mask.dtype != torch.bool:
            raise ValueError(f"mask: must be bool, got {mask.dtype}")
        return mask

    def _fixed_step(self, variance: torch.Tensor | float, mask: torch.Tensor, extra: bool = False) -> torch.Tensor:
        """Per-sample step size ``[B, 1, 1]`` of the official / paper rules (``extra``: constraint
        terms are present, so a sample without keyframes steps as if it had V = 1)."""
        cfg = self.config
        var = torch.as_tensor(variance, dtype=torch.float64).reshape(-1)
        if cfg.rule == "official":
            # official: `if model_variance[0] < min_variance: model_variance = min_variance`
            var = torch.full_like(var, cfg.min_variance) if float(var[0]) < cfg.min_variance else var
        else:  # paper: Σ̂ = min(Σ_t, 0.01)
            var = var.clamp(max=cfg.min_variance)
        per_joint = mask.any(-1).sum(1)               # [B, 22] controlled frames per joint
        v = per_joint.max(-1).values.to(torch.float64)  # V_b = max per-joint count
        denom = v.clamp(min=1) if cfg.divide_by_keyframes else torch.ones_like(v)
        step = torch.where((v > 0) | extra, cfg.scale * var.to(v.device) / denom, torch.zeros_like(v))
        return step.reshape(-1, 1, 1)

    # ------------------------------------------------------------------ main
    def __call__(self, mu: torch.Tensor, t: int, variance: float | torch.Tensor,
                 target: torch.Tensor, mask: torch.Tensor, iterations: int | None = None,
                 reference: torch.Tensor | None = None, reference_samples: torch.Tensor | None = None
                 ) -> torch.Tensor:
        """Guide ``mu [B, T, 263]`` (normalised) towards ``target [B, T, 22, 3]`` (metres) on ``mask``.

        ``t``: diffusion index (decides K); ``variance``: Σ_t (scalar or ``[B]``); ``reference``:
        a clean motion ``[B, T, 263]`` whose foot contacts ``contact_weight`` keeps, on the
        samples ``reference_samples`` (bool ``[B]``, None: all) names (no reference: no contact
        term). Returns a detached tensor; inputs are not modified.
        """
        mask = self._check(mu, target, mask)
        target, mask = self._keys(target, mask)
        return self._guide(mu, t, variance, target, mask, iterations, reference, reference_samples)

    def _guide(self, mu: torch.Tensor, t: int, variance: float | torch.Tensor, target: torch.Tensor,
               mask: torch.Tensor, iterations: int | None = None, reference: torch.Tensor | None = None,
               reference_samples: torch.Tensor | None = None) -> torch.Tensor:
        """:meth:`__call__` on checked keys already filled (:meth:`guide_fn` fills them once for
        the whole run instead of on every denoising step)."""
        cfg = self.config
        k = cfg.iterations(int(t)) if iterations is None else int(iterations)
        active_samples = mask.flatten(1).any(1)                # samples with any keyframe
        if self.extra_loss is not None:                        # constraints apply to every sample
            active_samples = torch.ones_like(active_samples)
            begin = getattr(self.extra_loss, "begin", None)    # optional: which step this is
            if begin is not None:
                begin(int(t), int(t) < cfg.late_threshold)
        if k == 0 or not bool(active_samples.any()):
            return mu.detach()
        target = target.to(mu.dtype)
        lr = cfg.step_size(int(t)) if isinstance(cfg, AdamGuidance) else None   # Adam / normalized
        n_keys = mask.any(-1).flatten(1).sum(1).clamp(min=1).to(mu.dtype)  # Σσ per sample
        frame_keep = torch.ones_like(mu[:1, :, :1])
        if cfg.zero_frame0:
            frame_keep[:, 0] = 0.0
        if cfg.rule == "lbfgs":
            if reference is not None and reference_samples is None:
                reference_samples = torch.ones(mu.shape[0], dtype=torch.bool)
            return self._lbfgs(mu, int(t), k, target, mask, frame_keep, reference, reference_samples)
        step = (self._fixed_step(variance, mask, self.extra_loss is not None).to(mu)
                if cfg.rule in ("official", "paper") else None)
        x = mu.detach().clone().requires_grad_(True)
        opt = torch.optim.Adam([x], lr=lr) if cfg.rule == "adam" else None
        gamma = cfg.lr_decay ** (1.0 / max(k - 1, 1)) if lr is not None else 1.0
        before = after = float("nan")
        done = 0
        for it in range(k):
            with torch.enable_grad():
                joints = self.decode(x)
                dist = keyframe_errors(joints, target, mask)     # [B, T, 22]
                per_sample = dist.flatten(1)
                loss_b = per_sample.sum(1) / n_keys if cfg.rule == "paper" else per_sample.sum(1)
                extra_worst = None
                if self.extra_loss is not None:
                    extra_b, extra_worst = self.extra_loss(joints, False)
                    loss_b = loss_b + extra_b
                grad, = torch.autograd.grad(loss_b.sum(), x)
            worst = per_sample.max(1).values.detach()                  # [B]
            if extra_worst is not None:
                worst = torch.maximum(worst, extra_worst.to(worst))
            if it == 0:
                before = float(worst.max())
            after = float(worst.max())
            moving = active_samples
            if cfg.tol is not None:
                moving = moving & (worst > cfg.tol)
                if not bool(moving.any()):
                    break
            keep = frame_keep * moving.to(mu.dtype).reshape(-1, 1, 1)
            grad = grad * keep
            with torch.no_grad():
                if cfg.rule in ("official", "paper"):
                    x -= step * grad
                elif cfg.rule == "normalized":
                    norm = grad.flatten(1).norm(dim=1).clamp(min=1e-12).reshape(-1, 1, 1)
                    x -= lr * gamma ** it * grad / norm
                else:
                    prev = x.detach().clone()
                    x.grad = grad
                    opt.param_groups[0]["lr"] = lr * gamma ** it
                    opt.step()
                    # Adam's momentum would keep moving converged samples and frame 0: pin them
                    x.copy_(torch.where(keep > 0, x, prev))
            done = it + 1
        self.stats.calls.append({"t": int(t), "iterations": done, "max_error_before": before,
                                 "max_error_after": after})
        return x.detach()

    def _lbfgs(self, mu: torch.Tensor, t: int, k: int, target: torch.Tensor, mask: torch.Tensor,
               frame_keep: torch.Tensor, reference: torch.Tensor | None,
               reference_samples: torch.Tensor | None) -> torch.Tensor:
        """L-BFGS (strong-Wolfe line search, :func:`omni.lbfgs.minimize`) on Σ squared keyframe
        distances, stopped as soon as the worst error is within ``tol``. Each sample is its own problem
        (its own history, line search and early exit): one optimiser over the batch would make a
        sample depend on its batch-mates (measured: sample 0 changed with ``num_samples``).
        Samples without keyframes (and no constraint terms) are left as they are."""
        active = mask.flatten(1).any(1).tolist()
        outs, evals, before, after = [], 0, [], []
        for b in range(mu.shape[0]):
            if not (active[b] or self.extra_loss is not None):
                outs.append(mu[b:b + 1].detach())
                continue
            planted = (self.planted_feet(reference[b:b + 1], mask[b:b + 1])
                       if reference is not None and bool(reference_samples[b]) else None)
            warm = self.config.warm_start
            out, n, e0, e1, z = self._lbfgs_one(mu[b:b + 1], k, target[b:b + 1], mask[b:b + 1], frame_keep,
                                                planted, self._warm.get(b) if warm else None)
            if warm:
                self._warm[b] = z
            outs.append(out)
            evals, before, after = evals + n, before + [e0], after + [e1]
        self.stats.calls.append({"t": t, "iterations": evals, "max_error_before": max(before),
                                 "max_error_after": max(after)})
        return torch.cat(outs)

    def _lbfgs_one(self, mu: torch.Tensor, k: int, target: torch.Tensor, mask: torch.Tensor,
                   frame_keep: torch.Tensor, planted: torch.Tensor | None, warm: torch.Tensor | None = None
                   ) -> tuple[torch.Tensor, int, float, float, torch.Tensor]:
        """:meth:`_lbfgs` on one sample (``mu [1, T, 263]``; ``planted`` from :meth:`planted_feet`;
        ``warm``: the displacement to start from, else zero): (guided μ, function evaluations,
        worst error before, after, the displacement found).

        The variable is a displacement ``z`` of the guided features: ``μ' = μ + S z`` with
        ``S`` a per-sample temporal Gaussian (``smooth_frames``; identity when 0), plus the
        optional rigid-bone term (``bone_weight``)."""
        cfg = self.config
        # Only features 0..66 reach the decoder: optimising just them makes L-BFGS' many dot
        # products 4x cheaper and leaves 67..262 bit-identical.
        rest = mu[..., GUIDED_FEATURES:].detach()
        base = mu[..., :GUIDED_FEATURES].detach()
        if cfg.despike_frames > 0:
            base = despike(base, mask, cfg.despike_frames, max(cfg.smooth_frames, 2 * cfg.despike_frames))
        x = warm.detach() if warm is not None and warm.shape == base.shape else torch.zeros_like(base)
        # Smooth at every step, the last ones included: measured, an unsmoothed final correction
        # teleports again (kick: 1.9 m second difference), since the model pulls each step's
        # smooth correction back towards its prior and the last step has to redo it.
        smooth = temporal_smoother(mask, cfg.smooth_frames).to(base) if cfg.smooth_frames > 0 else None
        # Bones near the keyframes keep the skeleton's lengths (every real clip, hence every
        # target pose, has exactly these). Measured: the whole-motion version spends the
        # iterations rigidifying an undertrained motion far from any keyframe, and a reference
        # taken from μ itself fights targets whose pose needs real bone lengths.
        bone_ref = bone_w = None
        if cfg.bone_weight > 0:
            bone_ref = torch.as_tensor(TARGET_BONE_LENGTHS[1:], dtype=base.dtype, device=base.device)
            bone_w = cfg.bone_weight * keyframe_window(mask, max(cfg.smooth_frames, 1.0)).to(base)[..., None]
        keep = frame_keep
        if cfg.root_height_scale != 1.0 and not bool(mask[..., 0, 1].any()):
            keep = keep * root_height_share(cfg.root_height_scale, base)

        def features(z: torch.Tensor) -> torch.Tensor:   # [1, T, 67]: all the decoder reads
            step = torch.bmm(smooth, z) if smooth is not None else z
            return base + step * keep

        worst: list[float] = []   # the largest keyframe / constraint error at each evaluation

        keyed = mask.to(base.dtype)

        def objective(z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            z = z.detach().requires_grad_(True)
            joints = self.decode(features(z))
            dist = keyframe_errors(joints, target, keyed)
            err = float(dist.detach().max())
            loss = (dist ** 2).sum()
            if bone_ref is not None:
                loss = loss + (bone_w * (bone_lengths(joints) - bone_ref) ** 2).sum()
            if planted is not None:
                loss = loss + self._contact_loss(joints, planted)
            if self.extra_loss is not None:   # constraint hinges: their worst joins the early exit
                extra, extra_worst = self.extra_loss(joints, True)
                loss = loss + extra.sum()
                err = max(err, float(extra_worst.max()))
            worst.append(err)
            grad, = torch.autograd.grad(loss, z)
            return loss.detach(), grad

        with torch.enable_grad():
            x, evals = minimize(objective, x, k, stop=lambda: cfg.tol is not None and worst[-1] <= cfg.tol,
                                tolerance_grad=1e-10, tolerance_change=1e-14)
        before = worst[0]
        with torch.no_grad():
            out = torch.cat([features(x), rest], -1)
            joints_out = self.decode(out)
            after = float(keyframe_errors(joints_out, target, mask).max())
            if self.extra_loss is not None:
                after = max(after, float(self.extra_loss(joints_out, True)[1].max()))
        return out, evals, before, after, x

    def polish(self, x0: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
               frame_mask: torch.Tensor | None = None) -> torch.Tensor:
        """Polish of a finished motion ``x0 [B, T, 263]`` (normalised): a kinked first frame
        straightened (``polish_first_frame``), the low-pass (``polish_lowpass_hz``), then the
        rigid-skeleton L-BFGS (``polish_iters``) on features 0..66 minimising Σ keyframe distance²
        + Σ over the real frames (``frame_mask [B, T]``, default all) of (bone − skeleton bone)² /
        bone² (scaled to mean weight 1) + ``polish_stay`` · Σ Δ². Works without keyframes too.
        One problem per sample (as :meth:`_lbfgs`)."""
        cfg = self.config
        if cfg.polish_first_frame:
            x0 = self.straighten_first_frame(x0)
        if cfg.polish_lowpass_hz is not None:
            x0 = self._lowpass(x0, frame_mask)
        if cfg.polish_iters == 0:
            return x0
        target, mask = self._keys(target, mask)
        return torch.cat([self._polish_one(x0[b:b + 1], target[b:b + 1], mask[b:b + 1],
                                           None if frame_mask is None else frame_mask[b:b + 1])
                          for b in range(x0.shape[0])])

    def straighten_first_frame(self, x0: torch.Tensor) -> torch.Tensor:
        """``x0 [B, T, 263]`` (normalised) with a kinked first frame replaced: where some joint's
        second difference at frame 1 exceeds the real-motion spike threshold
        (:func:`omni.eval.smoothness.spike_thresholds`: max(3 cm, 1.5 x its real p95)) and twice
        its second difference at frame 2, features 0..66 of frame 0 are continued linearly from
        frames 1 and 2. Started from a retrieved clip, the network gets the first frame wrong:
        11 % of text-only samples (22 labels x 2) jump 5-15 cm into frame 1 (a kick's standing
        ankle 15.7 cm, then 1.8 cm per frame); 0 of 200 real test clips trips the rule."""
        from omni.eval.smoothness import spike_thresholds

        if x0.shape[1] < 4:
            return x0
        j = self.decode(x0[:, :4]).detach()                     # [B, 4, 22, 3]; differences ignore the origin
        d1 = torch.linalg.vector_norm(j[:, 0] - 2 * j[:, 1] + j[:, 2], dim=-1)   # [B, 22]
        d2 = torch.linalg.vector_norm(j[:, 1] - 2 * j[:, 2] + j[:, 3], dim=-1)
        limit = torch.as_tensor(spike_thresholds(), dtype=d1.dtype, device=d1.device)
        kinked = ((d1 > limit) & (d1 > 2 * d2)).any(-1)          # [B]
        if not bool(kinked.any()):
            return x0
        out = x0.clone()
        out[kinked, 0, :GUIDED_FEATURES] = 2 * x0[kinked, 1, :GUIDED_FEATURES] - x0[kinked, 2, :GUIDED_FEATURES]
        return out

    def _lowpass(self, x0: torch.Tensor, frame_mask: torch.Tensor | None) -> torch.Tensor:
        """``x0 [B, T, 263]`` with features 0..66 of each sample's real frames low-passed."""
        hz = self.config.polish_lowpass_hz
        lengths = ([x0.shape[1]] * x0.shape[0] if frame_mask is None
                   else frame_mask.sum(1).tolist())
        out = x0.clone()
        for b, n in enumerate(int(v) for v in lengths):
            out[b:b + 1, :n, :GUIDED_FEATURES] = spline_lowpass(x0[b:b + 1, :n, :GUIDED_FEATURES], hz)
        return out

    def _polish_one(self, x0: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                    frame_mask: torch.Tensor | None) -> torch.Tensor:
        """:meth:`polish` of one sample ``x0 [1, T, 263]``."""
        cfg = self.config
        rest = x0[..., GUIDED_FEATURES:].detach()
        base = x0[..., :GUIDED_FEATURES].detach()
        bones = torch.as_tensor(TARGET_BONE_LENGTHS[1:], dtype=base.dtype, device=base.device)
        # each bone's *relative* error, (ΔL / L)², scaled to keep the term's mean weight 1: in
        # metres a 6 cm spine bone weighed 1/20 of a thigh and stayed stretched (text-only bows,
        # jumps, dances, 2 seeds: largest bone CV 2.1 -> 0.44 %, mean 0.77 -> 0.23 %)
        bone_scale = bones.pow(2).mean() / bones.pow(2)
        target, mask = target.to(base), mask.to(base.device)
        real = (torch.ones(base.shape[:2], dtype=base.dtype, device=base.device) if frame_mask is None
                else frame_mask.to(base))[..., None]
        # [B, 1, 22, 1]: joints with any keyframe; [B, T-2, 1, 1]: second differences of real frames
        controlled = mask.any(-1).any(1).to(base)[:, None, :, None]
        real2 = (real[:, 2:] * real[:, 1:-1] * real[:, :-2])[..., None]
        planted = self.planted_feet(x0, mask)
        if planted is not None:
            planted = planted * (real[:, 1:] * real[:, :-1])

        keyed = mask.to(base.dtype)

        def objective(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            x = x.detach().requires_grad_(True)
            joints = self.decode(base + x)
            loss = ((keyframe_errors(joints, target, keyed) ** 2).sum()
                    + (real * bone_scale * (bone_lengths(joints) - bones) ** 2).sum() + cfg.polish_stay * (x ** 2).sum())
            if cfg.polish_accel > 0:
                d2 = joints[:, 2:] - 2 * joints[:, 1:-1] + joints[:, :-2]
                loss = loss + cfg.polish_accel * (controlled * real2 * d2 ** 2).sum()
            if planted is not None:
                loss = loss + self._contact_loss(joints, planted)
            if self.extra_loss is not None:   # the constraints hold after the polish too
                loss = loss + self.extra_loss(joints, True)[0].sum()
            grad, = torch.autograd.grad(loss, x)
            return loss.detach(), grad

        with torch.enable_grad():
            x, _ = minimize(objective, torch.zeros_like(base), cfg.polish_iters,
                            max_evals=cfg.polish_iters * 5 // 4, tolerance_grad=1e-10, tolerance_change=1e-14)
        return torch.cat([base + x, rest], -1)

    def _keys(self, target: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The keyframes guidance pulls: ``fill_gaps`` (L-BFGS) fills short holes in a path."""
        gaps = self.config.fill_gaps if isinstance(self.config, LbfgsGuidance) else 0
        return fill_short_gaps(target, mask, gaps) if gaps else (target, mask)

    def planted_feet(self, features: torch.Tensor, mask: torch.Tensor) -> torch.Tensor | None:
        """``[B, T − 1, 4]``: ``contact_weight`` where a foot joint (left ankle, left toe, right
        ankle, right toe) of the motion ``features [B, T, 263]`` (normalised) is planted between
        frames t and t + 1 — below ``PLANT_HEIGHT_M`` and moving less than ``PLANT_STEP_M`` (the
        features' own contact labels allow 4.5 cm a frame: pinning those froze swinging feet,
        measured on a tired walk) — 0 elsewhere and
        on a leg any keyframe of ``mask [B, T, 22, 3]`` controls (hip, knee, ankle or toe): a
        keyed leg must move as its keys say (measured: with its contacts faded out only within
        ±8 frames of the key, the README kick missed by 8 mm and spiked; the in-between's end
        poses lost 2 cm). None when ``contact_weight`` is 0."""
        cfg = self.config
        weight = cfg.contact_weight if isinstance(cfg, LbfgsGuidance) else 0.0
        if not weight:
            return None
        with torch.no_grad():
            feet = self.decode(features.detach())[:, :, _CONTACT_JOINTS]                 # [B, T, 4, 3]
        step = torch.linalg.vector_norm(feet[:, 1:] - feet[:, :-1], dim=-1)
        contact = (step < PLANT_STEP_M) & (torch.maximum(feet[:, 1:, :, 1], feet[:, :-1, :, 1]) < PLANT_HEIGHT_M)
        left, right = (~mask[:, :, leg].flatten(1).any(1) for leg in _LEGS)      # [B] legs no key controls
        free = torch.stack([left, left, right, right], -1)[:, None, :].to(contact.device)
        return weight * (contact & free).to(features)

    @staticmethod
    def _contact_loss(joints: torch.Tensor, planted: torch.Tensor) -> torch.Tensor:
        """Σ planted · (world displacement of that foot joint to the next frame)²."""
        feet = joints[:, :, _CONTACT_JOINTS]
        return (planted[..., None] * (feet[:, 1:planted.shape[1] + 1] - feet[:, :planted.shape[1]]) ** 2).sum()

    def guide_fn(self, target: torch.Tensor, mask: torch.Tensor,
                 contacts: tuple[torch.Tensor, torch.Tensor] | None = None):
        """A ``guide_fn(mean, StepInfo) -> mean`` for :func:`omni.diffusion.sample`. The samples
        ``contacts = (features [B, T, 263], which [B] bool)`` names keep those features' planted
        feet on every step (a real walk laid onto the route alternates its feet); the others
        keep the step's clean estimate's (``info.x0_hat``) on the late steps only (measured: an
        early, noisy estimate pinned a tired walk's swinging feet in the air)."""
        target, mask = self._keys(target.detach(), mask)   # the same on every step: fill once

        def fn(mean: torch.Tensor, info: Any) -> torch.Tensor:
            late = info.t < self.config.late_threshold and info.x0_hat is not None
            fixed = (torch.zeros(mean.shape[0], dtype=torch.bool) if contacts is None
                     else contacts[1].cpu())
            reference = info.x0_hat if late else None
            if contacts is not None:
                walk = contacts[0].to(mean)
                reference = walk if reference is None else torch.where(fixed[:, None, None].to(mean.device),
                                                                       walk, reference)
            step_mask = self._check(mean, target, mask.to(mean.device))
            return self._guide(mean, info.t, info.variance, target.to(mean.device), step_mask,
                               reference=reference, reference_samples=fixed | late)

        return fn


def training_guidance(x_t: torch.Tensor, t: torch.Tensor, hint: torch.Tensor, hint_mask: torch.Tensor,
                      feature_norm: Any, hint_norm: Any, diffusion: Any = None, *, scale: float = 0.5,
                      iters: tuple[int, int] = (20, 100), late_threshold: int = 20) -> torch.Tensor:
    """Training-time guidance on x_t (spec §4.3): official rule with scale 0.5 (no 1/V),
    K = 100 if ``t[0] < 20`` else 20, Σ̃ = max(Σ_t, 0.01) decided from sample 0, frame 0 zeroed.

    ``x_t [B, T, 263]`` normalised, ``t [B]`` original (1000-step) timesteps, ``hint`` normalised
    ``[B, T, 22, 3]`` and ``hint_mask`` bool ``[B, T, 22, 3]``. Returns guided x_t (no grad).
    """
    from omni.diffusion import GaussianDiffusion

    if t.dim() != 1 or t.shape[0] != x_t.shape[0]:
        raise ValueError(f"t: expected shape [{x_t.shape[0]}], got {tuple(t.shape)}")
    diffusion = diffusion or _DEFAULT_DIFFUSION.setdefault("d", GaussianDiffusion())
    variance = torch.exp(torch.as_tensor(diffusion.posterior_log_variance_clipped)[t.cpu().long()])
    cfg = OfficialGuidance(iters_early=iters[0], iters_late=iters[1], late_threshold=late_threshold,
                           scale=scale, zero_frame0=True, variable="x_t", divide_by_keyframes=False)
    g = SpatialGuidance(cfg, feature_norm, hint_norm)
    mask = hint_mask.bool()
    return g(x_t, int(t[0]), variance, g.targets_from_hint(hint, mask), mask)


_DEFAULT_DIFFUSION: dict[str, Any] = {}
