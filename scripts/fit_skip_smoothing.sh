#!/usr/bin/env bash
# The shipped model's last stage (issue 8): grow the input skip's blur gates
# (ModelConfig.skip_smoothing) on the previous default (INIT) and fit only them, everything else
# frozen: 300 steps at lr 4e-4 (the gates learn at SKIP_GATE_LR_SCALE x, 2e-2), seed 3, the
# default's loss terms. ~10 min on one core (no backward pass through the network).
# Measured on the probe A/B (22 labels x 4 user prompts, default preset): probes 0.875 -> 0.886,
# labels within 1.3x the real acceleration 11 -> 13, raises 3.7 -> 2.1x, bow 5.4 -> 3.6x, walks
# unchanged. The same fit run to 600 steps, or with a sigma-0.5 blur, blurred walks and waves too.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/v8}
OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} exec .venv/bin/python -m omni train --data data/omni_mocap --out "$OUT" \
    --steps 300 --batch-size 32 --lr 4e-4 --lr-schedule constant --grad-clip 1.0 --joint-sampling multi \
    --save-every 100 --val-every 100 --seed 3 --ema-decay 0 --hint-drop-prob 0.2 --vel-weight 1.0 \
    --foot-weight 30 --balance-kinds 0.02 --input-skip on --text-tokens 16 \
    --init-from "${INIT:-omni/weights/default}" --skip-smoothing on --fit-skip-smoothing-only --no-progress
