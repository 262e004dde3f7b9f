"""Region and scene constraints: what they prevent, what they cost.

    OMP_NUM_THREADS=1 python benchmarks/scene_constraints.py --seeds 3 \
        --out docs/results/scene_constraints.json --md docs/results/scene_constraints.md

Two parts, each with and without the constraint terms (same prompts, controls and seeds):

* **regions** (``omni.constraints``): a ceiling for the head (1.3 m), a keep-out box across the
  path to a pelvis keyframe, a stay-in cylinder for a walk — the violation (frames violated,
  deepest violation) and the realism of the motion;
* **scenes** (``examples/scenes/*.json`` presets on our example meshes): penetration of every
  joint into the mesh (frames with a joint inside, deepest and mean depth, exact signed distance),
  the contact error (the contact keyframes: pelvis on the seat, wrist on the armrest, feet on
  the treads), every keyframe's error, the pelvis's fastest sink and rise (m/s: sitting down
  is a descent, not a drop), and the realism measures (``omni.eval.realism``:
  acceleration, jerk, skating, bone CV, foot alternation, floor penetration / floating, speed
  spikes), plus seconds per motion.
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

REGIONS = {
    "ceiling": ("a person walks forward", {"length": 120, "joints": {}},
                [{"type": "below", "joint": "head", "axis": "y", "value": 1.3}]),
    "keep_out_box": ("a person walks forward", {"length": 120, "joints": {"pelvis": [[110, 0.0, 0.9, 2.6]]}},
                     [{"type": "outside_box", "joints": "all", "min": [-0.6, 0.0, 0.9], "max": [0.6, 2.5, 1.5]}]),
    "stay_in_cylinder": ("a man is walking at a normal pace", {"length": 160, "joints": {}},
                         [{"type": "inside_cylinder", "joints": "all", "center": [0.0, 0.6], "radius": 1.0}]),
}
CONTACT_JOINTS = {"scene_chair_sit": ("pelvis",), "scene_armrest": ("right_wrist",),
                  "scene_stairs_up": ("left_foot", "right_foot"), "scene_low_ceiling": ()}


def _mean(xs):
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else None


def _average(rows: list[dict]) -> dict:
    out = {}
    for k in rows[0]:
        if isinstance(rows[0][k], dict):
            out[k] = _average([r[k] for r in rows])
        elif isinstance(rows[0][k], (int, float)) or rows[0][k] is None:
            out[k] = _mean([r[k] for r in rows])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--preset", default="fast", help="sampling preset of the region runs (scenes use their own)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "scene_constraints.json")
    ap.add_argument("--md", type=Path, default=ROOT / "docs" / "results" / "scene_constraints.md")
    ap.add_argument("--md-only", action="store_true", help="only re-render --md from an existing --out JSON")
    args = ap.parse_args()
    if args.md_only:
        args.md.write_text(markdown(json.loads(args.out.read_text())))
        return 0

    import torch

    from omni.commands.generate_scene import scene_penetration
    from omni.constraints import ConstraintSet
    from omni.eval.realism import realism_metrics
    from omni.motion.skeleton import FPS
    from omni.pipeline import OmniControlPipeline
    from omni.scene_presets import load_scene_presets

    torch.set_num_threads(1)
    pipe = OmniControlPipeline.from_pretrained(args.checkpoint)
    regions: dict[str, dict[str, list[dict]]] = {}
    for name, (prompt, control, constraints) in REGIONS.items():
        cset = ConstraintSet(constraints)
        regions[name] = {"with": [], "without": []}
        for seed in range(args.seeds):
            for key, ctl in (("without", control), ("with", {**control, "constraints": constraints})):
                t0 = time.perf_counter()
                res = pipe.generate(prompt, control=ctl, seed=seed, preset=args.preset)
                rows = cset.report(res.joints)[0]
                regions[name][key].append({
                    "frames_violated": max(r["frames_violated"] for r in rows),
                    "max_violation_m": max(r["max_depth_m"] for r in rows),
                    "max_keyframe_error_m": res.metrics[0]["max_error_m"],
                    "seconds": time.perf_counter() - t0, "realism": realism_metrics(res.joints[0])})
            print(name, seed, {k: v[-1]["frames_violated"] for k, v in regions[name].items()}, flush=True)
    scenes: dict[str, dict[str, list[dict]]] = {}
    for preset in load_scene_presets():
        scene = preset.scene()
        scenes[preset.name] = {"with": [], "without": []}
        for seed in range(args.seeds):
            for key, terms in (("without", False), ("with", True)):
                t0 = time.perf_counter()
                res = preset.generate(pipe, scene=scene, scene_terms=terms, seed=preset.seed + seed)
                secs = time.perf_counter() - t0
                joints = res.joints[0]
                contact = [e["error_m"] for e in res.keyframe_errors[0] if e["joint"] in CONTACT_JOINTS[preset.name]]
                keys = [e["error_m"] for e in res.keyframe_errors[0]]
                scenes[preset.name][key].append({
                    **scene_penetration(scene, joints), "worst_joint": None, "worst_frame": None,
                    "contact_error_mean_m": _mean(contact), "contact_error_max_m": max(contact) if contact else None,
                    "keyframe_error_max_m": max(keys) if keys else None, "seconds": secs,
                    # how fast the body goes down / up (a person sitting down: ~0.5 m/s at most)
                    "pelvis_sink_m_s": float(-np.diff(joints[:, 0, 1]).min() * FPS),
                    "pelvis_rise_m_s": float(np.diff(joints[:, 0, 1]).max() * FPS),
                    "realism": realism_metrics(joints)})
            print(preset.name, seed, {k: (v[-1]["frames_penetrating"], round(v[-1]["max_depth_m"], 3))
                                      for k, v in scenes[preset.name].items()}, flush=True)
    strip = lambda rows: [{k: v for k, v in r.items() if v is not None} for r in rows]  # noqa: E731
    out = {"command": "OMP_NUM_THREADS=1 python benchmarks/scene_constraints.py " + " ".join(sys.argv[1:]),
           "checkpoint": str(args.checkpoint or "omni/weights/default"), "seeds": args.seeds,
           "region_preset": args.preset,
           "regions": {n: {k: _average(strip(v)) for k, v in d.items()} for n, d in regions.items()},
           "scenes": {n: {k: _average(strip(v)) for k, v in d.items()} for n, d in scenes.items()},
           "runs": {"regions": regions, "scenes": scenes}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1, default=float))
    args.md.write_text(markdown(out))
    print(f"wrote {args.out} and {args.md}")
    return 0


def markdown(out: dict) -> str:
    f = lambda v, d=2: "–" if v is None else f"{v:.{d}f}"  # noqa: E731
    cm = lambda v: f(None if v is None else v * 100, 1)  # noqa: E731
    lines = [f"# Region and scene constraints (mean of {out['seeds']} seeds; without → with the terms)", "",
             f"`{out['command']}`", "", "## Regions", "",
             "| constraint | frames violated | deepest violation cm | keyframe error cm | accel m/s² | skating | "
             "bone CV % | s / motion |", "|---|---|---|---|---|---|---|---|"]
    for name, d in out["regions"].items():
        a, b = d["without"], d["with"]
        lines.append(f"| {name} | {f(a['frames_violated'], 1)} → {f(b['frames_violated'], 1)} | "
                     f"{cm(a['max_violation_m'])} → {cm(b['max_violation_m'])} | {cm(a.get('max_keyframe_error_m'))} → "
                     f"{cm(b.get('max_keyframe_error_m'))} | {f(a['realism']['accel_m_s2'])} → {f(b['realism']['accel_m_s2'])} | "
                     f"{f(a['realism']['skating'])} → {f(b['realism']['skating'])} | {f(a['realism']['bone_cv_pct'])} → "
                     f"{f(b['realism']['bone_cv_pct'])} | {f(a['seconds'], 1)} → {f(b['seconds'], 1)} |")
    lines += ["", "## Scenes (presets in examples/scenes/)", "",
              "| preset | frames penetrating | deepest cm | mean depth cm | contact error cm (max) | pelvis sink m/s | "
              "accel m/s² | skating | bone CV % | below floor cm | s / motion |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, d in out["scenes"].items():
        a, b = d["without"], d["with"]
        ce = lambda r: f"{cm(r.get('contact_error_mean_m'))} ({cm(r.get('contact_error_max_m'))})"  # noqa: E731
        lines.append(f"| {name} | {f(a['frames_penetrating'], 1)} → {f(b['frames_penetrating'], 1)} | "
                     f"{cm(a['max_depth_m'])} → {cm(b['max_depth_m'])} | {cm(a['mean_depth_m'])} → {cm(b['mean_depth_m'])} | "
                     f"{ce(a)} → {ce(b)} | {f(a.get('pelvis_sink_m_s'))} → {f(b.get('pelvis_sink_m_s'))} | "
                     f"{f(a['realism']['accel_m_s2'])} → {f(b['realism']['accel_m_s2'])} | "
                     f"{f(a['realism']['skating'])} → {f(b['realism']['skating'])} | "
                     f"{f(a['realism']['bone_cv_pct'])} → {f(b['realism']['bone_cv_pct'])} | "
                     f"{f(a['realism']['penetration_cm'])} → {f(b['realism']['penetration_cm'])} | "
                     f"{f(a['seconds'], 1)} → {f(b['seconds'], 1)} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
