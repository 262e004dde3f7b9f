"""Bring-your-own-motion numbers: import accuracy per naming convention, and the three uses on a model.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/motion_uses.py [--checkpoint omni/weights/default] \
        [--preset default] [--seeds 2] [--out docs/results]

1. **Import** (no model): a real HumanML3D clip written onto each convention's synthetic rig
   (``tests/synthetic_rigs.py``), renamed rigs for the topology fallback, and our own BVH export;
   reports the detected map / units / up axis / fps and the error of the limb joints (which sit
   on rig joints; frames that fall between the rig's frames excluded) and of all 22 joints.
2. **Uses** on real takes from ``../shared/mocap`` with the model: *follow* (pelvis x-z every 5
   frames), *in-between* (all 22 joints at the first and last frame), *edit* (regenerate the
   middle quarter, keep the rest). Reports the keyframe error of the generation, for edits the largest
   joint step across each join after compositing against the take's own 99th-percentile step,
   and the wall time.

Writes ``motion_uses.json`` and ``motion_uses.md`` to ``--out``.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from omni.control import edit_motion, follow_motion, inbetween_motion  # noqa: E402
from omni.io import load_motion, write_bvh  # noqa: E402
from omni.motion.skeleton import FOOT_LEFT, FOOT_RIGHT, JOINT_INDEX  # noqa: E402

J = JOINT_INDEX
FEET = list(FOOT_LEFT + FOOT_RIGHT)
LIMBS = [J[f"{s}_{n}"] for s in ("left", "right") for n in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")]
TAKES = ("cmu/bvh/08_04.bvh.gz", "bandai/dataset-2/data/dataset-2_walk-turn-left_normal_001.bvh.gz")


def import_accuracy(clip: np.ndarray, folder: Path) -> list[dict]:
    from synthetic_rigs import RIGS, renamed, write_rig

    clip = clip - [0.0, clip[:, FEET, 1].min(), 0.0]
    rows = []
    cases = [(name, make()) for name, make in RIGS.items()]
    cases += [(f"{name} renamed", renamed(RIGS[name]())) for name in ("mixamo", "cmu_asf", "unreal")]
    for name, rig in cases:
        path = folder / f"{name.replace(' ', '_')}.bvh"
        write_rig(path, rig, clip)
        t0 = time.perf_counter()
        m = load_motion(path, floor="keep")
        seconds = time.perf_counter() - t0
        n = min(len(m.joints), len(clip))
        frames = np.arange(0, n, 2 if rig.fps == 30 else 1)
        got = m.joints[frames].astype(np.float64)
        got -= [0.0, got[:, FEET, 1].min(), 0.0]
        err = np.linalg.norm(got - clip[frames], axis=-1)
        r = m.report
        rows.append({"rig": name, "map": r.joint_map, "units": r.units, "up_axis": r.up_axis, "fps": r.fps_in,
                     "limb_max_mm": round(float(err[:, LIMBS].max()) * 1000, 2),
                     "all_mean_cm": round(float(err.mean()) * 100, 2), "import_s": round(seconds, 3)})
    m = load_motion(write_bvh(folder / "ours.bvh", clip))
    rows.append({"rig": "our BVH export", "map": m.report.joint_map, "units": m.report.units, "up_axis": m.report.up_axis,
                 "fps": m.report.fps_in, "limb_max_mm": round(float(np.abs(m.joints - clip).max()) * 1000, 4),
                 "all_mean_cm": round(float(np.linalg.norm(m.joints - clip, axis=-1).mean()) * 100, 5), "import_s": None})
    return rows


def uses(pipe, mocap: Path, preset: str, seeds: int) -> list[dict]:
    rows = []
    for rel in TAKES:
        motion = load_motion(mocap / rel)
        end = min(motion.num_frames, 120) - 1
        builds = {
            "follow": (follow_motion(motion, ["pelvis"], axes="xz", end=end, every=5), None, "a person walks"),
            "inbetween": (inbetween_motion(motion, [0, end]), None, "a person walks"),
        }
        a, b = int(0.35 * (end + 1)), int(0.6 * (end + 1))       # regenerate the middle quarter
        edit = edit_motion(motion, window=(a, b), end=end)
        builds["edit"] = (edit.control, edit, "a person jumps")
        for use, (control, ed, text) in builds.items():
            for seed in range(seeds):
                t0 = time.perf_counter()
                res = pipe.generate(text, control=control, seed=seed, preset=preset)
                seconds = time.perf_counter() - t0
                row = {"take": rel, "use": use, "seed": seed, "frames": res.length, "keyframes": control.num_keyframes,
                       "mean_error_cm": round(res.metrics[0]["mean_error_m"] * 100, 2),
                       "max_error_cm": round(res.metrics[0]["max_error_m"] * 100, 2), "seconds": round(seconds, 2)}
                if ed is not None:
                    rep = ed.join_report(ed.apply(res.joints)[0])
                    # The same joins if the kept part were pasted back without blending.
                    pasted = np.where(ed.keep[..., None], ed.original, res.joints[0])
                    a, b = ed.window
                    row.update({"window": [a, b],
                                "join_max_step_cm": [round(j["max_step_m"] * 100, 1) for j in rep["joins"]],
                                "join_max_accel_cm": [round(j["max_accel_m"] * 100, 1) for j in rep["joins"]],
                                "take_p99_accel_cm": round(rep["original_p99_accel_m"] * 100, 1),
                                "composite_p99_accel_cm": round(rep["composite_p99_accel_m"] * 100, 1),
                                "join_step_before_composite_cm": [round(float(np.linalg.norm(pasted[k + 1] - pasted[k],
                                                                                              axis=-1).max()) * 100, 1)
                                                                  for k in (a - 1, b)],
                                "take_p99_step_cm": round(rep["original_p99_step_m"] * 100, 1)})
                rows.append(row)
                print(json.dumps(row))
    return rows


def markdown(result: dict) -> str:
    lines = ["# Bring your own motion: import accuracy and uses", "",
             "Written by `benchmarks/motion_uses.py` (" + ", ".join(f"{k} {v}" for k, v in result["settings"].items())
             + "; CPU timings on a busy 2-core machine).", "",
             "## Import (a real HumanML3D clip on each convention's synthetic rig)", "",
             "| rig | detected map | units | up | fps | limb joints max (mm) | all 22 mean (cm) |", "|---|---|---|---|---|---|---|"]
    for r in result["import"]:
        lines.append(f"| {r['rig']} | {r['map']} | {r['units']} | {r['up_axis']} | {r['fps']:g} | {r['limb_max_mm']} | "
                     f"{r['all_mean_cm']} |")
    lines += ["", "Limb joints sit on rig joints: their error is the files' 6-decimal rounding. The centre line "
              "(pelvis, spine, neck, head) is placed with our training rigs' proportions, not HumanML3D's, hence "
              "about a centimetre on average over all 22 joints.", "",
              "## Uses (the model, real takes)", "",
              "| take | use | seed | frames | keyframes | mean err (cm) | max err (cm) | join step blended / pasted (cm) | take p99 step | join accel (cm/frame²) | take / composite p99 accel | s |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["uses"]:
        edit = "join_max_step_cm" in r
        joins = f"{r['join_max_step_cm']} / {r['join_step_before_composite_cm']}" if edit else "–"
        accel = f"{r['join_max_accel_cm']}" if edit else "–"
        p99 = f"{r['take_p99_accel_cm']} / {r['composite_p99_accel_cm']}" if edit else "–"
        lines.append(f"| {Path(r['take']).name} | {r['use']} | {r['seed']} | {r['frames']} | {r['keyframes']} | "
                     f"{r['mean_error_cm']} | {r['max_error_cm']} | {joins} | {r.get('take_p99_step_cm', '–')} | "
                     f"{accel} | {p99} | {r['seconds']} |")
    lines += ["", "Keyframe errors are the generation's own (for an edit: how closely it met the kept part "
              "before the composite puts it back exactly); *pasted* = the kept part put back without the blend."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    import torch

    from omni.pipeline import OmniControlPipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="checkpoint folder (default: the shipped model)")
    ap.add_argument("--mocap", default=str(ROOT.parent / "shared" / "mocap"))
    ap.add_argument("--reference", default=str(ROOT.parent / "shared" / "reference"))
    ap.add_argument("--preset", default="default")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--device", default=None)
    ap.add_argument("--out", default=str(ROOT / "docs" / "results"))
    args = ap.parse_args(argv)
    clip = np.load(Path(args.reference) / "humanml3d/new_joints_012314.npy").astype(np.float64)
    with tempfile.TemporaryDirectory() as tmp:
        imports = import_accuracy(clip, Path(tmp))
    pipe = OmniControlPipeline.from_pretrained(args.checkpoint, device=args.device)
    result = {"settings": {"checkpoint": Path(str(pipe.meta.get("checkpoint", "default"))).name, "preset": args.preset,
                           "seeds": args.seeds, "device": str(pipe.device), "threads": torch.get_num_threads()},
              "import": imports, "uses": uses(pipe, Path(args.mocap), args.preset, args.seeds)}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "motion_uses.json").write_text(json.dumps(result, indent=2) + "\n")
    (out / "motion_uses.md").write_text(markdown(result))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
