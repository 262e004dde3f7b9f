"""The studio's sampling knobs ("Advanced"): which ones exist, and which preset each one acts on.

Every knob maps to one ``OmniControlPipeline.generate`` override, i.e. to one field of the
preset's typed :class:`omni.sampling.SamplingConfig` or of its guidance rule's config
(:class:`omni.guidance.RuleGuidance`), so a knob is only offered (and only accepted) where that
field exists, which is where it changes the result: the L-BFGS presets (``fast``, ``default``)
have no step size, the official rule of ``paper`` has no early-exit tolerance. Preset values come
from ``omni.pipeline.PRESETS`` (one source of truth); a blank knob means "the preset's value".
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from omni.pipeline import PRESETS as ENGINE_PRESETS
from omni.sampling import OVERRIDES

PRESETS: tuple[str, ...] = tuple(ENGINE_PRESETS)
ANY_RULE = "*"


@dataclass(frozen=True)
class Knob:
    """One advanced setting. ``scale``: engine value = UI value × scale (e.g. cm → m)."""
    name: str
    label: str
    override: str                 # keyword of OmniControlPipeline.generate
    lo: float
    hi: float
    integer: bool
    rules: tuple[str, ...]        # guidance rules whose config has its field (ANY_RULE: a sampling field)
    scale: float = 1.0
    needs_control: bool = False   # spatial-guidance knobs do nothing without keyframes
    info: str = ""

    def applies_to(self, preset: str) -> bool:
        return ANY_RULE in self.rules or rule_of(preset) in self.rules

    def preset_value(self, preset: str) -> float | int | None:
        """The preset's own value, in UI units (the placeholder of a blank field)."""
        config = ENGINE_PRESETS[preset]
        field = OVERRIDES.get(self.override)
        value = getattr(config, self.override) if field is None else getattr(config.guidance, field, None)
        if value is None:
            return None
        value = value / self.scale
        return int(round(value)) if self.integer else round(float(value), 4)

    def parse(self, raw: Any, preset: str) -> float | int | None:
        """UI / API value → engine value; None for blank; ValueError naming the knob."""
        if raw is None or (isinstance(raw, str) and not raw.strip()):
            return None
        if isinstance(raw, bool):
            raise ValueError(f"{self.name}: {raw!r} is not a number")
        try:
            v = float(raw)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name}: {raw!r} is not a number") from None
        if not math.isfinite(v) or not self.lo <= v <= self.hi:
            raise ValueError(f"{self.name}: {raw!r} is outside {self.lo:g}–{self.hi:g}")
        if self.integer and v != int(v):
            raise ValueError(f"{self.name}: {raw!r} is not a whole number")
        if not self.applies_to(preset):
            raise ValueError(f"{self.name}: has no effect with preset {preset!r} "
                             f"({rule_of(preset)} guidance); leave it blank")
        return int(v) if self.integer else v * self.scale


def rule_of(preset: str) -> str:
    return ENGINE_PRESETS[preset].guidance.rule


def _rules_reading(override: str) -> tuple[str, ...]:
    """The guidance rules whose typed config has the field ``override`` sets."""
    from omni.guidance import RULE_CONFIGS

    return tuple(rule for rule, cls in RULE_CONFIGS.items() if OVERRIDES[override] in cls.field_names())


KNOBS: tuple[Knob, ...] = (
    Knob("cfg_scale", "CFG scale (text)", "cfg_scale", 0.0, 20.0, False, (ANY_RULE,),
         info="how strongly the prompt is followed"),
    Knob("steps", "Denoising steps", "steps", 1, 1000, True, (ANY_RULE,),
         info="fewer is faster and rougher"),
    Knob("guidance_iters", "Guidance iterations per step", "guidance_iters", 0, 1000, True,
         _rules_reading("guidance_iters"),
         needs_control=True, info="K_e: spatial-guidance iterations on every step"),
    Knob("guidance_iters_late", "Iterations on the last steps", "guidance_iters_late", 0, 1000, True,
         _rules_reading("guidance_iters_late"),
         needs_control=True, info="K_l: iterations on the final steps"),
    Knob("guidance_tol_cm", "Stop guidance at error (cm)", "guidance_tol", 0.05, 50.0, False,
         ("lbfgs",),   # the fixed-step rules read tol too, but the official method has no early exit
         scale=0.01, needs_control=True, info="early exit once every keyframe is this close"),
    Knob("guidance_strength", "Guidance step size (numerator)", "guidance_strength", 0.01, 200.0, False,
         _rules_reading("guidance_strength"), needs_control=True, info="the official rule's 20 in 20·Σ/V"),
    Knob("guidance_bone_weight", "Bone rigidity near keys", "guidance_bone_weight", 0.0, 1000.0, False,
         _rules_reading("guidance_bone_weight"), needs_control=True,
         info="keeps bones their length where keys pull the body into a new pose (a sit: 30)"),
    Knob("guidance_polish_accel", "Polish smoothness", "guidance_polish_accel", 0.0, 100.0, False,
         ("lbfgs",),   # the official rule reads it too, but the paper preset never polishes
         needs_control=True, info="how smooth the final polish keeps the controlled joints (a sit: 1)"),
)
KNOB_BY_NAME: dict[str, Knob] = {k.name: k for k in KNOBS}


def parse_knobs(values: dict[str, Any] | None, preset: str) -> dict[str, float | int]:
    """``{knob name: raw}`` → ``{generate override: value}`` (blank ones dropped)."""
    out: dict[str, float | int] = {}
    if values is not None and not isinstance(values, dict):
        raise ValueError(f"knobs: expected a mapping of setting names to values, got {type(values).__name__}")
    for name, raw in (values or {}).items():
        if name not in KNOB_BY_NAME:
            raise ValueError(f"{name}: unknown setting; expected one of {', '.join(KNOB_BY_NAME)}")
        value = KNOB_BY_NAME[name].parse(raw, preset)
        if value is not None:
            out[KNOB_BY_NAME[name].override] = value
    return out


def preset_summary(preset: str) -> str:
    """One line: what the preset does, with the values a blank knob keeps."""
    parts = [f"{k.label.lower()} {k.preset_value(preset)}" for k in KNOBS
             if k.applies_to(preset) and k.preset_value(preset) is not None]
    return f"`{preset}` · {rule_of(preset)} guidance · " + " · ".join(parts)
