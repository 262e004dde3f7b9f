"""Run one generation for the studio or the API: validate, stream progress, export files.

No gradio here: ``run_generation`` is a plain generator yielding ``Progress`` events and one
final ``RunRecord``; the UI and the API map those to their outputs. The pipeline's blocking
``generate`` runs in a worker thread whose per-step callback feeds a queue, so the generator
can stream every step and a cancel flag (or the client going away) stops the sampler.
"""
from __future__ import annotations

import json
import math
import os
import queue
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from omni.export import write_glb, write_npy
from omni.io.bvh import write_bvh
from omni.motion.skeleton import FPS
from ui.control_model import parse_control_text, seconds_to_frames

PRESETS: tuple[str, ...] = ("fast", "default", "paper")
MAX_VARIATIONS: int = 4
MAX_PROMPT_CHARS: int = 500
MAX_SEED: int = 2**31 - 1


def output_root() -> Path:
    """Where runs are written: ``$OMNI_OUTPUTS`` or a folder in the system temp dir (served by gradio)."""
    return Path(os.environ.get("OMNI_OUTPUTS", Path(tempfile.gettempdir()) / "omnicontrol-studio"))


@dataclass(frozen=True)
class RunRequest:
    """Everything one run needs, validated (see ``make_request``)."""
    prompt: str
    control: dict[str, Any] | None
    length: int                     # frames
    seed: int
    num_samples: int = 1
    preset: str = "default"
    overrides: dict[str, float] = field(default_factory=dict)
    steps: int | None = None

    @property
    def length_seconds(self) -> float:
        return self.length / FPS


def _int(value: Any, name: str, lo: int, hi: int) -> int:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: {value!r} is not a number") from None
    if not math.isfinite(f) or f != int(f):
        raise ValueError(f"{name}: {value!r} is not a whole number")
    if not lo <= int(f) <= hi:
        raise ValueError(f"{name}: {int(f)} is outside {lo}–{hi}")
    return int(f)


def make_request(prompt: Any, control: Any, length_seconds: Any, seed: Any, preset: Any = "default",
                 num_samples: Any = 1, cfg_scale: Any = None, guidance_iters: Any = None,
                 guidance_lr: Any = None, steps: Any = None) -> RunRequest:
    """Validate raw UI/API values into a RunRequest; ValueError naming the field otherwise.

    ``control`` is a control dict, a JSON string or empty/None (text only).
    """
    if prompt is None:
        prompt = ""
    if not isinstance(prompt, str):
        raise ValueError(f"prompt: expected text, got {type(prompt).__name__}")
    if len(prompt) > MAX_PROMPT_CHARS:
        raise ValueError(f"prompt: {len(prompt)} characters is more than {MAX_PROMPT_CHARS}")
    length = seconds_to_frames(length_seconds)
    if isinstance(control, dict):
        control = parse_control_text(json.dumps(control), length)
    else:
        control = parse_control_text(control, length)
    if preset not in PRESETS:
        raise ValueError(f"preset: {preset!r} is not one of {', '.join(PRESETS)}")
    overrides: dict[str, float] = {}
    for name, value, lo, hi in (("cfg_scale", cfg_scale, 0.0, 20.0), ("guidance_iters", guidance_iters, 0, 1000),
                                ("guidance_lr", guidance_lr, 0.0, 10.0)):
        if value is None or value == "":
            continue
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: {value!r} is not a number") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"{name}: {value!r} is outside {lo:g}–{hi:g}")
        overrides[name] = int(v) if name == "guidance_iters" else v
    return RunRequest(prompt=prompt.strip(), control=control, length=length,
                      seed=_int(seed, "seed", 0, MAX_SEED), num_samples=_int(num_samples, "num_samples", 1, MAX_VARIATIONS),
                      preset=preset, overrides=overrides,
                      steps=None if steps in (None, "") else _int(steps, "steps", 1, 1000))


@dataclass
class Progress:
    """One diffusion step: ``preview`` (N, T, 22, 3) metres on preview steps, else None."""
    step: int
    total: int
    preview: np.ndarray | None = None


@dataclass
class RunRecord:
    """A finished run: files on disk plus the numbers the UI shows and the history keeps."""
    run_id: str
    created: float
    request: RunRequest
    glb: list[str]
    bvh: list[str]
    npy: str
    control_json: str
    metrics_json: str
    metrics: list[dict[str, Any]]
    keyframe_errors: list[list[dict[str, Any]]]
    settings: dict[str, Any]
    seconds: float

    def summary(self) -> dict[str, Any]:
        """JSON-able summary (the API's metrics payload)."""
        return {"run_id": self.run_id, "prompt": self.request.prompt, "length_frames": self.request.length,
                "length_seconds": self.request.length_seconds, "seed": self.request.seed,
                "preset": self.request.preset, "num_samples": self.request.num_samples,
                "metrics": self.metrics, "keyframe_errors": self.keyframe_errors,
                "settings": self.settings, "seconds": round(self.seconds, 3)}

    def to_state(self) -> dict[str, Any]:
        """Plain dict for ``gr.State`` (the history)."""
        d = asdict(self)
        d["request"] = asdict(self.request)
        return d


class Cancelled(Exception):
    """The run was stopped by the user."""


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)


def export_result(result: Any, request: RunRequest, run_dir: Path, seconds: float) -> RunRecord:
    """Write GLB + BVH per variation, joints .npy, control JSON and metrics JSON into ``run_dir``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    joints = np.asarray(result.joints, dtype=np.float32)
    target = None if request.control is None else np.asarray(result.target)
    mask = None if request.control is None else np.asarray(result.target_mask, dtype=bool)
    glbs, bvhs = [], []
    for i in range(joints.shape[0]):
        glbs.append(str(write_glb(run_dir / f"motion_{i + 1}.glb", joints[i], target, mask, fps=result.fps)))
        bvh = run_dir / f"motion_{i + 1}.bvh"
        write_bvh(bvh, joints[i], fps=result.fps)
        bvhs.append(str(bvh))
    npy = str(write_npy(run_dir / "joints.npy", joints))
    control = {"joints": {}} if request.control is None else request.control
    control_path = run_dir / "control.json"
    control_path.write_text(json.dumps({**control, "text": request.prompt}, indent=1))
    metrics = _jsonable(list(result.metrics))
    errors = _jsonable(list(result.keyframe_errors))
    record = RunRecord(run_id=run_dir.name, created=time.time(), request=request, glb=glbs, bvh=bvhs, npy=npy,
                       control_json=str(control_path), metrics_json=str(run_dir / "metrics.json"),
                       metrics=metrics, keyframe_errors=errors, settings=_jsonable(dict(result.settings)),
                       seconds=seconds)
    Path(record.metrics_json).write_text(json.dumps(record.summary(), indent=1))
    return record


def run_generation(pipeline: Any, request: RunRequest, cancel: threading.Event | None = None,
                   preview_every: int = 5, out_root: Path | None = None) -> Iterator[Progress | RunRecord]:
    """Yield ``Progress`` for every diffusion step, then the ``RunRecord``.

    ``cancel.set()`` stops the sampler at its next step (raises ``Cancelled``); closing the
    generator (a client that went away) does the same, so the worker never outlives the run.
    """
    cancel = cancel or threading.Event()
    events: queue.Queue = queue.Queue()
    started = time.perf_counter()

    def on_step(step: int, total: int, preview: Any) -> bool:
        show = step == 1 or step == total or step % max(1, preview_every) == 0
        events.put(("step", Progress(step, total, np.asarray(preview) if show and preview is not None else None)))
        return not cancel.is_set()

    def work() -> None:
        try:
            result = pipeline.generate(request.prompt, control=request.control, length=request.length,
                                       seed=request.seed, num_samples=request.num_samples, preset=request.preset,
                                       steps=request.steps, progress=on_step, **request.overrides)
            events.put(("done", result))
        except BaseException as e:  # handed to the consumer thread, which re-raises it
            events.put(("error", e))

    worker = threading.Thread(target=work, name="omni-generate", daemon=True)
    worker.start()
    try:
        while True:
            kind, payload = events.get()
            if kind == "step":
                yield payload
            elif kind == "error":
                if cancel.is_set() or type(payload).__name__ == "GenerationCancelled":
                    raise Cancelled("generation cancelled") from payload
                raise payload
            else:
                run_dir = (out_root or output_root()) / f"run_{time.strftime('%Y%m%d_%H%M%S')}_{uuid.uuid4().hex[:6]}"
                yield export_result(payload, request, run_dir, time.perf_counter() - started)
                return
    finally:
        cancel.set()          # no-op after a normal finish; stops the sampler otherwise
        worker.join(timeout=30)
