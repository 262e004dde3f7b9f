"""File I/O: read any humanoid motion (BVH of any rig, joints / feature .npy) as the 22 SMPL
joints with a report of what was detected; write our BVH.

    from omni.io import load_motion
    m = load_motion("take.bvh")         # m.joints (T, 22, 3) metres, 20 fps; m.report.summary()
"""
from omni.io.bvh import Bvh, load_bvh_joints, read_bvh, write_bvh
from omni.io.bvh_maps import BANDAI_MAP, CMU_MAP, DAZ_MAP, SMPL_MAP, SMPLX_MAP
from omni.io.motion_detect import detect_unit_scale, detect_up_axis, resample
from omni.io.motion_import import ImportedMotion, ImportReport, import_bvh, import_npy, load_motion
from omni.io.rig_names import CONVENTION_NAMES, CONVENTIONS
from omni.io.skeleton_map import MapChoice, resolve_joint_map

__all__ = [
    "Bvh", "read_bvh", "write_bvh", "load_bvh_joints", "load_motion", "import_bvh", "import_npy",
    "ImportedMotion", "ImportReport", "MapChoice", "resolve_joint_map", "CONVENTIONS", "CONVENTION_NAMES",
    "BANDAI_MAP", "CMU_MAP", "DAZ_MAP", "SMPL_MAP", "SMPLX_MAP", "detect_unit_scale", "detect_up_axis", "resample",
]
