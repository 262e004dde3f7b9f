"""``python -m omni convert-official --pt model_humanml3d.pt --stats DIR --out DIR``.

Turns the released OmniControl HumanML3D checkpoint into our checkpoint folder (weights as
safetensors, config.json with text encoder ``clip-vit-b32``, normalisation statistics).
"""
from __future__ import annotations

import argparse
from pathlib import Path


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--pt", required=True, type=Path, help="released model_humanml3d.pt")
    parser.add_argument("--stats", required=True, type=Path,
                        help="folder with HumanML3D Mean.npy / Std.npy (and Mean_raw/Std_raw unless --hint-stats)")
    parser.add_argument("--hint-stats", type=Path, default=None,
                        help="folder with Mean_raw.npy / Std_raw.npy (OmniControl humanml_spatial_norm)")
    parser.add_argument("--out", required=True, type=Path, help="output checkpoint folder")


def run(args: argparse.Namespace) -> int:
    from omni.checkpoint import convert_official

    out = convert_official(args.pt, args.out, args.stats, hint_stats_dir=args.hint_stats)
    print(f"wrote {out} (text encoder clip-vit-b32; set OMNI_CLIP_PATH to a local CLIP ViT-B/32 folder to use it)")
    return 0
