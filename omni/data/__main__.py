"""``python -m omni.data build --mocap ../shared/mocap --out DIR [--workers 2] [--limit N]``."""
from __future__ import annotations

import argparse
import sys

from .build import build_dataset, format_summary


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m omni.data", description="dataset tools")
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build a HumanML3D-layout dataset from the BVH mocap")
    b.add_argument("--mocap", default="../shared/mocap", help="mocap root (bandai/, cmu/)")
    b.add_argument("--out", required=True, help="output folder (built in OUT.tmp, then renamed)")
    b.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    b.add_argument("--limit", type=int, default=None, help="build only N takes spread over the list")
    b.add_argument("--match", action="append", default=None,
                   help="only takes whose name contains this text (repeatable)")
    b.add_argument("--seed", type=int, default=0, help="split / caption seed (default 0)")
    b.add_argument("--force", action="store_true", help="replace a non-empty output folder")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        summary = build_dataset(args.mocap, args.out, workers=args.workers, limit=args.limit, match=args.match,
                                seed=args.seed, force=args.force, progress=not args.quiet)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(format_summary(summary))
    return 1 if summary["takes_failed"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
