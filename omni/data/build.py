"""Build the training dataset from the real mocap in ``shared/mocap``, in the HumanML3D layout.

``python -m omni.data build --mocap ../shared/mocap --out DIR [--workers 2] [--limit N]`` writes

- ``new_joint_vecs/<id>.npy`` (T, 263) float32: ``joints_to_features`` of one clip of T+1 raw
  frames (each clip separately: retargeted, floored, re-origined, facing +z, as HumanML3D does);
- ``new_joints/<id>.npy`` (T, 22, 3) float32 = ``features_to_joints(new_joint_vecs/<id>.npy)``, so
  joints and features correspond frame for frame (HumanML3D's ``new_joints`` hold one frame more);
- ``texts/<id>.txt``: HumanML3D ``caption#word/POS ...#0.0#0.0`` lines (5 paraphrases per clip);
- ``train.txt / val.txt / test.txt``: split by **take** (a take's clips and their mirrored copies
  share one split), about 80/5/15, stratified by (dataset, content) so every content with at
  least 2 takes has a test take; deterministic given ``seed``;
- ``Mean.npy / Std.npy`` (HumanML3D per-group Std) and ``Mean_raw.npy / Std_raw.npy`` (66,) on
  the train split; ``meta.json`` (per clip: source, take, content, style, dataset, mirrored, start
  frame at 20 fps, length, split) and ``summary.json``.

Clips have 24..196 feature frames at 20 fps. A take of at most 197 raw frames is one clip; longer
takes are cut into 197-frame windows with a stride of 98 frames, the last one aligned to the end.
Each clip also gets a mirrored copy ``M<id>`` (left/right swapped in motion and captions). Takes
shorter than 25 raw frames (1.25 s) cannot give a 24-frame clip and are listed as *skipped*.
The folder is built in ``DIR.tmp`` and renamed at the end, so a failed build leaves no half folder.
"""
from __future__ import annotations

import importlib
import json
import multiprocessing as mp
import os
import random
import shutil
import time
import zlib
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from tqdm import tqdm

from omni.motion import skeleton as sk
from omni.motion.normalization import FeatureNorm, HintNorm, compute_feature_stats, compute_hint_stats
from omni.motion.representation import features_to_joints, joints_to_features, mirror_joints

from .captions import captions_for, humanml_text_line

WINDOW = sk.MAX_FRAMES + 1  # raw frames per clip: joints_to_features drops one
STRIDE = 98
CAPTIONS_PER_CLIP = 5
SPLIT_FRACTIONS = {"val": 0.05, "test": 0.15}


@dataclass(frozen=True)
class Take:
    """One source motion file and its labels."""

    index: int          # position in the sorted take list: the first 4 digits of its clip ids
    source: str         # path relative to the mocap root
    take: str           # file stem, e.g. dataset-2_wave-left-hand_active_001
    dataset: str        # dataset-1 | dataset-2 | cmu
    content: str        # Bandai content label, or the CMU description
    style: str | None   # Bandai style label; None for CMU
    split: str = "train"

    @property
    def group(self) -> str:
        return f"{self.dataset}/{self.content}"


# ----------------------------------------------------------------------------- discovery
def _read_labels(cfg: Path, name: str) -> list[str]:
    path = cfg / name
    if not path.is_file():
        raise ValueError(f"label file {path} not found")
    labels = [line.strip() for line in path.read_text().splitlines() if line.strip()]
    # "dataset-1_walk" -> "walk"
    return [lab.split("_", 1)[1] if lab.startswith("dataset-") and "_" in lab else lab for lab in labels]


def _bandai_takes(dataset_dir: Path, mocap: Path) -> list[dict[str, Any]]:
    contents = _read_labels(dataset_dir / "cfg", "content_label.txt")
    styles = _read_labels(dataset_dir / "cfg", "style_label.txt")
    out = []
    for bvh in sorted((dataset_dir / "data").glob("*.bvh.gz")):
        stem = bvh.name[: -len(".bvh.gz")]
        label_file = bvh.with_name(stem + ".json")
        if not label_file.is_file():
            raise ValueError(f"label file {label_file} is missing beside {bvh}")
        try:
            lab = json.loads(label_file.read_text())
            content, style = contents[int(lab["content"])], styles[int(lab["style"])]
        except (ValueError, KeyError, IndexError, TypeError) as exc:
            raise ValueError(f"{label_file}: bad label ({exc}); expected {{'content': i, 'style': j}}") from exc
        out.append(dict(source=str(bvh.relative_to(mocap)), take=stem, dataset=dataset_dir.name,
                        content=content, style=style))
    return out


def _cmu_takes(cmu: Path, mocap: Path) -> list[dict[str, Any]]:
    tsv = cmu / "descriptions.tsv"
    if not tsv.is_file():
        raise ValueError(f"CMU descriptions file {tsv} not found")
    desc: dict[str, str] = {}
    for n, line in enumerate(tsv.read_text().splitlines()[1:], start=2):
        if line.strip():
            parts = line.split("\t")
            if len(parts) < 2:
                raise ValueError(f"{tsv}:{n}: expected 'trial<TAB>description', got {line!r}")
            desc[parts[0].strip()] = parts[1].strip()
    out = []
    for bvh in sorted((cmu / "bvh").glob("*.bvh.gz")):
        stem = bvh.name[: -len(".bvh.gz")]
        if stem not in desc:
            raise ValueError(f"{bvh}: trial {stem} has no description in {tsv}")
        out.append(dict(source=str(bvh.relative_to(mocap)), take=f"cmu_{stem}", dataset="cmu",
                        content=desc[stem], style=None))
    return out


def discover_takes(mocap: str | Path) -> list[dict[str, Any]]:
    """Every labelled take under ``mocap`` (bandai/dataset-*/data, cmu/bvh), sorted by source."""
    mocap = Path(mocap)
    if not mocap.is_dir():
        raise ValueError(f"mocap folder {mocap} does not exist")
    takes: list[dict[str, Any]] = []
    for d in sorted((mocap / "bandai").glob("dataset-*")):
        takes += _bandai_takes(d, mocap)
    if (mocap / "cmu").is_dir():
        takes += _cmu_takes(mocap / "cmu", mocap)
    if not takes:
        raise ValueError(f"no takes found under {mocap} (expected bandai/dataset-*/data/*.bvh.gz or cmu/bvh/*.bvh.gz)")
    return sorted(takes, key=lambda t: t["source"])


def assign_splits(takes: Sequence[dict[str, Any]], seed: int = 0) -> list[str]:
    """Split per take, stratified by (dataset, content): ~5% val, ~15% test, the rest train.

    A group of n >= 2 takes gets at least one test take; a group of 1 take stays in train
    (the model should learn every content; its test metrics simply have no such take).
    """
    groups: dict[str, list[int]] = defaultdict(list)
    for i, t in enumerate(takes):
        groups[f"{t['dataset']}/{t['content']}"].append(i)
    splits = ["train"] * len(takes)
    for key in sorted(groups):
        idx = list(groups[key])
        random.Random(zlib.crc32(f"{seed}|{key}".encode())).shuffle(idx)
        n = len(idx)
        n_test = max(1, round(n * SPLIT_FRACTIONS["test"])) if n >= 2 else 0
        n_val = round(n * SPLIT_FRACTIONS["val"]) if n >= 4 else 0
        for i in idx[:n_test]:
            splits[i] = "test"
        for i in idx[n_test:n_test + n_val]:
            splits[i] = "val"
    return splits


def clip_windows(n_raw: int, window: int = WINDOW, stride: int = STRIDE) -> list[int]:
    """Start frames of the raw windows of a take with ``n_raw`` frames (tail aligned to the end)."""
    if n_raw <= window:
        return [0]
    starts = list(range(0, n_raw - window + 1, stride))
    if starts[-1] != n_raw - window:
        starts.append(n_raw - window)
    return starts


# ----------------------------------------------------------------------------- one take
def _bvh_loader() -> Callable[..., np.ndarray]:
    # the contract names omni.io.bvh; the BVH engineer placed the retargeting in bvh_retarget
    for name in ("omni.io.bvh", "omni.io.bvh_retarget"):
        try:
            fn = getattr(importlib.import_module(name), "load_bvh_joints", None)
        except ImportError:
            fn = None
        if fn is not None:
            return fn
    raise ValueError("load_bvh_joints not found in omni.io.bvh or omni.io.bvh_retarget")


def _write_clip(out: Path, clip_id: str, joints: np.ndarray, captions: list[str]) -> int:
    feats = joints_to_features(joints)
    if not np.isfinite(feats).all():
        raise ValueError(f"clip {clip_id}: features contain NaN or inf")
    new_joints = features_to_joints(feats).astype(np.float32)
    np.save(out / "new_joint_vecs" / f"{clip_id}.npy", feats.astype(np.float32))
    np.save(out / "new_joints" / f"{clip_id}.npy", new_joints)
    (out / "texts" / f"{clip_id}.txt").write_text("\n".join(humanml_text_line(c) for c in captions) + "\n")
    return int(feats.shape[0])


def process_take(args: tuple[Take, str, str, int]) -> dict[str, Any]:
    """Load one take, cut it into clips (plus mirrored copies) and write them into ``out``.

    Returns {'take', 'source', 'status': ok|skipped|failed, 'reason', 'clips': [meta...], 'frames'}.
    Never raises: a failure is reported with its file and reason, so one bad file cannot stop a build.
    """
    take, mocap, out_dir, seed = args
    out = Path(out_dir)
    result: dict[str, Any] = {"take": take.take, "source": take.source, "status": "ok", "reason": "", "clips": []}
    try:
        joints = np.asarray(_bvh_loader()(Path(mocap) / take.source, fps=sk.FPS), dtype=np.float64)
        result["frames"] = int(joints.shape[0])
        if joints.shape[0] - 1 < sk.MIN_FRAMES:
            result.update(status="skipped", reason=f"{joints.shape[0]} frames at {sk.FPS} fps; a clip needs "
                                                   f"{sk.MIN_FRAMES + 1} raw frames ({sk.MIN_FRAMES} feature frames)")
            return result
        for c, start in enumerate(clip_windows(joints.shape[0])):
            window = joints[start:start + WINDOW]
            for mirrored in (False, True):
                clip_id = ("M" if mirrored else "") + f"{take.index:04d}{c:02d}"
                rng = random.Random(zlib.crc32(f"{seed}|{clip_id}".encode()))
                caps = captions_for(take.content, take.style, take.dataset, mirrored=mirrored, rng=rng,
                                    n=CAPTIONS_PER_CLIP)
                length = _write_clip(out, clip_id, mirror_joints(window) if mirrored else window, caps)
                result["clips"].append(dict(id=clip_id, source=take.source, take=take.take, content=take.content,
                                            style=take.style, dataset=take.dataset, mirrored=mirrored,
                                            start=int(start), length=length, split=take.split))
    except Exception as exc:  # noqa: BLE001 - reported per file in the summary, never silently
        result.update(status="failed", reason=f"{type(exc).__name__}: {exc}", clips=[])
    return result


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)  # two processes on two cores: no thread oversubscription


# ----------------------------------------------------------------------------- whole build
def build_dataset(mocap: str | Path, out: str | Path, workers: int = 2, limit: int | None = None,
                  match: Sequence[str] | None = None, seed: int = 0, force: bool = False,
                  progress: bool = True) -> dict[str, Any]:
    """Build the dataset folder ``out`` from ``mocap``; returns the summary (also in summary.json).

    match: keep only takes whose name contains one of these substrings; limit: then keep N takes
    spread evenly over the sorted list. Raises ValueError if ``out`` exists and is not empty
    (unless ``force``), if nothing is left to build, or if the train split ends up empty.
    """
    t0 = time.time()
    mocap, out = Path(mocap).resolve(), Path(out).resolve()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 1):
        raise ValueError(f"limit must be a positive integer, got {limit!r}")
    if out.exists() and not out.is_dir():
        raise ValueError(f"output {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise ValueError(f"output folder {out} exists and is not empty (pass --force to replace it)")
    found = discover_takes(mocap)
    splits = assign_splits(found, seed)  # on the full list, so a subset keeps each take's split
    chosen = list(zip(found, splits))
    if match:
        chosen = [(t, s) for t, s in chosen if any(m in t["take"] or m in t["source"] for m in match)]
    if limit is not None and len(chosen) > limit:
        chosen = [chosen[i] for i in np.unique(np.linspace(0, len(chosen) - 1, limit).round().astype(int))]
    if not chosen:
        raise ValueError(f"no takes under {mocap} match {list(match or [])}")
    index = {t["source"]: i for i, t in enumerate(found)}
    takes = [Take(index=index[t["source"]], split=s, **t) for t, s in chosen]

    tmp = out.with_name(out.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    for sub in ("new_joints", "new_joint_vecs", "texts"):
        (tmp / sub).mkdir(parents=True)
    tasks = [(t, str(mocap), str(tmp), seed) for t in takes]
    results: list[dict[str, Any]] = []
    bar = tqdm(total=len(tasks), desc="building dataset", unit="take", disable=not progress)
    try:
        if workers == 1:
            for task in tasks:
                results.append(process_take(task))
                bar.update()
        else:
            with mp.get_context("spawn").Pool(workers, initializer=_init_worker) as pool:
                for res in pool.imap_unordered(process_take, tasks, chunksize=4):
                    results.append(res)
                    bar.update()
    finally:
        bar.close()
    results.sort(key=lambda r: r["source"])
    clips = [c for r in results for c in r["clips"]]
    by_split = {s: sorted(c["id"] for c in clips if c["split"] == s) for s in ("train", "val", "test")}
    if not by_split["train"]:
        shutil.rmtree(tmp)
        raise ValueError("the train split is empty: build more takes (the statistics need train clips)")
    for s, ids in by_split.items():
        (tmp / f"{s}.txt").write_text("".join(f"{i}\n" for i in ids))
    _write_stats(tmp, by_split["train"])
    (tmp / "meta.json").write_text(json.dumps({c["id"]: {k: v for k, v in c.items() if k != "id"} for c in clips},
                                              indent=1, sort_keys=True))
    summary = _summary(results, clips, takes, seed, time.time() - t0)
    (tmp / "summary.json").write_text(json.dumps(summary, indent=1))
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp, out)
    return summary


def _write_stats(root: Path, train_ids: list[str]) -> None:
    feats = [np.load(root / "new_joint_vecs" / f"{i}.npy") for i in train_ids]
    FeatureNorm(*compute_feature_stats(feats)).save(root)
    joints = [np.load(root / "new_joints" / f"{i}.npy") for i in train_ids]
    HintNorm(*compute_hint_stats(joints)).save(root)


def _summary(results: list[dict[str, Any]], clips: list[dict[str, Any]], takes: list[Take], seed: int,
             seconds: float) -> dict[str, Any]:
    status = Counter(r["status"] for r in results)
    frames = sum(c["length"] for c in clips)
    unique = sum(c["length"] for c in clips if not c["mirrored"])
    split_of = {t.take: t.split for t in takes}
    ok_takes = [r["take"] for r in results if r["status"] == "ok"]
    return {
        "takes": len(results),
        "takes_ok": status["ok"],
        "takes_skipped": status["skipped"],
        "takes_failed": status["failed"],
        "clips": len(clips),
        "clips_mirrored": sum(c["mirrored"] for c in clips),
        "frames": frames,
        "hours": round(frames / sk.FPS / 3600, 4),
        "hours_unmirrored": round(unique / sk.FPS / 3600, 4),
        "per_dataset": dict(sorted(Counter(c["dataset"] for c in clips).items())),
        "per_content": dict(sorted(Counter(f"{c['dataset']}/{c['content']}" for c in clips).items())),
        "per_style": dict(sorted(Counter(f"{c['dataset']}/{c['style']}" for c in clips if c["style"]).items())),
        "split_takes": dict(sorted(Counter(split_of[t] for t in ok_takes).items())),
        "split_clips": dict(sorted(Counter(c["split"] for c in clips).items())),
        "failures": [{"file": r["source"], "reason": r["reason"]} for r in results if r["status"] == "failed"],
        "skipped": [{"file": r["source"], "reason": r["reason"]} for r in results if r["status"] == "skipped"],
        "seed": seed,
        "build_seconds": round(seconds, 1),
    }


def format_summary(summary: dict[str, Any]) -> str:
    """A human-readable report of :func:`build_dataset`'s summary."""
    lines = [
        f"takes: {summary['takes']} ({summary['takes_ok']} ok, {summary['takes_skipped']} skipped, "
        f"{summary['takes_failed']} failed)",
        f"clips: {summary['clips']} ({summary['clips_mirrored']} mirrored), {summary['hours']:.2f} h of motion "
        f"({summary['hours_unmirrored']:.2f} h before mirroring)",
        f"splits (takes): {summary['split_takes']}   (clips): {summary['split_clips']}",
        "per content: " + ", ".join(f"{k} {v}" for k, v in summary["per_content"].items()),
        "per style: " + ", ".join(f"{k} {v}" for k, v in summary["per_style"].items()),
    ]
    for key in ("skipped", "failures"):
        if summary[key]:
            lines.append(f"{key}:")
            lines += [f"  {f['file']}: {f['reason']}" for f in summary[key]]
    lines.append(f"built in {summary['build_seconds']:.1f} s")
    return "\n".join(lines)
