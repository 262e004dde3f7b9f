"""``python -m omni use-motion``: use a motion as control (follow / inbetween / edit), optionally generating.

    python -m omni use-motion walk.bvh --use follow --joints pelvis --axes xz --every 5 --control-out path.json
    python -m omni use-motion walk.bvh --use follow --joints pelvis --axes xz --text "a person walks like a zombie" --out outputs/zombie
    python -m omni use-motion walk.bvh --use inbetween --times 0,4 --length-seconds 5 --text "a person jumps" --out outputs/jump
    python -m omni use-motion walk.bvh --use edit --from 0 --to 8 --window 3,5 --text "a person kicks" --out outputs/kick
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from omni.commands.import_motion import add_import_args, import_options


def _seconds_list(text: str) -> list[float]:
    try:
        return [float(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated seconds, got {text!r}") from None


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("motion", type=Path, help="a .bvh / .bvh.gz take or a joints / features .npy")
    parser.add_argument("--use", choices=("follow", "inbetween", "edit"), required=True)
    parser.add_argument("--joints", default=None, help="follow / inbetween: comma-separated joints (follow default pelvis)")
    parser.add_argument("--axes", default="xyz", help="follow / inbetween: axes to key (xz = a ground path)")
    parser.add_argument("--from", dest="start", type=float, default=0.0, help="start of the part used (s)")
    parser.add_argument("--to", dest="end", type=float, default=None, help="end of the part used (s)")
    parser.add_argument("--every", type=int, default=1, help="follow / edit: a keyframe every N frames")
    parser.add_argument("--count", type=int, default=None, help="follow: N keyframes in all (instead of --every)")
    parser.add_argument("--at", type=float, default=0.0, help="follow: where the part starts in the new motion (s)")
    parser.add_argument("--times", type=_seconds_list, default=None, help="inbetween: times of the poses (s), e.g. 0,4")
    parser.add_argument("--length-seconds", type=float, default=None, help="follow / inbetween: new motion length (s)")
    parser.add_argument("--window", type=_seconds_list, default=None, help="edit: from,to seconds of the clip to regenerate")
    parser.add_argument("--keep-joints", default=None, help="edit: comma-separated joints kept over the whole clip")
    parser.add_argument("--blend", type=int, default=6, help="edit: frames over which each join is crossfaded")
    parser.add_argument("--no-retarget", action="store_true", help="keep the motion's own proportions")
    parser.add_argument("--control-out", type=Path, default=None, help="write the control JSON here")
    gen = parser.add_argument_group("generate (with --text)")
    gen.add_argument("--text", default=None, help="prompt: generate with this control ('' = unconditional)")
    gen.add_argument("--out", type=Path, default=None, help="output folder (with --text)")
    gen.add_argument("--checkpoint", type=Path, default=None)
    gen.add_argument("--random-init", choices=("tiny", "small"), default=None)
    gen.add_argument("--preset", choices=("fast", "default", "paper"), default="default")
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--steps", type=int, default=None)
    gen.add_argument("--num-samples", type=int, default=1)
    gen.add_argument("--device", default=None)
    gen.add_argument("--no-glb", action="store_true")
    add_import_args(parser)


def build_use(args: argparse.Namespace) -> dict:
    """The ``MotionUse`` dict from the flags (only the ones given)."""
    use: dict = {"use": args.use, "axes": args.axes, "start": args.start, "every": args.every, "blend": args.blend,
                 "retarget": not args.no_retarget}
    for key, value in (("joints", args.joints), ("end", args.end), ("count", args.count), ("times", args.times),
                       ("length", args.length_seconds), ("window", args.window), ("keep_joints", args.keep_joints)):
        if value is not None:
            use[key] = value
    if args.use == "follow" and args.at:
        use["at"] = args.at
    return use


def run(args: argparse.Namespace) -> int:
    from omni.io import load_motion
    from omni.motion_use import MotionUse

    if args.text is None and args.control_out is None:
        raise ValueError("give --control-out (write the control) and/or --text with --out (generate)")
    if (args.text is None) != (args.out is None):
        raise ValueError("--text and --out: give both to generate")
    if args.use == "edit" and args.text is None:
        print("note: an edit is applied after generation; without --text only its control is written")
    use = MotionUse.from_dict(build_use(args))          # cheap checks before the import and the model
    motion = load_motion(args.motion, **import_options(args, args.motion))
    print(motion.report.summary())
    control, edit = use.build(motion)
    print(f"control: {control.num_keyframes} keyframes on {len(control.joints)} joint(s), {control.length} frames")
    if args.control_out is not None:
        args.control_out.parent.mkdir(parents=True, exist_ok=True)
        args.control_out.write_text(control.to_json())
        print(f"wrote {args.control_out}")
    if args.text is None:
        return 0
    result = _generate(args, control)
    if edit is not None:
        joints = edit.apply(result.joints)
        result = dataclasses.replace(result, joints=joints)
        report = edit.join_report(joints[0])
        report["generation_keyframe_error_m"] = [m["mean_error_m"] for m in result.metrics]
    from omni.commands.generate import write_outputs

    write_outputs(result, args.out, glb=not args.no_glb)
    (args.out / "motion_import.json").write_text(json.dumps({"import": motion.report.to_dict(), "use": use.to_dict(),
                                                              **({"edit": report} if edit is not None else {})},
                                                             indent=2, default=float))
    for i, m in enumerate(result.metrics):
        err = "n/a" if m["mean_error_m"] is None else f"{m['mean_error_m'] * 100:.2f} cm"
        print(f"sample {i}: mean keyframe error {err} (before the edit's composite), foot skating {m['foot_skating_ratio']:.3f}")
    if edit is not None:
        steps = ", ".join(f"{j['max_step_m'] * 100:.1f} cm" for j in report["joins"])
        print(f"edit: kept {report['kept_frames']} frames, regenerated {report['regenerated_frames']}; "
              f"largest step at the joins {steps} (the take's 99th percentile step {report['original_p99_step_m'] * 100:.1f} cm)")
    print(f"wrote {args.out}")
    return 0


def _generate(args: argparse.Namespace, control):
    from omni.commands.pipeline_run import denoising_progress, load_pipeline

    pipe = load_pipeline(args)
    with denoising_progress() as progress:
        return pipe.generate(args.text, control=control, seed=args.seed, num_samples=args.num_samples,
                             preset=args.preset, steps=args.steps, progress=progress)
