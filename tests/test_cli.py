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
    assert metrics["settings"]["foot_cleanup"] is True    # as in the studio; --no-foot-cleanup turns it off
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


# --------------------------------------------------------------------------- gallery preset files
def test_generate_takes_a_gallery_preset_as_control(tmp_path, capsys):
    """Issue 10 defect 11: the README's `--control examples/pelvis_circle.json` is a preset file
    (prompt + control + settings); its control, length and settings are used, the flags win."""
    from omni.__main__ import main

    preset = json.loads((ROOT / "examples/pelvis_circle.json").read_text())
    out = tmp_path / "circle"
    rc = main(["generate", "--text", "a person walks in a circle", "--control", str(ROOT / "examples/pelvis_circle.json"),
               "--out", str(out), "--num-samples", "2", "--random-init", "tiny", "--steps", "2", "--no-video"])
    assert rc == 0, capsys.readouterr().err
    assert "preset file 'pelvis_circle': 98 keyframes, 196 frames, seed 10, preset default, 2 sample(s)" \
        in capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["text"] == "a person walks in a circle"                        # --text wins
    s = metrics["settings"]
    assert (s["seed"], s["preset"], s["length"], s["num_samples"]) == (preset["settings"]["seed"], "default", 196, 2)
    assert np.load(out / "sample_1.npy").shape == (196, 22, 3)
    assert json.loads((out / "control.json").read_text()) == preset["control"]

    # --preset-file: the preset's prompt when --text is not given; its control checked at its length
    out = tmp_path / "wave"
    rc = main(["generate", "--preset-file", str(ROOT / "examples/wave_right_hand.json"), "--out", str(out),
               "--random-init", "tiny", "--steps", "2", "--seed", "3", "--preset", "fast", "--no-video",
               "--no-foot-cleanup"])
    assert rc == 0, capsys.readouterr().err
    wave = json.loads((ROOT / "examples/wave_right_hand.json").read_text())
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["text"] == wave["prompt"] and metrics["settings"]["seed"] == 3
    assert metrics["settings"]["preset"] == "fast" and metrics["settings"]["length"] == 120
    assert metrics["settings"]["foot_cleanup"] is False


def test_a_preset_files_guidance_overrides_go_with_it(tmp_path, capsys):
    """The chair preset's sit guidance (settings.overrides) runs with it from the CLI, as in the
    studio; not with --preset paper (the official rule has no bone term: the note says so)."""
    from omni.__main__ import main

    chair = ROOT / "examples/walk_to_chair_sit.json"
    args = ["--random-init", "tiny", "--steps", "2", "--no-video", "--no-glb"]
    sit = json.loads(chair.read_text())
    short = tmp_path / "chair.json"      # the first 5 s (the descent and the first seated frames): quicker
    sit["control"] = {"length": 100, "joints": {n: [r for r in rows if r[0] < 100]
                                                for n, rows in sit["control"]["joints"].items()}}
    sit["settings"]["length_seconds"] = 5.0
    short.write_text(json.dumps(sit))
    assert main(["generate", "--preset-file", str(short), "--out", str(tmp_path / "a"), *args]) == 0
    assert "guidance_iters_late 400, guidance_bone_weight 30, guidance_polish_accel 1" in capsys.readouterr().out
    g = json.loads((tmp_path / "a" / "metrics.json").read_text())["settings"]["guidance"]
    assert (g["iters_late"], g["bone_weight"], g["polish_accel"]) == (400, 30.0, 1.0)
    assert main(["generate", "--preset-file", str(short), "--preset", "paper", "--out", str(tmp_path / "b"), *args]) == 0
    assert "do not apply to paper" in capsys.readouterr().out
    g = json.loads((tmp_path / "b" / "metrics.json").read_text())["settings"]["guidance"]
    assert g["rule"] == "official" and g["iters_late"] == 500
    for overrides, message in [({"guidance_bone_wieght": 3}, "settings.overrides.guidance_bone_wieght: "
                                                             "guidance_bone_wieght: unknown option"),
                               ({"guidance_bone_weight": "x"}, "settings.overrides.guidance_bone_weight: must be a number"),
                               ({"guidance_strength": 2}, "the 'lbfgs' guidance rule does not read scale"),
                               ([1], "settings.overrides: expected an object")]:
        short.write_text(json.dumps({**sit, "settings": {**sit["settings"], "overrides": overrides}}))
        assert main(["generate", "--preset-file", str(short), "--out", str(tmp_path / "c"), *args]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_preset_file_errors_name_the_file_and_field(tmp_path, capsys):
    from omni.__main__ import main

    preset = json.loads((ROOT / "examples/kick_point.json").read_text())
    bad = tmp_path / "kick.json"
    bad.write_text(json.dumps({**preset, "settings": {**preset["settings"], "seed": -1}}))
    args = ["--out", str(tmp_path / "o"), "--random-init", "tiny", "--steps", "2"]
    assert main(["generate", "--control", str(bad), *args]) == 2
    assert "kick.json: settings.seed: must be an integer ≥ 0, got -1" in capsys.readouterr().err
    bad.write_text(json.dumps({**preset, "settings": {**preset["settings"], "length_seconds": 1.5}}))
    assert main(["generate", "--control", str(bad), *args]) == 2
    assert "kick.json: control: length: 30 frames conflicts with control.length 120" in capsys.readouterr().err
    free = {k: v for k, v in preset["control"].items() if k != "length"}    # the preset's length is the control's
    bad.write_text(json.dumps({**preset, "control": free, "settings": {**preset["settings"], "length_seconds": 1.5}}))
    assert main(["generate", "--control", str(bad), *args]) == 2
    assert "kick.json: control: length: 30 frames is too short for the control's keyframe" in capsys.readouterr().err
    control = tmp_path / "control.json"
    control.write_text(json.dumps(CONTROL))
    assert main(["generate", "--preset-file", str(control), *args]) == 2
    assert "control.json: not a preset file" in capsys.readouterr().err
    assert main(["generate", "--control", str(control), *args]) == 2      # a control has no prompt
    assert "--text: required" in capsys.readouterr().err
    assert main(["generate", "--text", "x", "--control", str(ROOT / "examples/bow.json"), "--length", "30", *args]) == 2
    assert "length: 30 frames conflicts with control.length 80" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_validate_control_takes_a_preset_file(tmp_path, capsys):
    from omni.__main__ import main

    assert main(["validate-control", str(ROOT / "examples/pelvis_circle.json")]) == 0
    assert "OK - preset 'pelvis_circle', length 196, 98 keyframes; joints: pelvis (98)" in capsys.readouterr().out
    preset = json.loads((ROOT / "examples/kick_point.json").read_text())
    bad = tmp_path / "kick.json"
    bad.write_text(json.dumps({**preset, "settings": {**preset["settings"], "preset": "turbo"}}))
    assert main(["validate-control", str(bad)]) == 1
    assert "kick.json: settings.preset: must be one of fast, default, paper, got 'turbo'" in capsys.readouterr().out


def test_every_gallery_file_is_a_valid_preset() -> None:
    from omni.preset_file import load_preset_file

    files = sorted((ROOT / "examples").glob("*.json"))
    assert len(files) >= 16
    for path in files:
        p = load_preset_file(path)
        assert p.prompt and p.length == round(json.loads(path.read_text())["settings"]["length_seconds"] * 20)


def test_generate_scene_takes_a_preset_file_as_control(tmp_path, capsys):
    """`generate-scene --scene MESH --control PRESET`: the preset's prompt, control, length and seed."""
    from omni.__main__ import main

    out = tmp_path / "room"
    rc = main(["generate-scene", "--scene", str(ROOT / "examples/scenes/room.glb"),
               "--control", str(ROOT / "examples/kick_point.json"), "--out", str(out),
               "--random-init", "tiny", "--steps", "2"])
    assert rc == 0, capsys.readouterr().err
    kick = json.loads((ROOT / "examples/kick_point.json").read_text())
    report = json.loads((out / "report.json").read_text())
    assert report["text"] == kick["prompt"]
    assert (report["settings"]["seed"], report["settings"]["length"]) == (kick["settings"]["seed"], 120)
    assert np.load(out / "motion.npy").shape == (120, 22, 3)
