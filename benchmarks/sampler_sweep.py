"""Which sampler settings lay out a human motion from pure noise, per CPU second? (issue 8 item 3)

    .venv/bin/python benchmarks/sampler_sweep.py --checkpoint omni/weights/default --out docs/results/sampler_sweep.json

From pure noise (``init="noise"``, no control), one hand-written user prompt per label of
benchmarks/training_curve.py's PROBE_LABELS, ``--seeds`` samples each: prompt-probe pass rate,
mean joint acceleration (real clips ≈ 3.8 m/s²), foot skating and seconds per sample for DDPM
with 20 / 50 / 100 steps, DDIM 20 / 50, and CFG 1.5 / 4 at DDPM 50.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from training_curve import prompt_quality  # noqa: E402

# each names its sampler: the default preset's own (DDIM since 2026-12-22) must not leak into a row
SETTINGS = {
    "ddpm20": {"steps": 20, "sampler": "ddpm"}, "ddpm50": {"steps": 50, "sampler": "ddpm"},
    "ddpm100": {"steps": 100, "sampler": "ddpm"},
    "ddim20": {"steps": 20, "sampler": "ddim"}, "ddim50": {"steps": 50, "sampler": "ddim"},
    "ddpm50_cfg1.5": {"steps": 50, "sampler": "ddpm", "cfg_scale": 1.5},
    "ddpm50_cfg4": {"steps": 50, "sampler": "ddpm", "cfg_scale": 4.0},
}


def main() -> None:
    from omni.pipeline import OmniControlPipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="omni/weights/default")
    ap.add_argument("--settings", default=",".join(SETTINGS))
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    pipe = OmniControlPipeline.from_pretrained(args.checkpoint)
    rows = []
    for name in args.settings.split(","):
        if name not in SETTINGS:
            ap.error(f"--settings: unknown {name!r}; choose from {sorted(SETTINGS)}")
        rows.append({"setting": name, **SETTINGS[name],
                     **prompt_quality(pipe, seeds=args.seeds, preset="default", **SETTINGS[name])})
        print(json.dumps(rows[-1]), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"checkpoint": args.checkpoint, "seeds": args.seeds, "rows": rows},
                                       indent=1) + "\n")


if __name__ == "__main__":
    main()
