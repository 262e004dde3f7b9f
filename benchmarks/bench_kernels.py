"""Speed of two hot kernels (not a test; the timed asserts that used to live in tests/ are here):

    .venv/bin/python benchmarks/bench_kernels.py [--mocap ../shared/mocap] [--threads 1]

* ``features_to_joints`` on a 32 x 196-frame batch of 263-d features (it runs once per guidance
  iteration, so every sampling timing rests on it): mean of 5 calls after one warm-up;
* BVH parse + forward kinematics of the first 40 Bandai dataset-2 takes (the dataset builder
  reads 1,614 of them).

Writes ``benchmarks/results/kernels.json`` (seconds, the machine's load average and threads).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from omni.io import read_bvh  # noqa: E402
from omni.motion.representation import features_to_joints  # noqa: E402


def time_features_to_joints(repeats: int = 5) -> float:
    f = torch.randn(32, 196, 263, generator=torch.Generator().manual_seed(0)) * 0.01
    features_to_joints(f)
    t0 = time.perf_counter()
    for _ in range(repeats):
        features_to_joints(f)
    return (time.perf_counter() - t0) / repeats


def time_bvh_parse(mocap: Path, count: int = 40) -> tuple[float, int]:
    files = sorted((mocap / "bandai/dataset-2/data").glob("*.bvh.gz"))[:count]
    if not files:
        raise SystemExit(f"no Bandai takes under {mocap}")
    t0 = time.perf_counter()
    for f in files:
        read_bvh(f).forward_kinematics()
    return time.perf_counter() - t0, len(files)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", type=Path, default=ROOT.parent / "shared" / "mocap")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/kernels.json")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    f2j = time_features_to_joints()
    parse_s, files = time_bvh_parse(args.mocap)
    result = {"features_to_joints_32x196_s": round(f2j, 5), "bvh_parse_fk_s": round(parse_s, 3),
              "bvh_files": files, "threads": args.threads, "load_average": [round(v, 2) for v in os.getloadavg()],
              "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}"}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
