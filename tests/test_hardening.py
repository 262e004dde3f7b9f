"""Hostile input and faults (issue 11): parsers that only raise ValueError, bounded outputs that are
written atomically, a full disk that fails one run cleanly, no way out of the outputs folder."""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT


@pytest.mark.parametrize("text", ["x" * 10_240, "not json at all " * 700, "abc\x00def", "a\nb" * 3000,
                                  "/etc", "/nonexistent/control.json", "\udcff" * 10])
def test_control_from_json_refuses_non_json_text_with_value_error(text: str) -> None:
    from omni.control import ControlSpec

    with pytest.raises(ValueError, match="neither JSON nor an existing file"):
        ControlSpec.from_json(text)


@pytest.mark.parametrize("seconds", [1e308, -1e308, 1e20])
def test_control_keyframe_time_that_is_no_frame(seconds: float) -> None:
    """Found by the fuzzer: a time of 1e308 s made an OverflowError instead of "beyond the motion"."""
    from omni.control import ControlSpec

    with pytest.raises(ValueError, match=r"joints\.pelvis\[0\]\.time: .* beyond the motion"):
        ControlSpec.from_json({"joints": {"pelvis": [{"time": seconds, "y": 1.0}]}})


def test_control_from_json_on_a_non_utf8_file(tmp_path: Path) -> None:
    from omni.control import ControlSpec

    bad = tmp_path / "c.json"
    bad.write_bytes(b"\xff\xfe\x00{")
    with pytest.raises(ValueError, match="control"):
        ControlSpec.from_json(str(bad))


# ---------------------------------------------------------------------- outputs folder
def _age(path: Path, seconds: float) -> None:
    t = time.time() - seconds
    os.utime(path, (t, t))


def test_outputs_are_bounded_by_age_and_size(tmp_path: Path) -> None:
    from ui.outputs import OutputStore

    store = OutputStore(tmp_path, max_age_s=3600, max_bytes=25_000)
    made = []
    for i in range(4):
        with store.new_run() as (staging, final):
            (staging / "motion_1.glb").write_bytes(b"x" * 10_000)
        made.append(final)
        _age(final, 100 * (4 - i))                 # oldest first
    old = made[0]
    _age(old, 7200)                                # past the age limit
    stale = tmp_path / ".staging-run_killed"       # a kill mid-export left this
    stale.mkdir()
    _age(stale, 3600)
    export = store.new_folder("exports")
    (export / "control.json").write_text("{}")
    report = store.prune()
    assert not old.exists() and not stale.exists()
    assert not made[1].exists() and made[2].exists() and made[3].exists()   # size: the oldest go first
    assert report.bytes_kept <= 25_000 and export.exists()
    with pytest.raises(ValueError, match="kind"):
        store.new_folder("../../etc")


def test_a_failed_export_leaves_nothing_half_written(tmp_path: Path) -> None:
    from ui.outputs import OutputStore

    store = OutputStore(tmp_path)
    with pytest.raises(OSError):
        with store.new_run() as (staging, final):
            (staging / "motion_1.glb").write_bytes(b"partial")
            raise OSError(28, "No space left on device")
    assert list(tmp_path.iterdir()) == []


def test_full_disk_fails_one_run_clearly_and_the_next_one_works(tmp_path: Path) -> None:
    """A real write failure (the process' file-size limit makes writes fail as a full disk does):
    a clear error, no partial run, the slot back, and the next run succeeds."""
    import resource
    import signal

    from test_app import tiny_pipeline
    from ui.lifecycle import ComputeSlots, Run
    from ui.outputs import OutputStore
    from ui.runner import make_request

    pipe, store, slots = tiny_pipeline(), OutputStore(tmp_path / "outputs"), ComputeSlots(1)
    req = make_request("a person walks", '{"joints": {"pelvis": [[5, 0, 0.9, 0.5]]}}', 1.2, 0, "fast",
                       knobs={"steps": 3})
    pipe.generate(req.prompt, **req.generate_kwargs())          # warm: nothing else gets written below
    limits, handler = resource.getrlimit(resource.RLIMIT_FSIZE), signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, limits[1]))
        full = Run(pipe, req, slots, store).start()
        assert full.wait_stopped(120)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, limits)
        signal.signal(signal.SIGXFSZ, handler)
    assert full.state.phase == "failed" and "could not write the results" in full.state.error
    assert slots.busy == 0 and list(store.root.iterdir()) == []               # nothing half-written
    after = Run(pipe, req, slots, store).start()
    assert after.wait_stopped(120) and after.state.phase == "done"
    assert [p.name.startswith("run_") for p in store.root.iterdir()] == [True]


# ---------------------------------------------------------------------- the server
def test_file_routes_serve_nothing_outside_the_outputs(tmp_path: Path) -> None:
    """Path traversal through gradio's file routes: secrets, the weights and the code stay private."""
    import urllib.error
    import urllib.parse
    import urllib.request

    from test_app import studio

    _, url = studio()
    targets = ["/etc/passwd", str(ROOT / "app.py"), str(ROOT / "omni" / "weights" / "default" / "model.safetensors"),
               "../../../../etc/passwd", "..%2F..%2F..%2Fetc%2Fpasswd", "%2e%2e/%2e%2e/etc/passwd",
               "/tmp/../etc/passwd", str(Path(os.environ.get("TMPDIR", "/tmp")) / ".." / "etc" / "passwd")]
    for target in targets:
        for route in ("gradio_api/file=", "file=", "gradio_api/file/"):
            for quoted in (target, urllib.parse.quote(target)):
                try:
                    with urllib.request.urlopen(f"{url.rstrip('/')}/{route}{quoted}", timeout=10) as r:
                        body = r.read(4096)
                        status = r.status
                except urllib.error.HTTPError as e:
                    body, status = b"", e.code
                assert not (status == 200 and (b"root:" in body or b"import" in body or len(body) > 3000
                                               and b"<html" not in body[:500].lower())), (route, quoted, status)


def test_user_errors_are_one_log_line_without_traceback(caplog) -> None:
    from gradio_client import Client

    from test_app import studio

    _, url = studio()
    client = Client(url, verbose=False)
    caplog.set_level("WARNING", logger="omni.studio")
    with pytest.raises(ValueError, match="joints.nose"):
        client.predict("walk", '{"joints": {"nose": [[0, 0, 1, 0]]}}', 6.0, 0, "fast", api_name="/generate")
    lines = [r for r in caplog.records if r.name == "omni.studio" and "joints.nose" in r.getMessage()]
    assert len(lines) == 1 and lines[0].exc_info is None and "\n" not in lines[0].getMessage()


def test_control_parsers_survive_fuzzing() -> None:
    """A bounded run of benchmarks/fuzz_control.py (10,000 cases there): only ValueErrors that
    name a field, no crash, no hang, bounded memory, for every parser of user control data."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import fuzz_control

    report = fuzz_control.fuzz(400, seed=7)
    assert len(report["parsers"]) == 7
    for name, row in report["parsers"].items():
        assert row["crashes"] == row["hangs"] == row["over_memory"] == row["unnamed_errors"] == 0, (name, row)
        assert row["value_errors"] > 0, name            # the mutations do reach the checks
