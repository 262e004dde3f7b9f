"""``python -m omni generate-long``: a JSON timeline of prompts → one long motion (≤ 60 s).

Writes ``motion.npy`` (T, 22, 3), ``motion.bvh``, ``motion.glb`` (with the scene, if any) and
``report.json`` (windows, seams, per-segment probes, keyframe errors, constraint violations).
The timeline format is :mod:`omni.long_motion`'s; ``--scene`` adds a mesh for its
``no_penetration`` constraints and the GLB.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from omni.commands.pipeline_run import check_model_flags, denoising_progress, load_pipeline


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--timeline", type=Path, required=True, help="timeline JSON file (see omni.long_motion)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--scene", type=Path, default=None, help="scene mesh (.glb / .obj / .ply) for scene constraints")
    parser.add_argument("--checkpoint", type=Path, default=None, help="checkpoint folder (default: the shipped model)")
    parser.add_argument("--random-init", choices=("tiny", "small"), default=None,
                        help="use an untrained model of this size (tests, benchmarks)")
    parser.add_argument("--preset", choices=("fast", "default", "paper"), default="fast")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=None, help="denoising steps per window (overrides the preset)")
    parser.add_argument("--overlap-frames", type=int, default=None, help="frames each window re-uses (default: timeline's)")
    parser.add_argument("--device", default=None, help="cpu / cuda (default: auto)")
    parser.add_argument("--no-glb", action="store_true", help="skip the GLB file")


def run(args: argparse.Namespace) -> int:
    from omni.long_motion import Timeline, generate_long

    check_model_flags(args)
    if not args.timeline.is_file():
        raise ValueError(f"--timeline: file {args.timeline} not found")
    timeline = Timeline.from_json(args.timeline)       # validate before loading a model (seconds)
    scene = None
    if args.scene is not None:
        from omni.scene import Scene

        scene = Scene.load(args.scene)
    pipe = load_pipeline(args)
    with denoising_progress("denoising (all windows)") as progress:
        result = generate_long(pipe, timeline, seed=args.seed, preset=args.preset, steps=args.steps, scene=scene,
                               overlap=args.overlap_frames, progress=progress)
    write_long_outputs(result, args.out, glb=not args.no_glb, scene=scene)
    s = result.seams
    print(f"{result.length / result.fps:.1f} s in {len(result.windows)} windows; seams: acceleration x"
          f"{_fmt(s['accel_ratio'])}, foot skating x{_fmt(s['skating_ratio'])} of inside (target <= {s['target_ratio']})")
    for p in result.probes:
        print(f"segment {p['segment']} probe {p['label']}: {'pass' if p['passed'] else 'fail'}")
    print(f"wrote {args.out} ({result.settings['timing']['total_s']:.1f} s)")
    return 0


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def write_long_outputs(result, out: Path, glb: bool = True, scene=None) -> list[Path]:
    """Write a LongMotionResult into ``out``; returns the files written."""
    from omni.export import write_glb, write_npy
    from omni.io.bvh import write_bvh

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    joints = result.joints[0]
    files = [write_npy(out / "motion.npy", joints), write_bvh(out / "motion.bvh", joints, fps=result.fps)]
    if glb:
        mask = result.target_mask if result.target_mask.any() else None
        files.append(write_glb(out / "motion.glb", joints, result.target if mask is not None else None, mask,
                               fps=result.fps, scene=scene))
    (out / "report.json").write_text(result.to_json())
    (out / "timeline.json").write_text(json.dumps(result.timeline.to_json(), indent=1))
    return files + [out / "report.json", out / "timeline.json"]
