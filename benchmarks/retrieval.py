"""Retrieval-augmented start vs pure noise, side by side (issue 8 item 2).

    python benchmarks/retrieval.py --checkpoint omni/weights/default --out docs/results/retrieval.json

For user-style prompts (omni/eval/prompts.py, hand-written, not our caption templates) of a set
of action labels, each setting (``noise`` = the paper's start, ``retrieval@s`` = the best
matching bank clip noised to share ``s`` of the steps) generates ``--seeds`` samples per prompt
with the given preset and reports: prompt-probe pass rate (omni/eval/probes.py), mean joint
acceleration relative to the real test clips of the same label, foot skating, bone-length CV,
diversity (mean pairwise distance between the samples of one prompt), and *novelty*: the mean
per-joint distance between a sample and the bank clip window it started from (0 = a replay) —
a retrieval start must make new motion, not copy the bank. Plus seconds per sample.
``--lowpass-off s`` adds ``retrieval@s, low-pass off``: the preset without its polish low-pass;
``--gait-legs-off s`` adds ``retrieval@s, gait legs off``: walks and runs remade by the network
instead of keeping their start's legs; ``--edit-off s`` adds ``retrieval@s, whole edit``: the
network's whole output instead of its edit low-passed to ``free_edit_hz`` over the clip;
``--samplers ddim20,…`` adds ``retrieval@s, DDIM 20`` rows (at ``--sampler-strengths``): the preset
with another sampler / step count.

``kind_accuracy``: for every user prompt of every label (two picks each, seeds 0 and 1), the
share whose retrieved clip is of the prompt's label, ranking by caption similarity plus the
bank's kind classifier, the prompt's side word and its style words (the default), without the
style words, without the side word too, and by similarity alone (classifier, side and style
words switched off).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DEFAULT_LABELS = "walk,run,walk_back,turn_left,wave_right,raise_both,bow,kick,jump"


def _local(j: np.ndarray) -> np.ndarray:
    """Joints relative to the first frame's pelvis on the floor plane (compare shapes of motion)."""
    return j - j[:1, :1] * np.array([1.0, 0.0, 1.0])


def real_acceleration_by_label(data: Path, labels: list[str]) -> dict[str, float]:
    from omni.eval.probes import action_label
    from omni.eval.smoothness import mean_acceleration

    meta = json.loads((data / "meta.json").read_text())
    ids = [i.strip() for i in (data / "test.txt").read_text().splitlines() if i.strip()]
    acc: dict[str, list[float]] = {lab: [] for lab in labels}
    for mid in ids:
        m = meta.get(mid, {})
        lab = action_label(m.get("dataset", ""), m.get("content", ""), bool(m.get("mirrored")))
        if lab in acc:
            acc[lab].append(float(mean_acceleration(np.load(data / "new_joints" / f"{mid}.npy"))[0]))
    return {lab: float(np.mean(v)) for lab, v in acc.items() if v}


def kind_accuracy(pipe, data: Path) -> dict:
    """Does retrieval start a prompt from a clip of its own label? With and without the kind
    classifier, the side words and the style words (see the module docstring)."""
    import copy

    from omni.eval.probes import action_label
    from omni.eval.prompts import USER_PROMPTS

    meta = json.loads((data / "meta.json").read_text())
    original = pipe.retrieval_bank
    no_style = copy.copy(original)
    no_style.caption_styles = np.zeros_like(original.caption_styles)
    no_side = copy.copy(no_style)
    no_side.caption_side = np.full(len(original.captions), "")
    plain = copy.copy(no_side)
    plain.kinds = plain.pair_kind = plain.kind_weight = plain.kind_bias = None
    out: dict = {}
    try:
        for name, bank in (("similarity_kind_side_and_style", original), ("similarity_kind_and_side", no_style),
                           ("similarity_and_kind", no_side), ("similarity_only", plain)):
            pipe.retrieval_bank, hits = bank, {}
            for lab, prompts in USER_PROMPTS.items():
                got = []
                for prompt in prompts:
                    for seed in (0, 1):
                        used = pipe.retrieval_init(prompt, 120, 1, seed, 120)[1][0]
                        m = meta[used["clip"]]
                        got.append(action_label(m["dataset"], m["content"], used["mirrored"]) == lab)
                hits[lab] = float(np.mean(got))
            out[name] = {"share": float(np.mean(list(hits.values()))), "labels": hits}
    finally:
        pipe.retrieval_bank = original
    return out


def parse_sampler(spec: str) -> tuple[str, int]:
    """``ddim20`` -> ("ddim", 20)."""
    for name in ("ddpm", "ddim"):
        if spec.startswith(name) and spec[len(name):].isdigit():
            return name, int(spec[len(name):])
    raise SystemExit(f"--samplers: {spec!r} is not ddpmN or ddimN")


def run(args: argparse.Namespace) -> dict:
    from omni.eval.probes import run_probe
    from omni.eval.prompts import USER_PROMPTS
    from omni.eval.smoothness import bone_length_cv, mean_acceleration
    from omni.eval.metrics import foot_skating_ratio
    from omni.pipeline import OmniControlPipeline

    pipe = OmniControlPipeline.from_pretrained(args.checkpoint)
    if pipe.retrieval_bank is None:
        raise SystemExit(f"{args.checkpoint} has no retrieval bank (python -m omni build-bank)")
    labels = args.labels.split(",")
    real_acc = real_acceleration_by_label(args.data, labels)
    settings = [("noise", None, {})] + [(f"retrieval@{s}", float(s), {}) for s in args.strengths.split(",")]
    if args.lowpass_off is not None:
        settings.append((f"retrieval@{args.lowpass_off}, low-pass off", args.lowpass_off,
                         {"guidance_polish_lowpass_hz": None}))
    if args.gait_legs_off is not None:
        settings.append((f"retrieval@{args.gait_legs_off}, gait legs off", args.gait_legs_off, {"gait_legs": False}))
    if args.edit_off is not None:
        settings.append((f"retrieval@{args.edit_off}, whole edit", args.edit_off, {"free_edit_hz": None}))
    for spec in filter(None, args.samplers.split(",")):
        sampler, steps = parse_sampler(spec)
        for s in args.sampler_strengths.split(","):
            settings.append((f"retrieval@{s}, {sampler.upper()} {steps}", float(s), {"sampler": sampler, "steps": steps}))
    length = int(round(args.seconds * 20))
    rows = []
    for name, strength, extra in settings:
        per_label = {}
        for lab in labels:
            recs = []
            for prompt in USER_PROMPTS[lab][: args.prompts]:
                t0 = time.perf_counter()
                opts = {"init": "noise"} if strength is None else {"init": "retrieval", "free_init_strength": strength}
                opts.update(extra)
                res = pipe.generate(prompt, length=length, seed=args.seed, num_samples=args.seeds,
                                    preset=args.preset, **opts)
                dt = (time.perf_counter() - t0) / args.seeds
                joints = res.joints.astype(np.float64)
                div = [np.linalg.norm(_local(joints[a]) - _local(joints[b]), axis=-1).mean()
                       for a in range(len(joints)) for b in range(a + 1, len(joints))]
                for i, j in enumerate(joints):
                    rec = {"prompt": prompt, "passed": bool(run_probe(lab, j).passed),
                           "acc": float(mean_acceleration(j)[0]), "cv": float(bone_length_cv(j)[0]),
                           "skate": float(foot_skating_ratio(j[None])[0]), "s": dt}
                    if strength is not None:
                        used = res.settings["retrieved"][i]
                        src = pipe.retrieval_bank
                        idx = src.clip_ids.index(used["clip"])
                        clip = src.joints(idx, used["mirrored"])
                        if used["window"].startswith("frames"):
                            a = int(used["window"].split()[1].split("..")[0])
                            clip = clip[a:a + length]
                            if len(clip) == length:
                                rec["novelty_m"] = float(np.linalg.norm(_local(j) - _local(clip), axis=-1).mean())
                    recs.append(rec)
                recs[-1]["diversity_m"] = float(np.mean(div)) if div else None
            acc = float(np.mean([r["acc"] for r in recs]))
            per_label[lab] = {
                "probe_pass": float(np.mean([r["passed"] for r in recs])),
                "acc": acc, "acc_ratio_vs_real": acc / real_acc[lab] if lab in real_acc else None,
                "skating": float(np.mean([r["skate"] for r in recs])),
                "bone_cv": float(np.mean([r["cv"] for r in recs])),
                "diversity_m": float(np.mean([r["diversity_m"] for r in recs if r.get("diversity_m") is not None])),
                "novelty_m": (float(np.mean([r["novelty_m"] for r in recs if "novelty_m" in r]))
                              if any("novelty_m" in r for r in recs) else None),
                "s_per_sample": float(np.mean([r["s"] for r in recs])),
            }
            print(name, lab, json.dumps({k: (round(v, 3) if isinstance(v, float) else v)
                                         for k, v in per_label[lab].items()}), flush=True)
        ratios = [v["acc_ratio_vs_real"] for v in per_label.values() if v["acc_ratio_vs_real"] is not None]
        rows.append({"setting": name, "labels": per_label,
                     "probe_pass": float(np.mean([v["probe_pass"] for v in per_label.values()])),
                     "min_label_probe_pass": float(min(v["probe_pass"] for v in per_label.values())),
                     # either way: a motion that barely moves is as far from real as one that jitters
                     "acc_within_1.3x_share": float(np.mean([1 / 1.3 <= r <= 1.3 for r in ratios])),
                     "median_acc_ratio": float(np.median(ratios)),
                     "skating": float(np.mean([v["skating"] for v in per_label.values()])),
                     "bone_cv": float(np.mean([v["bone_cv"] for v in per_label.values()])),
                     "diversity_m": float(np.mean([v["diversity_m"] for v in per_label.values()])),
                     "novelty_m": (float(np.mean([v["novelty_m"] for v in per_label.values() if v["novelty_m"]]))
                                   if strength is not None else None),
                     "s_per_sample": float(np.mean([v["s_per_sample"] for v in per_label.values()]))})
    from omni.sampling import DEFAULT_FREE_INIT_STRENGTH

    return {"checkpoint": args.checkpoint, "preset": args.preset, "seconds": args.seconds, "seeds": args.seeds,
            "free_init_strength_default": DEFAULT_FREE_INIT_STRENGTH,
            "prompts_per_label": args.prompts, "real_acceleration": real_acc, "rows": rows,
            "kind_accuracy": kind_accuracy(pipe, args.data)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="omni/weights/default")
    ap.add_argument("--data", type=Path, default=Path("data/omni_mocap"))
    ap.add_argument("--labels", default=DEFAULT_LABELS)
    ap.add_argument("--strengths", default="0.2,0.3,0.5,0.7",
                    help="free_init_strength values (the prompts have no control)")
    ap.add_argument("--lowpass-off", type=float, default=None, metavar="S",
                    help="also retrieval@S with the preset's polish low-pass switched off")
    ap.add_argument("--gait-legs-off", type=float, default=None, metavar="S",
                    help="also run retrieval@S with gait_legs off (the network's own legs for walks and runs)")
    ap.add_argument("--edit-off", type=float, default=None, metavar="S",
                    help="also run retrieval@S with free_edit_hz None (the network's whole output, no clip detail kept)")
    ap.add_argument("--samplers", default="", metavar="LIST",
                    help="also rows with these samplers (e.g. ddim20,ddpm20) instead of the preset's")
    ap.add_argument("--sampler-strengths", default="0.2", help="the strengths of the --samplers rows")
    ap.add_argument("--preset", default="default")
    ap.add_argument("--prompts", type=int, default=2, help="user prompts per label")
    ap.add_argument("--seeds", type=int, default=2, help="samples per prompt")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    report = {"command": "python benchmarks/retrieval.py " + " ".join(sys.argv[1:]), **run(args)}
    for r in report["rows"]:
        print(f"{r['setting']:14s} probes {r['probe_pass']:.2f} (min {r['min_label_probe_pass']:.2f})  "
              f"acc within 1.3x real {r['acc_within_1.3x_share']:.2f}  skating {r['skating']:.3f}  "
              f"bone CV {r['bone_cv']:.3f}  diversity {r['diversity_m']:.3f} m  "
              f"novelty {r['novelty_m'] if r['novelty_m'] is None else round(r['novelty_m'], 3)}  "
              f"{r['s_per_sample']:.2f} s/sample")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
