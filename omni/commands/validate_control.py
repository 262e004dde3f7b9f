"""``python -m omni validate-control FILE``: print every error of a control spec (exit 1 if any).

FILE is a control file or a gallery preset file (``examples/*.json``); a preset's control is
checked against the preset's own length, as ``generate`` will use it.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="control spec JSON file or gallery preset file")


def run(args: argparse.Namespace) -> int:
    from omni.control import ControlSpec, validate_control
    from omni.preset_file import is_preset_file, load_preset_file

    if not args.file.is_file():
        raise ValueError(f"file: {args.file} not found")
    try:
        data = json.loads(args.file.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        data = None                         # validate_control names the problem
    if is_preset_file(data):
        try:
            preset = load_preset_file(args.file)
        except ValueError as err:
            print(err)
            return 1
        spec, length, what = preset.control, preset.length, f"preset {preset.name!r}, "
    else:
        errors = validate_control(args.file)
        if errors:
            for err in errors:
                print(f"{args.file}: {err}")
            return 1
        spec = ControlSpec.from_json(args.file)
        length, what = (spec.length if spec.length is not None else "unspecified"), ""
    joints = ", ".join(f"{name} ({len(k)})" for name, k in (spec.joints.items() if spec else ())) or "none"
    keys = spec.num_keyframes if spec is not None else 0
    print(f"{args.file}: OK - {what}length {length}, {keys} keyframes; joints: {joints}")
    return 0
