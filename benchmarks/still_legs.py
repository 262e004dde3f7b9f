"""Standing prompts with and without their start's still legs, side by side (not a test).

    .venv/bin/python benchmarks/still_legs.py --checkpoint omni/weights/default --seeds 2 \
        --out docs/results/still_legs.json

The labels whose real clips stand in place (waves, raised arms, bows, byes), the quality report's
hand-written user prompts (``omni.eval.prompts``, 4 per label) x ``--seeds``, no control, at the
median length of the label's real test clips, with ``still_legs`` on (the default) and off. Per
label: the prompt probe's pass rate, the whole body's mean joint acceleration over the real clips'
(1 = real), the legs' own (knees, ankles, feet; m/s²) and how far the feet creep (the largest
distance of a foot joint from where it starts, m) beside the real clips'.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from omni.eval.probes import run_probe  # noqa: E402
from omni.eval.prompts import USER_PROMPTS  # noqa: E402
from omni.eval.quality import load_clips, load_joints, reference_clips  # noqa: E402
from omni.eval.realism import realism_metrics  # noqa: E402
from omni.eval.smoothness import feet_travel, second_difference  # noqa: E402
from omni.motion import skeleton as sk  # noqa: E402

LABELS = ("wave_left", "wave_right", "wave_both", "raise_left", "raise_right", "raise_both", "bow", "bye", "byebye")
LEGS = [sk.JOINT_INDEX[n] for n in ("left_knee", "right_knee", "left_ankle", "right_ankle", "left_foot",
                                    "right_foot")]


def legs_accel(joints: np.ndarray) -> float:
    """Mean acceleration (m/s²) of the knees, ankles and feet of ``joints (T, 22, 3)``."""
    return float(second_difference(joints)[0, 1:-1][:, LEGS].mean() * sk.FPS ** 2)


def measure(motions: list[np.ndarray]) -> dict[str, float]:
    return {"accel_m_s2": float(np.mean([realism_metrics(j)["accel_m_s2"] for j in motions])),
            "legs_accel_m_s2": float(np.mean([legs_accel(j) for j in motions])),
            "feet_creep_m": float(np.mean([feet_travel(j)[0] for j in motions]))}


def main(argv: list[str] | None = None) -> int:
    from omni.pipeline import OmniControlPipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="omni/weights/default")
    ap.add_argument("--data", type=Path, default=Path("data/omni_mocap"))
    ap.add_argument("--preset", default="default")
    ap.add_argument("--labels", default=",".join(LABELS))
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    labels = [s.strip() for s in args.labels.split(",") if s.strip()]
    unknown = [lab for lab in labels if lab not in USER_PROMPTS]
    if unknown:
        raise SystemExit(f"--labels: no user prompts for {unknown[0]!r}; expected some of {', '.join(USER_PROMPTS)}")
    if args.seeds < 1:
        raise SystemExit("--seeds: must be at least 1")
    pipe = OmniControlPipeline.from_pretrained(args.checkpoint)
    refs = reference_clips(load_clips(args.data), labels)
    rows, t0 = {}, time.perf_counter()
    for lab in labels:
        if lab not in refs:
            raise SystemExit(f"--labels: {args.data} has no clips of {lab!r}")
        split, clips = refs[lab]
        real = [load_joints(args.data, c.clip_id) for c in clips]
        length = int(np.clip(np.median([len(j) for j in real]), sk.MIN_FRAMES, sk.MAX_FRAMES))
        row: dict = {"real": {**measure(real), "split": split, "clips": len(real)}, "length": length}
        for name, still in (("still_legs", True), ("network_legs", False)):
            motions, passed, kept = [], [], []
            for prompt in USER_PROMPTS[lab]:
                for seed in range(args.seeds):
                    res = pipe.generate(prompt, length=length, seed=seed, preset=args.preset, still_legs=still)
                    motions.append(res.joints[0])
                    passed.append(run_probe(lab, res.joints[0]).passed)
                    kept.append(bool((res.settings.get("retrieved") or [{}])[0].get("legs_kept")))
            m = measure(motions)
            row[name] = {"probe_pass": float(np.mean(passed)), "samples": len(motions),
                         "legs_kept_share": float(np.mean(kept)), **m,
                         "accel_ratio": m["accel_m_s2"] / row["real"]["accel_m_s2"]}
        rows[lab] = row
        s, n = row["still_legs"], row["network_legs"]
        print(f"{lab}: probes {n['probe_pass']:.2f} -> {s['probe_pass']:.2f}, accel ratio {n['accel_ratio']:.2f} -> "
              f"{s['accel_ratio']:.2f}, legs {n['legs_accel_m_s2']:.2f} -> {s['legs_accel_m_s2']:.2f} m/s² (real "
              f"{row['real']['legs_accel_m_s2']:.2f}), feet creep {n['feet_creep_m']:.3f} -> {s['feet_creep_m']:.3f} m "
              f"(real {row['real']['feet_creep_m']:.3f})", flush=True)
    total = {name: {k: float(np.mean([r[name][k] for r in rows.values()]))
                    for k in ("probe_pass", "accel_ratio", "legs_accel_m_s2", "feet_creep_m")}
             for name in ("still_legs", "network_legs")}
    total["real"] = {k: float(np.mean([r["real"][k] for r in rows.values()]))
                     for k in ("legs_accel_m_s2", "feet_creep_m")}
    out = {"checkpoint": args.checkpoint, "preset": args.preset, "seeds": args.seeds,
           "prompts_per_label": len(next(iter(USER_PROMPTS.values()))), "labels": rows, "mean": total,
           "seconds": round(time.perf_counter() - t0, 1)}
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
