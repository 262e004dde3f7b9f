"""The quality report: what a viewer sees, measured (``python -m omni quality``).

Four parts, all on the test split of a built dataset (``meta.json`` gives each clip's labels):

1. **Prompt following** — for every action label (``omni.eval.probes.ACTION_LABELS``), samples
   generated from hand-written user-style prompts (``omni.eval.prompts``) are checked by the
   label's kinematic probe. Beside the generated pass rate the report re-measures the probe's
   calibration: its pass rate on the real clips of the label and on motions it must reject
   (decoded feature noise, jitter, a frozen clip).
2. **Realism vs real clips of the same label** — acceleration, jerk, skating, bone-length
   variation, foot-contact alternation, floor penetration / floating, speed spikes
   (``omni.eval.realism``) of those samples against the real clips of the label.
3. **Control without teleports** — sparse (1, 2, 5 keys), dense (25 %, 100 % of frames) and
   in-betweening controls taken from real test clips: the keyframe error *and* the second
   difference at the keyframes, the error one and two frames off, bone-length jumps around the
   keys (``omni.eval.smoothness.keyframe_spike_metrics``), speed spikes; the real clip under the
   same mask is the reference row.
4. **Text–motion evaluator** — FID, R-precision with a 32-candidate pool (the official protocol,
   independent of any batch size), matching score and diversity of text-only samples of test
   captions, with the real motions of the same items as the reference.

Every sample goes through ``OmniControlPipeline.generate`` — the call the studio makes — with the
chosen preset and any extra keyword options (``options``), so the report measures exactly what a
user gets. Labels without a real test clip (kick, dance, jump in our split) use their train clips
as the reference, and the report says so.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from tqdm.auto import tqdm

from omni.control import inbetween
from omni.data.loader import keyframe_count, read_texts
from omni.motion import skeleton as sk
from omni.motion.foot_cleanup import clean_feet

from . import metrics, smoothness
from .probes import ACTION_LABELS, LOCOMOTION_LABELS, PROBES, action_label, adversarial_motions, probe_features
from .prompts import USER_PROMPTS
from .realism import REALISM_KEYS, realism_metrics

SCHEMA = "omnicontrol-studio/quality/1"
CONTROL_SETTINGS: tuple[str, ...] = ("sparse_1", "sparse_2", "sparse_5", "dense_25", "dense_100", "inbetween")
CONTROL_KEYS: tuple[str, ...] = (
    "error_mean_cm", "error_max_cm", "keyframe_spike_share", "max_keyframe_accel_cm", "neighbor_error_cm",
    "neighbor_excess_share", "neighbor2_error_cm", "bone_jump_cm", "bone_cv_pct", "speed_spike_share",
    "accel_m_s2", "skating",
)
ADVERSARIES: tuple[str, ...] = ("noise", "jitter", "frozen_start", "frozen_middle")
R_PRECISION_POOL = 32        # the official protocol: each text against 31 other motions
MIN_CONTROL_FRAMES = 40      # control clips long enough for 5 keys with free neighbours
ADVERSARY_CLIPS = 8          # real clips per label the adversaries are built from
EMBED_BATCH = 64
# GenerationResult.settings that change per call (not part of "what the report ran with")
VOLATILE_SETTINGS = frozenset({"seed", "num_samples", "length", "model_frames", "timing", "guidance_iterations",
                               "guidance_applied", "checkpoint"})


@dataclass
class QualityConfig:
    """Options of ``python -m omni quality`` (sizes, generation settings, what to measure)."""

    num_samples: int = 256            # text-only samples of test captions for FID / R-precision
    prompt_seeds: int = 2             # samples per user prompt (4 prompts per label)
    # ... and at the studio's default length (sk.DEFAULT_SECONDS) instead of the label's real
    # median length: what a user who sets no length sees (a run's bank clip is shorter)
    default_length_seeds: int = 1
    control_samples: int = 12         # samples per control setting (joints cycle over the six)
    labels: Sequence[str] = ACTION_LABELS
    control_settings: Sequence[str] = CONTROL_SETTINGS
    preset: str = "default"
    steps: int | None = None
    options: dict[str, Any] = field(default_factory=dict)   # extra OmniControlPipeline.generate kwargs
    seed: int = 0
    diversity_times: int = 300

    def __post_init__(self) -> None:
        self.labels = tuple(self.labels)
        self.control_settings = tuple(self.control_settings)
        bad = [lab for lab in self.labels if lab not in PROBES]
        if bad:
            raise ValueError(f"labels: unknown label {bad[0]!r}; expected any of {', '.join(ACTION_LABELS)}")
        bad = [s for s in self.control_settings if s not in CONTROL_SETTINGS]
        if bad:
            raise ValueError(f"control_settings: unknown setting {bad[0]!r}; expected any of "
                             f"{', '.join(CONTROL_SETTINGS)}")
        for name in ("num_samples", "prompt_seeds", "default_length_seeds", "control_samples", "diversity_times"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{name}: must be a non-negative integer, got {v!r}")
        if not 1 <= self.prompt_seeds <= 64:
            # the probe and realism tables are built from these samples: none would leave the
            # report without its first two sections (the generator refused 0 only minutes in)
            raise ValueError(f"prompt_seeds: 1 to 64 samples per prompt, got {self.prompt_seeds}")
        if not isinstance(self.options, dict) or any(not isinstance(k, str) for k in self.options):
            raise ValueError("options: must be a dict of keyword options for OmniControlPipeline.generate")


# ----------------------------------------------------------------------------- real clips
@dataclass(frozen=True)
class Clip:
    """One clip of the dataset with its action label (None if no probe measures it)."""

    clip_id: str
    label: str | None
    split: str
    length: int


def load_clips(data: str | Path) -> list[Clip]:
    """Every clip of ``meta.json`` (written by ``python -m omni.data build``) with its label."""
    data = Path(data)
    meta_file = data / "meta.json"
    if not meta_file.is_file():
        raise ValueError(f"data: {meta_file} not found (the quality report needs the per-clip labels that "
                         "`python -m omni.data build` writes)")
    try:
        meta = json.loads(meta_file.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"data: {meta_file} is not valid JSON ({err})") from None
    clips = []
    for cid, m in sorted(meta.items()):
        try:
            label = action_label(m["dataset"], m["content"], bool(m.get("mirrored", False)))
            clips.append(Clip(cid, label, str(m["split"]), int(m["length"])))
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"data: {meta_file} entry {cid!r} lacks dataset/content/split/length ({err})") from None
    return clips


def load_joints(data: Path, clip_id: str) -> np.ndarray:
    """``new_joints/<id>.npy`` as float64 (T, 22, 3); a clear error for a missing or broken file."""
    path = Path(data) / "new_joints" / f"{clip_id}.npy"
    if not path.is_file():
        raise ValueError(f"data: {path} not found")
    j = np.load(path, allow_pickle=False).astype(np.float64)
    if j.ndim != 3 or j.shape[1:] != (sk.NUM_JOINTS, 3) or not np.isfinite(j).all():
        raise ValueError(f"data: {path} is not a finite (T, 22, 3) joint array")
    return j


def reference_clips(clips: Sequence[Clip], labels: Sequence[str]) -> dict[str, tuple[str, list[Clip]]]:
    """label -> (split, clips): the test clips of each label, else its train and val clips."""
    out: dict[str, tuple[str, list[Clip]]] = {}
    for lab in labels:
        test = [c for c in clips if c.label == lab and c.split == "test"]
        if test:
            out[lab] = ("test", test)
            continue
        other = [c for c in clips if c.label == lab and c.split in ("train", "val")]
        if other:
            out[lab] = ("train", other)
    return out


def _mean(rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for k in keys:
        vals = [r[k] for r in rows if r.get(k) is not None]
        out[k] = float(np.mean(vals)) if vals else None
    return out


def real_reference(data: Path, refs: dict[str, tuple[str, list[Clip]]], feature_norm: Any, seed: int
                   ) -> tuple[dict[str, dict[str, Any]], dict[str, np.ndarray]]:
    """Per label: the probe's pass rate on the real clips and on its adversaries, and the real
    clips' mean realism. Also returns one real clip per label (for the filmstrip)."""
    out, examples = {}, {}
    for lab, (split, clips) in refs.items():
        probe = PROBES[lab]
        passed, realism, lengths, typical = [], [], [], []
        adv = {name: [] for name in ADVERSARIES}
        for i, c in enumerate(clips):
            j = load_joints(data, c.clip_id)
            lengths.append(len(j))
            passed.append(probe.check(probe_features(j)).passed)
            if len(j) >= 4:
                realism.append(realism_metrics(j))
                if passed[-1]:
                    typical.append((realism[-1]["accel_m_s2"], c.clip_id))
            if i < ADVERSARY_CLIPS:
                for name, motion in adversarial_motions(j, feature_norm, seed=seed + i).items():
                    adv[name].append(probe.check(probe_features(motion)).passed)
        if typical:  # the filmstrip shows a typical clip: median acceleration among those that pass
            examples[lab] = load_joints(data, sorted(typical)[len(typical) // 2][1])
        out[lab] = {
            "split": split, "num_clips": len(clips), "real_pass_rate": float(np.mean(passed)),
            "adversary_pass_rate": {k: float(np.mean(v)) if v else None for k, v in adv.items()},
            "median_length": int(np.median(lengths)),
            "realism": _mean(realism, REALISM_KEYS),
        }
    return out, examples


# ----------------------------------------------------------------------------- generation
class Generator:
    """``OmniControlPipeline.generate`` with the report's fixed preset, steps and options; times it."""

    RESERVED = frozenset({"text", "control", "length", "seed", "num_samples", "preset", "steps", "progress",
                          "should_stop"})

    def __init__(self, pipe: Any, preset: str, steps: int | None, options: dict[str, Any]) -> None:
        self.pipe, self.preset, self.steps, self.options = pipe, preset, steps, dict(options)
        self.seconds, self.samples = 0.0, 0
        self.settings_seen: dict[str, dict[str, Any]] = {}   # "text" / "control" -> what generate() used
        self._check_options()

    @property
    def foot_cleanup(self) -> bool:
        """Are the samples already foot-cleaned (``--option foot_cleanup=true``)?"""
        return bool(self.options.get("foot_cleanup", False))

    def _check_options(self) -> None:
        """Validate everything before the long run: each option must be a keyword of
        ``generate`` or one of its overrides, and the overrides must pass ``check_inputs``."""
        import inspect

        from omni.sampling import OVERRIDES as _OVERRIDES

        params = inspect.signature(self.pipe.generate).parameters
        named = {k for k, p in params.items() if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
        for key in self.options:
            if key in self.RESERVED:
                raise ValueError(f"option {key}: set by the report itself (use its own flag), not an option")
            if key not in named and key not in _OVERRIDES:
                raise ValueError(f"option {key}: OmniControlPipeline.generate has no such option; expected one of "
                                 f"{', '.join(sorted((named - self.RESERVED) | set(_OVERRIDES)))}")
        self.pipe.check_inputs("", None, None, 0, 1, self.preset, self.steps, None,
                               {k: v for k, v in self.options.items() if k in _OVERRIDES})

    def __call__(self, text: str, length: int | None = None, control: Any = None, seed: int = 0,
                 num_samples: int = 1) -> Any:
        t0 = time.perf_counter()
        res = self.pipe.generate(text, control=control, length=length, seed=seed, num_samples=num_samples,
                                 preset=self.preset, steps=self.steps, **self.options)
        self.seconds += time.perf_counter() - t0
        self.samples += num_samples
        kind = "control" if control is not None else "text"
        if kind not in self.settings_seen:
            self.settings_seen[kind] = {k: v for k, v in getattr(res, "settings", {}).items()
                                        if k not in VOLATILE_SETTINGS}
        return res


def prompt_following(gen: Generator, cfg: QualityConfig, lengths: dict[str, int], bar: tqdm | None,
                     seeds: int | None = None) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """Generate every user prompt of every label ``seeds`` (default ``prompt_seeds``) times at
    the label's ``lengths``; probe and measure each.

    Returns per-sample records and one generated motion per label (for the filmstrip).
    """
    seeds = cfg.prompt_seeds if seeds is None else seeds
    records, examples = [], {}
    for lab in cfg.labels:
        length = lengths.get(lab, sk.MAX_FRAMES)
        # seeded by the label's place among all labels, not in this run's list: ``--labels bye``
        # generates the full report's bye samples (with its place in the list, other ones: bye
        # 44 % where the full report's were 69 %)
        li = ACTION_LABELS.index(lab)
        for pi, prompt in enumerate(USER_PROMPTS[lab]):
            seed = cfg.seed + 1000 * li + pi
            res = gen(prompt, length=length, seed=seed, num_samples=seeds)
            for si, joints in enumerate(res.joints):
                feats = probe_features(joints)
                result = PROBES[lab].check(feats)
                # the studio shows a motion with its foot cleanup on (a toggle, on by default):
                # measure what it shows too, on the same sample
                cleaned = clean_feet(joints, res.features[si])[0] if not gen.foot_cleanup else joints
                records.append({"label": lab, "prompt": prompt, "seed": seed, "sample": si, "length": length,
                                "passed": result.passed, "failed": list(result.failed), "values": result.values,
                                "realism": realism_metrics(joints), "realism_cleaned": realism_metrics(cleaned)})
                examples.setdefault(lab, joints.astype(np.float64))
            if bar is not None:
                bar.update(seeds)
    return records, examples


def control_spec(setting: str, joints: np.ndarray, joint: int, rng: np.random.Generator) -> dict[str, Any]:
    """A control taken from a real clip ``joints (T, 22, 3)``: ``sparse_k`` (k keys of ``joint``),
    ``dense_p`` (p % of the frames of ``joint``) or ``inbetween`` (the six joints at the first
    and last frame). Frames are drawn as the official evaluation does (uniform, no repeats)."""
    n = joints.shape[0]
    if setting == "inbetween":
        return inbetween(joints).to_dict()
    kind, value = setting.split("_")
    count = keyframe_count(int(value), n)
    frames = np.sort(rng.choice(n, size=count, replace=False))
    points = [[int(f), *(round(float(v), 6) for v in joints[f, joint])] for f in frames]
    return {"length": int(n), "joints": {sk.JOINT_NAMES[joint]: points}}


def _free_neighbours(mask: np.ndarray) -> bool:
    """Does any keyframe of ``mask (T, 22, 3)`` have an uncontrolled frame beside it?"""
    keyed = mask.any(-1)                                               # (T, 22)
    free = ~keyed
    left = np.zeros_like(keyed)
    left[1:] = free[:-1]
    right = np.zeros_like(keyed)
    right[:-1] = free[1:]
    return bool((keyed & (left | right)).any())


def _control_row(joints: np.ndarray, target: np.ndarray, mask: np.ndarray) -> dict[str, float | None]:
    """Every :data:`CONTROL_KEYS` measure of one motion under one control (metres -> cm)."""
    err = metrics.keyframe_errors(joints[None], target[None], mask[None])[0][mask.any(-1)]
    spikes = smoothness.keyframe_spike_metrics(joints[None], target, mask)[0]
    real = realism_metrics(joints)
    has_free = _free_neighbours(mask)
    cm = lambda v: None if v is None else float(v) * 100.0  # noqa: E731
    return {
        "error_mean_cm": cm(err.mean()), "error_max_cm": cm(err.max()),
        "keyframe_spike_share": spikes["keyframe_spike_share"],
        "max_keyframe_accel_cm": cm(spikes["max_keyframe_accel_m"]),
        "neighbor_error_cm": cm(spikes["neighbor_error_m"]) if has_free else None,
        "neighbor_excess_share": spikes["neighbor_excess_share"] if has_free else None,
        "neighbor2_error_cm": cm(spikes["neighbor2_error_m"]) if has_free else None,
        "bone_jump_cm": cm(spikes["bone_jump_m"]),
        "bone_cv_pct": real["bone_cv_pct"], "speed_spike_share": real["speed_spike_share"],
        "accel_m_s2": real["accel_m_s2"], "skating": real["skating"],
    }


def control_quality(gen: Generator, data: Path, clips: Sequence[Clip], cfg: QualityConfig, bar: tqdm | None
                    ) -> tuple[dict[str, dict[str, Any]], list[dict[str, Any]]]:
    """Per control setting: mean :data:`CONTROL_KEYS` of generated and real motion; plus one
    example per setting (joints, target, mask, controlled joint) for the figure."""
    pool = [c for c in clips if c.split == "test" and c.length >= MIN_CONTROL_FRAMES]
    if not pool:
        pool = [c for c in clips if c.length >= MIN_CONTROL_FRAMES] or list(clips)
    out, examples = {}, []
    for si, setting in enumerate(cfg.control_settings):
        rng = np.random.default_rng([cfg.seed, si])
        order = rng.permutation(len(pool))
        gen_rows, real_rows, samples = [], [], []
        for k in range(cfg.control_samples):
            clip = pool[int(order[k % len(pool)])]
            real = load_joints(data, clip.clip_id)[:sk.MAX_FRAMES]
            joint = sk.CONTROLLABLE_JOINTS[k % len(sk.CONTROLLABLE_JOINTS)]
            spec = control_spec(setting, real, joint, rng)
            text = read_texts(data / "texts" / f"{clip.clip_id}.txt")[0][0]
            res = gen(text, control=spec, seed=cfg.seed + 100 * si + k)
            g = res.joints[0].astype(np.float64)
            gen_rows.append(_control_row(g, res.target, res.target_mask))
            real_rows.append(_control_row(real, res.target, res.target_mask))
            samples.append({"clip": clip.clip_id, "text": text,
                            "joint": "six joints" if setting == "inbetween" else sk.JOINT_NAMES[joint],
                            "num_keyframes": int(res.target_mask.any(-1).sum()), **gen_rows[-1]})
            if k == si % cfg.control_samples:   # each setting's example on another joint
                examples.append({"setting": setting, "text": text, "joint": samples[-1]["joint"], "joints": g,
                                 "real": real, "target": res.target, "mask": res.target_mask})
            if bar is not None:
                bar.update(1)
        out[setting] = {"generated": _mean(gen_rows, CONTROL_KEYS), "real": _mean(real_rows, CONTROL_KEYS),
                        "num_samples": len(gen_rows), "samples": samples}
    return out, examples


def evaluator_metrics(gen: Generator, data: Path, clips: Sequence[Clip], evaluator: Any, cfg: QualityConfig,
                      bar: tqdm | None) -> dict[str, Any]:
    """FID, R-precision (pool of 32), matching score and diversity of text-only samples of test
    captions; FID against the embeddings of every test motion (the official ground truth), and
    the same numbers for the real motions of the sampled items."""
    from .evaluator_training import TokenLookup, caption_tokens

    test = [c for c in clips if c.split == "test"]
    if len(test) < 2:
        raise ValueError(f"data: FID needs at least 2 test motions, {data} has {len(test)}")
    tokens = TokenLookup(caption_tokens(data))
    feats_dir = Path(data) / "new_joint_vecs"

    unit = int(evaluator.config.unit_length)

    def motion_emb(features: list[np.ndarray]) -> np.ndarray:
        """Zero-padded batches; lengths cut to a multiple of the evaluator's unit (T2M's crop)."""
        rows = []
        for s in range(0, len(features), EMBED_BATCH):
            chunk = features[s:s + EMBED_BATCH]
            lens = np.array([max(unit, len(f) // unit * unit) for f in chunk])
            batch = np.zeros((len(chunk), sk.MAX_FRAMES, sk.FEATURE_DIM), np.float32)
            for i, f in enumerate(chunk):
                batch[i, :len(f)] = f[:sk.MAX_FRAMES]
            rows.append(evaluator.motion_embeddings(batch, lens))
        return np.concatenate(rows)

    ref_emb = motion_emb([np.load(feats_dir / f"{c.clip_id}.npy")[:sk.MAX_FRAMES] for c in test])
    ref_stats = metrics.activation_stats(ref_emb)
    rng = np.random.default_rng(cfg.seed + 7)
    order = rng.permutation(len(test))
    items = [test[int(order[i % len(test)])] for i in range(cfg.num_samples)]
    texts, real_feats, gen_feats = [], [], []
    for i, clip in enumerate(items):
        caps = read_texts(data / "texts" / f"{clip.clip_id}.txt")
        text = caps[int(rng.integers(len(caps)))][0]
        real = np.load(feats_dir / f"{clip.clip_id}.npy")[:sk.MAX_FRAMES]
        res = gen(text, length=max(sk.MIN_FRAMES, len(real)), seed=cfg.seed + 5000 + i)
        texts.append(text)
        real_feats.append(real)
        gen_feats.append(res.features[0])
        if bar is not None:
            bar.update(1)
    text_emb = evaluator.text_embeddings(tokens(texts))

    def row(emb: np.ndarray) -> dict[str, float]:
        n = emb.shape[0]
        r = metrics.r_precision(text_emb, emb, top_k=3, batch=R_PRECISION_POOL)
        return {"fid": metrics.frechet_distance(*metrics.activation_stats(emb), *ref_stats),
                "r_top1": float(r[0]), "r_top2": float(r[1]), "r_top3": float(r[2]),
                "matching": metrics.matching_score(text_emb, emb, batch=R_PRECISION_POOL),
                "diversity": metrics.diversity(emb, min(cfg.diversity_times, n - 1), cfg.seed)}

    return {"num_samples": len(items), "pool": R_PRECISION_POOL, "reference_motions": len(test),
            "generated": row(motion_emb(gen_feats)), "real": row(motion_emb(real_feats)),
            "r_precision_pools": len(items) // R_PRECISION_POOL if len(items) >= R_PRECISION_POOL else 1}


def every_style_reference(data: Path, clips: Sequence[Clip], labels: Sequence[str]) -> dict[str, dict[str, float]]:
    """label -> ``{"accel_m_s2", "probe_pass_rate", "num_clips"}``: the mean acceleration of every
    clip of the label, all splits, and the share of them its probe passes. Why beside the test
    split's: a Bandai label's 4 test takes are 2 of its ~15 styles (bye: active and happy, 1.7
    m/s², its train takes 1.2; byebye: chimpira and feminine, 0.6, its train takes 2.1), so an
    unstyled prompt's motion compared with them alone reads as 2.9x too much where it is 0.8x the
    label's takes; and a probe calibrated on them can fail whole styles of real takes (bye: the
    feminine, not-confident and sad goodbyes, 8 of its 32 takes, meet no wave criterion), so a
    prompt that asks for such a style ("a woman waves bye-bye") fails it on real motion too."""
    out: dict[str, dict[str, float]] = {}
    for lab in labels:
        joints = [j for c in clips if c.label == lab for j in [load_joints(data, c.clip_id)] if len(j) >= 4]
        if joints:
            out[lab] = {"accel_m_s2": float(np.mean([smoothness.mean_acceleration(j)[0] for j in joints])),
                        "probe_pass_rate": float(np.mean([PROBES[lab].check(probe_features(j)).passed
                                                          for j in joints])),
                        "num_clips": len(joints)}
    return out


# ----------------------------------------------------------------------------- the report
def _label_tables(cfg: QualityConfig, real: dict[str, dict[str, Any]], records: list[dict[str, Any]],
                  every_style: dict[str, dict[str, float]] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    probes, realism = {}, {}
    for lab in cfg.labels:
        recs = [r for r in records if r["label"] == lab]
        fails: dict[str, int] = {}
        for r in recs:
            for f in r["failed"]:
                fails[f] = fails.get(f, 0) + 1
        ref = real.get(lab)
        probes[lab] = {
            "summary": PROBES[lab].summary, "criteria": [c.describe() for c in PROBES[lab].criteria],
            "prompts": list(USER_PROMPTS[lab]), "generated_pass_rate": float(np.mean([r["passed"] for r in recs]))
            if recs else None, "num_generated": len(recs),
            "most_failed": sorted(fails.items(), key=lambda kv: -kv[1])[:3],
            "real_pass_rate": ref["real_pass_rate"] if ref else None, "real_split": ref["split"] if ref else None,
            "num_real": ref["num_clips"] if ref else 0,
            "real_every_style_pass_rate": (every_style or {}).get(lab, {}).get("probe_pass_rate"),
            "adversary_pass_rate": ref["adversary_pass_rate"] if ref else None,
        }
        gen_real = _mean([r["realism"] for r in recs], REALISM_KEYS)
        realism[lab] = {"generated": gen_real, "generated_cleaned": _mean([r["realism_cleaned"] for r in recs],
                                                                          REALISM_KEYS),
                        "real": ref["realism"] if ref else None, "locomotion": lab in LOCOMOTION_LABELS,
                        "real_every_style": (every_style or {}).get(lab)}
    return probes, realism


def _summary(probes: dict[str, Any], realism: dict[str, Any], records: list[dict[str, Any]],
             control: dict[str, Any], ev: dict[str, Any] | None) -> dict[str, Any]:
    rates = [p["generated_pass_rate"] for p in probes.values() if p["generated_pass_rate"] is not None]
    reals = [p["real_pass_rate"] for p in probes.values() if p["real_pass_rate"] is not None]
    ratios = []
    for v in realism.values():
        g, r = v["generated"], v["real"]
        if r and g.get("accel_m_s2") is not None and r.get("accel_m_s2"):
            ratios.append(g["accel_m_s2"] / r["accel_m_s2"])
    every = [v["generated"]["accel_m_s2"] / v["real_every_style"]["accel_m_s2"] for v in realism.values()
             if v.get("real_every_style") and v["generated"].get("accel_m_s2") is not None]
    label_mean = lambda kind, key: _mean([v[kind] for v in realism.values() if v[kind]], [key])[key]  # noqa: E731
    out: dict[str, Any] = {
        "prompt_pass_rate": float(np.mean([r["passed"] for r in records])) if records else None,
        "prompt_pass_rate_label_mean": float(np.mean(rates)) if rates else None,
        "prompt_pass_rate_worst_label": min(((p["generated_pass_rate"], lab) for lab, p in probes.items()
                                             if p["generated_pass_rate"] is not None), default=None),
        "real_pass_rate_label_mean": float(np.mean(reals)) if reals else None,
        "real_every_style_pass_rate_worst_label": min(((p["real_every_style_pass_rate"], lab) for lab, p
                                                       in probes.items() if p.get("real_every_style_pass_rate")
                                                       is not None), default=None),
        # within 1.3x either way: a motion that barely moves is as far from real as one that jitters
        "labels_within_1_3x_real_accel": int(sum(1 / 1.3 <= r <= 1.3 for r in ratios)),
        "labels_compared": len(ratios),
        "accel_ratio_median": float(np.median(ratios)) if ratios else None,
        "labels_within_1_3x_every_style_accel": int(sum(1 / 1.3 <= r <= 1.3 for r in every)),
        "labels_compared_every_style": len(every),
        "skating_generated": label_mean("generated", "skating"),
        "skating_generated_cleaned": label_mean("generated_cleaned", "skating"),
        "skating_real": label_mean("real", "skating"),
        "glide_generated": label_mean("generated", "glide_share"),
        "glide_generated_cleaned": label_mean("generated_cleaned", "glide_share"),
        "glide_real": label_mean("real", "glide_share"),
        "bone_cv_pct_generated_max": max((r["realism"]["bone_cv_pct"] for r in records), default=None),
        "bone_cv_pct_real_max": max((v["real"]["bone_cv_pct"] for v in realism.values() if v["real"]), default=None),
    }
    if control:
        gens = [c["generated"] for c in control.values()]
        out["control_error_mean_cm"] = _mean(gens, ["error_mean_cm"])["error_mean_cm"]
        out["control_keyframe_spike_share"] = _mean(gens, ["keyframe_spike_share"])["keyframe_spike_share"]
        out["control_bone_cv_pct"] = _mean(gens, ["bone_cv_pct"])["bone_cv_pct"]
    if ev:
        out.update({"fid": ev["generated"]["fid"], "fid_real": ev["real"]["fid"],
                    "r_top3": ev["generated"]["r_top3"], "r_top3_real": ev["real"]["r_top3"]})
    return out


def checkpoint_identity(pipe: Any) -> dict[str, Any]:
    """Which weights were measured: folder, sha256 of model.safetensors (first 16 hex digits),
    trained steps from config.json's meta, and whether a retrieval bank sits beside the model.
    Folders get replaced while a report runs; the path alone does not say what was measured."""
    import hashlib

    folder = pipe.meta.get("checkpoint")
    info: dict[str, Any] = {"path": folder, "random_init": bool(pipe.meta.get("random_init"))}
    if folder:
        weights = Path(folder) / "model.safetensors"
        if weights.is_file():
            digest = hashlib.sha256()
            with weights.open("rb") as fh:
                for block in iter(lambda: fh.read(1 << 20), b""):
                    digest.update(block)
            info["model_sha256"] = digest.hexdigest()[:16]
        info["trained_steps"] = pipe.meta.get("trained_steps")
        info["retrieval_bank"] = getattr(pipe, "retrieval_bank", None) is not None
    return info


def run_quality(pipe: Any, data: str | Path, cfg: QualityConfig, evaluator: Any = None, progress: bool = True,
                log: Callable[[str], None] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run the whole report; returns (JSON-able result, figure data with the raw motions)."""
    data = Path(data)
    t_start = time.time()
    identity = checkpoint_identity(pipe)   # before the long run: the folder may change under it
    clips = load_clips(data)
    if not any(c.split == "test" for c in clips):
        raise ValueError(f"data: {data} has no test clips in meta.json")
    gen = Generator(pipe, cfg.preset, cfg.steps, cfg.options)
    refs = reference_clips(clips, cfg.labels)
    if log:
        log(f"real reference: {sum(len(v[1]) for v in refs.values())} clips over {len(refs)} labels")
    real, real_examples = real_reference(data, refs, pipe.feature_norm, cfg.seed)
    lengths = {lab: int(np.clip(v["median_length"], sk.MIN_FRAMES, sk.MAX_FRAMES)) for lab, v in real.items()}
    total = (len(cfg.labels) * len(USER_PROMPTS[cfg.labels[0]]) * (cfg.prompt_seeds + cfg.default_length_seeds)
             if cfg.labels else 0) \
        + len(cfg.control_settings) * cfg.control_samples + (cfg.num_samples if evaluator is not None else 0)
    bar = tqdm(total=total, desc="quality", unit="sample", disable=not progress)
    timings: dict[str, float] = {}
    t0 = time.time()
    records, gen_examples = prompt_following(gen, cfg, lengths, bar)
    default_length = int(round(sk.DEFAULT_SECONDS * sk.FPS))
    at_default = prompt_following(gen, cfg, {lab: default_length for lab in cfg.labels}, bar,
                                  cfg.default_length_seeds)[0] if cfg.default_length_seeds else []
    timings["prompts_s"] = time.time() - t0
    t0 = time.time()
    control, control_examples = control_quality(gen, data, clips, cfg, bar) if cfg.control_samples else ({}, [])
    timings["control_s"] = time.time() - t0
    t0 = time.time()
    ev = None
    if evaluator is not None and cfg.num_samples >= 2:
        ev = evaluator_metrics(gen, data, clips, evaluator, cfg, bar)
    timings["evaluator_s"] = time.time() - t0
    bar.close()
    probes, realism = _label_tables(cfg, real, records, every_style_reference(data, clips, cfg.labels))
    for lab in cfg.labels:
        recs = [r["passed"] for r in at_default if r["label"] == lab]
        probes[lab]["default_length_pass_rate"] = float(np.mean(recs)) if recs else None
    summary = _summary(probes, realism, records, control, ev)
    summary["default_length_frames"] = default_length if at_default else None
    summary["prompt_pass_rate_default_length"] = (float(np.mean([r["passed"] for r in at_default]))
                                                  if at_default else None)
    result = {
        "schema": SCHEMA,
        "checkpoint": pipe.meta.get("checkpoint", "random_init" if pipe.meta.get("random_init") else None),
        "checkpoint_identity": identity,
        "data": str(data),
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
        "settings": {"preset": cfg.preset, "steps": cfg.steps, "options": {k: repr(v) if not isinstance(
            v, (int, float, str, bool, type(None))) else v for k, v in cfg.options.items()}},
        "generation_settings": gen.settings_seen,
        "summary": summary,
        "probes": probes, "realism": realism, "control": control, "evaluator": ev,
        "samples": records, "samples_default_length": at_default,
        "timing": {**{k: round(v, 1) for k, v in timings.items()}, "total_s": round(time.time() - t_start, 1),
                   "generated_samples": gen.samples,
                   "generation_s_per_sample": round(gen.seconds / max(gen.samples, 1), 3)},
    }
    figure = {"generated": gen_examples, "real": real_examples, "control": control_examples}
    return result, figure


def write_report(result: dict[str, Any], figure: dict[str, Any], out: str | Path, command: str | None = None,
                 machine: str | None = None, render_png: bool = True, code_version: str | None = None
                 ) -> dict[str, Path]:
    """Write ``quality.json``, ``quality.md`` and (``render_png``) ``quality.png`` into ``out``.

    Everything is written to temporary names first and renamed at the end, so a failure leaves
    no half-written report.
    """
    from .quality_markdown import to_markdown

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if command:
        result = {**result, "command": command}
    if machine:
        result = {**result, "machine": machine}
    if code_version:
        result = {**result, "code_version": code_version}
    paths = {"json": out / "quality.json", "md": out / "quality.md"}
    staged = {"json": out / ".quality.json.tmp", "md": out / ".quality.md.tmp"}
    staged["json"].write_text(json.dumps(result, indent=1, default=_json_default))
    staged["md"].write_text(to_markdown(result, png="quality.png" if render_png else None))
    if render_png:
        from .quality_figures import render_figure

        paths["png"] = out / "quality.png"
        staged["png"] = out / ".quality.png.tmp"
        render_figure(figure, result, staged["png"])
    for key, tmp in staged.items():
        tmp.replace(paths[key])
    return paths


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.integer, np.floating, np.bool_)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)
