"""Run lifecycle: compute slots, a worker thread with a cancel token, and "latest wins" streaming.

The one design every run of the studio and the API follows::

    handler (async generator on gradio's loop)          worker thread (one per run)
    ---------------------------------------------       -----------------------------------------
    run = sessions.start(session, Run(...))   ------>    wait for a compute slot (gives up if cancelled)
    async for state in run.updates():      <-- latest --  pipeline.generate(progress=…, should_stop=token)
        yield UI / API values                             write GLB / BVH / NPY / JSON (staging run folder)
    finally: run.cancel()                                 release the slot — only after generate returned
                                                          render MP4 / GIF into it, publish the folder
                                                          publish the final state (done / cancelled / error)

* **Slots** (``ComputeSlots``, ``OMNI_CONCURRENCY`` of them) are taken and given back by the worker
  itself, around the computation. A run therefore holds its slot exactly as long as it computes:
  even when gradio has already dropped a cancelled handler (and freed its own queue slot), the
  next run waits here until the previous computation has really stopped. The videos (seconds of
  drawing and encoding per variation) are rendered after the slot is given back
  (``export_result(motion_written=…)``), so they never hold up another user's generation; the run
  is reported done, and its folder appears, only once they are written.
* **Cancel** is one ``threading.Event`` per run (the token). The pipeline checks it before every
  network pass and every spatial-guidance iteration (``generate(should_stop=…)``), so every preset,
  ``paper``'s 500-iteration steps included, stops within milliseconds of compute; the video render
  checks it before every frame (the run is then cancelled and nothing is kept). The token is set
  by the Cancel button (``SessionRuns.cancel``), a closed tab (``demo.unload`` →
  ``SessionRuns.cancel_session``), gradio cancelling the event (``job.cancel()``, ``cancels=``:
  ``CancelledError`` inside ``updates``), the handler being closed (``GeneratorExit``) and errors.
* **Streaming** is a snapshot, not a queue: the worker overwrites the latest step (and a decoded
  preview at most every ``PREVIEW_EVERY_S``), the handler wakes up and yields the newest state.
  A slow client never slows the sampler or piles up memory; the final state is never skipped.
* **Faults stay inside a run**: the worker catches everything; a user error (``ValueError``) is
  reported as such, anything else as an internal error (logged once, with its traceback, on the
  server only) — the slot is released in both cases and no other run notices.
"""
from __future__ import annotations

import asyncio
import logging
import threading
import time
import uuid
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from omni.export.video import RenderCancelled
from omni.pipeline import GenerationCancelled
from ui.outputs import OutputStore
from ui.runner import RunRecord, RunRequest, export_result

log = logging.getLogger("omni.studio")

PREVIEW_EVERY_S: float = 0.5        # decoded previews are kept at most this often per run
MAX_RUNS_PER_SESSION: int = 2       # runs one session may have queued or running at once

WAITING, RUNNING, EXPORTING, DONE, CANCELLED, FAILED = "waiting", "running", "exporting", "done", "cancelled", "failed"
FINAL_PHASES = (DONE, CANCELLED, FAILED)


class UserError(ValueError):
    """A problem with the request that the user can fix (shown as is, logged as one line)."""


class SessionBusy(UserError):
    """The session already has as many runs as it may."""


class ComputeSlots:
    """At most ``size`` computations at a time; waiting gives up as soon as the run is cancelled."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"OMNI_CONCURRENCY: must be at least 1, got {size}")
        self.size = size
        self._cond = threading.Condition()
        self._busy = 0
        self.peak = 0            # most slots ever held at once (tests, load benchmark)

    @property
    def busy(self) -> int:
        with self._cond:
            return self._busy

    def acquire(self, cancelled: threading.Event, poll_s: float = 0.05) -> bool:
        """Take a slot; False (without one) if ``cancelled`` is set first."""
        with self._cond:
            while self._busy >= self.size:
                if cancelled.is_set():
                    return False
                self._cond.wait(poll_s)
            if cancelled.is_set():
                return False
            self._busy += 1
            self.peak = max(self.peak, self._busy)
            return True

    def release(self) -> None:
        with self._cond:
            if self._busy <= 0:
                raise RuntimeError("ComputeSlots.release without acquire")
            self._busy -= 1
            self._cond.notify()


@dataclass(frozen=True)
class RunState:
    """What a handler sees of a run. ``preview``: joints (N, T, 22, 3) of a recent step, or None."""
    phase: str = WAITING
    step: int = 0
    total: int = 0
    preview: np.ndarray | None = None
    preview_step: int = 0
    record: RunRecord | None = None
    error: str | None = None
    queued_s: float = 0.0         # time spent waiting for a compute slot
    version: int = 0

    @property
    def final(self) -> bool:
        return self.phase in FINAL_PHASES


class Run:
    """One generation in a worker thread; see the module docstring for the lifecycle."""

    def __init__(self, pipeline: Any, request: RunRequest, slots: ComputeSlots, store: OutputStore) -> None:
        self.id = uuid.uuid4().hex[:8]
        self.pipeline, self.request, self.slots, self.store = pipeline, request, slots, store
        self.token = threading.Event()          # set = cancel
        self.stopped = threading.Event()        # set = the computation has ended and its slot is free
        self._done_callbacks: list[Callable[["Run"], None]] = []
        self._lock = threading.Lock()
        self._state = RunState()
        self._waiters: set[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = set()
        self._last_preview = 0.0
        self.created_at = time.monotonic()
        self.computing_at: float | None = None   # when it got its slot (monotonic)
        self.compute_ended_at: float | None = None   # when generate + the motion files ended (just before the slot is freed)
        self.stopped_at: float | None = None     # when the worker had finished (slot free, state final)
        self._thread = threading.Thread(target=self._work, name=f"omni-run-{self.id}", daemon=True)

    # ------------------------------------------------------------------ control
    def start(self) -> "Run":
        self._thread.start()
        return self

    def add_done_callback(self, fn: Callable[["Run"], None]) -> None:
        """``fn(run)`` runs in the worker once the computation has stopped (add before ``start``)."""
        self._done_callbacks.append(fn)

    def cancel(self) -> None:
        """Ask the computation to stop (idempotent, returns at once)."""
        self.token.set()

    @property
    def cancelled(self) -> bool:
        return self.token.is_set()

    @property
    def state(self) -> RunState:
        with self._lock:
            return self._state

    def wait_stopped(self, timeout: float | None = None) -> bool:
        return self.stopped.wait(timeout)

    # ------------------------------------------------------------------ worker side
    def _publish(self, **changes: Any) -> None:
        with self._lock:
            if self._state.final:
                return                                  # the final state is never overwritten
            self._state = replace(self._state, version=self._state.version + 1, **changes)
            waiters = list(self._waiters)
        for loop, event in waiters:
            try:
                loop.call_soon_threadsafe(event.set)
            except RuntimeError:                        # that loop is closed: its handler is gone
                self.token.set()

    def _on_step(self, step: int, total: int, preview: Any) -> bool:
        now = time.monotonic()
        changes: dict[str, Any] = {"step": step, "total": total}
        if preview is not None and (step in (1, total) or now - self._last_preview >= PREVIEW_EVERY_S):
            self._last_preview = now
            changes.update(preview=np.asarray(preview, dtype=np.float32), preview_step=step)
        self._publish(**changes)
        return not self.token.is_set()

    def _work(self) -> None:
        started = time.monotonic()
        try:
            if not self.slots.acquire(self.token):
                self._publish(phase=CANCELLED)
                return
            try:
                self.computing_at = time.monotonic()
                self._publish(phase=RUNNING, queued_s=self.computing_at - started)
                t0 = time.perf_counter()
                result = self.pipeline.generate(self.request.prompt, progress=self._on_step,
                                                should_stop=self.token.is_set, **self.request.generate_kwargs())
                if self.token.is_set():
                    raise _Stop
                self._publish(phase=EXPORTING)
                record = export_result(result, self.request, self.store, time.perf_counter() - t0,
                                       motion_written=self._free_slot, should_stop=self.token.is_set)
            finally:
                self._free_slot()          # at the latest (export_result frees it before the videos)
            self._publish(phase=DONE, record=record)
        except (_Stop, GenerationCancelled, RenderCancelled):
            self._publish(phase=CANCELLED)
        except Exception as err:  # noqa: BLE001 - a run's fault must never reach another run
            if self.token.is_set():
                self._publish(phase=CANCELLED)
            elif isinstance(err, ValueError):
                self._publish(phase=FAILED, error=str(err))
            elif isinstance(err, OSError):
                log.error("run %s: could not write its files: %s", self.id, err)
                self._publish(phase=FAILED, error="could not write the results on the server "
                                                  "(out of disk space?); nothing was saved, try again later")
            else:
                log.exception("run %s: internal error", self.id)
                self._publish(phase=FAILED, error=f"internal error ({type(err).__name__}, run {self.id}); "
                                                  "the server keeps serving, try again")
        finally:
            self.stopped_at = time.monotonic()
            computing = 0.0 if self.computing_at is None else (self.compute_ended_at or self.stopped_at) - self.computing_at
            log.info("run %s · %s · preset %s · %.2f s computing · %.2f s waiting for a slot", self.id,
                     self._state.phase, self.request.preset, computing,
                     (self.computing_at or self.stopped_at) - started)
            self.stopped.set()
            for fn in self._done_callbacks:
                try:
                    fn(self)
                except Exception:  # noqa: BLE001
                    log.exception("run %s: done callback failed", self.id)

    def _free_slot(self) -> None:
        """Hand the compute slot on, once (worker thread only)."""
        if self.compute_ended_at is None:
            self.compute_ended_at = time.monotonic()   # taken before the slot is handed on
            self.slots.release()

    # ------------------------------------------------------------------ handler side
    async def updates(self, min_interval_s: float = 0.0) -> AsyncIterator[RunState]:
        """Yield the newest state whenever it changes, ending with the final one.

        Cancelling the awaiting task (gradio's cancel) or closing the iterator cancels the run.
        ``min_interval_s`` rate-limits intermediate states (the final state is never delayed).
        """
        loop = asyncio.get_running_loop()
        wake = asyncio.Event()
        key = (loop, wake)
        with self._lock:
            self._waiters.add(key)
        seen = -1
        try:
            while True:
                wake.clear()
                state = self.state
                if state.version != seen:
                    seen = state.version
                    if self.token.is_set() and not state.final:
                        await wake.wait()               # cancelled: only the final state is worth showing
                        continue
                    yield state
                    if state.final:
                        return
                    if min_interval_s > 0:
                        await asyncio.sleep(min_interval_s)
                    continue
                await wake.wait()
        finally:
            with self._lock:
                self._waiters.discard(key)
            if not self.state.final:
                self.cancel()


class _Stop(Exception):
    """Internal: cancelled after the sampler finished (the result is dropped)."""


class SessionRuns:
    """The runs in flight, by session: cancel them by session, and cap how many one session holds."""

    def __init__(self, per_session: int = MAX_RUNS_PER_SESSION) -> None:
        self.per_session = per_session
        self._lock = threading.Lock()
        self._runs: dict[str, list[Run]] = {}

    def start(self, session: str, run: Run, limit: int | None = None) -> Run:
        """Register and start ``run``; SessionBusy when the session already has ``limit`` live runs."""
        limit = self.per_session if limit is None else limit
        with self._lock:
            live = [r for r in self._runs.get(session, []) if not r.cancelled and not r.stopped.is_set()]
            if len(live) >= limit:
                raise SessionBusy("a run is already in progress in this session: wait for it or press Cancel"
                                  if limit == 1 else
                                  f"this session already has {limit} runs queued or running; wait for one to finish")
            self._runs.setdefault(session, []).append(run)
        run.add_done_callback(lambda r: self._forget(session, r))
        return run.start()

    def _forget(self, session: str, run: Run) -> None:
        with self._lock:
            runs = self._runs.get(session, [])
            if run in runs:
                runs.remove(run)
            if not runs:
                self._runs.pop(session, None)

    def cancel_session(self, session: str) -> int:
        """Cancel every run of ``session``; returns how many were live."""
        with self._lock:
            runs = [r for r in self._runs.get(session, []) if not r.cancelled]
        for r in runs:
            r.cancel()
        return len(runs)

    cancel = cancel_session

    def active(self, session: str | None = None) -> list[Run]:
        with self._lock:
            if session is not None:
                return list(self._runs.get(session, []))
            return [r for runs in self._runs.values() for r in runs]


class LockedTextEncoder:
    """A shared text encoder behind a lock: its LRU cache is not safe for concurrent runs.

    Attributes (``dim``, ``name``, ...) pass through; the encode methods are serialised.
    """

    def __init__(self, inner: Any) -> None:
        self._inner = inner
        self._lock = threading.Lock()

    def encode(self, *args: Any, **kwargs: Any) -> Any:
        with self._lock:
            return self._inner.encode(*args, **kwargs)

    def encode_condition(self, *args: Any, **kwargs: Any) -> Any:
        with self._lock:
            return self._inner.encode_condition(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class Engine:
    """What the studio's handlers share: the pipeline, the compute slots, the runs by session, the outputs.

    ``steps``: a server-wide default for the denoising steps (tests, slow machines).
    """

    PRUNE_EVERY_S = 60.0

    def __init__(self, pipeline: Any, concurrency: int = 1, store: OutputStore | None = None,
                 per_session: int = MAX_RUNS_PER_SESSION, steps: int | None = None) -> None:
        if not isinstance(getattr(pipeline, "text_encoder", None), (LockedTextEncoder, type(None))):
            pipeline.text_encoder = LockedTextEncoder(pipeline.text_encoder)
        self.pipeline = pipeline
        self.slots = ComputeSlots(concurrency)
        self.sessions = SessionRuns(per_session)
        self.store = store or OutputStore()
        self.steps = steps
        self._foot_cleanup: bool | None = None
        self._last_prune = 0.0
        self.prune()

    @property
    def supports_foot_cleanup(self) -> bool:
        """Whether the engine offers the foot-contact cleanup (asked once, through its own checks)."""
        if self._foot_cleanup is None:
            try:
                self.pipeline.check_inputs("", None, 24, 0, 1, "fast", 1, None, {"foot_cleanup": True})
                self._foot_cleanup = True
            except (ValueError, TypeError, AttributeError):
                self._foot_cleanup = False
        return self._foot_cleanup

    def prune(self, force: bool = True) -> None:
        now = time.monotonic()
        if force or now - self._last_prune >= self.PRUNE_EVERY_S:
            self._last_prune = now
            try:
                self.store.prune()
            except OSError as err:
                log.error("outputs: prune failed: %s", err)

    def start(self, session: str, request: RunRequest, limit: int | None = None) -> Run:
        """Start ``request`` for ``session`` (SessionBusy when it already has ``limit`` live runs)."""
        run = Run(self.pipeline, request, self.slots, self.store)
        run.add_done_callback(lambda _: self.prune(force=False))
        return self.sessions.start(session, run, limit)
