"""Write docs/RESULTS.md and README's results block from the benchmark JSON files (no number typed by hand).

    PYTHONPATH=. .venv/bin/python scripts/make_results.py

Reads docs/results/{bench_sampling,control_quality,retrieval,training_curve,cfg_scale,variations,results}.json and
docs/results/quality/quality.json when present; a missing file leaves its section out and says so.
Each section names the command that produced its JSON, so every table can be reproduced.
"""
from __future__ import annotations

import json
import re
import statistics
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
README_BEGIN, README_END = "<!-- results:begin (scripts/make_results.py) -->", "<!-- results:end -->"


def _load(name: str) -> dict | None:
    path = (ROOT / name) if name.startswith("benchmarks/") else RESULTS / name
    return json.loads(path.read_text()) if path.is_file() else None


def _f(v, digits: int = 3, unit: str = "") -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return f"{v:.{digits}f}{unit}"
    return str(v)


def _header(*columns: str) -> list[str]:
    """A markdown table's header row and its separator, one ``---`` per column."""
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def speed_section(d: dict) -> list[str]:
    out = ["## Speed and keyframe accuracy per preset", "",
           f"`.venv/bin/python benchmarks/bench_sampling.py --checkpoint omni/weights/default --threads {d['threads']} "
           f"--presets {','.join(r['preset'] for r in d['rows'])} --out docs/results/bench_sampling.json` ({d['control']}; "
           f"{d['threads']} torch threads; weights `{d['weights']}`; the median of {d.get('repeats', 1)} runs, "
           "measured on an otherwise idle machine).", "",
           *_header("preset", "sampler", "guidance", "start", "s / sample", "mean keyframe err (m)", "max err (m)",
                    "keyframes that spike", "bone CV", "guidance iterations")]
    for r in d["rows"]:
        out.append(f"| {r['preset']} | {r['sampler']} | {r['guidance']} | {r.get('init', '–')} | {_f(r['seconds'], 2)} | "
                   f"{_f(r['mean_error_m'], 4)} | {_f(r['max_error_m'], 4)} | {_f(r.get('keyframe_spike_share'), 2)} | "
                   f"{_f(r.get('bone_length_cv'), 3)} | {r['iterations']} |")
    return out + [""]


def control_section(d: dict) -> list[str]:
    settings = list(dict.fromkeys(r["setting"] for r in d["rows"]))
    out = ["## Control that moves the body, not one frame", "",
           "`.venv/bin/python benchmarks/control_quality.py --checkpoint omni/weights/default "
           f"--settings {','.join(settings)} --seeds " + str(d["seeds"]) + " --out docs/results/control_quality.json "
           "--png docs/results/control_quality.png` — `keyframes_only` is the first default (L-BFGS on the "
           "keyframe error alone), `no_route_legs` today's guidance without route legs, "
           "`default` today's (smooth correction, rigid bones near keys, despiking, polish; a path keyed every "
           "other frame is filled in; a route walked by a real walk keeps its legs; each step's correction "
           "starts from the last one's), `cold_start` today's with every step's correction started from zero, "
           "`default_cleanup` today's with the studio's foot cleanup on, `ddpm50` today's with the DDPM 50 "
           "sampler the default preset had until 2026-12-22 (it is DDIM 20 now), "
           "`lowpass_off` today's without the polish low-pass, `root_height_plain` today's with the "
           "root height as free to move as any other feature in the correction (L-BFGS lifts the whole body to "
           "reach a foot or wrist key). *pelvis rise* is the pelvis' highest point above its median height, "
           "*floating* the share of frames whose lowest foot joint is more than 5 cm above the floor. "
           "A keyframe *spikes* when the controlled joint's second difference there exceeds max(3 cm, 1.5 × its "
           "95th percentile in real clips); *neighbour error* is the 95th percentile distance from the target one "
           "frame before / after a keyframe; *foot alt./s* how often the supporting foot changes sides (a real "
           "walk ≈ 2, a glide 0); *skating* is the official ratio (a toe below 5 cm moving faster than 0.5 m/s, "
           "so a low swing foot counts too).", "",
           *_header("scenario", "setting", "mean err (m)", "max err (m)", "keyframes that spike",
                    "max accel at key (m)", "neighbour err (m)", "bone CV", "mean accel (m/s²)", "skating",
                    "foot alt./s", "pelvis rise (m)", "floating", "s / sample")]
    for r in d["rows"]:
        out.append(f"| {r['scenario']} | {r['setting']} | {_f(r['mean_error_m'], 4)} | {_f(r['max_error_m'], 4)} | "
                   f"{_f(r['keyframe_spike_share'], 2)} | {_f(r['max_keyframe_accel_m'], 3)} | "
                   f"{_f(r['neighbor_error_m'], 3)} | {_f(r['bone_length_cv'], 3)} | {_f(r['mean_acceleration'], 2)} | "
                   f"{_f(r['foot_skating_ratio'], 2)} | {_f(r.get('contact_alternations_per_s'), 2)} | "
                   f"{_f(r.get('pelvis_rise_m'), 3)} | {_f(r.get('float_share'), 2)} | {_f(r['s_per_sample'], 2)} |")
    if (RESULTS / "control_quality.png").is_file():
        out += ["", "![controlled joints around their keyframes](results/control_quality.png)"]
    return out + [""]


def retrieval_section(d: dict) -> list[str]:
    command = d.get("command") or (f"python benchmarks/retrieval.py --checkpoint omni/weights/default --preset "
                                   f"{d['preset']} --prompts {d['prompts_per_label']} --seeds {d['seeds']} "
                                   "--out docs/results/retrieval.json")
    out = ["## Retrieval-augmented start vs pure noise", "",
           f"`.venv/bin/{command}` — the preset's own sampler unless a row names another; hand-written "
           f"user prompts ({d['prompts_per_label']} per label × {d['seeds']} seeds, {d['seconds']} s each), no control. "
           "*retrieval@s*: the bank clip noised to share *s* of the steps (`free_init_strength`"
           + (f", default {d['free_init_strength_default']:g}" if "free_init_strength_default" in d else "")
           + "). *novelty*: mean per-joint distance between a sample and the bank clip window it started from "
           "(0 would be a replay); *diversity*: mean pairwise distance between samples of one prompt.", "",
           *_header("start", "prompt probes passed", "worst label", "labels with accel within 1.3× of real", "skating",
                    "bone CV", "diversity (m)", "novelty (m)", "s / sample")]
    for r in d["rows"]:
        out.append(f"| {r['setting']} | {_f(r['probe_pass'], 2)} | {_f(r['min_label_probe_pass'], 2)} | "
                   f"{_f(r['acc_within_1.3x_share'], 2)} | {_f(r['skating'], 3)} | {_f(r['bone_cv'], 3)} | "
                   f"{_f(r['diversity_m'], 3)} | {_f(r['novelty_m'], 3)} | {_f(r['s_per_sample'], 2)} |")
    labels = list(d["rows"][0]["labels"])
    if d.get("kind_accuracy"):
        k = d["kind_accuracy"]
        out += ["", f"Which clip a prompt starts from (`kind_accuracy`: every user prompt of every label, two picks "
                f"each): a clip of the prompt's own label {_f(k['similarity_kind_side_and_style']['share'], 2)} of "
                f"the time, ranking by caption similarity plus the bank's kind classifier, with captions of the "
                f"other side than the prompt's side word ruled out and captions of a style the prompt does not "
                f"name ranked lower (the default); "
                f"{_f(k['similarity_kind_and_side']['share'], 2)} without the style words, "
                f"{_f(k['similarity_and_kind']['share'], 2)} without the side words too, "
                f"{_f(k['similarity_only']['share'], 2)} by similarity alone (left / right and forward / back swapped)."]
    out += ["", "Probe pass rate per label:", "", *_header("start", *labels)]
    for r in d["rows"]:
        out.append(f"| {r['setting']} | " + " | ".join(_f(r["labels"][lab]["probe_pass"], 2) for lab in labels) + " |")
    return out + [""]


def curve_section(d: dict) -> list[str]:
    levels = d["noise_levels"]
    out = ["## Quality against training steps", "",
           "`.venv/bin/python benchmarks/training_curve.py --checkpoints omni/weights/default,runs/v2_history/step_* "
           "--base-steps 3759 --out docs/results/training_curve.json --png docs/results/training_curve.png` — x0 MSE "
           "of denoising the same validation clips at fixed noise levels, and from pure noise (`fast`, no retrieval) "
           "the probe pass rate on user prompts of " + ", ".join(d["probe_labels"]) + ". Runs are appended "
           "(`--append`): each row was measured when its checkpoint was new, with that day's sampler, so the "
           "sampling columns of neighbouring rows compare the models only where the code stayed the same (the "
           "x0 MSE needs no sampler; the polish low-pass lowers the acceleration of every row from step 16,380 on).",
           "",
           *_header("checkpoint", "steps", *(f"x0 MSE t={t}" for t in levels), "probes passed", "mean accel (m/s²)",
                    "skating")]
    for r in d["rows"]:
        out.append(f"| {r['checkpoint']} | {r['steps']} | " +
                   " | ".join(_f(r["x0_mse"][str(t)] if str(t) in r["x0_mse"] else r["x0_mse"].get(t), 3)
                              for t in levels) +
                   f" | {_f(r['probe_pass'], 2)} | {_f(r['mean_acceleration'], 1)} | {_f(r['foot_skating'], 2)} |")
    if (RESULTS / "training_curve.png").is_file():
        out += ["", "![quality against training steps](results/training_curve.png)"]
    return out + [""]


def floor_section(d: dict) -> list[str]:
    """benchmarks/denoise_floor.py: the x0 prediction's acceleration over the real clip's, per label."""
    shown = ("10", "50")   # the last DDIM steps' noise levels (t=0 is near 1x everywhere, t=200 early)
    labels = list(d["rows"][0]["labels"]) if d["rows"] else []
    out = ["## The network's noise floor at low noise", "",
           "`.venv/bin/python benchmarks/denoise_floor.py --checkpoints " + ",".join(r["checkpoint"] for r in d["rows"])
           + f" --clips {d['clips']} --ensemble {d['ensemble']} --base-steps {d.get('base_steps', 0)} "
           "--out docs/results/denoise_floor.json` — real clips "
           "of each label noised to t and denoised in one pass (CFG "
           f"{d['cfg_scale']}, the label's words): the x0 prediction's mean joint acceleration over the clip's own "
           "(1 = the clip's). A sample started from a retrieved clip ends on such predictions, so a static pose "
           "comes out wobbling. The runs/ folders are training runs (their levers read from each run's "
           "training.json) and copies of earlier shipped models, kept beside the repository, not in it.", "",
           *_header("checkpoint", "steps", "its run's training levers", *(f"{lab} t={t}" for lab in labels
                                                                           for t in shown))]
    for r in d["rows"]:
        out.append(f"| {r['checkpoint']} | {r['trained_steps']} | {r.get('recipe') or '–'} | " + " | ".join(
            _f(r["labels"][lab][t]["accel_ratio"], 1) for lab in labels for t in shown) + " |")
    if d["ensemble"] > 1 and d["rows"]:
        r, t, k = d["rows"][0], shown[-1], d["ensemble"]
        one = {lab: r["labels"][lab][t]["accel_ratio"] for lab in labels}
        many = {lab: r["labels"][lab][f"{t}x{k}"]["accel_ratio"] for lab in labels}
        # a noise passed through falls as 1/sqrt(k) when k draws are averaged; a fixed error stays
        shrink = [(many[lab] - 1) / (one[lab] - 1) for lab in labels if one[lab] > 2]
        verdict = ""
        if shrink:
            m = statistics.median(shrink)
            verdict = (f" — where it is over 2x, the excess shrinks to {m:.2f} of itself (1/√{k} = {k ** -0.5:.2f}): "
                       + ("noise from the input passed through, not a fixed error of the network's."
                          if abs(m - k ** -0.5) < 0.15 else "not the 1/√k of a noise passed through."))
        out += ["", f"Averaging {k} noise draws at t={t} ({r['checkpoint']}): " + ", ".join(
            f"{lab} {_f(one[lab], 1)} -> {_f(many[lab], 1)}" for lab in labels) + verdict]
    return out + [""]


def sweep_section(d: dict) -> list[str]:
    out = ["## Sampling from pure noise: steps, sampler, CFG", "",
           "`.venv/bin/python benchmarks/sampler_sweep.py --checkpoint omni/weights/default --seeds "
           f"{d['seeds']} --out docs/results/sampler_sweep.json` — no control, no retrieval, default guidance.", "",
           *_header("setting", "prompt probes passed", "mean accel (m/s²; real ≈ 3.8)", "skating", "s / sample")]
    out += [f"| {r['setting']} | {_f(r['probe_pass'], 2)} | {_f(r['mean_acceleration'], 1)} | "
            f"{_f(r['foot_skating'], 2)} | {_f(r['s_per_sample'], 2)} |" for r in d["rows"]]
    return out + [""]


def variations_section(d: dict) -> list[str]:
    """benchmarks/variations.py: how different the studio's variations of one prompt are."""
    s = d["summary"]
    out = ["## Variations of one prompt", "",
           f"`.venv/bin/python {d['command'].removeprefix('python ')}` — every user prompt of every label, "
           f"{d['variations']} variations of one request ({d['seconds']:g} s, no control, preset `{d['preset']}`): "
           "the retrieval starts they took, their mean pairwise distance per joint (from the first frame's pelvis "
           f"on the floor), the share of pairs closer than {d['same_m'] * 100:g} cm (one motion twice to a viewer) "
           f"and the probes. Over {s['prompts']} prompts: {_f(s['distinct_starts'], 2)} distinct starts of "
           f"{d['variations']}, {_f(100 * s['one_start_share'], 0)} % of prompts with one start only, diversity "
           f"{_f(s['diversity_m'], 3)} m, near copies {_f(s['near_copies'], 2)}, probes {_f(s['probe_pass'], 2)}, "
           f"{_f(s['from_start_m'], 3)} m per joint from the real clips they started from (*from start*: 0 "
           "would be a replay; a text-only sample is its clip re-made at a fifth of the noise, so short "
           "gestures stay within millimetres of it), and their mean joint acceleration "
           f"{_f(s['accel_vs_start'], 2)}× their starts' (*accel / start's*: they move as the real clips they "
           "came from, so where the quality report finds a label's acceleration off its real test takes', its "
           "starts are off them as much: plain-style clips beside two styled test takes).", "",
           *_header("label", "distinct starts", "diversity (m)", "near copies", "probes", "from start (m)",
                    "accel / start's")]
    out += [f"| {lab} | {_f(v['distinct_starts'], 2)} | {_f(v['diversity_m'], 3)} | {_f(v['near_copies'], 2)} | "
            f"{_f(v['probe_pass'], 2)} | {_f(v['from_start_m'], 3)} | {_f(v['accel_vs_start'], 2)} |"
            for lab, v in d["labels"].items()]
    return out + [""]


def kept_legs_section(d: dict) -> list[str]:
    """benchmarks/kept_legs.py: standing (``still_legs``) or gait (``gait_legs``) labels, the
    start's legs kept or the network's."""
    still = d["legs"] == "still"
    title = ("## Standing prompts: the start's still legs or the network's" if still else
             "## Walking and running prompts: the start's stepping legs or the network's")
    what = ("the labels whose real clips stand in place" if still else "the gait labels (walks, runs, turns)")
    out = [title, "", f"`.venv/bin/python {d['command'].removeprefix('python ')}` — {what}, "
           f"{d['prompts_per_label']} user prompts × {d['seeds']} seeds each, no control, preset `{d['preset']}`; "
           f"`{d['option']}` off → on (the default). *accel ratio*: the whole body's mean joint acceleration over "
           "the real clips' (1 = real); *legs*: the knees', ankles' and feet's (m/s²); "
           + ("*feet creep*: how far a foot joint gets from where it starts (m); " if still else
              "*skating*: the official ratio; *foot alt./s*: how often the supporting foot changes sides; ")
           + "*from start*: the mean joint distance from the bank clip the sample started from (m; 0 = a replay).", ""]
    cols = (("feet_creep_m", "feet creep m", 3),) if still else (("skating", "skating", 3),
                                                                   ("alternations_per_s", "foot alt./s", 2))
    out += _header("label", "probes passed", "accel ratio", "legs m/s² (real)", *[c[1] + " (real)" for c in cols],
                   "from start m")

    def cells(a: dict, b: dict, real: dict) -> str:
        return " | ".join([f"{_f(a['probe_pass'], 2)} → {_f(b['probe_pass'], 2)}",
                           f"{_f(a['accel_ratio'], 2)} → {_f(b['accel_ratio'], 2)}",
                           f"{_f(a['legs_accel_m_s2'], 2)} → {_f(b['legs_accel_m_s2'], 2)} ({_f(real['legs_accel_m_s2'], 2)})",
                           *[f"{_f(a[k], n)} → {_f(b[k], n)} ({_f(real[k], n)})" for k, _, n in cols],
                           f"{_f(a['from_start_m'], 3)} → {_f(b['from_start_m'], 3)}"])
    for lab, r in d["labels"].items():
        out.append(f"| {lab} | {cells(r['network_legs'], r['kept_legs'], r['real'])} |")
    m = d["mean"]
    out.append(f"| **mean** | {cells(m['network_legs'], m['kept_legs'], m['real'])} |")
    return out + [""]


def cfg_section(d: dict) -> list[str]:
    seeds = d["fid_seeds"]
    out = ["## Classifier-free guidance scale of a retrieval start", "",
           f"`.venv/bin/python benchmarks/cfg_scale.py --checkpoint omni/weights/default --scales "
           f"{','.join(str(r['cfg_scale']) for r in d['rows'])} --out docs/results/cfg_scale.json` — preset "
           f"`{d['preset']}` with `cfg_scale` overridden, no control: the quality report's prompt probes (4 user "
           f"prompts × {d['prompt_seeds']} seeds a label), acceleration within 1.3× of real (test takes / every take "
           f"of the label), skating, and FID / R@3 on {d['num_samples']} test captions for each caption draw "
           f"(seeds {', '.join(map(str, seeds))}; FID moves with the captions drawn, so each draw's real FID is given).",
           "", *_header("cfg scale", "probes passed", "worst label", "accel within 1.3× (test / every take)",
                        "skating", *[f"FID seed {s} (real)" for s in seeds], "R@3 seed 0")]
    for r in d["rows"]:
        worst = r["prompt_pass_rate_worst_label"]
        out.append(f"| {_f(r['cfg_scale'], 1)} | {_f(r['prompt_pass_rate'], 3)} | {worst[1]} {_f(worst[0], 2)} | "
                   f"{r['labels_within_1_3x_real_accel']} / {r['labels_within_1_3x_every_style_accel']} of "
                   f"{r['labels_compared']} | {_f(r['skating_generated'], 3)} | "
                   + " | ".join(f"{_f(f['fid'], 3)} ({_f(f['fid_real'], 3)})" for f in r["fid"])
                   + f" | {_f(r['fid'][0]['r_top3'], 3)} |")
    labels = list(d["rows"][0]["labels"])
    out += ["", "Probe pass rate per label:", "", *_header("cfg scale", *labels)]
    out += [f"| {_f(r['cfg_scale'], 1)} | " + " | ".join(_f(r["labels"][lab], 2) for lab in labels) + " |"
            for r in d["rows"]]
    return out + [""]


def load_section(d: dict) -> list[str]:
    out = ["## Many users at once", "", f"`{d['command']}` (machine load average before: "
           f"{d.get('load_average_before')}). Lost must be 0; every completed job's GLB is validated.", "",
           *_header("concurrency", "users", "submitted", "completed", "cancelled", "disconnected", "failed", "lost",
                    "latency p50 / p95 (s)", "queue wait p50 / p95 (s)", "peak server memory (MB)")]
    out += [f"| {r['concurrency']} | {r['users']} | {r['submitted']} | {r['completed']} | {r['cancelled']} | "
            f"{r['disconnected']} | {r['failed']} | {r['lost']} | {_f(r['latency_p50_s'], 1)} / {_f(r['latency_p95_s'], 1)} | "
            f"{_f(r['queue_wait_p50_s'], 1)} / {_f(r['queue_wait_p95_s'], 1)} | {_f(r['server_peak_rss_mb'], 0)} |"
            for r in d["runs"]]
    return out + [""]


def fuzz_section(d: dict) -> list[str]:
    out = ["## Fuzzing the control parsers", "", f"`{d['command']}`: only clear `ValueError`s are allowed.", "",
           *_header("parser", "cases", "accepted", "clear errors", "crashes", "hangs", "over memory")]
    out += [f"| {name} | {p['cases']} | {p['accepted']} | {p['value_errors']} | {p['crashes']} | {p['hangs']} | "
            f"{p['over_memory']} |" for name, p in d["parsers"].items()]
    return out + [""]


def fuzz_uploads_section(d: dict) -> list[str]:
    out = ["## Fuzzing the upload parsers (BVH, motion .npy, scene meshes)", "",
           f"`{d['command']}` ({d['real_takes']} real takes of ../shared/mocap among the seeds; "
           f"{d['time_limit_s']:g} s and {d['mem_limit_mb']:g} MB of new allocations allowed per input): only "
           "`ValueError`s naming the file are allowed, and none may show a server path.", "",
           *_header("parser", "cases", "accepted", "clear errors", "crashes", "hangs", "over memory",
                    "unnamed / leaking", "slowest (s)", "most memory (MB)")]
    out += [f"| {name} | {p['cases']} | {p['accepted']} | {p['value_errors']} | {p['crashes']} | {p['hangs']} | "
            f"{p['over_memory']} | {p['unnamed_errors'] + p['leaks']} | {p['max_seconds']:.2f} | {p['max_mb']:.0f} |"
            for name, p in d["parsers"].items()]
    return out + [""]


def bad_inputs_section(d: dict) -> list[str]:
    out = ["## Bad inputs through the API and the page", "",
           f"`{d['command']}`: hand-written hostile inputs to every endpoint and to the page's fields; a clear "
           "error names the field or file and shows no traceback or server path.", "",
           *_header("where", "tried", "clear errors", "unclear")]
    out += [f"| {w} | {s['tried']} | {s['clear']} | {s['unclear']} |" for w, s in d["summary"].items()]
    out += [f"* unclear: {r['where']}, {r['input']}: {r['why']} (“{' '.join(r['message'].split())[:120]}”)"
            for r in d["inputs"] if not r["clear"]]
    return out + [""]


def table1_section(d: dict) -> list[str]:
    a, real = d["average"], d.get("real", {})
    return ["## Control accuracy, realism and text matching (the paper's Table 1 layout)", "",
            "`.venv/bin/python -m omni evaluate --checkpoint omni/weights/default --data data/omni_mocap "
            f"--evaluator runs/evaluator --out docs/results ...` ({a.get('num_samples')} samples: 6 joints × densities "
            "1, 2, 5 keys and 25 %, 100 %; default preset). Full table: [results/results.md](results/results.md).", "",
            "| | FID | R@3 | diversity | foot skating | Traj. err (50 cm) | Loc. err (50 cm) | Avg. err (m) | s / sample |",
            "|---|---|---|---|---|---|---|---|---|",
            f"| default model | {_f(a.get('fid'), 2)} | {_f(a.get('r_top3'), 3)} | {_f(a.get('diversity'), 2)} | "
            f"{_f(a.get('skating'), 3)} | {_f(a.get('traj_fail_50cm'), 4)} | {_f(a.get('kps_fail_50cm'), 5)} | "
            f"{_f(a.get('avg_err'), 4)} | {_f(a.get('sec_per_sample'), 2)} |",
            f"| real test motions | {_f(real.get('fid'), 2)} | {_f(real.get('r_top3'), 3)} | "
            f"{_f(real.get('diversity'), 2)} | {_f(real.get('skating'), 3)} | – | – | – | – |", ""]


def quality_section(d: dict) -> list[str]:
    lines = ["## Quality report (what a viewer sees)", "",
             "Produced by `python -m omni quality` — see [results/quality/quality.md](results/quality/quality.md) "
             "for the command, per-label tables and figures."]
    overall = d.get("overall") or d.get("summary") or {}
    if isinstance(overall, dict) and overall:
        flat = {k: v for k, v in overall.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
        if flat:
            lines += ["", *_header(*flat), "| " + " | ".join(_f(v, 3) for v in flat.values()) + " |"]
    return lines + [""]


def long_and_scene_lines(lm: dict | None, sc: dict | None) -> list[str]:
    """README lines: the default long-motion scheme's seams and the scene presets with and
    without their scene terms (benchmarks/long_motion.py, benchmarks/scene_constraints.py)."""
    out: list[str] = []
    if lm and "all_40" in lm.get("summary", {}):
        a = lm["summary"]["all_40"]
        out += ["", f"Long motions (30 s, three segments, {a['runs']} seeds, `{lm['preset']}`): acceleration near the "
                f"joins {_f(a['accel_ratio'], 2)}× inside (worst {_f(a['worst_accel_ratio'], 2)}×), foot skating "
                f"{_f(a['skating_ratio'], 2)}× (worst {_f(a['worst_skating_ratio'], 2)}×); {a['runs_within_target']}/"
                f"{a['runs']} runs within {lm['target_ratio']}×; keyframes within {_f(a['max_keyframe_error_m'] * 100, 1)} cm, "
                f"bone CV {_f(a['realism']['bone_cv_pct'], 2)} % "
                "([docs/results/long_motion.md](docs/results/long_motion.md))."]
    if sc and sc.get("scenes"):
        cm = lambda v: "–" if v is None else f"{v * 100:.1f}"  # noqa: E731
        out += ["", *_header(f"scene preset ({sc['seeds']} seeds; without → with the scene terms)",
                             "frames penetrating", "deepest cm", "contact error cm", "pelvis sink m/s", "bone CV %")]
        for name, d in sc["scenes"].items():
            a, b = d["without"], d["with"]
            out.append(f"| {name.removeprefix('scene_')} | {_f(a['frames_penetrating'], 1)} → {_f(b['frames_penetrating'], 1)} | "
                       f"{cm(a['max_depth_m'])} → {cm(b['max_depth_m'])} | {cm(a.get('contact_error_mean_m'))} → "
                       f"{cm(b.get('contact_error_mean_m'))} | {_f(a.get('pelvis_sink_m_s'), 2)} → {_f(b.get('pelvis_sink_m_s'), 2)} | "
                       f"{_f(a['realism']['bone_cv_pct'], 1)} → {_f(b['realism']['bone_cv_pct'], 1)} |")
    return out


def main() -> None:
    parts = ["# Results", "",
             "Generated by `scripts/make_results.py` from the JSON files in `docs/results/` (each section names the "
             "command that wrote its JSON). Measured on this project's 2-core CPU machine (no GPU), on the test "
             "split of our dataset (`python -m omni.data build --mocap ../shared/mocap --out data/omni_mocap`); "
             "HumanML3D and the official evaluator do not exist here, so nothing is comparable to the paper's "
             "tables. Timings were taken with other jobs sharing the two cores unless a section says otherwise.", ""]
    missing = []
    for name, fn in (("bench_sampling.json", speed_section), ("control_quality.json", control_section),
                     ("retrieval.json", retrieval_section), ("training_curve.json", curve_section),
                     ("denoise_floor.json", floor_section), ("still_legs.json", kept_legs_section),
                     ("gait_legs.json", kept_legs_section), ("variations.json", variations_section),
                     ("cfg_scale.json", cfg_section),
                     ("sampler_sweep.json", sweep_section),
                     ("benchmarks/results/load.json", load_section),
                     ("benchmarks/results/fuzz_control.json", fuzz_section),
                     ("benchmarks/results/fuzz_uploads.json", fuzz_uploads_section),
                     ("benchmarks/results/bad_inputs.json", bad_inputs_section),
                     ("results.json", table1_section), ("quality/quality.json", quality_section)):
        d = _load(name)
        if d is None:
            missing.append(name)
            continue
        parts += fn(d)
    others = [(n, t) for n, t in (("motion_uses.md", "Bring your own motion: follow, in-between, edit"),
                                   ("long_motion.md", "Long motions from a timeline: seams"),
                                   ("scene_constraints.md", "Scene and region constraints"))
              if (RESULTS / n).is_file()]
    if others:
        parts += ["## Other measurements", ""] + [f"* {t}: [results/{n}](results/{n})" for n, t in others] + [""]
    previous = [n for n in ("results.md", "ablations.md", "tradeoff.md") if (RESULTS / "previous" / n).is_file()]
    if previous:
        parts += ["## Previous default model (not rerun this round)", "",
                  "Measured on the previous default model (3,759 steps, pooled text, guidance without the "
                  "spike-free terms, start from noise): " + ", ".join(
                      f"[{n[:-3]}](results/previous/{n})" for n in previous) + ". These tables (Table 1 layout, "
                  "Table 3 ablations, the time/accuracy trade-off) describe that model and code, not today's.", ""]
    if missing:
        parts += ["Not measured in this round: " + ", ".join(missing) + ".", ""]
    (ROOT / "docs" / "RESULTS.md").write_text("\n".join(parts))

    readme = (ROOT / "README.md").read_text()
    block = [README_BEGIN, ""]
    sp, rt = _load("bench_sampling.json"), _load("retrieval.json")
    if sp:
        block += _header("preset", "s / 196-frame controlled sample", "mean keyframe error", "keyframes that spike",
                         "bone CV")
        block += [f"| `{r['preset']}` | {_f(r['seconds'], 2)} | {_f(r['mean_error_m'] * 100, 2)} cm | "
                  f"{_f(r.get('keyframe_spike_share'), 2)} | {_f(r.get('bone_length_cv'), 3)} |" for r in sp["rows"]]
    if rt:
        block += ["", *_header("start (no control, user prompts)", "prompt probes passed", "skating", "novelty (m)")]
        block += [f"| {r['setting']} | {_f(r['probe_pass'], 2)} | {_f(r['skating'], 3)} | {_f(r['novelty_m'], 3)} |"
                  for r in rt["rows"]]
    block += long_and_scene_lines(_load("long_motion.json"), _load("scene_constraints.json"))
    block += ["", "All tables, the commands that produce them and the training curve: "
              "[docs/RESULTS.md](docs/RESULTS.md).", "", README_END]
    pattern = re.compile(re.escape(README_BEGIN) + ".*?" + re.escape(README_END), re.S)
    if not pattern.search(readme):
        raise SystemExit(f"README.md has no {README_BEGIN} ... {README_END} block")
    (ROOT / "README.md").write_text(pattern.sub("\n".join(block), readme))
    print("wrote docs/RESULTS.md and README.md's results block" + (f"; missing: {missing}" if missing else ""))


if __name__ == "__main__":
    main()
