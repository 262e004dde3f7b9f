#!/usr/bin/env bash
# The default model's training run (issue 8): fine-tune the previous default with word tokens,
# EMA, text-only items, the velocity loss and (from step 4,400) MDM's foot-contact loss; resumable
# (rerun this script to continue).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/v2}
ARGS=(--data data/omni_mocap --out "$OUT" --steps 200000 --batch-size 32 --lr 2e-4 --warmup-steps 100
      --grad-clip 1.0 --joint-sampling multi --save-every 100 --val-every 400 --keep-every 400 --seed 1
      --bf16 on --ema-decay 0.999 --hint-drop-prob 0.2 --vel-weight 1.0 --foot-weight 30 --text-tokens 16
      --init-from omni/weights/default --time-limit "${TIME_LIMIT:-120}")
[ -f "$OUT/training.json" ] && ARGS+=(--resume)
# One intra-op thread: on 2 shared cores two threads spin-wait on each other (measured ~4x slower).
OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} exec .venv/bin/python -m omni train "${ARGS[@]}" --no-progress
