"""The HumanML3D 22-joint skeleton: the one source of truth for joint names and topology.

Every other module (representation, BVH I/O, control specs, exporters, UI) imports these
constants instead of repeating them. Values follow HumanML3D ``paramUtil.py`` and
``common/skeleton.py`` (spec §1.2).
"""
from __future__ import annotations

import numpy as np

FPS: int = 20
"""Frame rate of every motion in the HumanML3D representation."""

MAX_FRAMES: int = 196
"""Longest motion the model handles (9.8 s at 20 fps)."""

MIN_FRAMES: int = 24
"""Shortest motion we build, train on and generate (1.2 s)."""

DEFAULT_SECONDS: float = 6.0
"""The studio's default motion length (what a user who sets no length gets)."""

NUM_JOINTS: int = 22
FEATURE_DIM: int = 263

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}

PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)

KINEMATIC_CHAINS: tuple[tuple[int, ...], ...] = (
    (0, 2, 5, 8, 11),      # right leg
    (0, 1, 4, 7, 10),      # left leg
    (0, 3, 6, 9, 12, 15),  # spine -> head
    (9, 14, 17, 19, 21),   # right arm
    (9, 13, 16, 18, 20),   # left arm
)

RAW_OFFSETS: np.ndarray = np.array(
    [
        [0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0],
        [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0],
        [-1, 0, 0], [0, 0, 1], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0],
        [0, -1, 0],
    ],
    dtype=np.float64,
)
"""Unit direction of each joint's bone in the rest pose (t2m_raw_offsets)."""


def _tpose_directions() -> np.ndarray:
    out = RAW_OFFSETS.copy()
    for side, x in (("left", 1.0), ("right", -1.0)):
        for part in ("collar", "shoulder", "elbow", "wrist"):
            out[JOINT_INDEX[f"{side}_{part}"]] = [x, 0.0, 0.0]
    out[JOINT_INDEX["head"]] = [0.0, 1.0, 0.0]
    out.setflags(write=False)
    return out


TPOSE_DIRECTIONS: np.ndarray = _tpose_directions()
"""Unit direction of each joint's bone in the exported rigs' rest (bind) pose: a T-pose facing +z
(the person's left is +x, y up): arms out along ±x, legs straight down, spine, neck and head up,
feet forward. ``RAW_OFFSETS`` (arms hanging down, head forward) stays HumanML3D's, which the
feature representation needs; the BVH / GLB exporters (``omni.io.bvh_writer.solve_pose``) use this.
The collars and hips branch off the spine at their measured angle, so their entries only say
which side they are on."""

FACE_JOINTS: tuple[int, int, int, int] = (2, 1, 17, 16)
"""r_hip, l_hip, r_shoulder, l_shoulder: the joints that define the facing direction."""

FOOT_RIGHT: tuple[int, int] = (8, 11)  # right ankle, right foot
FOOT_LEFT: tuple[int, int] = (7, 10)   # left ankle, left foot
FOOT_CONTACT_THRESHOLD: float = 0.002  # squared per-frame displacement, m^2 (feet_thre)
LEG_LENGTH_JOINTS: tuple[int, int] = (5, 8)  # l_idx1, l_idx2: knee and ankle for the leg ratio

CONTROLLABLE_JOINTS: tuple[int, ...] = (0, 10, 11, 15, 20, 21)
"""pelvis, left_foot, right_foot, head, left_wrist, right_wrist: OmniControl's six joints."""

SKATING_JOINTS: tuple[int, int] = (10, 11)

# Left/right mirror map (used for data augmentation): joint i <-> MIRROR[i].
MIRROR: tuple[int, ...] = tuple(
    JOINT_INDEX[n.replace("left_", "@").replace("right_", "left_").replace("@", "right_")]
    for n in JOINT_NAMES
)

# Slices of the 263-d feature vector (spec §1.1).
ROOT_ROT_VEL = slice(0, 1)
ROOT_LIN_VEL = slice(1, 3)
ROOT_Y = slice(3, 4)
RIC = slice(4, 67)
ROT6D = slice(67, 193)
LOCAL_VEL = slice(193, 259)
FOOT_CONTACT = slice(259, 263)
FEATURE_GROUPS: tuple[tuple[str, slice], ...] = (
    ("root_rot_vel", ROOT_ROT_VEL), ("root_lin_vel", ROOT_LIN_VEL), ("root_y", ROOT_Y),
    ("ric", RIC), ("rot6d", ROT6D), ("local_vel", LOCAL_VEL), ("foot_contact", FOOT_CONTACT),
)
# The legs and the root: what walks (pelvis, hips, knees, ankles, toes).
LOWER_BODY: tuple[int, ...] = (0, 1, 2, 4, 5, 7, 8, 10, 11)


def joint_features(joints: tuple[int, ...], root: bool = True) -> tuple[int, ...]:
    """The indices of the 263-d features that describe ``joints``: their ric positions, 6-D
    rotations and local velocities, the foot contacts of any foot joint, and (``root``) the root's
    4 features."""
    out = list(range(4)) if root else []
    for j in sorted(set(joints)):
        if j > 0:   # the pelvis has no ric / rot6d entry (it is the root)
            out += range(RIC.start + 3 * (j - 1), RIC.start + 3 * j)
            out += range(ROT6D.start + 6 * (j - 1), ROT6D.start + 6 * j)
        out += range(LOCAL_VEL.start + 3 * j, LOCAL_VEL.start + 3 * j + 3)
    for k, j in enumerate((*FOOT_LEFT, *FOOT_RIGHT)):
        if j in joints:
            out.append(FOOT_CONTACT.start + k)
    return tuple(sorted(set(out)))


def joint_index(name_or_index: str | int) -> int:
    """Resolve a joint given by name (``"right_wrist"``) or index (``21``); ValueError otherwise."""
    if isinstance(name_or_index, (int, np.integer)) and not isinstance(name_or_index, bool):
        if 0 <= int(name_or_index) < NUM_JOINTS:
            return int(name_or_index)
        raise ValueError(f"joint index {name_or_index} is out of range 0..{NUM_JOINTS - 1}")
    if isinstance(name_or_index, str):
        key = name_or_index.strip().lower().replace(" ", "_").replace("-", "_")
        if key.isdigit():
            return joint_index(int(key))
        if key in JOINT_INDEX:
            return JOINT_INDEX[key]
        raise ValueError(f"unknown joint {name_or_index!r}; expected one of {', '.join(JOINT_NAMES)}")
    raise ValueError(f"joint must be a name or an index, got {type(name_or_index).__name__}")
