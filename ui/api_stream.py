"""A run's progress as a gradio_client API stream, one shape for every generating endpoint.

While the run waits, runs or exports: ``(None, ..., status JSON)`` with ``{"status", "step",
"total"}``; when done: ``(GLB, [BVH,] summary JSON)``; a cancelled or failed run raises a user
error (one log line, no traceback) naming the endpoint.
"""
from __future__ import annotations

import json
from collections.abc import AsyncIterator
from typing import Any

from ui.errors import user_error

WORKING = ("waiting", "running", "exporting")


async def api_updates(run: Any, where: str, session: str, with_bvh: bool = True) -> AsyncIterator[tuple]:
    """Stream ``run`` (a :class:`ui.lifecycle.Run`) for the endpoint ``where`` (e.g. ``"api /generate_long"``)."""
    async for state in run.updates():
        if state.phase in WORKING:
            status = json.dumps({"status": state.phase, "step": state.step, "total": state.total})
            yield (None, None, status) if with_bvh else (None, status)
        elif state.phase == "done" and state.record is not None:
            rec = state.record
            summary = json.dumps({"status": "done", **rec.summary()})
            yield (rec.glb[0], rec.bvh[0], summary) if with_bvh else (rec.glb[0], summary)
        elif state.phase == "cancelled":
            raise user_error(where, session, "generation cancelled")
        else:
            raise user_error(where, session, f"Cannot generate: {state.error}")
