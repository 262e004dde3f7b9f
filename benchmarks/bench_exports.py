"""Cost of the studio's per-variation exports for a 6 s take (not a test):

    .venv/bin/python benchmarks/bench_exports.py [--mocap ../shared/mocap] [--repeats 3]

A real Bandai take (20 fps, its first 120 frames, three wrist keyframes as control targets) goes
through what ``ui.runner.export_result`` writes per variation: the GLB rig, the BVH, and the MP4 +
GIF of ``omni.export.video`` (frames rendered once, then each encoder). Median of ``--repeats``
runs after one warm-up; torch is not involved and the encoders run as shipped (ffmpeg's libx264
picks its own threads). Writes ``benchmarks/results/exports.json`` with the machine's load average,
since a busy machine (a training run) slows every number.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from omni.export import write_glb  # noqa: E402
from omni.export.video import _encode_gif, _encode_mp4, render_frames  # noqa: E402
from omni.io.bvh import load_bvh_joints, write_bvh  # noqa: E402
from omni.motion.skeleton import JOINT_INDEX  # noqa: E402

FRAMES = 120


def take(mocap: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """joints (120, 22, 3) of the first Bandai take long enough, plus wrist targets / mask (120, 22, 3)."""
    for path in sorted((mocap / "bandai/dataset-2/data").glob("*.bvh.gz")):
        joints = load_bvh_joints(path)
        if len(joints) >= FRAMES:
            break
    else:
        raise SystemExit(f"no Bandai take of {FRAMES} frames under {mocap}")
    joints = joints[:FRAMES].astype(np.float32)
    target, mask = np.zeros_like(joints), np.zeros(joints.shape, bool)
    for f in (30, 60, 90):
        j = JOINT_INDEX["right_wrist"]
        target[f, j], mask[f, j] = joints[f, j], True
    return joints, target, mask


def timed(fn, repeats: int) -> float:
    fn()                                    # warm-up: imports, font, first ffmpeg start
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return round(statistics.median(runs), 3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", type=Path, default=ROOT.parent / "shared" / "mocap")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/exports.json")
    args = ap.parse_args()
    joints, target, mask = take(args.mocap)
    frames = list(render_frames(joints, target, mask))
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        result = {
            "frames": FRAMES, "fps": 20, "video_size": [768, 432],
            "glb_rig_s": timed(lambda: write_glb(out / "m.glb", joints, target, mask), args.repeats),
            "bvh_s": timed(lambda: write_bvh(out / "m.bvh", joints), args.repeats),
            "render_frames_s": timed(lambda: list(render_frames(joints, target, mask)), args.repeats),
            "mp4_encode_s": timed(lambda: _encode_mp4(out / "m.mp4", frames, 20), args.repeats),
            "gif_encode_s": timed(lambda: _encode_gif(out / "m.gif", frames, 20), args.repeats),
        }
        result["mp4_bytes"] = (out / "m.mp4").stat().st_size
        result["gif_bytes"] = (out / "m.gif").stat().st_size
    result["video_total_s"] = round(result["render_frames_s"] + result["mp4_encode_s"] + result["gif_encode_s"], 3)
    result.update(load_average=[round(v, 2) for v in os.getloadavg()],
                  machine=f"{platform.machine()}, {os.cpu_count()} CPUs")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
