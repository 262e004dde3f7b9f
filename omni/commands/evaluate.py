"""``python -m omni evaluate --checkpoint DIR --data DIR --evaluator DIR``: the paper's evaluation.

Control errors, foot skating, FID, R-precision, matching score and diversity per joint × density
on the test split (spec §6), written as ``results.md`` (Table 1 / Table 10 layout) and
``results.json`` to ``--out``. ``--quick`` uses 32 samples per setting (iteration only).
``--ablation`` runs one of the paper's Table 3 ablations and the ``--guidance-*`` flags change
the preset's spatial guidance, so ablation and trade-off runs are reproducible from the CLI:

    python -m omni evaluate --data data/omni_mocap --evaluator runs/evaluator --ablation no_realism
    python -m omni evaluate ... --steps 20 --guidance-rule adam --guidance-iters 10 --guidance-lr 0.05
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from omni.eval.harness import ABLATIONS, DEFAULT_DENSITIES, DEFAULT_JOINTS
from omni.guidance import RULES


def _csv(kind):
    def parse(text: str) -> list:
        items = [t.strip() for t in text.split(",") if t.strip()]
        if not items:
            raise argparse.ArgumentTypeError("expected a comma-separated list")
        try:
            return [kind(t) for t in items]
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
    return parse


def _number(t: str) -> int | float:
    v = float(t)
    return int(v) if v.is_integer() else v


def _tol(t: str) -> float | None:
    """Metres, or 'none' (always run every iteration)."""
    if t.strip().lower() == "none":
        return None
    v = float(t)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of metres or 'none', got {t!r}")
    return v


def add_generation_args(parser: argparse.ArgumentParser) -> None:
    """Preset, steps, CFG, ablation and guidance flags (shared with benchmarks/)."""
    parser.add_argument("--preset", default="default", choices=("paper", "default", "fast"))
    parser.add_argument("--steps", type=int, default=None, help="diffusion steps (default: the preset's)")
    parser.add_argument("--cfg-scale", type=float, default=None, help="text classifier-free guidance "
                        "(default: the preset's, 2.5)")
    parser.add_argument("--ablation", default="full", choices=tuple(ABLATIONS),
                        help="paper Table 3: full | no_spatial (no spatial guidance) | no_realism (the network "
                             "sees no hint) | x_t (gradient w.r.t. x_t instead of mu_t)")
    parser.add_argument("--guidance-rule", choices=RULES, default=None, help="spatial guidance update rule")
    parser.add_argument("--guidance-iters", type=int, default=None, help="K_e: iterations per early step")
    parser.add_argument("--guidance-iters-late", type=int, default=None, help="K_l: iterations per late step")
    parser.add_argument("--guidance-late-threshold", type=int, default=None,
                        help="T_s: steps with t < T_s use K_l (in the sampler's respaced indices)")
    parser.add_argument("--guidance-lr", type=float, default=None, help="step size of the adam/normalized rules")
    parser.add_argument("--guidance-tol", type=_tol, default=argparse.SUPPRESS,
                        help="early-exit tolerance in metres, or 'none'")


GUIDANCE_FLAGS = {"guidance_rule": "guidance_rule", "guidance_iters": "guidance_iters",
                  "guidance_iters_late": "guidance_iters_late", "guidance_late_threshold": "guidance_late_threshold",
                  "guidance_lr": "guidance_lr"}


def generation_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """``OmniControlPipeline`` overrides from :func:`add_generation_args` flags (ablation first)."""
    from omni.eval.harness import ablation_overrides

    overrides = ablation_overrides(args.ablation)
    overrides.update({key: getattr(args, flag) for flag, key in GUIDANCE_FLAGS.items()
                      if getattr(args, flag, None) is not None})
    if hasattr(args, "guidance_tol"):
        overrides["guidance_tol"] = args.guidance_tol
    if overrides.get("guidance", "on") is None and len(overrides) > 1:
        extra = next(k for k in overrides if k != "guidance")
        raise ValueError(f"--{extra.replace('_', '-')}: the no_spatial ablation has no spatial guidance to change")
    return overrides


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="model checkpoint folder (default: the shipped model)")
    parser.add_argument("--data", required=True, type=Path, help="HumanML3D-layout dataset (its test split)")
    parser.add_argument("--evaluator", required=True, type=Path, help="folder from `python -m omni train-evaluator`")
    parser.add_argument("--joints", type=_csv(str), default=list(DEFAULT_JOINTS), help="comma-separated joints")
    parser.add_argument("--densities", type=_csv(_number), default=list(DEFAULT_DENSITIES),
                        help="1,2,5 = keyframes; 25,100 = %% of frames")
    parser.add_argument("--cross", action="store_true", help="random joint combinations per sample")
    add_generation_args(parser)
    parser.add_argument("--num-samples", type=int, default=1000, help="samples per setting (official 1000)")
    parser.add_argument("--quick", action="store_true", help="32 samples per setting (a few hundred in all)")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--seed", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path("outputs/eval"))
    parser.add_argument("--device", default="cpu", help="cpu / cuda")
    parser.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    from omni.eval.evaluator import TextMotionEvaluator
    from omni.eval.harness import EvalConfig, checkpoint_generate_fn, run_evaluation, write_results

    if not (args.data / "test.txt").is_file():
        raise ValueError(f"--data: {args.data} has no test.txt (a HumanML3D-layout dataset is needed)")
    overrides = generation_overrides(args)
    # Loading validates the checkpoint and every generation setting before the long run starts.
    gen, feature_norm, hint_norm = checkpoint_generate_fn(args.checkpoint, args.preset, args.steps, args.cfg_scale,
                                                          args.device, overrides)
    checkpoint = gen.pipe.meta.get("checkpoint", str(args.checkpoint))
    cfg = EvalConfig(joints=args.joints, densities=args.densities, cross=args.cross,
                     num_samples=min(args.num_samples, 32) if args.quick else args.num_samples,
                     batch_size=args.batch_size, seed=args.seed,
                     extra={"checkpoint": checkpoint, "ablation": args.ablation, **gen.describe()})
    evaluator = TextMotionEvaluator.load(args.evaluator, device=args.device)
    result = run_evaluation(args.data, evaluator, gen, feature_norm, hint_norm, cfg, progress=not args.no_progress)
    title = f"Evaluation of {checkpoint} ({args.preset}" + (f", {args.ablation})" if args.ablation != "full" else ")")
    js, md = write_results(result, args.out, title=title)
    print(md.read_text())
    print(f"wrote {md} and {js}")
    return 0
