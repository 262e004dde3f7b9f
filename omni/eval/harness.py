"""The paper's evaluation protocol (spec §6) on our test split: ``python -m omni evaluate``.

For every setting (a joint — or, with ``cross``, a random non-empty subset of the joints per
sample — and a density), test items are drawn in a seeded random order (the official loaders
shuffle), their ground-truth hints are built by ``MotionDataset(mode='eval')``, and the model
generates all 196 frames (spec §9.11) in batches. Per setting we report the control metrics
(Traj./Loc. err at 20 and 50 cm, Avg. err), the foot skating ratio over all generated frames,
and, from the T2M evaluator, FID against the ground-truth embeddings of the whole test split,
R-precision top-1/2/3, matching score and diversity. The ``Real`` row is ground truth against
itself: GT motions of the same items (skating over their real length), averaged over settings.
"""
from __future__ import annotations

import itertools
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from omni.data.loader import MotionDataset
from omni.motion import skeleton as sk
from omni.motion.representation import features_to_joints

from . import metrics
from .evaluator import TextMotionEvaluator
from .evaluator_training import TokenLookup, caption_tokens

DEFAULT_JOINTS = ("pelvis", "left_foot", "right_foot", "head", "left_wrist", "right_wrist")
DEFAULT_DENSITIES = (1, 2, 5, 25, 100)
COLUMNS = ("fid", "r_top1", "r_top2", "r_top3", "matching", "diversity", "skating",
           "traj_fail_50cm", "kps_fail_50cm", "avg_err", "traj_fail_20cm", "kps_fail_20cm")
HEADERS = {"fid": "FID ↓", "r_top1": "R@1 ↑", "r_top2": "R@2 ↑", "r_top3": "R@3 ↑", "matching": "Match ↓",
           "diversity": "Div. →", "skating": "Skate ↓", "traj_fail_50cm": "Traj. err ↓",
           "kps_fail_50cm": "Loc. err ↓", "avg_err": "Avg. err (m) ↓", "traj_fail_20cm": "Traj@20 ↓",
           "kps_fail_20cm": "Loc@20 ↓"}

# generate_fn(texts, hint [B,T,22,3] normalised, hint_mask [B,T,22,3] bool, lengths [B], seed)
#   -> normalised model-space features [B, T, 263] (T = 196 here)
GenerateFn = Callable[[list[str], torch.Tensor, torch.Tensor, torch.Tensor, int], torch.Tensor]


@dataclass
class EvalConfig:
    """Options of ``python -m omni evaluate`` (official protocol defaults, spec §6)."""

    joints: Sequence[str | int] = DEFAULT_JOINTS
    densities: Sequence[int | float] = DEFAULT_DENSITIES
    cross: bool = False
    num_samples: int = 1000
    batch_size: int = 32
    seed: int = 10
    diversity_times: int = 300
    gen_length: int = sk.MAX_FRAMES
    extra: dict = field(default_factory=dict)  # preset, steps...: recorded in the output

    def __post_init__(self) -> None:
        self.joints = tuple(sk.JOINT_NAMES[sk.joint_index(j)] for j in self.joints)
        if not self.joints:
            raise ValueError("joints: at least one joint is needed")
        if not self.densities:
            raise ValueError("densities: at least one density is needed")
        from omni.data.loader import keyframe_count
        for d in self.densities:
            keyframe_count(d, sk.MAX_FRAMES)  # validates (ValueError names the density)
        for name in ("num_samples", "batch_size", "diversity_times", "gen_length"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)}")

    def settings(self) -> list[tuple[str, float | int]]:
        """(joint label, density) per table row: each joint, or 'cross' when ``cross``."""
        labels = ["cross"] if self.cross else list(self.joints)
        return list(itertools.product(labels, self.densities))


# ----------------------------------------------------------------------------- generation
def checkpoint_generate_fn(checkpoint: str | Path, preset: str = "default", steps: int | None = None,
                           cfg_scale: float = 2.5, device: str = "cpu",
                           guidance_overrides: dict | None = None) -> tuple[GenerateFn, Any, Any]:
    """A batched generator over a checkpoint folder: (generate_fn, feature_norm, hint_norm).

    Uses ``OmniControlPipeline`` from ``omni.pipeline`` (its batched ``generate_batch``) when it
    exists; otherwise composes the public pieces (checkpoint, text encoder, respaced diffusion,
    text-only classifier-free guidance, spatial guidance with ``preset``). ``guidance_overrides``
    changes fields of the preset's GuidanceConfig (ablations, fast tests).
    """
    try:
        from omni.pipeline import OmniControlPipeline  # type: ignore
    except ImportError:
        OmniControlPipeline = None
    if OmniControlPipeline is not None and hasattr(OmniControlPipeline, "generate_batch") and not guidance_overrides:
        pipe = OmniControlPipeline.from_pretrained(checkpoint)

        def gen(texts, hint, mask, lengths, seed):
            return pipe.generate_batch(texts, hint, mask, lengths=lengths, seed=seed, preset=preset,
                                       steps=steps, cfg_scale=cfg_scale)
        return gen, pipe.feature_norm, pipe.hint_norm
    return _pieces_generate_fn(checkpoint, preset, steps, cfg_scale, device, guidance_overrides)


PRESET_STEPS = {"paper": 1000, "default": 50, "fast": 20}  # documented in omni.guidance presets


def _pieces_generate_fn(checkpoint, preset, steps, cfg_scale, device, guidance_overrides=None):
    from omni.checkpoint import load_checkpoint
    from omni.diffusion import ClassifierFreeDenoiser, GaussianDiffusion, sample
    from omni.guidance import GuidanceConfig, SpatialGuidance
    from omni.text import get_text_encoder

    ckpt = load_checkpoint(checkpoint, device=device)
    text_encoder = get_text_encoder(ckpt.text_encoder_name)
    gcfg = GuidanceConfig.preset(preset)
    if guidance_overrides:
        gcfg = gcfg.replace(**guidance_overrides)
    n_steps = int(steps) if steps is not None else PRESET_STEPS[preset]
    diffusion = GaussianDiffusion(1000, "cosine")
    if n_steps != diffusion.num_timesteps:
        diffusion = diffusion.respace(n_steps)

    def gen(texts, hint, mask, lengths, seed):
        hint, mask = hint.to(device), mask.to(device)
        guidance = SpatialGuidance(gcfg, ckpt.feature_norm, ckpt.hint_norm)
        target = guidance.targets_from_hint(hint, mask)
        text_emb = text_encoder.encode(list(texts), device=device)
        denoiser = ClassifierFreeDenoiser(ckpt.model, text_emb, hint * mask, mask, scale=cfg_scale)
        g = torch.Generator(device=device).manual_seed(int(seed))
        return sample(denoiser, tuple(hint.shape[:2]) + (sk.FEATURE_DIM,), diffusion,
                      guide_fn=guidance.guide_fn(target, mask), generator=g, device=device)
    return gen, ckpt.feature_norm, ckpt.hint_norm


# ----------------------------------------------------------------------------- one setting
def _cross_subsets(batch: dict, joints: Sequence[int], rng: np.random.Generator) -> None:
    """Keep a uniform random non-empty subset of ``joints`` per sample (official cross eval)."""
    k = len(joints)
    for i in range(batch["hint_mask"].shape[0]):
        code = int(rng.integers(1, 2 ** k))
        drop = [j for b, j in enumerate(joints) if not (code >> b) & 1]
        batch["hint_mask"][i, :, drop] = False
        batch["hint"][i, :, drop] = 0.0


def _collect(items: list[dict], collate_fn: Callable, gen: GenerateFn | None, evaluator: TextMotionEvaluator, tokens: TokenLookup,
             feature_norm, hint_norm, cfg: EvalConfig, seed: int, cross_joints: Sequence[int] | None,
             rng: np.random.Generator, bar: tqdm | None) -> dict[str, Any]:
    """Run one setting's items in batches; returns per-sample arrays for GT and generated motion."""
    out: dict[str, list] = {k: [] for k in ("gt_motion", "gen_motion", "text", "ctrl_gen", "ctrl_gt",
                                            "skate_gen", "skate_gt")}
    for s in range(0, len(items), cfg.batch_size):
        chunk = items[s:s + cfg.batch_size]
        batch = collate_fn(chunk, pad_to=cfg.gen_length, extras=True)
        if cross_joints is not None:
            _cross_subsets(batch, cross_joints, rng)
        lengths, mask = batch["lengths"], batch["hint_mask"].numpy()
        target = hint_norm.denormalize(batch["hint"]).numpy()
        gt_raw = feature_norm.denormalize(batch["features"])
        gt_joints = batch["joints"].numpy()
        out["ctrl_gt"].append(metrics.control_metrics_per_sample(gt_joints, target, mask))
        out["skate_gt"].append(metrics.foot_skating_ratio(gt_joints, lengths=lengths.numpy()))
        out["gt_motion"].append(evaluator.motion_embeddings(gt_raw, lengths))
        out["text"].append(evaluator.text_embeddings(tokens(batch["text"])))
        if gen is not None:
            feats = gen(batch["text"], batch["hint"], batch["hint_mask"], lengths, seed + s)
            raw = feature_norm.denormalize(feats.detach().float().cpu())
            joints = features_to_joints(raw).numpy()
            out["ctrl_gen"].append(metrics.control_metrics_per_sample(joints, target, mask))
            out["skate_gen"].append(metrics.foot_skating_ratio(joints))  # all generated frames
            out["gen_motion"].append(evaluator.motion_embeddings(raw, lengths))
        if bar is not None:
            bar.update(len(chunk))
    return {k: np.concatenate(v) for k, v in out.items() if v}


def _row(ctrl: np.ndarray, skate: np.ndarray, motion: np.ndarray, text: np.ndarray,
         ref_stats: tuple[np.ndarray, np.ndarray], cfg: EvalConfig, seed: int) -> dict[str, float]:
    r = metrics.r_precision(text, motion, top_k=3, batch=cfg.batch_size)
    n = motion.shape[0]
    row = {"fid": (metrics.frechet_distance(*metrics.activation_stats(motion), *ref_stats)
                   if n >= 2 else float("nan")),
           "r_top1": float(r[0]), "r_top2": float(r[1]), "r_top3": float(r[2]),
           "matching": metrics.matching_score(text, motion, batch=cfg.batch_size),
           "diversity": (metrics.diversity(motion, min(cfg.diversity_times, n - 1), seed)
                         if n >= 2 else float("nan")),
           "skating": float(skate.mean()), "num_samples": int(n)}
    row.update({k: float(v) for k, v in zip(metrics.CONTROL_METRIC_NAMES, ctrl.mean(axis=0))})
    return row


def _average(rows: list[dict[str, float]]) -> dict[str, float]:
    return {k: float(np.mean([r[k] for r in rows])) for k in COLUMNS} | {
        "num_samples": int(sum(r["num_samples"] for r in rows))}


# ----------------------------------------------------------------------------- whole run
def run_evaluation(data: str | Path, evaluator: TextMotionEvaluator, gen: GenerateFn | None,
                   feature_norm, hint_norm, cfg: EvalConfig, progress: bool = True) -> dict[str, Any]:
    """Evaluate ``gen`` on every setting of ``cfg``; ``gen=None`` evaluates ground truth only.

    Returns ``{"rows": [{joint, density, **metrics}], "per_joint": {...}, "average": {...},
    "real": {...}, "config": ..., "seconds": ...}``.
    """
    t0 = time.time()
    tokens = TokenLookup(caption_tokens(data))
    joint_ids = [sk.joint_index(j) for j in cfg.joints]

    def dataset(joints, density, seed):
        return MotionDataset(data, "test", mode="eval", eval_joints=joints, density=density, seed=seed,
                             feature_norm=feature_norm, hint_norm=hint_norm)

    # Reference GT embeddings: the whole test split (official gt_loader), its own seed.
    ref_ds = dataset(joint_ids[:1], 100, cfg.seed + 1)
    ref_items = [ref_ds[i] for i in range(len(ref_ds))]
    rng = np.random.default_rng(cfg.seed)
    settings = cfg.settings()
    n_per = min(cfg.num_samples, len(ref_ds))
    bar = tqdm(total=len(ref_items) + n_per * len(settings), desc="evaluate", unit="sample", disable=not progress)
    ref = _collect(ref_items, ref_ds.collate, None, evaluator, tokens, feature_norm, hint_norm, cfg, cfg.seed, None, rng, bar)
    if ref["gt_motion"].shape[0] < 2:
        raise ValueError(f"data: the test split of {data} needs at least 2 motions for FID, got {len(ref_items)}")
    ref_stats = metrics.activation_stats(ref["gt_motion"])

    rows, real_rows = [], []
    for k, (label, density) in enumerate(settings):
        cross = label == "cross"
        ds = dataset(joint_ids if cross else [sk.joint_index(label)], density, cfg.seed)
        order = np.random.default_rng([cfg.seed, k]).permutation(len(ds))[:n_per]
        items = [ds[int(i)] for i in order]
        res = _collect(items, ds.collate, gen, evaluator, tokens, feature_norm, hint_norm, cfg, cfg.seed + 1000 * k,
                       joint_ids if cross else None, rng, bar)
        real_rows.append(_row(res["ctrl_gt"], res["skate_gt"], res["gt_motion"], res["text"], ref_stats, cfg,
                              cfg.seed))
        if gen is not None:
            rows.append({"joint": label, "density": density,
                         **_row(res["ctrl_gen"], res["skate_gen"], res["gen_motion"], res["text"], ref_stats,
                                cfg, cfg.seed)})
    bar.close()
    per_joint = {lab: _average([r for r in rows if r["joint"] == lab]) for lab in dict.fromkeys(
        r["joint"] for r in rows)}
    return {"rows": rows, "per_joint": per_joint, "average": _average(rows) if rows else None,
            "real": _average(real_rows), "test_size": len(ref_items),
            "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
            "seconds": time.time() - t0}


# ----------------------------------------------------------------------------- output
def _fmt(v: float) -> str:
    return "nan" if v != v else f"{v:.4f}" if abs(v) < 10 else f"{v:.3f}"


def to_markdown(result: dict[str, Any], title: str = "Evaluation") -> str:
    """Table 1 / Table 10 layout: per joint × density, per-joint averages, overall average, Real."""
    head = "| Joint | Density | " + " | ".join(HEADERS[c] for c in COLUMNS) + " | N |"
    sep = "|" + "---|" * (len(COLUMNS) + 3)
    lines = [f"# {title}", "", head, sep]
    line = lambda j, d, r: f"| {j} | {d} | " + " | ".join(_fmt(r[c]) for c in COLUMNS) + f" | {r['num_samples']} |"
    lines.append(line("**Real**", "–", result["real"]))
    for r in result["rows"]:
        lines.append(line(r["joint"], r["density"], r))
    for j, r in result["per_joint"].items():
        lines.append(line(f"{j} (avg)", "all", r))
    if result["average"]:
        lines.append(line("**Average**", "all", result["average"]))
    cfg = result["config"]
    lines += ["", f"Test split: {result['test_size']} motions; up to {cfg['num_samples']} samples per setting, "
              f"batch {cfg['batch_size']}, seed {cfg['seed']}; {result['seconds']:.0f} s. "
              "Traj./Loc. err at 50 cm are the paper's; @20 at 20 cm. Density 1/2/5 = keyframes, "
              "25/100 = % of frames."]
    if cfg.get("extra"):
        lines.append("Settings: " + ", ".join(f"{k}={v}" for k, v in cfg["extra"].items()))
    return "\n".join(lines) + "\n"


def write_results(result: dict[str, Any], out: str | Path, title: str = "Evaluation") -> tuple[Path, Path]:
    """Write ``results.json`` and ``results.md`` into ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / "results.json", out / "results.md"
    js.write_text(json.dumps(result, indent=1))
    md.write_text(to_markdown(result, title))
    return js, md
