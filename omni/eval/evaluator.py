"""The Guo et al. (T2M) text–motion matching evaluator (spec §6, ``networks/modules.py``).

Three networks produce a shared embedding space for texts and motions:

* :class:`MovementConvEncoder` — features without contacts [B, T, 259] -> [B, T//4, latent]
  (two Conv1d k4 s2 p1, each + Dropout 0.2 + LeakyReLU 0.2, then Linear).
* :class:`MotionEncoderBiGRUCo` — [B, T//4, latent] + lengths//4 -> [B, coemb] (Linear, BiGRU
  with a learned h0 over the packed sequence, Linear-LN-LeakyReLU-Linear on both last states).
* :class:`TextEncoderBiGRUCo` — word vectors [B, 22, D_w] + POS one-hot [B, 22, 15] + sent_len
  -> [B, coemb] (word + Linear(POS), Linear, BiGRU with a learned h0, the same head).

:class:`TextMotionEvaluator` bundles them with the word table and the evaluator's own feature
statistics (T2M convention, ``feat_bias=25``, on our train split) and is stored in a folder as
``config.json`` + ``evaluator.safetensors`` + ``word_vectors.safetensors`` + ``Mean.npy/Std.npy``.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import Tensor, nn
from torch.nn.utils.rnn import pack_padded_sequence

from omni.meta_json import read_meta_json
from omni.motion import skeleton as sk
from omni.motion.normalization import FeatureNorm

from .words import MAX_TEXT_LEN, NUM_POS, WordVectorizer

FORMAT = "omnicontrol-studio/evaluator/1"
EVAL_FEAT_BIAS = 25.0  # T2M's opt.feat_bias: root and contact groups 25x tighter (spec §1.5)


@dataclass
class EvaluatorConfig:
    """Sizes of the evaluator networks. ``official()`` is T2M's; ``small()`` is our CPU default."""

    dim_pose: int = sk.FEATURE_DIM
    dim_word: int = 300
    dim_pos: int = NUM_POS
    dim_movement_enc_hidden: int = 512
    dim_movement_latent: int = 512
    dim_motion_hidden: int = 1024
    dim_text_hidden: int = 512
    dim_coemb: int = 512
    unit_length: int = 4
    max_text_len: int = MAX_TEXT_LEN
    max_motion_length: int = sk.MAX_FRAMES
    word_vectors: str = "spacy"

    @classmethod
    def official(cls, **kw) -> "EvaluatorConfig":
        """T2M ``text_mot_match``: 259->512->512 conv, motion BiGRU 1024, text BiGRU 512, 512-d."""
        return cls(**kw)

    @classmethod
    def small(cls, **kw) -> "EvaluatorConfig":
        """CPU preset: conv 259->256->256, motion BiGRU 256, text BiGRU 256, 256-d co-embedding.

        The motion BiGRU dominates the cost (official 1024 hidden: ~10 GFLOP per batch of 32 forward);
        256 hidden is ~16x cheaper.
        """
        base = dict(dim_movement_enc_hidden=256, dim_movement_latent=256, dim_motion_hidden=256,
                    dim_text_hidden=256, dim_coemb=256)
        return cls(**{**base, **kw})

    @classmethod
    def tiny(cls, **kw) -> "EvaluatorConfig":
        """Tests only: every width 32."""
        base = dict(dim_movement_enc_hidden=32, dim_movement_latent=32, dim_motion_hidden=32,
                    dim_text_hidden=32, dim_coemb=32)
        return cls(**{**base, **kw})

    @classmethod
    def preset(cls, name: str, **kw) -> "EvaluatorConfig":
        presets = {"official": cls.official, "small": cls.small, "tiny": cls.tiny}
        if name not in presets:
            raise ValueError(f"evaluator preset: unknown {name!r}; expected one of {sorted(presets)}")
        return presets[name](**kw)

    @classmethod
    def from_dict(cls, d: dict) -> "EvaluatorConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"config.json: unknown evaluator fields {sorted(unknown)}")
        return cls(**d)

    @property
    def dim_movement_input(self) -> int:
        return self.dim_pose - 4  # foot contacts are dropped


def init_weight(m: nn.Module) -> None:
    """T2M init: Xavier-normal weights, zero biases for conv and linear layers."""
    if isinstance(m, (nn.Conv1d, nn.Linear, nn.ConvTranspose1d)):
        nn.init.xavier_normal_(m.weight)
        if m.bias is not None:
            nn.init.constant_(m.bias, 0)


class MovementConvEncoder(nn.Module):
    """[B, T, input] -> [B, T//4, output]."""

    def __init__(self, input_size: int, hidden_size: int, output_size: int) -> None:
        super().__init__()
        self.main = nn.Sequential(
            nn.Conv1d(input_size, hidden_size, 4, 2, 1), nn.Dropout(0.2), nn.LeakyReLU(0.2),
            nn.Conv1d(hidden_size, output_size, 4, 2, 1), nn.Dropout(0.2), nn.LeakyReLU(0.2),
        )
        self.out_net = nn.Linear(output_size, output_size)
        self.main.apply(init_weight)
        self.out_net.apply(init_weight)

    def forward(self, inputs: Tensor) -> Tensor:
        return self.out_net(self.main(inputs.permute(0, 2, 1)).permute(0, 2, 1))


class MovementConvDecoder(nn.Module):
    """[B, T//4, input] -> [B, T, output]; used only to pre-train the movement encoder."""

    def __init__(self, input_size: int, hidden_size: int, output_size: int) -> None:
        super().__init__()
        self.main = nn.Sequential(
            nn.ConvTranspose1d(input_size, hidden_size, 4, 2, 1), nn.LeakyReLU(0.2),
            nn.ConvTranspose1d(hidden_size, output_size, 4, 2, 1), nn.LeakyReLU(0.2),
        )
        self.out_net = nn.Linear(output_size, output_size)
        self.main.apply(init_weight)
        self.out_net.apply(init_weight)

    def forward(self, inputs: Tensor) -> Tensor:
        return self.out_net(self.main(inputs.permute(0, 2, 1)).permute(0, 2, 1))


class _BiGRUCo(nn.Module):
    """Shared BiGRU-with-learned-h0 + head of the T2M co-embedding encoders."""

    def __init__(self, hidden_size: int, output_size: int, head_hidden: int) -> None:
        super().__init__()
        self.gru = nn.GRU(hidden_size, hidden_size, batch_first=True, bidirectional=True)
        self.output_net = nn.Sequential(
            nn.Linear(hidden_size * 2, head_hidden), nn.LayerNorm(head_hidden), nn.LeakyReLU(0.2),
            nn.Linear(head_hidden, output_size),
        )
        self.output_net.apply(init_weight)
        self.hidden = nn.Parameter(torch.randn((2, 1, hidden_size)))

    def _encode(self, input_embs: Tensor, lengths: Tensor) -> Tensor:
        hidden = self.hidden.repeat(1, input_embs.shape[0], 1)
        # enforce_sorted=False sorts internally and returns h_n in input order, so callers need
        # not sort their batches by length as the T2M code does.
        packed = pack_padded_sequence(input_embs, lengths.cpu(), batch_first=True, enforce_sorted=False)
        _, last = self.gru(packed, hidden)
        return self.output_net(torch.cat([last[0], last[1]], dim=-1))


class MotionEncoderBiGRUCo(_BiGRUCo):
    """[B, T', input] movements + lengths [B] (in movement frames) -> [B, output]."""

    def __init__(self, input_size: int, hidden_size: int, output_size: int) -> None:
        # T2M's motion head: Linear(2H -> H) -> LN -> LeakyReLU -> Linear(H -> out)
        super().__init__(hidden_size, output_size, head_hidden=hidden_size)
        self.input_emb = nn.Linear(input_size, hidden_size)
        self.input_emb.apply(init_weight)

    def forward(self, inputs: Tensor, m_lens: Tensor) -> Tensor:
        return self._encode(self.input_emb(inputs), m_lens)


class TextEncoderBiGRUCo(_BiGRUCo):
    """word_embs [B, L, word] + pos_onehot [B, L, pos] + cap_lens [B] -> [B, output]."""

    def __init__(self, word_size: int, pos_size: int, hidden_size: int, output_size: int) -> None:
        super().__init__(hidden_size, output_size, head_hidden=hidden_size)
        self.pos_emb = nn.Linear(pos_size, word_size)
        self.input_emb = nn.Linear(word_size, hidden_size)
        self.input_emb.apply(init_weight)
        self.pos_emb.apply(init_weight)

    def forward(self, word_embs: Tensor, pos_onehot: Tensor, cap_lens: Tensor) -> Tensor:
        return self._encode(self.input_emb(word_embs + self.pos_emb(pos_onehot)), cap_lens)


class TextMotionEvaluator(nn.Module):
    """The three T2M networks + word table + evaluator normalisation, with embedding helpers."""

    def __init__(self, config: EvaluatorConfig, vectorizer: WordVectorizer, norm: FeatureNorm) -> None:
        super().__init__()
        if vectorizer.dim != config.dim_word:
            raise ValueError(f"word vectors: dimension {vectorizer.dim} does not match dim_word {config.dim_word}")
        self.config = config
        self.vectorizer = vectorizer
        self.norm = norm
        c = config
        self.movement_encoder = MovementConvEncoder(c.dim_movement_input, c.dim_movement_enc_hidden,
                                                    c.dim_movement_latent)
        self.motion_encoder = MotionEncoderBiGRUCo(c.dim_movement_latent, c.dim_motion_hidden, c.dim_coemb)
        self.text_encoder = TextEncoderBiGRUCo(c.dim_word, c.dim_pos, c.dim_text_hidden, c.dim_coemb)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    # ------------------------------------------------------------------ inputs
    def prepare_text(self, tokens: list[str | list[str]]) -> tuple[Tensor, Tensor, Tensor]:
        """B token lists (``word/POS``) -> word_embs [B, 22, D], pos [B, 22, 15], sent_len [B]."""
        if not isinstance(tokens, (list, tuple)) or not tokens:
            raise ValueError("tokens: expected a non-empty list of word/POS token lists")
        enc = [self.vectorizer.encode(t, self.config.max_text_len) for t in tokens]
        dev = self.device
        return (torch.from_numpy(np.stack([e[0] for e in enc])).to(dev),
                torch.from_numpy(np.stack([e[1] for e in enc])).to(dev),
                torch.tensor([e[2] for e in enc], dtype=torch.long))

    def prepare_motion(self, features: Tensor | np.ndarray, lengths, normalized: bool = False
                       ) -> tuple[Tensor, Tensor]:
        """Raw (un-normalised) features [B, T, 263] + lengths [B] -> evaluator input [B, T, 259], lengths.

        Frames at or after each length are zeroed (the T2M datasets zero-pad). ``normalized=True``
        means the features are already in the evaluator's normalisation.
        """
        x = torch.as_tensor(features, dtype=torch.float32)
        if x.ndim != 3 or x.shape[-1] != self.config.dim_pose:
            raise ValueError(f"features: expected [B, T, {self.config.dim_pose}], got {tuple(x.shape)}")
        lens = torch.as_tensor(lengths, dtype=torch.long).reshape(-1).cpu()
        if lens.shape[0] != x.shape[0]:
            raise ValueError(f"lengths: {lens.shape[0]} entries for a batch of {x.shape[0]}")
        unit = self.config.unit_length
        if (lens < unit).any() or (lens > x.shape[1]).any():
            raise ValueError(f"lengths: each must be in {unit}..{x.shape[1]}, got {lens.tolist()}")
        if not torch.isfinite(x).all():
            raise ValueError("features: contains NaN or inf")
        if not normalized:
            x = self.norm.normalize(x)
        valid = torch.arange(x.shape[1])[None, :] < lens[:, None]
        x = x * valid[..., None]
        return x[..., : self.config.dim_movement_input].to(self.device), lens

    # ------------------------------------------------------------------ embeddings
    def embed_motion(self, motion: Tensor, lens: Tensor) -> Tensor:
        """Prepared motion [B, T, 259] + lengths [B] -> [B, coemb] (differentiable)."""
        movements = self.movement_encoder(motion)
        m_lens = torch.clamp(lens // self.config.unit_length, min=1, max=movements.shape[1])
        return self.motion_encoder(movements, m_lens)

    def embed_text(self, word_embs: Tensor, pos: Tensor, sent_len: Tensor) -> Tensor:
        """Prepared text -> [B, coemb] (differentiable)."""
        return self.text_encoder(word_embs, pos, sent_len)

    @torch.no_grad()
    def motion_embeddings(self, features, lengths, normalized: bool = False) -> np.ndarray:
        """Raw features [B, T, 263] + lengths [B] -> numpy [B, coemb] (eval mode, no grad)."""
        was = self.training
        self.eval()
        try:
            return self.embed_motion(*self.prepare_motion(features, lengths, normalized)).cpu().numpy()
        finally:
            self.train(was)

    @torch.no_grad()
    def text_embeddings(self, tokens: list[str | list[str]]) -> np.ndarray:
        """B token lists -> numpy [B, coemb] (eval mode, no grad)."""
        was = self.training
        self.eval()
        try:
            return self.embed_text(*self.prepare_text(tokens)).cpu().numpy()
        finally:
            self.train(was)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path, extra: dict | None = None) -> None:
        """Write config.json, evaluator.safetensors, word_vectors.safetensors, Mean.npy, Std.npy."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        save_file(state, str(path / "evaluator.safetensors"))
        meta, vectors = self.vectorizer.state()
        save_file({"vectors": torch.from_numpy(np.ascontiguousarray(vectors))}, str(path / "word_vectors.safetensors"))
        self.norm.save(path)
        cfg = {"format": FORMAT, "evaluator": asdict(self.config), "vocab": meta, **(extra or {})}
        (path / "config.json").write_text(json.dumps(cfg, indent=1))

    @classmethod
    def load(cls, path: str | Path, device: str | torch.device = "cpu") -> "TextMotionEvaluator":
        """Read an evaluator folder written by :meth:`save`."""
        path = Path(path)
        cfg_file = path / "config.json"
        if not cfg_file.is_file():
            raise ValueError(f"evaluator: {cfg_file} not found (train one with `python -m omni train-evaluator`)")
        cfg = read_meta_json(cfg_file, "evaluator", FORMAT)
        for name in ("evaluator.safetensors", "word_vectors.safetensors"):
            if not (path / name).is_file():
                raise ValueError(f"evaluator: {path / name} not found")
        vectors = load_file(str(path / "word_vectors.safetensors"))["vectors"].numpy()
        model = cls(EvaluatorConfig.from_dict(cfg["evaluator"]), WordVectorizer.from_state(cfg["vocab"], vectors),
                    FeatureNorm.from_dir(path))
        model.load_state_dict(load_file(str(path / "evaluator.safetensors")))
        model.meta = {k: v for k, v in cfg.items() if k not in ("evaluator", "vocab")}
        return model.to(device).eval()
