"""How different the studio's variations of one prompt are (no control).

    python benchmarks/variations.py --checkpoint omni/weights/default --out docs/results/variations.json

For every hand-written user prompt of every label (omni/eval/prompts.py), ``--variations``
samples of one request (``num_samples``, seed ``--seed``: variation i is the run of seed + i),
and per prompt: how many retrieval starts the prompt has (``RetrievalBank.starts``), how many
different ones its variations started from, the mean pairwise distance between the variations
(per joint, from the first frame's pelvis on the floor), the share of variation pairs closer than
``--same-m`` (to a viewer, one motion twice), and the share of variations passing the label's
probe, how far the variations are from the real clip windows they started from (per joint: 0
would be a replay) and their mean joint acceleration over those windows' (1: they move as
the real clips they came from). Labels and the whole run are
summarised the same way.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _local(j: np.ndarray) -> np.ndarray:
    """Joints ``(T, 22, 3)`` relative to the first frame's pelvis on the floor plane (as
    benchmarks/retrieval.py: the benchmarks are scripts, not a package to import from)."""
    return j - j[:1, :1] * np.array([1.0, 0.0, 1.0])


def prompt_row(pipe, label: str, prompt: str, args: argparse.Namespace) -> dict:
    """One prompt's variations: starts, distinct starts, diversity, near-copies, probes, distance
    from their starts."""
    from omni.eval.probes import run_probe
    from omni.eval.smoothness import mean_acceleration
    from omni.motion.representation import features_to_joints
    from omni.pipeline import RETRIEVAL_MARGIN

    length = int(round(args.seconds * 20))
    res = pipe.generate(prompt, length=length, seed=args.seed, num_samples=args.variations, preset=args.preset)
    joints = res.joints.astype(np.float64)
    pairs = [(a, b) for a in range(len(joints)) for b in range(a + 1, len(joints))]
    dist = [float(np.linalg.norm(_local(joints[a]) - _local(joints[b]), axis=-1).mean()) for a, b in pairs]
    used = {(r["clip"], r["mirrored"]) for r in res.settings["retrieved"]}
    init, _ = pipe.retrieval_init(prompt, length, args.variations, args.seed, length)   # the start windows
    start = features_to_joints(pipe.feature_norm.denormalize(init.numpy()))
    bank = pipe.retrieval_bank
    starts = bank.starts(pipe.text_encoder.encode([prompt])[0], length, margin=RETRIEVAL_MARGIN, prompt=prompt)
    return {"label": label, "prompt": prompt, "starts": len(starts), "distinct_starts": len(used),
            "diversity_m": float(np.mean(dist)), "near_copies": float(np.mean([d < args.same_m for d in dist])),
            "probe_pass": float(np.mean([run_probe(label, j).passed for j in joints])),
            "from_start_m": float(np.linalg.norm(joints - start, axis=-1).mean()),
            "accel_vs_start": float(mean_acceleration(joints).mean() / mean_acceleration(start).mean())}


def _summary(rows: list[dict]) -> dict:
    return {"prompts": len(rows),
            "distinct_starts": float(np.mean([r["distinct_starts"] for r in rows])),
            "one_start_share": float(np.mean([r["distinct_starts"] == 1 for r in rows])),
            "diversity_m": float(np.mean([r["diversity_m"] for r in rows])),
            "near_copies": float(np.mean([r["near_copies"] for r in rows])),
            "probe_pass": float(np.mean([r["probe_pass"] for r in rows])),
            "from_start_m": float(np.mean([r["from_start_m"] for r in rows])),
            "accel_vs_start": float(np.mean([r["accel_vs_start"] for r in rows]))}


def run(args: argparse.Namespace) -> dict:
    from omni.eval.prompts import USER_PROMPTS
    from omni.pipeline import OmniControlPipeline

    pipe = OmniControlPipeline.from_pretrained(args.checkpoint)
    if pipe.retrieval_bank is None:
        raise SystemExit(f"{args.checkpoint} has no retrieval bank (python -m omni build-bank)")
    labels = args.labels.split(",") if args.labels else list(USER_PROMPTS)
    rows, t0 = [], time.perf_counter()
    for lab in labels:
        for prompt in USER_PROMPTS[lab]:
            rows.append(prompt_row(pipe, lab, prompt, args))
            r = rows[-1]
            print(f"{lab:12s} {prompt[:44]:44s} starts {r['starts']} used {r['distinct_starts']}  "
                  f"diversity {r['diversity_m']:.3f} m  near copies {r['near_copies']:.2f}  "
                  f"probes {r['probe_pass']:.2f}  from start {r['from_start_m']:.3f} m  accel / start's "
                  f"{r['accel_vs_start']:.2f}", flush=True)
    return {"checkpoint": args.checkpoint, "preset": args.preset, "seconds": args.seconds, "seed": args.seed,
            "variations": args.variations, "same_m": args.same_m, "rows": rows,
            "labels": {lab: _summary([r for r in rows if r["label"] == lab]) for lab in labels},
            "summary": _summary(rows), "s_total": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="omni/weights/default")
    ap.add_argument("--labels", default="", help="comma-separated labels (default: every label)")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--variations", type=int, default=4, help="samples of one request")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--same-m", type=float, default=0.01, help="variation pairs closer than this are near copies")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if args.variations < 2:
        raise SystemExit("--variations: at least 2 to compare")
    report = {"command": "python benchmarks/variations.py " + " ".join(sys.argv[1:]), **run(args)}
    s = report["summary"]
    print(f"all: distinct starts {s['distinct_starts']:.2f} of {args.variations}, one start {s['one_start_share']:.2f}, "
          f"diversity {s['diversity_m']:.3f} m, near copies {s['near_copies']:.2f}, probes {s['probe_pass']:.2f}, "
          f"from start {s['from_start_m']:.3f} m, accel / start's {s['accel_vs_start']:.2f}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
