"""``python -m omni quality --checkpoint DIR --data DIR``: the quality report (what a viewer sees).

Prompt following (kinematic probes on user-style prompts), realism against real clips of the
same label, control without teleports (sparse, dense, in-betweening) and, with ``--evaluator``,
FID / R-precision (32-candidate pools) / diversity; see ``omni/eval/quality.py``. Writes
``quality.json``, ``quality.md`` and ``quality.png`` to ``--out``. Options of
``OmniControlPipeline.generate`` that the report does not know pass through ``--option``:

    python -m omni quality --checkpoint runs/v2 --data data/omni_mocap --evaluator runs/evaluator \\
        --option guidance_smooth_frames=4 --option foot_cleanup=true
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

from omni.eval.probes import ACTION_LABELS
from omni.eval.quality import CONTROL_SETTINGS


def _csv(choices: tuple[str, ...], name: str):
    def parse(text: str) -> list[str]:
        items = [t.strip() for t in text.split(",") if t.strip()]
        bad = [t for t in items if t not in choices]
        if not items or bad:
            raise argparse.ArgumentTypeError(f"{name}: unknown {bad[0]!r}; expected a comma-separated list of "
                                             f"{', '.join(choices)}" if bad else f"{name}: empty list")
        return items
    return parse


def parse_option(text: str) -> tuple[str, Any]:
    """``key=value`` -> (key, value); the value is read as JSON (true, 4, 0.5, null, "x"), else kept as text."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"--option: expected key=value with a Python keyword name, got {text!r}")
    try:
        return key, json.loads(raw)
    except json.JSONDecodeError:
        return key, raw


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", type=Path, default=None, help="model folder (default: the shipped model)")
    parser.add_argument("--data", required=True, type=Path, help="dataset built by `python -m omni.data build`")
    parser.add_argument("--out", type=Path, default=Path("outputs/quality"), help="folder for quality.json/.md/.png")
    parser.add_argument("--evaluator", type=Path, default=None,
                        help="folder from `python -m omni train-evaluator` (without it: no FID / R-precision)")
    parser.add_argument("--num-samples", type=int, default=256,
                        help="text-only samples of test captions for FID / R-precision / diversity (>= 256 advised)")
    parser.add_argument("--prompt-seeds", type=int, default=2, help="samples per user prompt (4 prompts per label)")
    parser.add_argument("--default-length-seeds", type=int, default=1,
                        help="samples per user prompt at the studio's default length (0 = skip)")
    parser.add_argument("--control-samples", type=int, default=12, help="samples per control setting")
    parser.add_argument("--labels", type=_csv(ACTION_LABELS, "--labels"), default=list(ACTION_LABELS))
    parser.add_argument("--control-settings", type=_csv(CONTROL_SETTINGS, "--control-settings"),
                        default=list(CONTROL_SETTINGS))
    parser.add_argument("--preset", default="default", choices=("paper", "default", "fast"))
    parser.add_argument("--steps", type=int, default=None, help="diffusion steps (default: the preset's)")
    parser.add_argument("--option", type=parse_option, action="append", default=[], metavar="KEY=VALUE",
                        help="extra OmniControlPipeline.generate option, repeatable (JSON values)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument("--device", default="cpu", help="cpu / cuda")
    parser.add_argument("--no-png", action="store_true", help="skip the figure")
    parser.add_argument("--no-progress", action="store_true")


def _code_version() -> str | None:
    """``git describe`` of the checkout the report ran from, '+ local changes' when dirty; None outside git."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"commit {head}" + (" + local changes" if dirty else "")


def run(args: argparse.Namespace) -> int:
    import torch

    from omni.eval.harness import describe_machine, machine_info
    from omni.eval.quality import QualityConfig, run_quality, write_report
    from omni.pipeline import OmniControlPipeline

    if args.threads is not None:
        if args.threads < 1:
            raise ValueError(f"--threads: must be >= 1, got {args.threads}")
        torch.set_num_threads(args.threads)
    if not (args.data / "meta.json").is_file():
        raise ValueError(f"--data: {args.data} has no meta.json (build it with `python -m omni.data build`)")
    options = dict(args.option)
    cfg = QualityConfig(num_samples=args.num_samples, prompt_seeds=args.prompt_seeds,
                        default_length_seeds=args.default_length_seeds,
                        control_samples=args.control_samples, labels=args.labels,
                        control_settings=args.control_settings, preset=args.preset, steps=args.steps,
                        options=options, seed=args.seed)
    pipe = OmniControlPipeline.from_pretrained(args.checkpoint, device=args.device)
    evaluator = None
    if args.evaluator is not None:
        from omni.eval.evaluator import TextMotionEvaluator

        evaluator = TextMotionEvaluator.load(args.evaluator, device=args.device)
    result, figure = run_quality(pipe, args.data, cfg, evaluator=evaluator, progress=not args.no_progress,
                                 log=lambda m: print(m, file=sys.stderr))
    command = "python -m omni quality " + " ".join(shlex.quote(a) for a in sys.argv[2:]) \
        if len(sys.argv) > 1 and sys.argv[1] == "quality" else None
    paths = write_report(result, figure, args.out, command=command,
                         machine=describe_machine(machine_info(args.device)), render_png=not args.no_png,
                         code_version=_code_version())
    print(paths["md"].read_text())
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0
