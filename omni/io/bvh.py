"""BVH files, one import for the three jobs: ``read_bvh`` parses any hierarchy
(:mod:`omni.io.bvh_reader`), ``write_bvh`` exports our 22 joints (:mod:`omni.io.bvh_writer`) and
``load_bvh_joints`` retargets any humanoid take onto the 22 SMPL joints
(:mod:`omni.io.motion_import`, which also reports what it detected).
"""
from __future__ import annotations

from omni.io.bvh_reader import END_SITE_SUFFIX, Bvh, read_bvh
from omni.io.bvh_writer import write_bvh
from omni.io.motion_import import load_bvh_joints

__all__ = ["Bvh", "END_SITE_SUFFIX", "read_bvh", "write_bvh", "load_bvh_joints"]
