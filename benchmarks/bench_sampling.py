"""Seconds per 196-frame controlled sample and mean keyframe error, per preset (not a test).

    .venv/bin/python benchmarks/bench_sampling.py                    # random-init small model
    .venv/bin/python benchmarks/bench_sampling.py --checkpoint DIR   # real weights
    .venv/bin/python benchmarks/bench_sampling.py --paper-steps 100  # paper preset: extrapolated
    .venv/bin/python benchmarks/bench_sampling.py --rules            # + update-rule table (tiny, 50 steps)

Same weights, same control (5 pelvis + 3 right-wrist keyframes of a walk forward), seed 0,
the median of ``--repeats`` runs each (3). The paper preset (1000 DDPM steps, 2 CFG passes +
10 guidance iterations per step, 500 on the last 10) is run fully unless ``--paper-steps N`` is
given: then the first N steps are timed, one late step (CFG forward + 500 iterations) is timed
separately, and the total is *extrapolated* as ``(1000 − 10)·early + 10·late``; its error is
then not measured.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from omni.control import ControlSpec  # noqa: E402
from omni.guidance import GUIDANCE_PRESETS, AdamGuidance, SpatialGuidance, keyframe_errors  # noqa: E402
from omni.pipeline import PRESETS, GenerationCancelled, OmniControlPipeline  # noqa: E402

TEXT = "a person walks forward and waves with the right hand"


def walk_control(length: int = 196) -> ControlSpec:
    """5 pelvis keyframes of a 1 m/s walk with a sway, 3 right-wrist keyframes beside it."""
    pelvis = [[f, round(0.2 * np.sin(f / 30), 4), 0.9, round(f / 20, 4)]
              for f in np.linspace(20, length - 1, 5).astype(int).tolist()]
    wrist = [[f, -0.35, 1.25, round(f / 20 + 0.25, 4)] for f in (50, 110, 170) if f < length]
    return ControlSpec.from_json({"length": length, "joints": {"pelvis": pelvis, "right_wrist": wrist}})


def run_preset(pipe: OmniControlPipeline, preset: str, control: ControlSpec, max_steps: int | None = None
               ) -> dict:
    """One generation; with ``max_steps`` the run is cancelled after that many steps."""
    def stop(step: int, total: int, _p: np.ndarray) -> bool:
        return step < max_steps

    t0 = time.perf_counter()
    try:
        res = pipe.generate(TEXT, control=control, preset=preset, seed=0,
                            progress=stop if max_steps else None)
    except GenerationCancelled:
        return {"partial_s": time.perf_counter() - t0, "steps_done": max_steps}
    return {"seconds": res.settings["timing"]["total_s"], "mean_error_m": res.metrics[0]["mean_error_m"],
            "max_error_m": res.metrics[0]["max_error_m"], "steps": res.settings["steps"],
            "iterations": res.settings["guidance_iterations"], "skating": res.metrics[0]["foot_skating_ratio"],
            "init": res.settings["init"], "keyframe_spike_share": res.metrics[0]["keyframe_spike_share"],
            "bone_length_cv": res.metrics[0]["bone_length_cv"]}


def describe_guidance(g) -> str:
    """A preset's guidance in a few words, read from its configuration (never typed by hand)."""
    if g is None:
        return "none"
    text = f"{g.rule} K {g.iters_early} / {g.iters_late} (last {g.late_threshold} steps)"
    if g.tol is not None:
        text += f", stop at {g.tol * 100:g} cm"
    if getattr(g, "smooth_frames", 0):
        text += f", smooth ±{g.smooth_frames:g} frames + polish"
    return text


def late_paper_step_seconds(pipe: OmniControlPipeline, control: ControlSpec) -> float:
    """Wall time of one of the paper schedule's last 10 steps: CFG forward + 500 iterations."""
    from omni.diffusion import ClassifierFreeDenoiser

    target_np, mask_np = control.to_targets()
    frames = 196
    target = torch.from_numpy(target_np)[None].to(pipe.device)
    mask = torch.from_numpy(mask_np)[None].to(pipe.device)
    hint = pipe.hint_norm.normalize(target) * mask
    den = ClassifierFreeDenoiser(pipe.model, pipe.encode_text(TEXT), hint, mask, scale=2.5)
    g = SpatialGuidance(GUIDANCE_PRESETS["paper"], pipe.feature_norm, pipe.hint_norm)
    x = torch.randn(1, frames, pipe.config.num_features, generator=torch.Generator().manual_seed(0)).to(pipe.device)
    t0 = time.perf_counter()
    with torch.no_grad():
        mu = den(x, torch.tensor([5], device=pipe.device))
    g(mu, 5, pipe.diffusion(1000).variance(5), target, mask)
    return time.perf_counter() - t0


def rule_table() -> list[str]:
    """The issue's guidance test setting (random tiny model, 50 respaced DDPM steps, CFG 2.5)."""
    from omni.model import ModelConfig

    pipe = OmniControlPipeline.random_init(ModelConfig.tiny(), device="cpu")
    control = walk_control(120)
    rules = {
        "official rule, K 10/500, T_s 10 (paper preset's guidance)": GUIDANCE_PRESETS["paper"],
        "paper-as-written rule (min Σ, loss / Σσ)": GUIDANCE_PRESETS["paper"].with_rule("paper"),
        "Adam lr 0.05→0.01, K 10/100, T_s 3": AdamGuidance(iters_early=10, iters_late=100,
                                                             late_threshold=3, lr=0.05, lr_decay=0.2),
        "L-BFGS (default preset's guidance)": GUIDANCE_PRESETS["default"],
        "no guidance": None,
    }
    rows = ["| guidance (50 respaced steps, tiny random model, 120 frames) | mean err (m) | max err (m) | iterations | s |",
            "|---|---|---|---|---|"]
    for name, cfg in rules.items():
        res = pipe.generate(TEXT, control=control, steps=50, seed=0, guidance=cfg)
        m = res.metrics[0]
        rows.append(f"| {name} | {m['mean_error_m']:.4f} | {m['max_error_m']:.4f} | "
                    f"{res.settings['guidance_iterations']} | {res.settings['timing']['total_s']:.1f} |")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=None)
    ap.add_argument("--config", default="small", choices=("tiny", "small", "official"),
                    help="random-init model size when no checkpoint is given")
    ap.add_argument("--paper-steps", type=int, default=None, help="time only this many paper steps and extrapolate")
    ap.add_argument("--presets", default="fast,default,paper")
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    ap.add_argument("--rules", action="store_true", help="also print the update-rule comparison table")
    ap.add_argument("--device", default=None)
    ap.add_argument("--repeats", type=int, default=3,
                    help="runs per preset; the median is reported (one run varied 1.7-2.6 s on an idle machine)")
    ap.add_argument("--out", type=Path, default=None, help="also write the measured rows as JSON")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        raise SystemExit("--repeats: must be at least 1")
    if args.threads:
        torch.set_num_threads(args.threads)
    pipe = (OmniControlPipeline.from_pretrained(args.checkpoint, device=args.device) if args.checkpoint
            else OmniControlPipeline.random_init(args.config, device=args.device))
    weights = str(args.checkpoint) if args.checkpoint else f"random-init ModelConfig.{args.config}()"
    control = walk_control()
    pipe.generate(TEXT, control=control, steps=2)  # warm-up (text encoder, allocator)
    rows = [f"Weights: {weights}; device {pipe.device}; torch threads {torch.get_num_threads()}; "
            f"control: 5 pelvis + 3 right-wrist keyframes, 196 frames; seed 0; median of {args.repeats} runs each.", "",
            "| preset | sampler / steps | guidance | s / sample | mean keyframe err (m) | max err (m) | guidance iterations |",
            "|---|---|---|---|---|---|---|"]
    measured: list[dict] = []
    for preset in args.presets.split(","):
        desc = f"{PRESETS[preset].sampler.upper()} {PRESETS[preset].steps}"
        guide = describe_guidance(PRESETS[preset].guidance)
        if preset == "paper" and args.paper_steps:
            part = run_preset(pipe, preset, control, max_steps=args.paper_steps)
            early = part["partial_s"] / part["steps_done"]
            late = late_paper_step_seconds(pipe, control)
            est = 990 * early + 10 * late
            rows.append(f"| paper | {desc} | {guide} | **{est:.0f} (extrapolated** from {part['steps_done']} steps "
                        f"at {early:.3f} s + late step {late:.1f} s) | not measured | – | – |")
        else:
            runs = [run_preset(pipe, preset, control) for _ in range(args.repeats)]
            r = {**runs[0], "seconds": float(np.median([x["seconds"] for x in runs])),
                 "seconds_runs": [x["seconds"] for x in runs]}   # same seed: the same motion each run
            measured.append({"preset": preset, "sampler": desc, "guidance": guide, **r})
            rows.append(f"| {preset} | {desc} | {guide} | {r['seconds']:.2f} | {r['mean_error_m']:.4f} | "
                        f"{r['max_error_m']:.4f} | {r['iterations']} |")
        print(rows[-1], flush=True)
    print("\n".join(rows))
    if args.out:
        import json

        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"weights": weights, "threads": torch.get_num_threads(),
                                        "control": "5 pelvis + 3 right-wrist keyframes, 196 frames, seed 0",
                                        "repeats": args.repeats,
                                        "rows": measured}, indent=1, default=float) + "\n")
    if args.rules:
        print()
        print("\n".join(rule_table()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
