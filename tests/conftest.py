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


# One real *test* take per probed action (the split is assigned on the full take list, so these
# stay test takes in a subset build); mirrored copies give the other side. cmu_02_04 (a jump) is
# a train take: a build needs train clips for its statistics.
PROBE_TAKES = ("dataset-1_walk_happy_002", "dataset-1_run_happy_001", "dataset-1_walk-back_active_001",
               "dataset-2_walk-turn-left_elderly_012", "dataset-2_wave-right-hand_active_004",
               "dataset-2_raise-up-both-hands_elderly_003", "dataset-2_raise-up-left-hand_elderly_012",
               "dataset-1_bow_normal_001", "dataset-1_bye_happy_001", "dataset-1_dash_angry_001",
               "dataset-1_walk-left_old_001", "cmu_02_04")


@pytest.fixture(scope="session")
def probe_data(tmp_path_factory, mocap_dir: Path) -> Path:
    """A small real dataset with one test take per probed action (plus mirrors), 24 clips, built
    once for test_probes and test_quality."""
    from omni.data.build import build_dataset

    out = tmp_path_factory.mktemp("probes") / "data"
    build_dataset(mocap_dir, out, workers=1, match=list(PROBE_TAKES), progress=False)
    return out


@pytest.fixture(scope="session")
def real_clips(probe_data: Path) -> dict:
    """clip id -> (label, joints (T, 22, 3)) for every clip of ``probe_data`` with a probed label."""
    import json

    import numpy as np

    from omni.eval.probes import action_label

    meta = json.loads((probe_data / "meta.json").read_text())
    out = {}
    for cid, m in sorted(meta.items()):
        label = action_label(m["dataset"], m["content"], m["mirrored"])
        if label is not None:
            out[cid] = (label, np.load(probe_data / "new_joints" / f"{cid}.npy").astype(np.float64))
    return out
