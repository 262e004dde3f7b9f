"""Per-joint statistics of real motion that the teleport metrics compare against.

    python scripts/calibrate_real_motion.py --data data/omni_mocap --out omni/eval/real_motion_stats.json

Over every train clip (20 fps, metres): the 95th percentile of each joint's second difference
|p[t-1] - 2 p[t] + p[t+1]| and of its per-frame travel |p[t+1] - p[t]|. These are the numbers
issue 9's spike targets are defined on ("<= 1.5x the joint's p95 in real clips, at least 3 cm").
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from omni.motion import skeleton as sk


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/omni_mocap"))
    ap.add_argument("--out", type=Path, default=Path("omni/eval/real_motion_stats.json"))
    args = ap.parse_args()
    ids = [line.strip() for line in (args.data / "train.txt").read_text().splitlines() if line.strip()]
    second, travel = [], []
    for mid in ids:
        j = np.load(args.data / "new_joints" / f"{mid}.npy").astype(np.float64)
        if len(j) < 3:
            continue
        second.append(np.linalg.norm(j[:-2] - 2 * j[1:-1] + j[2:], axis=-1))
        travel.append(np.linalg.norm(j[1:] - j[:-1], axis=-1))
    second, travel = np.concatenate(second), np.concatenate(travel)
    out = {
        "source": f"{args.data} train split, {len(ids)} clips, {len(travel)} frame pairs",
        "fps": sk.FPS,
        "joints": list(sk.JOINT_NAMES),
        "second_difference_p95_m": np.round(np.percentile(second, 95, axis=0), 5).tolist(),
        "travel_p95_m": np.round(np.percentile(travel, 95, axis=0), 5).tolist(),
        "mean_acceleration_m_s2": round(float(second.mean() * sk.FPS ** 2), 4),
    }
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: v for k, v in out.items() if k != "joints"}))


if __name__ == "__main__":
    main()
