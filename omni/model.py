"""CMDM: the OmniControl network (spec §2), one readable file.

An MDM transformer encoder (input process, sinusoidal positions, timestep embedder, text
projection, post-norm encoder layers, output process) plus the *realism guidance* branch: a
hint block whose last layer is zero-initialised, a trainable copy of the encoder that returns
every layer's output, and zero-initialised per-layer linears whose outputs are added after
each main layer to all T+1 tokens. Parameter names and shapes match the official
``model/cmdm.py`` exactly (``ModelConfig.official()`` reproduces the 238-key state_dict in
``shared/spec/omnicontrol_state_dict.json``), so released checkpoints load.

Internally tokens are batch-first ``[B, S, d]`` (S = T + 1, the condition token first); the
attention runs through ``F.scaled_dot_product_attention`` (fused kernels on CPU and CUDA). The
weights do not depend on the layout.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from omni.motion.skeleton import FEATURE_DIM, MAX_FRAMES, NUM_JOINTS

PE_MAX_LEN = 5000  # the official table length; its rows also embed the diffusion step t < 5000
# Blur widths in frames. A Gaussian of sigma frames at 20 fps keeps half the power at 2.65 / sigma
# Hz: 2.65, 1.3, 0.66 Hz. Measured (probe A/B, 22 labels x 4 user prompts): adding sigma 0.5 made
# the fitted gates blur every kind of motion, walks down to 0.79x the real acceleration.
SKIP_SMOOTHING_SIGMAS = (1.0, 2.0, 4.0)
PE_BUFFER_KEYS = (
    "sequence_pos_encoder.pe",
    "embed_timestep.sequence_pos_encoder.pe",
    "c_sequence_pos_encoder.pe",
    "c_embed_timestep.sequence_pos_encoder.pe",
)


@dataclass(frozen=True)
class ModelConfig:
    """Sizes and switches of a CMDM network (spec §2; defaults = the official HumanML3D model)."""

    latent_dim: int = 512
    num_layers: int = 8
    num_heads: int = 4
    ff_size: int = 1024
    dropout: float = 0.1
    activation: str = "gelu"
    text_dim: int = 512
    num_features: int = FEATURE_DIM
    num_joints: int = NUM_JOINTS
    max_frames: int = MAX_FRAMES
    cond_mask_prob: float = 0.1
    init_control_from_base: bool = False  # the paper's init (A.2); the released code leaves it random
    use_padding_mask: bool = False  # official: padded frames attend and are attended to
    # Per-word text tokens (ours, beyond the paper): 0 = the official layout (one pooled sentence
    # vector in the condition token). N > 0 also feeds the encoder's first N token states as extra
    # transformer tokens after the condition token, so words the pooled vector nearly erases
    # ("left" / "right": pooled cosine 0.98) stay apart. text_emb is then [B, 1 + N, text_dim]:
    # row 0 the pooled vector, rows 1.. the token states, all-zero rows = padding / no text.
    text_tokens: int = 0
    # Input skip (ours): x0 = network + g(t) ⊙ x_t, g a per-feature gate of the timestep
    # embedding, zero at initialisation (so a model grows it without changing its output). An
    # x0-predicting network trained for thousands, not hundreds of thousands, of steps re-predicts
    # the motion from its prior at every noise level (measured: x0 MSE 0.054 at t = 5 ... 300,
    # while the input itself is 0.0003 ... 0.03 from x0 at t <= 100); the skip lets low noise
    # keep what the input already holds. False = the official network.
    input_skip: bool = False
    # Smoothed skip (ours): the skip's input becomes x_t + sum_k a_k(t) * (G_k * x_t - x_t), G_k a
    # Gaussian blur along time (SKIP_SMOOTHING_SIGMAS frames), a_k a per-feature gate of the
    # timestep, zero at initialisation. With the plain skip a low-t x0 carries the input's white
    # noise (denoise_floor.py: a raised hand's x0 has 13x the clip's acceleration at t = 10, and
    # averaging K noise draws shrinks the excess as 1/sqrt(K)); the network would have to output
    # the noise's negative to cancel it. The blur is the linear (Wiener-like) estimate that drops
    # it. Gates read per frame from the last hidden state instead were measured worse: the
    # prompt probes fell (0.852 vs 0.886) and waves were damped to 0.6-0.75x. Gates that also read
    # the prompt (a zero-initialised term of the main branch's text embedding, fitted alone 300
    # steps on the shipped model) took raised hands to 1.1-1.3x the real acceleration but damped
    # waves to 0.6-0.7x, doubled foot skating (0.22 vs 0.13) and broke dances (probes 0.818).
    skip_smoothing: bool = False

    def __post_init__(self) -> None:
        for name in ("input_skip", "skip_smoothing"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"ModelConfig.{name} must be True or False, got {getattr(self, name)!r}")
        if self.skip_smoothing and not self.input_skip:
            raise ValueError("ModelConfig.skip_smoothing smooths the input skip: it needs input_skip=True")
        for name in ("latent_dim", "num_layers", "num_heads", "ff_size", "text_dim",
                     "num_features", "num_joints", "max_frames"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise ValueError(f"ModelConfig.{name} must be a positive int, got {value!r}")
        if self.latent_dim % self.num_heads:
            raise ValueError(f"ModelConfig.latent_dim ({self.latent_dim}) must be divisible by "
                             f"num_heads ({self.num_heads})")
        if self.latent_dim % 2:
            raise ValueError(f"ModelConfig.latent_dim must be even for sinusoidal positions, got {self.latent_dim}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"ModelConfig.dropout must be in [0, 1), got {self.dropout}")
        if not 0.0 <= self.cond_mask_prob <= 1.0:
            raise ValueError(f"ModelConfig.cond_mask_prob must be in [0, 1], got {self.cond_mask_prob}")
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"ModelConfig.activation must be one of {sorted(_ACTIVATIONS)}, got {self.activation!r}")
        if isinstance(self.text_tokens, bool) or not isinstance(self.text_tokens, int) or not 0 <= self.text_tokens <= 64:
            raise ValueError(f"ModelConfig.text_tokens must be an int in 0..64, got {self.text_tokens!r}")
        if self.max_frames >= PE_MAX_LEN:
            raise ValueError(f"ModelConfig.max_frames must be < {PE_MAX_LEN}, got {self.max_frames}")

    @classmethod
    def tiny(cls, **overrides: Any) -> "ModelConfig":
        """A few-hundred-k-parameter model for tests (64 / 2 layers / 2 heads / 128, MiniLM text)."""
        return cls(**{**dict(latent_dim=64, num_layers=2, num_heads=2, ff_size=128, text_dim=384), **overrides})

    @classmethod
    def small(cls, **overrides: Any) -> "ModelConfig":
        """The CPU-friendly default model (256 / 4 / 4 / 512, MiniLM 384-d text): 5.36 M params.

        Unlike the official model it masks padded frames out of attention, so it is trained on
        length-bucketed batches and samples exactly ``length`` frames (no 196-frame padding).
        """
        return cls(**{**dict(latent_dim=256, num_layers=4, num_heads=4, ff_size=512, text_dim=384,
                             use_padding_mask=True), **overrides})

    @classmethod
    def official(cls, **overrides: Any) -> "ModelConfig":
        """The released OmniControl HumanML3D model (512 / 8 / 4 / 1024, CLIP ViT-B/32 512-d text)."""
        return cls(**overrides)

    @classmethod
    def preset(cls, name: str) -> "ModelConfig":
        """``'tiny' | 'small' | 'official'`` -> the preset config."""
        presets = {"tiny": cls.tiny, "small": cls.small, "official": cls.official}
        if name not in presets:
            raise ValueError(f"unknown model config preset {name!r}; choose from {sorted(presets)}")
        return presets[name]()

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "ModelConfig":
        if not isinstance(data, dict):
            raise ValueError(f"model config must be a dict, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"model config has unknown fields {unknown}")
        return cls(**data)


_ACTIVATIONS = {"gelu": F.gelu, "relu": F.relu}


# ----------------------------------------------------------------------------- building blocks

class PositionalEncoding(nn.Module):
    """Sinusoidal table ``pe`` [5000, 1, d] (official layout) added to the tokens, then dropout."""

    def __init__(self, d_model: int, dropout: float, max_len: int = PE_MAX_LEN) -> None:
        super().__init__()
        self.dropout = nn.Dropout(dropout)
        position = torch.arange(max_len, dtype=torch.float32).unsqueeze(1)
        div_term = torch.exp(torch.arange(0, d_model, 2).float() * (-math.log(10000.0) / d_model))
        pe = torch.zeros(max_len, d_model)
        pe[:, 0::2] = torch.sin(position * div_term)
        pe[:, 1::2] = torch.cos(position * div_term)
        self.register_buffer("pe", pe.unsqueeze(1))  # persistent: the official state_dict has it

    def forward(self, x: Tensor) -> Tensor:
        """x [B, S, d] -> x + pe[:S] (dropout applied)."""
        return self.dropout(x + self.pe[: x.shape[1], 0].unsqueeze(0))


class TimestepEmbedder(nn.Module):
    """``pe[t]`` -> Linear -> SiLU -> Linear. Holds a *reference* to a PositionalEncoding."""

    def __init__(self, d_model: int, sequence_pos_encoder: PositionalEncoding) -> None:
        super().__init__()
        self.sequence_pos_encoder = sequence_pos_encoder  # shared module: its pe is listed twice
        self.time_embed = nn.Sequential(nn.Linear(d_model, d_model), nn.SiLU(), nn.Linear(d_model, d_model))

    def forward(self, timesteps: Tensor) -> Tensor:
        """timesteps [B] long -> [B, d]."""
        return self.time_embed(self.sequence_pos_encoder.pe[timesteps, 0])


class InputProcess(nn.Module):
    """Features [B, T, F] -> tokens [B, T, d] (``poseEmbedding``)."""

    def __init__(self, input_feats: int, d_model: int) -> None:
        super().__init__()
        self.poseEmbedding = nn.Linear(input_feats, d_model)

    def forward(self, x: Tensor) -> Tensor:
        return self.poseEmbedding(x)


class OutputProcess(nn.Module):
    """Tokens [B, T, d] -> features [B, T, F] (``poseFinal``)."""

    def __init__(self, output_feats: int, d_model: int) -> None:
        super().__init__()
        self.poseFinal = nn.Linear(d_model, output_feats)

    def forward(self, x: Tensor) -> Tensor:
        return self.poseFinal(x)


class HintBlock(nn.Module):
    """4 Linear layers (66->d, d->d, d->d, d->d), the last zero-initialised, *no* nonlinearity
    in between, exactly as the official code (so it is one affine map)."""

    def __init__(self, input_feats: int, d_model: int) -> None:
        super().__init__()
        self.poseEmbedding = nn.ModuleList([
            nn.Linear(input_feats, d_model), nn.Linear(d_model, d_model),
            nn.Linear(d_model, d_model), _zero_module(nn.Linear(d_model, d_model)),
        ])

    def forward(self, hint: Tensor) -> Tensor:
        """hint [B, T, 66] -> [B, T, d]."""
        for layer in self.poseEmbedding:
            hint = layer(hint)
        return hint


class SelfAttention(nn.Module):
    """Multi-head self-attention with ``nn.MultiheadAttention``'s parameter names and init
    (``in_proj_weight`` [3d, d], ``in_proj_bias``, ``out_proj``), computed batch-first with SDPA."""

    def __init__(self, d_model: int, num_heads: int, dropout: float) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.dropout = dropout
        self.in_proj_weight = nn.Parameter(torch.empty(3 * d_model, d_model))
        self.in_proj_bias = nn.Parameter(torch.zeros(3 * d_model))
        self.out_proj = nn.Linear(d_model, d_model)
        nn.init.xavier_uniform_(self.in_proj_weight)
        nn.init.zeros_(self.out_proj.bias)

    def forward(self, x: Tensor, attn_mask: Tensor | None = None) -> Tensor:
        """x [B, S, d]; attn_mask bool [B, 1, 1, S] (True = key may be attended) or None."""
        b, s, d = x.shape
        qkv = F.linear(x, self.in_proj_weight, self.in_proj_bias)
        q, k, v = qkv.view(b, s, 3, self.num_heads, d // self.num_heads).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask,
                                             dropout_p=self.dropout if self.training else 0.0)
        return self.out_proj(out.transpose(1, 2).reshape(b, s, d))


class EncoderLayer(nn.Module):
    """Post-norm transformer encoder layer (DETR-style, official ``model/transformer.py``)."""

    def __init__(self, d_model: int, num_heads: int, ff_size: int, dropout: float, activation: str) -> None:
        super().__init__()
        self.self_attn = SelfAttention(d_model, num_heads, dropout)
        self.linear1 = nn.Linear(d_model, ff_size)
        self.dropout = nn.Dropout(dropout)
        self.linear2 = nn.Linear(ff_size, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.dropout1 = nn.Dropout(dropout)
        self.dropout2 = nn.Dropout(dropout)
        self.activation = _ACTIVATIONS[activation]

    def forward(self, src: Tensor, attn_mask: Tensor | None = None) -> Tensor:
        src = self.norm1(src + self.dropout1(self.self_attn(src, attn_mask)))
        return self.norm2(src + self.dropout2(self.linear2(self.dropout(self.activation(self.linear1(src))))))


class TransformerEncoder(nn.Module):
    """A stack of encoder layers (``layers.i``), no final norm (as the official model)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.layers = nn.ModuleList([
            EncoderLayer(config.latent_dim, config.num_heads, config.ff_size, config.dropout, config.activation)
            for _ in range(config.num_layers)
        ])


def gaussian_blurs(x: Tensor, frames_valid: Tensor, sigmas: tuple[float, ...]) -> list[Tensor]:
    """Each ``sigma``'s Gaussian blur of ``x`` [B, T, F] along time, over valid frames only.

    A normalised convolution: blur(x * m) / blur(m) with ``m = frames_valid`` [B, T], so padded
    frames contribute nothing and the ends are averages of the frames that exist (no pull to 0).
    """
    b, n, f = x.shape
    m = frames_valid.to(x.dtype).unsqueeze(1)                                # [B, 1, T]
    xm = (x.transpose(1, 2) * m).reshape(b * f, 1, n)                        # [B*F, 1, T]
    out = []
    for sigma in sigmas:
        r = int(math.ceil(3 * sigma))
        taps = torch.exp(-0.5 * (torch.arange(-r, r + 1, device=x.device, dtype=x.dtype) / sigma) ** 2)
        kernel = (taps / taps.sum()).view(1, 1, -1)
        weight = F.conv1d(m, kernel, padding=r).clamp_min(1e-6)              # [B, 1, T]
        blurred = F.conv1d(xm, kernel, padding=r).view(b, f, n) / weight
        out.append(blurred.transpose(1, 2))
    return out


def _zero_module(module: nn.Module) -> nn.Module:
    for p in module.parameters():
        nn.init.zeros_(p)
    return module


# ----------------------------------------------------------------------------- the network

class CMDM(nn.Module):
    """Text- and hint-conditioned motion denoiser predicting x0 (spec §2).

    ``forward(x_t, t, text_emb, hint, hint_mask, frame_mask=None, uncond=False) -> x0 [B, T, 263]``.
    """

    def __init__(self, config: ModelConfig | None = None) -> None:
        super().__init__()
        config = config or ModelConfig.small()
        if not isinstance(config, ModelConfig):
            raise ValueError(f"config must be a ModelConfig, got {type(config).__name__}")
        self.config = config
        d = config.latent_dim
        hint_feats = config.num_joints * 3
        # Main (MDM) branch. Module creation order follows the official state_dict order.
        self.input_process = InputProcess(config.num_features, d)
        self.sequence_pos_encoder = PositionalEncoding(d, config.dropout)
        self.seqTransEncoder = TransformerEncoder(config)
        self.embed_timestep = TimestepEmbedder(d, self.sequence_pos_encoder)
        self.embed_text = nn.Linear(config.text_dim, d)
        self.output_process = OutputProcess(config.num_features, d)
        # Realism-guidance (control) branch.
        self.input_hint_block = HintBlock(hint_feats, d)
        self.c_input_process = InputProcess(config.num_features, d)
        self.c_sequence_pos_encoder = PositionalEncoding(d, config.dropout)
        self.c_seqTransEncoder = TransformerEncoder(config)
        self.zero_convs = nn.ModuleList([_zero_module(nn.Linear(d, d)) for _ in range(config.num_layers)])
        self.c_embed_timestep = TimestepEmbedder(d, self.sequence_pos_encoder)  # reads the MAIN pe
        self.c_embed_text = nn.Linear(config.text_dim, d)
        if config.text_tokens:  # word tokens: a projection and a learned position per branch
            self.embed_text_tokens = nn.Linear(config.text_dim, d)
            self.text_token_pos = nn.Parameter(torch.randn(config.text_tokens, d) * 0.02)
            self.c_embed_text_tokens = nn.Linear(config.text_dim, d)
            self.c_text_token_pos = nn.Parameter(torch.randn(config.text_tokens, d) * 0.02)
        if config.input_skip:
            self.skip_gate = _zero_module(nn.Linear(d, config.num_features))
        if config.skip_smoothing:
            self.skip_smooth = _zero_module(nn.Linear(d, len(SKIP_SMOOTHING_SIGMAS) * config.num_features))
        if config.init_control_from_base:
            self.init_control_from_base()

    # -- initialisation --------------------------------------------------------------------
    @torch.no_grad()
    def init_control_from_base(self) -> None:
        """Copy the main branch's weights into the trainable copy (the paper's init, A.2).

        The zero convs and the hint block's last layer stay zero, so the output is unchanged.
        """
        self.c_input_process.load_state_dict(self.input_process.state_dict())
        self.c_seqTransEncoder.load_state_dict(self.seqTransEncoder.state_dict())
        self.c_embed_timestep.time_embed.load_state_dict(self.embed_timestep.time_embed.state_dict())
        self.c_embed_text.load_state_dict(self.embed_text.state_dict())
        if self.config.text_tokens:
            self.c_embed_text_tokens.load_state_dict(self.embed_text_tokens.state_dict())
            self.c_text_token_pos.copy_(self.text_token_pos)

    def load_weights(self, state_dict: dict[str, Tensor], source: str = "state_dict") -> None:
        """Strictly load ``state_dict``; the deterministic ``pe`` buffers may be absent."""
        self.check_state_dict(state_dict, source)
        weights = {k: v for k, v in state_dict.items() if k not in PE_BUFFER_KEYS}
        self.load_state_dict(weights, strict=False)

    def check_state_dict(self, state_dict: dict[str, Tensor], source: str = "state_dict") -> None:
        """Raise ValueError naming the missing / unexpected / mis-shaped keys (pe may be absent)."""
        own = self.state_dict()
        missing = sorted(k for k in own if k not in state_dict and k not in PE_BUFFER_KEYS)
        unexpected = sorted(k for k in state_dict if k not in own)
        wrong = sorted(f"{k}: {tuple(state_dict[k].shape)} vs model {tuple(own[k].shape)}"
                       for k in state_dict if k in own and tuple(state_dict[k].shape) != tuple(own[k].shape))
        if missing or unexpected or wrong:
            raise ValueError(f"{source} does not match the model (config {self.config}): "
                             f"missing keys {missing[:8]}{'...' if len(missing) > 8 else ''} ({len(missing)}), "
                             f"unexpected keys {unexpected[:8]}{'...' if len(unexpected) > 8 else ''} "
                             f"({len(unexpected)}), wrong shapes {wrong[:8]}")

    def weights_state_dict(self) -> dict[str, Tensor]:
        """The state_dict without the 4 rebuilt ``pe`` buffers (what checkpoints store)."""
        return {k: v for k, v in self.state_dict().items() if k not in PE_BUFFER_KEYS}

    # -- forward ---------------------------------------------------------------------------
    def _keep_text(self, uncond: Tensor) -> Tensor:
        """bool [B]: text kept. ``uncond`` samples drop it and, in training, a Bernoulli(p) draw
        (official ``mask_cond``; each branch draws its own)."""
        keep = ~uncond
        if self.training and self.config.cond_mask_prob > 0:
            keep = keep & (torch.rand(keep.shape, device=keep.device) >= self.config.cond_mask_prob)
        return keep

    def _text_tokens(self, tokens: Tensor, keep: Tensor, proj: nn.Linear, pos: Tensor) -> tuple[Tensor, Tensor]:
        """Token states [B, N, D] -> (tokens [B, N, d], valid bool [B, N]); dropped text = no tokens."""
        valid = (tokens != 0).any(-1) & keep.unsqueeze(-1)
        return proj(tokens) + pos.to(tokens.dtype), valid

    def forward(
        self,
        x_t: Tensor,
        t: Tensor,
        text_emb: Tensor | None = None,
        hint: Tensor | None = None,
        hint_mask: Tensor | None = None,
        frame_mask: Tensor | None = None,
        uncond: bool | Tensor = False,
    ) -> Tensor:
        """Predict x0.

        Args:
            x_t: noisy normalised features [B, T, 263].
            t: diffusion steps [B] long (a scalar is broadcast).
            text_emb: [B, text_dim] float (or [B, 1 + text_tokens, text_dim] with word tokens),
                or None (= unconditional for every sample).
            hint: normalised joint targets [B, T, 22, 3] or None (no control).
            hint_mask: bool [B, T, 22, 3], True where controlled; required when hint is given.
            frame_mask: bool [B, T] (True = real frame); used only with ``use_padding_mask``.
            uncond: bool or bool Tensor [B]: zero the text embedding (both branches).
        Returns:
            x0 estimate [B, T, 263].
        """
        cfg = self.config
        b, n = self._check_inputs(x_t, t, text_emb, hint, hint_mask, frame_mask)
        device, dtype = x_t.device, x_t.dtype
        t = t.to(device).long().expand(b) if t.dim() == 0 else t.to(device).long()
        uncond = torch.as_tensor(uncond, dtype=torch.bool, device=device).expand(b)
        if text_emb is None:
            shape = (b, 1 + cfg.text_tokens, cfg.text_dim) if cfg.text_tokens else (b, cfg.text_dim)
            text_emb = torch.zeros(shape, device=device, dtype=dtype)
            uncond = torch.ones(b, dtype=torch.bool, device=device)
        text_emb = text_emb.to(device=device, dtype=dtype)
        pooled, tokens = (text_emb[:, 0], text_emb[:, 1:]) if cfg.text_tokens else (text_emb, None)
        keep_c, keep = self._keep_text(uncond), self._keep_text(uncond)

        frames_valid = (frame_mask.to(device) if cfg.use_padding_mask and frame_mask is not None
                        else torch.ones(b, n, dtype=torch.bool, device=device))
        cond_valid = torch.ones(b, 1, dtype=torch.bool, device=device)  # always a valid key

        # Control branch input (realism guidance).
        xc = self.c_input_process(x_t)
        if hint is not None:
            mask = hint_mask.to(device=device, dtype=torch.bool)
            hint_in = (hint.to(dtype) * mask).reshape(b, n, -1)
            frame_has_hint = mask.any(dim=(-1, -2)).unsqueeze(-1).to(dtype)  # [B, T, 1]
            xc = xc + self.input_hint_block(hint_in) * frame_has_hint
        emb_c = self.c_embed_timestep(t) + self.c_embed_text(pooled * keep_c.unsqueeze(-1).to(dtype))
        c = self.c_sequence_pos_encoder(torch.cat([emb_c.unsqueeze(1), xc], 1))

        # Main branch; the two stacks run interleaved so no layer outputs are stored.
        t_emb = self.embed_timestep(t)
        emb = t_emb + self.embed_text(pooled * keep.unsqueeze(-1).to(dtype))
        s = self.sequence_pos_encoder(torch.cat([emb.unsqueeze(1), self.input_process(x_t)], 1))

        if tokens is not None:  # word tokens go after the condition token; frames keep their pe
            tok_c, valid_c = self._text_tokens(tokens, keep_c, self.c_embed_text_tokens, self.c_text_token_pos)
            tok, valid = self._text_tokens(tokens, keep, self.embed_text_tokens, self.text_token_pos)
            c = torch.cat([c[:, :1], tok_c, c[:, 1:]], 1)
            s = torch.cat([s[:, :1], tok, s[:, 1:]], 1)
            c_mask = torch.cat([cond_valid, valid_c, frames_valid], 1)[:, None, None, :]
            s_mask = torch.cat([cond_valid, valid, frames_valid], 1)[:, None, None, :]
        else:
            s_mask = c_mask = (torch.cat([cond_valid, frames_valid], 1)[:, None, None, :]
                               if cfg.use_padding_mask and frame_mask is not None else None)
        for layer, c_layer, zero_conv in zip(self.seqTransEncoder.layers, self.c_seqTransEncoder.layers,
                                             self.zero_convs):
            c = c_layer(c, c_mask)
            s = layer(s, s_mask) + zero_conv(c)
        out = self.output_process(s[:, s.shape[1] - n:])
        if cfg.input_skip:
            skip = x_t
            if cfg.skip_smoothing:
                gates = self.skip_smooth(t_emb).view(b, len(SKIP_SMOOTHING_SIGMAS), 1, cfg.num_features)
                for k, blurred in enumerate(gaussian_blurs(x_t, frames_valid, SKIP_SMOOTHING_SIGMAS)):
                    skip = skip + gates[:, k] * (blurred - x_t)
            out = out + self.skip_gate(t_emb).unsqueeze(1) * skip
        return out

    def _check_inputs(self, x_t: Tensor, t: Tensor, text_emb: Tensor | None, hint: Tensor | None,
                      hint_mask: Tensor | None, frame_mask: Tensor | None) -> tuple[int, int]:
        cfg = self.config
        if not isinstance(x_t, Tensor) or x_t.dim() != 3 or x_t.shape[-1] != cfg.num_features:
            raise ValueError(f"x_t must be a [B, T, {cfg.num_features}] tensor, got "
                             f"{tuple(x_t.shape) if isinstance(x_t, Tensor) else type(x_t).__name__}")
        b, n = x_t.shape[:2]
        if n < 1 or n > cfg.max_frames:
            raise ValueError(f"x_t has {n} frames; the model handles 1..{cfg.max_frames}")
        if not isinstance(t, Tensor) or (t.dim() == 1 and t.shape[0] != b) or t.dim() > 1:
            raise ValueError(f"t must be a [B={b}] long tensor, got "
                             f"{tuple(t.shape) if isinstance(t, Tensor) else type(t).__name__}")
        if t.is_floating_point():
            raise ValueError("t must be an integer tensor of diffusion steps")
        want = (b, 1 + cfg.text_tokens, cfg.text_dim) if cfg.text_tokens else (b, cfg.text_dim)
        if text_emb is not None and tuple(text_emb.shape) != want:
            raise ValueError(f"text_emb must be {list(want)}, got {tuple(text_emb.shape)}")
        joints_shape = (b, n, cfg.num_joints, 3)
        if hint is not None:
            if tuple(hint.shape) != joints_shape:
                raise ValueError(f"hint must be {list(joints_shape)}, got {tuple(hint.shape)}")
            if hint_mask is None:
                raise ValueError("hint_mask is required when hint is given (explicit bool mask)")
        if hint_mask is not None:
            if hint is None:
                raise ValueError("hint_mask given without hint")
            if tuple(hint_mask.shape) != joints_shape or hint_mask.dtype != torch.bool:
                raise ValueError(f"hint_mask must be a bool tensor {list(joints_shape)}, got "
                                 f"{hint_mask.dtype} {tuple(hint_mask.shape)}")
        if frame_mask is not None and (tuple(frame_mask.shape) != (b, n) or frame_mask.dtype != torch.bool):
            raise ValueError(f"frame_mask must be a bool tensor [{b}, {n}], got "
                             f"{frame_mask.dtype} {tuple(frame_mask.shape)}")
        return b, n

    def num_parameters(self) -> int:
        """Trainable parameters (pe buffers excluded, shared modules counted once)."""
        return sum(p.numel() for p in self.parameters())
