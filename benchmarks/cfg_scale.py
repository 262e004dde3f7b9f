"""The classifier-free guidance scale of a retrieval start, side by side (not a test).

    .venv/bin/python benchmarks/cfg_scale.py --checkpoint omni/weights/default --scales 2.5,3.5,5 \
        --out docs/results/cfg_scale.json

Per scale, the quality report's measures (``omni.eval.quality.run_quality``, preset ``default``
with ``cfg_scale`` overridden, no control): the prompt probes on the hand-written user prompts
(4 per label x ``--prompt-seeds``, the label's median length), the labels whose acceleration is
within 1.3x of real (the test split's takes, and every take of the label), foot skating, and the
text-motion evaluator's FID / R-precision on ``--num-samples`` test captions, for each caption
draw of ``--fid-seeds`` (FID moves with the captions drawn: 0.21 at seed 0, 0.81 at seed 1 for
the same model, against 0.09 / 0.39 for the real motions), so a scale is judged by its ratio to
real on every draw.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SUMMARY_KEYS = ("prompt_pass_rate", "prompt_pass_rate_worst_label", "labels_within_1_3x_real_accel",
                "labels_within_1_3x_every_style_accel", "labels_compared", "skating_generated",
                "skating_generated_cleaned", "skating_real")


def parse_scales(text: str) -> list[float]:
    try:
        scales = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise SystemExit(f"--scales: expected numbers separated by commas, got {text!r}") from None
    if not scales or any(not s >= 1.0 for s in scales):
        raise SystemExit(f"--scales: each scale must be a number >= 1 (1 = no guidance), got {text!r}")
    return scales


def main(argv: list[str] | None = None) -> int:
    from omni.eval.evaluator import TextMotionEvaluator
    from omni.eval.quality import QualityConfig, run_quality
    from omni.pipeline import OmniControlPipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="omni/weights/default")
    ap.add_argument("--data", type=Path, default=Path("data/omni_mocap"))
    ap.add_argument("--evaluator", type=Path, default=Path("runs/evaluator"))
    ap.add_argument("--scales", default="2.5,3.5,5")
    ap.add_argument("--prompt-seeds", type=int, default=2)
    ap.add_argument("--num-samples", type=int, default=256)
    ap.add_argument("--fid-seeds", default="0,1")
    ap.add_argument("--out", type=Path, default=Path("docs/results/cfg_scale.json"))
    args = ap.parse_args(argv)
    scales = parse_scales(args.scales)
    try:
        fid_seeds = [int(s) for s in args.fid_seeds.split(",") if s.strip()]
    except ValueError:
        raise SystemExit(f"--fid-seeds: expected integers separated by commas, got {args.fid_seeds!r}") from None
    if not fid_seeds or args.prompt_seeds < 1 or args.num_samples < 2:
        raise SystemExit("--fid-seeds: at least one; --prompt-seeds: at least 1; --num-samples: at least 2")
    pipe = OmniControlPipeline.from_pretrained(args.checkpoint)
    evaluator = TextMotionEvaluator.load(args.evaluator)
    rows, t0 = [], time.perf_counter()
    for scale in scales:
        row: dict = {"cfg_scale": scale, "fid": []}
        for k, seed in enumerate(fid_seeds):
            # the probes once (seed 0's prompt samples); each further caption draw only for FID
            cfg = QualityConfig(num_samples=args.num_samples, prompt_seeds=args.prompt_seeds,
                                default_length_seeds=0, control_samples=0, seed=seed,
                                options={"cfg_scale": scale}, **({} if k == 0 else {"labels": ()}))
            result, _ = run_quality(pipe, args.data, cfg, evaluator=evaluator, progress=False)
            ev = result["evaluator"]
            row["fid"].append({"seed": seed, "fid": ev["generated"]["fid"], "fid_real": ev["real"]["fid"],
                               "r_top1": ev["generated"]["r_top1"], "r_top3": ev["generated"]["r_top3"],
                               "r_top3_real": ev["real"]["r_top3"]})
            if k == 0:
                row.update({key: result["summary"][key] for key in SUMMARY_KEYS})
                row["labels"] = {lab: p["generated_pass_rate"] for lab, p in result["probes"].items()}
        rows.append(row)
        print(f"cfg {scale}: probes {row['prompt_pass_rate']:.3f}, skating {row['skating_generated']:.3f}, FID "
              + ", ".join(f"{f['fid']:.3f} (real {f['fid_real']:.3f})" for f in row["fid"]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({
        "command": shlex.join(["python", "benchmarks/cfg_scale.py", *(sys.argv[1:] if argv is None else argv)]),
        "checkpoint": args.checkpoint, "preset": "default", "prompt_seeds": args.prompt_seeds,
        "num_samples": args.num_samples, "fid_seeds": fid_seeds, "rows": rows,
        "seconds": round(time.perf_counter() - t0, 1)}, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
