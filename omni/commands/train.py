"""``python -m omni train --data DIR --config small --out DIR``: train or fine-tune CMDM.

Multi-GPU: ``torchrun --nproc_per_node N -m omni train ...`` (DDP; only rank 0 writes).
Long CPU runs go in pieces: ``--time-limit 50`` then the same command with ``--resume``.
"""
from __future__ import annotations

import argparse
from pathlib import Path


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="HumanML3D-layout dataset folder")
    parser.add_argument("--out", required=True, type=Path, help="checkpoint folder (written and resumed)")
    parser.add_argument("--config", default="small", choices=("tiny", "small", "official"),
                        help="model size preset (ignored with --init-from)")
    parser.add_argument("--steps", type=int, default=10_000, help="total optimiser steps")
    parser.add_argument("--batch-size", type=int, default=32, help="per-process batch size")
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--weight-decay", type=float, default=0.0)
    parser.add_argument("--lr-schedule", default="constant", choices=("constant", "cosine"))
    parser.add_argument("--warmup-steps", type=int, default=0)
    parser.add_argument("--grad-clip", type=float, default=0.0, help="max grad norm (0 = off, as official)")
    parser.add_argument("--joint-sampling", default="official", choices=("official", "any", "multi"),
                        help="official: one of the 6 joints; any: any of 22; multi: joint subsets")
    parser.add_argument("--train-guidance", action="store_true",
                        help="spatial guidance on x_t during training (spec §4.3)")
    parser.add_argument("--init-from", type=Path, default=None,
                        help="fine-tune from a checkpoint folder or the official model_humanml3d.pt")
    parser.add_argument("--init-control-from-base", action="store_true",
                        help="copy the base weights into the trainable copy (the paper's init)")
    parser.add_argument("--text-encoder", default="minilm", choices=("minilm", "clip-vit-b32"))
    parser.add_argument("--resume", action="store_true", help="continue exactly from --out")
    parser.add_argument("--device", default="auto", help="auto | cpu | cuda[:N]")
    parser.add_argument("--time-limit", type=float, default=None, help="minutes; stop cleanly and save")
    parser.add_argument("--val-every", type=int, default=500)
    parser.add_argument("--val-batches", type=int, default=8)
    parser.add_argument("--save-every", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bf16", default="auto", choices=("auto", "on", "off"),
                        help="bf16 autocast: auto = CUDA only; on = also on CPU (faster on AMX CPUs)")
    parser.add_argument("--ema-decay", type=float, default=0.0,
                        help="EMA of the weights (e.g. 0.999); the checkpoint then holds the EMA (0 = off)")
    parser.add_argument("--hint-drop-prob", type=float, default=0.0,
                        help="share of training items with no control (text-only requests in distribution)")
    parser.add_argument("--vel-weight", type=float, default=0.0,
                        help="weight of the velocity (frame-difference) loss on the features (0 = off)")
    parser.add_argument("--accel-weight", type=float, default=0.0,
                        help="weight of the acceleration (second-difference) loss on the features (0 = off)")
    parser.add_argument("--accel-max-t", type=int, default=1000,
                        help="the acceleration loss only on items noised to t below this (1000 = all)")
    parser.add_argument("--foot-weight", type=float, default=0.0,
                        help="weight of MDM's foot-contact loss (planted feet's displacement, metres²; 0 = off)")
    parser.add_argument("--balance-kinds", type=float, default=0.0,
                        help="repeat rare kinds of motion: an item whose kind is a share f of the data is seen "
                             "max(1, sqrt(T / f)) times an epoch (T = this; 0 = off)")
    parser.add_argument("--low-noise-share", type=float, default=0.0,
                        help="share of items whose noise level t is drawn from the lower half [0, T/2), "
                             "where retrieval-started sampling runs (0 = uniform over [0, T), official)")
    parser.add_argument("--input-skip", default=None, choices=("on", "off"),
                        help="grow (on) or drop (off) the input skip x0 = net + g(t) * x_t (default: the model's)")
    parser.add_argument("--skip-smoothing", default=None, choices=("on", "off"),
                        help="grow (on) or drop (off) the skip's time-blur gates, which let a low-noise x0 "
                             "drop its input's white noise (needs the input skip; default: the model's)")
    parser.add_argument("--fit-skip-smoothing-only", action="store_true",
                        help="train only the skip's blur gates, everything else frozen (a fast fit of grown gates)")
    parser.add_argument("--freeze-skip-gates", action="store_true",
                        help="keep the input skip's gates (skip gate, blur gates) as they are while the rest trains")
    parser.add_argument("--text-tokens", type=int, default=None,
                        help="per-word text tokens (0 = official pooled layout; default: the model's)")
    parser.add_argument("--keep-every", type=int, default=0,
                        help="also keep a weights-only copy every N steps in <out>_history/ (0 = off)")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm bar")


def run(args: argparse.Namespace) -> int:
    from omni.train import TrainConfig, train

    config = TrainConfig(
        data=args.data, out=args.out, model=args.config, steps=args.steps, batch_size=args.batch_size,
        lr=args.lr, weight_decay=args.weight_decay, lr_schedule=args.lr_schedule,
        warmup_steps=args.warmup_steps, grad_clip=args.grad_clip, joint_sampling=args.joint_sampling,
        train_guidance=args.train_guidance, init_from=args.init_from,
        init_control_from_base=args.init_control_from_base, resume=args.resume, device=args.device,
        time_limit=args.time_limit, val_every=args.val_every, val_batches=args.val_batches,
        save_every=args.save_every, seed=args.seed, text_encoder=args.text_encoder,
        progress=not args.no_progress, bf16=args.bf16, ema_decay=args.ema_decay,
        hint_drop_prob=args.hint_drop_prob, vel_weight=args.vel_weight, accel_weight=args.accel_weight,
        accel_max_t=args.accel_max_t, foot_weight=args.foot_weight,
        text_tokens=args.text_tokens, balance_kinds=args.balance_kinds, low_noise_share=args.low_noise_share,
        input_skip=None if args.input_skip is None else args.input_skip == "on",
        skip_smoothing=None if args.skip_smoothing is None else args.skip_smoothing == "on",
        fit_skip_smoothing_only=args.fit_skip_smoothing_only,
        freeze_skip_gates=args.freeze_skip_gates,
        keep_every=args.keep_every,
    )
    summary = train(config)
    if summary.get("is_main", True):
        print(f"step {summary['step']}: loss {summary['last_loss']:.4f} -> {summary['out']}"
              + (" (stopped at the time limit; rerun with --resume)" if summary["stopped_early"] else ""))
    return 0
