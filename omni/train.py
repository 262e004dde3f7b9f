"""Trainer for CMDM (spec §7, §4.3): ``python -m omni train --data DIR --config small --out DIR``.

Masked MSE on x0 (``masked_l2``), uniform t, text dropout inside the model, hints sampled from
the ground truth by the data loader, optional training-time spatial guidance on x_t, AdamW
(weight decay 0, constant lr by default), periodic validation loss, a checkpoint folder with
trainer state for an exact ``--resume``, ``--time-limit`` for long CPU runs in pieces, bf16
autocast on CUDA and multi-process DDP under ``torchrun`` (only rank 0 writes).

Reproducibility: the batch order of epoch ``e`` comes from a ``BucketBatchSampler`` seeded with
``seed * 1000 + e`` and item contents from the seeded ``MotionDataset`` (seed, epoch, index); a
resume rebuilds that epoch's batch list, skips the batches already seen (without loading them)
and restores every RNG state saved with the checkpoint, so 2 + 2 steps equal 4 steps.
"""
from __future__ import annotations

import math
import os
import random
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch
import torch.distributed as dist
from torch import Tensor
from tqdm.auto import tqdm

from omni.checkpoint import (TRAINING_FILE, check_checkpoint_target, load_checkpoint, load_official_state_dict,
                             load_trainer_state, save_checkpoint)
from omni.model import CMDM, ModelConfig
from omni.text import TEXT_ENCODER_DIMS, shared_text_encoder

JOINT_SAMPLING = ("official", "any", "multi")
SKIP_GATE_LR_SCALE = 50.0   # the input skip's gate learns at this multiple of the learning rate
LR_SCHEDULES = ("constant", "cosine")


@dataclass
class TrainConfig:
    """Everything a training run needs; ``python -m omni train`` fills it from flags."""

    data: Path
    out: Path
    model: str = "small"  # preset name; ignored when init_from gives a model
    steps: int = 10_000
    batch_size: int = 32
    lr: float = 1e-4
    weight_decay: float = 0.0
    lr_schedule: str = "constant"
    warmup_steps: int = 0
    grad_clip: float = 0.0  # 0 = off (the official code does not clip)
    joint_sampling: str = "official"
    train_guidance: bool = False
    init_from: Path | None = None
    init_control_from_base: bool = False
    resume: bool = False
    device: str = "auto"
    time_limit: float | None = None  # minutes
    val_every: int = 500
    val_batches: int = 8
    save_every: int = 1000
    seed: int = 0
    text_encoder: str = "minilm"
    progress: bool = True
    # bf16 autocast: "auto" = on for CUDA only; "on" also on CPU (AMX CPUs: ~1.5x faster steps,
    # measured 1.17 vs 1.75 s for a small-model batch of 32 x 120 frames on one core; on a CPU
    # without bf16 units, AVX2 only, 15x slower: 63 vs 4.2 s for the default model's batch); "off".
    bf16: str = "auto"
    # Sample-efficiency levers (ours, beyond the official trainer; 0 = official behaviour):
    ema_decay: float = 0.0        # EMA of the weights; the checkpoint's model.safetensors is the EMA
    hint_drop_prob: float = 0.0   # share of items with no control at all (text-only in distribution)
    vel_weight: float = 0.0       # + weight * masked MSE of frame-to-frame differences (anti-jitter)
    accel_weight: float = 0.0     # + weight * masked MSE of second differences (the low-t wobble)
    accel_max_t: int = 1000       # ... only on items noised to t < this (1000 = all of them)
    foot_weight: float = 0.0      # + weight * MDM's foot-contact loss (metres², see foot_contact_l2)
    text_tokens: int | None = None  # per-word text tokens (ModelConfig.text_tokens); None = the model's
    keep_every: int = 0           # also keep a weights-only copy every N steps in <out>_history/ (curves)
    balance_kinds: float = 0.0    # repeat-factor threshold balancing kinds of motion (0 = off; loader.kind_repeats)
    input_skip: bool | None = None  # grow the input skip (ModelConfig.input_skip); None = the model's
    skip_smoothing: bool | None = None  # grow the skip's blur gates (ModelConfig.skip_smoothing); None = the model's
    # train only the skip's blur gates (ModelConfig.skip_smoothing), everything else frozen: a
    # fast fit of newly grown gates (no backward pass through the network)
    fit_skip_smoothing_only: bool = False
    # keep the input skip's gates (skip gate and blur gates) as they are while the rest trains: a
    # joint fine-tune moves them at SKIP_GATE_LR_SCALE x its rate (measured on the shipped model,
    # lr 4e-5, 300 steps: the skip gate's weight moved by 86 % of its norm, the blur gates' by 37 %,
    # and the motion was damped: median acceleration ratio 1.00 -> 0.81)
    freeze_skip_gates: bool = False
    # share of items whose t is drawn from the lower half [0, T/2) instead of [0, T): the regime a
    # retrieval-started sample (init strength 0.5) runs in, where the network damps rare kinds
    low_noise_share: float = 0.0

    def __post_init__(self) -> None:
        self.data, self.out = Path(self.data), Path(self.out)
        self.init_from = Path(self.init_from) if self.init_from else None
        for name in ("steps", "batch_size", "val_every", "save_every", "val_batches"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.joint_sampling not in JOINT_SAMPLING:
            raise ValueError(f"joint_sampling must be one of {JOINT_SAMPLING}, got {self.joint_sampling!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if self.bf16 not in ("auto", "on", "off"):
            raise ValueError(f"bf16 must be 'auto', 'on' or 'off', got {self.bf16!r}")
        if self.text_encoder not in TEXT_ENCODER_DIMS:
            raise ValueError(f"text_encoder must be one of {sorted(TEXT_ENCODER_DIMS)}, got {self.text_encoder!r}")
        if isinstance(self.keep_every, bool) or not isinstance(self.keep_every, int) or self.keep_every < 0:
            raise ValueError(f"keep_every must be a non-negative integer, got {self.keep_every!r}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {self.ema_decay}")
        if not 0.0 <= self.hint_drop_prob <= 1.0:
            raise ValueError(f"hint_drop_prob must be in [0, 1], got {self.hint_drop_prob}")
        if not self.vel_weight >= 0.0:
            raise ValueError(f"vel_weight must be >= 0, got {self.vel_weight}")
        if not self.accel_weight >= 0.0:
            raise ValueError(f"accel_weight must be >= 0, got {self.accel_weight}")
        if isinstance(self.accel_max_t, bool) or not isinstance(self.accel_max_t, int) or not 1 <= self.accel_max_t <= 1000:
            raise ValueError(f"accel_max_t must be an integer in 1..1000, got {self.accel_max_t!r}")
        if not 0.0 <= self.balance_kinds <= 1.0:
            raise ValueError(f"balance_kinds must be in [0, 1], got {self.balance_kinds}")
        if not 0.0 <= self.low_noise_share <= 1.0:
            raise ValueError(f"low_noise_share must be in [0, 1], got {self.low_noise_share}")
        if not self.foot_weight >= 0.0:
            raise ValueError(f"foot_weight must be >= 0, got {self.foot_weight}")
        if self.text_tokens is not None and not (isinstance(self.text_tokens, int) and 0 <= self.text_tokens <= 64):
            raise ValueError(f"text_tokens must be an int in 0..64, got {self.text_tokens!r}")
        if self.time_limit is not None and self.time_limit <= 0:
            raise ValueError(f"time_limit must be > 0 minutes, got {self.time_limit}")
        if self.freeze_skip_gates and self.fit_skip_smoothing_only:
            raise ValueError("freeze_skip_gates and fit_skip_smoothing_only contradict each other: "
                             "one trains only the blur gates, the other everything but the gates")
        if not self.data.is_dir():
            raise ValueError(f"data folder {self.data} does not exist")
        check_checkpoint_target(self.out)  # now, not at the first save minutes into the run


def masked_l2(pred: Tensor, target: Tensor, frame_mask: Tensor) -> Tensor:
    """Official ``masked_l2``: Σ over valid frames and features of (pred − target)² divided by
    (features · valid frames), per sample, then the batch mean. pred/target [B, T, F], mask [B, T]."""
    m = frame_mask.to(pred.dtype).unsqueeze(-1)
    per_sample = ((pred - target) ** 2 * m).sum((1, 2)) / (m.sum((1, 2)) * pred.shape[-1]).clamp_min(1)
    return per_sample.mean()


def masked_velocity_l2(pred: Tensor, target: Tensor, frame_mask: Tensor) -> Tensor:
    """``masked_l2`` of the frame-to-frame differences (pairs of valid frames only): MDM's velocity
    loss, here on the normalised 263-d features, so a prediction that jitters pays for it."""
    return masked_l2(pred[:, 1:] - pred[:, :-1], target[:, 1:] - target[:, :-1], frame_mask[:, 1:] & frame_mask[:, :-1])


def masked_accel_l2(pred: Tensor, target: Tensor, frame_mask: Tensor) -> Tensor:
    """``masked_l2`` of the second differences (triples of valid frames only). At low noise the
    network's x0 error is close to white in time (val batches at t < 100, the shipped model: the
    second differences' MSE is 2.5x the x0 MSE; white noise gives 6x, a smooth error ~0), so this
    term weighs that wobble far more than the motion's own low-frequency content."""
    d2 = lambda x: x[:, 2:] - 2 * x[:, 1:-1] + x[:, :-2]   # noqa: E731
    return masked_l2(d2(pred), d2(target), frame_mask[:, 2:] & frame_mask[:, 1:-1] & frame_mask[:, :-2])


def foot_contact_l2(pred: Tensor, target: Tensor, frame_mask: Tensor, norm: Any) -> Tensor:
    """MDM's foot-contact loss: the mean squared world displacement (metres²) of the predicted
    foot joints (ankles, toes) between frames t and t + 1 where the real motion's contact labels
    say that foot is planted. ``pred`` / ``target`` normalised ``[B, T, 263]``, ``frame_mask``
    bool ``[B, T]``, ``norm`` the features' Mean / Std. The x0 MSE lets a foot slide a centimetre
    a frame at little cost (measured: five denoising steps from t≈100 on a real kick clip moved
    both feet on 92 % of the frames, 7 % in the clip)."""
    from omni.motion import skeleton as sk
    from omni.motion.representation import features_to_joints

    mean = torch.as_tensor(norm.mean, dtype=pred.dtype, device=pred.device)
    std = torch.as_tensor(norm.std, dtype=pred.dtype, device=pred.device)
    feet = features_to_joints(pred * std + mean, check_finite=False)[:, :, [*sk.FOOT_LEFT, *sk.FOOT_RIGHT]]
    contact = (target[:, :-1, sk.FOOT_CONTACT] * std[sk.FOOT_CONTACT] + mean[sk.FOOT_CONTACT]) > 0.5   # [B, T-1, 4]
    weight = contact & (frame_mask[:, 1:] & frame_mask[:, :-1])[..., None]
    step = ((feet[:, 1:] - feet[:, :-1]) ** 2).sum(-1)                                               # [B, T-1, 4]
    return (step * weight).sum() / weight.sum().clamp(min=1)


@torch.no_grad()
def ema_update(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """ema ← decay · ema + (1 − decay) · model, parameter by parameter (buffers copied)."""
    for e, p in zip(ema.parameters(), model.parameters()):
        e.lerp_(p.detach().to(e.dtype), 1.0 - decay)
    for e, b in zip(ema.buffers(), model.buffers()):
        e.copy_(b)


def ema_decay_at(step: int, decay: float) -> float:
    """Warm-up of the EMA decay, min(decay, (1 + k) / (10 + k)), so early averages are not stuck
    at the random init (k = optimiser steps taken so far)."""
    return min(decay, (1.0 + step) / (10.0 + step))


# ----------------------------------------------------------------------------- distributed

@dataclass
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device_kind: str) -> DistInfo:
    """Join the ``torchrun`` process group described by RANK / WORLD_SIZE env vars (if any)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device_kind == "cuda" else "gloo", init_method="env://")
    return DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ValueError(f"device {name!r} requested but CUDA is not available")
        return torch.device(name if ":" in name else f"cuda:{local_rank}")
    if name != "cpu":
        raise ValueError(f"device must be 'auto', 'cpu' or 'cuda[:N]', got {name!r}")
    return torch.device("cpu")


# ----------------------------------------------------------------------------- RNG state

def _rng_state(gen: torch.Generator) -> dict[str, Any]:
    """All RNG streams as weights_only-loadable values (tensors, ints, lists)."""
    np_state = np.random.get_state()
    py_state = random.getstate()
    state = {
        "torch": torch.get_rng_state(), "trainer": gen.get_state(),
        "numpy": [np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), *map(int, np_state[2:4]),
                  float(np_state[4])],
        "python": [py_state[0], list(py_state[1]), py_state[2]],
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any], gen: torch.Generator) -> None:
    torch.set_rng_state(state["torch"])
    gen.set_state(state["trainer"])
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


# ----------------------------------------------------------------------------- text bank

class CaptionBank:
    """The frozen text encoder run once per distinct caption; batches index a device tensor."""

    def __init__(self, encoder, captions: list[str], device: torch.device, progress: bool = True,
                 chunk: int = 256, tokens: int = 0) -> None:
        self.encoder, self.device, self.tokens = encoder, device, tokens
        unique = sorted(set(c.strip() for c in captions))
        rows = [torch.zeros((0, 1 + tokens, encoder.dim) if tokens else (0, encoder.dim))]
        for i in tqdm(range(0, len(unique), chunk), desc="encoding captions", disable=not progress,
                      leave=False):
            rows.append(encoder.encode_condition(unique[i:i + chunk], tokens))
        self.index = {c: i for i, c in enumerate(unique)}
        self.table = torch.cat(rows).to(device)

    def __call__(self, texts: list[str]) -> Tensor:
        """texts (B) -> [B, dim] (or [B, 1 + tokens, dim]) on the bank's device (captions not seen at start are encoded now)."""
        missing = [t for t in dict.fromkeys(s.strip() for s in texts) if t not in self.index]
        if missing:
            self.table = torch.cat([self.table, self.encoder.encode_condition(missing, self.tokens).to(self.device)])
            self.index.update({t: len(self.index) + i for i, t in enumerate(missing)})
        idx = torch.tensor([self.index[t.strip()] for t in texts], device=self.device)
        return self.table[idx]


def dataset_captions(dataset) -> list[str]:
    """Every caption a MotionDataset can emit (for CaptionBank pre-encoding)."""
    return [c for entry in dataset.entries for c in entry.captions]


# ----------------------------------------------------------------------------- trainer

class Trainer:
    """One training run (single process or one DDP rank)."""

    def __init__(self, config: TrainConfig) -> None:
        from omni.data.loader import MotionDataset
        from omni.diffusion import GaussianDiffusion

        self.cfg = cfg = config
        kind = "cuda" if cfg.device.startswith("cuda") or (cfg.device == "auto" and torch.cuda.is_available()) else "cpu"
        self.dist = init_distributed(kind)
        self.device = resolve_device(cfg.device, self.dist.local_rank)
        if self.device.type == "cuda":
            torch.cuda.set_device(self.device)
        torch.manual_seed(cfg.seed)  # same init on every rank
        np.random.seed(cfg.seed + self.dist.rank)
        random.seed(cfg.seed + self.dist.rank)
        self.gen = torch.Generator(device="cpu").manual_seed(cfg.seed * 7919 + self.dist.rank)

        self.model, model_config, text_name, self.feature_norm, self.hint_norm, self.init_meta = self._build_model()
        self.model_config, self.text_encoder_name = model_config, text_name
        self.model.to(self.device)
        self.ddp = None
        if self.dist.world_size > 1:
            self.ddp = torch.nn.parallel.DistributedDataParallel(
                self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None)
        self.ema = None
        if cfg.ema_decay > 0:  # the averaged weights are what we ship and sample with
            import copy
            self.ema = copy.deepcopy(self.model).eval().requires_grad_(False)
        # The skip gate starts at zero and must reach ~1 at low noise: its own, larger step size
        # (at lr 2e-4 Adam would need thousands of steps to move a weight by 0.5).
        gated = ("skip_gate.", "skip_smooth.")
        if cfg.fit_skip_smoothing_only:
            if not self.model_config.skip_smoothing:
                raise ValueError("fit_skip_smoothing_only trains the skip's blur gates: the model has none "
                                 "(grow them with skip_smoothing=True)")
            for n, p in self.model.named_parameters():
                p.requires_grad_(n.startswith("skip_smooth."))
        if cfg.freeze_skip_gates:
            if not self.model_config.input_skip:
                raise ValueError("freeze_skip_gates keeps the input skip's gates fixed: the model has none")
            for n, p in self.model.named_parameters():
                if n.startswith(gated):
                    p.requires_grad_(False)
        gate = [p for n, p in self.model.named_parameters() if n.startswith(gated)]  # frozen ones get no grad
        rest = [p for n, p in self.model.named_parameters() if not n.startswith(gated)]
        groups = [{"params": rest, "lr_scale": 1.0}] + ([{"params": gate, "lr_scale": SKIP_GATE_LR_SCALE}] if gate else [])
        self.optimizer = torch.optim.AdamW(groups, lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.diffusion = GaussianDiffusion(num_timesteps=1000, schedule="cosine")

        # Seeded datasets: item i of epoch e is a pure function of (seed, e, i) -> exact resume.
        self.train_set = MotionDataset(cfg.data, "train", mode="train", joint_sampling=cfg.joint_sampling,
                                       seed=cfg.seed, feature_norm=self.feature_norm, hint_norm=self.hint_norm,
                                       hint_drop_prob=cfg.hint_drop_prob)
        val_split = next((s for s in ("val", "test") if (cfg.data / f"{s}.txt").is_file()
                          and (cfg.data / f"{s}.txt").read_text().strip()), None)
        self.val_set = (MotionDataset(cfg.data, val_split, mode="train", joint_sampling=cfg.joint_sampling,
                                      seed=cfg.seed, feature_norm=self.feature_norm, hint_norm=self.hint_norm,
                                      hint_drop_prob=cfg.hint_drop_prob)
                        if val_split else None)
        # kind balancing's repeat factors: a property of the split, read once (meta.json), not every epoch
        self.repeats = self.train_set.kind_repeats(cfg.balance_kinds) if cfg.balance_kinds > 0 else None
        if self.feature_norm is None:  # a fresh model uses the dataset's statistics
            self.feature_norm, self.hint_norm = self.train_set.feature_norm, self.train_set.hint_norm
        encoder = shared_text_encoder(text_name)  # one load per process (MiniLM takes seconds)
        captions = dataset_captions(self.train_set) + (dataset_captions(self.val_set) if self.val_set else [])
        self.text = CaptionBank(encoder, captions, self.device, progress=cfg.progress and self.dist.is_main,
                                tokens=self.model_config.text_tokens)
        self.guidance = self._build_guidance() if cfg.train_guidance else None

        self.step, self.epoch, self.batch_in_epoch = 0, 0, 0
        self.history: list[dict[str, float]] = []
        if cfg.resume:
            self._resume()

    # -- setup -----------------------------------------------------------------------------
    def _build_model(self):
        cfg = self.cfg
        if cfg.init_from is None:
            mc = ModelConfig.preset(cfg.model)
            if cfg.init_control_from_base:
                mc = replace(mc, init_control_from_base=True)
            mc = replace(mc, text_dim=TEXT_ENCODER_DIMS[cfg.text_encoder])  # the encoder fixes text_dim
            if cfg.text_tokens is not None:
                mc = replace(mc, text_tokens=cfg.text_tokens)
            if cfg.input_skip is not None:
                mc = replace(mc, input_skip=cfg.input_skip)
            if cfg.skip_smoothing is not None:
                mc = replace(mc, skip_smoothing=cfg.skip_smoothing)
            return CMDM(mc), mc, cfg.text_encoder, None, None, {}
        src = cfg.init_from
        if src.is_dir():  # one of our checkpoint folders: its config, stats and text encoder
            ck = load_checkpoint(src)
            meta = {"init_from": str(src)}
            tokens = ck.config.text_tokens if cfg.text_tokens is None else cfg.text_tokens
            skip = ck.config.input_skip if cfg.input_skip is None else cfg.input_skip
            smooth = ck.config.skip_smoothing if cfg.skip_smoothing is None else cfg.skip_smoothing
            if (tokens, skip, smooth) == (ck.config.text_tokens, ck.config.input_skip, ck.config.skip_smoothing):
                return ck.model.train(), ck.config, ck.text_encoder_name, ck.feature_norm, ck.hint_norm, meta
            # Grow (or drop) the word-token path / the input skip / its blur gates: every shared
            # weight comes from the checkpoint, the token projections and the gates start fresh.
            mc = replace(ck.config, text_tokens=tokens, input_skip=skip, skip_smoothing=smooth)
            model = CMDM(mc)
            missing, unexpected = model.load_state_dict(ck.model.state_dict(), strict=False)
            grown = ("text_token", "skip_gate", "skip_smooth")
            fresh = sorted(k for k in missing if not any(g in k for g in grown))
            if fresh or any(not any(g in k for g in grown) for k in unexpected):
                raise ValueError(f"init_from {src}: cannot adapt to text_tokens={tokens}, input_skip={skip}, "
                                 f"skip_smoothing={smooth}: missing {fresh[:5]}, unexpected {unexpected[:5]}")
            meta["init_fresh_keys"] = sorted(missing)
            return model.train(), mc, ck.text_encoder_name, ck.feature_norm, ck.hint_norm, meta
        if src.suffix == ".pt":  # the released OmniControl model (CLIP text, HumanML3D stats = the data's)
            mc = ModelConfig.official()
            model = CMDM(mc)
            model.load_weights(load_official_state_dict(src), source=str(src))
            if cfg.init_control_from_base:
                model.init_control_from_base()
            return model, mc, "clip-vit-b32", None, None, {"init_from": str(src)}
        raise ValueError(f"init_from {src} is neither a checkpoint folder nor an official .pt file")

    def _build_guidance(self):
        """Training-time spatial guidance (spec §4.3) from omni.guidance."""
        from omni.guidance import training_guidance

        def guide(x_t: Tensor, t: Tensor, hint: Tensor, hint_mask: Tensor) -> Tensor:
            return training_guidance(x_t, t, hint, hint_mask, self.feature_norm, self.hint_norm,
                                     self.diffusion)

        return guide

    def _resume(self) -> None:
        info_path = self.cfg.out / TRAINING_FILE
        if not info_path.is_file():
            raise ValueError(f"--resume: no checkpoint with {TRAINING_FILE} in {self.cfg.out}")
        ck = load_checkpoint(self.cfg.out)
        if ck.config != self.model_config:
            raise ValueError(f"--resume: checkpoint model config {ck.config} differs from {self.model_config}")
        self.model.load_state_dict(ck.model.state_dict())
        state = load_trainer_state(self.cfg.out)
        if state is None:
            raise ValueError(f"--resume: {self.cfg.out} has no trainer_state.pt")
        if "model" in state:  # EMA runs: model.safetensors holds the EMA, the raw weights live here
            self.model.load_state_dict(state["model"])
            if self.ema is not None:
                self.ema.load_state_dict(ck.model.state_dict())
        elif self.ema is not None:
            raise ValueError(f"--resume: {self.cfg.out} was trained without EMA; resume with ema_decay 0")
        self.optimizer.load_state_dict(state["optimizer"])
        info = ck.training or {}
        self.step, self.epoch, self.batch_in_epoch = info["step"], info["epoch"], info["batch_in_epoch"]
        self.history = info.get("history", [])
        rng = state["rng"][self.dist.rank] if self.dist.rank < len(state["rng"]) else state["rng"][0]
        _set_rng_state(rng, self.gen)

    # -- data ------------------------------------------------------------------------------
    def _epoch_batches(self, epoch: int, skip: int) -> Iterator[dict]:
        """Epoch ``epoch``'s length-bucketed batches for this rank, after ``skip`` of them.

        Batch order (seed, epoch) and item contents (dataset seed, epoch, index) are both
        deterministic, so a resume only has to skip, and skipped batches are never loaded.
        """
        from omni.data.loader import BucketBatchSampler

        self.train_set.set_epoch(epoch)
        sampler = BucketBatchSampler(self.train_set.lengths, self.cfg.batch_size, shuffle=True, drop_last=True,
                                     seed=self.cfg.seed * 1000 + epoch, repeats=self.repeats)
        # DistributedSampler-like: every rank sees the same bucketed order and takes its share
        # (whole batches, so all ranks step the same number of times per epoch).
        batches = list(sampler)
        usable = len(batches) - len(batches) % self.dist.world_size
        mine = batches[self.dist.rank:usable:self.dist.world_size]
        for indices in mine[skip:]:
            yield self.train_set.collate([self.train_set[i] for i in indices])

    def _batches(self) -> Iterator[dict]:
        skip = self.batch_in_epoch
        while True:
            got = False
            for batch in self._epoch_batches(self.epoch, skip):
                got = True
                yield batch
            if not got and skip == 0:
                raise ValueError(f"training split of {self.cfg.data} yields no batch of size "
                                 f"{self.cfg.batch_size} per rank; lower --batch-size")
            self.epoch, self.batch_in_epoch, skip = self.epoch + 1, 0, 0

    def _to_device(self, batch: dict) -> dict:
        return {k: v.to(self.device, non_blocking=True) if isinstance(v, Tensor) else v for k, v in batch.items()}

    # -- one step --------------------------------------------------------------------------
    def _lr(self, step: int) -> float:
        cfg = self.cfg
        if cfg.warmup_steps and step < cfg.warmup_steps:
            return cfg.lr * (step + 1) / cfg.warmup_steps
        if cfg.lr_schedule == "cosine":
            progress = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
            return cfg.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))
        return cfg.lr

    def sample_timesteps(self, b: int, generator: torch.Generator, uniform: bool = False) -> Tensor:
        """``(b,)`` training timesteps: uniform over [0, T), except (unless ``uniform``) a share
        ``low_noise_share`` of them uniform over the lower half [0, T/2) (TrainConfig.low_noise_share)."""
        n = self.diffusion.num_timesteps
        t = torch.randint(0, n, (b,), generator=generator)
        if self.cfg.low_noise_share > 0 and not uniform:
            low = torch.rand(b, generator=generator) < self.cfg.low_noise_share
            t = torch.where(low, torch.randint(0, n // 2, (b,), generator=generator), t)
        return t.to(self.device)

    def loss(self, batch: dict, generator: torch.Generator | None = None, uniform_t: bool = False) -> Tensor:
        """Masked x0 MSE of one batch (noise and t drawn from ``generator``; ``uniform_t``: t uniform
        over [0, T) whatever ``low_noise_share``, so validation losses compare across runs)."""
        gen = generator or self.gen
        x0 = batch["features"]
        b = x0.shape[0]
        t = self.sample_timesteps(b, gen, uniform=uniform_t)
        noise = torch.randn(x0.shape, generator=gen).to(self.device)
        x_t = self.diffusion.q_sample(x0, t, noise)
        if self.guidance is not None:
            x_t = self.guidance(x_t, t, batch["hint"], batch["hint_mask"]).detach()
        model = self.ddp or self.model
        amp = self.cfg.bf16 == "on" or (self.cfg.bf16 == "auto" and self.device.type == "cuda")
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=amp):
            pred = model(x_t, t, self.text(batch["text"]), batch["hint"], batch["hint_mask"], batch["frame_mask"])
        loss = masked_l2(pred.float(), x0, batch["frame_mask"])
        if self.cfg.vel_weight > 0:
            loss = loss + self.cfg.vel_weight * masked_velocity_l2(pred.float(), x0, batch["frame_mask"])
        if self.cfg.accel_weight > 0:   # an item noised to t >= accel_max_t has no frame for it
            low = batch["frame_mask"] & (t < self.cfg.accel_max_t)[:, None]
            loss = loss + self.cfg.accel_weight * masked_accel_l2(pred.float(), x0, low)
        if self.cfg.foot_weight > 0:
            loss = loss + self.cfg.foot_weight * foot_contact_l2(pred.float(), x0, batch["frame_mask"], self.feature_norm)
        return loss

    def train_step(self, batch: dict) -> float:
        self.model.train()
        for group in self.optimizer.param_groups:
            group["lr"] = self._lr(self.step) * group.get("lr_scale", 1.0)
        loss = self.loss(self._to_device(batch))
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
        self.optimizer.step()
        if self.ema is not None:
            ema_update(self.ema, self.model, ema_decay_at(self.step, self.cfg.ema_decay))
        self.step += 1
        self.batch_in_epoch += 1
        return float(loss.detach())

    @torch.no_grad()
    def validate(self) -> float | None:
        """Mean loss over the first ``val_batches`` val batches, fixed t/noise (comparable runs)."""
        if self.val_set is None:
            return None
        from omni.data.loader import BucketBatchSampler

        raw, ddp = self.model, self.ddp
        if self.ema is not None:  # validate what we ship
            self.model, self.ddp = self.ema, None
        self.model.eval()
        gen = torch.Generator().manual_seed(12345)
        self.val_set.set_epoch(0)
        sampler = BucketBatchSampler(self.val_set.lengths, self.cfg.batch_size, shuffle=False, drop_last=False)
        losses = []
        for indices in list(sampler)[: self.cfg.val_batches]:
            batch = self.val_set.collate([self.val_set[i] for i in indices])
            losses.append(float(self.loss(self._to_device(batch), gen, uniform_t=True)))
        self.model, self.ddp = raw, ddp
        self.model.train()
        value = float(np.mean(losses)) if losses else None
        if value is not None and self.dist.world_size > 1:
            tensor = torch.tensor([value], device=self.device)
            dist.all_reduce(tensor)
            value = float(tensor) / self.dist.world_size
        return value

    # -- saving ----------------------------------------------------------------------------
    def save(self) -> Path | None:
        rngs = [_rng_state(self.gen)]
        if self.dist.world_size > 1:  # every rank's RNG so a DDP resume is exact too
            gathered: list[Any] = [None] * self.dist.world_size
            dist.all_gather_object(gathered, rngs[0])
            rngs = gathered
        if not self.dist.is_main:
            return None
        training = {"step": self.step, "epoch": self.epoch, "batch_in_epoch": self.batch_in_epoch,
                    "history": self.history, "train_config": {k: str(v) if isinstance(v, Path) else v
                                                              for k, v in asdict(self.cfg).items()}}
        state = {"optimizer": self.optimizer.state_dict(), "rng": rngs}
        if self.ema is not None:
            state["model"] = {k: v.detach().cpu() for k, v in self.model.state_dict().items()}
        return save_checkpoint(self.cfg.out, self.ema or self.model, self.model_config, self.feature_norm, self.hint_norm,
                               meta={"trained_steps": self.step, "world_size": self.dist.world_size,
                                     **self.init_meta},
                               text_encoder=self.text_encoder_name, training=training,
                               trainer_state=state)

    def keep_snapshot(self) -> Path:
        """A weights-only checkpoint at ``<out>_history/step_<N>`` (what a quality curve reads)."""
        return save_checkpoint(self.cfg.out.parent / f"{self.cfg.out.name}_history" / f"step_{self.step:07d}",
                               self.ema or self.model, self.model_config, self.feature_norm, self.hint_norm,
                               meta={"trained_steps": self.step, **self.init_meta},
                               text_encoder=self.text_encoder_name)

    # -- loop ------------------------------------------------------------------------------
    def fit(self) -> dict[str, Any]:
        """Train until ``steps`` (or the time limit); save; return a summary."""
        cfg = self.cfg
        start = time.monotonic()
        bar = tqdm(total=cfg.steps, initial=self.step, desc="train", disable=not (cfg.progress and self.dist.is_main))
        last_loss, stopped_early, ema = float("nan"), False, None
        batches = self._batches()
        while self.step < cfg.steps:
            last_loss = self.train_step(next(batches))
            ema = last_loss if ema is None else 0.98 * ema + 0.02 * last_loss
            bar.update(1)
            bar.set_postfix(loss=f"{ema:.4f}", epoch=self.epoch)
            record: dict[str, float] = {}
            if self.step % cfg.val_every == 0 or self.step == cfg.steps:
                val = self.validate()
                record = {"step": self.step, "train_loss": ema, **({"val_loss": val} if val is not None else {})}
                self.history.append(record)
                if val is not None and self.dist.is_main:
                    bar.write(f"step {self.step}: train {ema:.4f} val {val:.4f}")
            over_time = cfg.time_limit is not None and time.monotonic() - start > cfg.time_limit * 60
            if self.dist.world_size > 1:  # all ranks must agree to stop (collectives in save)
                flag = torch.tensor([float(over_time)], device=self.device)
                dist.all_reduce(flag)
                over_time = bool(flag.item())
            if self.step % cfg.save_every == 0 or over_time or self.step == cfg.steps:
                self.save()
            if cfg.keep_every and self.step % cfg.keep_every == 0 and self.dist.is_main:
                self.keep_snapshot()
            if over_time:
                stopped_early = True
                if self.dist.is_main:
                    bar.write(f"time limit reached at step {self.step}; saved to {cfg.out} (resume with --resume)")
                break
        bar.close()
        return {"step": self.step, "last_loss": last_loss, "stopped_early": stopped_early,
                "is_main": self.dist.is_main,
                "history": self.history, "out": str(cfg.out)}


def train(config: TrainConfig) -> dict[str, Any]:
    """Run a training job (single process, or one rank under torchrun)."""
    trainer = Trainer(config)
    try:
        return trainer.fit()
    finally:
        if trainer.dist.world_size > 1 and dist.is_initialized():
            dist.barrier()
