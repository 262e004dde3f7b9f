"""Import every BVH take in ../shared/mocap through ``load_bvh_joints`` and report failures.

    .venv/bin/python benchmarks/import_all_bvh.py [--mocap ../shared/mocap] [--limit N]

Prints per-dataset counts, failures (file: error), the time taken, and plausibility ranges of
the retargeted takes (femur length, standing head height, floor, largest per-frame jump).
Exit status 1 if any file fails to import.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from omni.io import load_bvh_joints  # noqa: E402
from omni.motion.skeleton import JOINT_INDEX  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", default=str(Path(__file__).resolve().parents[2] / "shared" / "mocap"))
    ap.add_argument("--limit", type=int, default=0, help="at most N files per dataset (0: all)")
    args = ap.parse_args(argv)
    root = Path(args.mocap)
    groups = {
        "bandai/dataset-1": sorted((root / "bandai" / "dataset-1" / "data").glob("*.bvh.gz")),
        "bandai/dataset-2": sorted((root / "bandai" / "dataset-2" / "data").glob("*.bvh.gz")),
        "cmu": sorted((root / "cmu" / "bvh").glob("*.bvh.gz")),
    }
    failures: list[str] = []
    stats: dict[str, list[float]] = {"femur": [], "head0": [], "jump": [], "frames": []}
    worst_jump = (0.0, "")
    start = time.perf_counter()
    for name, files in groups.items():
        files = files[: args.limit] if args.limit else files
        ok = 0
        for f in tqdm(files, desc=name, unit="file"):
            try:
                j = load_bvh_joints(f)
            except ValueError as exc:
                failures.append(f"{f}: {exc}")
                continue
            ok += 1
            femur = np.linalg.norm(j[:, JOINT_INDEX["left_hip"]] - j[:, JOINT_INDEX["left_knee"]], axis=-1)
            jump = float(np.linalg.norm(np.diff(j, axis=0), axis=-1).max()) if len(j) > 1 else 0.0
            stats["femur"].append(float(femur.mean()))
            stats["head0"].append(float(j[0, JOINT_INDEX["head"], 1]))
            stats["jump"].append(jump)
            stats["frames"].append(len(j))
            worst_jump = max(worst_jump, (jump, f.name))
        print(f"{name}: {ok}/{len(files)} imported")
    elapsed = time.perf_counter() - start
    total = sum(len(v[: args.limit] if args.limit else v) for v in groups.values())
    print(f"total: {total - len(failures)}/{total} imported, {len(failures)} failures, {elapsed:.1f} s")
    for key, values in stats.items():
        if values:
            v = np.array(values)
            print(f"  {key}: min {v.min():.3f}  median {np.median(v):.3f}  max {v.max():.3f}")
    print(f"  hours at 20 fps: {sum(stats['frames']) / 20 / 3600:.2f}; largest jump {worst_jump[0]:.3f} m in {worst_jump[1]}")
    for line in failures:
        print("FAILED", line)
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
