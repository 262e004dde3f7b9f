"""Time / accuracy trade-off of the paper's Fig. 6 on our test split (not a test).

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/tradeoff.py --checkpoint runs/default \
        --data data/omni_mocap --num-samples 16
    .venv/bin/python benchmarks/tradeoff.py ... --quick             # 4 samples, fewer values
    .venv/bin/python benchmarks/tradeoff.py ... --include-paper     # + 1000 steps and the paper preset
    .venv/bin/python benchmarks/tradeoff.py ... --device cuda       # unchanged on a GPU

One sweep per knob, each varying one thing around the ``default`` preset (DDIM 20 steps,
L-BFGS guidance K_e 5 / K_l 100 / T_s 2, tol 5 mm, spike-free): the number of denoising steps, K_e, K_l,
T_s (respaced indices) and the update rule (official = the paper preset's guidance, paper = the
rule as written in the paper, adam, lbfgs = ours). Accuracy is measured like Fig. 6 (pelvis,
dense control: ``--joint pelvis --density 100`` by default) through the evaluation harness;
time is the wall time of ONE 196-frame sample (batch 1, the issue's speed target) with a real
test control of the same joint and density, after a warm-up. Writes ``tradeoff.json``,
``tradeoff.md`` and ``tradeoff.png`` (matplotlib, Agg) to ``--out`` (default ``docs/results/``).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from omni.eval.harness import (EvalConfig, PipelineGenerator, describe_machine, machine_info,  # noqa: E402
                               markdown_table, run_evaluation)
from omni.motion import skeleton as sk  # noqa: E402

ADAM = {"rule": "adam", "iters_early": 10, "iters_late": 100, "late_threshold": 3, "lr": 0.05, "lr_decay": 0.2,
        "zero_frame0": False}  # benchmarks/bench_sampling.py's Adam setting
RULES = {"official": {"guidance": "paper"}, "paper": {"guidance": "paper", "guidance_rule": "paper"},
         "adam": {"guidance": ADAM}, "lbfgs": {}}
SWEEPS: dict[str, tuple[str, list[Any]]] = {
    # name: (pipeline override or 'steps' / 'rule', values)
    "steps": ("steps", [10, 20, 50, 100]),
    "K_e": ("guidance_iters", [1, 2, 5, 10, 20]),
    "K_l": ("guidance_iters_late", [10, 20, 50, 100, 200]),
    "T_s": ("guidance_late_threshold", [1, 2, 5, 10]),
    "rule": ("rule", list(RULES)),
}
QUICK_VALUES = {"steps": [10, 20], "K_e": [1, 5], "K_l": [10, 100], "T_s": [1, 5], "rule": ["official", "lbfgs"]}
HEADERS = ("Sweep", "Value", "s / 196-frame sample", "Avg. err (m) ↓", "Traj. err ↓", "Loc. err ↓", "Skate ↓",
           "s / sample (batched)", "N")


def variants(sweeps: list[str], quick: bool, include_paper: bool) -> list[dict[str, Any]]:
    """(sweep, value, preset, steps, overrides) for every point; ValueError names a bad sweep."""
    out = []
    for name in sweeps:
        if name not in SWEEPS:
            raise ValueError(f"--sweeps: unknown sweep {name!r}; expected some of {', '.join(SWEEPS)}")
        key, values = SWEEPS[name]
        values = QUICK_VALUES[name] if quick else list(values)
        if name == "steps" and include_paper:
            values.append(1000)
        for v in values:
            steps = v if key == "steps" else None
            overrides = RULES[v] if key == "rule" else {} if key == "steps" else {key: v}
            out.append({"sweep": name, "value": v, "preset": "default", "steps": steps, "overrides": overrides})
    if include_paper:
        out.append({"sweep": "preset", "value": "paper", "preset": "paper", "steps": None, "overrides": {}})
    return out


def timing_control(data: Path, joint: str, density: int | float, pipe: Any, seed: int
                   ) -> tuple[str, torch.Tensor, torch.Tensor, torch.Tensor]:
    """A real test control of ``joint`` at ``density`` on the longest test clip, padded to 196 frames."""
    from omni.data.loader import MotionDataset

    ds = MotionDataset(data, "test", mode="eval", eval_joints=[sk.joint_index(joint)], density=density, seed=seed,
                       feature_norm=pipe.feature_norm, hint_norm=pipe.hint_norm)
    batch = ds.collate([ds[int(np.argmax(ds.lengths))]], pad_to=sk.MAX_FRAMES)
    return batch["text"][0], batch["hint"], batch["hint_mask"], torch.tensor([sk.MAX_FRAMES])


def seconds_196(gen: PipelineGenerator, control: tuple, repeats: int) -> float:
    """Median wall time of one 196-frame sample (batch 1)."""
    text, hint, mask, lengths = control
    times = []
    for r in range(repeats):
        t0 = time.perf_counter()
        gen.pipe.generate_batch([text], hint, mask, lengths=lengths, seed=r, preset=gen.preset, steps=gen.steps,
                                cfg_scale=gen.cfg_scale, **gen.overrides)
        if gen.pipe.device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def run(args: argparse.Namespace) -> dict[str, Any]:
    from omni.pipeline import PRESETS, OmniControlPipeline

    if args.threads:
        torch.set_num_threads(args.threads)
    points = variants(args.sweeps, args.quick, args.include_paper)
    pipe = OmniControlPipeline.from_pretrained(args.checkpoint, device=args.device)
    evaluator = None
    if args.evaluator is not None:
        from omni.eval.evaluator import TextMotionEvaluator
        evaluator = TextMotionEvaluator.load(args.evaluator, device=pipe.device)
    n = 4 if args.quick else args.num_samples
    cfg = EvalConfig(joints=[args.joint], densities=[args.density], num_samples=n, batch_size=args.batch_size,
                     seed=args.seed)
    gens = [PipelineGenerator(pipe, p["preset"], p["steps"], None, **p["overrides"]) for p in points]  # validate all
    control = timing_control(args.data, args.joint, args.density, pipe, args.seed)
    seconds_196(PipelineGenerator(pipe, "fast", 2), control, 1)  # warm-up: text encoder, allocator
    out: dict[str, Any] = {"machine": machine_info(pipe.device), "checkpoint": pipe.meta.get("checkpoint"),
                           "joint": args.joint, "density": args.density, "num_samples": n, "seed": args.seed,
                           "default_sampler": f"{PRESETS['default'].sampler.upper()} {PRESETS['default'].steps}",
                           "rows": []}
    t0 = time.time()
    done: dict[str, dict[str, Any]] = {}
    for p, gen in zip(points, gens):
        key = json.dumps(gen.describe(), sort_keys=True, default=str)
        print(f"{p['sweep']} = {p['value']}", flush=True)
        if key not in done:  # the default point recurs in every sweep: measure it once
            res = run_evaluation(args.data, evaluator, gen, pipe.feature_norm, pipe.hint_norm, cfg,
                                 progress=not args.no_progress)
            done[key] = {"seconds_196": seconds_196(gen, control, args.repeats), **res["average"],
                         "generation": gen.describe()}
        out["rows"].append({"sweep": p["sweep"], "value": p["value"], **done[key]})
    out["seconds"] = time.time() - t0
    return out


def to_markdown(out: dict[str, Any], png: str | None) -> str:
    rows = [[r["sweep"], r["value"], f"{r['seconds_196']:.2f}", r["avg_err"], r["traj_fail_50cm"],
             r["kps_fail_50cm"], r["skating"], f"{r['sec_per_sample']:.3f}", r["num_samples"]] for r in out["rows"]]
    lines = ["# Time / accuracy trade-off (paper Fig. 6) on our test split", "", *markdown_table(HEADERS, rows), "",
             f"Checkpoint {out['checkpoint']}; accuracy on {out['joint']} at density {out['density']} "
             f"({out['num_samples']} test samples, seed {out['seed']}); each sweep varies one knob of the default "
             f"preset ({out.get('default_sampler', 'DDPM 50')} steps, L-BFGS K_e 5 / K_l 100 / T_s 2, tol 5 mm, "
             "spike-free). 'official' = the paper preset's guidance (official rule, K 10/500, T_s 10) at the "
             "default's steps; 'paper' = the rule as the paper writes it. "
             "s / 196-frame sample: one sample, batch 1, median of the repeats; s / sample (batched): the "
             f"evaluation's batches. {out['seconds']:.0f} s in all.", describe_machine(out["machine"])]
    if png:
        lines += ["", f"![trade-off]({png})"]
    return "\n".join(lines) + "\n"


def plot(out: dict[str, Any], path: Path) -> Path:
    """One panel per sweep: Avg. err against seconds per 196-frame sample, points labelled by value."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sweeps = list(dict.fromkeys(r["sweep"] for r in out["rows"]))
    fig, axes = plt.subplots(1, len(sweeps), figsize=(3.6 * len(sweeps), 3.4), squeeze=False)
    for ax, name in zip(axes[0], sweeps):
        rows = [r for r in out["rows"] if r["sweep"] == name]
        x, y = [r["seconds_196"] for r in rows], [r["avg_err"] for r in rows]
        ax.plot(x, y, "o-" if name not in ("rule", "preset") else "o", color="tab:blue")
        for r in rows:
            ax.annotate(str(r["value"]), (r["seconds_196"], r["avg_err"]), textcoords="offset points",
                        xytext=(4, 4), fontsize=8)
        ax.set_title(name)
        ax.set_xlabel("s / 196-frame sample")
        if min(y) > 0 and max(y) / min(y) > 10:  # errors spanning decades (e.g. the official rule)
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("Avg. err (m)")
    fig.suptitle(f"{out['joint']}, density {out['density']}: time vs. Avg. err ({out['machine']['device']}, "
                 f"{out['machine']['torch_threads']} threads)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=None, help="checkpoint folder (default: the shipped model)")
    ap.add_argument("--data", type=Path, required=True, help="HumanML3D-layout dataset (its test split)")
    ap.add_argument("--evaluator", type=Path, default=None, help="evaluator folder (adds FID etc. to the JSON)")
    ap.add_argument("--joint", default="pelvis")
    ap.add_argument("--density", type=float, default=100, help="1,2,5 = keyframes; 25,100 = %% of frames")
    ap.add_argument("--sweeps", type=lambda t: [s.strip() for s in t.split(",") if s.strip()],
                    default=list(SWEEPS), help=f"comma-separated subset of {','.join(SWEEPS)}")
    ap.add_argument("--include-paper", action="store_true", help="add 1000 steps and the paper preset (slow)")
    ap.add_argument("--num-samples", type=int, default=16, help="test samples per point")
    ap.add_argument("--quick", action="store_true", help="4 samples and 2 values per sweep")
    ap.add_argument("--repeats", type=int, default=1, help="timed 196-frame generations per point (median)")
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--seed", type=int, default=10)
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    ap.add_argument("--device", default="cpu", help="cpu / cuda")
    ap.add_argument("--out", type=Path, default=Path("docs/results"))
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    args.density = int(args.density) if float(args.density).is_integer() else args.density
    if not (args.data / "test.txt").is_file():
        ap.error(f"--data: {args.data} has no test.txt")
    if args.repeats < 1:
        ap.error(f"--repeats: must be >= 1, got {args.repeats}")
    try:
        out = run(args)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    png = plot(out, args.out / "tradeoff.png")
    (args.out / "tradeoff.json").write_text(json.dumps(out, indent=1, default=str))
    md = to_markdown(out, png.name)
    (args.out / "tradeoff.md").write_text(md)
    print(md)
    print(f"wrote {args.out / 'tradeoff.md'}, {args.out / 'tradeoff.json'} and {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
