"""File I/O: BVH motion capture (read any hierarchy, retarget to the 22 SMPL joints, write)."""
from omni.io.bvh import Bvh, load_bvh_joints, read_bvh, write_bvh
from omni.io.bvh_maps import BANDAI_MAP, BUILTIN_MAPS, CMU_MAP, detect_unit_scale, resample, resolve_joint_map

__all__ = [
    "Bvh", "read_bvh", "write_bvh", "load_bvh_joints",
    "BANDAI_MAP", "CMU_MAP", "BUILTIN_MAPS", "resolve_joint_map", "detect_unit_scale", "resample",
]
