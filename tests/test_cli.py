"""`python -m omni generate` / `validate-control` end to end with a random tiny model."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from conftest import ROOT

CONTROL = {"length": 40, "joints": {"pelvis": [[10, 0.1, 0.9, 0.4], {"time": 1.5, "x": 0.3, "z": 1.0}],
                                    "left_wrist": [{"frame": 20, "y": 1.2}]}}


def _omni(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}  # small tensors; the test machine is shared
    return subprocess.run([sys.executable, "-m", "omni", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, env=env)


def test_generate_end_to_end(tmp_path):
    control = tmp_path / "control.json"
    control.write_text(json.dumps(CONTROL))
    out = tmp_path / "out"
    proc = _omni("generate", "--text", "a person walks", "--control", str(control), "--out", str(out),
                 "--random-init", "tiny", "--preset", "fast", "--steps", "6", "--num-samples", "2", "--seed", "1")
    assert proc.returncode == 0, proc.stderr
    assert "denoising" in proc.stderr and "6/6" in proc.stderr   # the tqdm bar
    for i in range(2):
        joints = np.load(out / f"sample_{i}.npy")
        assert joints.shape == (40, 22, 3) and np.isfinite(joints).all()
        bvh = (out / f"sample_{i}.bvh").read_text()
        assert bvh.startswith("HIERARCHY") and "Frames: 40" in bvh
        if (out / f"sample_{i}.glb").exists():
            assert (out / f"sample_{i}.glb").read_bytes()[:4] == b"glTF"
    assert json.loads((out / "control.json").read_text())["joints"]["pelvis"][1] == {"frame": 30, "x": 0.3, "z": 1.0}
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["settings"]["steps"] == 6 and metrics["settings"]["seed"] == 1
    assert len(metrics["metrics"]) == 2 and metrics["metrics"][0]["num_keyframes"] == 3
    assert metrics["metrics"][0]["max_error_m"] < 0.05


def test_generate_bad_input(tmp_path, capsys):
    """In-process through the same dispatcher (a subprocess per case is slow on a busy machine)."""
    from omni.__main__ import main

    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"length": 40, "joints": {"pelvis": [[50, 0, 0.9, 0]]}}))
    rc = main(["generate", "--text", "x", "--control", str(bad), "--out", str(tmp_path / "o"),
               "--random-init", "tiny", "--steps", "2"])
    assert rc == 2 and "joints.pelvis[0].frame: 50 is outside" in capsys.readouterr().err
    rc = main(["generate", "--text", "x", "--length", "500", "--out", str(tmp_path / "o"),
               "--random-init", "tiny", "--steps", "2"])
    assert rc == 2 and "length: 500" in capsys.readouterr().err
    rc = main(["generate", "--text", "x", "--control", str(tmp_path / "missing.json"), "--out", str(tmp_path / "o")])
    assert rc == 2 and "--control: file" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_validate_control(tmp_path, capsys):
    from omni.__main__ import main

    good = tmp_path / "good.json"
    good.write_text(json.dumps(CONTROL))
    assert main(["validate-control", str(good)]) == 0
    out = capsys.readouterr().out
    assert "OK" in out and "3 keyframes" in out
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"length": 300, "joints": {"elbow": [[1, 0, 1, 0]], "pelvis": [[1, 0, 9, 0]]}}))
    assert main(["validate-control", str(bad)]) == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3 and any("joints.pelvis[0].y" in line for line in lines)
