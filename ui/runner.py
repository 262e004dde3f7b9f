"""One generation request for the studio or the API: validate it, and export what it produced.

No gradio here. ``make_request`` turns raw UI / API values into a validated ``RunRequest``
(``ValueError`` naming the field otherwise); ``export_result`` writes a finished result into a run
folder atomically (``ui.outputs.OutputStore``) and returns the ``RunRecord`` the UI shows and the
history keeps; it says when the motion files are written, so the caller can give its compute slot
back before the videos render. Running a request (threads, slots, cancel, streaming) is
``ui.lifecycle``.
"""
from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from omni.export import write_glb, write_npy
from omni.export.video import write_videos
from omni.io.bvh import write_bvh
from omni.motion.skeleton import FPS
from ui.control_model import parse_control_text, seconds_to_frames
from ui.knobs import PRESETS, parse_knobs
from ui.outputs import OutputStore

MAX_VARIATIONS: int = 4
MAX_PROMPT_CHARS: int = 500
MAX_SEED: int = 2**31 - 1

__all__ = ["PRESETS", "MAX_VARIATIONS", "RunRequest", "RunRecord", "make_request", "export_result", "run_videos"]


@dataclass(frozen=True)
class RunRequest:
    """Everything one run needs, validated (see ``make_request``).

    ``overrides``: ``OmniControlPipeline.generate`` keywords from the Advanced knobs;
    ``foot_cleanup``: None when the engine has no such option (then it is not passed).
    """
    prompt: str
    control: dict[str, Any] | None
    length: int                     # frames
    seed: int
    num_samples: int = 1
    preset: str = "default"
    overrides: dict[str, float] = field(default_factory=dict)
    steps: int | None = None
    foot_cleanup: bool | None = None

    @property
    def length_seconds(self) -> float:
        return self.length / FPS

    def generate_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``pipeline.generate`` (progress / should_stop are added by the runner)."""
        kw: dict[str, Any] = dict(control=self.control, length=self.length, seed=self.seed,
                                  num_samples=self.num_samples, preset=self.preset, steps=self.steps,
                                  **self.overrides)
        if self.foot_cleanup is not None:
            kw["foot_cleanup"] = self.foot_cleanup
        return kw


def _int(value: Any, name: str, lo: int, hi: int) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{name}: {value!r} is not a number")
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
                 num_samples: Any = 1, knobs: dict[str, Any] | None = None, steps: Any = None,
                 foot_cleanup: Any = None) -> RunRequest:
    """Validate raw UI / API values into a RunRequest; ValueError naming the field otherwise.

    ``control``: a control dict, a JSON string or empty / None (text only). ``knobs``: the
    Advanced fields by name (``ui.knobs.KNOBS``; blank = the preset's value; a knob that does
    nothing with this preset is refused). ``steps``: the server's default step count (tests,
    slow machines); a ``steps`` knob wins over it.
    """
    if prompt is None:
        prompt = ""
    if not isinstance(prompt, str):
        raise ValueError(f"prompt: expected text, got {type(prompt).__name__}")
    if len(prompt) > MAX_PROMPT_CHARS:
        raise ValueError(f"prompt: {len(prompt)} characters is more than {MAX_PROMPT_CHARS}")
    if "\x00" in prompt:
        raise ValueError("prompt: contains a NUL character")
    length = seconds_to_frames(length_seconds)
    if isinstance(control, dict):
        control = json.dumps(control)
    control = parse_control_text(control, length)
    if preset not in PRESETS:
        raise ValueError(f"preset: {preset!r} is not one of {', '.join(PRESETS)}")
    overrides = parse_knobs(knobs, preset)
    server_steps = None if steps in (None, "") else _int(steps, "steps", 1, 1000)
    chosen_steps = overrides.pop("steps", None)
    if foot_cleanup is not None and not isinstance(foot_cleanup, (bool, np.bool_)):
        raise ValueError(f"foot_cleanup: expected true or false, got {foot_cleanup!r}")
    return RunRequest(prompt=prompt.strip(), control=control, length=length,
                      seed=_int(seed, "seed", 0, MAX_SEED),
                      num_samples=_int(num_samples, "num_samples", 1, MAX_VARIATIONS),
                      preset=preset, overrides=overrides,
                      steps=int(chosen_steps) if chosen_steps is not None else server_steps,
                      foot_cleanup=None if foot_cleanup is None else bool(foot_cleanup))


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
    mp4: list[str] = field(default_factory=list)    # rendered video per variation (omni.export.video)
    gif: list[str] = field(default_factory=list)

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


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)


def _public_settings(settings: dict[str, Any]) -> dict[str, Any]:
    """The engine's settings without server details (the checkpoint's path on this machine)."""
    out = {k: v for k, v in settings.items() if k != "checkpoint"}
    if "checkpoint" in settings:
        out["checkpoint_name"] = str(settings["checkpoint"]).rstrip("/").rsplit("/", 1)[-1]
    return out


def export_result(result: Any, request: RunRequest, store: OutputStore, seconds: float,
                  motion_written: Callable[[], None] | None = None,
                  should_stop: Callable[[], bool] | None = None) -> RunRecord:
    """Write GLB + BVH per variation, joints .npy, control JSON and metrics JSON, then MP4 + GIF per
    variation, as one run folder.

    ``motion_written()`` is called in between, once every file but the videos is written: the
    studio gives its compute slot back there (``ui.lifecycle.Run``), so the renders (seconds per
    variation) never hold up another user's generation. ``should_stop()`` is asked before every
    video frame: True abandons the run (``omni.export.video.RenderCancelled``). The videos render
    into the staging folder too, so the folder appears complete, videos included, or not at all
    (``OutputStore.new_run``); OSError (a full disk) propagates after the partial folder is removed.
    """
    joints = np.asarray(result.joints, dtype=np.float32)
    target = None if request.control is None else np.asarray(result.target)
    mask = None if request.control is None else np.asarray(result.target_mask, dtype=bool)
    metrics = _jsonable(list(result.metrics))
    errors = _jsonable(list(result.keyframe_errors))
    settings = _jsonable(_public_settings(dict(result.settings)))
    n = joints.shape[0]
    scene = getattr(result, "scene", None)   # a scene mesh shown with the motion (ui.scene_card, ui.timeline)
    with store.new_run() as (staging, final):
        for i in range(n):
            write_glb(staging / f"motion_{i + 1}.glb", joints[i], target, mask, fps=result.fps, scene=scene)
            write_bvh(staging / f"motion_{i + 1}.bvh", joints[i], fps=result.fps)
        write_npy(staging / "joints.npy", joints)
        control = {"joints": {}} if request.control is None else request.control
        (staging / "control.json").write_text(json.dumps({**control, "text": request.prompt}, indent=1))
        record = RunRecord(run_id=final.name, created=time.time(), request=request,
                           glb=[str(final / f"motion_{i + 1}.glb") for i in range(n)],
                           bvh=[str(final / f"motion_{i + 1}.bvh") for i in range(n)],
                           npy=str(final / "joints.npy"), control_json=str(final / "control.json"),
                           metrics_json=str(final / "metrics.json"), metrics=metrics, keyframe_errors=errors,
                           settings=settings, seconds=seconds,
                           mp4=[str(final / f"motion_{i + 1}.mp4") for i in range(n)],
                           gif=[str(final / f"motion_{i + 1}.gif") for i in range(n)])
        (staging / "metrics.json").write_text(json.dumps(record.summary(), indent=1))
        if motion_written is not None:
            motion_written()
        for i in range(n):
            write_videos(joints[i], target, mask, fps=result.fps, mp4=staging / f"motion_{i + 1}.mp4",
                         gif=staging / f"motion_{i + 1}.gif", title=request.prompt or None,
                         should_stop=should_stop)
    return record


_RUN_ID = re.compile(r"run_\d{8}_\d{6}_[0-9a-f]{8}")   # ui.outputs.OutputStore.new_run's names, nothing else


def run_videos(store: OutputStore, run_id: Any, variation: Any = 1) -> tuple[str, str]:
    """(MP4, GIF) paths of a finished run's variation (1-based); ValueError naming the field.

    ``run_id`` must be a run folder's exact name (the ``run_id`` of ``/generate``'s metrics), so
    no path outside the outputs folder can be named.
    """
    if not isinstance(run_id, str) or not _RUN_ID.fullmatch(run_id.strip()):
        raise ValueError(f"run_id: {str(run_id)[:60]!r} is not a run id (run_YYYYmmdd_HHMMSS_xxxxxxxx)")
    folder = store.root / run_id.strip()
    if not folder.is_dir():
        raise ValueError(f"run_id: no run {run_id.strip()} on this server (runs are kept for a limited time)")
    index = _int(variation, "variation", 1, MAX_VARIATIONS)
    mp4, gif = folder / f"motion_{index}.mp4", folder / f"motion_{index}.gif"
    if not mp4.is_file() or not gif.is_file():
        raise ValueError(f"variation: run {run_id.strip()} has no video for variation {index}")
    return str(mp4), str(gif)
