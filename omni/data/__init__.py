"""Training data: captions from labels, the mocap dataset builder, and the HumanML3D-layout loader.

Submodules are imported on use (``from omni.data.loader import MotionDataset``) so that
``omni.data.captions`` stays importable without torch-heavy modules.
"""
from __future__ import annotations

__all__ = ["captions", "build", "loader"]
