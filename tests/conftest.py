"""Shared test fixtures: paths to ../shared (never copied into the repo) and small helpers."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ci_strict import pytest_runtest_makereport  # noqa: E402,F401  (CI=true: a skip is a failure)
SHARED = Path(os.environ.get("OMNI_SHARED", ROOT.parent / "shared")).resolve()
REFERENCE = SHARED / "reference"
MOCAP = SHARED / "mocap"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"../shared not found at {SHARED}")
    return SHARED


@pytest.fixture(scope="session")
def reference_dir(shared_dir: Path) -> Path:
    return shared_dir / "reference"


@pytest.fixture(scope="session")
def mocap_dir(shared_dir: Path) -> Path:
    return shared_dir / "mocap"


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory, mocap_dir: Path) -> Path:
    """A real 6-take dataset (12 clips with mirrors) built once by omni.data from shared/mocap."""
    from omni.data.build import build_dataset

    out = tmp_path_factory.mktemp("data") / "tiny"
    build_dataset(mocap_dir, out, workers=1, limit=6, progress=False)
    return out


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch intra-op thread for a module's small tensors (faster, and on the shared 2-core
    machine two threads spin against other jobs); a module opts in with
    ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
