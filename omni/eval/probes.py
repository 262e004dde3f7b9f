"""Kinematic prompt probes: does a motion *show* the action its prompt asked for?

A probe is a short list of interpretable criteria on a handful of kinematic features of one
motion (forward speed, turn angle, steps per second, which wrist rises above its shoulder and
whether it oscillates, torso lean, foot and pelvis heights, ...). A motion passes when every
criterion holds. The features are computed from lightly smoothed joints (a viewer integrates over
~0.1 s), in the body's own frame (heading from the hips and shoulders), so a probe asks what a
person watching would ask: is it walking backwards? is the *right* hand up and waving?

Calibration (one source of truth: :data:`PROBES`): every threshold was set from the real clips of
the label (train and test split of ``data/omni_mocap``) so that ≥ 90 % of the real **test** clips
of the label pass, and so that the probe fails on the motions a broken generator produces — the
decoding of Gaussian noise in feature space (what an untrained network outputs), a standing pose
with 5 cm of white jitter, and a real clip of the label frozen on one frame (see
:func:`adversarial_motions`). ``python -m omni quality`` re-measures all three on every run and
reports them beside the generated samples' pass rate, so a drifting calibration is visible.

Labels (:data:`ACTION_LABELS`) merge the datasets' content labels into actions a user asks for,
with the side taken *after* mirroring (a mirrored ``wave-left-hand`` clip is a right-hand wave).
Coordinates: metres, y up; a clip starts facing +z, so +x is the body's left.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from scipy.ndimage import gaussian_filter1d

from omni.motion import skeleton as sk
from omni.motion.representation import facing_yaw

__all__ = ["ACTION_LABELS", "PROBES", "Criterion", "Probe", "ProbeResult", "action_label", "motion_features",
           "run_probe", "adversarial_motions", "LOCOMOTION_LABELS"]

J = sk.JOINT_INDEX
_PELVIS, _NECK, _HEAD = J["pelvis"], J["neck"], J["head"]
_FEET = (J["left_foot"], J["right_foot"])
_WRISTS = {"left": J["left_wrist"], "right": J["right_wrist"]}
_SHOULDERS = {"left": J["left_shoulder"], "right": J["right_shoulder"]}
_END_EFFECTORS = (J["head"], J["left_wrist"], J["right_wrist"], J["left_foot"], J["right_foot"])

# Smoothing widths (Gaussian sigma, frames at 20 fps) and hysteresis bands of the counters.
SMOOTH_FAST, SMOOTH, SMOOTH_SLOW = 1.0, 2.0, 3.0
STEP_BAND_M = 0.08        # foot separation must swing beyond ±8 cm to count as a step
WAVE_BAND_M = 0.01        # a wave reverses the wrist's sideways motion by > ±1 cm
WAVE_DETREND_FRAMES = 4.0  # high-pass: remove the sigma-4 trend (slow arm travel) before counting
RAISED_BAND_M = 0.2       # frames within 20 cm of the wrist's highest point count as "raised"
WAVE_MIN_COUNT = 2        # a wave: at least two reversals of the raised wrist's sideways motion,
WAVE_MIN_SELECTIVITY = 3.0  # three times the head's sideways wiggle,
WAVING_MIN_PEAK_M = -0.25   # with the wrist at least up to 25 cm below its shoulder
EDGE_FRAMES = 5           # start / end heading and position are averaged over 5 frames


# ----------------------------------------------------------------------------- labels
ACTION_LABELS: tuple[str, ...] = (
    "walk", "run", "dash", "walk_back", "walk_left", "walk_right", "turn_left", "turn_right",
    "wave_left", "wave_right", "wave_both", "raise_left", "raise_right", "raise_both",
    "bow", "bye", "byebye", "kick", "punch", "slash", "dance", "jump",
)
"""Every action the report measures (clips of other labels — guide, call, respond — are skipped)."""

LOCOMOTION_LABELS: frozenset[str] = frozenset(
    {"walk", "run", "dash", "walk_back", "walk_left", "walk_right", "turn_left", "turn_right"})

_BANDAI_LABELS: dict[str, str] = {
    "walk": "walk", "run": "run", "dash": "dash", "walk-back": "walk_back", "walk-left": "walk_left",
    "walk-right": "walk_right", "walk-turn-left": "turn_left", "walk-turn-right": "turn_right",
    "wave-left-hand": "wave_left", "wave-right-hand": "wave_right", "wave-both-hands": "wave_both",
    "raise-up-left-hand": "raise_left", "raise-up-right-hand": "raise_right", "raise-up-both-hands": "raise_both",
    "bow": "bow", "bye": "bye", "byebye": "byebye", "kick": "kick", "punch": "punch", "slash": "slash",
    "dance-short": "dance", "dance-long": "dance",
}


def action_label(dataset: str, content: str, mirrored: bool = False) -> str | None:
    """The action of one clip (``meta.json``'s dataset / content / mirrored), or None if unmeasured.

    CMU descriptions: anything with 'jump' is ``jump``, with 'run' or 'jog' ``run``, with 'walk'
    or 'stride' ``walk``. Bandai labels map through ``_BANDAI_LABELS`` after a left/right swap
    for mirrored clips.
    """
    from omni.data.captions import cmu_action, mirrored_content

    text = str(content).strip().lower()
    if dataset == "cmu":
        return cmu_action(text)
    key = text.replace("_", "-").replace(" ", "-")
    if mirrored:
        key = mirrored_content(key)
    return _BANDAI_LABELS.get(key)


# ----------------------------------------------------------------------------- features
def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    return gaussian_filter1d(x, sigma, axis=0, mode="nearest")


def _heading(j: np.ndarray) -> np.ndarray:
    """Unwrapped facing angle per frame ``(T,)``, radians, 0 = +z, positive = turned to the left
    (+x); ``j`` ``(T, 22, 3)``."""
    return np.unwrap(facing_yaw(j))


def _reversals(x: np.ndarray, band: float) -> int:
    """Sign changes of x with hysteresis: x must leave ±band on the other side to count."""
    state, count = 0, 0
    for v in x:
        s = 1 if v > band else -1 if v < -band else 0
        if s and s != state:
            count += state != 0
            state = s
    return count


def _sideways_wiggle(j: np.ndarray, joint: int, left: np.ndarray) -> np.ndarray:
    """Band-passed (~1-5 Hz) sideways position of ``joint`` relative to the neck, (T,) metres."""
    sideways = ((j[:, joint] - j[:, _NECK]) * left).sum(-1)
    return sideways - _smooth(sideways, WAVE_DETREND_FRAMES)


def motion_features(joints: np.ndarray) -> dict[str, float]:
    """Kinematic features of one motion ``joints (T, 22, 3)`` metres, y up, 20 fps, T ≥ 2.

    Speeds in m/s, angles in degrees (turn > 0 = to the left), heights in metres. See the
    module docstring; the probe criteria name these keys.
    """
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (sk.NUM_JOINTS, 3) or j.shape[0] < 2:
        raise ValueError(f"joints: expected shape (T >= 2, {sk.NUM_JOINTS}, 3), got {j.shape}")
    if not np.isfinite(j).all():
        raise ValueError("joints: contains NaN or inf")
    n = j.shape[0]
    dur = (n - 1) / sk.FPS
    fast, mid, slow = _smooth(j, SMOOTH_FAST), _smooth(j, SMOOTH), _smooth(j, SMOOTH_SLOW)
    theta = _heading(mid)
    edge = min(EDGE_FRAMES, n)
    fwd = np.stack([np.sin(theta), np.zeros(n), np.cos(theta)], -1)     # (T, 3) facing
    left = np.stack([np.cos(theta), np.zeros(n), -np.sin(theta)], -1)   # (T, 3) the body's left
    f0, l0 = fwd[:edge].mean(0), left[:edge].mean(0)
    disp = mid[-edge:, _PELVIS].mean(0) - mid[:edge, _PELVIS].mean(0)
    disp[1] = 0.0
    span = max(n - edge, 1) / sk.FPS        # time between the centres of the two edge windows
    out: dict[str, float] = {
        "duration_s": dur,
        "forward_speed": float(disp @ f0 / span),
        "lateral_speed": float(disp @ l0 / span),
        "net_speed": float(np.linalg.norm(disp) / span),
        "turn_deg": float(np.degrees(theta[-edge:].mean() - theta[:edge].mean())),
    }
    # Steps: the feet's separation along the body's facing (and along the direction of travel,
    # for diagonal walks) swings from + to - once per step.
    sep = mid[:, _FEET[0]] - mid[:, _FEET[1]]
    travel = disp / max(np.linalg.norm(disp), 1e-9)
    steps = max(_reversals((sep * fwd).sum(-1), STEP_BAND_M), _reversals(sep @ travel, STEP_BAND_M))
    out["steps_per_s"] = steps / dur
    for side in ("left", "right"):
        w, s = _WRISTS[side], _SHOULDERS[side]
        rel = mid[:, w, 1] - mid[:, s, 1]
        rel_slow = slow[:, w, 1] - slow[:, s, 1]
        out[f"{side}_wrist_peak"] = float(rel.max())                       # highest, relative to the shoulder
        out[f"{side}_wrist_rise"] = float(rel_slow.max() - rel_slow.min())  # how far it travels up
        raised = rel >= rel.max() - RAISED_BAND_M
        wiggle = _sideways_wiggle(fast, w, left)[raised]
        out[f"{side}_wave_count"] = float(_reversals(wiggle, WAVE_BAND_M))
        # A wave moves this wrist, not the whole body: its wiggle against the head's (white
        # jitter and decoded noise give ~1, real waves 10-300, raised hands 5-30).
        head_rms = np.sqrt(np.mean(_sideways_wiggle(fast, _HEAD, left)[raised] ** 2))
        out[f"{side}_wave_selectivity"] = float(np.sqrt(np.mean(wiggle ** 2)) / max(head_rms, 1e-4))
        reach = ((mid[:, w] - mid[:, s]) * fwd).sum(-1)
        out[f"{side}_reach_range"] = float(reach.max() - reach.min())
        out[f"{side}_reach_speed"] = float(np.diff(reach).max() * sk.FPS)
        out[f"{side}_waving"] = float(rel.max() >= WAVING_MIN_PEAK_M and out[f"{side}_wave_count"] >= WAVE_MIN_COUNT
                                      and out[f"{side}_wave_selectivity"] >= WAVE_MIN_SELECTIVITY)
    out["waving_hands"] = out["left_waving"] + out["right_waving"]
    out["hand_gap"] = out["left_wrist_peak"] - out["right_wrist_peak"]
    out["wrist_distance_median"] = float(np.median(np.linalg.norm(mid[:, _WRISTS["left"]] - mid[:, _WRISTS["right"]],
                                                                  axis=-1)))
    torso = slow[:, _NECK] - slow[:, _PELVIS]
    pitch = np.degrees(np.arccos(np.clip(torso[:, 1] / np.maximum(np.linalg.norm(torso, axis=-1), 1e-9), -1, 1)))
    out["lean_deg"] = float(pitch.max() - pitch[:edge].mean())
    head_drop = (slow[:, _HEAD, 1] - slow[:, _PELVIS, 1])
    out["head_drop"] = float(head_drop[:edge].mean() - head_drop.min())
    feet_y = mid[:, list(_FEET), 1]
    out["foot_peak"] = float(feet_y.max())
    out["foot_rise"] = float((feet_y.max(0) - feet_y.min(0)).max())
    out["both_feet_off"] = float(fast[:, list(_FEET), 1].min(1).max())
    pelvis_y = mid[:, _PELVIS, 1]
    out["pelvis_rise"] = float(pelvis_y.max() - np.median(pelvis_y))
    rel_ee = slow[:, list(_END_EFFECTORS)] - slow[:, [_PELVIS]]
    out["activity"] = float(np.linalg.norm(np.diff(rel_ee, axis=0), axis=-1).mean() * sk.FPS)
    # Share of the end effectors' motion that is slow enough to see (< ~3 Hz): 1 for smooth
    # motion, small for frame-rate jitter.
    raw_ee = j[:, list(_END_EFFECTORS)] - j[:, [_PELVIS]]
    raw_speed = np.linalg.norm(np.diff(raw_ee, axis=0), axis=-1).mean()
    out["coherence"] = float(out["activity"] / sk.FPS / raw_speed) if raw_speed > 1e-9 else 0.0
    return out


# ----------------------------------------------------------------------------- probes
@dataclass(frozen=True)
class Criterion:
    """``low <= features[feature] <= high`` (either bound may be None); ``absolute`` uses |value|."""

    feature: str
    low: float | None = None
    high: float | None = None
    absolute: bool = False

    def value(self, feats: Mapping[str, float]) -> float:
        v = float(feats[self.feature])
        return abs(v) if self.absolute else v

    def holds(self, feats: Mapping[str, float]) -> bool:
        v = self.value(feats)
        return (self.low is None or v >= self.low) and (self.high is None or v <= self.high)

    def describe(self) -> str:
        name = f"|{self.feature}|" if self.absolute else self.feature
        if self.low is not None and self.high is not None:
            return f"{self.low:g} <= {name} <= {self.high:g}"
        return f"{name} >= {self.low:g}" if self.low is not None else f"{name} <= {self.high:g}"


@dataclass(frozen=True)
class ProbeResult:
    label: str
    passed: bool
    failed: tuple[str, ...]            # descriptions of the criteria that did not hold
    values: dict[str, float]           # the features the probe looked at

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "passed": self.passed, "failed": list(self.failed), "values": self.values}


@dataclass(frozen=True)
class Probe:
    """What a viewer checks for one action: every criterion must hold."""

    label: str
    summary: str
    criteria: tuple[Criterion, ...]

    def check(self, feats: Mapping[str, float]) -> ProbeResult:
        failed = tuple(c.describe() for c in self.criteria if not c.holds(feats))
        values = {c.feature: float(feats[c.feature]) for c in self.criteria}
        return ProbeResult(self.label, not failed, failed, values)


def _c(feature: str, low: float | None = None, high: float | None = None, absolute: bool = False) -> Criterion:
    return Criterion(feature, low, high, absolute)


def _steps(minimum: float) -> Criterion:
    return _c("steps_per_s", minimum)


def _coherent() -> Criterion:
    return _c("coherence", 0.5)


def _hand_up(side: str, others_down: bool) -> tuple[Criterion, ...]:
    """The wrist comes up to about shoulder height (feminine styles stop there) from low."""
    crit = [_c(f"{side}_wrist_peak", -0.2), _c(f"{side}_wrist_rise", 0.3)]
    if others_down:
        other = "right" if side == "left" else "left"
        crit.append(_c(f"{other}_wrist_rise", None, 0.3))
        crit.append(_c("hand_gap", 0.25) if side == "left" else _c("hand_gap", None, -0.25))
    return tuple(crit)


def _wave(side: str) -> tuple[Criterion, ...]:
    return (_c(f"{side}_wave_count", WAVE_MIN_COUNT), _c(f"{side}_wave_selectivity", WAVE_MIN_SELECTIVITY))


PROBES: dict[str, Probe] = {p.label: p for p in (
    Probe("walk", "steps forward at walking speed without turning much",
          (_steps(0.6), _c("forward_speed", 0.3, 2.2), _c("turn_deg", None, 45, absolute=True))),
    Probe("run", "steps forward at running speed",
          (_steps(1.0), _c("forward_speed", 1.3))),
    Probe("dash", "steps forward at sprinting speed",
          (_steps(1.0), _c("forward_speed", 2.2))),
    Probe("walk_back", "steps and moves backwards, facing forward",
          (_steps(0.5), _c("forward_speed", None, -0.3), _c("turn_deg", None, 60, absolute=True))),
    Probe("walk_left", "steps forward and drifts to the left without turning",
          (_steps(0.5), _c("forward_speed", 0.1), _c("lateral_speed", 0.15), _c("turn_deg", None, 45, absolute=True))),
    Probe("walk_right", "steps forward and drifts to the right without turning",
          (_steps(0.5), _c("forward_speed", 0.1), _c("lateral_speed", None, -0.15),
           _c("turn_deg", None, 45, absolute=True))),
    Probe("turn_left", "steps and turns left by 45 degrees or more",
          (_steps(0.5), _c("turn_deg", 45))),
    Probe("turn_right", "steps and turns right by 45 degrees or more",
          (_steps(0.5), _c("turn_deg", None, -45))),
    Probe("raise_left", "the left wrist comes up to shoulder height or above; the right stays down",
          _hand_up("left", True)),
    Probe("raise_right", "the right wrist comes up to shoulder height or above; the left stays down",
          _hand_up("right", True)),
    Probe("raise_both", "both wrists come up to shoulder height or above",
          _hand_up("left", False) + _hand_up("right", False)),
    Probe("wave_left", "the left hand is up and moves side to side; the right stays down",
          _hand_up("left", True) + _wave("left")),
    Probe("wave_right", "the right hand is up and moves side to side; the left stays down",
          _hand_up("right", True) + _wave("right")),
    Probe("wave_both", "both hands are up and move side to side",
          _hand_up("left", False) + _hand_up("right", False) + _wave("left") + _wave("right")),
    Probe("bow", "the torso pitches forward and the head drops, standing in place",
          (_c("lean_deg", 15), _c("head_drop", 0.08), _c("net_speed", None, 0.2))),
    Probe("bye", "a hand is up and waves, standing in place",
          (_c("waving_hands", 1), _c("net_speed", None, 0.2))),
    Probe("byebye", "both hands are up and wave, standing in place",
          (_c("min_wrist_peak", -0.2), _c("waving_hands", 1), _c("net_speed", None, 0.2))),
    Probe("kick", "a foot swings up to 50 cm or higher",
          (_c("foot_peak", 0.5), _c("foot_rise", 0.4))),
    Probe("punch", "a wrist shoots forward and back at chest height, standing in place",
          (_c("max_reach_range", 0.15), _c("max_reach_speed", 1.0), _c("max_wrist_peak", -0.15, 0.25),
           _c("net_speed", None, 0.3))),
    Probe("slash", "both hands, held together, swing up above the shoulders and down",
          (_c("min_wrist_peak", 0.1), _c("min_wrist_rise", 0.4), _c("wrist_distance_median", None, 0.3))),
    Probe("dance", "the limbs keep moving smoothly, mostly in place",
          (_c("activity", 0.06), _coherent(), _c("foot_peak", 0.1), _c("net_speed", None, 0.4))),
    Probe("jump", "both feet leave the floor and the pelvis rises",
          (_c("both_feet_off", 0.15), _c("pelvis_rise", 0.15))),
)}
assert set(PROBES) == set(ACTION_LABELS)


def _with_summaries(feats: dict[str, float]) -> dict[str, float]:
    """Side-agnostic summaries for probes that accept either hand (bye, punch, slash...)."""
    sides = ("left", "right")
    for key in ("wrist_rise", "wrist_peak", "reach_range", "reach_speed"):
        vals = [feats[f"{s}_{key}"] for s in sides]
        feats[f"max_{key}"], feats[f"min_{key}"] = max(vals), min(vals)
    return feats


def probe_features(joints: np.ndarray) -> dict[str, float]:
    """:func:`motion_features` plus the either-hand summaries the probes use."""
    return _with_summaries(motion_features(joints))


def run_probe(label: str, joints: np.ndarray, feats: Mapping[str, float] | None = None) -> ProbeResult:
    """Check ``joints (T, 22, 3)`` against the probe of ``label`` (features computed if not given)."""
    if label not in PROBES:
        raise ValueError(f"label: no probe for {label!r}; expected one of {', '.join(ACTION_LABELS)}")
    return PROBES[label].check(probe_features(joints) if feats is None else feats)


# ----------------------------------------------------------------------------- adversaries
def adversarial_motions(real: np.ndarray, feature_norm: Any, seed: int = 0) -> dict[str, np.ndarray]:
    """Motions every probe must reject, built around one real clip ``real (T, 22, 3)``.

    * ``noise``: Gaussian noise in the normalised 263-d feature space, de-normalised with
      ``feature_norm`` and decoded (what an untrained network generates);
    * ``jitter``: the clip's first pose held still with 5 cm of white noise on every joint;
    * ``frozen_start`` / ``frozen_middle``: the clip frozen on its first / middle frame.
    Returns name -> joints (T, 22, 3).
    """
    import torch

    from omni.motion.representation import features_to_joints

    real = np.asarray(real, dtype=np.float64)
    n = real.shape[0]
    rng = np.random.default_rng(seed)
    x = torch.from_numpy(rng.standard_normal((n, sk.FEATURE_DIM)).astype(np.float32))
    noise = features_to_joints(feature_norm.denormalize(x)).numpy().astype(np.float64)
    return {
        "noise": noise,
        "jitter": np.repeat(real[:1], n, 0) + rng.normal(0.0, 0.05, real.shape),
        "frozen_start": np.repeat(real[:1], n, 0),
        "frozen_middle": np.repeat(real[n // 2:n // 2 + 1], n, 0),
    }

