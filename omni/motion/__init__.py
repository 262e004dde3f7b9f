"""The HumanML3D motion core: skeleton constants, quaternions, features <-> joints, statistics.

``from omni.motion import features_to_joints, JOINT_NAMES, FeatureNorm`` etc.; the quaternion
helpers (torch and ``_np`` numpy twins) live in :mod:`omni.motion.quaternion`.
"""
from __future__ import annotations

from .skeleton import (
    CONTROLLABLE_JOINTS, FACE_JOINTS, FEATURE_DIM, FEATURE_GROUPS, FOOT_CONTACT,
    FOOT_CONTACT_THRESHOLD, FOOT_LEFT, FOOT_RIGHT, FPS, JOINT_INDEX, JOINT_NAMES,
    KINEMATIC_CHAINS, LEG_LENGTH_JOINTS, LOCAL_VEL, MAX_FRAMES, MIN_FRAMES, MIRROR, NUM_JOINTS,
    PARENTS, RAW_OFFSETS, RIC, ROOT_LIN_VEL, ROOT_ROT_VEL, ROOT_Y, ROT6D, SKATING_JOINTS,
    joint_index,
)
from .quaternion import (
    cont6d_to_matrix, cont6d_to_quat, matrix_to_quat, qbetween, qfix, qinv, qmul, qnormalize,
    qrot, quat_to_cont6d, quat_to_matrix,
)
from .representation import (
    TARGET_BONE_LENGTHS, TARGET_OFFSETS, features_to_joints, foot_contacts, forward_kinematics,
    forward_kinematics_np, get_offsets, inverse_kinematics, inverse_kinematics_np,
    joints_to_features, mirror_joints, recover_root, uniform_skeleton,
)
from .normalization import FeatureNorm, HintNorm, compute_feature_stats, compute_hint_stats

__all__ = [
    # skeleton
    "CONTROLLABLE_JOINTS", "FACE_JOINTS", "FEATURE_DIM", "FEATURE_GROUPS", "FOOT_CONTACT",
    "FOOT_CONTACT_THRESHOLD", "FOOT_LEFT", "FOOT_RIGHT", "FPS", "JOINT_INDEX", "JOINT_NAMES",
    "KINEMATIC_CHAINS", "LEG_LENGTH_JOINTS", "LOCAL_VEL", "MAX_FRAMES", "MIN_FRAMES", "MIRROR",
    "NUM_JOINTS", "PARENTS", "RAW_OFFSETS", "RIC", "ROOT_LIN_VEL", "ROOT_ROT_VEL", "ROOT_Y",
    "ROT6D", "SKATING_JOINTS", "joint_index",
    # quaternion
    "cont6d_to_matrix", "cont6d_to_quat", "matrix_to_quat", "qbetween", "qfix", "qinv", "qmul",
    "qnormalize", "qrot", "quat_to_cont6d", "quat_to_matrix",
    # representation
    "TARGET_BONE_LENGTHS", "TARGET_OFFSETS", "features_to_joints", "foot_contacts",
    "forward_kinematics", "forward_kinematics_np", "get_offsets", "inverse_kinematics",
    "inverse_kinematics_np", "joints_to_features", "mirror_joints", "recover_root",
    "uniform_skeleton",
    # normalization
    "FeatureNorm", "HintNorm", "compute_feature_stats", "compute_hint_stats",
]
