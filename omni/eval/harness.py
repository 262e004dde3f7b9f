"""The paper's evaluation protocol (spec §6) on our test split: ``python -m omni evaluate``.

For every setting (a joint — or, with ``cross``, a random non-empty subset of the joints per
sample — and a density), test items are drawn in a seeded random order (the official loaders
shuffle), their ground-truth hints are built by ``MotionDataset(mode='eval')``, and the model
generates them in batches through ``OmniControlPipeline.generate_batch`` (the only generation
code; :class:`PipelineGenerator`). Per setting we report the control metrics (Traj./Loc. err at
20 and 50 cm, Avg. err), the foot skating ratio, generation seconds per sample and, from the
T2M evaluator, FID against the ground-truth embeddings of the whole test split, R-precision
top-1/2/3, matching score and diversity. The ``Real`` row is ground truth against itself: GT
motions of the same items (skating over their real length), averaged over settings.

Frames: the official model generates all 196 frames whatever the GT length (spec §9.11) and
its skating ratio counts all of them, padded tail included (§9.9). A model with a padding mask
(ours) generates each sample at its own length, so its skating ratio is computed up to each
sample's length; control errors and evaluator embeddings use the GT lengths in both cases.
Table 3 ablations are :data:`ABLATIONS` (pipeline overrides).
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
#   -> normalised model-space features [B, T, 263] (T = 196 here). An optional attribute
#   ``per_length = True`` says frames past each length were not generated (skating per length).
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
# The paper's Table 3 ablations as OmniControlPipeline overrides (see omni.pipeline).
ABLATIONS: dict[str, dict[str, Any]] = {
    "full": {},
    "no_spatial": {"guidance": None},            # realism guidance (the hint branch) only
    "no_realism": {"realism": False},            # spatial guidance only: the network sees no hint
    "x_t": {"guidance_variable": "x_t"},         # gradient w.r.t. x_t (before the network), not μ_t
}
ABLATION_LABELS = {"full": "Ours (full)", "no_spatial": "w/o spatial guidance",
                   "no_realism": "w/o realism guidance", "x_t": "gradient w.r.t. x_t"}


def ablation_overrides(name: str) -> dict[str, Any]:
    """Pipeline overrides of a Table 3 ablation (``full | no_spatial | no_realism | x_t``)."""
    if name not in ABLATIONS:
        raise ValueError(f"ablation: must be one of {', '.join(ABLATIONS)}, got {name!r}")
    return dict(ABLATIONS[name])


class PipelineGenerator:
    """A :data:`GenerateFn` over ``OmniControlPipeline.generate_batch`` with fixed settings.

    All generation of the harness goes through the pipeline. The settings are validated here,
    before any sample is generated. ``per_length`` tells the harness whether the model generates
    each sample at its own length (padding-mask models) or all 196 frames (the official model);
    ``seconds`` / ``samples`` accumulate generation wall time.
    """

    def __init__(self, pipe: Any, preset: str = "default", steps: int | None = None,
                 cfg_scale: float | None = None, **overrides: Any) -> None:
        self.pipe, self.preset, self.steps, self.cfg_scale = pipe, preset, steps, cfg_scale
        self.overrides = dict(overrides)
        check = dict(self.overrides, **({} if cfg_scale is None else {"cfg_scale": cfg_scale}))
        _, _, self._settings, self._guidance = pipe.check_inputs("", None, None, 0, 1, preset, steps, None, check)
        self.seconds, self.samples = 0.0, 0

    @property
    def per_length(self) -> bool:
        return bool(self.pipe.generates_per_length)

    @property
    def feature_norm(self):
        return self.pipe.feature_norm

    @property
    def hint_norm(self):
        return self.pipe.hint_norm

    def __call__(self, texts: list[str], hint: torch.Tensor, mask: torch.Tensor, lengths: torch.Tensor,
                 seed: int) -> torch.Tensor:
        t0 = time.perf_counter()
        out = self.pipe.generate_batch(list(texts), hint, mask, lengths=lengths, seed=seed, preset=self.preset,
                                       steps=self.steps, cfg_scale=self.cfg_scale, **self.overrides)
        self.seconds += time.perf_counter() - t0
        self.samples += len(texts)
        return out

    def describe(self) -> dict[str, Any]:
        """JSON-able settings actually used (sampler, steps, CFG, guidance config, realism)."""
        return {"preset": self.preset, **self._settings,
                "guidance": None if self._guidance is None else self._guidance.to_dict(),
                "per_length": self.per_length, "device": str(self.pipe.device)}


def checkpoint_generate_fn(checkpoint: str | Path | None, preset: str = "default", steps: int | None = None,
                           cfg_scale: float | None = None, device: str | None = "cpu",
                           overrides: dict[str, Any] | None = None) -> tuple[PipelineGenerator, Any, Any]:
    """(generate_fn, feature_norm, hint_norm) for a checkpoint folder (None → the shipped model).

    ``overrides`` are ``OmniControlPipeline.generate`` overrides: an ablation's
    (:func:`ablation_overrides`) and/or ``guidance_rule``, ``guidance_iters``, ``guidance_lr``...
    """
    from omni.pipeline import OmniControlPipeline

    pipe = OmniControlPipeline.from_pretrained(checkpoint, device=device)
    gen = PipelineGenerator(pipe, preset, steps, cfg_scale, **(overrides or {}))
    return gen, pipe.feature_norm, pipe.hint_norm


# ----------------------------------------------------------------------------- one setting
def _cross_subsets(batch: dict, joints: Sequence[int], rng: np.random.Generator) -> None:
    """Keep a uniform random non-empty subset of ``joints`` per sample (official cross eval)."""
    k = len(joints)
    for i in range(batch["hint_mask"].shape[0]):
        code = int(rng.integers(1, 2 ** k))
        drop = [j for b, j in enumerate(joints) if not (code >> b) & 1]
        batch["hint_mask"][i, :, drop] = False
        batch["hint"][i, :, drop] = 0.0


def _collect(items: list[dict], collate_fn: Callable, gen: GenerateFn | None, evaluator: TextMotionEvaluator | None,
             tokens: TokenLookup | None,
             feature_norm, hint_norm, cfg: EvalConfig, seed: int, cross_joints: Sequence[int] | None,
             rng: np.random.Generator, bar: tqdm | None) -> dict[str, Any]:
    """Run one setting's items in batches; returns per-sample arrays for GT and generated motion."""
    out: dict[str, list] = {k: [] for k in ("gt_motion", "gen_motion", "text", "ctrl_gen", "ctrl_gt",
                                            "skate_gen", "skate_gt", "gen_seconds")}
    per_length = bool(getattr(gen, "per_length", False))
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
        if evaluator is not None:
            out["gt_motion"].append(evaluator.motion_embeddings(gt_raw, lengths))
            out["text"].append(evaluator.text_embeddings(tokens(batch["text"])))
        if gen is not None:
            t0 = time.perf_counter()
            feats = gen(batch["text"], batch["hint"], batch["hint_mask"], lengths, seed + s).detach().float().cpu()
            out["gen_seconds"].append(np.array([time.perf_counter() - t0]))  # after .cpu(): CUDA has finished
            raw = feature_norm.denormalize(feats)
            joints = features_to_joints(raw).numpy()
            out["ctrl_gen"].append(metrics.control_metrics_per_sample(joints, target, mask))
            # Official model: all 196 generated frames (spec §6/§9.9). A per-length model never
            # generated the tail, so its skating is measured up to each sample's length.
            out["skate_gen"].append(metrics.foot_skating_ratio(joints, lengths=lengths.numpy() if per_length else None))
            if evaluator is not None:
                out["gen_motion"].append(evaluator.motion_embeddings(raw, lengths))
        if bar is not None:
            bar.update(len(chunk))
    return {k: np.concatenate(v) for k, v in out.items() if v}


EVALUATOR_COLUMNS = ("fid", "r_top1", "r_top2", "r_top3", "matching", "diversity")


def _row(ctrl: np.ndarray, skate: np.ndarray, motion: np.ndarray | None, text: np.ndarray | None,
         ref_stats: tuple[np.ndarray, np.ndarray] | None, cfg: EvalConfig, seed: int) -> dict[str, float]:
    """One table row; the evaluator's columns are NaN when no evaluator was given (motion None)."""
    n = ctrl.shape[0]
    row: dict[str, Any] = {k: float("nan") for k in EVALUATOR_COLUMNS}
    if motion is not None:
        r = metrics.r_precision(text, motion, top_k=3, batch=cfg.batch_size)
        row.update({"fid": (metrics.frechet_distance(*metrics.activation_stats(motion), *ref_stats)
                            if n >= 2 else float("nan")),
                    "r_top1": float(r[0]), "r_top2": float(r[1]), "r_top3": float(r[2]),
                    "matching": metrics.matching_score(text, motion, batch=cfg.batch_size),
                    "diversity": (metrics.diversity(motion, min(cfg.diversity_times, n - 1), seed)
                                  if n >= 2 else float("nan"))})
    row.update({"skating": float(skate.mean()), "num_samples": int(n)})
    row.update({k: float(v) for k, v in zip(metrics.CONTROL_METRIC_NAMES, ctrl.mean(axis=0))})
    return row


def _average(rows: list[dict[str, float]]) -> dict[str, float]:
    keys = COLUMNS + (("sec_per_sample",) if all("sec_per_sample" in r for r in rows) else ())
    return {k: float(np.mean([r[k] for r in rows])) for k in keys} | {
        "num_samples": int(sum(r["num_samples"] for r in rows))}


# ----------------------------------------------------------------------------- whole run
def run_evaluation(data: str | Path, evaluator: TextMotionEvaluator | None, gen: GenerateFn | None,
                   feature_norm, hint_norm, cfg: EvalConfig, progress: bool = True) -> dict[str, Any]:
    """Evaluate ``gen`` on every setting of ``cfg``; ``gen=None`` evaluates ground truth only.

    ``evaluator=None`` skips FID, R-precision, matching and diversity (NaN in the rows): control
    errors, skating and timing only (the trade-off benchmark).

    Returns ``{"rows": [{joint, density, **metrics}], "per_joint": {...}, "average": {...},
    "real": {...}, "config": ..., "seconds": ...}``.
    """
    t0 = time.time()
    tokens = TokenLookup(caption_tokens(data)) if evaluator is not None else None
    joint_ids = [sk.joint_index(j) for j in cfg.joints]

    def dataset(joints, density, seed):
        return MotionDataset(data, "test", mode="eval", eval_joints=joints, density=density, seed=seed,
                             feature_norm=feature_norm, hint_norm=hint_norm)

    # Reference GT embeddings: the whole test split (official gt_loader), its own seed.
    ref_ds = dataset(joint_ids[:1], 100, cfg.seed + 1)
    ref_items = [ref_ds[i] for i in range(len(ref_ds))] if evaluator is not None else []
    rng = np.random.default_rng(cfg.seed)
    settings = cfg.settings()
    n_per = min(cfg.num_samples, len(ref_ds))
    n_ref = len(ref_items)
    bar = tqdm(total=n_ref + n_per * len(settings), desc="evaluate", unit="sample", disable=not progress)
    ref_stats = None
    if evaluator is not None:
        if len(ref_items) < 2:
            raise ValueError(f"data: the test split of {data} needs at least 2 motions for FID, got {len(ref_items)}")
        ref = _collect(ref_items, ref_ds.collate, None, evaluator, tokens, feature_norm, hint_norm, cfg, cfg.seed,
                       None, rng, bar)
        ref_stats = metrics.activation_stats(ref["gt_motion"])

    rows, real_rows = [], []
    for k, (label, density) in enumerate(settings):
        cross = label == "cross"
        ds = dataset(joint_ids if cross else [sk.joint_index(label)], density, cfg.seed)
        order = np.random.default_rng([cfg.seed, k]).permutation(len(ds))[:n_per]
        items = [ds[int(i)] for i in order]
        res = _collect(items, ds.collate, gen, evaluator, tokens, feature_norm, hint_norm, cfg, cfg.seed + 1000 * k,
                       joint_ids if cross else None, rng, bar)
        real_rows.append(_row(res["ctrl_gt"], res["skate_gt"], res.get("gt_motion"), res.get("text"), ref_stats,
                              cfg, cfg.seed))
        if gen is not None:
            row = _row(res["ctrl_gen"], res["skate_gen"], res.get("gen_motion"), res.get("text"), ref_stats, cfg,
                       cfg.seed)
            row["sec_per_sample"] = float(res["gen_seconds"].sum() / row["num_samples"])
            rows.append({"joint": label, "density": density, **row})
    bar.close()
    per_joint = {lab: _average([r for r in rows if r["joint"] == lab]) for lab in dict.fromkeys(
        r["joint"] for r in rows)}
    return {"rows": rows, "per_joint": per_joint, "average": _average(rows) if rows else None,
            "real": _average(real_rows), "test_size": len(ref_ds),
            "skating_frames": ("per sample length" if getattr(gen, "per_length", False) else "all generated frames"),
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
    if result.get("skating_frames") == "per sample length":
        lines.append("This model generates each sample at its own length, so its skating ratio is measured up to "
                     "that length (the official rule, all 196 frames, applies to models that always generate 196).")
    extra = cfg.get("extra") or {}
    if extra:
        lines.append("Settings: " + ", ".join(f"{k}={v}" for k, v in extra.items() if not isinstance(v, dict)))
    g = extra.get("guidance")
    if isinstance(g, dict):
        own = "".join(f", {k} {v}" for k, v in g.items()   # the rule's own settings (lr, scale, smoothing…)
                      if k not in ("rule", "iters_early", "iters_late", "late_threshold", "tol", "variable"))
        lines.append(f"Spatial guidance: rule {g['rule']}, K_e {g['iters_early']}, K_l {g['iters_late']}, "
                     f"T_s {g['late_threshold']}, tol {g['tol']}, on {g['variable']}{own}.")
    if result["average"] and "sec_per_sample" in result["average"]:
        lines.append(f"Generation: {result['average']['sec_per_sample']:.3f} s per sample (batched, "
                     f"batch {cfg['batch_size']}).")
    return "\n".join(lines) + "\n"


def write_results(result: dict[str, Any], out: str | Path, title: str = "Evaluation") -> tuple[Path, Path]:
    """Write ``results.json`` and ``results.md`` into ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / "results.json", out / "results.md"
    js.write_text(json.dumps(result, indent=1))
    md.write_text(to_markdown(result, title))
    return js, md


def machine_info(device: str | torch.device = "cpu") -> dict[str, Any]:
    """Where a measurement ran: CPU model, cores, torch threads, torch version and the GPU if any."""
    import os
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {"device": str(device), "cpu": cpu, "cpu_cores": os.cpu_count(), "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__}
    if torch.device(device).type == "cuda" and torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(torch.device(device))
    return info


def describe_machine(info: dict[str, Any]) -> str:
    """One Markdown line for :func:`machine_info`."""
    gpu = f", GPU {info['gpu']}" if "gpu" in info else ""
    return (f"Hardware: {info['cpu']} ({info['cpu_cores']} cores visible), torch {info['torch']} with "
            f"{info['torch_threads']} thread(s), device {info['device']}{gpu}.")


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    """Markdown table lines; floats through the harness' number format."""
    cell = lambda v: _fmt(v) if isinstance(v, float) else str(v)
    return (["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
            + ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows])
