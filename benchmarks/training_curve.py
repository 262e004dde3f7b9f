"""Quality against training steps: where is the curve heading? (issue 8)

    python benchmarks/training_curve.py --checkpoints omni/weights/default,runs/v2_history/step_* \
        --data data/omni_mocap --out docs/results/training_curve.json --png docs/results/training_curve.png

``--append`` keeps the rows already in ``--out`` and measures only the checkpoints not in it (a
long run's new snapshots; the earlier ones may be gone from disk).

For each checkpoint (its ``meta.trained_steps`` is the x axis): the x0 MSE of denoising real
validation clips at fixed noise levels t ∈ {100, 300, 500, 700, 900} (same clips, noise and
hints for every checkpoint; the high-noise end is the regime that lays out a motion), and, from
pure noise with the ``fast`` preset, on hand-written user prompts: probe pass rate, mean joint
acceleration and foot skating.
"""
from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

NOISE_LEVELS = (100, 300, 500, 700, 900)
PROBE_LABELS = ("walk", "run", "walk_back", "wave_right", "raise_both", "bow", "kick", "jump")


@torch.no_grad()
def denoising_mse(pipe, data: Path, clips: int = 48, seed: int = 0) -> dict[int, float]:
    from omni.data.loader import MotionDataset, iterate_eval
    from omni.train import masked_l2

    ds = MotionDataset(data, "val", mode="eval", density=5, eval_joints=("pelvis",), seed=seed,
                       feature_norm=pipe.feature_norm, hint_norm=pipe.hint_norm)
    out: dict[int, list[float]] = {t: [] for t in NOISE_LEVELS}
    gen = torch.Generator().manual_seed(seed)
    d = pipe._base_diffusion
    for batch in iterate_eval(ds, 16, limit=clips):
        x0, fm = batch["features"], batch["frame_mask"]
        emb = pipe.encode_texts(batch["text"])
        for t in NOISE_LEVELS:
            noise = torch.randn(x0.shape, generator=gen)
            tt = torch.full((x0.shape[0],), t, dtype=torch.long)
            x_t = d.q_sample(x0, tt, noise)
            pred = pipe.model(x_t, tt, emb, batch["hint"], batch["hint_mask"], fm)
            out[t].append(float(masked_l2(pred, x0, fm)))
    return {t: float(np.mean(v)) for t, v in out.items()}


def prompt_quality(pipe, seeds: int = 2, preset: str = "fast", **options) -> dict[str, float]:
    """From pure noise by default (``init="noise"``): probe pass rate, mean acceleration, skating
    and seconds per sample on one user prompt per label of :data:`PROBE_LABELS`."""
    import time

    from omni.eval.metrics import foot_skating_ratio
    from omni.eval.probes import run_probe
    from omni.eval.prompts import USER_PROMPTS
    from omni.eval.smoothness import mean_acceleration

    passed, acc, skate = [], [], []
    options = {"init": "noise", **options}
    t0 = time.perf_counter()
    for lab in PROBE_LABELS:
        res = pipe.generate(USER_PROMPTS[lab][0], length=120, seed=0, num_samples=seeds, preset=preset, **options)
        for j in res.joints:
            passed.append(run_probe(lab, j).passed)
        acc += list(mean_acceleration(res.joints))
        skate += list(foot_skating_ratio(res.joints))
    return {"probe_pass": float(np.mean(passed)), "mean_acceleration": float(np.mean(acc)),
            "foot_skating": float(np.mean(skate)), "s_per_sample": (time.perf_counter() - t0) / len(passed)}


def checkpoint_args(ap: argparse.ArgumentParser) -> None:
    """The options every per-checkpoint curve takes (this one, denoise_floor.py)."""
    ap.add_argument("--checkpoints", required=True, help="comma-separated folders (globs allowed)")
    ap.add_argument("--data", type=Path, default=Path("data/omni_mocap"))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--base-steps", type=int, default=0,
                    help="steps of the model a fine-tuned checkpoint (meta.init_from) started from")
    ap.add_argument("--append", action="store_true",
                    help="keep the rows already in --out (a checkpoint measured there is not measured again)")


def checkpoint_folders(spec: str) -> list[str]:
    """``--checkpoints``: comma-separated folders, globs expanded in sorted order."""
    folders = [p for pattern in spec.split(",") for p in sorted(glob.glob(pattern))]
    if not folders:
        raise SystemExit(f"--checkpoints: nothing matches {spec!r}")
    return folders


def total_steps(pipe, base_steps: int) -> int:
    """A checkpoint's training steps from the lineage's start: a run's snapshot (``init_from``
    in its meta, not a shipped folder) counts from the model it was fine-tuned from."""
    steps = int(pipe.meta.get("trained_steps", 0))
    if "init_from" in pipe.meta and "base_trained_steps" not in pipe.meta:
        steps += base_steps
    return steps


def main() -> None:
    from omni.pipeline import OmniControlPipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    checkpoint_args(ap)
    ap.add_argument("--png", type=Path, default=None)
    args = ap.parse_args()
    folders = checkpoint_folders(args.checkpoints)
    rows = []
    if args.append and args.out.is_file():   # same clips, noise and prompts: earlier rows stay comparable
        rows = [{**r, "x0_mse": {int(t): v for t, v in r["x0_mse"].items()}}
                for r in json.loads(args.out.read_text())["rows"]]
    measured = {r["checkpoint"] for r in rows}
    for folder in folders:
        if folder in measured:
            continue
        pipe = OmniControlPipeline.from_pretrained(folder)
        row = {"checkpoint": folder, "steps": total_steps(pipe, args.base_steps),
               "x0_mse": denoising_mse(pipe, args.data), **prompt_quality(pipe)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    rows.sort(key=lambda r: r["steps"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"noise_levels": NOISE_LEVELS, "probe_labels": PROBE_LABELS, "rows": rows},
                                   indent=1) + "\n")
    if args.png:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        steps = [r["steps"] for r in rows]
        fig, ax = plt.subplots(1, 3, figsize=(13, 3.4))
        for t in NOISE_LEVELS:
            ax[0].plot(steps, [r["x0_mse"][t] for r in rows], "o-", label=f"t={t}")
        ax[0].set_title("x0 MSE on val clips (lower is better)", fontsize=9)
        ax[0].legend(fontsize=7)
        ax[1].plot(steps, [r["probe_pass"] for r in rows], "o-")
        ax[1].set_title("prompt probes passed (from noise, fast)", fontsize=9)
        ax[2].plot(steps, [r["mean_acceleration"] for r in rows], "o-")
        ax[2].set_title("mean joint acceleration m/s² (real ≈ 3.8)", fontsize=9)
        for a in ax:
            a.set_xlabel("training steps", fontsize=8)
            a.tick_params(labelsize=7)
        fig.tight_layout()
        fig.savefig(args.png, dpi=110)


if __name__ == "__main__":
    main()
