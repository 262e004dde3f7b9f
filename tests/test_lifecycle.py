"""Run lifecycle (ui.lifecycle): slots held until the computation stops, cancel within 1 s for
every preset, faults that stay inside their run, per-session limits, a thread-safe text cache."""
from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

from test_app import tiny_pipeline
from ui.lifecycle import (CANCELLED, DONE, EXPORTING, FAILED, RUNNING, WAITING, ComputeSlots, Engine,
                          LockedTextEncoder, Run, SessionBusy, SessionRuns)
from ui.outputs import OutputStore
from ui.runner import RunRequest, make_request, run_videos

CONTROL = '{"joints": {"pelvis": [[3, 0.2, 0.9, 0.3], [20, 0.0, 0.9, 1.0]]}}'


def long_request(preset: str) -> RunRequest:
    """A run of the tiny model that lasts seconds: 1000 steps, or paper's 500-iteration late steps."""
    knobs = {"steps": 12} if preset == "paper" else {"steps": 1000}
    return make_request("a person walks", CONTROL, 1.2, 0, preset, knobs=knobs)


def wait_for(predicate, timeout: float = 30.0, what: str = "") -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


@pytest.mark.parametrize("preset", ["fast", "default", "paper"])
def test_cancel_stops_computation_within_a_second(preset: str, tmp_path: Path) -> None:
    slots = ComputeSlots(1)
    run = Run(tiny_pipeline(), long_request(preset), slots, OutputStore(tmp_path)).start()
    # paper: step 3 of 12 is one of the ten late steps (t < 10), 500 guidance iterations each
    wait_for(lambda: run.state.step >= 3, what="step 3")
    t0 = time.monotonic()
    run.cancel()
    assert run.wait_stopped(timeout=5.0)
    latency = run.compute_ended_at - t0
    assert latency < 1.0, f"{preset}: computation ran {latency:.2f} s after cancel"
    assert run.state.phase == CANCELLED and slots.busy == 0
    assert not any(tmp_path.iterdir())                 # a cancelled run writes nothing


def test_slot_is_held_until_the_computation_really_stopped(tmp_path: Path) -> None:
    """A cancelled run keeps its slot until it stopped; the next one computes only after that."""
    slots, store, pipe = ComputeSlots(1), OutputStore(tmp_path), tiny_pipeline()
    a = Run(pipe, long_request("paper"), slots, store).start()
    wait_for(lambda: a.state.step >= 3, what="run A at a late step")
    b = Run(pipe, make_request("a person waves", None, 1.2, 1, "fast", knobs={"steps": 3}), slots, store).start()
    time.sleep(0.2)
    assert b.state.phase == WAITING and slots.busy == 1       # B waits while A computes
    a.cancel()
    assert b.wait_stopped(timeout=30.0) and a.stopped.is_set()
    assert b.state.phase == DONE and a.state.phase == CANCELLED
    assert b.computing_at > a.compute_ended_at                # never overlapping
    assert slots.peak == 1 and slots.busy == 0
    assert b.state.queued_s > 0.15


def test_cancel_while_waiting_for_a_slot(tmp_path: Path) -> None:
    slots, store, pipe = ComputeSlots(1), OutputStore(tmp_path), tiny_pipeline()
    a = Run(pipe, long_request("fast"), slots, store).start()
    wait_for(lambda: a.state.phase == RUNNING, what="A running")
    b = Run(pipe, long_request("fast"), slots, store).start()
    b.cancel()
    assert b.wait_stopped(timeout=1.0) and b.state.phase == CANCELLED and b.computing_at is None
    a.cancel()
    assert a.wait_stopped(timeout=2.0) and slots.busy == 0


def video_request() -> RunRequest:
    """A quick generation with a long video: 6 s (120 frames, a couple of seconds to draw and encode)."""
    return make_request("a person walks", CONTROL, 6.0, 0, "fast", knobs={"steps": 2})


def test_the_slot_is_free_while_the_videos_render(tmp_path: Path) -> None:
    """A run gives its compute slot back once its motion files are written: the next run computes
    while the first one's MP4 / GIF are still being written, and the first run's folder appears
    (and the run reports done) only with its videos."""
    slots, store, pipe = ComputeSlots(1), OutputStore(tmp_path), tiny_pipeline()
    a = Run(pipe, video_request(), slots, store).start()
    wait_for(lambda: a.computing_at is not None, what="A's slot")
    b = Run(pipe, make_request("a person waves", None, 1.2, 1, "fast", knobs={"steps": 2}), slots, store).start()
    wait_for(lambda: b.computing_at is not None, timeout=60.0, what="B's slot")
    # B has the one slot while A is still exporting: A's motion files are staged, its last video is not.
    assert a.compute_ended_at is not None and not a.stopped.is_set() and a.state.phase == EXPORTING
    (staging,) = tmp_path.iterdir()
    assert staging.name.startswith(".staging-")                    # not published without its videos
    assert (staging / "motion_1.glb").is_file() and (staging / "motion_1.bvh").is_file()
    assert not (staging / "motion_1.gif").exists()
    assert a.wait_stopped(timeout=60.0) and b.wait_stopped(timeout=60.0)
    assert a.state.phase == DONE and b.state.phase == DONE
    assert a.compute_ended_at <= b.computing_at < a.stopped_at      # B computed while A rendered
    assert slots.peak == 1 and slots.busy == 0
    rec = a.state.record
    mp4, gif = run_videos(store, rec.run_id, 1)
    assert [mp4, gif] == rec.mp4 + rec.gif and imageio_ffmpeg.count_frames_and_secs(mp4)[0] == 120
    assert not list(tmp_path.glob(".staging-*")) and not list(Path(rec.npy).parent.glob("*.tmp"))


def test_cancel_while_the_videos_render(tmp_path: Path) -> None:
    """Cancelling while the videos render (the slot is already free) stops within a second and
    keeps nothing of the run."""
    slots, store = ComputeSlots(1), OutputStore(tmp_path)
    run = Run(tiny_pipeline(), video_request(), slots, store).start()
    wait_for(lambda: run.compute_ended_at is not None, timeout=60.0, what="the videos to start")
    time.sleep(0.2)                                                 # in the middle of drawing frames
    t0 = time.monotonic()
    run.cancel()
    assert run.wait_stopped(timeout=5.0)
    assert run.stopped_at - t0 < 1.0, f"the render ran {run.stopped_at - t0:.2f} s after cancel"
    assert run.state.phase == CANCELLED and slots.busy == 0
    assert not any(tmp_path.iterdir())                              # a cancelled run writes nothing


def test_a_failing_run_does_not_affect_another(tmp_path: Path) -> None:
    """A run whose outputs cannot be written, and one the engine refuses, fail alone; the slot comes back."""
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("a file where the outputs folder should be")
    slots, pipe = ComputeSlots(2), tiny_pipeline()
    good_store = OutputStore(tmp_path / "good")
    req = make_request("a person walks", CONTROL, 1.2, 0, "fast", knobs={"steps": 4})
    broken = Run(pipe, req, slots, OutputStore(blocked / "outputs")).start()
    refused = Run(pipe, RunRequest("walk", None, 24, 0, overrides={"guidance_lr": -1.0}), slots, good_store).start()
    good = Run(pipe, req, slots, good_store).start()
    for r in (broken, refused, good):
        assert r.wait_stopped(timeout=60.0)
    assert broken.state.phase == FAILED and "could not write the results" in broken.state.error
    assert refused.state.phase == FAILED and "lr" in refused.state.error
    assert "/" not in broken.state.error                       # no server path in what users see
    assert good.state.phase == DONE and Path(good.state.record.glb[0]).is_file()
    assert slots.busy == 0


def test_updates_stream_latest_state_and_cancel_on_close(tmp_path: Path) -> None:
    """The handler side: newest state only; closing the stream (gradio's aclose) or cancelling the
    awaiting task (gradio's cancel, job.cancel()) cancels the run."""
    pipe, store = tiny_pipeline(), OutputStore(tmp_path)

    async def consume_until(run: Run, step: int, how: str) -> list[int]:
        seen: list[int] = []

        async def loop() -> None:
            async for state in run.updates():
                seen.append(state.step)
                if state.step >= step and how == "close":
                    break                           # leaves the async-for: the generator is closed

        task = asyncio.create_task(loop())
        if how == "task-cancel":
            while not seen or seen[-1] < step:
                await asyncio.sleep(0.01)
            task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            pass
        return seen

    for how in ("close", "task-cancel"):
        run = Run(pipe, long_request("fast"), ComputeSlots(1), store).start()
        seen = asyncio.run(consume_until(run, 5, how))
        assert run.wait_stopped(timeout=1.0), how
        assert run.state.phase == CANCELLED and seen == sorted(seen), how

    async def finish(run: Run) -> list:
        return [s async for s in run.updates()]

    run = Run(pipe, make_request("walk", CONTROL, 1.2, 0, "fast", knobs={"steps": 5}), ComputeSlots(1), store).start()
    states = asyncio.run(finish(run))
    assert states[-1].phase == DONE and states[-1].record is not None
    assert [s.version for s in states] == sorted({s.version for s in states})


def test_session_limits_and_isolation(tmp_path: Path) -> None:
    engine = Engine(tiny_pipeline(), concurrency=1, store=OutputStore(tmp_path), per_session=2)
    a1 = engine.start("tab-a", long_request("fast"), limit=1)
    with pytest.raises(SessionBusy, match="already in progress"):
        engine.start("tab-a", long_request("fast"), limit=1)
    b1 = engine.start("client-b", long_request("fast"))
    b2 = engine.start("client-b", long_request("fast"))
    with pytest.raises(SessionBusy, match="2 runs queued or running"):
        engine.start("client-b", long_request("fast"))
    assert engine.sessions.cancel_session("tab-a") == 1            # a closed tab cancels only its runs
    assert a1.wait_stopped(timeout=2.0) and not b1.cancelled and not b2.cancelled
    a2 = engine.start("tab-a", long_request("fast"), limit=1)       # a cancelled run no longer blocks
    for r in (a2, b1, b2):
        r.cancel()
        assert r.wait_stopped(timeout=5.0)
    wait_for(lambda: not engine.sessions.active(), timeout=2.0, what="sessions emptied")
    assert engine.slots.peak == 1


def test_locked_text_encoder_under_concurrency() -> None:
    inner = tiny_pipeline().text_encoder
    inner = getattr(inner, "_inner", inner)
    enc = LockedTextEncoder(inner)
    texts = [f"a person walks {i} steps" for i in range(40)]
    expected = {t: inner.encode([t]).numpy() for t in texts[:5]}
    errors: list[BaseException] = []

    def worker(k: int) -> None:
        try:
            for t in texts[k::4] + texts[:5]:
                v = enc.encode([t])
                if t in expected:
                    assert np.allclose(v.numpy(), expected[t], atol=1e-6)
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and enc.dim == inner.dim


def test_compute_slots_refuse_bad_sizes_and_unbalanced_release() -> None:
    with pytest.raises(ValueError, match="OMNI_CONCURRENCY"):
        ComputeSlots(0)
    with pytest.raises(RuntimeError):
        ComputeSlots(1).release()
    assert SessionRuns().active() == []
