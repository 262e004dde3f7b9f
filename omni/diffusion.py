"""Gaussian diffusion for x0-predicting motion models, and samplers separated from the network.

Faithful to the official OmniControl / MDM code (spec §3):

* ``T = 1000``, cosine schedule ``ᾱ(s) = cos²(((s/T)+0.008)/1.008·π/2)``,
  ``β_i = min(1 − ᾱ((i+1)/T)/ᾱ(i/T), 0.999)`` (β₀ = 4.13e-5, β₉₉₉ = 0.999); ``linear`` too.
* The network predicts x₀ (``START_X``); the variance is ``FIXED_SMALL`` (the posterior
  variance ``Σ_t = β_t(1−ᾱ_{t−1})/(1−ᾱ_t)``) with the official "clipped" log-variance
  (index 0 uses Σ₁ because Σ₀ = 0).
* Respacing (``respace(n)``) keeps an evenly spaced subsequence of the original timesteps
  (``space_timesteps(T, [n])``) and re-derives the betas from ᾱ exactly like ``SpacedDiffusion``;
  the network is always called with the *original* timestep (``timestep_map``).

Samplers are free functions (k-diffusion style): :func:`sample` takes any
``denoise_fn(x_t, t_original [B]) -> x0_hat`` so the network, classifier-free guidance
(:class:`ClassifierFreeDenoiser`) and spatial guidance (``guide_fn``) stay independent.
Tensors are batch-first: ``x`` is ``[B, T, 263]`` (any shape ``[B, ...]`` works).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Literal, Protocol, Sequence, Union

import numpy as np
import torch

__all__ = [
    "GaussianDiffusion", "StepInfo", "SamplingCancelled", "sample", "ClassifierFreeDenoiser",
    "space_timesteps", "cosine_betas", "linear_betas",
]


class SamplingCancelled(RuntimeError):
    """Raised by :func:`sample` when the per-step callback returns ``False``."""


def cosine_betas(num_timesteps: int, max_beta: float = 0.999) -> np.ndarray:
    """Improved-DDPM cosine schedule (``betas_for_alpha_bar``), float64 ``[T]``."""
    def alpha_bar(s: float) -> float:
        return math.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2

    betas = [min(1 - alpha_bar((i + 1) / num_timesteps) / alpha_bar(i / num_timesteps), max_beta)
             for i in range(num_timesteps)]
    return np.asarray(betas, dtype=np.float64)


def linear_betas(num_timesteps: int) -> np.ndarray:
    """DDPM linear schedule, 1e-4 → 0.02 rescaled by 1000/T (``get_named_beta_schedule``)."""
    scale = 1000 / num_timesteps
    return np.linspace(scale * 1e-4, scale * 0.02, num_timesteps, dtype=np.float64)


def space_timesteps(num_timesteps: int, num_steps: int) -> list[int]:
    """Evenly spaced subsequence of ``range(num_timesteps)`` with ``num_steps`` entries.

    Same as the official ``space_timesteps(T, [n])`` (one section): ``round(k·(T−1)/(n−1))``,
    so both 0 and T−1 are always kept.
    """
    if not isinstance(num_steps, (int, np.integer)) or isinstance(num_steps, bool):
        raise ValueError(f"num_steps must be an integer, got {num_steps!r}")
    if not 1 <= num_steps <= num_timesteps:
        raise ValueError(f"num_steps must be in 1..{num_timesteps}, got {num_steps}")
    stride = 1.0 if num_steps <= 1 else (num_timesteps - 1) / (num_steps - 1)
    return sorted({int(round(k * stride)) for k in range(num_steps)})


class GaussianDiffusion:
    """Schedule constants and the closed-form q / posterior formulas (spec §3).

    All per-step arrays are float64 numpy ``[num_timesteps]`` (the official code keeps them in
    float64 too); they are cast to the input's dtype when applied. ``timestep_map[i]`` is the
    original (1000-step) timestep of index ``i``; it is the identity unless respaced.
    """

    def __init__(self, num_timesteps: int = 1000, schedule: Literal["cosine", "linear"] = "cosine",
                 *, betas: np.ndarray | None = None, timestep_map: list[int] | None = None,
                 original_num_timesteps: int | None = None) -> None:
        if betas is None:
            if not isinstance(num_timesteps, int) or num_timesteps < 1:
                raise ValueError(f"num_timesteps must be a positive integer, got {num_timesteps!r}")
            if schedule == "cosine":
                betas = cosine_betas(num_timesteps)
            elif schedule == "linear":
                betas = linear_betas(num_timesteps)
            else:
                raise ValueError(f"schedule must be 'cosine' or 'linear', got {schedule!r}")
        betas = np.asarray(betas, dtype=np.float64)
        if betas.ndim != 1 or not ((betas > 0) & (betas <= 1)).all():
            raise ValueError("betas must be a 1-D array with values in (0, 1]")
        self.schedule = schedule
        self.betas = betas
        self.num_timesteps = len(betas)
        self.timestep_map = list(range(self.num_timesteps)) if timestep_map is None else list(timestep_map)
        self.original_num_timesteps = original_num_timesteps or self.num_timesteps
        alphas = 1.0 - betas
        self.alphas_cumprod = np.cumprod(alphas)
        self.alphas_cumprod_prev = np.append(1.0, self.alphas_cumprod[:-1])
        self.sqrt_alphas_cumprod = np.sqrt(self.alphas_cumprod)
        self.sqrt_one_minus_alphas_cumprod = np.sqrt(1.0 - self.alphas_cumprod)
        self.posterior_variance = betas * (1.0 - self.alphas_cumprod_prev) / (1.0 - self.alphas_cumprod)
        # Σ_0 = 0 would give log(0); the official code substitutes Σ_1 at index 0 ("clipped").
        clip_src = self.posterior_variance[1] if self.num_timesteps > 1 else self.posterior_variance[0]
        self.posterior_log_variance_clipped = np.log(np.append(clip_src, self.posterior_variance[1:]))
        self.posterior_mean_coef1 = betas * np.sqrt(self.alphas_cumprod_prev) / (1.0 - self.alphas_cumprod)
        self.posterior_mean_coef2 = (1.0 - self.alphas_cumprod_prev) * np.sqrt(alphas) / (1.0 - self.alphas_cumprod)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _extract(arr: np.ndarray, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """``arr[t]`` as a tensor broadcastable to ``like`` (``[B, 1, ...]``)."""
        vals = torch.as_tensor(arr, dtype=torch.float64, device=t.device)[t.long()]
        return vals.to(like.dtype).to(like.device).reshape(-1, *([1] * (like.dim() - 1)))

    def _check_t(self, t: torch.Tensor | int, batch: int, device: torch.device) -> torch.Tensor:
        t = torch.as_tensor(t, device=device).long()
        if t.dim() == 0:
            t = t.expand(batch)
        if t.shape != (batch,):
            raise ValueError(f"t must be a scalar or have shape [{batch}], got {tuple(t.shape)}")
        if int(t.min()) < 0 or int(t.max()) >= self.num_timesteps:
            raise ValueError(f"t must be in 0..{self.num_timesteps - 1}")
        return t

    def variance(self, t: int) -> float:
        """Clipped posterior variance ``exp(log Σ_t)`` at index ``t`` (what guidance uses)."""
        return float(np.exp(self.posterior_log_variance_clipped[t]))

    # ------------------------------------------------------------------ formulas
    def q_sample(self, x0: torch.Tensor, t: torch.Tensor | int, noise: torch.Tensor | None = None,
                 generator: torch.Generator | None = None) -> torch.Tensor:
        """Forward process ``x_t = √ᾱ_t x₀ + √(1−ᾱ_t) ε``; ``x0 [B, ...]``, ``t [B]`` (indices)."""
        t = self._check_t(t, x0.shape[0], x0.device)
        if noise is None:
            noise = _randn(x0.shape, generator, x0.device, x0.dtype)
        elif noise.shape != x0.shape:
            raise ValueError(f"noise shape {tuple(noise.shape)} differs from x0 shape {tuple(x0.shape)}")
        return (self._extract(self.sqrt_alphas_cumprod, t, x0) * x0
                + self._extract(self.sqrt_one_minus_alphas_cumprod, t, x0) * noise)

    def q_posterior(self, x0: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor | int
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Posterior ``q(x_{t−1} | x_t, x₀)``: (mean, variance, clipped log-variance), each ``[B, ...]``.

        mean = c1·x₀ + c2·x_t with c1 = β_t√ᾱ_{t−1}/(1−ᾱ_t), c2 = (1−ᾱ_{t−1})√α_t/(1−ᾱ_t).
        """
        if x0.shape != x_t.shape:
            raise ValueError(f"x0 shape {tuple(x0.shape)} differs from x_t shape {tuple(x_t.shape)}")
        t = self._check_t(t, x0.shape[0], x0.device)
        mean = (self._extract(self.posterior_mean_coef1, t, x0) * x0
                + self._extract(self.posterior_mean_coef2, t, x0) * x_t)
        var = self._extract(self.posterior_variance, t, x0).expand_as(x0)
        log_var = self._extract(self.posterior_log_variance_clipped, t, x0).expand_as(x0)
        return mean, var, log_var

    posterior = q_posterior  # the name used in docs/ARCHITECTURE.md

    def respace(self, num_steps: int) -> "GaussianDiffusion":
        """A diffusion over ``num_steps`` evenly spaced original timesteps (``SpacedDiffusion``).

        The new betas are ``1 − ᾱ_i/ᾱ_prev`` over the kept indices, so ᾱ is unchanged on them;
        ``respace(T)`` reproduces this diffusion. Respacing a respaced diffusion is refused.
        """
        if self.timestep_map != list(range(self.num_timesteps)):
            raise ValueError("respace() must be called on the original (un-respaced) diffusion")
        keep = space_timesteps(self.num_timesteps, num_steps)
        betas, last = [], 1.0
        for i in keep:
            betas.append(1.0 - self.alphas_cumprod[i] / last)
            last = self.alphas_cumprod[i]
        return GaussianDiffusion(betas=np.asarray(betas), schedule=self.schedule, timestep_map=keep,
                                 original_num_timesteps=self.num_timesteps)

    def __repr__(self) -> str:
        return (f"GaussianDiffusion(steps={self.num_timesteps}, schedule={self.schedule!r}, "
                f"original={self.original_num_timesteps})")


Generators = Union[torch.Generator, Sequence[torch.Generator], None]


def _randn(shape: tuple[int, ...] | torch.Size, generator: Generators,
           device: torch.device | str, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Gaussian noise drawn on the generator's device then moved, so a CPU generator gives the
    same numbers whichever device samples. A sequence of generators (one per sample, ``shape[0]``
    of them) draws each sample's noise from its own: a sample then does not depend on how many
    others share its batch (one generator for a batch of one gives the same numbers)."""
    if isinstance(generator, (list, tuple)):
        if len(generator) != shape[0]:
            raise ValueError(f"generator: {len(generator)} generators for a batch of {shape[0]}")
        return torch.stack([_randn(tuple(shape[1:]), g, device, dtype) for g in generator])
    gen_device = generator.device if generator is not None else torch.device(device)
    return torch.randn(tuple(shape), generator=generator, device=gen_device, dtype=dtype).to(device)


@dataclass
class StepInfo:
    """What the sampler knows at one step (passed to ``guide_fn`` and ``callback``).

    ``step`` counts 0..total−1 in sampling order; ``t`` is the (possibly respaced) index,
    ``t_original`` the 1000-step timestep the network sees; ``variance`` is the clipped
    posterior variance Σ_t of index ``t`` (used by the official guidance step size).
    ``x_t`` and ``x0_hat`` are ``[B, ...]`` (x0_hat is ``None`` when guiding x_t before the network).
    """
    step: int
    total: int
    t: int
    t_original: int
    variance: float
    x_t: torch.Tensor
    x0_hat: torch.Tensor | None
    diffusion: GaussianDiffusion


class Denoiser(Protocol):
    def __call__(self, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor: ...


GuideFn = Callable[[torch.Tensor, StepInfo], torch.Tensor]


@torch.no_grad()
def sample(denoise_fn: Denoiser, shape: tuple[int, ...], diffusion: GaussianDiffusion, *,
           sampler: Literal["ddpm", "ddim"] = "ddpm", eta: float = 0.0,
           guide_fn: GuideFn | None = None, guide_on: Literal["mean", "x_t"] = "mean",
           callback: Callable[[StepInfo], bool | None] | None = None,
           generator: Generators = None, device: torch.device | str = "cpu",
           noise: torch.Tensor | None = None, dtype: torch.dtype = torch.float32,
           init: torch.Tensor | None = None, start: int | None = None,
           known: tuple[torch.Tensor, torch.Tensor] | None = None, known_until: int = 0) -> torch.Tensor:
    """Run the reverse process from pure noise and return x₀ ``shape`` (e.g. ``[B, T, 263]``).

    * ``denoise_fn(x_t, t_original [B] long) -> x0_hat`` (same shape as x_t).
    * ``sampler='ddpm'``: ancestral sampling ``x_{t−1} = μ̃ + 1[t>0]·exp(½ log Σ_t)·z``.
      ``'ddim'``: deterministic for ``eta=0``; ``eta=1`` matches DDPM's variance.
    * ``guide_fn(mean, StepInfo) -> mean`` edits the posterior mean before noise is added
      (official OmniControl placement, spec §4). With ``guide_on='x_t'`` it edits ``x_t`` before
      the network instead (the training-time placement, §4.3).
    * ``callback(StepInfo)`` runs once per step after the update; returning ``False`` raises
      :class:`SamplingCancelled`.
    * ``generator`` makes the run reproducible (one per sample: each sample's noise, x_T and every
      step's, is its own, whatever the batch); ``noise`` optionally gives the initial x_T.
    * ``init`` (a clean x₀, ``shape``) with ``start`` (an index of this diffusion, < its
      ``num_timesteps``) starts from ``q_sample(init, start)`` instead of pure noise and runs the
      ``start + 1`` remaining steps (SDEdit-style; retrieval-augmented sampling).
    * ``known = (x0, where)`` (``shape`` and bool ``shape``) inpaints (RePaint without
      resampling): after each step to an index ``≥ known_until``, x is replaced where ``where`` by
      ``q_sample(x0, index)`` (fresh noise from ``generator``), so the network fills the rest
      around those features; with ``known_until == 0`` the last step's mean takes ``x0`` there
      *before* ``guide_fn``, so guidance still has the last word. Steps below ``known_until`` let
      the network harmonise instead.
    """
    if sampler not in ("ddpm", "ddim"):
        raise ValueError(f"sampler must be 'ddpm' or 'ddim', got {sampler!r}")
    if guide_on not in ("mean", "x_t"):
        raise ValueError(f"guide_on must be 'mean' or 'x_t', got {guide_on!r}")
    if not 0.0 <= float(eta) <= 1.0:
        raise ValueError(f"eta must be in [0, 1], got {eta}")
    device = torch.device(device)
    shape = tuple(int(s) for s in shape)
    if noise is not None:
        if tuple(noise.shape) != shape:
            raise ValueError(f"noise shape {tuple(noise.shape)} differs from shape {shape}")
        x = noise.to(device=device, dtype=dtype)
    else:
        x = _randn(shape, generator, device, dtype)
    d = diffusion
    first = d.num_timesteps - 1
    if (init is None) != (start is None):
        raise ValueError("init and start go together (a clean x0 and the step to noise it to)")
    if init is not None:
        if tuple(init.shape) != shape:
            raise ValueError(f"init shape {tuple(init.shape)} differs from shape {shape}")
        if isinstance(start, bool) or not isinstance(start, int) or not 0 <= start < d.num_timesteps:
            raise ValueError(f"start must be an int in 0..{d.num_timesteps - 1}, got {start!r}")
        ab = float(d.alphas_cumprod[start])
        x = math.sqrt(ab) * init.to(device=device, dtype=dtype) + math.sqrt(1.0 - ab) * x
        first = start
    if known is not None:
        known_x0, where = (v.to(device) for v in known)
        if tuple(known_x0.shape) != shape or tuple(where.shape) != shape or where.dtype != torch.bool:
            raise ValueError(f"known: expected (x0, bool mask) of shape {shape}")
        known_x0 = known_x0.to(dtype)
    total = first + 1
    for step, i in enumerate(reversed(range(total))):
        t_orig = d.timestep_map[i]
        info = StepInfo(step=step, total=total, t=i, t_original=t_orig, variance=d.variance(i),
                        x_t=x, x0_hat=None, diffusion=d)
        if guide_fn is not None and guide_on == "x_t":
            x = guide_fn(x, info)
            info.x_t = x
        t_batch = torch.full((shape[0],), t_orig, device=device, dtype=torch.long)
        x0_hat = denoise_fn(x, t_batch)
        if x0_hat.shape != x.shape:
            raise ValueError(f"denoise_fn returned shape {tuple(x0_hat.shape)}, expected {shape}")
        info.x0_hat = x0_hat
        if sampler == "ddpm":
            mean = d.posterior_mean_coef1[i] * x0_hat + d.posterior_mean_coef2[i] * x
            std = math.exp(0.5 * d.posterior_log_variance_clipped[i])
        else:
            ab, ab_prev = d.alphas_cumprod[i], d.alphas_cumprod_prev[i]
            eps = (x - math.sqrt(ab) * x0_hat) / math.sqrt(1.0 - ab)
            std = eta * math.sqrt((1 - ab_prev) / (1 - ab)) * math.sqrt(1 - ab / ab_prev)
            mean = math.sqrt(ab_prev) * x0_hat + math.sqrt(max(1 - ab_prev - std ** 2, 0.0)) * eps
        if known is not None and i == 0 and known_until == 0:
            mean = torch.where(where, known_x0, mean)
        if guide_fn is not None and guide_on == "mean":
            mean = guide_fn(mean, info)
        if i > 0 and std > 0:
            x = mean + std * _randn(shape, generator, device, dtype)
        else:
            x = mean
        if known is not None and i > 0 and i - 1 >= known_until:
            ab = float(d.alphas_cumprod[i - 1])
            x = torch.where(where, math.sqrt(ab) * known_x0 + math.sqrt(1.0 - ab) * _randn(shape, generator, device, dtype), x)
        if callback is not None and callback(info) is False:
            raise SamplingCancelled(f"sampling cancelled at step {step + 1}/{total}")
    return x


class ClassifierFreeDenoiser:
    """Classifier-free guidance on text: ``out = uncond + s·(cond − uncond)`` (spec §3, §9.10).

    ``model(x_t, t, text_emb, hint, hint_mask, frame_mask=..., uncond=...) -> x0`` is a CMDM-style
    network. The hint is present in both passes (CFG is over text only). For ``scale != 1`` a
    sample's conditional and unconditional passes run as ONE forward of two (``uncond`` a ``[2]``
    bool tensor), one sample at a time; ``scale == 1`` runs only the conditional pass.
    Shapes: ``text_emb [B, D]`` or ``None``, ``hint``/``hint_mask [B, T, 22, 3]``, ``frame_mask [B, T]``.
    """

    def __init__(self, model: Callable[..., torch.Tensor], text_emb: torch.Tensor | None,
                 hint: torch.Tensor, hint_mask: torch.Tensor, scale: float = 2.5,
                 frame_mask: torch.Tensor | None = None) -> None:
        if not math.isfinite(float(scale)):
            raise ValueError(f"cfg scale must be finite, got {scale}")
        if hint.shape != hint_mask.shape:
            raise ValueError(f"hint shape {tuple(hint.shape)} differs from hint_mask {tuple(hint_mask.shape)}")
        self.model, self.text_emb, self.hint, self.hint_mask = model, text_emb, hint, hint_mask
        self.scale, self.frame_mask = float(scale), frame_mask

    def __call__(self, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """``x_t [B, T, 263]``, ``t [B]`` original timesteps → guided x0 ``[B, T, 263]``.

        Each sample is its own forward (of 2, or 1 when ``scale == 1``): a batched matrix product
        rounds differently for different batch sizes, and spatial guidance's L-BFGS amplifies
        those 1e-7 differences into millimetres (measured), so a batched forward would make a
        sample depend on how many others share its batch. Measured on 2 CPU cores: +7 % time."""
        return torch.cat([self._one(x_t[i:i + 1], t[i:i + 1], slice(i, i + 1)) for i in range(x_t.shape[0])])

    def _one(self, x_t: torch.Tensor, t: torch.Tensor, i: slice) -> torch.Tensor:
        def pick(v: torch.Tensor | None) -> torch.Tensor | None:
            return None if v is None else v[i]

        text, hint, mask, frames = pick(self.text_emb), self.hint[i], self.hint_mask[i], pick(self.frame_mask)
        if self.scale == 1.0:
            return self.model(x_t, t, text, hint, mask, frame_mask=frames, uncond=False)

        def two(v: torch.Tensor | None) -> torch.Tensor | None:
            return None if v is None else torch.cat([v, v], 0)

        uncond = torch.tensor([False, True], device=x_t.device)
        out = self.model(two(x_t), two(t), two(text), two(hint), two(mask), frame_mask=two(frames), uncond=uncond)
        cond, unc = out[:1], out[1:]
        return unc + self.scale * (cond - unc)
