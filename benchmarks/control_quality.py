"""Does a control move the body or teleport one frame? Side-by-side guidance settings.

    python benchmarks/control_quality.py --checkpoint omni/weights/default \
        --settings paper_rule_default,default --out docs/results/control_quality.json --png docs/results/control_quality.png

Scenarios are the README's own kick example and gallery presets (sparse, dense, in-betweening).
For each setting (a preset plus overrides, see ``SETTINGS``) and scenario, over ``--seeds``
samples: keyframe error, the share of keyframes that spike (second difference above the
real-motion threshold), the error one frame off a keyframe, bone-length CV, mean acceleration,
foot skating and seconds per sample. Writes JSON (and a PNG of the controlled joints'
trajectories around their keyframes, one row per scenario, one column per setting).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from omni.eval.realism import contact_alternations_per_s, realism_metrics  # noqa: E402
from omni.eval.smoothness import keyframe_spike_metrics  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCENARIOS = {
    # name: (prompt, control, seconds or None = the control's length)
    "kick_readme": ("a person kicks", {"joints": {"left_foot": [[30, 0, 1.0, 1.0]]}}, 6.0),
    "lift_box": None,        # examples/<name>.json: its prompt and control
    "inbetween": None,
    "pelvis_circle": None,
    "wave_right_hand": None,
    "high_kick": None,
    "proud_run": None,              # a run along six sparse pelvis keys (a route walked by the prompt's own kind)
    "tired_walk_to_point": None,    # a walk to one pelvis key
    "walk_to_chair_sit": None,      # a whole sit keyed, with its preset's guidance overrides
}
SETTINGS: dict[str, dict] = {
    # The previous default: from noise, L-BFGS on the keyframe error alone, no polish.
    "keyframes_only": {"preset": "default", "init": "noise", "guidance_smooth_frames": 0.0,
                       "guidance_bone_weight": 0.0, "guidance_despike_frames": 0.0, "guidance_iters_late": 50,
                       "guidance_polish_iters": 0, "guidance_contact_weight": 0.0},
    # Variants behind the choice of the default (smooth correction width, rigid-bone weight).
    "smooth4": {"preset": "default", "guidance_smooth_frames": 4.0, "guidance_bone_weight": 0.0},
    "smooth8": {"preset": "default", "guidance_smooth_frames": 8.0, "guidance_bone_weight": 0.0},
    "smooth8_bone1": {"preset": "default", "guidance_smooth_frames": 8.0, "guidance_bone_weight": 1.0},
    "smooth8_bone10": {"preset": "default", "guidance_smooth_frames": 8.0, "guidance_bone_weight": 10.0},
    "smooth8_bone1_k100": {"preset": "default", "guidance_smooth_frames": 8.0, "guidance_bone_weight": 1.0,
                           "guidance_iters_late": 100},
    "smooth8_bone1_k100_despike1.5": {"preset": "default", "guidance_smooth_frames": 8.0, "guidance_bone_weight": 1.0,
                                      "guidance_iters_late": 100, "guidance_despike_frames": 1.5},
    # Today's default preset (smooth, rigid correction).
    "default": {"preset": "default"},
    "fast": {"preset": "fast"},
    # Retrieval-start strength of a controlled sample (default 0.5) and the pure-noise start with
    # today's guidance.
    "default_strength0.3": {"preset": "default", "init_strength": 0.3},
    "default_strength0.2": {"preset": "default", "init_strength": 0.2},   # free samples' strength
    "default_noise": {"preset": "default", "init": "noise"},
    # A route walked by a real walk keeps its legs (route_legs, default) or not; guidance
    # keeping planted feet planted (contact_weight, off by default).
    "no_route_legs": {"preset": "default", "route_legs": False},
    "contacts10": {"preset": "default", "guidance_contact_weight": 10.0},
    # Each step's guidance starts from the previous step's correction (warm_start) or from zero.
    "warm_start": {"preset": "default", "guidance_warm_start": True},
    "cold_start": {"preset": "default", "guidance_warm_start": False},
    # The correction's root-height share at 1 (plain L-BFGS) instead of the default's 0.3.
    "root_height_plain": {"preset": "default", "guidance_root_height_scale": 1.0},
    # The finished motion's 6 Hz low-pass before the polish switched off.
    "lowpass_off": {"preset": "default", "guidance_polish_lowpass_hz": None},
    # The sampler, against the presets' DDIM 20 (default) / DDIM 10 (fast) since 2026-12-22: the
    # DDPM 50 / DDPM 20 they had before, and the default's guidance on DDIM 10.
    "ddpm50": {"preset": "default", "sampler": "ddpm", "steps": 50},
    "ddim10": {"preset": "default", "sampler": "ddim", "steps": 10},
    "fast_ddpm20": {"preset": "fast", "sampler": "ddpm", "steps": 20},
    # DDIM 20's last steps: 100 guidance iterations on the last 3 instead of the default's 2, and
    # DDIM with part of DDPM's fresh noise (eta 0.5).
    "late3": {"preset": "default", "guidance_late_threshold": 3},
    "eta0.5": {"preset": "default", "eta": 0.5},
    # What the studio shows (its foot-cleanup toggle is on by default).
    "default_cleanup": {"preset": "default", "foot_cleanup": True},
    # fewer L-BFGS iterations on the last steps / in the polish, for speed: measured (2 seeds) the
    # keys missed by twice as much (in-between 0.30 -> 0.67 cm, pelvis circle 0.66 -> 1.36 / 1.45 cm)
    "late50": {"preset": "default", "guidance_iters_late": 50},
    "polish100": {"preset": "default", "guidance_polish_iters": 100},
}


def load_scenario(name: str) -> tuple[str, dict, int | None, dict]:
    """prompt, control, length (None: the control's), the preset file's guidance overrides."""
    spec = SCENARIOS[name]
    if spec is not None:
        prompt, control, seconds = spec
        return prompt, control, int(round(seconds * 20)), {}
    data = json.loads((EXAMPLES / f"{name}.json").read_text())
    return data["prompt"], data["control"], None, data["settings"].get("overrides", {})


def run(checkpoint: str, settings: list[str], scenarios: list[str], seeds: int) -> dict:
    from omni.pipeline import OmniControlPipeline

    pipe = OmniControlPipeline.from_pretrained(checkpoint)
    rows, trajectories = [], {}
    for sc in scenarios:
        prompt, control, length, own = load_scenario(sc)
        for name in settings:
            opts = {**own, **SETTINGS[name]}     # the setting's own values win over the preset file's
            preset = opts.pop("preset")
            t0 = time.perf_counter()
            res = pipe.generate(prompt, control=control, length=length, seed=0, num_samples=seeds,
                                preset=preset, **opts)
            per_sample = (time.perf_counter() - t0) / seeds
            spikes = keyframe_spike_metrics(res.joints, res.target, res.target_mask)
            m = res.metrics
            rows.append({
                "scenario": sc, "setting": name, "s_per_sample": round(per_sample, 3),
                "mean_error_m": float(np.mean([x["mean_error_m"] for x in m])),
                "max_error_m": float(np.max([x["max_error_m"] for x in m])),
                "keyframe_spike_share": float(np.mean([s["keyframe_spike_share"] for s in spikes])),
                "max_keyframe_accel_m": float(np.max([s["max_keyframe_accel_m"] for s in spikes])),
                "neighbor_error_m": float(np.mean([s["neighbor_error_m"] for s in spikes])),
                "neighbor_excess_share": float(np.mean([s["neighbor_excess_share"] for s in spikes])),
                "bone_jump_m": float(np.max([s["bone_jump_m"] for s in spikes])),
                "bone_length_cv": float(np.mean([x["bone_length_cv"] for x in m])),
                "mean_acceleration": float(np.mean([x["mean_acceleration"] for x in m])),
                "foot_skating_ratio": float(np.mean([x["foot_skating_ratio"] for x in m])),
                # a gait: how often the supporting foot changes sides (a real walk ~2 / s; a glide 0)
                "contact_alternations_per_s": float(np.mean([contact_alternations_per_s(j) for j in res.joints])),
                # the body lifted off its feet: the pelvis' highest point above its median height, and
                # the share of frames whose lowest foot joint is more than 5 cm above the floor
                "pelvis_rise_m": float(np.mean([j[:, 0, 1].max() - np.median(j[:, 0, 1]) for j in res.joints])),
                "float_share": float(np.mean([realism_metrics(j)["float_share"] for j in res.joints])),
            })
            trajectories[(sc, name)] = (res.joints[0], res.target, res.target_mask)
            print(json.dumps(rows[-1]), flush=True)
    return {"checkpoint": checkpoint, "seeds": seeds, "rows": rows}, trajectories


def plot(trajectories: dict, scenarios: list[str], settings: list[str], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(scenarios), len(settings), figsize=(4.2 * len(settings), 2.6 * len(scenarios)),
                             squeeze=False)
    for r, sc in enumerate(scenarios):
        for c, name in enumerate(settings):
            ax = axes[r, c]
            joints, target, mask = trajectories[(sc, name)]
            keyed = np.nonzero(mask.any((0, 2)))[0]
            j = int(keyed[0])
            axis = int(np.argmax(mask[:, j].sum(0)))  # the most constrained axis of that joint
            frames = np.arange(joints.shape[0])
            ax.plot(frames, joints[:, j, axis], lw=1.2, label="generated")
            kf = np.nonzero(mask[:, j, axis])[0]
            ax.plot(kf, target[kf, j, axis], "o", ms=3, color="crimson", label="keyframe")
            ax.set_title(f"{sc} · {name}", fontsize=8)
            ax.set_xlabel("frame", fontsize=7)
            ax.set_ylabel(f"joint {j} {'xyz'[axis]} (m)", fontsize=7)
            ax.tick_params(labelsize=6)
            if r == 0 and c == 0:
                ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="omni/weights/default")
    ap.add_argument("--settings", default="keyframes_only,default")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--seeds", type=int, default=2, help="samples per scenario and setting")
    ap.add_argument("--out", type=Path, default=None, help="JSON output")
    ap.add_argument("--png", type=Path, default=None, help="trajectory plot")
    args = ap.parse_args()
    settings, scenarios = args.settings.split(","), args.scenarios.split(",")
    for s in settings:
        if s not in SETTINGS:
            ap.error(f"--settings: unknown {s!r}; choose from {sorted(SETTINGS)}")
    for s in scenarios:
        if s not in SCENARIOS:
            ap.error(f"--scenarios: unknown {s!r}; choose from {sorted(SCENARIOS)}")
    report, traj = run(args.checkpoint, settings, scenarios, args.seeds)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=1) + "\n")
    if args.png:
        plot(traj, scenarios, settings, args.png)


if __name__ == "__main__":
    main()
