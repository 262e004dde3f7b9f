"""CI=true turns every skip into a failure (a missing chromium, validator, Blender or ../shared
fails CI instead of skipping); outside CI a skip stays a skip."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from conftest import ROOT

MODULE = '''
import pytest

def test_needs_a_tool():
    pytest.skip("chromium not installed")

@pytest.mark.skipif(True, reason="gltf-validator missing")
def test_marked():
    pass

@pytest.mark.xfail(reason="known", strict=False)
def test_expected_failure():
    assert False

def test_runs():
    assert True
'''


def _run(tmp_path: Path, ci: str | None) -> subprocess.CompletedProcess:
    (tmp_path / "test_skips.py").write_text(MODULE)
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci is not None:
        env["CI"] = ci
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "tests"), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "ci_strict", "-q", "-rA", "-p", "no:cacheprovider",
                           str(tmp_path / "test_skips.py")], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120, env=env)


def test_ci_true_fails_every_skip(tmp_path: Path) -> None:
    proc = _run(tmp_path, "true")
    assert proc.returncode == 1, proc.stdout
    assert "1 failed, 1 passed, 1 xfailed, 1 error" in proc.stdout, proc.stdout   # a marker skips in setup
    assert "CI=true: a test may not skip; Skipped: chromium not installed" in proc.stdout
    assert "gltf-validator missing" in proc.stdout


def test_outside_ci_a_skip_is_a_skip(tmp_path: Path) -> None:
    for ci in (None, "false"):
        proc = _run(tmp_path, ci)
        assert proc.returncode == 0, proc.stdout
        assert "1 passed, 2 skipped, 1 xfailed" in proc.stdout, proc.stdout
