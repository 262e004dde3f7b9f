"""The paper's Table 3 ablations on our test split (not a test).

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/ablations.py --checkpoint runs/default \
        --data data/omni_mocap --evaluator runs/evaluator --num-samples 64
    .venv/bin/python benchmarks/ablations.py ... --quick          # 8 samples per setting
    .venv/bin/python benchmarks/ablations.py ... --device cuda    # unchanged on a GPU

Rows: the full model; without spatial guidance (the hint branch alone); without realism
guidance (the network sees no hint, spatial guidance alone); the gradient taken w.r.t. x_t
(before the network) instead of μ_t. Settings (``--settings``): ``JOINT:DENSITY`` or
``all:DENSITY`` (the average over the 6 evaluation joints); default pelvis at density 5 and 25
and all joints at density 5. Every row goes through ``python -m omni evaluate``'s harness
(``omni.eval.harness``) with the same seeds, so rows differ only by the ablation. Columns:
Traj. err, Loc. err (50 cm), Avg. err (m), foot skating ratio, FID and R-precision top-3 (with
``--evaluator``), and generation seconds per sample (batched). Writes ``ablations.json`` and
``ablations.md`` to ``--out`` (default ``docs/results/``).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from omni.commands.evaluate import add_generation_args, generation_overrides  # noqa: E402
from omni.eval.harness import (ABLATION_LABELS, ABLATIONS, DEFAULT_JOINTS, EvalConfig, PipelineGenerator,  # noqa: E402
                               ablation_overrides, describe_machine, machine_info, markdown_table,
                               run_evaluation)
from omni.motion import skeleton as sk  # noqa: E402

DEFAULT_SETTINGS = ("pelvis:5", "pelvis:25", "all:5")
HEADERS = ("Setting", "Method", "Traj. err ↓", "Loc. err ↓", "Avg. err (m) ↓", "Skate ↓", "FID ↓", "R@3 ↑",
           "s / sample", "N")


def parse_setting(text: str) -> tuple[str, tuple[str, ...], int | float]:
    """``'pelvis:5'`` / ``'all:5'`` → (label, joints, density); ValueError names the setting."""
    from omni.data.loader import keyframe_count

    joint, sep, dens = text.partition(":")
    if not sep:
        raise ValueError(f"--settings: {text!r} must be JOINT:DENSITY or all:DENSITY")
    try:
        density = float(dens)
    except ValueError:
        raise ValueError(f"--settings: density {dens!r} of {text!r} is not a number") from None
    density = int(density) if density.is_integer() else density
    keyframe_count(density, sk.MAX_FRAMES)  # validates the density (ValueError names it)
    joints = DEFAULT_JOINTS if joint == "all" else (sk.JOINT_NAMES[sk.joint_index(joint)],)
    label = f"{'6 joints (avg)' if joint == 'all' else joints[0]}, density {density}"
    return label, tuple(joints), density


def run(args: argparse.Namespace) -> dict[str, Any]:
    from omni.pipeline import OmniControlPipeline

    if args.threads:
        torch.set_num_threads(args.threads)
    settings = [parse_setting(s) for s in args.settings]
    ablations = args.ablations
    for name in ablations:
        ablation_overrides(name)  # validates
    base = generation_overrides(args)  # --guidance-* flags (args.ablation is 'full'): every guided row
    pipe = OmniControlPipeline.from_pretrained(args.checkpoint, device=args.device)
    evaluator = None
    if args.evaluator is not None:
        from omni.eval.evaluator import TextMotionEvaluator
        evaluator = TextMotionEvaluator.load(args.evaluator, device=pipe.device)
    n = 8 if args.quick else args.num_samples
    gens = {}
    for name in ablations:
        extra = {} if name == "no_spatial" else base  # no guidance flags without spatial guidance
        gens[name] = PipelineGenerator(pipe, args.preset, args.steps, args.cfg_scale,
                                       **{**extra, **ablation_overrides(name)})
    out: dict[str, Any] = {"machine": machine_info(pipe.device), "checkpoint": pipe.meta.get("checkpoint"),
                           "num_samples": n, "seed": args.seed, "rows": [], "real": {}}
    t0 = time.time()
    for label, joints, density in settings:
        cfg = EvalConfig(joints=joints, densities=[density], num_samples=n, batch_size=args.batch_size,
                         seed=args.seed)
        for name in ablations:
            print(f"{label}: {ABLATION_LABELS[name]}", flush=True)
            res = run_evaluation(args.data, evaluator, gens[name], pipe.feature_norm, pipe.hint_norm, cfg,
                                 progress=not args.no_progress)
            out["real"][label] = res["real"]
            out["rows"].append({"setting": label, "ablation": name, "method": ABLATION_LABELS[name],
                                "generation": gens[name].describe(), **res["average"]})  # 'all': the joint average
            out["skating_frames"] = res["skating_frames"]
    out["seconds"] = time.time() - t0
    return out


def to_markdown(out: dict[str, Any]) -> str:
    rows = []
    for label, real in out["real"].items():
        rows.append([label, "Real", real["traj_fail_50cm"], real["kps_fail_50cm"], real["avg_err"], real["skating"],
                     real["fid"], real["r_top3"], "–", real["num_samples"]])
        for r in (r for r in out["rows"] if r["setting"] == label):
            rows.append([label, r["method"], r["traj_fail_50cm"], r["kps_fail_50cm"], r["avg_err"], r["skating"],
                         r["fid"], r["r_top3"], f"{r['sec_per_sample']:.3f}", r["num_samples"]])
    g = next((r["generation"] for r in out["rows"] if r["ablation"] == "full"), out["rows"][0]["generation"])
    lines = ["# Ablations (paper Table 3) on our test split", "", *markdown_table(HEADERS, rows), "",
             f"Checkpoint {out['checkpoint']}; preset {g['preset']} ({g['sampler']} {g['steps']} steps, CFG "
             f"{g['cfg_scale']}); {out['num_samples']} samples per setting (seed {out['seed']}, the same items and "
             f"noise for every row); {out['seconds']:.0f} s in all.",
             "Traj./Loc. err at 50 cm; s / sample = generation wall time per sample in batches. "
             f"Skating over {out.get('skating_frames', 'all generated frames')}. FID / R@3 are NaN without "
             "--evaluator. 'w/o realism guidance' = the network gets a zero hint and an all-False mask while spatial "
             "guidance uses the real targets; 'gradient w.r.t. x_t' guides the noisy input before the network.",
             describe_machine(out["machine"])]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=None, help="checkpoint folder (default: the shipped model)")
    ap.add_argument("--data", type=Path, required=True, help="HumanML3D-layout dataset (its test split)")
    ap.add_argument("--evaluator", type=Path, default=None, help="evaluator folder (FID, R-precision)")
    ap.add_argument("--settings", type=lambda t: [s.strip() for s in t.split(",") if s.strip()],
                    default=list(DEFAULT_SETTINGS), help="comma-separated JOINT:DENSITY or all:DENSITY")
    ap.add_argument("--ablations", type=lambda t: [s.strip() for s in t.split(",") if s.strip()],
                    default=list(ABLATIONS), help=f"comma-separated subset of {','.join(ABLATIONS)}")
    add_generation_args(ap)
    ap.add_argument("--num-samples", type=int, default=64, help="samples per setting")
    ap.add_argument("--quick", action="store_true", help="8 samples per setting")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--seed", type=int, default=10)
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    ap.add_argument("--device", default="cpu", help="cpu / cuda")
    ap.add_argument("--out", type=Path, default=Path("docs/results"))
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.ablation != "full":
        ap.error("--ablation: use --ablations to choose the rows of this table")
    if not (args.data / "test.txt").is_file():
        ap.error(f"--data: {args.data} has no test.txt")
    try:
        out = run(args)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "ablations.json").write_text(json.dumps(out, indent=1))
    md = to_markdown(out)
    (args.out / "ablations.md").write_text(md)
    print(md)
    print(f"wrote {args.out / 'ablations.md'} and {args.out / 'ablations.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
