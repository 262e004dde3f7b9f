"""``python -m omni generate-scene``: a motion in a scene (a shipped preset, or a mesh + prompt).

    python -m omni generate-scene --preset chair_sit --out out/
    python -m omni generate-scene --scene room.glb --text "..." --control c.json --out out/

Writes ``motion.npy``, ``motion.bvh``, ``motion.glb`` (the scene merged in) and ``report.json``
(keyframe errors, constraint violations, penetration of every joint into the mesh). ``--no-scene-terms``
drops the scene constraints (to see what they do).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from omni.commands.pipeline_run import check_model_flags, denoising_progress, load_pipeline


def register(parser: argparse.ArgumentParser) -> None:
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--preset", default=None, help="a scene preset name (examples/scenes/<name>.json) or path")
    src.add_argument("--scene", type=Path, default=None, help="scene mesh (.glb / .gltf / .obj / .ply)")
    parser.add_argument("--text", default=None, help="prompt (with --scene)")
    parser.add_argument("--control", type=Path, default=None,
                        help="control JSON (with --scene; may hold constraints) or a gallery preset file")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--checkpoint", type=Path, default=None, help="checkpoint folder (default: the shipped model)")
    parser.add_argument("--random-init", choices=("tiny", "small"), default=None, help="an untrained model (tests)")
    parser.add_argument("--quality", choices=("fast", "default", "paper"), default=None, help="sampling preset")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--no-scene-terms", action="store_true", help="drop the no_penetration constraints")
    parser.add_argument("--device", default=None)


def run(args: argparse.Namespace) -> int:
    from omni.constraints import SCENE_TYPES, ConstraintSet
    from omni.control import ControlSpec
    from omni.preset_file import load_control_or_preset
    from omni.scene import Scene
    from omni.scene_presets import load_scene_preset

    check_model_flags(args)
    kwargs = {k: v for k, v in (("seed", args.seed), ("steps", args.steps), ("preset", args.quality)) if v is not None}
    if args.preset is not None:
        if args.text is not None or args.control is not None:
            raise ValueError("--text / --control: a preset brings its own (use --scene for your own)")
        preset = load_scene_preset(args.preset)
        scene = preset.scene()
        spec = preset.control_spec(scene, scene_terms=not args.no_scene_terms)
        text = preset.prompt
        kwargs.setdefault("seed", preset.seed)
        kwargs.setdefault("preset", preset.preset)
        for key, value in preset.guidance_overrides(kwargs["preset"]).items():
            kwargs.setdefault(key, value)
    else:
        spec, gallery = None, None
        if args.control is not None:   # a control file, or a gallery preset file (its prompt and settings)
            spec, gallery = load_control_or_preset(args.control)
        if gallery is not None:
            kwargs.setdefault("seed", gallery.seed)
            kwargs.setdefault("preset", gallery.preset)
            kwargs.setdefault("length", gallery.length)
            for key, value in gallery.overrides_for(kwargs["preset"]).items():
                kwargs.setdefault(key, value)
        text = args.text if args.text is not None else (gallery.prompt if gallery is not None else None)
        if text is None:
            raise ValueError("--text: required with --scene (or a preset file as --control)")
        scene = Scene.load(args.scene)
        if spec is not None and args.no_scene_terms:
            spec = ControlSpec(spec.joints, spec.length, spec.text, spec.meta,
                               tuple(c for c in spec.constraints if c.type not in SCENE_TYPES))
    pipe = load_pipeline(args)
    with denoising_progress() as progress:
        result = pipe.generate(text, control=spec, constraints=ConstraintSet((), scene=scene), progress=progress,
                               **kwargs)
    write_scene_outputs(result, scene, args.out)
    pen = scene_penetration(scene, result.joints[0])
    err = result.metrics[0]["max_error_m"]
    print(f"penetration: {pen['frames_penetrating']} frames, deepest {pen['max_depth_m'] * 100:.1f} cm "
          f"({pen['worst_joint'] or '-'}); largest keyframe error "
          + ("n/a" if err is None else f"{err * 100:.1f} cm"))
    print(f"wrote {args.out}")
    return 0


def scene_penetration(scene, joints) -> dict:
    """Every joint against the mesh (exact signed distance): frames with a joint inside, the
    deepest point (metres) and its joint."""
    import numpy as np

    from omni.motion.skeleton import JOINT_NAMES

    j = np.asarray(joints, dtype=np.float64)
    sd = scene.signed_distance(j.reshape(-1, 3)).reshape(j.shape[:2])
    depth = np.maximum(-sd, 0.0)
    worst = np.unravel_index(int(depth.argmax()), depth.shape)
    return {"frames_penetrating": int((sd < 0).any(1).sum()), "max_depth_m": float(depth.max()),
            "mean_depth_m": float(depth[sd < 0].mean()) if (sd < 0).any() else 0.0,
            "worst_joint": JOINT_NAMES[worst[1]] if depth.max() > 0 else None,
            "worst_frame": int(worst[0]) if depth.max() > 0 else None}


def write_scene_outputs(result, scene, out: Path) -> list[Path]:
    from omni.export import write_glb, write_npy
    from omni.io.bvh import write_bvh

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    joints = result.joints[0]
    mask = result.target_mask if result.target_mask.any() else None
    files = [write_npy(out / "motion.npy", joints), write_bvh(out / "motion.bvh", joints, fps=result.fps),
             write_glb(out / "motion.glb", joints, result.target if mask is not None else None, mask, fps=result.fps,
                       scene=scene)]
    report = json.loads(result.to_json())
    report["scene"] = scene.summary()
    report["penetration"] = scene_penetration(scene, joints)
    (out / "report.json").write_text(json.dumps(report, indent=1))
    return files + [out / "report.json"]
