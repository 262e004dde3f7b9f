"""The CLI's control input: ``--control FILE`` (a control file or a gallery preset file, told apart
by content) or ``--preset-file FILE`` (a preset only), merged with the command line.

A preset file brings a prompt, a control and settings (length, seed, sampling preset, number of
samples); anything given on the command line wins, e.g.
``--control examples/pelvis_circle.json --num-samples 2`` keeps the preset's prompt, control,
length, seed and sampling preset and makes two samples. The preset's guidance ``overrides`` (a
sit's) go with it unless ``--preset`` names a sampling preset that does not take them (``paper``:
the official rule stays the official method), as a scene preset's contacts' guidance does.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

from omni.control import ControlSpec
from omni.motion.skeleton import FPS, MAX_FRAMES, MIN_FRAMES
from omni.preset_file import PresetFile, load_control_or_preset, load_preset_file

__all__ = ["add_control_arguments", "GenerationInputs", "resolve_inputs"]

DEFAULTS = {"seed": 0, "preset": "default", "num_samples": 1}


@dataclass(frozen=True)
class GenerationInputs:
    """What to generate, after merging a preset file with the command line."""
    text: str
    control: ControlSpec | None
    length: int | None          # frames; None: the control's own length, else 196
    seed: int
    preset: str
    num_samples: int
    preset_file: PresetFile | None = None
    overrides: dict = field(default_factory=dict)   # generate() options from the preset file

    def describe(self) -> str:
        """One line saying where the inputs came from (printed by the CLI)."""
        if self.preset_file is None:
            return ""
        p = self.preset_file
        keys = 0 if self.control is None else self.control.num_keyframes
        extra = "".join(f", {k} {v:g}" for k, v in self.overrides.items())
        dropped = (f" (its {', '.join(p.overrides)} do not apply to {self.preset})"
                   if p.overrides and not self.overrides else "")
        return (f"preset file {p.name!r}: {keys} keyframes, {self.length} frames, seed {self.seed}, "
                f"preset {self.preset}, {self.num_samples} sample(s){extra}{dropped}")


def add_control_arguments(parser: argparse.ArgumentParser) -> None:
    """``--text --control --preset-file --length-seconds/--length --preset --seed --num-samples``."""
    parser.add_argument("--text", default=None,
                        help="prompt ('' = unconditional; default: the preset file's prompt)")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--control", type=Path, default=None,
                        help="control spec JSON file (see omni.control) or a gallery preset file (examples/*.json)")
    source.add_argument("--preset-file", type=Path, default=None,
                        help="a gallery preset file (examples/*.json): its prompt, control and settings")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--length-seconds", type=float, default=None, help="motion length in seconds (20 fps)")
    group.add_argument("--length", type=int, default=None, help="motion length in frames (24..196)")
    parser.add_argument("--preset", choices=("fast", "default", "paper"), default=None,
                        help="sampling preset (default: the preset file's, else 'default')")
    parser.add_argument("--seed", type=int, default=None, help="random seed (default: the preset file's, else 0)")
    parser.add_argument("--num-samples", type=int, default=None,
                        help="motions to generate (default: the preset file's, else 1)")


def resolve_inputs(args: argparse.Namespace) -> GenerationInputs:
    """Read the files and merge them with the flags; ``ValueError`` naming the flag or field.
    Cheap: run it before loading a model."""
    preset: PresetFile | None = None
    control: ControlSpec | None = None
    if getattr(args, "preset_file", None) is not None:
        preset = load_preset_file(args.preset_file)
        control = preset.control
    elif args.control is not None:
        if not args.control.is_file():
            raise ValueError(f"--control: file {args.control} not found")
        control, preset = load_control_or_preset(args.control)
    length = args.length
    if args.length_seconds is not None:
        if not args.length_seconds > 0:
            raise ValueError(f"--length-seconds: must be positive, got {args.length_seconds}")
        length = int(round(args.length_seconds * FPS))
    if length is None and preset is not None:
        length = preset.length
    if control is not None:
        control.resolve_length(length)
    elif length is not None and not MIN_FRAMES <= length <= MAX_FRAMES:
        raise ValueError(f"length: {length} frames is outside {MIN_FRAMES}..{MAX_FRAMES}")
    text = args.text if args.text is not None else (preset.prompt if preset is not None else None)
    if text is None:
        raise ValueError("--text: required (or give a preset file, whose prompt is used)")

    def pick(name: str):
        value = getattr(args, name)
        if value is not None:
            return value
        return getattr(preset, name) if preset is not None else DEFAULTS[name]

    overrides = preset.overrides_for(pick("preset")) if preset is not None else {}
    return GenerationInputs(text=text, control=control, length=length, seed=pick("seed"), preset=pick("preset"),
                            num_samples=pick("num_samples"), preset_file=preset, overrides=overrides)
