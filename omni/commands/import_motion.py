"""``python -m omni import-motion``: a BVH / joints .npy / features .npy -> 22 joints + what was detected."""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_import_args(parser: argparse.ArgumentParser) -> None:
    """The import options shared by ``import-motion`` and ``use-motion``."""
    g = parser.add_argument_group("import")
    g.add_argument("--joint-map", default=None,
                   help="JSON joint map, or a convention name (mixamo, cmu_asf, cmu_mb, lafan1, smpl, biped, unreal, "
                        "rokoko, truebones, topology, ...); default: detected")
    g.add_argument("--up-axis", default=None, help="y, z, -z, ... (default: detected)")
    g.add_argument("--scale", type=float, default=None, help="metres per file unit (default: from the body height)")
    g.add_argument("--src-fps", type=float, default=None, help=".npy only: its frame rate (default 20)")
    g.add_argument("--sample", type=int, default=None, help=".npy with several motions (N, T, 22, 3): which one")
    g.add_argument("--keep-tpose", action="store_true", help="BVH only: keep a leading T-pose")
    g.add_argument("--floor", choices=("auto", "lowest_foot", "keep"), default="auto")


def import_options(args: argparse.Namespace, path: Path) -> dict:
    """Keyword arguments for ``omni.io.load_motion`` from the parsed flags (only those that apply)."""
    from omni.io.motion_import import _sniff

    bvh = _sniff(path) == "bvh"
    opts: dict = {"floor": args.floor}
    for flag, key, only_bvh in (("joint_map", "joint_map", True), ("up_axis", "up_axis", None), ("scale", "scale", None),
                                ("src_fps", "src_fps", False), ("sample", "sample", False)):
        value = getattr(args, flag)
        if value is None:
            continue
        if only_bvh is not None and only_bvh != bvh:
            raise ValueError(f"--{flag.replace('_', '-')}: does not apply to a {'BVH' if bvh else '.npy'} file")
        opts[key] = value
    if args.keep_tpose:
        if not bvh:
            raise ValueError("--keep-tpose: does not apply to a .npy file")
        opts["trim_tpose"] = False
    return opts


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("motion", type=Path, help="a .bvh / .bvh.gz take, joints .npy (T, 22, 3) or features .npy (T, 263)")
    parser.add_argument("--out", type=Path, default=None, help="write the joints (T, 22, 3) here (.npy)")
    parser.add_argument("--report", type=Path, default=None, help="write the import report here (.json)")
    parser.add_argument("--bvh", type=Path, default=None, help="also export the imported joints as our BVH")
    add_import_args(parser)


def run(args: argparse.Namespace) -> int:
    from omni.export import write_npy
    from omni.io import load_motion, write_bvh

    motion = load_motion(args.motion, **import_options(args, args.motion))
    print(motion.report.summary())
    if args.report is not None:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(motion.report.to_dict(), indent=2))
        print(f"wrote {args.report}")
    if args.out is not None:
        print(f"wrote {write_npy(args.out, motion.joints)}")
    if args.bvh is not None:
        print(f"wrote {write_bvh(args.bvh, motion.joints, fps=motion.fps)}")
    return 0
