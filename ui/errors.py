"""User errors: one log line each, a clear message to the user, never a traceback or a server path.

A user error is a request the user can fix (bad keyframes, a too-long prompt, a busy session).
It is logged as a single ``WARNING`` line on the ``omni.studio`` logger (session prefix, where,
message) and shown as is; raising ``gr.Error(..., print_exception=False)`` keeps gradio from
printing a traceback. Server faults are logged with their traceback by ``ui.lifecycle`` and
shown as "internal error".
"""
from __future__ import annotations

import logging

import gradio as gr

log = logging.getLogger("omni.studio")
MAX_LOGGED_CHARS = 300


def one_line(message: object) -> str:
    text = " ".join(str(message).split())
    return text if len(text) <= MAX_LOGGED_CHARS else text[:MAX_LOGGED_CHARS - 1] + "…"


def note_user_error(where: str, session: str, message: object) -> str:
    """Log one line for a user error; returns the message to show."""
    log.warning("user error · %s · session %s · %s", where, (session or "-")[:8], one_line(message))
    return str(message)


def user_error(where: str, session: str, message: object) -> gr.Error:
    """A ``gr.Error`` to raise for a user error (logged once, no traceback)."""
    return gr.Error(note_user_error(where, session, message), print_exception=False)
