"""Contrastive training of the T2M text–motion evaluator (Guo et al. ``train_tex_mot_match.py``).

Per batch (T2M ``TextMotionMatchTrainer``): motion and text embeddings of the positive pairs are
pulled together (``d²``) and, for negatives made by shifting the motion embeddings by a random
offset within the batch, pushed beyond the margin (``max(0, margin − d)²``); margin 10, Adam
lr 1e-4, gradient norm clipped to 0.5 per encoder. Data: our ``MotionDataset`` (random caption,
unit-length crop) normalised with the evaluator's T2M-convention statistics (``feat_bias=25`` on
the train split). Deviations, deliberate: the shift is drawn in 1..B−1 (T2M's ``randint(0, B−1)``
can pick 0 and label a positive pair negative); the movement encoder is trained jointly unless
``pretrain_epochs > 0`` runs T2M's movement auto-encoder pre-training first (then it is frozen,
as in T2M). The checkpoint with the lowest validation loss is kept (T2M's ``finest.tar``).
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from torch import Tensor
from tqdm.auto import tqdm

from omni.data.captions import pos_tokens
from omni.data.loader import MotionDataset, load_split_ids, make_loader
from omni.motion.normalization import FeatureNorm, compute_feature_stats

from . import metrics
from .evaluator import EVAL_FEAT_BIAS, EvaluatorConfig, MovementConvDecoder, TextMotionEvaluator
from .words import WordVectorizer, parse_tokens, vocabulary_from_token_lists


@dataclass
class EvaluatorTrainConfig:
    """Options of ``python -m omni train-evaluator``."""

    preset: str = "small"
    word_vectors: str = "spacy"
    epochs: int = 40
    batch_size: int = 32
    lr: float = 1e-4
    margin: float = 10.0
    clip_norm: float = 0.5
    pretrain_epochs: int = 0
    seed: int = 0
    max_steps: int | None = None          # stop after this many contrastive steps in total
    time_limit_min: float | None = None   # stop (and save) after this many minutes of this run

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: must be >= 1, got {getattr(self, name)}")
        if self.batch_size < 2:
            raise ValueError("batch_size: contrastive negatives need at least 2 items per batch")
        if self.lr <= 0 or self.margin <= 0:
            raise ValueError(f"lr and margin: must be positive, got {self.lr}, {self.margin}")


# ----------------------------------------------------------------------------- text tokens
def caption_tokens(root: str | Path) -> dict[str, list[str]]:
    """caption -> ``word/POS`` tokens from every ``texts/*.txt`` (HumanML3D's own tagging)."""
    table: dict[str, list[str]] = {}
    for path in sorted((Path(root) / "texts").glob("*.txt")):
        for line in path.read_text(encoding="utf-8").splitlines():
            parts = line.strip().split("#")
            if len(parts) >= 2 and parts[0].strip() and parts[1].strip():
                table.setdefault(parts[0].strip(), parse_tokens(parts[1]))
    return table


class TokenLookup:
    """Captions -> tokens: the dataset's own tags, else our rule-based tagger (the builder's)."""

    def __init__(self, table: dict[str, list[str]]) -> None:
        self.table = table

    def __call__(self, captions: list[str]) -> list[list[str]]:
        return [self.table.get(c.strip()) or pos_tokens(c) for c in captions]


def evaluator_stats(root: str | Path) -> FeatureNorm:
    """T2M-convention feature statistics (``feat_bias=25``) of the train split."""
    root = Path(root)
    feats = [np.load(root / "new_joint_vecs" / f"{i}.npy") for i in load_split_ids(root, "train")
             if (root / "new_joint_vecs" / f"{i}.npy").is_file()]
    return FeatureNorm(*compute_feature_stats(feats, feat_bias=EVAL_FEAT_BIAS))


def build_evaluator(root: str | Path, cfg: EvaluatorTrainConfig) -> TextMotionEvaluator:
    """A fresh evaluator: word table over the dataset vocabulary + train-split statistics."""
    table = caption_tokens(root)
    if not table:
        raise ValueError(f"data: no captions found in {Path(root) / 'texts'}")
    vectorizer = WordVectorizer.build(vocabulary_from_token_lists(table.values()), source=cfg.word_vectors)
    config = EvaluatorConfig.preset(cfg.preset, dim_word=vectorizer.dim, word_vectors=cfg.word_vectors)
    torch.manual_seed(cfg.seed)
    return TextMotionEvaluator(config, vectorizer, evaluator_stats(root))


# ----------------------------------------------------------------------------- losses
def contrastive_loss(a: Tensor, b: Tensor, negative: bool, margin: float) -> Tensor:
    """T2M ``ContrastiveLoss``: mean ``d²`` (positives) or ``max(0, margin − d)²`` (negatives)."""
    d = F.pairwise_distance(a, b, keepdim=True)
    return torch.mean(torch.clamp(margin - d, min=0.0) ** 2) if negative else torch.mean(d ** 2)


def matching_losses(model: TextMotionEvaluator, batch: dict[str, Any], tokens: list[list[str]],
                    margin: float, rng: np.random.Generator, freeze_movement: bool = False
                    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """(loss_pos, loss_neg, text_emb [B, E], motion_emb [B, E]) of one batch."""
    motion, lens = model.prepare_motion(batch["features"], batch["lengths"], normalized=True)
    if freeze_movement:
        movements = model.movement_encoder(motion).detach()
        m_lens = torch.clamp(lens // model.config.unit_length, min=1, max=movements.shape[1])
        motion_emb = model.motion_encoder(movements, m_lens)
    else:
        motion_emb = model.embed_motion(motion, lens)
    text_emb = model.embed_text(*model.prepare_text(tokens))
    b = text_emb.shape[0]
    shift = int(rng.integers(1, b))  # never 0: a zero shift would label positives as negatives
    mis = motion_emb[(torch.arange(b) + shift) % b]
    return (contrastive_loss(text_emb, motion_emb, False, margin),
            contrastive_loss(text_emb, mis, True, margin), text_emb, motion_emb)


# ----------------------------------------------------------------------------- state
def _save_state(out: Path, model: TextMotionEvaluator, opt: torch.optim.Optimizer, state: dict,
                cfg: EvaluatorTrainConfig) -> None:
    save_file({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()},
              str(out / "last.safetensors"))
    torch.save({"optimizer": opt.state_dict()}, out / "trainer_state.pt")
    (out / "training.json").write_text(json.dumps({**state, "train_config": asdict(cfg)}, indent=1))


def _evaluate(model: TextMotionEvaluator, dataset: MotionDataset | None, tokens: TokenLookup,
              cfg: EvaluatorTrainConfig) -> dict[str, float]:
    """Validation loss and R-precision (deterministic: fixed crops, captions and shifts)."""
    if dataset is None:
        return {}
    model.eval()
    rng = np.random.default_rng(cfg.seed)
    pos = neg = 0.0
    n = 0
    texts, motions = [], []
    loader = make_loader(dataset, min(cfg.batch_size, len(dataset)), shuffle=False, bucket=False,
                         drop_last=len(dataset) >= cfg.batch_size)
    with torch.no_grad():
        for batch in loader:
            if len(batch["text"]) < 2:
                continue
            lp, ln, t, m = matching_losses(model, batch, tokens(batch["text"]), cfg.margin, rng)
            pos, neg, n = pos + float(lp), neg + float(ln), n + 1
            texts.append(t.cpu().numpy())
            motions.append(m.cpu().numpy())
    model.train()
    if n == 0:
        return {}
    r = metrics.r_precision(np.concatenate(texts), np.concatenate(motions), batch=cfg.batch_size)
    return {"val_loss": (pos + neg) / n, "val_loss_pos": pos / n, "val_loss_neg": neg / n,
            "val_top1": float(r[0]), "val_top3": float(r[2])}


# ----------------------------------------------------------------------------- pre-training
def pretrain_movement(model: TextMotionEvaluator, loader, epochs: int, lr: float, progress: bool) -> list[float]:
    """T2M decomposition pre-training: L1 reconstruction + 1e-3 sparsity + 1e-3 smoothness."""
    c = model.config
    decoder = MovementConvDecoder(c.dim_movement_latent, c.dim_movement_enc_hidden, c.dim_movement_input)
    opt = torch.optim.Adam(list(model.movement_encoder.parameters()) + list(decoder.parameters()), lr=lr)
    losses = []
    for _ in tqdm(range(epochs), desc="movement pre-training", disable=not progress):
        for batch in loader:
            motion, lens = model.prepare_motion(batch["features"], batch["lengths"], normalized=True)
            t = (motion.shape[1] // 4) * 4
            motion = motion[:, :t]
            latents = model.movement_encoder(motion)
            rec = decoder(latents)
            loss = (F.l1_loss(rec, motion) + 1e-3 * latents.abs().mean()
                    + 1e-3 * F.l1_loss(latents[:, 1:], latents[:, :-1]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss))
    return losses


# ----------------------------------------------------------------------------- main loop
def train_evaluator(data: str | Path, out: str | Path, cfg: EvaluatorTrainConfig | None = None,
                    resume: bool = False, progress: bool = True) -> dict[str, Any]:
    """Train (or resume) an evaluator on ``data``'s train split; writes the folder ``out``.

    ``out`` gets the evaluator folder (lowest validation loss; see TextMotionEvaluator.save) plus
    ``last.safetensors`` / ``trainer_state.pt`` / ``training.json`` to resume (``resume=True``;
    ``cfg.epochs`` is the total, so a resumed run continues to it). Returns the
    training summary (losses per epoch, steps, seconds, validation metrics).
    """
    cfg = cfg or EvaluatorTrainConfig()
    data, out = Path(data), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tokens = TokenLookup(caption_tokens(data))
    has_state = (out / "training.json").is_file() and (out / "last.safetensors").is_file()
    if has_state and not resume:
        raise ValueError(f"out: {out} already holds an evaluator training run; pass resume (--resume) "
                         "to continue it or choose another folder")
    if resume and not has_state:
        raise ValueError(f"out: nothing to resume in {out} (no training.json / last.safetensors)")
    if resume:
        model = TextMotionEvaluator.load(out)
        model.load_state_dict(load_file(str(out / "last.safetensors")))
        state = json.loads((out / "training.json").read_text())
        state.pop("train_config", None)
    else:
        model = build_evaluator(data, cfg)
        state = {"epoch": 0, "step": 0, "seconds": 0.0, "best_val_loss": None, "history": [],
                 "pretrain_losses": []}
    model.train()
    train_set = MotionDataset(data, "train", mode="train", feature_norm=model.norm, seed=cfg.seed)
    try:
        val_set = MotionDataset(data, "val", mode="train", feature_norm=model.norm, seed=cfg.seed + 1)
    except ValueError:  # no (usable) val split: keep the last weights instead of the finest
        val_set = None
    bs = min(cfg.batch_size, len(train_set))
    if bs < 2:
        raise ValueError(f"data: the train split of {data} has {len(train_set)} item(s); need at least 2")
    loader = make_loader(train_set, bs, shuffle=True, bucket=False, drop_last=True, seed=cfg.seed)

    freeze = cfg.pretrain_epochs > 0
    if freeze and not state["pretrain_losses"]:
        state["pretrain_losses"] = pretrain_movement(model, loader, cfg.pretrain_epochs, cfg.lr, progress)
    params = list(model.text_encoder.parameters()) + list(model.motion_encoder.parameters())
    if not freeze:
        params += list(model.movement_encoder.parameters())
    opt = torch.optim.Adam(params, lr=cfg.lr)
    if resume and (out / "trainer_state.pt").is_file():
        opt.load_state_dict(torch.load(out / "trainer_state.pt", weights_only=True)["optimizer"])

    rng = np.random.default_rng([cfg.seed, state["step"]])
    start = time.time()
    stop = False
    bar = tqdm(total=cfg.epochs, initial=state["epoch"], desc="train-evaluator", disable=not progress)
    while state["epoch"] < cfg.epochs and not stop:
        train_set.set_epoch(state["epoch"])
        sums = np.zeros(2)
        n = 0
        for batch in loader:
            lp, ln, _, _ = matching_losses(model, batch, tokens(batch["text"]), cfg.margin, rng, freeze)
            loss = lp + ln
            opt.zero_grad()
            loss.backward()
            for module in (model.text_encoder, model.motion_encoder, model.movement_encoder):
                torch.nn.utils.clip_grad_norm_(module.parameters(), cfg.clip_norm)
            opt.step()
            sums += [lp.item(), ln.item()]
            n += 1
            state["step"] += 1
            if cfg.max_steps is not None and state["step"] >= cfg.max_steps:
                stop = True
            if cfg.time_limit_min is not None and time.time() - start > cfg.time_limit_min * 60:
                stop = True
            if stop:
                break
        state["epoch"] += 1
        record = {"epoch": state["epoch"], "step": state["step"],
                  "loss_pos": sums[0] / max(n, 1), "loss_neg": sums[1] / max(n, 1),
                  **_evaluate(model, val_set, tokens, cfg)}
        state["history"].append(record)
        val = record.get("val_loss")
        if val_set is None or state["best_val_loss"] is None or val < state["best_val_loss"]:
            state["best_val_loss"] = val
            model.save(out, extra={"source_data": str(data), "epoch": state["epoch"], "step": state["step"],
                                   "val": {k: v for k, v in record.items() if k.startswith("val")}})
        state["seconds"] += time.time() - start
        start = time.time()
        _save_state(out, model, opt, state, cfg)
        bar.update(1)
        bar.set_postfix(loss=f"{record['loss_pos'] + record['loss_neg']:.3f}",
                        val=f"{val:.3f}" if val is not None else "-")
    bar.close()
    return state
