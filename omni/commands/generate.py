"""``python -m omni generate``: text (+ control JSON) → sample_<i>.npy / .bvh / .glb / .mp4 / .gif, control.json,
metrics.json.

``--control`` takes a control file or a gallery preset file (``examples/*.json``: prompt + control +
settings, see :mod:`omni.preset_file`); flags given on the command line win over the preset's.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from omni.commands.control_input import add_control_arguments, resolve_inputs
from omni.commands.pipeline_run import check_model_flags, denoising_progress, load_pipeline


def register(parser: argparse.ArgumentParser) -> None:
    add_control_arguments(parser)   # --text --control/--preset-file --length(-seconds) --preset --seed --num-samples
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--checkpoint", type=Path, default=None, help="checkpoint folder (default: the shipped model)")
    parser.add_argument("--random-init", choices=("tiny", "small"), default=None,
                        help="use an untrained model of this size instead of a checkpoint (tests, benchmarks)")
    parser.add_argument("--steps", type=int, default=None, help="denoising steps (overrides the preset)")
    parser.add_argument("--cfg-scale", type=float, default=None, help="classifier-free guidance scale")
    parser.add_argument("--device", default=None, help="cpu / cuda (default: auto)")
    parser.add_argument("--no-glb", action="store_true", help="skip the GLB files")
    parser.add_argument("--no-video", action="store_true", help="skip the MP4 / GIF renders (about 2 s per sample)")
    parser.add_argument("--foot-cleanup", action=argparse.BooleanOptionalAction, default=True,
                        help="lock planted feet on the floor (omni.motion.foot_cleanup; on by default, as in the "
                             "studio; --no-foot-cleanup: the network's own feet, as the paper's method gives them)")


def run(args: argparse.Namespace) -> int:
    check_model_flags(args)
    # Validate the cheap inputs before loading a model and a text encoder (seconds).
    inputs = resolve_inputs(args)
    if inputs.preset_file is not None:
        print(inputs.describe())
    pipe = load_pipeline(args)
    overrides = {**inputs.overrides, "foot_cleanup": args.foot_cleanup}
    if args.cfg_scale is not None:
        overrides["cfg_scale"] = args.cfg_scale
    with denoising_progress() as progress:
        result = pipe.generate(inputs.text, control=inputs.control, length=inputs.length, seed=inputs.seed,
                               num_samples=inputs.num_samples, preset=inputs.preset, steps=args.steps,
                               progress=progress, **overrides)
    write_outputs(result, args.out, glb=not args.no_glb, video=not args.no_video)
    for i, m in enumerate(result.metrics):
        err = "n/a" if m["mean_error_m"] is None else f"{m['mean_error_m'] * 100:.2f} cm"
        print(f"sample {i}: mean keyframe error {err}, foot skating {m['foot_skating_ratio']:.3f}")
    print(f"wrote {args.out} ({result.settings['timing']['total_s']:.1f} s)")
    return 0


def write_outputs(result, out: Path, glb: bool = True, video: bool = False) -> list[Path]:
    """Write every sample of a GenerationResult into ``out``; returns the files written.

    video: also render ``sample_<i>.mp4`` and ``.gif`` (:mod:`omni.export.video`), with a progress bar.
    """
    from omni.io.bvh import write_bvh

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    try:
        from omni.export.glb import write_glb
    except ImportError:  # the studio's exporter is optional for the CLI
        write_glb = None
    for i, joints in enumerate(result.joints):
        np.save(out / f"sample_{i}.npy", joints)
        written += [out / f"sample_{i}.npy", write_bvh(out / f"sample_{i}.bvh", joints, fps=result.fps)]
        if glb and write_glb is not None:
            mask = result.target_mask if result.target_mask.any() else None
            written.append(write_glb(out / f"sample_{i}.glb", joints, target=result.target if mask is not None else None,
                                     target_mask=mask, fps=result.fps))
    if video:
        from tqdm import tqdm

        from omni.export.video import write_videos

        mask = result.target_mask if result.target_mask.any() else None
        for i in tqdm(range(len(result.joints)), desc="video", unit="sample"):
            written += write_videos(result.joints[i], result.target if mask is not None else None, mask,
                                    fps=result.fps, mp4=out / f"sample_{i}.mp4", gif=out / f"sample_{i}.gif",
                                    title=result.text or None)
    control = result.control.to_dict() if result.control is not None else {"length": result.length, "joints": {}}
    (out / "control.json").write_text(json.dumps(control, indent=2))
    (out / "metrics.json").write_text(result.to_json())
    return written + [out / "control.json", out / "metrics.json"]
