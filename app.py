"""OmniControl Studio: ``python app.py`` serves the Gradio studio on the shipped default model.

Environment: ``OMNI_CHECKPOINT`` (a checkpoint folder; default ``omni/weights/default``),
``PORT`` / ``GRADIO_SERVER_PORT`` (default 7860), ``GRADIO_SERVER_NAME`` (default 127.0.0.1;
Spaces set 0.0.0.0), ``OMNI_CONCURRENCY`` (simultaneous generations, default 1),
``OMNI_QUEUE_SIZE`` (waiting runs, default 32), ``OMNI_OUTPUTS`` (where runs are written;
bounded by ``OMNI_OUTPUTS_MAX_AGE_H`` / ``OMNI_OUTPUTS_MAX_MB``, see ``ui/outputs.py``).
Nothing waits on the network: analytics and hub look-ups are off, no share link. User errors
are logged as one line each on the ``omni.studio`` logger; the page never shows server paths.
"""
from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

# Before gradio / transformers are imported: no telemetry, no hub requests.
os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

from typing import Any  # noqa: E402

import gradio as gr  # noqa: E402

from omni.pipeline import OmniControlPipeline  # noqa: E402
from ui.studio import build_studio, launch_options  # noqa: E402

# The largest upload any card takes (a motion file, ui/motion_import.py); each upload also checks
# its own, smaller limit (a control JSON: ui.control_model.MAX_CONTROL_BYTES). Larger is refused.
MAX_UPLOAD = "16mb"


def load_pipeline(path: str | None = None) -> OmniControlPipeline:
    """The shared pipeline: ``path``, else ``$OMNI_CHECKPOINT``, else the shipped default model."""
    path = path or os.environ.get("OMNI_CHECKPOINT") or None
    return OmniControlPipeline.from_pretrained(path)


def model_note(pipeline: Any) -> str:
    """The header's model line: the model's name and size, never where it lives on the server."""
    meta = getattr(pipeline, "meta", {}) or {}
    if meta.get("random_init"):
        return "Model: randomly initialised (test mode): motions are noise-shaped, controls still apply."
    name = Path(str(meta.get("checkpoint", "default"))).name or "default"
    facts = []
    try:
        facts.append(f"{sum(p.numel() for p in pipeline.model.parameters()) / 1e6:.2f} M parameters")
    except AttributeError:
        pass
    if meta.get("trained_steps"):
        facts.append(f"{int(meta['trained_steps']):,} training steps")
    detail = f" ({', '.join(facts)})" if facts else ""
    return (f"Model: {name}{detail}. Trained on the Bandai Namco Research Motion Dataset (CC BY-NC 4.0, "
            "non-commercial use) and CMU mocap.")


def create_app(pipeline: Any, **kwargs: Any) -> gr.Blocks:
    """The studio bound to ``pipeline`` (kwargs go to ``ui.studio.build_studio``, e.g. ``steps``)."""
    from ui.motion_import import MotionImportCard   # the shipped cards (fresh instances per studio)
    from ui.scene_card import SceneCard
    from ui.timeline import TimelineCard

    kwargs.setdefault("cards", [MotionImportCard(), SceneCard(), TimelineCard()])
    return build_studio(pipeline, model_note=model_note(pipeline), **kwargs)


def launch(demo: gr.Blocks, port: int | None = None, **kwargs: Any) -> Any:
    """Launch with the studio's theme/CSS, upload limit and no share link."""
    port = port or int(os.environ.get("PORT") or os.environ.get("GRADIO_SERVER_PORT") or 7860)
    return demo.launch(server_port=port, share=False, max_file_size=MAX_UPLOAD, show_error=True,
                       **launch_options(), **kwargs)


def main() -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        pipeline = load_pipeline()
    except (ValueError, OSError) as e:
        print(f"OmniControl Studio cannot start: {e}\n"
              "Set OMNI_CHECKPOINT to a checkpoint folder (config.json + model.safetensors + stats).",
              file=sys.stderr)
        return 2
    launch(create_app(pipeline))
    return 0


if __name__ == "__main__":
    sys.exit(main())
