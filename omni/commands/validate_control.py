"""``python -m omni validate-control FILE``: print every error of a control spec (exit 1 if any)."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="control spec JSON file")


def run(args: argparse.Namespace) -> int:
    from omni.control import ControlSpec, validate_control

    if not args.file.is_file():
        raise ValueError(f"file: {args.file} not found")
    errors = validate_control(args.file)
    if errors:
        for err in errors:
            print(f"{args.file}: {err}")
        return 1
    spec = ControlSpec.from_json(args.file)
    length = spec.length if spec.length is not None else "unspecified"
    joints = ", ".join(f"{name} ({len(k)})" for name, k in spec.joints.items()) or "none"
    print(f"{args.file}: OK - length {length}, {spec.num_keyframes} keyframes; joints: {joints}")
    return 0
