"""Checkpoint folders (docs/ARCHITECTURE.md) and the released OmniControl ``.pt`` loader.

A folder holds:

* ``config.json``: ``{"format": "omnicontrol-studio/1", "model": ModelConfig fields,
  "text_encoder": "minilm", "meta": {...}}``
* ``model.safetensors``: the weights without the 4 deterministic ``pe`` buffers (rebuilt)
* ``Mean.npy``, ``Std.npy`` (263,) and ``Mean_raw.npy``, ``Std_raw.npy`` (66,) float32
* optional ``training.json`` (step, ...) and ``trainer_state.pt`` (optimiser / RNG state, read
  with ``torch.load(weights_only=True)``)

Writes are atomic: everything goes to ``<dir>.tmp`` which then replaces ``<dir>``.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from omni.meta_json import read_meta_json
from omni.model import CMDM, PE_BUFFER_KEYS, ModelConfig

FORMAT = "omnicontrol-studio/1"
DEFAULT_CHECKPOINT_DIR = Path(__file__).resolve().parent / "weights" / "default"
CONFIG_FILE, WEIGHTS_FILE = "config.json", "model.safetensors"
TRAINING_FILE, TRAINER_STATE_FILE = "training.json", "trainer_state.pt"
STATS_FILES = ("Mean.npy", "Std.npy", "Mean_raw.npy", "Std_raw.npy")


@dataclass
class Checkpoint:
    """A loaded checkpoint folder; ``model`` is in eval mode on the requested device."""

    model: CMDM
    config: ModelConfig
    feature_norm: Any  # omni.motion.normalization.FeatureNorm
    hint_norm: Any     # omni.motion.normalization.HintNorm
    text_encoder_name: str
    meta: dict = field(default_factory=dict)
    path: Path | None = None
    training: dict | None = None  # training.json, when present


def _norm_arrays(norm: Any, names: tuple[str, ...], label: str) -> list[np.ndarray]:
    """Pull (mean, std) out of a FeatureNorm / HintNorm (attribute names differ by class)."""
    out = []
    for stem in ("mean", "std"):
        for name in (stem, f"{stem}_raw"):
            if hasattr(norm, name):
                value = getattr(norm, name)
                value = value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)
                out.append(value.astype(np.float32).reshape(-1))
                break
        else:
            raise ValueError(f"{label} has no .{stem} attribute (expected {names})")
    return out


def check_checkpoint_target(directory: Path) -> None:
    """Refuse a folder :func:`save_checkpoint` cannot swap in: it writes ``<dir>.tmp`` beside
    ``directory`` and renames it over, so a symbolic link would be replaced by a real folder
    (and the link's target left behind) or, with ``<dir>.old`` a link, the swap fails halfway."""
    for path in (directory, directory.with_name(directory.name + ".tmp"), directory.with_name(directory.name + ".old")):
        if path.is_symlink():
            raise ValueError(f"checkpoint folder {path} is a symbolic link; a checkpoint is written beside "
                             f"its folder and renamed into place: give the real folder instead")
    if directory.exists() and not directory.is_dir():
        raise ValueError(f"checkpoint folder {directory} exists and is not a folder")


def save_checkpoint(
    directory: str | Path,
    model: CMDM,
    model_config: ModelConfig,
    feature_norm: Any,
    hint_norm: Any,
    meta: dict | None = None,
    text_encoder: str = "minilm",
    training: dict | None = None,
    trainer_state: dict | None = None,
) -> Path:
    """Write a checkpoint folder atomically; returns its path.

    ``training`` (JSON-able, e.g. step, losses) goes to training.json and ``trainer_state``
    (tensors / numbers / lists / dicts only, so it loads with weights_only=True) to
    trainer_state.pt.
    """
    directory = Path(directory)
    check_checkpoint_target(directory)
    if not isinstance(model, CMDM):
        raise ValueError(f"model must be a CMDM, got {type(model).__name__}")
    if model.config != model_config:
        raise ValueError(f"model_config {model_config} differs from the model's config {model.config}")
    mean, std = _norm_arrays(feature_norm, ("mean", "std"), "feature_norm")
    mean_raw, std_raw = _norm_arrays(hint_norm, ("mean_raw", "std_raw"), "hint_norm")
    if mean.shape != (model_config.num_features,) or std.shape != mean.shape:
        raise ValueError(f"feature_norm mean/std must have {model_config.num_features} values, got {mean.shape}")
    if mean_raw.shape != (model_config.num_joints * 3,) or std_raw.shape != mean_raw.shape:
        raise ValueError(f"hint_norm mean/std must have {model_config.num_joints * 3} values, got {mean_raw.shape}")
    config = {"format": FORMAT, "model": model_config.to_dict(), "text_encoder": text_encoder,
              "meta": dict(meta or {})}
    try:
        json.dumps(config)
        json.dumps(training)
    except TypeError as err:
        raise ValueError(f"meta / training must be JSON-serialisable: {err}") from err

    tmp = directory.with_name(directory.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    weights = {k: v.detach().contiguous().cpu() for k, v in model.weights_state_dict().items()}
    save_file(weights, str(tmp / WEIGHTS_FILE), metadata={"format": FORMAT})
    (tmp / CONFIG_FILE).write_text(json.dumps(config, indent=2))
    for name, arr in zip(STATS_FILES, (mean, std, mean_raw, std_raw)):
        np.save(tmp / name, arr)
    if training is not None:
        (tmp / TRAINING_FILE).write_text(json.dumps(training, indent=2))
    if trainer_state is not None:
        torch.save(trainer_state, tmp / TRAINER_STATE_FILE)
    # Swap in: an interrupted save leaves either the old folder or <dir>.tmp, never a half folder.
    old = directory.with_name(directory.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if directory.exists():
        directory.rename(old)
    tmp.rename(directory)
    if old.exists():
        shutil.rmtree(old)
    return directory


def _read_config(directory: Path) -> dict:
    path = directory / CONFIG_FILE
    if not path.is_file():
        raise ValueError(f"checkpoint {directory}: {CONFIG_FILE} not found")
    config = read_meta_json(path, "checkpoint", FORMAT)
    if "model" not in config:
        raise ValueError(f"checkpoint {path}: no 'model' section")
    return config


def load_checkpoint(directory: str | Path = DEFAULT_CHECKPOINT_DIR, device: str | torch.device = "cpu") -> Checkpoint:
    """Load a checkpoint folder written by :func:`save_checkpoint` (model in eval mode)."""
    from omni.motion.normalization import FeatureNorm, HintNorm

    directory = Path(directory)
    if not directory.is_dir():
        raise ValueError(f"checkpoint folder {directory} does not exist")
    config = _read_config(directory)
    model_config = ModelConfig.from_dict(config["model"])
    for name in (WEIGHTS_FILE, *STATS_FILES):
        if not (directory / name).is_file():
            raise ValueError(f"checkpoint {directory}: {name} not found")
    model = CMDM(model_config)
    try:
        weights = load_file(str(directory / WEIGHTS_FILE))
    except Exception as err:  # noqa: BLE001 - safetensors raises its own SafetensorError (truncated, garbage)
        raise ValueError(f"checkpoint {directory}: {WEIGHTS_FILE} is corrupt or truncated ({err})") from None
    model.load_weights(weights, source=str(directory / WEIGHTS_FILE))
    training = None
    if (directory / TRAINING_FILE).is_file():
        training = json.loads((directory / TRAINING_FILE).read_text())
    return Checkpoint(
        model=model.to(device).eval(), config=model_config,
        feature_norm=FeatureNorm.from_dir(directory), hint_norm=HintNorm.from_dir(directory),
        text_encoder_name=config.get("text_encoder", "minilm"), meta=config.get("meta", {}),
        path=directory, training=training,
    )


def load_trainer_state(directory: str | Path) -> dict | None:
    """The optimiser / RNG state saved next to a checkpoint (``weights_only=True``), or None."""
    path = Path(directory) / TRAINER_STATE_FILE
    if not path.is_file():
        return None
    return torch.load(path, map_location="cpu", weights_only=True)


# ----------------------------------------------------------------------------- official .pt

def load_official_state_dict(pt_path: str | Path, config: ModelConfig | None = None) -> dict[str, torch.Tensor]:
    """Read a released OmniControl checkpoint (``model_humanml3d.pt``) as our state_dict.

    ``clip_model.*`` keys are dropped, the 4 ``pe`` buffers are accepted (and dropped: they are
    rebuilt), and every other key must match ``CMDM(config)`` (default ``official``) exactly.
    Returns the weights (float32, CPU) ready for :meth:`CMDM.load_weights`.
    """
    pt_path = Path(pt_path)
    config = config or ModelConfig.official()
    if not pt_path.is_file():
        raise ValueError(f"official checkpoint {pt_path} not found")
    try:
        raw = torch.load(pt_path, map_location="cpu", weights_only=True)
    except Exception as err:  # unpickling errors come in many types
        raise ValueError(f"official checkpoint {pt_path} could not be read with weights_only=True: {err}") from err
    if isinstance(raw, dict) and not any(isinstance(v, torch.Tensor) for v in raw.values()):
        for key in ("model", "state_dict", "model_state_dict"):  # a wrapped state_dict
            if isinstance(raw.get(key), dict):
                raw = raw[key]
                break
    if not isinstance(raw, dict):
        raise ValueError(f"official checkpoint {pt_path} holds a {type(raw).__name__}, not a state_dict")
    state = {k.removeprefix("module."): v for k, v in raw.items() if not k.startswith(("clip_model.", "module.clip_model."))}
    bad = [k for k, v in state.items() if not isinstance(v, torch.Tensor)]
    if bad:
        raise ValueError(f"official checkpoint {pt_path}: non-tensor entries {bad[:5]}")
    with torch.device("meta"):  # key/shape check without allocating 38 M parameters
        reference = CMDM(config)
    reference.check_state_dict(state, source=f"official checkpoint {pt_path}")
    return {k: v.float() for k, v in state.items() if k not in PE_BUFFER_KEYS}


def convert_official(pt_path: str | Path, out_dir: str | Path, stats_dir: str | Path,
                     hint_stats_dir: str | Path | None = None, config: ModelConfig | None = None) -> Path:
    """Released ``.pt`` -> our checkpoint folder (text encoder ``clip-vit-b32``).

    ``stats_dir`` holds the HumanML3D ``Mean.npy``/``Std.npy``; ``hint_stats_dir`` (default
    ``stats_dir``) holds ``Mean_raw.npy``/``Std_raw.npy`` (OmniControl's humanml_spatial_norm).
    """
    from omni.motion.normalization import FeatureNorm, HintNorm

    config = config or ModelConfig.official()
    state = load_official_state_dict(pt_path, config)
    feature_norm = FeatureNorm.from_dir(Path(stats_dir))
    hint_norm = HintNorm.from_dir(Path(hint_stats_dir or stats_dir))
    model = CMDM(config)
    model.load_weights(state, source=str(pt_path))
    return save_checkpoint(out_dir, model, config, feature_norm, hint_norm,
                           meta={"source": "official OmniControl", "converted_from": str(Path(pt_path).name)},
                           text_encoder="clip-vit-b32")
