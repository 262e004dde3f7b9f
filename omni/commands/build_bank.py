"""``python -m omni build-bank --data DIR --checkpoint DIR``: the retrieval bank beside a model.

Writes ``retrieval_bank.safetensors`` + ``retrieval_bank.json`` into the checkpoint folder (the
split's real clips as joints, their captions and caption embeddings in the model's text space);
``OmniControlPipeline.from_pretrained`` then loads it and ``init="retrieval"`` works.
"""
from __future__ import annotations

import argparse
from pathlib import Path


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="dataset folder from `python -m omni.data build`")
    parser.add_argument("--checkpoint", required=True, type=Path, help="checkpoint folder to write the bank into")
    parser.add_argument("--split", default="train", choices=("train", "val", "test", "all"))


def run(args: argparse.Namespace) -> int:
    from omni.checkpoint import load_checkpoint
    from omni.retrieval import BANK_META, BANK_WEIGHTS, RetrievalBank
    from omni.text import shared_text_encoder

    ck = load_checkpoint(args.checkpoint)
    bank = RetrievalBank.build(args.data, shared_text_encoder(ck.text_encoder_name), ck.feature_norm, split=args.split)
    bank.save(args.checkpoint)
    size = sum((args.checkpoint / f).stat().st_size for f in (BANK_WEIGHTS, BANK_META)) / 2 ** 20
    print(f"{len(bank)} clips, {len(bank.captions)} captions, {len(bank.pelvis)} frames -> "
          f"{args.checkpoint} ({size:.1f} MB)")
    return 0
