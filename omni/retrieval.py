"""Retrieval-augmented sampling (ours, beyond the paper; ReMoDiffuse-like): a compact bank of
real training clips with caption embeddings, shipped beside a model.

``python -m omni build-bank --data data/omni_mocap --checkpoint DIR`` writes
``retrieval_bank.safetensors`` + ``retrieval_bank.json`` into the checkpoint folder. Sampling
with ``init="retrieval"`` embeds the prompt, takes the best-matching clips, noises one of them
part-way (``init_strength``) and denoises it under the prompt and the controls: the layout of
a real motion, made new by the model (measured: docs/RESULTS.md, benchmarks/retrieval.py).

Compact by construction: joints, not features (66 numbers a frame instead of 263; features are
rebuilt by :func:`omni.motion.representation.joints_to_features` for the one clip in use), the
pelvis in float32 and the rest relative to it in float16 (≤ 0.5 mm), and mirrored clips are
the originals flipped at run time (:func:`mirror_joints`), so only their captions are stored.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from omni.motion import skeleton as sk
from omni.motion.representation import mirror_joints

BANK_WEIGHTS, BANK_META = "retrieval_bank.safetensors", "retrieval_bank.json"
BANK_FORMAT = "omnicontrol-studio/retrieval-bank/1"


def stats_fingerprint(feature_norm: Any) -> str:
    """A short hash of a model's feature Mean/Std: a bank is only valid for that model's data."""
    mean = np.asarray(getattr(feature_norm, "mean"), dtype=np.float32).reshape(-1)
    std = np.asarray(getattr(feature_norm, "std"), dtype=np.float32).reshape(-1)
    return hashlib.sha256(np.round(np.concatenate([mean, std]), 5).tobytes()).hexdigest()[:16]


@dataclass
class Match:
    """One retrieved clip: bank clip index, mirrored or not, caption similarity, its length."""

    clip: int
    mirror: bool
    score: float
    caption: str
    length: int
    clip_id: str


class RetrievalBank:
    """Clips ``[sum T, 22, 3]`` (offsets per clip) + captions with their text embeddings."""

    def __init__(self, pelvis: np.ndarray, local: np.ndarray, offsets: np.ndarray, clip_ids: list[str],
                 captions: list[str], caption_clip: np.ndarray, caption_mirror: np.ndarray,
                 caption_emb: torch.Tensor, text_encoder: str, fingerprint: str) -> None:
        n = len(clip_ids)
        if offsets.shape != (n + 1,) or offsets[0] != 0 or offsets[-1] != len(pelvis) or len(local) != len(pelvis):
            raise ValueError("retrieval bank: clip offsets do not match the stored frames")
        if not (len(captions) == len(caption_clip) == len(caption_mirror) == caption_emb.shape[0]):
            raise ValueError("retrieval bank: caption arrays have different lengths")
        if len(caption_clip) and (caption_clip.min() < 0 or caption_clip.max() >= n):
            raise ValueError("retrieval bank: a caption points to a clip that does not exist")
        self.pelvis, self.local, self.offsets, self.clip_ids = pelvis, local, offsets, clip_ids
        self.captions, self.caption_clip, self.caption_mirror = captions, caption_clip, caption_mirror
        self.caption_emb = torch.nn.functional.normalize(caption_emb.float(), dim=-1)
        self.text_encoder, self.fingerprint = text_encoder, fingerprint

    # ------------------------------------------------------------------ build / io
    @classmethod
    def build(cls, data: str | Path, text_encoder: Any, feature_norm: Any, split: str = "train",
              max_clips: int | None = None) -> "RetrievalBank":
        """From a built dataset folder (``python -m omni.data build``): the split's unmirrored
        clips (``new_joints/``) and every caption of them and of their mirrored twins."""
        from omni.data.loader import load_split_ids, read_texts

        root = Path(data)
        ids = load_split_ids(root, split)
        meta_path = root / "meta.json"
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        mirrored = {i for i in ids if meta.get(i, {}).get("mirrored")}
        originals = [i for i in ids if i not in mirrored]
        if max_clips is not None:
            originals = originals[:max_clips]
        pelvis, local, offsets, captions, cap_clip, cap_mirror = [], [], [0], [], [], []
        kept = []
        for mid in originals:
            path = root / "new_joints" / f"{mid}.npy"
            if not path.is_file():
                raise ValueError(f"retrieval bank: {path} is missing (rebuild the dataset)")
            j = np.load(path).astype(np.float64)
            if j.ndim != 3 or j.shape[1:] != (sk.NUM_JOINTS, 3) or not np.isfinite(j).all():
                raise ValueError(f"retrieval bank: {path} is not a finite (T, 22, 3) joints array (got {j.shape})")
            if len(j) < sk.MIN_FRAMES + 1:  # too short to give a minimum-length motion its features
                continue
            c = len(pelvis)
            kept.append(mid)
            pelvis.append(j[:, 0].astype(np.float32))
            local.append((j[:, 1:] - j[:, :1]).astype(np.float16))
            offsets.append(offsets[-1] + len(j))
            for twin, flip in ((mid, False), (f"M{mid}", True)):
                text_path = root / "texts" / f"{twin}.txt"
                if flip and twin not in mirrored:
                    continue
                if text_path.is_file():
                    for caption, f_tag, to_tag in read_texts(text_path):
                        if f_tag == 0.0 and to_tag == 0.0 and caption:
                            captions.append(caption)
                            cap_clip.append(c)
                            cap_mirror.append(flip)
        if not captions:
            raise ValueError(f"retrieval bank: no captioned clip in split {split!r} of {root}")
        emb = text_encoder.encode(captions)
        return cls(np.concatenate(pelvis), np.concatenate(local), np.asarray(offsets, dtype=np.int64), kept,
                   captions, np.asarray(cap_clip, dtype=np.int64), np.asarray(cap_mirror, dtype=bool),
                   emb.to(torch.float16), getattr(text_encoder, "name", "?"), stats_fingerprint(feature_norm))

    def save(self, folder: str | Path) -> None:
        """Write the two bank files into ``folder`` (atomically: temp files, then rename)."""
        folder = Path(folder)
        tensors = {"pelvis": torch.from_numpy(np.ascontiguousarray(self.pelvis)),
                   "local": torch.from_numpy(np.ascontiguousarray(self.local)),
                   "offsets": torch.from_numpy(self.offsets), "caption_clip": torch.from_numpy(self.caption_clip),
                   "caption_mirror": torch.from_numpy(self.caption_mirror.astype(np.uint8)),
                   "caption_emb": self.caption_emb.to(torch.float16).contiguous()}
        meta = {"format": BANK_FORMAT, "text_encoder": self.text_encoder, "fingerprint": self.fingerprint,
                "clip_ids": self.clip_ids, "captions": self.captions}
        tmp_w, tmp_m = folder / (BANK_WEIGHTS + ".tmp"), folder / (BANK_META + ".tmp")
        save_file(tensors, str(tmp_w), metadata={"format": BANK_FORMAT})
        tmp_m.write_text(json.dumps(meta))
        tmp_w.replace(folder / BANK_WEIGHTS)
        tmp_m.replace(folder / BANK_META)

    @classmethod
    def exists(cls, folder: str | Path) -> bool:
        return (Path(folder) / BANK_WEIGHTS).is_file() and (Path(folder) / BANK_META).is_file()

    @classmethod
    def load(cls, folder: str | Path, text_encoder: str | None = None, feature_norm: Any = None) -> "RetrievalBank":
        """Read a bank; with ``text_encoder`` / ``feature_norm`` given, refuse one built for
        another model (a different text space or different data statistics)."""
        folder = Path(folder)
        meta_path, weights_path = folder / BANK_META, folder / BANK_WEIGHTS
        for p in (meta_path, weights_path):
            if not p.is_file():
                raise ValueError(f"retrieval bank: {p} not found (build one with `python -m omni build-bank`)")
        try:
            meta = json.loads(meta_path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"retrieval bank: {meta_path} is not valid JSON ({err})") from None
        if meta.get("format") != BANK_FORMAT:
            raise ValueError(f"retrieval bank: {meta_path} has format {meta.get('format')!r}, expected {BANK_FORMAT!r}")
        if text_encoder is not None and meta.get("text_encoder") != text_encoder:
            raise ValueError(f"retrieval bank: {meta_path} was built with text encoder {meta.get('text_encoder')!r}, "
                             f"the model uses {text_encoder!r}")
        if feature_norm is not None and meta.get("fingerprint") != stats_fingerprint(feature_norm):
            raise ValueError(f"retrieval bank: {meta_path} was built for another model (feature statistics "
                             f"fingerprint {meta.get('fingerprint')} != {stats_fingerprint(feature_norm)})")
        try:
            t = load_file(str(weights_path))
        except Exception as err:  # noqa: BLE001 - safetensors raises its own SafetensorError (truncated, garbage)
            raise ValueError(f"retrieval bank: {weights_path} is corrupt or truncated ({err})") from None
        return cls(t["pelvis"].numpy(), t["local"].numpy(), t["offsets"].numpy(), list(meta["clip_ids"]),
                   list(meta["captions"]), t["caption_clip"].numpy(), t["caption_mirror"].numpy().astype(bool),
                   t["caption_emb"], meta["text_encoder"], meta["fingerprint"])

    # ------------------------------------------------------------------ use
    def __len__(self) -> int:
        return len(self.clip_ids)

    def clip_length(self, clip: int) -> int:
        return int(self.offsets[clip + 1] - self.offsets[clip])

    def joints(self, clip: int, mirror: bool = False) -> np.ndarray:
        """``(T, 22, 3)`` float32 metres of bank clip ``clip`` (left/right mirrored if asked)."""
        a, b = int(self.offsets[clip]), int(self.offsets[clip + 1])
        pelvis = self.pelvis[a:b].astype(np.float64)
        out = np.concatenate([pelvis[:, None], self.local[a:b].astype(np.float64) + pelvis[:, None]], 1)
        return (mirror_joints(out) if mirror else out).astype(np.float32)

    def query(self, text_emb: torch.Tensor, k: int = 8, min_length: int = 0, margin: float = 0.05) -> list[Match]:
        """The ``k`` best (clip, mirror) pairs for a pooled text embedding ``[D]``, best first.
        Among matches within ``margin`` of the best score, clips of at least ``min_length``
        frames go first (a clip long enough needs no time-stretching)."""
        q = torch.nn.functional.normalize(text_emb.detach().float().reshape(1, -1).cpu(), dim=-1)
        if q.shape[1] != self.caption_emb.shape[1]:
            raise ValueError(f"retrieval bank: query has {q.shape[1]} dims, the bank {self.caption_emb.shape[1]}")
        scores = (self.caption_emb @ q[0]).numpy()
        best: dict[tuple[int, bool], Match] = {}
        for i in np.argsort(-scores):
            key = (int(self.caption_clip[i]), bool(self.caption_mirror[i]))
            if key not in best:
                best[key] = Match(key[0], key[1], float(scores[i]), self.captions[i], self.clip_length(key[0]),
                                  self.clip_ids[key[0]])
            if len(best) >= 4 * k:
                break
        ranked = list(best.values())
        top = ranked[0].score if ranked else 0.0
        first = [m for m in ranked if m.length >= min_length and m.score >= top - margin]
        return (first + [m for m in ranked if m not in first])[:k]
