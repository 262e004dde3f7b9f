"""BVH motion files: parse any hierarchy, forward kinematics, and write 22-joint motions.

``read_bvh`` accepts 3- or 6-channel joints (or any subset of position channels), any rotation
order per joint, End Sites, plain text or gzip. ``write_bvh`` exports a HumanML3D 22-joint motion
so that Blender (or any BVH reader) reproduces the joint positions. Retargeting real mocap onto
the 22 SMPL joints (``load_bvh_joints``, re-exported here) lives in :mod:`omni.io.bvh_maps`.

Semantics (the standard BVH ones, as Blender / MotionBuilder read them):

* a joint's local rotation is the product of its rotation channels in the order listed, e.g.
  ``Zrotation Xrotation Yrotation`` -> ``R = Rz @ Rx @ Ry`` (degrees, column vectors);
* a joint's local translation is its OFFSET, with any position channel it has replacing the
  matching OFFSET component (BVH exporters that write 6 channels on every joint store the bone
  vector in the position channels);
* world position ``p_j = p_parent + R_parent_world @ t_j``, ``R_j_world = R_parent_world @ R_j``.
"""
from __future__ import annotations

import gzip
import os
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_POS_AXES = {"xposition": 0, "yposition": 1, "zposition": 2}
_ROT_AXES = {"xrotation": 0, "yrotation": 1, "zrotation": 2}
_CHANNEL_CANON = {
    "xposition": "Xposition", "yposition": "Yposition", "zposition": "Zposition",
    "xrotation": "Xrotation", "yrotation": "Yrotation", "zrotation": "Zrotation",
}
END_SITE_SUFFIX = "_End"


@dataclass
class Bvh:
    """A parsed BVH file.

    Joints are listed in file order (every parent precedes its children); End Sites are
    included as channel-less joints named ``<parent>_End`` with ``is_end_site`` set, so forward
    kinematics also gives the tips of leaf bones (e.g. the toes of a skeleton without toe joints).

    Attributes:
        joint_names: J names.
        parents: (J,) int, -1 for the root.
        offsets: (J, 3) float64 OFFSET of each joint in its parent's frame (file units).
        channels: J tuples of canonical channel names (``"Xposition"``, ``"Zrotation"``...).
        is_end_site: (J,) bool.
        frame_time: seconds per frame.
        motion: (F, C) float64, C = total number of channels, columns in file order.
        path: the file it came from ("" when built in memory).
    """

    joint_names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    is_end_site: np.ndarray
    frame_time: float
    motion: np.ndarray
    path: str = ""
    channel_start: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        sizes = np.array([len(c) for c in self.channels], dtype=np.int64)
        self.channel_start = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def joint_index(self, name: str) -> int:
        """Index of joint ``name``; ValueError listing the available joints otherwise."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ValueError(
                f"{self.path or 'BVH'}: unknown joint {name!r}; available joints: "
                f"{', '.join(self.joint_names)}"
            ) from None

    def forward_kinematics(self) -> np.ndarray:
        """World positions of every joint (End Sites included), in file units.

        Returns:
            (F, J, 3) float64.
        """
        n_frames = self.num_frames
        world_rot = np.empty((self.num_joints, n_frames, 3, 3))
        world_pos = np.empty((self.num_joints, n_frames, 3))
        for j, (parent, chans) in enumerate(zip(self.parents, self.channels)):
            start = int(self.channel_start[j])
            local_t = np.broadcast_to(self.offsets[j], (n_frames, 3)).copy()
            local_r = None
            for k, name in enumerate(chans):
                key = name.lower()
                column = self.motion[:, start + k]
                if key in _POS_AXES:
                    local_t[:, _POS_AXES[key]] = column
                else:
                    axis_rot = _axis_rotation(_ROT_AXES[key], np.deg2rad(column))
                    local_r = axis_rot if local_r is None else local_r @ axis_rot
            if local_r is None:
                local_r = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
            if parent < 0:
                world_pos[j] = local_t
                world_rot[j] = local_r
            else:
                world_pos[j] = world_pos[parent] + np.einsum("fab,fb->fa", world_rot[parent], local_t)
                world_rot[j] = world_rot[parent] @ local_r
        return world_pos.transpose(1, 0, 2)


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """(F,) radians about x/y/z (0/1/2) -> (F, 3, 3) rotation matrices (right-handed)."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    out[:, axis, axis] = 1.0
    i, k = [(1, 2), (2, 0), (0, 1)][axis]
    out[:, i, i] = c
    out[:, k, k] = c
    out[:, i, k] = -s
    out[:, k, i] = s
    return out


# --------------------------------------------------------------------------------------------
# reading


def _read_text(path: Path) -> str:
    if not path.is_file():
        raise ValueError(f"{path}: BVH file not found")
    with open(path, "rb") as fh:
        magic = fh.read(2)
    try:
        # Detect gzip by its magic bytes, not the suffix, so a mis-named file still reads.
        if magic == b"\x1f\x8b":
            with gzip.open(path, "rt", encoding="utf-8", errors="replace") as fh:
                return fh.read()
        return path.read_text(encoding="utf-8", errors="replace")
    except (OSError, EOFError) as exc:
        raise ValueError(f"{path}: cannot read BVH file ({exc})") from exc


def read_bvh(path: str | os.PathLike) -> Bvh:
    """Parse a BVH file (``.bvh`` or gzip-compressed ``.bvh.gz``).

    Raises:
        ValueError: naming the file and line for a missing or malformed HIERARCHY / MOTION
            section, unknown channel names, non-numeric or non-finite values, a frame line whose
            number count differs from the channel count, fewer (or more) frames than the
            ``Frames:`` header says, or zero frames.
    """
    path = Path(path)
    text = _read_text(path)
    match = re.search(r"^\s*MOTION\s*$", text, flags=re.MULTILINE)
    if match is None:
        raise ValueError(f"{path}: no MOTION section (file truncated or not a BVH file)")
    header_lines = text[: match.start()].split("\n")
    joints = _parse_hierarchy(path, header_lines)
    motion_line0 = text.count("\n", 0, match.end()) + 1  # 1-based line number of the MOTION keyword
    n_channels = sum(len(j["channels"]) for j in joints)
    motion, frame_time = _parse_motion(path, text[match.end():], motion_line0, n_channels)
    return Bvh(
        joint_names=[j["name"] for j in joints],
        parents=np.array([j["parent"] for j in joints], dtype=np.int64),
        offsets=np.array([j["offset"] for j in joints], dtype=np.float64).reshape(-1, 3),
        channels=[tuple(j["channels"]) for j in joints],
        is_end_site=np.array([j["end"] for j in joints], dtype=bool),
        frame_time=frame_time,
        motion=motion,
        path=str(path),
    )


def _parse_hierarchy(path: Path, lines: list[str]) -> list[dict]:
    """Parse the HIERARCHY block (a few hundred lines: a plain loop is fine here)."""
    joints: list[dict] = []
    stack: list[int] = []  # indices of the open joints
    pending: dict | None = None  # joint declared, waiting for its "{"
    seen_hierarchy = False
    names: set[str] = set()
    for lineno, raw in enumerate(lines, start=1):
        tokens = raw.split()
        if not tokens:
            continue
        where = f"{path}:{lineno}"
        key = tokens[0].upper()
        if key == "HIERARCHY":
            seen_hierarchy = True
        elif key in ("ROOT", "JOINT") or (key == "END" and len(tokens) > 1 and tokens[1].upper() == "SITE"):
            if not seen_hierarchy:
                raise ValueError(f"{where}: {tokens[0]} before the HIERARCHY keyword")
            if pending is not None:
                raise ValueError(f"{where}: expected '{{' after {pending['name']!r}")
            is_end = key == "END"
            if key == "ROOT" and (stack or joints):
                if stack:
                    raise ValueError(f"{where}: ROOT inside another joint")
                raise ValueError(f"{where}: more than one ROOT is not supported")
            if key == "JOINT" and not stack:
                raise ValueError(f"{where}: JOINT outside any ROOT")
            if is_end:
                if not stack:
                    raise ValueError(f"{where}: End Site outside any joint")
                name = joints[stack[-1]]["name"] + END_SITE_SUFFIX
            else:
                if len(tokens) < 2:
                    raise ValueError(f"{where}: {tokens[0]} without a name")
                name = " ".join(tokens[1:])
            if name in names:
                raise ValueError(f"{where}: duplicate joint name {name!r}")
            names.add(name)
            pending = {"name": name, "parent": stack[-1] if stack else -1, "offset": None,
                       "channels": [], "end": is_end, "line": lineno}
        elif key == "{":
            if pending is None:
                raise ValueError(f"{where}: unexpected '{{'")
            joints.append(pending)
            stack.append(len(joints) - 1)
            pending = None
        elif key == "}":
            if not stack:
                raise ValueError(f"{where}: unbalanced '}}'")
            joint = joints[stack.pop()]
            if joint["offset"] is None:
                raise ValueError(f"{where}: joint {joint['name']!r} has no OFFSET")
        elif key == "OFFSET":
            if not stack:
                raise ValueError(f"{where}: OFFSET outside any joint")
            joint = joints[stack[-1]]
            if len(tokens) != 4:
                raise ValueError(f"{where}: OFFSET of {joint['name']!r} needs 3 numbers, got {len(tokens) - 1}")
            joint["offset"] = _numbers(tokens[1:], where, f"OFFSET of {joint['name']!r}")
        elif key == "CHANNELS":
            if not stack:
                raise ValueError(f"{where}: CHANNELS outside any joint")
            joint = joints[stack[-1]]
            if joint["end"]:
                raise ValueError(f"{where}: End Site of {joint['name']!r} cannot have CHANNELS")
            try:
                count = int(tokens[1])
            except (IndexError, ValueError):
                raise ValueError(f"{where}: CHANNELS of {joint['name']!r} needs a count") from None
            chans = tokens[2:]
            if count != len(chans):
                raise ValueError(
                    f"{where}: CHANNELS of {joint['name']!r} says {count} but lists {len(chans)}"
                )
            for ch in chans:
                if ch.lower() not in _CHANNEL_CANON:
                    raise ValueError(f"{where}: joint {joint['name']!r} has unknown channel {ch!r}")
            canon = [_CHANNEL_CANON[c.lower()] for c in chans]
            if len(set(canon)) != len(canon):
                raise ValueError(f"{where}: joint {joint['name']!r} repeats a channel: {' '.join(chans)}")
            joint["channels"] = canon
        else:
            raise ValueError(f"{where}: unexpected {tokens[0]!r} in HIERARCHY")
    if not seen_hierarchy:
        raise ValueError(f"{path}: no HIERARCHY section")
    if pending is not None or stack:
        raise ValueError(f"{path}: HIERARCHY ends inside a joint (unbalanced braces, truncated file)")
    if not joints:
        raise ValueError(f"{path}: HIERARCHY declares no joints")
    return joints


def _numbers(tokens: list[str], where: str, what: str) -> list[float]:
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        raise ValueError(f"{where}: {what} is not numeric: {' '.join(tokens)!r}") from None
    if not all(np.isfinite(values)):
        raise ValueError(f"{where}: {what} contains NaN or inf: {' '.join(tokens)!r}")
    return values


def _parse_motion(path: Path, block: str, motion_line: int, n_channels: int) -> tuple[np.ndarray, float]:
    """Parse ``Frames:``, ``Frame Time:`` and the numbers; returns ((F, C) float64, frame_time)."""
    lines = block.split("\n")
    # lines[0] is the remainder of the MOTION line itself; headers follow.
    idx, n_frames, frame_time = 1, None, None
    while idx < len(lines) and (n_frames is None or frame_time is None):
        stripped = lines[idx].strip()
        where = f"{path}:{motion_line + idx}"
        idx += 1
        if not stripped:
            continue
        low = stripped.lower()
        if low.startswith("frames:"):
            try:
                n_frames = int(stripped.split(":", 1)[1])
            except ValueError:
                raise ValueError(f"{where}: bad 'Frames:' header {stripped!r}") from None
        elif low.startswith("frame time:"):
            try:
                frame_time = float(stripped.split(":", 1)[1])
            except ValueError:
                raise ValueError(f"{where}: bad 'Frame Time:' header {stripped!r}") from None
        else:
            missing = "Frames:" if n_frames is None else "Frame Time:"
            raise ValueError(f"{where}: expected a '{missing}' header, got {stripped[:40]!r}")
    if n_frames is None or frame_time is None:
        raise ValueError(f"{path}: MOTION section lacks the 'Frames:' or 'Frame Time:' header (truncated)")
    if n_frames <= 0:
        raise ValueError(f"{path}: 'Frames: {n_frames}': a motion needs at least one frame")
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise ValueError(f"{path}: 'Frame Time: {frame_time}' must be a positive number of seconds")
    first_data = idx  # index into lines of the first frame line
    data = "\n".join(lines[first_data:])
    try:
        # Fast path: one C-level conversion of the whole block (1,617 files in seconds).
        values = np.array(data.split(), dtype=np.float64)
    except ValueError:
        values = None
    expected = n_frames * n_channels
    if values is None or values.size != expected:
        _diagnose_motion(path, lines, first_data, motion_line, n_channels, n_frames)
        raise ValueError(  # only reachable for an odd layout the diagnosis cannot pin to a line
            f"{path}: MOTION holds {0 if values is None else values.size} numbers, "
            f"expected {n_frames} frames x {n_channels} channels = {expected}"
        )
    if n_channels == 0:
        motion = np.zeros((n_frames, 0))
    else:
        motion = values.reshape(n_frames, n_channels)
    if not np.isfinite(motion).all():
        frame = int(np.argwhere(~np.isfinite(motion))[0, 0])
        raise ValueError(f"{path}: NaN or inf in frame {frame} (near line {_frame_line(lines, first_data, motion_line, frame)})")
    return motion, frame_time


def _frame_line(lines: list[str], first_data: int, motion_line: int, frame: int) -> int:
    count = -1
    for i in range(first_data, len(lines)):
        if lines[i].strip():
            count += 1
            if count == frame:
                return motion_line + i
    return motion_line + len(lines)


def _diagnose_motion(path: Path, lines: list[str], first_data: int, motion_line: int,
                     n_channels: int, n_frames: int) -> None:
    """Slow path, only on malformed files: find the first bad line and raise naming it."""
    frames = 0
    for i in range(first_data, len(lines)):
        tokens = lines[i].split()
        if not tokens:
            continue
        where = f"{path}:{motion_line + i}"
        if frames >= n_frames:
            raise ValueError(f"{where}: more frame lines than 'Frames: {n_frames}' declares")
        try:
            np.array(tokens, dtype=np.float64)
        except ValueError:
            bad = next(t for t in tokens if not _is_float(t))
            raise ValueError(f"{where}: non-numeric value {bad!r} in frame {frames}") from None
        if len(tokens) != n_channels:
            raise ValueError(
                f"{where}: frame {frames} has {len(tokens)} numbers but the HIERARCHY declares "
                f"{n_channels} channels"
            )
        frames += 1
    if frames < n_frames:
        raise ValueError(
            f"{path}: only {frames} frame lines but 'Frames: {n_frames}' (file truncated?)"
        )


def _is_float(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


def load_bvh_joints(path: str | os.PathLike, joint_map=None, fps: float | None = 20, *,
                    scale: float | None = None) -> np.ndarray:
    """(T, 22, 3) SMPL joints in metres from a BVH take; see :func:`omni.io.bvh_maps.load_bvh_joints`."""
    # Imported lazily: bvh_maps builds on this module's parser.
    from omni.io.bvh_maps import load_bvh_joints as _load

    return _load(path, joint_map, fps, scale=scale)


# --------------------------------------------------------------------------------------------
# writing

_WRITE_ORDER = ("Zrotation", "Xrotation", "Yrotation")  # R = Rz @ Rx @ Ry on every joint
_POS_CHANNELS = ("Xposition", "Yposition", "Zposition")
_RIGID_TOL = 5e-5  # metres: below this a bone is reproduced by rotation alone (<= 0.35 mm over 7 bones)


def write_bvh(path: str | os.PathLike, joints: np.ndarray, fps: float = 20) -> Path:
    """Write a 22-joint motion as a BVH file (metres, y up) that Blender imports.

    Joint names come from ``skeleton.JOINT_NAMES``. Offsets: each bone's mean length along its
    rest direction ``skeleton.RAW_OFFSETS``; the children of the two branching joints (pelvis:
    hips + spine1, spine3: neck + collars) get offsets from their actual configuration in the
    branching joint's frame (y along the spine child, x across left -> right child), so that one
    rotation per joint reproduces all of its children. The root has 6 channels, the other
    joints 3 (``Zrotation Xrotation Yrotation``); a joint whose bone is not rigid (its length
    changes over the take, or a branching triplet deforms, by more than 0.05 mm) also gets
    position channels so the round trip stays exact. Leaves end with an End Site. The file is
    written to a temporary file and renamed, so a failure never leaves a half-written file;
    a ``.gz`` suffix writes gzip.

    Args:
        path: output file.
        joints: (T, 22, 3) world positions in metres.
        fps: frames per second (> 0).

    Returns:
        The written path.
    """
    from omni.motion import skeleton as sk  # local import keeps the parser dependency-free

    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"joints must have shape (T, {sk.NUM_JOINTS}, 3), got {joints.shape}")
    if joints.shape[0] < 1:
        raise ValueError("joints has zero frames")
    if not np.isfinite(joints).all():
        t, j = np.argwhere(~np.isfinite(joints).all(-1))[0]
        raise ValueError(f"joints: NaN or inf at frame {t}, joint {sk.JOINT_NAMES[j]}")
    if not (isinstance(fps, (int, float, np.number)) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    offsets, channels, motion, end_sites = _solve_bvh_pose(joints)
    text = _format_bvh(offsets, channels, motion, end_sites, 1.0 / float(fps))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            data = text.encode("utf-8")
            fh.write(gzip.compress(data) if path.suffix == ".gz" else data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _solve_bvh_pose(joints: np.ndarray) -> tuple[np.ndarray, list[tuple[str, ...]], np.ndarray, np.ndarray]:
    """Inverse kinematics for a BVH tree (one rotation per joint moves all its children).

    joints (T, 22, 3) -> offsets (22, 3), channels per joint, motion (T, C) [degrees / metres],
    end-site offsets (22, 3) (zero for non-leaves).
    """
    from omni.motion import skeleton as sk
    from omni.motion.quaternion import qbetween_np, quat_to_matrix_np

    n, parents = len(joints), np.array(sk.PARENTS)
    children = [[c for c in range(sk.NUM_JOINTS) if parents[c] == j] for j in range(sk.NUM_JOINTS)]
    bones = joints - joints[:, np.maximum(parents, 0)]  # (T, 22, 3); row 0 unused
    lengths = np.linalg.norm(bones, axis=-1)
    if (lengths[:, 1:] < 1e-6).any():
        t, j = np.argwhere(lengths[:, 1:] < 1e-6)[0]
        raise ValueError(
            f"joints: {sk.JOINT_NAMES[j + 1]} coincides with its parent "
            f"{sk.JOINT_NAMES[parents[j + 1]]} at frame {t}"
        )
    world = np.zeros((sk.NUM_JOINTS, n, 3, 3))
    local = np.zeros((sk.NUM_JOINTS, n, 3, 3))
    offsets = sk.RAW_OFFSETS * lengths.mean(0)[:, None]
    offsets[0] = 0.0
    for j in range(sk.NUM_JOINTS):  # parents precede children in JOINT_NAMES order
        kids = children[j]
        parent_rot = world[parents[j]] if j > 0 else np.broadcast_to(np.eye(3), (n, 3, 3))
        if len(kids) >= 2:
            world[j] = _branch_frame(bones, kids, sk.RAW_OFFSETS)
            # The children's configuration in this frame, averaged: exact for a rigid triplet.
            for c in kids:
                offsets[c] = np.einsum("tba,tb->ta", world[j], bones[:, c]).mean(0)
        elif len(kids) == 1:
            c = kids[0]
            rest = np.broadcast_to(sk.RAW_OFFSETS[c], (n, 3))
            target = np.einsum("tba,tb->ta", parent_rot, bones[:, c])
            swing = quat_to_matrix_np(qbetween_np(rest, target / lengths[:, c, None]))
            world[j] = parent_rot @ swing
        else:
            world[j] = parent_rot  # leaves: zero local rotation
        local[j] = np.swapaxes(parent_rot, -1, -2) @ world[j]
    # Any bone the rotations + fixed offsets cannot reproduce gets position channels.
    needs_pos = np.zeros(sk.NUM_JOINTS, dtype=bool)
    needs_pos[0] = True
    local_t = np.zeros((n, sk.NUM_JOINTS, 3))
    for c in range(1, sk.NUM_JOINTS):
        local_t[:, c] = np.einsum("tba,tb->ta", world[parents[c]], bones[:, c])
        needs_pos[c] = np.abs(local_t[:, c] - offsets[c]).max() > _RIGID_TOL
    local_t[:, 0] = joints[:, 0]
    channels: list[tuple[str, ...]] = []
    columns: list[np.ndarray] = []
    for j in range(sk.NUM_JOINTS):
        chans = (_POS_CHANNELS if needs_pos[j] else ()) + _WRITE_ORDER
        channels.append(chans)
        if needs_pos[j]:
            columns.append(local_t[:, j])
        columns.append(np.rad2deg(_matrix_to_zxy(local[j])))
    end_sites = np.zeros((sk.NUM_JOINTS, 3))
    for j in range(sk.NUM_JOINTS):
        if not children[j]:
            # The tip of a leaf bone: half its length further along its rest direction.
            end_sites[j] = sk.RAW_OFFSETS[j] * 0.5 * lengths[:, j].mean()
    return offsets, channels, np.concatenate(columns, axis=1), end_sites


def _branch_frame(bones: np.ndarray, kids: list[int], raw: np.ndarray) -> np.ndarray:
    """World rotation (T, 3, 3) of a branching joint: y along the child whose rest direction is
    vertical (spine1 / neck), x along (left child - right child) made orthogonal to y."""
    primary = max(kids, key=lambda c: abs(raw[c, 1]))
    left = max(kids, key=lambda c: raw[c, 0])
    right = min(kids, key=lambda c: raw[c, 0])
    y = bones[:, primary] / np.linalg.norm(bones[:, primary], axis=-1, keepdims=True)
    across = bones[:, left] - bones[:, right]
    x = across - (across * y).sum(-1, keepdims=True) * y
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    if (norm < 1e-9).any():
        raise ValueError("joints: the left and right children of a branching joint are collinear with its spine child")
    x = x / norm
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def _matrix_to_zxy(m: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotation matrices -> (T, 3) radians (z, x, y) with m = Rz(z) @ Rx(x) @ Ry(y)."""
    sx = np.clip(m[:, 2, 1], -1.0, 1.0)
    x = np.arcsin(sx)
    z = np.arctan2(-m[:, 0, 1], m[:, 1, 1])
    y = np.arctan2(-m[:, 2, 0], m[:, 2, 2])
    lock = np.abs(sx) > 1.0 - 1e-9  # gimbal lock (x = ±90°): put all of the yaw into z
    if lock.any():
        y = np.where(lock, 0.0, y)
        z = np.where(lock, np.arctan2(m[:, 1, 0], m[:, 0, 0]), z)
    return np.stack([z, x, y], axis=-1)


def _format_bvh(offsets: np.ndarray, channels: list[tuple[str, ...]], motion: np.ndarray,
                end_sites: np.ndarray, frame_time: float) -> str:
    from omni.motion import skeleton as sk

    children = [[c for c in range(sk.NUM_JOINTS) if sk.PARENTS[c] == j] for j in range(sk.NUM_JOINTS)]
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        out.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {sk.JOINT_NAMES[j]}")
        out.append(f"{pad}{{")
        out.append(f"{pad}  OFFSET {' '.join(f'{v:.6f}' for v in offsets[j])}")
        out.append(f"{pad}  CHANNELS {len(channels[j])} {' '.join(channels[j])}")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            out.extend([f"{pad}  End Site", f"{pad}  {{",
                        f"{pad}    OFFSET {' '.join(f'{v:.6f}' for v in end_sites[j])}", f"{pad}  }}"])
        out.append(f"{pad}}}")

    emit(0, 0)
    out += ["MOTION", f"Frames: {len(motion)}", f"Frame Time: {frame_time:.8f}"]
    # The hierarchy is written depth-first, so reorder the motion columns to match.
    order = _depth_first(children)
    starts = np.concatenate([[0], np.cumsum([len(c) for c in channels])])
    cols = np.concatenate([np.arange(starts[j], starts[j + 1]) for j in order])
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in motion[:, cols])
    return "\n".join(out) + "\n" + body + "\n"


def _depth_first(children: list[list[int]]) -> list[int]:
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order
