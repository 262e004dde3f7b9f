"""Every fenced ``bash`` and ``python`` block of README.md, run as written (issue 10 defect 11: the
README's first CLI example failed as pasted; it must never drift again).

* **Python blocks** run for real, in README order, in one namespace (a reader's session: ``pipe``
  from the Library block is the one the later blocks use), on the shipped default model, with
  the working directory a temporary folder that holds ``examples/`` (a link to the repo's) and
  the files the README names as the reader's own (``take.bvh``, ``my_control.json``,
  ``timeline.json``, ``control.json``, ``room.glb``, built below). One substitution, and only
  one: the API blocks' ``http://127.0.0.1:7860/`` is the test studio's URL (a studio on a
  random tiny model, ``tests/test_app.py``), since nothing may listen on 7860 here.
* **Shell commands** (one per line, ``\\`` continuations joined, ``#`` comments dropped) run for
  real through the CLI's own entry point (``omni.__main__.main``, what ``python -m omni`` calls)
  in that folder and must exit 0 — except the ones in ``PARSED_ONLY``, which are too long for a
  test or touch what a test must not; each names why. Those are checked in a cheap form that
  still catches drift: a script must exist and pass ``bash -n``; a command's flags must parse
  with the command's own argparse parser; a repo path it names must exist.
* A fenced block in any other language, or a shell command of a kind not handled here, fails.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import re
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

README = ROOT / "README.md"
API_URL = "http://127.0.0.1:7860/"

# command prefix -> why it is parsed, not run
PARSED_ONLY: dict[tuple[str, ...], str] = {
    ("bash", "scripts/studio.sh"): "starts the studio server, which serves until stopped",
    ("bash", "scripts/test.sh"): "runs this whole suite, this test included",
    ("bash", "scripts/train_default.sh"): "the default model's training run: hours (and never a second one beside "
                                          "the machine's background run)",
    ("python", "-m", "omni.data", "build"): "reads every take of ../shared/mocap: 1-3 min",
    ("python", "-m", "omni", "train"): "trains a model: minutes to hours",
    ("torchrun",): "DDP training in 2 processes: minutes to hours",
    ("python", "-m", "omni", "build-bank"): "needs the built dataset and rewrites the shipped model's retrieval bank",
    ("python", "-m", "omni", "train-evaluator"): "trains the evaluator on the built dataset: minutes",
    ("python", "-m", "omni", "evaluate"): "hundreds of samples on the built dataset: tens of minutes",
    ("python", "-m", "omni", "quality"): "the quality report: hundreds of samples, tens of minutes",
    ("python", "-m", "omni", "convert-official"): "needs the official release (model_humanml3d.pt, HumanML3D/), "
                                                   "which is not shipped",
}
TAKE = "bandai/dataset-1/data/dataset-1_walk_not-confident_001.bvh.gz"   # a real 16 s walk; 9 s used


# ----------------------------------------------------------------------------- parsing
def fenced_blocks(text: str) -> list[tuple[str, int, str]]:
    """``[(language, first line number of the code, code)]`` of every fenced block."""
    blocks, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        m = re.match(r"^```(\S*)\s*$", lines[i])
        if m:
            end = next(j for j in range(i + 1, len(lines)) if lines[j].startswith("```"))
            blocks.append((m.group(1), i + 2, "\n".join(lines[i + 1:end]) + "\n"))
            i = end
        i += 1
    return blocks


def shell_commands(code: str, first_line: int) -> list[tuple[int, list[str]]]:
    """``[(README line, argv)]``: continuations joined, comments dropped, blank lines skipped."""
    out, pending, start = [], "", None
    for n, line in enumerate(code.splitlines(), first_line):
        start = n if not pending else start
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        argv = shlex.split(pending + line, comments=True)
        pending = ""
        if argv:
            out.append((start, argv))
    return out


def parsed_only(argv: list[str]) -> str | None:
    for prefix, why in PARSED_ONLY.items():
        if tuple(argv[:len(prefix)]) == prefix:
            return why
    return None


def test_readme_has_only_blocks_this_test_runs() -> None:
    blocks = fenced_blocks(README.read_text(encoding="utf-8"))
    langs = [lang for lang, _, _ in blocks]
    assert set(langs) <= {"bash", "python"}, langs
    assert langs.count("python") >= 6 and langs.count("bash") >= 4, langs
    commands = [argv for lang, n, code in blocks if lang == "bash" for _, argv in shell_commands(code, n)]
    assert len(commands) >= 20
    assert ["python", "-m", "omni", "generate", "--text", "a person walks in a circle", "--control",
            "examples/pelvis_circle.json", "--out", "outputs/circle", "--num-samples", "2"] in commands
    assert sum(parsed_only(c) is None for c in commands) >= 9       # most commands really run


# ----------------------------------------------------------------------------- the reader's files
@pytest.fixture(scope="module")
def workdir(tmp_path_factory, mocap_dir: Path) -> Path:
    """A reader's folder: examples/ and the files the README calls the reader's own."""
    import sys

    sys.path.insert(0, str(ROOT / "tests"))
    from synthetic_rigs import mixamo, write_rig

    from omni.io import load_motion

    d = tmp_path_factory.mktemp("reader")
    (d / "examples").symlink_to(ROOT / "examples")
    (d / "room.glb").symlink_to(ROOT / "examples/scenes/room.glb")
    # take.bvh: a real walk as a Mixamo rig, Z up, in centimetres (what the README's
    # joint_map="mixamo" and up_axis="z", scale=0.01 lines describe), 9 s at 30 fps
    rig = mixamo()
    rig.up = "z"
    walk = load_motion(mocap_dir / TAKE).joints[:180]
    assert len(walk) == 180
    write_rig(d / "take.bvh", rig, walk)
    (d / "my_control.json").write_text(json.dumps(
        {"length": 120, "joints": {"pelvis": [[0, 0, 0.9, 0], [119, 0, 0.9, 3.0]],
                                   "right_wrist": [{"time": 3.0, "y": 1.6}]}}))
    (d / "control.json").write_text(json.dumps(
        {"length": 100, "joints": {"pelvis": [[99, 0.0, 0.9, 2.0]]},
         "constraints": [{"type": "no_penetration", "joints": "all", "radius": 0.03}]}))
    (d / "timeline.json").write_text(json.dumps(
        {"segments": [{"prompt": "a man is walking at a normal pace", "seconds": 4, "probe": "walk"},
                      {"prompt": "a man is waving his right hand", "seconds": 3}]}))
    return d


def reader_threads(default: int) -> int:
    """Every core in CI (nothing else runs there); one on a shared dev machine."""
    from ci_strict import ci_strict

    return default if ci_strict() else 1


@contextlib.contextmanager
def inside(folder: Path):
    old = Path.cwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(old)


# ----------------------------------------------------------------------------- python blocks
def test_python_blocks_run_as_written(workdir: Path) -> None:
    import torch

    from test_app import studio

    _, url = studio()
    blocks = [(n, code) for lang, n, code in fenced_blocks(README.read_text(encoding="utf-8")) if lang == "python"]
    assert sum(API_URL in code for _, code in blocks) >= 2
    namespace: dict = {"__name__": "__readme__"}
    threads = torch.get_num_threads()
    torch.set_num_threads(reader_threads(threads))
    try:
        with inside(workdir):
            for n, code in blocks:
                # compiled with README line numbers: a traceback points at the README line
                exec(compile("\n" * (n - 1) + code.replace(API_URL, url), str(README), "exec"), namespace)
                check_block(n, code, namespace)
    finally:
        torch.set_num_threads(threads)


def check_block(line: int, code: str, ns: dict) -> None:
    """What the README says a block gives, where it says it in a comment."""
    if "OmniControlPipeline.from_pretrained()" in code:
        res = ns["res"]
        assert res.joints.shape == (1, 120, 22, 3), line                          # "(num_samples, 120, 22, 3)"
        assert {"mean_error_m", "max_error_m", "foot_skating_ratio", "keyframe_spike_share", "neighbor_error_m",
                "bone_length_cv", "mean_acceleration"} <= set(res.metrics[0]), line
        assert {"joint", "frame", "error_m", "axes"} <= set(res.keyframe_errors[0][0]), line
        assert res.settings["retrieved"], line
    if 'api_name="/validate_control"' in code:
        said = re.search(r'# \'(\{"ok": false, "errors": \[.*\]), \.\.\.\}\'', code).group(1) + "}"
        assert json.loads(ns["report"])["errors"] == json.loads(said)["errors"], line
    if "load_motion(" in code:
        assert ns["m"].joints.ndim == 3 and ns["m"].joints.shape[1:] == (22, 3), line
    if "generate_long(" in code:
        assert ns["res"].joints.shape == (1, 320, 22, 3), line                    # "(1, 320, 22, 3)"
        assert ns["res"].seams and ns["res"].probes, line


# ----------------------------------------------------------------------------- shell commands
def _parser_of(argv: list[str]) -> tuple[argparse.ArgumentParser, list[str]]:
    """The argparse parser a command line goes to, and the arguments it parses."""
    if argv[:3] == ["python", "-m", "omni.data"]:
        from omni.data.__main__ import build_parser

        return build_parser(), argv[3:]
    if argv[0] == "torchrun":
        argv = ["python", *argv[argv.index("-m"):]]
    assert argv[:3] == ["python", "-m", "omni"], argv
    from omni.__main__ import COMMANDS

    module = importlib.import_module(COMMANDS[argv[3]][0])
    parser = argparse.ArgumentParser(prog=f"python -m omni {argv[3]}", exit_on_error=False)
    module.register(parser)
    return parser, argv[4:]


def check_parsed_only(argv: list[str], why: str) -> None:
    if argv[0] == "bash":
        script = ROOT / argv[1]
        assert script.is_file(), argv
        proc = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
        assert proc.returncode == 0, (argv, proc.stderr)
        return
    parser, args = _parser_of(argv)
    try:
        parser.parse_args(args)
    except (argparse.ArgumentError, SystemExit) as err:
        raise AssertionError(f"{shlex.join(argv)}: the README's flags do not parse ({err}); parsed only: {why}")
    for value in args:
        if re.match(r"^(omni|examples|scripts)/", value):
            assert (ROOT / value).exists(), f"{shlex.join(argv)}: {value} does not exist"


def test_shell_commands_run_as_written(workdir: Path, capsys) -> None:
    import torch

    from omni.__main__ import main

    blocks = [(n, code) for lang, n, code in fenced_blocks(README.read_text(encoding="utf-8")) if lang == "bash"]
    ran = []
    threads = torch.get_num_threads()
    torch.set_num_threads(reader_threads(threads))
    try:
        with inside(workdir):
            for n, code in blocks:
                for line, argv in shell_commands(code, n):
                    why = parsed_only(argv)
                    if why is not None:
                        check_parsed_only(argv, why)
                        continue
                    assert argv[:3] == ["python", "-m", "omni"], f"README.md:{line}: no rule to run {argv}"
                    rc = main(argv[3:])
                    captured = capsys.readouterr()
                    assert rc == 0, f"README.md:{line}: {shlex.join(argv)} exited {rc}: {captured.err[-2000:]}"
                    ran.append(argv[3])
    finally:
        torch.set_num_threads(threads)
    assert {"generate", "validate-control", "import-motion", "use-motion", "generate-long", "generate-scene"} <= set(ran)
    out = workdir / "outputs"
    for name in ("sample_0.npy", "sample_1.npy", "sample_0.bvh", "sample_1.glb", "control.json", "metrics.json"):
        assert (out / "circle" / name).is_file(), name        # the README's comment on what generate writes
    assert np.load(out / "circle" / "sample_0.npy").shape == (196, 22, 3)
    assert json.loads((workdir / "path.json").read_text())["joints"]["pelvis"]
