"""Where runs are written, and how that folder stays bounded.

A run is written into a hidden staging folder (``.staging-<id>``) and renamed to its final
``run_<stamp>_<id>`` only once every file is complete, so a kill or a full disk in the middle of
an export never leaves a half-written run behind (``prune`` removes staging folders a kill left).
``prune`` deletes finished runs older than ``max_age_s``, then the oldest ones until the folder
holds at most ``max_bytes``. It runs at start-up and after every run, so the folder stays bounded
without a background thread.

Environment: ``OMNI_OUTPUTS`` (folder; default ``<tmp>/omnicontrol-studio``),
``OMNI_OUTPUTS_MAX_AGE_H`` (default 24), ``OMNI_OUTPUTS_MAX_MB`` (default 2048).
"""
from __future__ import annotations

import os
import shutil
import tempfile
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

STAGING_PREFIX = ".staging-"
RUN_PREFIX = "run_"
ARTEFACT_KINDS = ("exports",)   # sub-folders of one-off artefacts (``new_folder(kind)``)
# A staging folder this old belongs to no live export (exports take seconds): a kill left it.
STALE_STAGING_S = 600.0


def output_root() -> Path:
    """``$OMNI_OUTPUTS`` or a folder in the system temp dir."""
    return Path(os.environ.get("OMNI_OUTPUTS") or Path(tempfile.gettempdir()) / "omnicontrol-studio")


def _folder_bytes(path: Path) -> int:
    total = 0
    for root, _, files in os.walk(path):
        for name in files:
            try:
                total += os.lstat(os.path.join(root, name)).st_size
            except OSError:
                pass  # removed meanwhile
    return total


@dataclass
class PruneReport:
    removed: int
    kept: int
    bytes_kept: int


class OutputStore:
    """The studio's outputs folder: atomic run folders plus age / size bounds."""

    def __init__(self, root: Path | None = None, max_age_s: float | None = None,
                 max_bytes: int | None = None) -> None:
        self.root = Path(root) if root is not None else output_root()
        self.max_age_s = float(max_age_s if max_age_s is not None
                               else float(os.environ.get("OMNI_OUTPUTS_MAX_AGE_H", "24")) * 3600)
        self.max_bytes = int(max_bytes if max_bytes is not None
                             else float(os.environ.get("OMNI_OUTPUTS_MAX_MB", "2048")) * 2**20)
        self._lock = threading.Lock()

    @contextmanager
    def new_run(self) -> Iterator[tuple[Path, Path]]:
        """Yield ``(staging, final)``: write into ``staging``; it becomes ``final`` on success.

        Any exception (a full disk, a bug) removes the staging folder and propagates.
        """
        run_id = f"{RUN_PREFIX}{time.strftime('%Y%m%d_%H%M%S')}_{uuid.uuid4().hex[:8]}"
        self.root.mkdir(parents=True, exist_ok=True)
        staging = self.root / f"{STAGING_PREFIX}{run_id}"
        staging.mkdir()
        final = self.root / run_id
        try:
            yield staging, final
            os.replace(staging, final)
        finally:
            if staging.exists():
                shutil.rmtree(staging, ignore_errors=True)

    def new_folder(self, kind: str) -> Path:
        """A fresh folder for a small artefact that is not a run (e.g. an exported control)."""
        if kind not in ARTEFACT_KINDS:
            raise ValueError(f"kind: expected one of {ARTEFACT_KINDS}, got {kind!r}")
        path = self.root / kind / uuid.uuid4().hex[:12]
        path.mkdir(parents=True, exist_ok=True)
        return path

    def _items(self) -> Iterator[Path]:
        """Every prunable folder: runs and staging folders at the top, exported artefacts one down."""
        for path in self.root.iterdir():
            if path.name.startswith((RUN_PREFIX, STAGING_PREFIX)):
                yield path
            elif path.is_dir() and path.name in ARTEFACT_KINDS:
                yield from path.iterdir()

    def prune(self, now: float | None = None) -> PruneReport:
        """Remove stale staging folders, items older than ``max_age_s``, then the oldest over ``max_bytes``."""
        now = time.time() if now is None else now
        with self._lock:
            if not self.root.is_dir():
                return PruneReport(0, 0, 0)
            removed = 0
            live: list[tuple[float, int, Path]] = []
            for path in self._items():
                try:
                    age = now - path.stat().st_mtime
                except OSError:
                    continue                                     # removed meanwhile
                staging = path.name.startswith(STAGING_PREFIX)
                if (staging and age > STALE_STAGING_S) or (not staging and age > self.max_age_s):
                    shutil.rmtree(path, ignore_errors=True)
                    removed += 1
                elif not staging:
                    live.append((now - age, _folder_bytes(path), path))
            total = sum(size for _, size, _ in live)
            kept = len(live)
            for _, size, path in sorted(live):                   # oldest first
                if total <= self.max_bytes:
                    break
                shutil.rmtree(path, ignore_errors=True)
                total, kept, removed = total - size, kept - 1, removed + 1
            return PruneReport(removed=removed, kept=kept, bytes_kept=total)
