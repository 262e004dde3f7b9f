"""``python -m omni <command>``: one CLI over the engine.

Each subcommand lives in ``omni/commands/<name>.py`` with ``register(parser)`` and
``run(args) -> int``; modules are imported lazily so ``--help`` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "generate": ("omni.commands.generate", "generate motions from text and a control spec"),
    "train": ("omni.commands.train", "train (or fine-tune) an OmniControl model"),
    "evaluate": ("omni.commands.evaluate", "evaluate a checkpoint: control errors, skating, FID, R-precision"),
    "train-evaluator": ("omni.commands.train_evaluator", "train the text-motion evaluator used for FID / R-precision"),
    "quality": ("omni.commands.quality", "quality report: prompt probes, realism vs real, control without teleports, FID"),
    "build-bank": ("omni.commands.build_bank", "build the retrieval bank (real clips + caption embeddings) beside a model"),
    "convert-official": ("omni.commands.convert_official", "convert a released OmniControl .pt checkpoint to our format"),
    "validate-control": ("omni.commands.validate_control", "check a control JSON file and print its errors"),
    "import-motion": ("omni.commands.import_motion", "import a BVH / joints / features file as the 22 joints, with a report"),
    "use-motion": ("omni.commands.use_motion", "use a motion as control (follow / inbetween / edit), optionally generate"),
    "generate-long": ("omni.commands.generate_long", "a JSON timeline of prompts -> one motion of up to 60 s"),
    "generate-scene": ("omni.commands.generate_scene", "a motion in a scene mesh (a scene preset, or mesh + prompt)"),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(prog="python -m omni", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        parser.print_help()
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    name, rest = argv[0], argv[1:]
    module = importlib.import_module(COMMANDS[name][0])
    cmd_parser = argparse.ArgumentParser(prog=f"python -m omni {name}", description=COMMANDS[name][1])
    module.register(cmd_parser)
    args = cmd_parser.parse_args(rest)
    try:
        return int(module.run(args) or 0)
    except ValueError as err:  # input errors: a clear message, no traceback
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
