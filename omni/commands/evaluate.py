"""``python -m omni evaluate --checkpoint DIR --data DIR --evaluator DIR``: the paper's evaluation.

Control errors, foot skating, FID, R-precision, matching score and diversity per joint × density
on the test split (spec §6), written as ``results.md`` (Table 1 / Table 10 layout) and
``results.json`` to ``--out``. ``--quick`` uses 32 samples per setting (iteration only).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from omni.eval.harness import DEFAULT_DENSITIES, DEFAULT_JOINTS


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


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="model checkpoint folder (default: the shipped model)")
    parser.add_argument("--data", required=True, type=Path, help="HumanML3D-layout dataset (its test split)")
    parser.add_argument("--evaluator", required=True, type=Path, help="folder from `python -m omni train-evaluator`")
    parser.add_argument("--joints", type=_csv(str), default=list(DEFAULT_JOINTS), help="comma-separated joints")
    parser.add_argument("--densities", type=_csv(_number), default=list(DEFAULT_DENSITIES),
                        help="1,2,5 = keyframes; 25,100 = %% of frames")
    parser.add_argument("--cross", action="store_true", help="random joint combinations per sample")
    parser.add_argument("--preset", default="default", choices=("paper", "default", "fast"))
    parser.add_argument("--steps", type=int, default=None, help="diffusion steps (default: the preset's)")
    parser.add_argument("--cfg-scale", type=float, default=2.5, help="text classifier-free guidance")
    parser.add_argument("--num-samples", type=int, default=1000, help="samples per setting (official 1000)")
    parser.add_argument("--quick", action="store_true", help="32 samples per setting (a few hundred in all)")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--seed", type=int, default=10)
    parser.add_argument("--out", type=Path, default=Path("outputs/eval"))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    from omni.eval.evaluator import TextMotionEvaluator
    from omni.eval.harness import EvalConfig, checkpoint_generate_fn, run_evaluation, write_results

    checkpoint = args.checkpoint
    if checkpoint is None:
        from omni.checkpoint import DEFAULT_CHECKPOINT_DIR
        checkpoint = DEFAULT_CHECKPOINT_DIR
    cfg = EvalConfig(joints=args.joints, densities=args.densities, cross=args.cross,
                     num_samples=min(args.num_samples, 32) if args.quick else args.num_samples,
                     batch_size=args.batch_size, seed=args.seed,
                     extra={"checkpoint": str(checkpoint), "preset": args.preset, "steps": args.steps,
                            "cfg_scale": args.cfg_scale})
    evaluator = TextMotionEvaluator.load(args.evaluator, device=args.device)
    gen, feature_norm, hint_norm = checkpoint_generate_fn(checkpoint, args.preset, args.steps, args.cfg_scale,
                                                          args.device)
    result = run_evaluation(args.data, evaluator, gen, feature_norm, hint_norm, cfg, progress=not args.no_progress)
    js, md = write_results(result, args.out, title=f"Evaluation of {checkpoint} ({args.preset})")
    print(md.read_text())
    print(f"wrote {md} and {js}")
    return 0
