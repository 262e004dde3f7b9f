"""One entry point: text (+ optional spatial control) → motions, with everything that was used.

    pipe = OmniControlPipeline.from_pretrained()            # omni/weights/default
    res = pipe.generate("a person walks in a circle", control="circle.json", preset="default")
    res.joints          # (N, T, 22, 3) float32 metres

Presets bundle sampler, steps, CFG scale and the spatial-guidance config, each one typed
``omni.sampling.SamplingConfig`` (``PRESETS``) that refuses an override its sampler or guidance rule
would ignore:

| preset  | sampler | steps | cfg | guidance | start |
|---|---|---|---|---|---|
| fast    | DDIM    | 10    | 2.5 | ``GUIDANCE_PRESETS["fast"]``  (L-BFGS, tol 1 cm, spike-free) | auto |
| default | DDIM    | 20    | 2.5 | ``GUIDANCE_PRESETS["default"]`` (L-BFGS, tol 5 mm, spike-free) | auto |
| paper   | DDPM    | 1000  | 2.5 | ``GUIDANCE_PRESETS["paper"]`` (the official code exactly) | noise |

Start (``init=``): ``noise`` is the paper's pure Gaussian noise; ``retrieval`` starts from the
real bank clip that best matches the prompt, noised to ``init_strength`` of the steps
(``free_init_strength`` without any control; :mod:`omni.retrieval`); ``auto`` is retrieval when
the checkpoint ships a bank, else noise.

Length precedence: an explicit ``length=`` argument, else the control's ``"length"``, else 196;
an explicit length that differs from the control's own raises ``ValueError``.

Frames the model sees: a model built with ``use_padding_mask`` attends only to real frames, so
generating ``length`` frames directly is equivalent to masking a 196-frame tail and cheaper.
A model without padding masks (the official one) was trained on sequences zero-padded to 196
whose padding it attends to, so — like the official sampler — it generates all 196 frames and
the first ``length`` are returned. A checkpoint may override this with ``meta["pad_to_max"]``.
:meth:`OmniControlPipeline.generate_batch` follows the same rule per sample: a padding-mask
model gets a frame mask from ``lengths`` (each sample at its own length, zeros past it).

Ablations (paper Table 3) are overrides of ``generate`` / ``generate_batch``:
``guidance=None`` (or ``'none'``) drops spatial guidance; ``realism=False`` gives the network a
zero hint and an all-False hint mask (no realism guidance) while spatial guidance still uses the
real targets; ``guidance_variable='x_t'`` takes the gradient w.r.t. x_t before the network
instead of μ_t after it.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from omni.control import ControlSpec
from omni.diffusion import ClassifierFreeDenoiser, GaussianDiffusion, SamplingCancelled, StepInfo, sample
from omni.guidance import GUIDED_FEATURES, RuleGuidance, SpatialGuidance, spline_lowpass
from omni.motion import skeleton as sk
from omni.motion.normalization import FeatureNorm, HintNorm
from omni.motion.representation import TARGET_OFFSETS, features_to_joints
from omni.sampling import SAMPLING_PRESETS, SamplingConfig

__all__ = ["OmniControlPipeline", "GenerationResult", "GenerationCancelled", "PRESETS", "default_norms",
           "sample_generators"]

# One typed SamplingConfig per preset (omni.sampling): steps, sampler, CFG, start, realism and the
# guidance rule with only the fields it reads; generate()'s keyword overrides are applied to it.
PRESETS: dict[str, SamplingConfig] = SAMPLING_PRESETS
MAX_SAMPLES = 64
RETRIEVAL_MARGIN = 0.05      # clips within this caption similarity of the best are equally good starts
# a start whose feet travel at most this far (m, any foot joint from its first frame) stands in
# place: the bank's waves, raises, bows and byes travel 1-11 cm, its punches, jumps, kicks 0.5-1.8 m
STILL_FEET_M = 0.15


def _walked(known: tuple[torch.Tensor, torch.Tensor] | None) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Guidance's foot contacts for the walked samples of ``sample(known=…)``: their walk's own."""
    return None if known is None else (known[0], known[1].flatten(1).any(1))


def sample_generators(seed: int, num_samples: int) -> list[torch.Generator]:
    """One CPU generator per sample: sample ``i`` of a run with ``seed`` draws all its noise from
    ``seed + i`` (CPU noise: the same numbers on any device). A sample therefore never depends on
    its batch-mates, and variation ``i`` of a run is the single run with seed ``seed + i``."""
    return [torch.Generator(device="cpu").manual_seed(int(seed) + i) for i in range(int(num_samples))]


class GenerationCancelled(RuntimeError):
    """Raised by :meth:`OmniControlPipeline.generate` when ``progress`` returns ``False``."""


@dataclass
class GenerationResult:
    """What :meth:`OmniControlPipeline.generate` produced (all arrays numpy).

    joints ``(N, T, 22, 3)`` float32 metres; features ``(N, T, 263)`` un-normalised;
    target / target_mask ``(T, 22, 3)`` (zeros / False without control);
    keyframe_errors[i] = ``[{"joint", "frame", "error_m", "axes"}]`` for sample i;
    metrics[i] = ``{"mean_error_m", "max_error_m", "foot_skating_ratio", "num_keyframes",
    "keyframe_spike_share", "max_keyframe_accel_m", "neighbor_error_m", "bone_length_cv",
    "mean_acceleration", "glide_share"}`` (see :mod:`omni.eval.smoothness`, :mod:`omni.eval.realism`;
    the keyframe ones are None without keyframes).
    """
    joints: np.ndarray
    features: np.ndarray
    text: str
    length: int
    fps: int
    control: ControlSpec | None
    target: np.ndarray
    target_mask: np.ndarray
    keyframe_errors: list[list[dict[str, Any]]]
    metrics: list[dict[str, float | int | None]]
    settings: dict[str, Any] = field(default_factory=dict)
    # Per sample, per constraint (omni.constraints.ConstraintSet.report); [] without constraints.
    constraint_report: list[list[dict[str, Any]]] = field(default_factory=list)

    def to_json(self, indent: int | None = 2) -> str:
        """Everything except the arrays (joints / features / targets go to .npy files)."""
        return json.dumps({"text": self.text, "length": self.length, "fps": self.fps,
                           "num_samples": int(self.joints.shape[0]),
                           "control": self.control.to_dict() if self.control else None,
                           "keyframe_errors": self.keyframe_errors, "metrics": self.metrics,
                           "constraint_report": self.constraint_report,
                           "settings": self.settings}, indent=indent, default=_json_default)


def _stoppable(fn: Callable[..., Any], should_stop: Callable[[], bool]) -> Callable[..., Any]:
    """``fn`` that first raises :class:`SamplingCancelled` when ``should_stop()`` is true."""
    def checked(*args: Any, **kwargs: Any) -> Any:
        if should_stop():
            raise SamplingCancelled("sampling cancelled during spatial guidance")
        return fn(*args, **kwargs)
    return checked


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (np.integer, np.floating)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


def default_norms() -> tuple[FeatureNorm, HintNorm]:
    """Statistics for untrained pipelines when no real ones are available (no ../shared needed).

    Means come from the target skeleton's rest pose standing on the floor at the origin; the
    feature std takes HumanML3D's per-group values (spec §1.5) and the hint std the pelvis' raw
    std (0.525, 0.154, 0.926) for every joint. Good enough for decoding random networks at
    human scale; real checkpoints always carry their own statistics.
    """
    pos = np.zeros((sk.NUM_JOINTS, 3))
    for j in range(1, sk.NUM_JOINTS):
        pos[j] = pos[sk.PARENTS[j]] + TARGET_OFFSETS[j]
    pos[:, 1] -= pos[:, 1].min()
    mean = np.zeros(sk.FEATURE_DIM)
    mean[sk.ROOT_Y] = pos[0, 1]
    mean[sk.RIC] = (pos[1:] - pos[0] * np.array([1.0, 0.0, 1.0])).reshape(-1)
    std = np.zeros(sk.FEATURE_DIM)
    for (name, sl), value in zip(sk.FEATURE_GROUPS, (0.01283, 0.01693, 0.15377, 0.12224, 0.29969, 0.01947, 0.35593)):
        std[sl] = value
    hint_std = np.tile([0.525, 0.154, 0.926], (sk.NUM_JOINTS, 1))
    return (FeatureNorm(mean.astype(np.float32), std.astype(np.float32)),
            HintNorm(pos.astype(np.float32), hint_std.astype(np.float32)))


def _pick_device(device: str | torch.device | None) -> torch.device:
    if device is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        return torch.device(device)
    except (RuntimeError, TypeError) as err:
        raise ValueError(f"device: {device!r} is not a torch device ({err})") from err


class OmniControlPipeline:
    """Model + statistics + text encoder + samplers. Build with :meth:`from_pretrained` or
    :meth:`random_init`; call :meth:`generate`."""

    def __init__(self, model: torch.nn.Module, feature_norm: FeatureNorm, hint_norm: HintNorm,
                 text_encoder: Any, *, device: str | torch.device | None = None,
                 pad_to_max: bool | None = None, meta: dict | None = None, retrieval_bank: Any = None) -> None:
        self.device = _pick_device(device)
        self.retrieval_bank = retrieval_bank  # omni.retrieval.RetrievalBank for init="retrieval"
        self.model = model.to(self.device).eval()
        self.config = model.config
        self.feature_norm, self.hint_norm, self.text_encoder = feature_norm, hint_norm, text_encoder
        if getattr(text_encoder, "dim", self.config.text_dim) != self.config.text_dim:
            raise ValueError(f"text_encoder: {getattr(text_encoder, 'name', '?')} gives {text_encoder.dim}-d "
                             f"embeddings but the model expects {self.config.text_dim}")
        self.pad_to_max = (not self.config.use_padding_mask) if pad_to_max is None else bool(pad_to_max)
        self.meta = dict(meta or {})
        self._base_diffusion = GaussianDiffusion(1000, "cosine")
        self._diffusions: dict[int, GaussianDiffusion] = {}

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_pretrained(cls, path: str | Path | None = None, device: str | torch.device | None = None
                        ) -> "OmniControlPipeline":
        """Load a checkpoint folder (None → ``omni.checkpoint.DEFAULT_CHECKPOINT_DIR``)."""
        from omni.checkpoint import DEFAULT_CHECKPOINT_DIR, load_checkpoint
        from omni.text import shared_text_encoder

        folder = Path(DEFAULT_CHECKPOINT_DIR if path is None else path)
        if not (folder / "config.json").is_file():
            hint = (" (the default model is not shipped yet: train one with `python -m omni train`, "
                    "pass a checkpoint path, or use OmniControlPipeline.random_init())") if path is None else ""
            raise ValueError(f"checkpoint: no checkpoint folder at {folder}{hint}")
        from omni.retrieval import RetrievalBank

        dev = _pick_device(device)
        ckpt = load_checkpoint(folder, device=dev)
        meta = dict(ckpt.meta or {})
        bank = (RetrievalBank.load(folder, ckpt.text_encoder_name, ckpt.feature_norm)
                if RetrievalBank.exists(folder) else None)
        return cls(ckpt.model, ckpt.feature_norm, ckpt.hint_norm, shared_text_encoder(ckpt.text_encoder_name),
                   device=dev, pad_to_max=meta.get("pad_to_max"), meta={**meta, "checkpoint": str(folder)},
                   retrieval_bank=bank)

    @classmethod
    def random_init(cls, config: Any = None, text_encoder: str | Any = "minilm",
                    feature_norm: FeatureNorm | None = None, hint_norm: HintNorm | None = None,
                    seed: int = 0, device: str | torch.device | None = None) -> "OmniControlPipeline":
        """An untrained pipeline for tests and benchmarks (``config`` default ``ModelConfig.tiny()``).

        Statistics: the ones passed in, else those of the default checkpoint when it exists,
        else :func:`default_norms`. The global torch RNG is left untouched.
        """
        from omni.checkpoint import DEFAULT_CHECKPOINT_DIR
        from omni.model import CMDM, ModelConfig
        from omni.text import shared_text_encoder

        config = ModelConfig.tiny() if config is None else config
        if isinstance(config, str):
            config = ModelConfig.preset(config)
        if (feature_norm is None) != (hint_norm is None):
            raise ValueError("feature_norm / hint_norm: give both or neither")
        if feature_norm is None:
            stats = Path(DEFAULT_CHECKPOINT_DIR)
            if all((stats / n).is_file() for n in ("Mean.npy", "Std.npy", "Mean_raw.npy", "Std_raw.npy")):
                feature_norm, hint_norm = FeatureNorm.from_dir(stats), HintNorm.from_dir(stats)
            else:
                feature_norm, hint_norm = default_norms()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = CMDM(config)
        encoder = shared_text_encoder(text_encoder) if isinstance(text_encoder, str) else text_encoder
        return cls(model, feature_norm, hint_norm, encoder, device=device,
                   meta={"random_init": True, "seed": seed})

    # ------------------------------------------------------------------ helpers
    def diffusion(self, steps: int) -> GaussianDiffusion:
        """The 1000-step cosine diffusion respaced to ``steps`` (cached)."""
        if steps not in self._diffusions:
            self._diffusions[steps] = (self._base_diffusion if steps == 1000
                                       else self._base_diffusion.respace(steps))
        return self._diffusions[steps]

    def encode_text(self, text: str) -> torch.Tensor:
        """The model's text condition on the pipeline's device: ``[1, D]`` pooled, or
        ``[1, 1 + text_tokens, D]`` for a word-token model (the encoder caches per string)."""
        return self.encode_texts([text])

    def encode_texts(self, texts: list[str]) -> torch.Tensor:
        """``[B, D]`` (or ``[B, 1 + text_tokens, D]``) text conditions on the pipeline's device."""
        tokens = getattr(self.config, "text_tokens", 0)
        if tokens:
            return self.text_encoder.encode_condition(list(texts), tokens).to(self.device)
        return self.text_encoder.encode(list(texts)).to(self.device)

    def decode(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised ``[B, T, 263]`` → joints ``[B, T, 22, 3]`` metres."""
        return features_to_joints(self.feature_norm.denormalize(x))

    def check_inputs(self, text: Any, control: Any, length: Any, seed: Any, num_samples: Any,
                     preset: Any, steps: Any, progress: Any, overrides: dict[str, Any]
                     ) -> tuple[ControlSpec | None, int, dict[str, Any], RuleGuidance | None]:
        """Validate everything up front; returns (control, length, sampler settings, guidance)."""
        if not isinstance(text, str):
            raise ValueError(f"text: must be a string, got {type(text).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2 ** 63:
            raise ValueError(f"seed: must be a non-negative integer, got {seed!r}")
        if isinstance(num_samples, bool) or not isinstance(num_samples, (int, np.integer)) \
                or not 1 <= num_samples <= MAX_SAMPLES:
            raise ValueError(f"num_samples: must be an integer in 1..{MAX_SAMPLES}, got {num_samples!r}")
        if preset not in PRESETS:
            raise ValueError(f"preset: must be one of {', '.join(PRESETS)}, got {preset!r}")
        if steps is not None and (isinstance(steps, bool) or not isinstance(steps, (int, np.integer))
                                  or not 1 <= steps <= 1000):
            raise ValueError(f"steps: must be an integer in 1..1000, got {steps!r}")
        if progress is not None and not callable(progress):
            raise ValueError("progress: must be callable(step, total, preview_joints) or None")
        spec = None if control is None else ControlSpec.from_json(control)
        if spec is not None:
            n = spec.resolve_length(length)
        else:
            if length is not None and (isinstance(length, bool) or not isinstance(length, (int, np.integer))):
                raise ValueError(f"length: must be an integer number of frames, got {length!r}")
            n = sk.MAX_FRAMES if length is None else int(length)
            if not sk.MIN_FRAMES <= n <= sk.MAX_FRAMES:
                raise ValueError(f"length: {n} frames is outside {sk.MIN_FRAMES}..{sk.MAX_FRAMES}")
        cleanup = overrides.get("foot_cleanup", False)
        if not isinstance(cleanup, (bool, np.bool_)):
            raise ValueError(f"foot_cleanup: must be True or False, got {cleanup!r}")
        # the preset's typed config with the overrides: names a keyword that is unknown, invalid
        # or that the preset's sampler / guidance rule would ignore
        config = PRESETS[preset].with_overrides(
            steps=steps, **{k: v for k, v in overrides.items() if k != "foot_cleanup"})
        init = config.init
        if init == "auto":
            init = "retrieval" if self.retrieval_bank is not None else "noise"
        if init == "retrieval" and self.retrieval_bank is None:
            raise ValueError("init: 'retrieval' needs a retrieval bank beside the model "
                             "(python -m omni build-bank --checkpoint DIR --data DIR)")
        settings = {"sampler": config.sampler, "steps": config.steps, "cfg_scale": config.cfg_scale,
                    "eta": config.eta, "realism": config.realism, "foot_cleanup": bool(cleanup),
                    "init": init, "init_strength": float(config.init_strength),
                    "free_init_strength": float(config.free_init_strength),
                    "free_edit_hz": config.free_edit_hz if init == "retrieval" else None, "init_fit": config.init_fit,
                    "route_legs": config.route_legs and init == "retrieval",
                    "still_legs": config.still_legs and init == "retrieval",
                    "gait_legs": config.gait_legs and init == "retrieval"}
        return spec, n, settings, config.guidance

    # ------------------------------------------------------------------ generate
    def generate(self, text: str, control: Any = None, length: int | None = None, seed: int = 0,
                 num_samples: int = 1, preset: str = "default", steps: int | None = None,
                 progress: Callable[[int, int, np.ndarray], bool | None] | None = None,
                 should_stop: Callable[[], bool] | None = None, constraints: Any = None,
                 **overrides: Any) -> GenerationResult:
        """Generate ``num_samples`` motions of ``text`` under ``control``.

        constraints: inequality / region / scene constraints (:mod:`omni.constraints`: a
        ``ConstraintSet``, or a JSON list) on top of any ``"constraints"`` of the control; their
        hinge terms join spatial guidance and ``result.constraint_report`` lists violations.

        control: ControlSpec | dict | JSON string | path; length: frames (see module docstring
        for precedence); steps: overrides the preset's denoising steps; progress(step, total,
        preview_joints (N, length, 22, 3)) runs once per step, 1-based, and ``False`` cancels
        (:class:`GenerationCancelled`). overrides: cfg_scale, sampler ('ddpm'|'ddim'), eta,
        guidance (preset name | dict | RuleGuidance | None), guidance_rule, guidance_iters,
        guidance_iters_late, guidance_late_threshold, guidance_lr, guidance_strength (the
        official numerator 20), guidance_tol, guidance_variable ('mu' | 'x_t'), zero_frame0,
        realism (False: the network sees no hint; spatial guidance still uses the targets).
        should_stop() → True cancels (:class:`GenerationCancelled`) within one network pass or
        one guidance iteration, so a 500-iteration step of the ``paper`` preset stops at once.
        """
        if should_stop is not None and not callable(should_stop):
            raise ValueError("should_stop: must be callable() -> bool or None")
        spec, n, settings, gcfg = self.check_inputs(text, control, length, seed, num_samples, preset,
                                                    steps, progress, overrides)
        cset = self._constraints(spec, constraints, n, gcfg)
        t_start = time.perf_counter()
        dev, nb = self.device, int(num_samples)
        frames = sk.MAX_FRAMES if self.pad_to_max else n
        target_np = np.zeros((n, sk.NUM_JOINTS, 3), np.float32)
        mask_np = np.zeros((n, sk.NUM_JOINTS, 3), bool)
        if spec is not None:
            target_np, mask_np = spec.to_targets(n)
        target = torch.zeros(nb, frames, sk.NUM_JOINTS, 3, device=dev)
        mask = torch.zeros(nb, frames, sk.NUM_JOINTS, 3, dtype=torch.bool, device=dev)
        target[:, :n] = torch.from_numpy(target_np).to(dev)
        mask[:, :n] = torch.from_numpy(mask_np).to(dev)
        hint = self.hint_norm.normalize(target) * mask
        model_hint, model_mask = self._realism_inputs(hint, mask, settings["realism"])
        frame_mask = None
        if self.config.use_padding_mask and frames != n:
            frame_mask = (torch.arange(frames, device=dev) < n).expand(nb, frames)
        has_text = bool(text.strip())
        text_emb = None
        if has_text:
            one = self.encode_text(text)
            text_emb = one.expand(nb, *one.shape[1:])
        # Without text both CFG passes are identical: run only one.
        cfg_scale = float(settings["cfg_scale"]) if has_text else 1.0
        denoiser = ClassifierFreeDenoiser(self.model, text_emb, model_hint, model_mask, scale=cfg_scale,
                                          frame_mask=frame_mask)
        extra = cset.loss(frames, n) if cset is not None else None
        guide = SpatialGuidance(gcfg, self.feature_norm, self.hint_norm, extra_loss=extra) if gcfg is not None else None
        if guide is not None and should_stop is not None:
            guide.decode = _stoppable(guide.decode, should_stop)   # guidance decodes once per iteration
        controlled = bool(mask_np.any()) or extra is not None   # keyframes or constraints
        use_guide = guide is not None and controlled
        diffusion = self.diffusion(settings["steps"])

        def callback(info: StepInfo) -> bool | None:
            if should_stop is not None and should_stop():
                return False
            if progress is None:
                return None
            preview = self.decode(info.x0_hat[:, :n]).detach().cpu().numpy()
            return progress(info.step + 1, info.total, preview)

        generator = sample_generators(seed, nb)
        init_x0, start, init_report = None, None, None
        if settings["init"] == "retrieval":
            fit = (target_np, mask_np) if settings["init_fit"] else (None, None)
            init_x0, init_report = self.retrieval_init(text, n, nb, int(seed), frames, *fit)
            start = self._start_step(settings, diffusion, controlled)
        known = self._kept_legs(init_x0, init_report, [n] * nb, settings, [controlled] * nb)
        try:
            x0 = sample(denoiser, (nb, frames, self.config.num_features), diffusion, init=init_x0, start=start,
                        known=known,   # on every step: released for the last tenth, the root drifted 0.8 m
                        sampler=settings["sampler"], eta=float(settings["eta"]),
                        guide_fn=guide.guide_fn(target, mask, _walked(known)) if use_guide else None,
                        guide_on="x_t" if gcfg is not None and gcfg.variable == "x_t" else "mean",
                        callback=callback if (progress is not None or should_stop is not None) else None,
                        generator=generator, device=dev)
        except SamplingCancelled as err:
            raise GenerationCancelled(str(err)) from err
        x0 = self._free_edit(x0, init_x0, init_report, [n] * nb, settings, [controlled] * nb)
        if guide is not None and gcfg.polishes:
            x0 = torch.cat([guide.polish(x0[:, :n], target[:, :n], mask[:, :n]), x0[:, n:]], 1)
        with torch.no_grad():
            features = self.feature_norm.denormalize(x0[:, :n])
            joints = features_to_joints(features)
        joints_np = joints.float().cpu().numpy().astype(np.float32)
        features_np = features.float().cpu().numpy().astype(np.float32)
        if settings["foot_cleanup"]:  # joints only: features stay the model's output
            from omni.motion.foot_cleanup import clean_feet
            joints_np = np.stack([clean_feet(j, f, mask_np)[0] for j, f in zip(joints_np, features_np)])
        elapsed = time.perf_counter() - t_start
        kf_errors, metrics = self._control_report(joints_np, target_np, mask_np, spec)
        constraint_report: list[list[dict[str, Any]]] = []
        if cset is not None:
            from omni.constraints import summary_metrics

            constraint_report = cset.report(joints_np)
            for m, rows in zip(metrics, constraint_report):
                m.update(summary_metrics(rows))
        settings.update({
            "preset": preset, "cfg_scale_used": cfg_scale, "seed": int(seed), "num_samples": nb,
            "sample_seeds": [int(seed) + i for i in range(nb)],
            "length": n, "model_frames": frames, "device": str(dev),
            "text_encoder": getattr(self.text_encoder, "name", type(self.text_encoder).__name__),
            "guidance": None if gcfg is None else gcfg.to_dict(), "guidance_applied": use_guide,
            **({"retrieved": init_report} if init_report is not None else {}),
            **({"constraints": cset.to_json()} if cset is not None else {}),
            "guidance_iterations": guide.stats.total_iterations if use_guide else 0,
            "model": self.config.to_dict() if hasattr(self.config, "to_dict") else str(self.config),
            "timing": {"total_s": round(elapsed, 4), "per_sample_s": round(elapsed / nb, 4)},
            **({"checkpoint": self.meta["checkpoint"]} if "checkpoint" in self.meta else {}),
        })
        return GenerationResult(joints=joints_np, features=features_np,
                                text=text, length=n, fps=sk.FPS, control=spec, target=target_np,
                                target_mask=mask_np, keyframe_errors=kf_errors, metrics=metrics, settings=settings,
                                constraint_report=constraint_report)

    @staticmethod
    def _constraints(spec: ControlSpec | None, constraints: Any, length: int,
                     gcfg: RuleGuidance | None) -> Any:
        """The run's ``omni.constraints.ConstraintSet`` (the control's + ``constraints``) or None."""
        from omni.constraints import ConstraintSet

        cset = ConstraintSet.gather(constraints, spec.constraints if spec is not None else None)
        if cset is None:
            return None
        if gcfg is None:
            raise ValueError("constraints: need spatial guidance (guidance=None disables it)")
        cset.check_length(length)
        if spec is not None and cset.transform is None:   # a long motion's windows are checked once, globally
            conflicts = cset.scene_conflicts(spec.keyframes())
            if conflicts:
                raise ValueError("; ".join(conflicts))
        return cset

    def generate_batch(self, texts: list[str], hint: torch.Tensor, mask: torch.Tensor,
                       lengths: Any = None, seed: int = 0, preset: str = "default", steps: int | None = None,
                       cfg_scale: float | None = None, **overrides: Any) -> torch.Tensor:
        """Batched generation for evaluation: one text, hint and mask per sample.

        ``hint`` normalised ``[B, T, 22, 3]``, ``mask`` bool ``[B, T, 22, 3]``, ``lengths``
        ``[B]`` ints in 1..T (None → all T). A model with ``config.use_padding_mask`` (and no
        ``pad_to_max``) generates each sample at its own length: padded frames are masked out of
        attention and the output is zero past each length, and no keyframe may lie at or beyond
        a sample's length. The official model (no padding mask) generates all ``T`` frames, as
        the official evaluation does. ``overrides`` as for :meth:`generate` (``guidance=None``,
        ``realism=False``, ``guidance_variable='x_t'``, ``guidance_*``, ``sampler``...).
        Returns the *normalised* x0 ``[B, T, 263]`` (no progress, no report).
        """
        if not isinstance(texts, (list, tuple)) or not all(isinstance(t, str) for t in texts):
            raise ValueError("texts: must be a list of strings")
        if not isinstance(hint, torch.Tensor) or hint.dim() != 4 or hint.shape[0] != len(texts) \
                or tuple(hint.shape[2:]) != (sk.NUM_JOINTS, 3):
            raise ValueError(f"hint: expected a tensor [{len(texts)}, T, 22, 3], got "
                             f"{tuple(hint.shape) if isinstance(hint, torch.Tensor) else type(hint).__name__}")
        if not isinstance(mask, torch.Tensor) or mask.shape != hint.shape or mask.dtype != torch.bool:
            raise ValueError(f"mask: expected a bool tensor of shape {tuple(hint.shape)}")
        if cfg_scale is not None:
            overrides["cfg_scale"] = cfg_scale
        _, _, settings, gcfg = self.check_inputs("", None, None, seed, 1, preset, steps, None, overrides)
        b, frames = hint.shape[:2]
        lens = self._check_lengths(lengths, b, frames)
        dev = self.device
        hint, mask = hint.to(dev), mask.to(dev)
        frame_mask = None
        if self.generates_per_length:
            frame_mask = torch.arange(frames, device=dev)[None] < lens.to(dev)[:, None]   # [B, T]
            late = mask.any((-1, -2)) & ~frame_mask
            if bool(late.any()):
                i, f = (int(v) for v in torch.nonzero(late)[0])
                raise ValueError(f"mask: sample {i} has a keyframe at frame {f}, at or beyond its length "
                                 f"{int(lens[i])}")
        model_hint, model_mask = self._realism_inputs(hint * mask, mask, settings["realism"])
        emb = self.encode_texts(list(texts))
        denoiser = ClassifierFreeDenoiser(self.model, emb, model_hint, model_mask,
                                          scale=float(settings["cfg_scale"]), frame_mask=frame_mask)
        guide = SpatialGuidance(gcfg, self.feature_norm, self.hint_norm) if gcfg is not None else None
        generator = sample_generators(seed, b)
        diffusion = self.diffusion(settings["steps"])
        init_x0, start, known, report = None, None, None, None
        controlled = mask.flatten(1).any(1).tolist()   # per sample
        if settings["init"] == "retrieval":  # each sample from the clip that best matches its text and control
            goals = self.hint_norm.denormalize(hint.cpu()).numpy()   # metres, for the clips' control fit
            fit = settings["init_fit"]
            picks = [self.retrieval_init(text, int(n), 1, int(seed) + i, frames, goals[i, :n] if fit else None,
                                         mask[i, :n].cpu().numpy() if fit else None)
                     for i, (text, n) in enumerate(zip(texts, lens.tolist()))]
            init_x0, report = torch.cat([x for x, _ in picks]), [r[0] for _, r in picks]
            # one start for the batch: a batch with any control starts at the control's strength
            start = self._start_step(settings, diffusion, controlled=any(controlled))
            known = self._kept_legs(init_x0, report, lens.tolist(), settings, controlled)
        guide_fn = (guide.guide_fn(guide.targets_from_hint(hint, mask), mask, _walked(known))
                    if guide and bool(mask.any()) else None)
        x0 = sample(denoiser, (b, frames, self.config.num_features), diffusion, init=init_x0, start=start,
                    sampler=settings["sampler"], eta=float(settings["eta"]),
                    guide_fn=guide_fn, guide_on="x_t" if gcfg is not None and gcfg.variable == "x_t" else "mean",
                    generator=generator, device=dev, known=known)
        x0 = self._free_edit(x0, init_x0, report, lens.tolist(), settings, controlled)
        if guide is not None and gcfg.polishes:
            x0 = guide.polish(x0, guide.targets_from_hint(hint, mask), mask, frame_mask)
        if frame_mask is not None:
            x0 = x0 * frame_mask[..., None]  # frames past a length were never seen: report zeros
        return x0

    def retrieval_init(self, text: str, length: int, num_samples: int, seed: int, frames: int,
                       target: np.ndarray | None = None, mask: np.ndarray | None = None
                       ) -> tuple[torch.Tensor, list[dict[str, Any]]]:
        """Clean starting motions for ``init="retrieval"``: normalised ``[N, frames, 263]`` (zero
        past ``length``), one bank clip per sample — sample ``i`` takes the ``(seed + i)``-th of
        :meth:`RetrievalBank.starts` for the prompt and the control (``target`` / ``mask``
        ``(length, 22, 3)``; a pelvis route starts from a real walk laid onto it), cycling, and
        cuts its window with ``seed + i``'s generator (as :func:`sample_generators`) — and what
        was used (clip id, mirrored, caption, score, fit, window). In turn, not at random: drawn
        from each seed's generator, consecutive seeds fell on one start far more often than
        chance (``default_rng([s, 7]).integers(2)`` is 1 for s = 0..4), so the studio's
        variations of a prompt with two starts were one motion; in turn, seed 0 takes the best."""
        from omni.eval.smoothness import feet_travel
        from omni.motion.representation import joints_to_features
        from omni.retrieval import is_gait

        bank = self.retrieval_bank
        pooled = self.text_encoder.encode([text])[0] if text.strip() else torch.zeros(self.config.text_dim)
        starts = bank.starts(pooled, length, target, mask, k=8, margin=RETRIEVAL_MARGIN, prompt=text)
        out = torch.zeros(num_samples, frames, self.config.num_features)
        report = []
        for i in range(num_samples):
            rng = np.random.default_rng([seed + i, 7])   # sample i's window is seed + i's, whatever the batch
            pick = starts[(seed + i) % len(starts)]
            window, how = bank.window(pick, length, rng)
            feats = joints_to_features(window)  # (length, 263), re-origined and facing +z
            out[i, :length] = torch.as_tensor(self.feature_norm.normalize(feats), dtype=torch.float32)
            report.append({"clip": bank.clip_ids[pick.clip], "mirrored": pick.mirror, "caption": pick.caption,
                           "kind": bank.kind_of(pick.clip, pick.mirror), "score": round(pick.score, 4),
                           **pick.fit, "window": how,
                           "walked": pick.path is not None, "borrowed": pick.borrowed,
                           "stands": bool(feet_travel(window)[0] <= STILL_FEET_M), "gait": is_gait(window)})
        return out.to(self.device), report

    @staticmethod
    def _start_step(settings: dict[str, Any], diffusion: Any, controlled: bool) -> int:
        """The step a retrieval start is noised to: ``init_strength`` of the steps with a control,
        ``free_init_strength`` without one (recorded as ``settings["init_strength_used"]``)."""
        strength = settings["init_strength"] if controlled else settings["free_init_strength"]
        settings["init_strength_used"] = strength
        return max(0, min(diffusion.num_timesteps - 1, int(round(strength * diffusion.num_timesteps)) - 1))

    @staticmethod
    def _free_edit(x0: torch.Tensor, init_x0: torch.Tensor | None, report: list[dict[str, Any]] | None,
                   lengths: list[int], settings: dict[str, Any], controlled: list[bool]) -> torch.Tensor:
        """``x0 [B, T, 263]`` (normalised) with each sample that has no control (``controlled``
        False) and a retrieval start keeping its clip's motion faster than ``free_edit_hz``: on
        its real frames (``lengths``), root and joint features (0..66) = the start + the network's
        edit of it (x0 − start) low-passed (:func:`omni.guidance.spline_lowpass`). Each report
        entry gets ``edit_hz`` (the cutoff, or None where the whole output is the network's).

        Why: from a clip noised to a fifth of the steps the network keeps the layout and remakes
        the detail, and it damps what is fast and small and trembles where the clip rests (a
        3-4 Hz tremor of a few millimetres on a resting hand): the quality report's user prompts
        (22 labels x 4 x 8 seeds) passed their probes 91 % with its whole edit, 96 % with it
        low-passed to 0.5 Hz (wave both hands 0.38 -> 0.94: the hands came up, then waved once).
        What the network changes slowly (the pose, an arm's height) stays its own. A controlled
        sample's edit is the control's and stays whole."""
        if init_x0 is None or report is None:
            return x0
        hz, out = settings["free_edit_hz"], x0.clone()
        for b, (n, c, r) in enumerate(zip(lengths, controlled, report)):
            r["edit_hz"] = None if c else hz
            if not c and hz is not None:
                start = init_x0[b:b + 1, :n, :GUIDED_FEATURES]
                edit = x0[b:b + 1, :n, :GUIDED_FEATURES] - start
                out[b:b + 1, :n, :GUIDED_FEATURES] = start + spline_lowpass(edit, hz)
        return out

    @staticmethod
    def _kept_legs(init_x0: torch.Tensor | None, report: list[dict[str, Any]] | None, lengths: list[int],
                   settings: dict[str, Any], controlled: list[bool]) -> tuple[torch.Tensor, torch.Tensor] | None:
        """``sample(known=…)`` for the samples that keep their start's legs and root
        (``skeleton.LOWER_BODY``) on their real frames (``lengths``, one per sample), but not the
        root's height; None if none does. Each report entry gets ``legs_kept``.

        A walked route (``route_legs``): a start that is a real walk laid onto the sample's pelvis
        route keeps it, and the root's height is the route's (a walk's pelvis is ~0.95 m, the
        official circle's 0.8 m: pasting the walk's made the guidance pull every keyed frame down
        alone, a 5 cm zig-zag). A walk borrowed from another kind of motion (the prompt's own clips
        do not walk the route) would otherwise be turned into a glide by the network following the
        prompt; a walking prompt's own walk, left to the network, drifts off the route (1.1 m off at
        10 m unguided) and the guidance drags the body back over its planted feet. Measured,
        default against no route legs: skating 0.96 -> 0.45 on the proud-run preset, 0.84 -> 0.48
        on benchmarks/bench_sampling.py's 1 m/s walk, keys met as well, no foot floating or sinking
        (benchmarks/control_quality.py ``no_route_legs``); a shuffling walk (backwards, elderly)
        keeps its real clip's own skating, a little above the network's glide by that measure.

        Standing legs (``still_legs``): a sample with no control (``controlled`` False) whose
        start stands in place (report ``stands``: feet within ``STILL_FEET_M``) keeps them too.
        At low noise the network passes part of its input's noise through (benchmarks/
        denoise_floor.py): a standing person's knees and feet came out trembling by millimetres
        and creeping over the floor. Measured side by side when adopted (benchmarks/kept_legs.py --legs
        still, the 9 standing labels x 4 user prompts x 2 seeds, starts held rather than looped, init
        strength 0.5; today's numbers are in docs/RESULTS.md): the legs'
        acceleration 1.22 -> 0.22 m/s² (real 0.15), the feet's creep 14.8 -> 0.9 cm (real 0.8), the
        probes 85 -> 83 % (one wave_both sample); the whole body's acceleration over real 1.77 ->
        1.42, what is left being the network's own arms and torso (a wave's arms, weaker than
        real, then show: wave_both 0.94 -> 0.72).

        Stepping legs (``gait_legs``): a sample with no control whose start travels (report
        ``gait``: :func:`omni.retrieval.is_gait`) keeps them too. Remade from the half-noised
        start (init_strength 0.5), the network evened out the stride's root speed, so the stance
        foot slid: "a person sprinting hard" skated on 69 % of its frames with the feet changing
        sides 0.2 times a second, the real sprint it started from 3 % and 3.4
        (benchmarks/kept_legs.py --legs gait).
        """
        if init_x0 is None or report is None:
            return None
        kept = [bool((settings["route_legs"] and r["walked"]) or (settings["still_legs"] and not c and r["stands"])
                     or (settings["gait_legs"] and not c and r["gait"]))
                for r, c in zip(report, controlled)]
        for r, k in zip(report, kept):
            r["legs_kept"] = k
        if not any(kept):
            return None
        where = torch.zeros(init_x0.shape, dtype=torch.bool, device=init_x0.device)
        legs = torch.tensor([f for f in sk.joint_features(sk.LOWER_BODY) if f != sk.ROOT_Y.start],
                            device=init_x0.device)
        for i, (keep, n) in enumerate(zip(kept, lengths)):
            if keep:
                where[i, :n, legs] = True
        return init_x0, where

    @property
    def generates_per_length(self) -> bool:
        """True when :meth:`generate_batch` generates each sample at its own length."""
        return bool(self.config.use_padding_mask and not self.pad_to_max)

    @staticmethod
    def _check_lengths(lengths: Any, batch: int, frames: int) -> torch.Tensor:
        """``lengths`` (None, sequence or tensor) → long ``[B]`` in 1..T."""
        if lengths is None:
            return torch.full((batch,), frames, dtype=torch.long)
        try:
            lens = torch.as_tensor(np.asarray(lengths.cpu() if isinstance(lengths, torch.Tensor) else lengths))
        except (TypeError, ValueError) as err:
            raise ValueError(f"lengths: must be {batch} integers, got {lengths!r}") from err
        if lens.dim() != 1 or lens.shape[0] != batch or lens.dtype.is_floating_point or lens.dtype == torch.bool:
            raise ValueError(f"lengths: expected {batch} integers, got {lengths!r}")
        if bool(((lens < 1) | (lens > frames)).any()):
            raise ValueError(f"lengths: every length must be in 1..{frames} (the hint's frames), got {lens.tolist()}")
        return lens.long()

    @staticmethod
    def _realism_inputs(hint: torch.Tensor, mask: torch.Tensor, realism: bool
                        ) -> tuple[torch.Tensor, torch.Tensor]:
        """What the network's hint branch sees: the hint, or (no realism guidance) nothing at all."""
        if realism:
            return hint, mask
        return torch.zeros_like(hint), torch.zeros_like(mask)

    @staticmethod
    def _control_report(joints: np.ndarray, target: np.ndarray, mask: np.ndarray, spec: ControlSpec | None
                        ) -> tuple[list[list[dict[str, Any]]], list[dict[str, Any]]]:
        """Per-keyframe errors (over the constrained axes) and per-sample summary metrics."""
        from omni.eval.metrics import foot_skating_ratio
        from omni.eval.realism import glide_share
        from omni.eval.smoothness import bone_length_cv, keyframe_spike_metrics, mean_acceleration

        err = np.linalg.norm((joints - target[None]) * mask[None], axis=-1)   # (N, T, 22)
        frames, jts = np.nonzero(mask.any(-1))
        skating = foot_skating_ratio(joints)
        # What the keyframe error alone hides: spikes at keyframes, neighbours off target, bones.
        spikes = keyframe_spike_metrics(joints, target, mask)
        cv, accel = bone_length_cv(joints), mean_acceleration(joints)
        names = sk.JOINT_NAMES
        kf_errors, metrics = [], []
        for i in range(joints.shape[0]):
            rows = [{"joint": names[j], "frame": int(f), "error_m": float(err[i, f, j]),
                     "axes": "".join(a for a, m in zip("xyz", mask[f, j]) if m)} for f, j in zip(frames, jts)]
            e = err[i, frames, jts]
            kf_errors.append(rows)
            metrics.append({"mean_error_m": float(e.mean()) if len(e) else None,
                            "max_error_m": float(e.max()) if len(e) else None,
                            "foot_skating_ratio": float(skating[i]), "num_keyframes": int(len(e)),
                            "keyframe_spike_share": spikes[i]["keyframe_spike_share"],
                            "max_keyframe_accel_m": spikes[i]["max_keyframe_accel_m"],
                            "neighbor_error_m": spikes[i]["neighbor_error_m"],
                            "bone_length_cv": float(cv[i]), "mean_acceleration": float(accel[i]),
                            # a slow glide the skating ratio (0.5 m/s threshold) does not see
                            "glide_share": glide_share(joints[i])})
        return kf_errors, metrics
