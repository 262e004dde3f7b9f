"""Markdown for the quality report (``omni.eval.quality``): every number comes from its JSON."""
from __future__ import annotations

from typing import Any

from .quality import CONTROL_KEYS
from .realism import REALISM_HEADERS, REALISM_KEYS

CONTROL_HEADERS = {
    "error_mean_cm": "key err cm", "error_max_cm": "max err cm", "keyframe_spike_share": "keys spiking",
    "max_keyframe_accel_cm": "max 2nd diff at key cm", "neighbor_error_cm": "err ±1 cm (p95)",
    "neighbor_excess_share": "±1 beyond allowance", "neighbor2_error_cm": "err ±2 cm (p95)",
    "bone_jump_cm": "bone jump near keys cm", "bone_cv_pct": "bone CV %", "speed_spike_share": "speed spikes",
    "accel_m_s2": "accel m/s²", "skating": "skating",
}
SHARE_KEYS = {"keyframe_spike_share", "neighbor_excess_share", "speed_spike_share", "penetration_share",
              "float_share", "glide_share"}


def _num(v: Any, key: str = "") -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if key in SHARE_KEYS:
        return f"{100 * v:.1f} %"
    v = float(v)
    if v != v:
        return "nan"
    return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}" if abs(v) < 1000 else f"{v:.0f}"


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.0f} %"


def pass_interval(rate: float, n: int, z: float = 1.645) -> tuple[float, float]:
    """The 90 % Wilson interval of a pass rate measured on ``n`` samples: a label's 62 % on 8
    samples (5 of 8) is anything from 35 to 84 %, so a per-label target is read against it."""
    if n <= 0:
        return 0.0, 1.0
    k = rate * n
    centre = (k + z * z / 2) / (n + z * z)
    half = z * (k * (n - k) / n + z * z / 4) ** 0.5 / (n + z * z)
    return max(0.0, centre - half), min(1.0, centre + half)


def _samples_and_interval(rate: float, n: int) -> str:
    lo, hi = pass_interval(rate, n)
    return f"{n}; 90 %: {100 * lo:.0f}–{100 * hi:.0f} %"


def _table(headers: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)] + ["| " + " | ".join(r) + " |"
                                                                               for r in rows]


def to_markdown(result: dict[str, Any], png: str | None = "quality.png") -> str:
    s = result["summary"]
    cfg = result["config"]
    lines = [f"# Quality report: {result.get('checkpoint')}", ""]
    if result.get("command"):
        lines += ["Command:", "", f"    {result['command']}", ""]
    opts = ", ".join(f"{k}={v}" for k, v in result["settings"]["options"].items()) or "none"
    t = result["timing"]
    lines += [f"Data: `{result['data']}` (test split). Preset `{cfg['preset']}`"
              + (f", {cfg['steps']} steps" if cfg.get("steps") else "") + f"; extra options: {opts}; seed "
              f"{cfg['seed']}. {t['generated_samples']} samples generated in {t['total_s']:.0f} s "
              f"({t['generation_s_per_sample']:.2f} s per sample).", ""]
    ident = result.get("checkpoint_identity") or {}
    if ident.get("model_sha256"):
        lines += [f"Weights: `{ident['path']}/model.safetensors` sha256 {ident['model_sha256']}…, "
                  f"{ident.get('trained_steps') or '?'} training steps, retrieval bank "
                  f"{'yes' if ident.get('retrieval_bank') else 'no'}.", ""]
    if result.get("machine"):
        lines += [result["machine"], ""]
    if result.get("code_version"):
        lines += [f"Code: {result['code_version']}.", ""]
    for kind, gs in (result.get("generation_settings") or {}).items():
        g = gs.get("guidance") or {}
        spike_free = {k: g[k] for k in ("smooth_frames", "bone_weight", "despike_frames", "polish_iters") if g.get(k)}
        lines += [f"Generation ({'text only' if kind == 'text' else 'with control'}): sampler {gs.get('sampler')}, "
                  f"{gs.get('steps')} steps, CFG {gs.get('cfg_scale')}, init {gs.get('init', 'noise')}, foot cleanup "
                  f"{'on' if gs.get('foot_cleanup') else 'off'}"
                  + (f"; guidance {g.get('rule')} (tol {g.get('tol')} m"
                     + "".join(f", {k} {v}" for k, v in spike_free.items()) + ")" if g else "; no spatial guidance")
                  + ".", ""]
    worst = s.get("prompt_pass_rate_worst_label")
    lines += ["## Summary", ""]
    rows = [["prompt probes passed (all user-prompt samples)", _pct(s["prompt_pass_rate"]),
             f"real clips: {_pct(s['real_pass_rate_label_mean'])} (label mean)"],
            ["worst label", f"{worst[1]}: {_pct(worst[0])}" if worst else "–",
             f"{_samples_and_interval(worst[0], result['probes'][worst[1]]['num_generated'])}"
             if worst and worst[1] in result["probes"] else ""],
            *([["worst label on real clips of every style", f"{real_worst[1]}: {_pct(real_worst[0])}",
                "the probes' own reach (section 1)"]] if (real_worst := s.get("real_every_style_pass_rate_worst_label"))
              else []),
            *([[f"prompt probes passed at the studio's default length ({s['default_length_frames']} frames)",
                _pct(s["prompt_pass_rate_default_length"]), "every label at that length"]]
              if s.get("prompt_pass_rate_default_length") is not None else []),
            ["labels whose mean acceleration is within 1.3× of real (either way)",
             f"{s['labels_within_1_3x_real_accel']} of {s.get('labels_compared', len(result['realism']))}",
             f"median ratio generated / real {_num(s['accel_ratio_median'])}×"],
            *([["... within 1.3× of every real clip of the label (all splits and styles)",
                f"{s['labels_within_1_3x_every_style_accel']} of {s['labels_compared_every_style']}",
                "a label's test takes are few and of 2 styles (section 2)"]]
              if s.get("labels_compared_every_style") else []),
            ["foot skating (label mean)", _num(s["skating_generated"]), f"real: {_num(s.get('skating_real'))}"],
            ["foot skating with the studio's foot cleanup", _num(s.get("skating_generated_cleaned")), ""],
            ["frames gliding (body travels, no foot still; label mean)", _num(s.get("glide_generated"), "glide_share"),
             f"real: {_num(s.get('glide_real'), 'glide_share')}; with the cleanup: "
             f"{_num(s.get('glide_generated_cleaned'), 'glide_share')}"],
            ["largest bone-length CV of any sample", f"{_num(s['bone_cv_pct_generated_max'])} %",
             f"real: {_num(s.get('bone_cv_pct_real_max'))} %"]]
    if "control_error_mean_cm" in s:
        rows += [["control: keyframe error (mean over settings)", f"{_num(s['control_error_mean_cm'])} cm", ""],
                 ["control: keyframes whose second difference spikes", _num(s["control_keyframe_spike_share"],
                                                                            "keyframe_spike_share"), ""]]
    if "fid" in s:
        rows += [["FID (text-only, test captions)", _num(s["fid"]), f"real: {_num(s['fid_real'])}"],
                 ["R@3 (pool of 32)", _num(s["r_top3"]), f"real: {_num(s['r_top3_real'])}"]]
    lines += _table(["measure", "generated", "reference"], rows) + [""]

    # 1. prompt following
    lines += ["## 1. Prompt following (kinematic probes on user-style prompts)", "",
              f"Each label: {len(next(iter(result['probes'].values()))['prompts']) if result['probes'] else 0} "
              f"hand-written prompts × {cfg['prompt_seeds']} seeds, generated at the median length of the label's "
              "real clips. *Real* is the probe's pass rate on the label's real clips (its calibration, "
              "≥ 90 % by design); *real, every style*: on every clip of the label, all splits and styles (a "
              "style asked for by a prompt, \"a woman waves bye-bye\", can be one the probe fails on real "
              "takes too); *noise / jitter / frozen* are its pass rates on decoded feature noise, a "
              "standing pose with 5 cm jitter and the real clips frozen on their first / middle frame (0 % by "
              "design). *Generated*: the pass rate, the number of samples and its 90 % Wilson interval.", ""]
    rows = []
    for lab, p in result["probes"].items():
        adv = p["adversary_pass_rate"] or {}
        fails = "; ".join(f"{c} ({n})" for c, n in p["most_failed"]) or "–"
        every = p.get("real_every_style_pass_rate")
        rows.append([lab, p["summary"], f"{_pct(p['real_pass_rate'])} ({p['num_real']} {p['real_split'] or ''})",
                     _pct(every) if every is not None else "–",
                     "/".join(_pct(adv.get(k)) for k in ("noise", "jitter", "frozen_start", "frozen_middle")),
                     f"**{_pct(p['generated_pass_rate'])}** "
                     f"({_samples_and_interval(p['generated_pass_rate'], p['num_generated'])})",
                     _pct(p.get("default_length_pass_rate")), fails])
    lines += _table(["label", "probe", "real", "real, every style", "noise/jitter/frozen", "generated",
                     "at default length", "most failed criteria"], rows)
    lines += ["", "Criteria per probe (all must hold; features in `omni/eval/probes.py`):", ""]
    for lab, p in result["probes"].items():
        lines.append(f"- `{lab}`: " + ", ".join(f"`{c}`" for c in p["criteria"]))
    lines += [""]

    # 2. realism
    lines += ["## 2. Realism vs real clips of the same label", "",
              "Each cell: generated / real (means over the label's samples and real clips). "
              "Foot alternation only for locomotion labels. *accel, every style*: generated over the mean of "
              "every clip of the label, all splits (its count in brackets): a Bandai label's few test takes "
              "are 2 of its styles (byebye's are chimpira and feminine, calmer than its other takes), and the "
              "prompts name none.", ""]
    rows = []
    for lab, r in result["realism"].items():
        g, re = r["generated"], r["real"] or {}
        cells = []
        for k in REALISM_KEYS:
            if k == "contact_alternations_per_s" and not r["locomotion"]:
                cells.append("·")
                continue
            cells.append(f"{_num(g.get(k), k)} / {_num(re.get(k), k)}")
        every = r.get("real_every_style")
        cells.append(f"{_num(g.get('accel_m_s2'), 'accel_m_s2')} / {_num(every['accel_m_s2'], 'accel_m_s2')} "
                     f"({every['num_clips']})" if every and g.get("accel_m_s2") is not None else "–")
        rows.append([lab] + cells)
    lines += _table(["label"] + [REALISM_HEADERS[k] for k in REALISM_KEYS] + ["accel, every style"], rows) + [""]
    lines += ["With the studio's foot cleanup (`foot_cleanup=True`: planted feet locked by leg IK and, "
              "without a control, the body carried over them), on the same samples: generated / real.", ""]
    rows = []
    for lab, r in result["realism"].items():
        g, re = r.get("generated_cleaned") or {}, r["real"] or {}
        rows.append([lab] + [f"{_num(g.get(k), k)} / {_num(re.get(k), k)}" for k in ("skating", "glide_share",
                                                                                   "accel_m_s2")])
    lines += _table(["label", "skating", "gliding", "accel m/s²"], rows) + [""]

    # 3. control
    if result["control"]:
        lines += ["## 3. Control without teleports", "",
                  "Controls cut from real test clips (their caption as the prompt): `sparse_k` = k keyframes of "
                  "one joint, `dense_p` = p % of its frames, `inbetween` = the six joints at the first and last "
                  "frame; the joint cycles over pelvis, feet, head and wrists. A keyframe *spikes* when the "
                  "controlled joint's second difference there exceeds max(3 cm, 1.5 × its real p95); *±1 beyond "
                  "allowance* counts neighbours further from the target than the joint's real p95 per-frame "
                  "travel + 2 cm. Each setting: generated, then the real clip under the same control. "
                  "In-betweening keys sit on the first and last frame, where a second difference is undefined: "
                  "there the error at ±1 / ±2 frames and the bone jump show whether the pose snaps in.", ""]
        rows = []
        for name, c in result["control"].items():
            for kind in ("generated", "real"):
                rows.append([name if kind == "generated" else "", kind, str(c["num_samples"])]
                            + [_num(c[kind].get(k), k) for k in CONTROL_KEYS])
        lines += _table(["setting", "", "N"] + [CONTROL_HEADERS[k] for k in CONTROL_KEYS], rows) + [""]

    # 4. evaluator
    ev = result.get("evaluator")
    lines += ["## 4. Text–motion evaluator (FID, R-precision, diversity)", ""]
    if ev:
        lines += [f"{ev['num_samples']} text-only samples of test captions at their clips' lengths; FID against "
                  f"all {ev['reference_motions']} test motions; R-precision and matching score in pools of "
                  f"{ev['pool']} (each caption against 31 other motions, {ev['r_precision_pools']} pools); "
                  "*real* = the real motions of the same items.", ""]
        keys = ("fid", "r_top1", "r_top2", "r_top3", "matching", "diversity")
        heads = ["FID ↓", "R@1 ↑", "R@2 ↑", "R@3 ↑", "matching ↓", "diversity →"]
        lines += _table([""] + heads, [[k] + [_num(ev[k][m]) for m in keys] for k in ("generated", "real")]) + [""]
    else:
        lines += ["Not measured: no evaluator was given (`--evaluator DIR`, from `python -m omni train-evaluator`).",
                  ""]
    if png:
        lines += ["## Figure", "", f"![controlled trajectories and filmstrips]({png})", "",
                  "Top: one control example per column — the controlled joint's path from above (purple: "
                  "generated, dashed: the real clip the control was cut from, dots: targets), and below it the "
                  "offset from the target around the keyframe with the largest second difference, per constrained "
                  "axis (a teleport is a V that touches zero only at the key). Bottom: stick figures of a generated "
                  "sample (blue, its user prompt above) and of a typical real clip (grey) of the same label, evenly "
                  "spaced in time and re-centred on the pelvis.", ""]
    return "\n".join(lines) + "\n"
