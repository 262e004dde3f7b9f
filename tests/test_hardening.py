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


# ---------------------------------------------------------------------- uploaded files
def _bvh(joints: list[tuple[str, int, int]], frames: list[str], claim: int | str, frame_time: str = "0.05") -> str:
    """A BVH text: ``joints`` as (name, depth, channel count 0 / 1 / 3), the last one closed by
    an End Site; ``frames`` the motion lines, ``claim`` the Frames: header."""
    chans = {0: "CHANNELS 0", 1: "CHANNELS 1 Xposition", 3: "CHANNELS 3 Zrotation Xrotation Yrotation"}
    out, depth = ["HIERARCHY"], 0
    for i, (name, d, c) in enumerate(joints):
        while depth > d:
            out.append("}")
            depth -= 1
        out += [f"{'ROOT' if i == 0 else 'JOINT'} {name}", "{", "OFFSET 0 1 0", chans[c]]
        depth = d + 1
    out += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * depth
    return "\n".join(out + ["MOTION", f"Frames: {claim}", f"Frame Time: {frame_time}", *frames]) + "\n"


def _refused_within(call, message: str, mb: float) -> None:
    """``call`` raises ValueError matching ``message`` having allocated less than ``mb`` MB."""
    import tracemalloc

    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=message):
            call()
        peak = tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()
    assert peak < mb, f"{peak:.0f} MB"


def _gzip_bomb(path: Path, megabytes: int) -> Path:
    import gzip

    member = gzip.compress(b" " * 2**20, compresslevel=9)
    path.write_bytes(gzip.compress(_bvh([("root", 0, 3)], [], 1).split("MOTION")[0].encode()) + member * megabytes)
    return path


@pytest.mark.parametrize("case", ["claims_2e9_frames", "no_channels_claims_2e9_frames", "1100_nested_joints",
                                  "gzip_bomb", "frames_x_joints"])
def test_hostile_bvh_is_refused_without_allocating_what_it_claims(tmp_path: Path, case: str) -> None:
    """Found by benchmarks/fuzz_uploads.py: a zero-channel skeleton claiming 2e9 frames made forward
    kinematics ask for 3.5 TiB; a 300 kB gzip inflated to 300 MB; 20,000 nested joints took seconds."""
    from omni.io import load_motion, read_bvh

    path = tmp_path / "take.bvh"
    if case == "claims_2e9_frames":
        path.write_text(_bvh([("root", 0, 3)], ["0 0 0"], 2_000_000_000))
        message = r"take.bvh: only 1 frame lines but 'Frames: 2000000000'"
    elif case == "no_channels_claims_2e9_frames":
        path.write_text(_bvh([(f"j{i}", i, 0) for i in range(22)], [], 2_000_000_000))
        message = r"take.bvh: the HIERARCHY declares no CHANNELS"
    elif case == "1100_nested_joints":
        path.write_text(_bvh([(f"j{i}", i, 3) for i in range(1100)], ["0 " * 3300], 1))
        message = r"take.bvh:\d+: more than 1024 joints"
    elif case == "gzip_bomb":
        path = _gzip_bomb(tmp_path / "take.bvh.gz", 40)
        message = r"take.bvh.gz: more than 32 MB of BVH text once decompressed"
    else:   # 200 joints x 41,000 frames: numbers for only one channel, 8.2 M forward-kinematics samples
        path.write_text(_bvh([("root", 0, 1)] + [(f"j{i}", 1, 0) for i in range(198)], ["0"] * 41_000, 41_000))
        message = r"take.bvh: 41,000 frames x 200 joints is more than 8,000,000"
    for parse in (read_bvh, load_motion):
        _refused_within(lambda: parse(path), message, mb=40)


def test_absurd_frame_time_is_refused_before_resampling(tmp_path: Path) -> None:
    """Found by the fuzzer: 'Frame Time: 1e6' resampled 60 frames to 20 fps = 1.2 billion frames."""
    import re

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from fuzz_uploads import synthetic_walk
    from omni.io import load_motion, write_bvh

    path = write_bvh(tmp_path / "walk.bvh", synthetic_walk())
    assert load_motion(path).num_frames == 60                                  # the seed itself imports
    path.write_text(re.sub(r"Frame Time:[^\n]*", "Frame Time: 1000000", path.read_text()))
    _refused_within(lambda: load_motion(path), r"walk.bvh: 60 frames at 1e-06 fps resampled to 20 fps are "
                                               r"1,180,000,001 frames, more than 72,000", mb=10)
    _refused_within(lambda: load_motion(path, fps=1e9, up_axis=3), "up_axis: 3 is not one of", mb=10)
    import numpy as np

    joints = synthetic_walk()
    joints[10, 5, 0] = 1e300                 # finite, but inf once the result is float32
    np.save(tmp_path / "far.npy", joints)
    _refused_within(lambda: load_motion(tmp_path / "far.npy", up_axis="y", scale=1.0),
                    r"far.npy: joint positions overflow or leave ±100000 m at frame 10", mb=20)


def test_hostile_npy_is_refused_without_allocating_or_unpickling(tmp_path: Path) -> None:
    import numpy as np

    from omni.io import load_motion

    path = tmp_path / "m.npy"
    np.save(path, np.zeros((4, 22, 3), np.float32))
    raw = path.read_bytes().replace(b"(4, 22, 3)", b"(2000000000, 22, 3)")
    path.write_bytes(raw[:8] + (int.from_bytes(raw[8:10], "little") + 9).to_bytes(2, "little") + raw[10:])
    _refused_within(lambda: load_motion(path), r"m.npy: the header says shape \(2000000000, 22, 3\) of float32 but "
                                               r"the file holds only 1,056 bytes", mb=10)
    np.save(path, np.array([{"a": 1}] * 3, dtype=object), allow_pickle=True)
    _refused_within(lambda: load_motion(path), r"m.npy: not a plain numeric .npy \(an object array, which needs pickle: never loaded\)", mb=10)
    path.write_bytes(b"\x93NUMPY\x01\x00\x10\x00{'descr': '<f4',    \n")
    _refused_within(lambda: load_motion(path), r"m.npy: not a valid .npy file", mb=10)


@pytest.mark.parametrize("case", ["gltf_names_etc_passwd", "glb_claims_2gb", "obj_nan_vertex", "ply_face_out_of_range"])
def test_hostile_scene_files_are_refused(tmp_path: Path, case: str) -> None:
    """Found by the fuzzer: NaN vertices crashed trimesh's merge (OverflowError), a face index past
    the vertices an IndexError, a GLB header's 2 GB chunk length allocated 2 GB; a glTF naming
    a server file was refused by trimesh with the server's folder in the message."""
    import json

    import trimesh

    from omni.scene import Scene

    box = trimesh.creation.box((0.5, 0.5, 0.5))
    box.apply_translation((0, 0.25, 1))
    if case == "gltf_names_etc_passwd":
        path = tmp_path / "s.gltf"
        path.write_text(json.dumps({"asset": {"version": "2.0"}, "buffers": [{"uri": "../../../etc/passwd",
                                                                              "byteLength": 36}]}))
        message = r"^scene upload.gltf: glTF buffers\[0\].uri names another file \('../../../etc/passwd'\)"
    elif case == "glb_claims_2gb":
        path = tmp_path / "s.glb"
        raw = bytearray(box.export(file_type="glb"))
        raw[12:16] = (2**31).to_bytes(4, "little")
        path.write_bytes(bytes(raw))
        message = r"^scene upload.glb: not a readable mesh file \(the GLB header claims .* with a 2,147,483,648-byte JSON"
    elif case == "obj_nan_vertex":
        path = tmp_path / "s.obj"
        text = box.export(file_type="obj")
        path.write_text(text.replace(text[text.index("v "):].split("\n")[0], "v nan 0 1", 1))
        message = r"^scene upload.obj: has NaN or infinite vertices"
    else:
        path = tmp_path / "s.ply"
        text = box.export(file_type="ply", encoding="ascii").decode()
        path.write_text(text.replace("\n3 0 1 2", "\n3 0 1 99999", 1) if "\n3 0 1 2" in text
                        else text.rstrip("\n").rsplit("\n", 1)[0] + "\n3 0 1 99999\n")
        message = r"^scene upload.ply: (a face refers to a vertex the file does not have|not a readable mesh file)"
    _refused_within(lambda: Scene.load(path, name=f"upload{path.suffix}"), message, mb=20)
    with pytest.raises(ValueError) as err:
        Scene.load(path, name=f"upload{path.suffix}")
    assert str(tmp_path) not in str(err.value)


def test_upload_parsers_survive_fuzzing() -> None:
    """A bounded run of benchmarks/fuzz_uploads.py (10,000 cases per BVH parser there) on files the
    repository writes itself: only ValueErrors naming the upload, never a server path, no other
    exception, no hang (10 s per input), under 128 MB of new allocations per input (tracemalloc)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import fuzz_uploads

    counts = {"read_bvh": 100, "load_motion (BVH)": 40, "import_upload (studio card)": 30,
              "load_motion (.npy)": 60, "Scene.load (GLB/OBJ/PLY)": 60}
    report = fuzz_uploads.fuzz(counts, seed=11, real=0, time_limit=10.0, mem_mb=128.0)
    for name, row in report["parsers"].items():
        assert row["cases"] == counts[name]
        assert row["crashes"] == row["hangs"] == row["over_memory"] == row["unnamed_errors"] == row["leaks"] == 0, \
            (name, row)
        assert row["value_errors"] > 0, name                 # the mutations do reach the checks
    assert report["parsers"]["read_bvh"]["accepted"] > 0     # and some survive them (e.g. CRLF line ends)


_KILLED_EXPORT = r"""
import sys, time
sys.path.insert(0, sys.argv[2])
sys.path.insert(0, sys.argv[2] + "/tests")
from pathlib import Path
import ui.runner as runner
from test_app import tiny_pipeline
from ui.lifecycle import ComputeSlots, Run
from ui.outputs import OutputStore

real_write_bvh = runner.write_bvh
def write_bvh_then_hang(path, *args, **kwargs):   # holds the export open after its first files
    real_write_bvh(path, *args, **kwargs)
    with open(Path(path).with_name("joints.npy"), "wb") as fh:
        fh.write(b"\x93NUMPY half of a file")
        fh.flush()
        print("IN_EXPORT", flush=True)
        time.sleep(120)
runner.write_bvh = write_bvh_then_hang
req = runner.make_request("a person walks", None, 1.2, 0, "fast", knobs={"steps": 2})
Run(tiny_pipeline(), req, ComputeSlots(1), OutputStore(Path(sys.argv[1]))).start().wait_stopped(300)
"""


def test_a_kill_during_export_leaves_no_run_and_startup_removes_the_rest(tmp_path: Path) -> None:
    """SIGKILL in the middle of a real export (GLB and BVH written, joints.npy half-written): no run
    folder appears, only a hidden staging folder, which the next start-up's prune removes."""
    import signal
    import subprocess

    from ui.outputs import STALE_STAGING_S, OutputStore

    root = tmp_path / "outputs"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_EXPORT, str(root), str(ROOT)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        assert proc.stdout.readline().strip() == "IN_EXPORT"
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        proc.kill()
    left = list(root.iterdir())
    assert [p.name.startswith(".staging-") for p in left] == [True]             # no run_* folder
    assert {p.name for p in left[0].iterdir()} >= {"motion_1.glb", "motion_1.bvh", "joints.npy"}
    report = OutputStore(root).prune(now=time.time() + STALE_STAGING_S + 1)      # what start-up runs
    assert report.removed == 1 and list(root.iterdir()) == []


@pytest.mark.parametrize("damage", ["truncated", "garbage", "missing", "bank_truncated"])
def test_corrupt_or_missing_weights_stop_the_start_with_a_clear_message(tmp_path: Path, monkeypatch, capsys,
                                                                        damage: str) -> None:
    """A damaged weight file is one clear line at start-up (exit 2), not a safetensors traceback."""
    import shutil

    import app

    shipped, folder = ROOT / "omni" / "weights" / "default", tmp_path / "weights"
    shutil.copytree(shipped, folder)
    if damage == "truncated":
        (folder / "model.safetensors").write_bytes((shipped / "model.safetensors").read_bytes()[:100_000])
    elif damage == "garbage":
        (folder / "model.safetensors").write_bytes(b"\x00" * 8 + b"not a safetensors file" * 40)
    elif damage == "missing":
        (folder / "model.safetensors").unlink()
    else:
        (folder / "retrieval_bank.safetensors").write_bytes(b"\xff" * 64)
    monkeypatch.setenv("OMNI_CHECKPOINT", str(folder))
    assert app.main() == 2
    err = capsys.readouterr().err
    expected = {"missing": "model.safetensors not found", "bank_truncated": "retrieval_bank.safetensors is corrupt"}
    assert "cannot start" in err and expected.get(damage, "model.safetensors is corrupt or truncated") in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 2


# ---------------------------------------------------------------------- pickle, caches
def test_no_pickle_anywhere() -> None:
    """Shipped code never unpickles: no pickle / dill / joblib, no ``allow_pickle=True``, every
    ``torch.load`` with ``weights_only=True``, shipped weights as safetensors + JSON + plain .npy."""
    import re

    files = [ROOT / "app.py", *(ROOT / "omni").rglob("*.py"), *(ROOT / "ui").rglob("*.py"),
             *(ROOT / "scripts").glob("*.py")]
    assert len(files) > 50
    forbidden = re.compile(r"^\s*(import|from)\s+(pickle|cPickle|dill|joblib|cloudpickle)\b|allow_pickle\s*=\s*True|"
                           r"pickle\.loads?\(", re.MULTILINE)
    for path in files:
        text = path.read_text()
        assert not forbidden.search(text), path
        for call in re.finditer(r"torch\.load\(([^()]|\([^()]*\))*\)", text):
            assert "weights_only=True" in call.group(0), (path, call.group(0))
    shipped = {p.suffix for p in (ROOT / "omni" / "weights").rglob("*") if p.is_file()}
    assert shipped <= {".safetensors", ".json", ".npy", ".md"}, shipped


def test_caches_are_bounded(tmp_path: Path) -> None:
    """The text encoder's LRU caches, the scene card's loaded scenes and the guidance grids stay at
    their bound however many different inputs arrive."""
    import trimesh

    from omni import scene as scene_mod
    from omni.text import shared_text_encoder
    from ui import scene_card

    enc = shared_text_encoder("minilm")
    enc = getattr(enc, "_inner", enc)
    saved = enc.cache_size
    try:
        enc.cache_size = 5
        for i in range(12):
            enc.encode([f"a person walks {i} steps"])
            enc.encode_condition([f"a person waves {i} times"], tokens=4)
        assert len(enc._cache) == 5 and len(enc._token_cache) <= 5
    finally:
        enc.cache_size = saved
    for i in range(scene_card._CACHE_MAX + 3):
        box = trimesh.creation.box((0.3 + 0.01 * i, 0.3, 0.3))
        box.apply_translation((0, 0.15, 1))
        box.export(tmp_path / f"box{i}.obj")
        scene = scene_card.load_scene_file(str(tmp_path / f"box{i}.obj"))
        scene.sdf_grid(pitch=0.05)
        assert len(scene_card._CACHE) <= scene_card._CACHE_MAX and len(scene_mod._GRIDS) <= scene_mod._MAX_GRIDS
    assert len(scene_card._CACHE) == scene_card._CACHE_MAX


def test_the_server_refuses_uploads_over_its_limit(tmp_path: Path) -> None:
    """gradio's own upload route (what every file field posts to) stops at app.MAX_UPLOAD (16 MB),
    before any parser sees the file; a small upload still goes through."""
    import urllib.error
    import urllib.request
    import uuid

    import app
    from test_app import studio

    _, url = studio()
    assert app.MAX_UPLOAD == "16mb"

    def post(size: int) -> int:
        boundary = uuid.uuid4().hex
        body = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"files\"; filename=\"take.bvh\"\r\n"
                "Content-Type: application/octet-stream\r\n\r\n").encode() + b" " * size + f"\r\n--{boundary}--\r\n".encode()
        req = urllib.request.Request(f"{url.rstrip('/')}/gradio_api/upload", data=body, method="POST",
                                     headers={"Content-Type": f"multipart/form-data; boundary={boundary}"})
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                return r.status
        except urllib.error.HTTPError as e:
            return e.code

    assert post(17 * 2**20) == 413
    assert post(1000) == 200
