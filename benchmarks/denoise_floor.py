"""The network's noise floor at low noise: how much acceleration its x0 adds to a real clip.

    python benchmarks/denoise_floor.py --checkpoints omni/weights/default,runs/v5_history/step_* \
        --base-steps 17780 --ensemble 4 --out docs/results/denoise_floor.json [--append]

A retrieval-started sample ends on the network's x0 predictions at small t. Slow actions (a bow,
a raised hand) come out with 1.3-4x the real clips' acceleration: a mm-scale wobble in every
joint. This measures where it comes from. For real clips of each label (the quality report's
reference clips, first ``--clips``), noised to t and denoised in one pass (CFG 2.5 on the label's
words, no hint), it reports the x0 prediction's mean joint acceleration divided by the clip's own
(1 = the clip's; a static pose's wobble makes it large) and the x0 MSE. The same clips and noise
for every checkpoint, so rows compare. ``--ensemble K`` also averages K noise draws at each t: if
the excess falls as 1/sqrt(K), the network passes its input's noise through rather than adding a
fixed error of its own.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from training_curve import checkpoint_args, checkpoint_folders, total_steps  # noqa: E402

LABELS = ("bow", "raise_left", "raise_both", "byebye", "wave_right", "walk", "run", "kick", "punch")
NOISE_LEVELS = (0, 10, 50, 200)


def cfg_scale() -> float:
    """The default preset's classifier-free guidance scale (what a sample's last steps use)."""
    from omni.sampling import SAMPLING_PRESETS

    return SAMPLING_PRESETS["default"].cfg_scale


@torch.no_grad()
def floor(pipe, data: Path, clips: int, ensemble: int, seed: int = 0) -> dict[str, dict[str, dict[str, float]]]:
    """``{label: {t: {"accel_ratio", "x0_mse"}}}`` averaged over the label's first ``clips`` clips."""
    from omni.diffusion import ClassifierFreeDenoiser
    from omni.eval.quality import load_clips, load_joints, reference_clips
    from omni.eval.smoothness import mean_acceleration
    from omni.motion.representation import joints_to_features
    import omni.motion.skeleton as sk

    diffusion = pipe.diffusion(1000)
    gen = torch.Generator().manual_seed(seed)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for lab, (_, refs) in reference_clips(load_clips(data), LABELS).items():
        rows: dict[str, list[tuple[float, float]]] = {}
        for clip in refs[:clips]:
            joints = load_joints(data, clip.clip_id)[: sk.MAX_FRAMES]
            x = torch.as_tensor(pipe.feature_norm.normalize(joints_to_features(joints)), dtype=torch.float32)[None]
            empty = torch.zeros(1, x.shape[1], sk.NUM_JOINTS, 3)
            denoiser = ClassifierFreeDenoiser(pipe.model, pipe.encode_text(lab.replace("_", " ")), empty,
                                              empty.bool(), scale=cfg_scale())
            real_accel = float(mean_acceleration(pipe.decode(x).numpy()).mean())
            for t in NOISE_LEVELS:
                tt = torch.tensor([t])
                for k in sorted({1, ensemble}):
                    x0 = sum(denoiser(diffusion.q_sample(x, tt, torch.randn(x.shape, generator=gen)), tt)
                             for _ in range(k)) / k
                    key = f"{t}" if k == 1 else f"{t}x{k}"
                    rows.setdefault(key, []).append((float(mean_acceleration(pipe.decode(x0).numpy()).mean()) / real_accel,
                                                     float(((x0 - x) ** 2).mean())))
        out[lab] = {key: {"accel_ratio": float(np.mean([r[0] for r in v])), "x0_mse": float(np.mean([r[1] for r in v]))}
                    for key, v in rows.items()}
    return out


RECIPE = (("skip_smoothing", "skip smoothing grown"), ("fit_skip_smoothing_only", "blur gates only"),
          ("low_noise_share", "low-noise share"), ("accel_weight", "accel loss"), ("accel_max_t", "below t"),
          ("balance_kinds", "kind balance"), ("lr", "lr"), ("steps", "steps"))


def recipe(folder: Path) -> str:
    """The training levers of a run's checkpoint, read from its ``training.json`` (a
    ``<run>_history/step_N`` snapshot: its run's), e.g. ``low-noise share 0.5, accel loss 2``."""
    path = folder / "training.json"
    if not path.is_file() and folder.parent.name.endswith("_history"):
        path = folder.parent.with_name(folder.parent.name[: -len("_history")]) / "training.json"
    if not path.is_file():
        return ""
    from dataclasses import fields

    from omni.train import TrainConfig

    tc = json.loads(path.read_text()).get("train_config", {})
    off = {f.name: f.default for f in fields(TrainConfig)}   # a lever at the trainer's default is off
    shown = [(key, label) for key, label in RECIPE
             if key in tc and (key in ("lr", "steps") or tc[key] not in (off[key], None))]
    return ", ".join(label if isinstance(tc[key], bool) else f"{label} {tc[key]:g}" for key, label in shown)


def main() -> None:
    from omni.pipeline import OmniControlPipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    checkpoint_args(ap)
    ap.add_argument("--clips", type=int, default=4, help="real clips per label")
    ap.add_argument("--ensemble", type=int, default=1, help="also average this many noise draws per t")
    args = ap.parse_args()
    torch.set_num_threads(1)
    folders = checkpoint_folders(args.checkpoints)
    rows = []
    if args.append and args.out.is_file():   # same clips and noise draws: earlier rows stay comparable
        old = json.loads(args.out.read_text())
        if (old["clips"], old["ensemble"], old.get("base_steps", 0)) != (args.clips, args.ensemble, args.base_steps):
            raise SystemExit(f"--append: {args.out} was measured with --clips {old['clips']} --ensemble "
                             f"{old['ensemble']} --base-steps {old.get('base_steps', 0)}; rerun with those")
        rows = old["rows"]
    measured = {r["checkpoint"] for r in rows}
    for folder in (f for f in folders if f not in measured):
        pipe = OmniControlPipeline.from_pretrained(folder)
        row = {"checkpoint": folder, "trained_steps": total_steps(pipe, args.base_steps), "recipe": recipe(Path(folder)),
               "labels": floor(pipe, args.data, args.clips, args.ensemble)}
        rows.append(row)
        print(folder, " ".join(f"{lab}:" + "/".join(f"{v['accel_ratio']:.1f}" for v in r.values())
                               for lab, r in row["labels"].items()), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"noise_levels": NOISE_LEVELS, "cfg_scale": cfg_scale(), "clips": args.clips,
                                    "ensemble": args.ensemble, "base_steps": args.base_steps, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
