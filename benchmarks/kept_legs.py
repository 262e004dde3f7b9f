"""Text-only prompts with and without their start's legs kept, side by side (not a test).

    .venv/bin/python benchmarks/kept_legs.py --legs still --seeds 2 --out docs/results/still_legs.json
    .venv/bin/python benchmarks/kept_legs.py --legs gait --seeds 2 --out docs/results/gait_legs.json

``--legs still``: the labels whose real clips stand in place (waves, raised arms, bows, byes) with
``still_legs`` on (the default) and off; ``--legs gait``: the gait labels (walks, runs, turns) with
``gait_legs`` on (the default) and off. The quality report's hand-written user prompts
(``omni.eval.prompts``, 4 per label) x ``--seeds``, no control, at the median length of the
label's real test clips. Per label: the prompt probe's pass rate, the whole body's mean joint
acceleration over the real clips' (1 = real), the legs' own (knees, ankles, feet; m/s²), how far
the feet creep (the largest distance of a foot joint from where it starts, m), foot skating (the
official ratio), how often the supporting foot changes sides (a real walk ~2 / s, a glide 0) and
how far the motion is from the bank clip it started from (mean joint distance, m; 0 = a replay),
beside the real clips' where they have one.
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
from omni.motion.representation import features_to_joints  # noqa: E402
from omni.eval.smoothness import feet_travel, second_difference  # noqa: E402
from omni.motion import skeleton as sk  # noqa: E402

LABELS = {"still": ("wave_left", "wave_right", "wave_both", "raise_left", "raise_right", "raise_both", "bow", "bye",
                    "byebye"),
          "gait": ("walk", "run", "dash", "walk_back", "walk_left", "walk_right", "turn_left", "turn_right")}
KEYS = ("probe_pass", "accel_ratio", "legs_accel_m_s2", "feet_creep_m", "skating", "alternations_per_s",
        "from_start_m")
REAL_KEYS = ("legs_accel_m_s2", "feet_creep_m", "skating", "alternations_per_s")
LEGS = [sk.JOINT_INDEX[n] for n in ("left_knee", "right_knee", "left_ankle", "right_ankle", "left_foot",
                                    "right_foot")]


def legs_accel(joints: np.ndarray) -> float:
    """Mean acceleration (m/s²) of the knees, ankles and feet of ``joints (T, 22, 3)``."""
    return float(second_difference(joints)[0, 1:-1][:, LEGS].mean() * sk.FPS ** 2)


def measure(motions: list[np.ndarray]) -> dict[str, float]:
    real = [realism_metrics(j) for j in motions]
    return {"accel_m_s2": float(np.mean([r["accel_m_s2"] for r in real])),
            "legs_accel_m_s2": float(np.mean([legs_accel(j) for j in motions])),
            "feet_creep_m": float(np.mean([feet_travel(j)[0] for j in motions])),
            "skating": float(np.mean([r["skating"] for r in real])),
            "alternations_per_s": float(np.mean([r["contact_alternations_per_s"] for r in real]))}


def from_start(pipe, prompt: str, length: int, seed: int, joints: np.ndarray) -> float:
    """Mean joint distance (m) of a sample from the start it was made from (the same seeded pick)."""
    start, _ = pipe.retrieval_init(prompt, length, 1, seed, length)
    clip = features_to_joints(pipe.feature_norm.denormalize(start[:, :length].cpu()))[0].numpy()
    return float(np.linalg.norm(joints - clip, axis=-1).mean())


def main(argv: list[str] | None = None) -> int:
    from omni.pipeline import OmniControlPipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="omni/weights/default")
    ap.add_argument("--data", type=Path, default=Path("data/omni_mocap"))
    ap.add_argument("--preset", default="default")
    ap.add_argument("--legs", choices=tuple(LABELS), default="still",
                    help="still: standing labels, still_legs on / off; gait: gait labels, gait_legs on / off")
    ap.add_argument("--labels", default=None, help="comma-separated (default: those of --legs)")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    option = f"{args.legs}_legs"
    labels = [s.strip() for s in (args.labels or ",".join(LABELS[args.legs])).split(",") if s.strip()]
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
        for name, keep in (("kept_legs", True), ("network_legs", False)):
            motions, passed, kept, away = [], [], [], []
            for prompt in USER_PROMPTS[lab]:
                for seed in range(args.seeds):
                    res = pipe.generate(prompt, length=length, seed=seed, preset=args.preset, **{option: keep})
                    motions.append(res.joints[0])
                    passed.append(run_probe(lab, res.joints[0]).passed)
                    kept.append(bool((res.settings.get("retrieved") or [{}])[0].get("legs_kept")))
                    away.append(from_start(pipe, prompt, length, seed, res.joints[0]))
            m = measure(motions)
            row[name] = {"probe_pass": float(np.mean(passed)), "samples": len(motions),
                         "legs_kept_share": float(np.mean(kept)), **m, "from_start_m": float(np.mean(away)),
                         "accel_ratio": m["accel_m_s2"] / row["real"]["accel_m_s2"]}
        rows[lab] = row
        k, n, real = row["kept_legs"], row["network_legs"], row["real"]
        print(f"{lab}: " + ", ".join(f"{key} {n[key]:.3f} -> {k[key]:.3f}"
                                     + (f" (real {real[key]:.3f})" if key in real else "") for key in KEYS), flush=True)
    total = {name: {key: float(np.mean([r[name][key] for r in rows.values()])) for key in KEYS}
             for name in ("kept_legs", "network_legs")}
    total["real"] = {key: float(np.mean([r["real"][key] for r in rows.values()])) for key in REAL_KEYS}
    out = {"command": "python benchmarks/kept_legs.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "legs": args.legs, "option": option, "checkpoint": args.checkpoint, "preset": args.preset,
           "seeds": args.seeds,
           "prompts_per_label": len(next(iter(USER_PROMPTS.values()))), "labels": rows, "mean": total,
           "seconds": round(time.perf_counter() - t0, 1)}
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
