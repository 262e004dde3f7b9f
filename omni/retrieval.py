"""Retrieval-augmented sampling (ours, beyond the paper; ReMoDiffuse-like): a compact bank of
real training clips with caption embeddings, shipped beside a model.

``python -m omni build-bank --data data/omni_mocap --checkpoint DIR`` writes
``retrieval_bank.safetensors`` + ``retrieval_bank.json`` into the checkpoint folder. Sampling
with ``init="retrieval"`` embeds the prompt, takes the best-matching clips, noises one of them
part-way (``init_strength``) and denoises it under the prompt and the controls: the layout of
a real motion, made new by the model (measured: docs/RESULTS.md, benchmarks/retrieval.py).

A clip's relevance is its best caption's similarity to the prompt plus ``KIND_WEIGHT`` times
the probability that the prompt asks for the clip's kind of motion (its dataset label, sides
swapped for a mirrored clip), from a linear classifier fitted on the bank's own captions at
build time (:func:`fit_kind_classifier`). Why: a pooled sentence vector keeps the words that
matter apart only by a hair ("waves with the left hand" / "... the right hand": cosine 0.98),
and similarity alone started the wrong side or direction for about half of the side-specific
user prompts (measured: benchmarks/retrieval.py, ``kind_accuracy``). The words themselves
settle the side: a caption that names the other side than the prompt (``named_side``: "left"
without "right" or the reverse) loses ``SIDE_PENALTY``, since the embedding and the
classifier still started "angling off to his left" from a right-veering walk; likewise the
number of hands (``named_hands``: "with one hand" / "both arms"), which started "a woman waves
bye-bye with one hand" from a two-handed goodbye. And the style: a
caption naming a style (``caption_styles``: "timidly", "like an old person"; most Bandai takes
have one) that the prompt does not name (``named_styles``) loses ``STYLE_PENALTY``: an unstyled
"someone is waving both hands in greeting" started from a timid wave below the shoulders that
the model made into no wave at all (measured: probes 0.898 -> 0.920 on the A/B, FID 0.222 -> 0.212).
Not where a kind has no unstyled caption (every bow in the bank is a styled take): there the
penalty only handed the prompt to another kind's plain clip.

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

from omni.data.captions import caption_styles, mentions_side, named_hands, named_side, named_styles, swap_sides
from omni.meta_json import read_meta_json
from omni.motion import skeleton as sk
from omni.motion.representation import facing_yaw, mirror_joints, rotate_yaw

BANK_WEIGHTS, BANK_META = "retrieval_bank.safetensors", "retrieval_bank.json"
BANK_FORMAT = "omnicontrol-studio/retrieval-bank/1"
CONTROL_FIT_SCALE = 0.5   # with a control, this RMS keyframe fit (m) of a clip costs 1.0 of caption relevance
PATH_PACE_SCALE = 0.25    # with a pelvis route, this pace mismatch costs 1.0 of caption relevance
TEXT_SHORTLIST_MARGIN = 0.15  # with a control, clips within this caption relevance of the best compete on fit
MAX_PACE_COST = 0.5       # a clip that walks a route worse than this cannot walk it
MAX_FIT_M = 0.3           # keyframes no clip of the prompt's kind meets within this (RMS, m) pick no clip
KIND_WEIGHT = 0.25        # a prompt surely asking for a clip's kind of motion adds this to its caption similarity
KIND_TEMPERATURE = 10.0   # the kind classifier's logits are this times a projection of the unit embedding
KIND_WEIGHT_DECAY = 1e-3  # its L2 penalty (0.9-0.91 of the user prompts' kinds right over 1e-4 .. 1e-2)
SIDE_PENALTY = 1.0        # a caption naming the other side than the prompt loses this much relevance (rules it out)
HANDS_PENALTY = 1.0       # a caption naming one hand where the prompt names both, or the reverse, likewise
STYLE_PENALTY = 0.1       # a caption naming a style (manner) the prompt does not ask for loses this much


def stats_fingerprint(feature_norm: Any) -> str:
    """A short hash of a model's feature Mean/Std: a bank is only valid for that model's data."""
    mean = np.asarray(getattr(feature_norm, "mean"), dtype=np.float32).reshape(-1)
    std = np.asarray(getattr(feature_norm, "std"), dtype=np.float32).reshape(-1)
    return hashlib.sha256(np.round(np.concatenate([mean, std]), 5).tobytes()).hexdigest()[:16]


def fit_kind_classifier(emb: torch.Tensor, kinds: np.ndarray, num_kinds: int
                        ) -> tuple[torch.Tensor, torch.Tensor]:
    """Multinomial logistic regression from unit caption embeddings ``emb [N, D]`` to kind
    indices ``kinds (N,)``: weight ``[D, K]`` and bias ``[K]`` (logits ``KIND_TEMPERATURE · emb @ W
    + b``). Classes are weighted by their inverse frequency, so a kind with four clips (kicks)
    is not drowned by one with two hundred (walks); fitted by L-BFGS (deterministic)."""
    x = torch.nn.functional.normalize(emb.detach().float(), dim=-1)
    y = torch.as_tensor(kinds, dtype=torch.long)
    count = torch.bincount(y, minlength=num_kinds).float().clamp(min=1)
    balance = (1 / count) / (1 / count)[y.unique()].mean()
    weight = torch.zeros(x.shape[1], num_kinds, requires_grad=True)
    bias = torch.zeros(num_kinds, requires_grad=True)
    opt = torch.optim.LBFGS([weight, bias], max_iter=300, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(KIND_TEMPERATURE * x @ weight + bias, y, weight=balance)
        loss = loss + KIND_WEIGHT_DECAY * (weight ** 2).sum()
        loss.backward()
        return loss

    opt.step(closure)
    return weight.detach(), bias.detach()


def caption_kind(pair_kind: np.ndarray, caption_clip: np.ndarray, caption_mirror: np.ndarray) -> np.ndarray:
    """``(captions,)`` the kind index of each caption's (clip, mirrored) pair (``pair_kind``
    ``(clips, 2)``, -1 unknown)."""
    return pair_kind[caption_clip, np.asarray(caption_mirror).astype(np.int64)]


@dataclass
class Match:
    """One retrieved clip: bank clip index, mirrored or not, caption relevance
    (:meth:`RetrievalBank.caption_scores`), best caption, its length."""

    clip: int
    mirror: bool
    score: float
    caption: str
    length: int
    clip_id: str


@dataclass
class Start:
    """A clip to start sampling from (:meth:`RetrievalBank.starts`): bank clip, mirrored, first
    frame (None: any; -1: time-stretched, held or looped), the pelvis route to lay it onto (or
    None), caption relevance, best caption, how well it fits the control, and whether it is a
    walk borrowed from another kind of motion because none of the prompt's own clips walks the
    route."""

    clip: int
    mirror: bool
    frame: int | None
    path: np.ndarray | None
    score: float
    caption: str
    fit: dict[str, float]
    borrowed: bool = False


MAX_STRETCH = 1.25   # a clip at most this much shorter than the window is time-stretched; a shorter one loops
LOOP_MIN_FRAMES = 16  # the shortest cycle a clip loops over
LOOP_BLEND = 6        # frames over which a loop seam's pose difference fades out
_LOOP_VEL_WEIGHT = 4.0  # velocity (m / frame) against pose (m) in the loop-point match
GAIT_SPEED_M_S = 0.5  # a clip whose pelvis travels faster than this (a gait) may start at any frame or phase
IN_PLACE_SPEED_M_S = 0.25  # a clip whose pelvis is slower than this (a gesture) starts where its action starts
REST_FRAMES = 5        # ends_at_rest: a clip's last frames whose joints move slower
REST_SPEED_M_S = 0.15  # than this (mean, m/s): a one-off action, held on its last pose rather than looped


def stretch(joints: np.ndarray, frames: int) -> np.ndarray:
    """``joints`` ``(T, ...)`` time-stretched to ``frames`` frames (linear interpolation)."""
    from omni.path_warp import sample_frames

    return sample_frames(joints, np.linspace(0, len(joints) - 1, frames))


def extend(joints: np.ndarray, frames: int, rng: np.random.Generator | None = None,
           pair: tuple[int, int] | None = None) -> tuple[np.ndarray, str]:
    """A clip ``(T, 22, 3)`` shorter than ``frames``, brought to ``frames`` frames, and how:
    time-stretched when at most ``MAX_STRETCH`` times shorter; else held on its last pose when
    it is a one-off action that ends at rest (:func:`ends_at_rest`: a bow, a raise, a goodbye),
    else looped (:func:`loop_clip`). A gait (pelvis faster than ``GAIT_SPEED_M_S`` on average)
    starts at a random point of its loop when ``rng`` is given, so two samples of one run
    differ in phase, not only in noise; any other clip starts where its action starts (from a
    random phase, a raised hand began raised: the raise probes at 6 s fell to 25 %). Stretching
    a 77-frame run over a 197-frame window played it 2.6x slower, and the model made a 0.5 m/s
    jog of it (the run probe asks 1.3 m/s); looping a 45-frame bow over 6 s bowed three times.
    ``pair``: the clip's :func:`loop_points` when already known."""
    if len(joints) * MAX_STRETCH >= frames:
        return stretch(joints, frames), f"stretched {len(joints)} -> {frames} frames"
    gait = is_gait(joints)
    if not gait and ends_at_rest(joints):
        held = np.concatenate([joints, np.repeat(joints[-1:], frames - len(joints), 0)])
        return held, f"held {len(joints)} -> {frames} frames (its last pose from frame {len(joints) - 1})"
    out, (a, b), skip = loop_clip(joints, frames, rng if gait else None, pair)
    return out, f"looped {len(joints)} -> {frames} frames (frames {a}..{b}, from frame {skip})"


def pelvis_speed(joints: np.ndarray) -> float:
    """A clip's ``(T, 22, 3)`` mean pelvis speed over the floor, m/s: the bank's walks and runs
    1.0-2.7, its kicks, punches, slashes and dances 0.4-0.45 (they step about), its waves,
    raises, bows and goodbyes 0.02-0.09."""
    return float(np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=-1).mean() * sk.FPS)


def is_gait(joints: np.ndarray) -> bool:
    """Whether a clip travels: its pelvis faster than ``GAIT_SPEED_M_S`` (a walk, a run)."""
    return pelvis_speed(joints) > GAIT_SPEED_M_S


def ends_at_rest(joints: np.ndarray) -> bool:
    """Whether a clip ``(T, 22, 3)`` ends still: its joints' mean speed over its last
    ``REST_FRAMES`` frames at most ``REST_SPEED_M_S`` (the bank's bows, goodbyes and raises: a
    median 0.03-0.09 m/s; its walks 1.0-1.2, dances 0.9)."""
    tail = np.asarray(joints, dtype=np.float64)[-REST_FRAMES - 1:]
    return bool(np.linalg.norm(np.diff(tail, axis=0), axis=-1).mean() * sk.FPS <= REST_SPEED_M_S)


def loop_points(joints: np.ndarray) -> tuple[int, int]:
    """The loop frames ``(a, b)`` of a clip ``(T, 22, 3)`` (:func:`loop_clip`): a in the first
    third, b − a ≥ max(``LOOP_MIN_FRAMES``, T / 2), whose poses and velocities relative to the
    pelvis and its facing match best. A mirrored clip has the same ones."""
    j = np.asarray(joints, dtype=np.float64)
    n = len(j)
    if n < 3:
        raise ValueError(f"loop_clip: a clip of {n} frames cannot loop (3 at least)")
    yaw = facing_yaw(j)                                              # (T,)
    pose = rotate_yaw(j - j[:, :1] * np.array([1.0, 0.0, 1.0]), -yaw)   # (T, 22, 3) facing +z
    vel = rotate_yaw(np.diff(j, axis=0), -yaw[:-1])                  # (T-1, 22, 3)
    gap = max(LOOP_MIN_FRAMES, n // 2)
    a = np.arange(max(1, n // 3))[:, None]                           # (A, 1)
    b = np.arange(n - 1)[None]                                       # (1, T-1)
    cost = (np.linalg.norm(pose[b] - pose[a], axis=-1).mean(-1)
            + _LOOP_VEL_WEIGHT * np.linalg.norm(vel[b] - vel[a], axis=-1).mean(-1))    # (A, T-1)
    cost = np.where(b >= a + gap, cost, np.inf)
    if not np.isfinite(cost).any():
        return 0, n - 2
    i, k = np.unravel_index(int(np.argmin(cost)), cost.shape)
    return int(i), int(k)


def loop_clip(joints: np.ndarray, frames: int, rng: np.random.Generator | None = None,
              pair: tuple[int, int] | None = None) -> tuple[np.ndarray, tuple[int, int], int]:
    """``joints`` ``(T, 22, 3)`` played on to ``frames`` frames at its own pace, its loop frames
    ``(a, b)`` (:func:`loop_points`, or ``pair``) and the frame it starts from (random in
    ``[0, b − a)`` with ``rng``, else 0): the clip runs to frame b, then again from frame a + 1
    to b, and so on, each repeat turned and moved so that its frame a stands where the last
    frame b stood; what remains of the pose difference at a seam fades out over the repeat's
    first ``LOOP_BLEND`` frames."""
    j = np.asarray(joints, dtype=np.float64)
    a, b = loop_points(j) if pair is None else pair
    yaw = facing_yaw(j[[a, b]])
    root = j[a, 0] * np.array([1.0, 0.0, 1.0])
    out = [j[:b + 1]]
    skip = int(rng.integers(0, b - a)) if rng is not None else 0
    turn = 0.0                              # the current repeat's turn about its frame a
    total = b + 1
    fade = np.clip(1.0 - np.arange(1, b - a + 1) / LOOP_BLEND, 0.0, 1.0)[:, None, None]
    while total < frames + skip:
        # place clip frame a where the output's last frame stands (the pelvis and its facing)
        last = out[-1][-1]
        turn = yaw[1] - yaw[0] + turn
        seg = rotate_yaw(j[a:b + 1] - root, np.full(b - a + 1, turn)) + last[0] * np.array([1.0, 0.0, 1.0])
        out.append(seg[1:] + fade * (last - seg[0]))                # the seam's pose difference fades
        total += b - a
    return np.concatenate(out)[skip:skip + frames], (a, b), skip


class RetrievalBank:
    """Clips ``[sum T, 22, 3]`` (offsets per clip) + captions with their text embeddings."""

    def __init__(self, pelvis: np.ndarray, local: np.ndarray, offsets: np.ndarray, clip_ids: list[str],
                 captions: list[str], caption_clip: np.ndarray, caption_mirror: np.ndarray,
                 caption_emb: torch.Tensor, text_encoder: str, fingerprint: str,
                 kinds: list[str] | None = None, pair_kind: np.ndarray | None = None,
                 kind_weight: torch.Tensor | None = None, kind_bias: torch.Tensor | None = None) -> None:
        """``kinds`` / ``pair_kind`` ``(clips, 2)`` (index into ``kinds``, -1 unknown) /
        ``kind_weight [D, K]`` / ``kind_bias [K]``: the optional kind classifier (None: rank by
        caption similarity alone, as a bank built before it)."""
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
        self._backwardness: np.ndarray | None = None
        self._pelvis_speed: list[np.ndarray] | None = None
        self._loop_points: dict[int, tuple[int, int]] = {}   # per clip (a mirror loops at the same frames)
        given = [v is not None for v in (kinds, pair_kind, kind_weight, kind_bias)]
        if any(given) and not all(given):
            raise ValueError("retrieval bank: the kind classifier is incomplete")
        if all(given):
            k = len(kinds)
            if (pair_kind.shape != (n, 2) or pair_kind.min() < -1 or pair_kind.max() >= k
                    or tuple(kind_weight.shape) != (self.caption_emb.shape[1], k) or tuple(kind_bias.shape) != (k,)):
                raise ValueError("retrieval bank: the kind classifier does not match the bank")
        self.kinds, self.pair_kind = (list(kinds), np.asarray(pair_kind, dtype=np.int64)) if all(given) else (None, None)
        self.kind_weight = kind_weight.float() if all(given) else None
        self.kind_bias = kind_bias.float() if all(given) else None
        # (captions,) each caption's clip's kind index (-1 unknown): read by every query
        self.caption_kind = (caption_kind(self.pair_kind, caption_clip, caption_mirror)
                             if self.kinds is not None else None)
        # (captions,) the one side each caption names: "left" / "right" / "" (none or both)
        self.caption_side = np.array([named_side(c) or "" for c in captions])
        # (captions,) how many hands each caption names: "one" / "both" / "" (neither)
        self.caption_hands = np.array([named_hands(c) or "" for c in captions])
        # (captions, styles) which styles each caption names, "normal" left out (a normal walk is
        # what an unstyled prompt asks for)
        named = [caption_styles(c) - {"normal"} for c in captions]
        self.style_names = sorted(set().union(*named))
        self.caption_styles = np.array([[st in n for st in self.style_names] for n in named], dtype=bool
                                       ).reshape(len(captions), len(self.style_names))
        # (captions,) the styled captions STYLE_PENALTY may apply to: not those of a kind whose every
        # caption names a style (the bank's bows: its plain bow is a test take), where it only
        # handed an unstyled prompt to another kind ("someone bends at the waist to greet a
        # guest" started from a plain raise of both hands)
        styled = self.caption_styles.any(1)
        self.style_penalised = styled.copy()
        if self.caption_kind is not None:
            plain_kinds = np.unique(self.caption_kind[~styled])
            self.style_penalised &= (self.caption_kind < 0) | np.isin(self.caption_kind, plain_kinds)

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
        cap_clip_a, cap_mirror_a = np.asarray(cap_clip, dtype=np.int64), np.asarray(cap_mirror, dtype=bool)
        classifier = cls._kind_classifier([meta.get(mid, {}) for mid in kept], emb, cap_clip_a, cap_mirror_a)
        return cls(np.concatenate(pelvis), np.concatenate(local), np.asarray(offsets, dtype=np.int64), kept,
                   captions, cap_clip_a, cap_mirror_a, emb.to(torch.float16), getattr(text_encoder, "name", "?"),
                   stats_fingerprint(feature_norm), *classifier)

    @staticmethod
    def _kind_classifier(entries: list[dict[str, Any]], emb: torch.Tensor, cap_clip: np.ndarray,
                         cap_mirror: np.ndarray) -> tuple[Any, Any, Any, Any]:
        """``(kinds, pair_kind, weight, bias)`` for clips' ``meta.json`` ``entries`` and their
        captions, or four Nones when fewer than two kinds are labelled."""
        from omni.data.captions import motion_kind

        names = [[motion_kind(e, False), motion_kind(e, True)] for e in entries]
        kinds = sorted({k for pair in names for k in pair if k is not None})
        if len(kinds) < 2:
            return None, None, None, None
        index = {k: i for i, k in enumerate(kinds)}
        pair_kind = np.array([[index.get(k, -1) if k is not None else -1 for k in pair] for pair in names],
                             dtype=np.int64)
        of_caption = caption_kind(pair_kind, cap_clip, cap_mirror)
        known = of_caption >= 0
        weight, bias = fit_kind_classifier(emb[torch.from_numpy(known)], of_caption[known], len(kinds))
        return kinds, pair_kind, weight, bias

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
        if self.kinds is not None:
            tensors.update({"pair_kind": torch.from_numpy(self.pair_kind), "kind_weight": self.kind_weight.contiguous(),
                            "kind_bias": self.kind_bias.contiguous()})
            meta["kinds"] = self.kinds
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
        meta = read_meta_json(meta_path, "retrieval bank", BANK_FORMAT)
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
        classifier = (list(meta["kinds"]), t["pair_kind"].numpy(), t["kind_weight"], t["kind_bias"]) \
            if "kinds" in meta and "pair_kind" in t else (None, None, None, None)
        return cls(t["pelvis"].numpy(), t["local"].numpy(), t["offsets"].numpy(), list(meta["clip_ids"]),
                   list(meta["captions"]), t["caption_clip"].numpy(), t["caption_mirror"].numpy().astype(bool),
                   t["caption_emb"], meta["text_encoder"], meta["fingerprint"], *classifier)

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

    def kind_probs(self, text_emb: torch.Tensor) -> np.ndarray | None:
        """``(K,)`` the probability that a prompt (pooled embedding ``[D]``) asks for each of
        :attr:`kinds`; None for a bank without the classifier."""
        if self.kinds is None:
            return None
        q = self._unit_query(text_emb)
        return torch.softmax(KIND_TEMPERATURE * q @ self.kind_weight + self.kind_bias, -1).numpy().astype(np.float64)

    def kind_of(self, clip: int, mirror: bool) -> str | None:
        """The kind of motion of bank clip ``clip`` (mirrored or not), None if unknown."""
        if self.kinds is None or self.pair_kind[clip, int(mirror)] < 0:
            return None
        return self.kinds[int(self.pair_kind[clip, int(mirror)])]

    def _unit_query(self, text_emb: torch.Tensor) -> torch.Tensor:
        q = torch.nn.functional.normalize(text_emb.detach().float().reshape(1, -1).cpu(), dim=-1)
        if q.shape[1] != self.caption_emb.shape[1]:
            raise ValueError(f"retrieval bank: query has {q.shape[1]} dims, the bank {self.caption_emb.shape[1]}")
        return q[0]

    def caption_scores(self, text_emb: torch.Tensor, prompt: str | None = None) -> np.ndarray:
        """``(captions,)`` each caption's relevance to a prompt (pooled embedding ``[D]``; its
        words ``prompt``, when given): its cosine similarity plus ``KIND_WEIGHT`` × the
        probability that the prompt asks for its clip's kind, minus ``SIDE_PENALTY`` if it names
        the other side than the prompt, ``HANDS_PENALTY`` if it names one hand where the prompt
        names both or the reverse, and ``STYLE_PENALTY`` if it names a style the prompt does not
        (see the module docstring)."""
        scores = (self.caption_emb @ self._unit_query(text_emb)).numpy().astype(np.float64)
        probs = self.kind_probs(text_emb)
        if probs is not None:
            kind = self.caption_kind
            scores = scores + KIND_WEIGHT * np.where(kind >= 0, probs[np.maximum(kind, 0)], 0.0)
        side = named_side(prompt) if prompt else None
        if side is not None:
            scores = scores - SIDE_PENALTY * (self.caption_side == swap_sides(side))
        hands = named_hands(prompt) if prompt else None
        if hands is not None:
            scores = scores - HANDS_PENALTY * (self.caption_hands == ("one" if hands == "both" else "both"))
        if prompt:
            asked = np.isin(self.style_names, list(named_styles(prompt)))
            unasked = self.style_penalised & ~self.caption_styles[:, asked].any(1)
            scores = scores - STYLE_PENALTY * unasked
        return scores

    def text_scores(self, text_emb: torch.Tensor, prompt: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Each (clip, mirrored) pair's best caption relevance (:meth:`caption_scores`) to a
        pooled text embedding ``[D]`` (and the prompt's words) ``(clips, 2)`` (``-inf`` for a
        pair without captions) and that caption's index ``(clips, 2)`` (-1)."""
        scores = self.caption_scores(text_emb, prompt)
        pair = self.caption_clip * 2 + self.caption_mirror.astype(np.int64)
        order = np.lexsort((scores, pair))                   # by pair, best caption last
        last = np.r_[pair[order][1:] != pair[order][:-1], True]
        best, idx = np.full(2 * len(self), -np.inf), np.full(2 * len(self), -1, dtype=np.int64)
        best[pair[order][last]], idx[pair[order][last]] = scores[order][last], order[last]
        best, idx = best.reshape(-1, 2), idx.reshape(-1, 2)
        if self.pair_kind is not None and prompt and not mentions_side(prompt):
            # A clip and its mirror image are one motion of the same kind (a bow, a goodbye with
            # either hand) whose captions were drawn apart ("a man takes a bow." / "a man bows."):
            # to a prompt that mentions no side, both are as relevant as the better of them. Left
            # apart, a prompt matching one of them best started every variation from that one.
            # Not a turn or a one-handed wave: their mirror is another kind.
            same = (self.pair_kind[:, 0] == self.pair_kind[:, 1]) & (self.pair_kind[:, 0] >= 0)
            better = same[:, None] & (best[:, ::-1] > best)
            best, idx = np.where(better, best[:, ::-1], best), np.where(better, idx[:, ::-1], idx)
        return best, idx

    def control_fit(self, target: np.ndarray, mask: np.ndarray, length: int, stride: int = 4,
                    clips: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """How well each clip already meets a control, as the sampler would start from it.

        For every (clip, mirrored) pair and every ``length + 1``-frame window (start every
        ``stride`` frames; a shorter clip is brought to the window by :func:`extend`), the window is put
        where :func:`joints_to_features` puts a motion (floor at its lowest point, pelvis xz at
        the origin, facing +z at its first frame) and compared with ``target`` ``(T, 22, 3)``
        on the axes of ``mask`` ``(T, 22, 3)`` bool. Returns the RMS keyframe error in metres
        ``(clips, 2)`` of each pair's best window, and that window's start ``(clips, 2)``
        (-1: extended); only the clip indices ``clips`` are measured when given (the rest inf)."""
        keyed = np.argwhere(mask[:length].any(-1))                 # (K, 2): frame, joint
        if len(keyed) == 0:
            raise ValueError("control_fit: the mask has no keyframe within the length")
        f, j = keyed[:, 0], keyed[:, 1]
        tgt, axes = target[f, j].astype(np.float64), mask[f, j].astype(np.float64)   # (K, 3)
        err = np.full((len(self), 2), np.inf)
        start = np.full((len(self), 2), -1, dtype=np.int64)
        for c in range(len(self)) if clips is None else clips:
            base = self.joints(int(c)).astype(np.float64)
            for m, joints in enumerate((base, mirror_joints(base))):
                if len(joints) >= length + 1:
                    starts = np.arange(0, len(joints) - length, stride)
                    floor = np.lib.stride_tricks.sliding_window_view(joints[:, :, 1].min(1), length + 1)[starts].min(1)
                    keys = joints[starts[:, None] + f[None], j[None]]           # (W, K, 3)
                    first = joints[starts]                                       # (W, 22, 3)
                else:
                    window = self._extend(int(c), joints, length + 1)[0]
                    starts, floor = np.array([-1]), window[:, :, 1].min(keepdims=True).reshape(1)
                    keys, first = window[f, j][None], window[:1]
                keys = keys.copy()
                keys[..., [0, 2]] -= first[:, None, 0, [0, 2]]        # pelvis of frame 0 at the origin
                keys[..., 1] -= floor[:, None]                        # floor at the window's lowest point
                placed = rotate_yaw(keys, -facing_yaw(first))         # frame 0 facing +z
                rms = np.sqrt((((placed - tgt) * axes) ** 2).sum(-1).mean(-1))  # (W,)
                best = int(np.argmin(rms))
                err[c, m], start[c, m] = rms[best], starts[best]
        return err, start

    def pace_fit(self, path: np.ndarray, clips: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """How well each clip can walk a pelvis route ``path`` ``(P, 2)``
        (:func:`omni.path_warp.speed_mismatch`): cost ``(clips, 2)`` and best start ``(clips, 2)``
        (a mirrored clip walks at the same pace); only the clip indices ``clips`` are measured
        when given (the rest inf)."""
        from omni.path_warp import pace_mismatch, track_speed

        if self._pelvis_speed is None:   # each clip's low-passed pelvis speed, measured once
            self._pelvis_speed = [track_speed(self.pelvis[self.offsets[c]:self.offsets[c + 1]][:, [0, 2]])
                                  for c in range(len(self))]
        want = track_speed(path)
        cost = np.full((len(self), 2), np.inf)
        start = np.zeros((len(self), 2), dtype=np.int64)
        for c in range(len(self)) if clips is None else clips:
            cost[c], start[c] = pace_mismatch(self._pelvis_speed[c], want)
        return cost, start

    def loop_points(self, clip: int) -> tuple[int, int]:
        """Clip ``clip``'s :func:`loop_points` (cached: control fits measure every short clip)."""
        if clip not in self._loop_points:
            self._loop_points[clip] = loop_points(self.joints(clip))
        return self._loop_points[clip]

    def _extend(self, clip: int, joints: np.ndarray, frames: int, rng: np.random.Generator | None = None
                ) -> tuple[np.ndarray, str]:
        """:func:`extend` of clip ``clip`` (``joints``: it, maybe mirrored), with its cached loop
        frames when it is short enough to loop."""
        loops = len(joints) * MAX_STRETCH < frames
        return extend(joints, frames, rng, self.loop_points(clip) if loops else None)

    def backwardness(self) -> np.ndarray:
        """``(clips,)`` how far each clip travels other than the way it faces, over its moving
        frames: 0 walking forwards, 0.5 sideways, 1 backwards (cached)."""
        if self._backwardness is None:
            out = np.zeros(len(self))
            for c in range(len(self)):
                joints = self.joints(c).astype(np.float64)
                travel = np.diff(joints[:, 0, [0, 2]], axis=0)
                moving = np.linalg.norm(travel, axis=-1) > 0.01           # faster than 0.2 m/s
                if moving.any():
                    yaw = facing_yaw(joints[:-1][moving])
                    facing = np.stack([np.sin(yaw), np.cos(yaw)], -1)
                    unit = travel[moving] / np.linalg.norm(travel[moving], axis=-1, keepdims=True)
                    out[c] = (1.0 - float((facing * unit).sum(-1).mean())) / 2.0
            self._backwardness = out
        return self._backwardness

    def starts(self, text_emb: torch.Tensor, length: int, target: np.ndarray | None = None,
               mask: np.ndarray | None = None, k: int = 8, margin: float = 0.05,
               prompt: str | None = None) -> list[Start]:
        """The best starting clips for a ``length``-frame motion of a prompt (pooled embedding
        ``[D]``, its words ``prompt``) and its control (``target`` / ``mask`` ``(length, 22, 3)``),
        best first, those within ``margin`` of the best (at most ``k``):

        - a pelvis route (:func:`omni.path_warp.pelvis_path`): caption relevance minus the
          pace mismatch over ``PATH_PACE_SCALE`` — a walk to lay onto the route;
        - any other control: caption relevance minus the RMS keyframe fit over
          ``CONTROL_FIT_SCALE`` (:meth:`control_fit`), each with its best window;
        - with a control, only clips within ``TEXT_SHORTLIST_MARGIN`` of the best caption compete
          (for a route, unless none of them walks it within ``MAX_PACE_COST``: then any clip
          competes, walking forwards preferred (:meth:`backwardness`); for keyframes,
          none within ``MAX_FIT_M`` falls back to the prompt alone);
        - no control: caption relevance, clips long enough first, a random window.
        """
        from omni.path_warp import pelvis_path

        controlled = mask is not None and bool(np.asarray(mask)[:length].any())
        path = pelvis_path(np.asarray(target), np.asarray(mask), length) if controlled else None
        if not controlled:
            found = self.query(text_emb, k=2 * k, min_length=length + 1, margin=margin, prompt=prompt)
            found = [m for m in found if m.score >= found[0].score - margin]
            # each clip once before any twice (a mirror image of a wave both hands is the same
            # wave): variations taken in turn go through the clips before their mirror images
            seen: set[int] = set()
            firsts, repeats = [], []
            for m in found:
                (repeats if m.clip in seen else firsts).append(m)
                seen.add(m.clip)
            found = firsts + repeats
            return [Start(m.clip, m.mirror, None, None, m.score, m.caption, {}) for m in found[:k]]
        text, caption = self.text_scores(text_emb, prompt)
        # The prompt chooses what kind of motion; the control, which of those: only clips close
        # to the best caption compete on fit (measured: a free-for-all put a dance under
        # "walking" and a walk under "waving" when the control's fit outweighed the words).
        shortlist = text >= text.max() - TEXT_SHORTLIST_MARGIN
        listed = np.flatnonzero(shortlist.any(1))
        borrowed = False
        if path is None:
            fit, begin = self.control_fit(np.asarray(target), np.asarray(mask), length, clips=listed)
            if not fit[shortlist].min() <= MAX_FIT_M:
                # no clip of the prompt's kind is near the keyframes: the fit would only pick the
                # least bad of poor starts (measured: the chair preset's legs grazed the chair by 3 cm)
                return self.starts(text_emb, length, k=k, margin=margin, prompt=prompt)
            score = np.where(shortlist, text - fit / CONTROL_FIT_SCALE, -np.inf)
            name = "fit_m"
        else:
            fit, begin = self.pace_fit(path, clips=listed)
            name = "pace_cost"
            borrowed = not fit[shortlist].min() <= MAX_PACE_COST
            if not borrowed:
                score = np.where(shortlist, text - fit / PATH_PACE_SCALE, -np.inf)
            else:
                # a route none of the prompt's clips can walk (a violinist on a circle) is walked
                # by the best forward walker of any caption: a glide is no way to follow a path
                fit, begin = self.pace_fit(path)
                score = text - (fit + self.backwardness()[:, None]) / PATH_PACE_SCALE
        order = np.argsort(-score, axis=None)[:k]
        order = order[score.flat[order] >= score.flat[order[0]] - margin]
        return [Start(int(o) // 2, bool(o % 2), int(begin.flat[o]), path, float(text.flat[o]),
                      self.captions[int(caption.flat[o])] if caption.flat[o] >= 0 else "",
                      {name: round(float(fit.flat[o]), 4)}, borrowed=borrowed)
                for o in order]

    def window(self, start: Start, length: int, rng: np.random.Generator) -> tuple[np.ndarray, str]:
        """``(length + 1, 22, 3)`` joints of a :class:`Start` and how they were cut: laid onto its
        route, its own window (a control's fit), a gesture's first frames, any other clip's
        random window, or (a short clip) time-stretched, held or looped (:func:`extend`)."""
        from omni.path_warp import warp_onto_path

        joints = self.joints(start.clip, start.mirror)
        if start.path is not None:
            return warp_onto_path(joints, start.frame, start.path, length + 1), f"walked from frame {start.frame}"
        if len(joints) >= length + 1:
            # a gesture from where its action starts (a random window cut off a wave's raise: "a
            # man is waving his right hand" began with the hand up, "a person waving both arms over
            # the head" with both up); a gait or a kicking, dancing sequence from any frame (from
            # its first, two samples of a kick were one: diversity 0.35 -> 0.04 m)
            a = start.frame if start.frame is not None else 0 if pelvis_speed(joints) < IN_PLACE_SPEED_M_S \
                else int(rng.integers(0, len(joints) - length))
            return joints[a:a + length + 1], f"frames {a}..{a + length}"
        # a controlled start (frame -1) was fitted from the loop's first frame: keep it there
        return self._extend(start.clip, joints, length + 1, rng if start.frame is None else None)

    def query(self, text_emb: torch.Tensor, k: int = 8, min_length: int = 0, margin: float = 0.05,
              prompt: str | None = None) -> list[Match]:
        """The ``k`` best (clip, mirror) pairs for a pooled text embedding ``[D]`` (and the
        prompt's words) by caption relevance (:meth:`caption_scores`), best first. Among matches
        within ``margin`` of the best score, clips of at least ``min_length`` frames go first (a
        clip long enough needs no time-stretching), and if none is, the longest (a 45-frame run
        stretched 2.7x rather than a 27-frame one 4.5x)."""
        score, caption = self.text_scores(text_emb, prompt)             # (clips, 2) each
        flat = score.reshape(-1)
        order = np.argsort(-flat, kind="stable")
        order = order[np.isfinite(flat[order])]
        lengths = np.repeat(np.diff(self.offsets), 2)                      # per (clip, mirror) pair
        # every pair within the margin competes on length, not only the first few by score:
        # a prompt that is some short clips' exact caption ("a person walks forward.") would
        # otherwise time-stretch a 47-frame walk 2.6x while long walks score 0.01 less (measured)
        close = flat[order] >= (flat[order[0]] if len(order) else 0.0) - margin
        # within the margin: long enough first, else the longest (the least stretched); then relevance
        near = order[close][np.argsort(-np.minimum(lengths[order[close]], min_length), kind="stable")]
        ranked = np.concatenate([near, order[~close]])[:k]
        return [Match(int(o) // 2, bool(o % 2), float(flat[o]), self.captions[int(caption.flat[o])], int(lengths[o]),
                      self.clip_ids[int(o) // 2]) for o in ranked]
