"""What the generating CLI commands share: the model they load (``--checkpoint`` /
``--random-init`` / ``--device``) and the tqdm bar over the denoising steps."""
from __future__ import annotations

import argparse
from contextlib import contextmanager
from typing import Any, Callable, Iterator

__all__ = ["check_model_flags", "load_pipeline", "denoising_progress"]


def check_model_flags(args: argparse.Namespace) -> None:
    """Cheap: run it before reading other inputs, so a flag clash is the first error."""
    if args.checkpoint is not None and args.random_init is not None:
        raise ValueError("--checkpoint and --random-init: give one of them")


def load_pipeline(args: argparse.Namespace) -> Any:
    """An untrained model of ``--random-init``'s size, else ``--checkpoint`` (default: the shipped model)."""
    from omni.pipeline import OmniControlPipeline

    check_model_flags(args)
    if args.random_init:
        return OmniControlPipeline.random_init(args.random_init, device=args.device)
    return OmniControlPipeline.from_pretrained(args.checkpoint, device=args.device)


@contextmanager
def denoising_progress(desc: str = "denoising") -> Iterator[Callable[[int, int, Any], None]]:
    """A ``progress(step, total, preview)`` callback for ``generate`` drawing a tqdm bar, closed on exit."""
    from tqdm import tqdm

    bar = tqdm(desc=desc, unit="step")

    def progress(step: int, total: int, _preview: Any) -> None:
        bar.total = total
        bar.update(step - bar.n)

    try:
        yield progress
    finally:
        bar.close()
