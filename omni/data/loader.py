"""HumanML3D-layout motion dataset with ground-truth hints (spec §5, §7), collate and bucketing.

Reads our built datasets (``python -m omni.data build``) and the real HumanML3D folder alike:
``new_joint_vecs/<id>.npy`` (T, 263), ``texts/<id>.txt`` (``caption#tokens#from#to`` lines; a
non-zero from/to creates a sub-clip ``motion[int(from*20):int(to*20)]`` as in
``Text2MotionDatasetV2``), ``<split>.txt``, ``Mean.npy``/``Std.npy`` and ``Mean_raw.npy``/
``Std_raw.npy`` (at the root or, as OmniControl ships them, in ``humanml_spatial_norm/``).

Per item: one random caption, a random crop to a multiple of ``unit_length`` ('single' p=2/3,
'double' p=1/3), normalised features, and a hint built from the crop's own ground truth:
``joints = features_to_joints(cropped raw features)`` (re-origined at the crop start, as the
official code does), normalised with Mean_raw/Std_raw, zero where not controlled, with an
explicit boolean mask (a real keyframe whose normalised value is 0 stays controlled).

Differences from the official loader (documented, deliberate): motions longer than ``max_len``
are kept and randomly windowed instead of dropped (the official code drops len >= 200);
``joint_sampling='any'`` / ``'multi'`` and multi-joint eval sets are options the released model
did not use (spec §9.7).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from omni.motion import skeleton as sk
from omni.motion.normalization import FeatureNorm, HintNorm
from omni.motion.representation import features_to_joints

SPLITS = ("train", "val", "test", "all")
MODES = ("train", "eval")
JOINT_SAMPLING = ("official", "any", "multi")
ABSOLUTE_DENSITIES = (1, 2, 5)  # keyframe counts; any other density is a percentage (spec §9.8)


@dataclass(frozen=True)
class Entry:
    """One dataset item: frames [start, end) of motion ``motion_id`` and its captions."""

    motion_id: str
    start: int
    end: int
    captions: tuple[str, ...]

    @property
    def length(self) -> int:
        return self.end - self.start


def _check_root(root: str | Path) -> Path:
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"dataset folder {root} does not exist")
    if not (root / "new_joint_vecs").is_dir():
        raise ValueError(f"dataset folder {root} has no new_joint_vecs/ (not a HumanML3D-layout dataset)")
    return root


def load_split_ids(root: str | Path, split: str) -> list[str]:
    """Motion ids listed in ``<root>/<split>.txt`` ('all' = every ``new_joint_vecs/*.npy``)."""
    root = _check_root(root)
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    if split == "all":
        return sorted(p.stem for p in (root / "new_joint_vecs").glob("*.npy"))
    path = root / f"{split}.txt"
    if not path.is_file():
        raise ValueError(f"split file {path} not found")
    return [line.strip() for line in path.read_text().splitlines() if line.strip()]


def read_texts(path: Path) -> list[tuple[str, float, float]]:
    """``(caption, from, to)`` per line of a HumanML3D ``texts/<id>.txt`` (NaN tags read as 0)."""
    out = []
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        parts = line.strip().split("#")
        if len(parts) < 4:
            raise ValueError(f"{path}:{n}: expected 'caption#tokens#from#to', got {line!r}")
        try:
            f_tag, to_tag = float(parts[2]), float(parts[3])
        except ValueError as exc:
            raise ValueError(f"{path}:{n}: from/to tags must be numbers, got {parts[2]!r}, {parts[3]!r}") from exc
        f_tag, to_tag = (0.0 if math.isnan(f_tag) else f_tag), (0.0 if math.isnan(to_tag) else to_tag)
        out.append((parts[0].strip(), f_tag, to_tag))
    return out


def _find_hint_stats_dir(root: Path) -> Path:
    for d in (root, root / "humanml_spatial_norm"):
        if (d / "Mean_raw.npy").is_file() and (d / "Std_raw.npy").is_file():
            return d
    raise ValueError(f"Mean_raw.npy/Std_raw.npy not found in {root} or {root / 'humanml_spatial_norm'}")


def keyframe_count(density: int | float, length: int) -> int:
    """Keyframes for an eval density: 1/2/5 are counts, anything else a % of ``length`` (spec §5)."""
    if isinstance(density, bool) or not isinstance(density, (int, float, np.integer, np.floating)):
        raise ValueError(f"density must be a number (1, 2, 5 keyframes or a percentage), got {density!r}")
    if not (0 < density <= 100):
        raise ValueError(f"density must be in (0, 100] (1, 2, 5 keyframes or a percentage), got {density}")
    n = int(density) if density in ABSOLUTE_DENSITIES else int(length * density / 100)
    return int(min(max(n, 1), length))


class MotionDataset(Dataset):
    """Text + motion + ground-truth hint items from a HumanML3D-layout folder.

    Item (dict): ``features`` float32 (L, 263) normalised; ``length`` int; ``text`` str;
    ``hint`` float32 (L, 22, 3) normalised, 0 where not controlled; ``hint_mask`` bool (L, 22, 3);
    ``joints`` float32 (L, 22, 3) ground-truth metres (crop frame); ``id`` str; ``start`` int.

    mode 'train': one joint of ``control_joints`` with n ~ U{1..L-1} keyframes ('official'),
    any of the 22 joints ('any'), or a random non-empty subset of ``control_joints`` each with
    its own keyframes ('multi'). mode 'eval': every joint of ``eval_joints`` with ``density``
    keyframes (1, 2, 5 = counts; 25, 100 = % of L), deterministic per item given ``seed``
    (default 0). With ``seed`` set, training items are deterministic per (seed, epoch, index);
    call :meth:`set_epoch` to vary them between epochs.
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        mode: str = "train",
        text_encoder: Any = None,
        control_joints: Sequence[int | str] = sk.CONTROLLABLE_JOINTS,
        joint_sampling: str = "official",
        density: int | float | None = None,
        eval_joints: Sequence[int | str] | None = None,
        min_len: int = sk.MIN_FRAMES,
        max_len: int = sk.MAX_FRAMES,
        unit_length: int = 4,
        seed: int | None = None,
        feature_norm: FeatureNorm | None = None,
        hint_norm: HintNorm | None = None,
        hint_drop_prob: float = 0.0,
    ) -> None:
        self.root = _check_root(root)
        if not 0.0 <= hint_drop_prob <= 1.0:
            raise ValueError(f"hint_drop_prob must be in [0, 1], got {hint_drop_prob!r}")
        self.hint_drop_prob = float(hint_drop_prob)
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; expected one of {', '.join(MODES)}")
        if joint_sampling not in JOINT_SAMPLING:
            raise ValueError(f"unknown joint_sampling {joint_sampling!r}; expected one of {', '.join(JOINT_SAMPLING)}")
        for name, v in (("min_len", min_len), ("max_len", max_len), ("unit_length", unit_length)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if min_len > max_len:
            raise ValueError(f"min_len ({min_len}) must not exceed max_len ({max_len})")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        if density is not None:
            keyframe_count(density, max_len)  # validates
        self.control_joints = tuple(sk.joint_index(j) for j in control_joints)
        if not self.control_joints:
            raise ValueError("control_joints must not be empty")
        if mode == "eval":
            eval_joints = ("pelvis",) if eval_joints is None else eval_joints
            self.eval_joints = tuple(dict.fromkeys(sk.joint_index(j) for j in eval_joints))
            if not self.eval_joints:
                raise ValueError("eval_joints must not be empty")
            density = 100 if density is None else density
        else:
            self.eval_joints = None
        self.split, self.mode, self.joint_sampling, self.density = split, mode, joint_sampling, density
        self.min_len, self.max_len, self.unit_length = int(min_len), int(max_len), int(unit_length)
        self.seed = (0 if mode == "eval" else None) if seed is None else int(seed)
        self.epoch = 0
        self.text_encoder = text_encoder
        self.feature_norm = feature_norm if feature_norm is not None else FeatureNorm.from_dir(self.root)
        self.hint_norm = hint_norm if hint_norm is not None else HintNorm.from_dir(_find_hint_stats_dir(self.root))
        self.entries, self.skipped = self._index(load_split_ids(self.root, split))
        if not self.entries:
            raise ValueError(f"split {split!r} of {self.root} has no motion of at least {min_len} frames "
                             f"with captions (skipped: {self.skipped})")

    # ------------------------------------------------------------------ indexing
    def _index(self, ids: list[str]) -> tuple[list[Entry], dict[str, int]]:
        entries: list[Entry] = []
        skipped = {"missing": 0, "too_short": 0, "no_text": 0}
        for mid in ids:
            vec, txt = self.root / "new_joint_vecs" / f"{mid}.npy", self.root / "texts" / f"{mid}.txt"
            if not vec.is_file():
                skipped["missing"] += 1
                continue
            if not txt.is_file():
                skipped["no_text"] += 1
                continue
            arr = np.load(vec, mmap_mode="r")  # header only: the frames are read per item
            if arr.ndim != 2 or arr.shape[1] != sk.FEATURE_DIM:
                raise ValueError(f"{vec}: features must have shape (T, {sk.FEATURE_DIM}), got {arr.shape}")
            n_frames = arr.shape[0]
            whole: list[str] = []
            for caption, f_tag, to_tag in read_texts(txt):
                if f_tag == 0.0 and to_tag == 0.0:
                    whole.append(caption)
                    continue
                start, end = int(f_tag * sk.FPS), min(int(to_tag * sk.FPS), n_frames)
                if end - start >= self.min_len:
                    entries.append(Entry(mid, start, end, (caption,)))
                else:
                    skipped["too_short"] += 1
            if not whole:
                continue
            if n_frames >= self.min_len:
                entries.append(Entry(mid, 0, n_frames, tuple(whole)))
            else:
                skipped["too_short"] += 1
        return entries, skipped

    @property
    def lengths(self) -> np.ndarray:
        """(N,) item lengths before cropping, capped at max_len (for length bucketing)."""
        return np.array([min(e.length, self.max_len) for e in self.entries], dtype=np.int64)

    def kind_repeats(self, threshold: float) -> np.ndarray:
        """``(N,)`` repeat factors that balance kinds of motion (LVIS repeat-factor sampling):
        an item whose kind (:func:`omni.data.captions.motion_kind` from ``meta.json``; its clip
        id if unlabelled) makes up a share ``f`` of the items is repeated ``max(1, sqrt(threshold
        / f))`` times an epoch, so four kicks among 2,630 clips are not drowned by the walks."""
        from omni.data.captions import motion_kind

        meta_path = self.root / "meta.json"
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        kinds = []
        for e in self.entries:
            info = meta.get(e.motion_id, {})
            kinds.append(motion_kind(info, bool(info.get("mirrored"))) or e.motion_id)
        _, index, counts = np.unique(kinds, return_inverse=True, return_counts=True)
        share = counts[index] / len(kinds)
        return np.maximum(1.0, np.sqrt(float(threshold) / share))

    def __len__(self) -> int:
        return len(self.entries)

    def set_epoch(self, epoch: int) -> None:
        """Vary the seeded random crops/hints/captions between epochs."""
        self.epoch = int(epoch)

    def _rng(self, index: int) -> np.random.Generator:
        if self.seed is None:
            return np.random.default_rng()  # OS entropy: no repeated streams across workers
        return np.random.default_rng([self.seed, self.epoch if self.mode == "train" else 0, index])

    # ------------------------------------------------------------------ items
    def crop_length(self, length: int, rng: np.random.Generator) -> int:
        """Spec §7: 'single' (p=2/3) floor to unit_length, 'double' (p=1/3) one unit less; >= min_len."""
        length = min(length, self.max_len)
        units = length // self.unit_length
        double = rng.random() < 1.0 / 3.0
        for m in (((units - 1) * self.unit_length) if double else None, units * self.unit_length):
            if m is not None and m >= self.min_len:
                return m
        return length  # too short to crop to a unit multiple without going below min_len

    def _sample_mask(self, length: int, rng: np.random.Generator) -> np.ndarray:
        mask = np.zeros((length, sk.NUM_JOINTS, 3), dtype=bool)
        if self.mode == "train" and self.hint_drop_prob > 0 and rng.random() < self.hint_drop_prob:
            return mask  # a text-only item: most studio requests carry no control at all
        if self.mode == "eval":
            joints = self.eval_joints
        elif self.joint_sampling == "official":
            joints = (self.control_joints[rng.integers(len(self.control_joints))],)
        elif self.joint_sampling == "any":
            joints = (int(rng.integers(sk.NUM_JOINTS)),)
        else:  # multi: a uniform non-empty subset (like cross_combination_joints)
            k = len(self.control_joints)
            code = int(rng.integers(1, 2 ** k))
            joints = tuple(self.control_joints[i] for i in range(k) if code >> i & 1)
        for j in joints:
            if self.density is not None:
                n = keyframe_count(self.density, length)
            else:  # official training draw: n ~ U{1..L-1}
                n = int(rng.integers(1, max(length - 1, 1) + 1))
            frames = rng.choice(length, size=n, replace=False)
            mask[frames, j, :] = True
        return mask

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not 0 <= index < len(self.entries):
            raise IndexError(f"index {index} out of range for {len(self.entries)} items")
        entry = self.entries[index]
        rng = self._rng(index)
        text = entry.captions[int(rng.integers(len(entry.captions)))]
        length = self.crop_length(entry.length, rng)
        start = entry.start + int(rng.integers(0, entry.length - length + 1))
        raw = np.load(self.root / "new_joint_vecs" / f"{entry.motion_id}.npy", mmap_mode="r")
        raw = np.array(raw[start:start + length], dtype=np.float32)  # copy: mmap views are read-only
        if not np.isfinite(raw).all():
            raise ValueError(f"new_joint_vecs/{entry.motion_id}.npy contains NaN or inf")
        joints = features_to_joints(raw).astype(np.float32)  # crop frame: root at origin, yaw 0
        mask = self._sample_mask(length, rng)
        hint = np.where(mask, self.hint_norm.normalize(joints), 0.0).astype(np.float32)
        return {
            "features": self.feature_norm.normalize(raw).astype(np.float32),
            "length": length,
            "text": text,
            "hint": hint,
            "hint_mask": mask,
            "joints": joints,
            "id": entry.motion_id,
            "start": start,
        }

    def collate(self, items: Sequence[dict[str, Any]], pad_to: int | None = None,
                extras: bool = False) -> dict[str, Any]:
        """:func:`collate` plus ``text_emb`` [B, D] when the dataset has a text encoder."""
        batch = collate(items, pad_to=pad_to, extras=extras)
        if self.text_encoder is not None:
            batch["text_emb"] = torch.as_tensor(self.text_encoder.encode(batch["text"]), dtype=torch.float32)
        return batch


def collate(items: Sequence[dict[str, Any]], pad_to: int | None = None, extras: bool = False) -> dict[str, Any]:
    """Items -> the batch dict of docs/ARCHITECTURE.md, zero-padded to the longest item (or ``pad_to``).

    features [B,T,263] f32, frame_mask [B,T] bool, lengths [B] long, text list[str],
    hint [B,T,22,3] f32, hint_mask [B,T,22,3] bool. ``extras=True`` adds ``joints`` [B,T,22,3]
    (ground truth, metres) and ``ids`` list[str].
    """
    if not items:
        raise ValueError("collate needs at least one item")
    lengths = [int(it["length"]) for it in items]
    t_max = max(lengths)
    if pad_to is not None:
        if pad_to < t_max:
            raise ValueError(f"pad_to ({pad_to}) is shorter than the longest item ({t_max} frames)")
        t_max = int(pad_to)
    b = len(items)
    features = torch.zeros(b, t_max, sk.FEATURE_DIM)
    hint = torch.zeros(b, t_max, sk.NUM_JOINTS, 3)
    hint_mask = torch.zeros(b, t_max, sk.NUM_JOINTS, 3, dtype=torch.bool)
    joints = torch.zeros(b, t_max, sk.NUM_JOINTS, 3) if extras else None
    for i, it in enumerate(items):
        n = lengths[i]
        features[i, :n] = torch.as_tensor(it["features"][:n])
        hint[i, :n] = torch.as_tensor(it["hint"][:n])
        hint_mask[i, :n] = torch.as_tensor(it["hint_mask"][:n])
        if joints is not None:
            joints[i, :n] = torch.as_tensor(it["joints"][:n])
    lengths_t = torch.tensor(lengths, dtype=torch.long)
    batch = {
        "features": features,
        "frame_mask": torch.arange(t_max)[None, :] < lengths_t[:, None],
        "lengths": lengths_t,
        "text": [str(it["text"]) for it in items],
        "hint": hint,
        "hint_mask": hint_mask,
    }
    if extras:
        batch["joints"] = joints
        batch["ids"] = [str(it["id"]) for it in items]
    return batch


class BucketBatchSampler(Sampler[list[int]]):
    """Length-bucketed batches: shuffle, cut into pools of ``pool_batches`` batches, sort each pool
    by length, batch it, shuffle the batches. Padding stays small and every epoch differs.

    ``repeats`` ``(N,)`` >= 1 (repeat-factor sampling, as LVIS): item ``i`` appears
    ``floor(r_i)`` times an epoch, plus once more with probability ``r_i - floor(r_i)``."""

    def __init__(self, lengths: Sequence[int], batch_size: int, shuffle: bool = True, drop_last: bool = False,
                 seed: int | None = None, pool_batches: int = 50, repeats: Sequence[float] | None = None) -> None:
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        self.lengths = np.asarray(lengths, dtype=np.int64)
        self.repeats = None if repeats is None else np.asarray(repeats, dtype=np.float64)
        if self.repeats is not None and (self.repeats.shape != self.lengths.shape or not (self.repeats >= 1).all()):
            raise ValueError("repeats must be one factor >= 1 per item")
        self.batch_size, self.shuffle, self.drop_last = int(batch_size), shuffle, drop_last
        self.seed, self.pool_batches, self.epoch = seed, int(pool_batches), 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def _batches(self) -> list[list[int]]:
        rng = np.random.default_rng(None if self.seed is None else [self.seed, self.epoch])
        items = np.arange(len(self.lengths))
        if self.repeats is not None:
            whole = np.floor(self.repeats)
            items = np.repeat(items, (whole + (rng.random(len(items)) < self.repeats - whole)).astype(np.int64))
        n = len(items)
        order = items[rng.permutation(n)] if self.shuffle else items
        pool = self.batch_size * self.pool_batches if self.shuffle else n
        batches: list[list[int]] = []
        for p in range(0, n, pool):
            chunk = order[p:p + pool]
            chunk = chunk[np.argsort(self.lengths[chunk], kind="stable")]
            for s in range(0, len(chunk), self.batch_size):
                batch = chunk[s:s + self.batch_size].tolist()
                if len(batch) == self.batch_size or not self.drop_last:
                    batches.append(batch)
        if self.shuffle:
            batches = [batches[i] for i in rng.permutation(len(batches))]
        return batches

    def __iter__(self) -> Iterator[list[int]]:
        batches = self._batches()
        self.epoch += 1  # a fresh shuffle next epoch even without set_epoch
        return iter(batches)

    def __len__(self) -> int:
        if self.repeats is not None:      # the epoch's own draw (deterministic for a seeded sampler)
            return len(self._batches())
        n = len(self.lengths)
        return n // self.batch_size if self.drop_last else math.ceil(n / self.batch_size)


def make_loader(dataset: MotionDataset, batch_size: int, shuffle: bool = True, bucket: bool = True,
                drop_last: bool = False, seed: int | None = None, num_workers: int = 0,
                pad_to: int | None = None) -> DataLoader:
    """A DataLoader over ``dataset`` yielding collated batches (length-bucketed when ``bucket``)."""
    if not isinstance(dataset, MotionDataset):
        raise ValueError(f"dataset must be a MotionDataset, got {type(dataset).__name__}")
    if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")

    def collate_fn(items: Sequence[dict[str, Any]]) -> dict[str, Any]:
        return dataset.collate(items, pad_to=pad_to)

    if bucket:
        sampler = BucketBatchSampler(dataset.lengths, batch_size, shuffle, drop_last, seed)
        return DataLoader(dataset, batch_sampler=sampler, collate_fn=collate_fn, num_workers=num_workers)
    gen = torch.Generator().manual_seed(seed) if seed is not None else None
    return DataLoader(dataset, batch_size=batch_size, shuffle=shuffle, drop_last=drop_last, generator=gen,
                      collate_fn=collate_fn, num_workers=num_workers)


def iterate_eval(dataset: MotionDataset, batch_size: int, pad_to: int | None = None,
                 limit: int | None = None) -> Iterator[dict[str, Any]]:
    """Deterministic in-order batches (with ``joints`` and ``ids`` extras) for evaluation."""
    if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    n = len(dataset) if limit is None else min(int(limit), len(dataset))
    for s in range(0, n, batch_size):
        items = [dataset[i] for i in range(s, min(s + batch_size, n))]
        yield dataset.collate(items, pad_to=pad_to, extras=True)
