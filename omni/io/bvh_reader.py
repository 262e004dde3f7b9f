"""BVH reading: parse any hierarchy (``read_bvh``) and run forward kinematics (``Bvh``).

``read_bvh`` accepts 3- or 6-channel joints (or any subset of position channels), any rotation
order per joint, End Sites, plain text or gzip, and raises ``ValueError`` naming the file and
line of anything malformed. Its work is bounded whatever the file claims: at most
``MAX_BVH_BYTES`` of text (a gzip bomb stops there), ``MAX_BVH_JOINTS`` joints (End Sites
included), ``MAX_BVH_SAMPLES`` frames x joints (what forward kinematics allocates); nothing is sized by
the ``Frames:`` header before the numbers back it, so a header claiming 2e9 frames costs
nothing (benchmarks/fuzz_uploads.py).

Semantics (the standard BVH ones, as Blender / MotionBuilder read them):

* a joint's local rotation is the product of its rotation channels in the order listed, e.g.
  ``Zrotation Xrotation Yrotation`` -> ``R = Rz @ Rx @ Ry`` (degrees, column vectors);
* a joint's local translation is its OFFSET, with any position channel it has replacing the
  matching OFFSET component (BVH exporters that write 6 channels on every joint store the bone
  vector in the position channels). A few exporters instead write position channels that are
  added to the OFFSET (zero at rest); ``Bvh.relative_positions`` marks such joints (the importer
  detects them, :func:`omni.io.motion_detect.detect_relative_positions`);
* world position ``p_j = p_parent + R_parent_world @ t_j``, ``R_j_world = R_parent_world @ R_j``.
"""
from __future__ import annotations

import gzip
import os
import re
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
MAX_BVH_BYTES: int = 32 * 2**20        # text after gzip; the largest take of ../shared/mocap has 2.4 MB
MAX_BVH_JOINTS: int = 1024             # joints and End Sites; rigs with fingers and face have ~200
MAX_BVH_SAMPLES: int = 8_000_000       # frames x joints: forward kinematics holds ~200 bytes each
_FK_CHUNK = 4096                       # frames per forward-kinematics batch (bounds the temporaries)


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
        relative_positions: (J,) bool, True where the position channels are added to the
            OFFSET instead of replacing it (default: all False, the standard reading).
    """

    joint_names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    is_end_site: np.ndarray
    frame_time: float
    motion: np.ndarray
    path: str = ""
    relative_positions: np.ndarray | None = None
    channel_start: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        sizes = np.array([len(c) for c in self.channels], dtype=np.int64)
        self.channel_start = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        if self.relative_positions is None:
            self.relative_positions = np.zeros(len(self.joint_names), dtype=bool)

    def children(self, j: int) -> list[int]:
        """Indices of the direct children of joint ``j`` (End Sites included)."""
        return [int(c) for c in np.flatnonzero(self.parents == j)]

    def rest_pose(self) -> np.ndarray:
        """(J, 3) joint positions with every rotation zero and the OFFSETs as translations."""
        pos = np.zeros((self.num_joints, 3))
        for j, parent in enumerate(self.parents):
            pos[j] = self.offsets[j] if parent < 0 else pos[parent] + self.offsets[j]
        return pos

    def forward_kinematics(self, frames: np.ndarray | None = None) -> np.ndarray:
        """World positions of every joint (End Sites included), in file units.

        Args:
            frames: optional (K,) frame indices to evaluate (default: every frame).

        Returns:
            (F, J, 3) float64 (F = K when ``frames`` is given).
        """
        motion = self.motion if frames is None else self.motion[np.asarray(frames, dtype=np.int64)]
        if len(motion) <= _FK_CHUNK:
            return _forward_kinematics(self, motion)
        out = np.empty((len(motion), self.num_joints, 3))
        for i in range(0, len(motion), _FK_CHUNK):
            out[i:i + _FK_CHUNK] = _forward_kinematics(self, motion[i:i + _FK_CHUNK])
        return out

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


def _forward_kinematics(bvh: Bvh, motion: np.ndarray) -> np.ndarray:
    """(F, C) channel values -> (F, J, 3) world positions (see the module docstring)."""
    n_frames = motion.shape[0]
    world_rot = np.empty((bvh.num_joints, n_frames, 3, 3))
    world_pos = np.empty((bvh.num_joints, n_frames, 3))
    for j, (parent, chans) in enumerate(zip(bvh.parents, bvh.channels)):
        start = int(bvh.channel_start[j])
        local_t = np.broadcast_to(bvh.offsets[j], (n_frames, 3)).copy()
        local_r = None
        for k, name in enumerate(chans):
            key = name.lower()
            column = motion[:, start + k]
            if key in _POS_AXES:
                axis = _POS_AXES[key]
                local_t[:, axis] = column + bvh.offsets[j, axis] if bvh.relative_positions[j] else column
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
    """The file's text (gzip detected by its magic bytes, not the suffix, so a mis-named file
    still reads), at most ``MAX_BVH_BYTES`` of it: reading stops there, so a small gzip bomb
    never inflates in memory."""
    if not path.is_file():
        raise ValueError(f"{path}: BVH file not found")
    with open(path, "rb") as fh:
        magic = fh.read(2)
    packed = magic == b"\x1f\x8b"
    too_large = f"{path}: more than {MAX_BVH_BYTES // 2**20} MB of BVH text{' once decompressed' * packed}: too large to import"
    try:
        if not packed:
            if path.stat().st_size > MAX_BVH_BYTES:
                raise ValueError(too_large)
            raw = path.read_bytes()
        else:
            chunks, total = [], 0
            with gzip.open(path, "rb") as fh:
                while chunk := fh.read(2**20):       # chunked: read(n) would reserve n bytes up front
                    total += len(chunk)
                    if total > MAX_BVH_BYTES:
                        raise ValueError(too_large)
                    chunks.append(chunk)
            raw = b"".join(chunks)
    except (OSError, EOFError) as exc:
        raise ValueError(f"{path}: cannot read BVH file ({exc})") from exc
    return raw.decode("utf-8", errors="replace")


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
    if n_channels == 0:
        raise ValueError(f"{path}: the HIERARCHY declares no CHANNELS: there is no motion to read")
    motion, frame_time = _parse_motion(path, text[match.end():], motion_line0, n_channels, len(joints))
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
                raise ValueError(f"{where}: duplicate joint name {name[:80]!r}")
            if len(joints) >= MAX_BVH_JOINTS:
                raise ValueError(f"{where}: more than {MAX_BVH_JOINTS} joints (End Sites included): not a body rig")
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


def _parse_motion(path: Path, block: str, motion_line: int, n_channels: int, n_joints: int
                  ) -> tuple[np.ndarray, float]:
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
    # Only now is the Frames: header backed by numbers (nothing above is sized by it, so a header
    # claiming 2e9 frames costs nothing); forward kinematics will hold frames x joints samples.
    if n_frames * n_joints > MAX_BVH_SAMPLES:
        raise ValueError(f"{path}: {n_frames:,} frames x {n_joints} joints is more than {MAX_BVH_SAMPLES:,}: "
                         "cut the take into shorter files")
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
