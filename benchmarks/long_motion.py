"""Long motions: are the joins seamless, and does each segment still do what its prompt says?

    OMP_NUM_THREADS=1 python benchmarks/long_motion.py --seeds 3 \
        --out docs/results/long_motion.json --md docs/results/long_motion.md

A 30 s timeline of three segments (user-style prompts of ``omni.eval.prompts`` with their
action labels: walk 10 s → wave the right hand 8 s → walk and turn left 12 s, each with one
keyframe of its own) is generated with every continuation scheme of ``--schemes``
(``continuity`` joints × overlap frames × the keyed share of the overlap, the dropped lookahead
and the seam low-pass; see ``omni.long_motion``). Per run: mean joint
acceleration and foot skating within ±10 frames of each join vs everywhere else (target: ≤ 1.3×),
the overlap error (how far a window's overlap frames land from the motion so far), keyframe
errors, the realism measures of the whole motion, and the prompt probe of every segment. The
same prompts generated alone (one 9.8 s clip each, same seeds) give the probes' baseline, so a
drop in the pass rate is the timeline's doing and not the model's.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from omni.eval.prompts import USER_PROMPTS  # noqa: E402

SEGMENTS = [("walk", 10.0, {"joints": {"pelvis": [{"time": 9.0, "x": 0.2, "z": 5.0}]}}),
            ("wave_right", 8.0, {"joints": {"right_wrist": [{"time": 4.0, "y": 1.6}]}}),
            ("turn_left", 12.0, {"joints": {"pelvis": [{"time": 11.0, "x": -2.0, "z": 8.0}]}})]
SCHEMES = {  # name: (continuity joints, overlap frames, generate_long() options / generate() overrides)
    "all_40": ("all", 40, {}),                                        # the default
    "all_40_no_seam_smoothing": ("all", 40, {"seam_sigma": 0.0}),
    "all_40_no_lookahead": ("all", 40, {"lookahead": 0}),
    "all_40_half_keyed": ("all", 40, {"keyed_share": 0.5}),
    "all_20": ("all", 20, {}), "all_60": ("all", 60, {}),
    "controllable_40": ("controllable", 40, {}), "pelvis_40": ("pelvis", 40, {}),
    # the rigid-skeleton polish off: keyframes vs bones (see the summary's keyframe errors)
    "all_40_no_polish": ("all", 40, {"guidance_polish_iters": 0}),
}


def timeline(prompt_index: int = 0) -> dict:
    return {"segments": [{"prompt": USER_PROMPTS[label][prompt_index], "seconds": secs, "probe": label,
                          "control": control} for label, secs, control in SEGMENTS]}


def _mean(xs):
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--schemes", default=",".join(SCHEMES))
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "long_motion.json")
    ap.add_argument("--md", type=Path, default=ROOT / "docs" / "results" / "long_motion.md")
    args = ap.parse_args()

    import torch

    from omni.eval.probes import run_probe
    from omni.eval.realism import realism_metrics
    from omni.long_motion import generate_long
    from omni.pipeline import OmniControlPipeline

    torch.set_num_threads(1)
    pipe = OmniControlPipeline.from_pretrained(args.checkpoint)
    schemes = [s for s in args.schemes.split(",") if s]
    runs: dict[str, list[dict]] = {}
    for name in schemes:
        continuity, overlap, overrides = SCHEMES[name]
        runs[name] = []
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            res = generate_long(pipe, timeline(seed % 4), seed=seed, preset=args.preset, continuity=continuity,
                                overlap=overlap, **overrides)
            s = res.seams
            kf = [e["error_m"] for e in res.keyframe_errors[0]]
            runs[name].append({
                "seed": seed, "seconds": round(time.perf_counter() - t0, 2), "windows": len(res.windows),
                "accel_seam_m_s2": s["accel_seam_m_s2"], "accel_inside_m_s2": s["accel_inside_m_s2"],
                "accel_ratio": s["accel_ratio"], "skating_seam": s["skating_seam"],
                "skating_inside": s["skating_inside"], "skating_ratio": s["skating_ratio"],
                "within_target": bool(s["accel_within_target"] and s["skating_within_target"]),
                "overlap_error_m": _mean([w["overlap_error_m"] for w in res.settings["windows"]]),
                "max_keyframe_error_m": max(kf), "bone_length_cv": res.metrics[0]["bone_length_cv"],
                "realism": realism_metrics(res.joints[0]),
                "probes": {p["label"]: p["passed"] for p in res.probes}})
            print(name, seed, {k: runs[name][-1][k] for k in ("accel_ratio", "skating_ratio", "max_keyframe_error_m",
                                                              "seconds")}, runs[name][-1]["probes"], flush=True)
    baseline: dict[str, list[bool]] = {}
    for label, _, _ in SEGMENTS:
        baseline[label] = []
        for seed in range(args.seeds):
            res = pipe.generate(USER_PROMPTS[label][seed % 4], length=196, seed=seed, preset=args.preset)
            baseline[label].append(bool(run_probe(label, res.joints[0]).passed))
    summary = {}
    for name, rows in runs.items():
        summary[name] = {
            "continuity": SCHEMES[name][0], "overlap_frames": SCHEMES[name][1], "overrides": SCHEMES[name][2],
            **{k: _mean([r[k] for r in rows]) for k in ("accel_ratio", "skating_ratio", "accel_seam_m_s2",
                                                         "accel_inside_m_s2", "skating_seam", "skating_inside",
                                                         "overlap_error_m", "max_keyframe_error_m", "bone_length_cv",
                                                         "seconds")},
            "worst_accel_ratio": max(r["accel_ratio"] for r in rows),
            "worst_skating_ratio": max(r["skating_ratio"] for r in rows),
            "runs_within_target": sum(r["within_target"] for r in rows), "runs": len(rows),
            "probe_pass": {label: _mean([float(r["probes"][label]) for r in rows]) for label, _, _ in SEGMENTS},
            "realism": {k: _mean([r["realism"][k] for r in rows]) for k in rows[0]["realism"]}}
    out = {"command": "OMP_NUM_THREADS=1 python benchmarks/long_motion.py " + " ".join(sys.argv[1:]),
           "checkpoint": str(args.checkpoint or "omni/weights/default"), "preset": args.preset, "seeds": args.seeds,
           "timeline": timeline(0), "target_ratio": 1.3, "summary": summary,
           "probe_baseline_single_clip": {k: _mean([float(v) for v in vs]) for k, vs in baseline.items()},
           "runs": runs}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    args.md.write_text(markdown(out))
    print(f"wrote {args.out} and {args.md}")
    return 0


def markdown(out: dict) -> str:
    f = lambda v, d=2: "–" if v is None else f"{v:.{d}f}"  # noqa: E731
    lines = [f"# Long motions: seams and prompts ({out['seeds']} seeds, preset `{out['preset']}`)", "",
             f"`{out['command']}`", "",
             "30 s timeline: walk 10 s → wave right hand 8 s → walk and turn left 12 s (one keyframe per segment). "
             "Ratios: mean over ±10 frames of every join ÷ mean everywhere else (target ≤ 1.3).", "",
             "| scheme | accel ratio (worst) | skating ratio (worst) | runs within target | overlap error cm | "
             "max keyframe error cm | bone CV % | probes walk / wave / turn | s per 30 s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, s in out["summary"].items():
        p = s["probe_pass"]
        lines.append(f"| {name} | {f(s['accel_ratio'])} ({f(s['worst_accel_ratio'])}) | {f(s['skating_ratio'])} "
                     f"({f(s['worst_skating_ratio'])}) | {s['runs_within_target']}/{s['runs']} | "
                     f"{f(s['overlap_error_m'] * 100 if s['overlap_error_m'] is not None else None, 1)} | "
                     f"{f(s['max_keyframe_error_m'] * 100, 1)} | {f(s['bone_length_cv'] * 100, 2)} | "
                     f"{' / '.join(f(p[k]) for k in ('walk', 'wave_right', 'turn_left'))} | {f(s['seconds'], 1)} |")
    b = out["probe_baseline_single_clip"]
    lines += ["", f"Probe pass rate of the same prompts generated alone (9.8 s clips): walk {f(b['walk'])}, "
              f"wave right {f(b['wave_right'])}, turn left {f(b['turn_left'])}.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
