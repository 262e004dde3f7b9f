"""A bounded run of benchmarks/load.py against the in-process test studio: concurrent users, one
cancelling, one disconnecting — nothing lost, every run stopped, every GLB valid."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from conftest import ROOT
from test_app import studio

sys.path.insert(0, str(ROOT / "benchmarks"))
import load  # noqa: E402


def test_concurrent_users_lose_nothing(tmp_path: Path) -> None:
    demo, url = studio()
    engine = demo.engine
    # 6 users, one job each: user 3 cancels and user 5 disconnects during a paper run (the test
    # studio's 6 steps are all late steps of 500 guidance iterations: seconds on the tiny model).
    plan = load.make_plan(6, 1, paper=False, interrupt_preset="paper")
    assert [j.behaviour for j in plan] == ["complete"] * 3 + ["cancel", "complete", "disconnect"]
    wall = load.run_load(url, plan, tmp_path, time_limit=240, job_timeout=180)
    report = load.summarize(plan, wall, load.validate_glbs([j.glb for j in plan if j.glb]))
    assert report["lost"] == 0 and report["failed"] == 0, report
    assert (report["completed"], report["cancelled"], report["disconnected"]) == (4, 1, 1), report
    assert report["glb"]["ok"] and report["glb"]["files"] == 4, report["glb"]
    assert report["latency_p95_s"] is not None and report["queue_wait_p50_s"] is not None
    end = time.monotonic() + 10
    while (engine.slots.busy or engine.sessions.active()) and time.monotonic() < end:
        time.sleep(0.05)
    assert engine.slots.busy == 0 and not engine.sessions.active()     # the server stopped every run
    assert engine.slots.peak <= engine.slots.size
