#!/usr/bin/env bash
# The default model's training run (issue 8): fine-tune the previous default (INIT, default the
# shipped model) with word tokens, EMA, text-only items, the velocity loss, MDM's foot-contact
# loss, kind balancing (rare kinds of motion repeated) and the input skip (x0 = net + g(t) x_t);
# resumable (rerun this script to continue). History: runs/v2 (steps 0-6,200 from the step-3,759
# model: tokens, EMA, text-only items, velocity; foot loss from 4,400; kind balancing from 5,900),
# then runs/v3 = INIT=runs/v2 with the input skip grown (--input-skip on), then runs/v4 = the
# shipped model annealed: LR=6e-5 LR_SCHEDULE=cosine STEPS=1800 (the learning rate decays to 0),
# then runs/v5 = a second cosine cycle on rare kinds at low noise: LR=6e-5 LR_SCHEDULE=cosine
# STEPS=1800 BALANCE_KINDS=0.08 LOW_NOISE_SHARE=0.5 (not shipped: x0 MSE at t <= 500 down 5-7 %,
# the same probes, slow actions' acceleration up ~10 %), and runs/v5acc / runs/v5acclow = v5 with
# ACCEL_WEIGHT=2 (and ACCEL_MAX_T=200), stopped at 560 / 400 steps: the noise floor down ~20 %,
# walks damped (docs/RESULTS.md). The shipped model is runs/v4 plus a last stage,
# scripts/fit_skip_smoothing.sh (runs/v8: the input skip's blur gates grown and fitted alone,
# 300 steps). BALANCE_KINDS / LOW_NOISE_SHARE / ACCEL_* default to the shipped
# model's recipe (0.02 / 0 / off). FREEZE_SKIP_GATES=1: the input skip's gates stay as fitted
# (a joint fine-tune of the shipped model otherwise moves them at 50x the rate and damps it).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/v3}
ARGS=(--data data/omni_mocap --out "$OUT" --steps "${STEPS:-200000}" --batch-size 32 --lr "${LR:-2e-4}"
      --lr-schedule "${LR_SCHEDULE:-constant}" --warmup-steps 100
      --grad-clip 1.0 --joint-sampling multi --save-every 100 --val-every 400 --keep-every 400 --seed 1
      --bf16 auto --ema-decay 0.999 --hint-drop-prob 0.2 --vel-weight 1.0 --accel-weight "${ACCEL_WEIGHT:-0}" --accel-max-t "${ACCEL_MAX_T:-1000}" --foot-weight 30 --balance-kinds "${BALANCE_KINDS:-0.02}" --low-noise-share "${LOW_NOISE_SHARE:-0}" --input-skip on --text-tokens 16
      --init-from "${INIT:-omni/weights/default}" --time-limit "${TIME_LIMIT:-120}")
[ -n "${FREEZE_SKIP_GATES:-}" ] && ARGS+=(--freeze-skip-gates)
[ -f "$OUT/training.json" ] && ARGS+=(--resume)
# bf16 auto: on CUDA only. On CPU it pays only where the CPU has bf16 units (AMX: ~1.5x faster
# steps); on an AVX2-only CPU (AMD EPYC) autocast made a step 15x slower (63 s vs 4.2 s, measured).
# One intra-op thread: on 2 shared cores two threads spin-wait on each other (measured ~4x slower).
OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} exec .venv/bin/python -m omni train "${ARGS[@]}" --no-progress
