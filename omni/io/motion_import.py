"""Import a user's motion as the 22 SMPL joints (metres, y up, 20 fps) and say what was detected.

    m = load_motion("take.bvh")          # or joints .npy (T, 22, 3), or 263-d features .npy (T, 263)
    m.joints                            # (T, 22, 3) float32
    print(m.report.summary())           # joint map and why, units, up axis, fps, T-pose, floor...

BVH: the joint map is chosen by :func:`omni.io.skeleton_map.resolve_joint_map` (built-in naming
conventions, then a topology fallback; ``joint_map=`` overrides), then the up axis
(:func:`omni.io.motion_detect.detect_up_axis`), a leading T-pose (dropped), the units
(from the body's height), the frame rate (resampled to ``fps``) and the floor (levelled; the
lowest foot point at y = 0) are detected and reported. A BVH we exported (our 22 joint names,
metres, 20 fps) keeps its coordinates exactly, so export -> import is the identity (< 1 cm).

``.npy``: HumanML3D joints ``(T, 22, 3)`` (also ``(N, T, 22, 3)`` as our studio saves, pick
``sample=``, and MDM's ``(22, 3, T)``), or un-normalised 263-d features ``(T, 263)``; their up
axis and units are checked too, their frame rate is ``src_fps`` (default 20).

Every problem raises ``ValueError`` naming the file and what is wrong.
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from omni.io.bvh_maps import JointSpec
from omni.io.bvh_reader import read_bvh
from omni.io.motion_detect import (FEET, STATURE_RANGE, UpAxis, detect_relative_positions, detect_unit_scale,
                                   detect_up_axis, estimate_stature, floor_rotation, leading_tpose, resample,
                                   up_axis)
from omni.io.rig_recipe import calibration_frames
from omni.io.skeleton_map import resolve_joint_map
from omni.motion import skeleton as sk

FLOOR_MODES = ("auto", "lowest_foot", "keep")
MAX_IMPORT_FRAMES: int = 72_000       # frames after resampling: an hour at 20 fps (~40 MB of joints)
MAX_POSITION_M: float = 1e5           # metres from the origin: beyond is an overflow, not a motion
BVH_MAGIC = ("HIERARCHY",)


@dataclass(frozen=True)
class ImportReport:
    """What an import found and did; ``summary()`` for people, ``to_dict()`` for JSON."""
    source: str
    format: str                       # "bvh" | "joints_npy" | "features_npy"
    frames_in: int
    fps_in: float
    frames: int
    fps: float
    joint_map: str                    # convention name, "topology", "custom", or the .npy layout
    joint_map_reason: str
    mapping: dict[str, JointSpec] | None
    units: str
    scale: float                      # metres per file unit
    height_m: float                   # estimated stature after scaling
    up_axis: str
    up_axis_detected: bool
    up_confidence: float
    tpose_frames: int                 # leading frames dropped
    tpose_kind: str                   # "", "t-pose", "a-pose"
    floor: str                        # what was done to the floor
    start_xz: tuple[float, float]     # pelvis x, z at the first frame (metres)
    root_offset: tuple[float, float, float] | None = None
    notes: tuple[str, ...] = ()
    details: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["start_xz"], d["notes"] = list(self.start_xz), list(self.notes)
        d["root_offset"] = None if self.root_offset is None else list(self.root_offset)
        return d

    def summary(self) -> str:
        lines = [f"{Path(self.source).name}: {self.format}, {self.frames_in} frames at {self.fps_in:g} fps "
                 f"-> {self.frames} frames at {self.fps:g} fps ({(self.frames - 1) / self.fps:.2f} s)",
                 f"joint map: {self.joint_map} ({self.joint_map_reason})",
                 f"units: {self.units} ({self.scale:g} m per unit; body height {self.height_m:.2f} m)",
                 f"up axis: {self.up_axis} ({'detected, ' if self.up_axis_detected else 'given, '}"
                 f"confidence {self.up_confidence:.2f}){'' if self.up_axis == '+y' else ' -> rotated to +y'}",
                 f"leading calibration pose: {f'{self.tpose_frames} frames dropped ({self.tpose_kind})' if self.tpose_frames else 'none'}",
                 f"floor: {self.floor}; start position x={self.start_xz[0]:.2f} m, z={self.start_xz[1]:.2f} m"]
        if self.root_offset is not None and any(self.root_offset):
            lines.append("root OFFSET: (" + ", ".join(f"{v:g}" for v in self.root_offset) + ") file units")
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


@dataclass(frozen=True)
class ImportedMotion:
    """joints (T, 22, 3) float32 metres, y up, at ``fps``; ``report`` says how they were made."""
    joints: np.ndarray
    fps: float
    report: ImportReport

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.fps


def _check_number(value: Any, name: str, allow_none: bool = True) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive number{' or None' if allow_none else ''}, got {value!r}")


def snap_fps(fps: float) -> float:
    """A frame rate from a rounded ``Frame Time`` (0.0333333 s -> 30.000003 fps) snapped to the
    whole number it stands for (within 0.01 %); others unchanged (29.97 stays 29.97)."""
    whole = round(fps)
    return float(whole) if whole > 0 and abs(fps - whole) <= 1e-4 * whole else float(fps)


def _sniff(path: Path) -> str:
    """'bvh' or 'npy' from the content (gzip is opened), else from the suffix."""
    import gzip

    if not path.is_file():
        raise ValueError(f"{path}: motion file not found")
    with open(path, "rb") as fh:
        head = fh.read(64)
    if head.startswith(b"\x93NUMPY"):
        return "npy"
    if head[:2] == b"\x1f\x8b":
        try:
            with gzip.open(path, "rb") as fh:
                head = fh.read(64)
        except (OSError, EOFError) as exc:
            raise ValueError(f"{path}: cannot read gzip file ({exc})") from exc
    if head.lstrip().upper().startswith(b"HIERARCHY"):
        return "bvh"
    suffixes = "".join(path.suffixes).lower()
    if suffixes.endswith((".bvh", ".bvh.gz")):
        return "bvh"   # read_bvh names the problem (e.g. no HIERARCHY section)
    raise ValueError(f"{path}: not a motion file we read: expected a BVH (.bvh, .bvh.gz) or a NumPy .npy "
                     f"(joints (T, 22, 3) or 263-d features (T, 263))")


def _finish(joints: np.ndarray, src_fps: float, fps: float | None, where: str, *, up: str | None,
            scale: float | None, default_unit: str | None, trim: bool, floor: str, ours: bool
            ) -> tuple[np.ndarray, dict[str, Any]]:
    """Shared tail of every import: up axis, T-pose, units, resampling, floor. (F, 22, 3) -> (T, 22, 3)."""
    axis: UpAxis = up_axis(up) if up is not None else detect_up_axis(joints, where)
    joints = axis.apply(joints)
    drop, kind = leading_tpose(joints, src_fps, where) if trim else (0, "")
    joints = joints[drop:]
    unit_note = None
    if scale is None:
        scale, unit = detect_unit_scale(joints, where)
        if default_unit is not None and unit != default_unit:
            unit_note = (f"the format is in {default_unit} but the body would be {estimate_stature(joints):.3g} "
                         f"{default_unit} tall: read as {unit}")
    else:
        unit = "given"
        metres = estimate_stature(joints) * scale
        if not STATURE_RANGE[0] <= metres <= STATURE_RANGE[1]:
            raise ValueError(f"{where}: scale={scale} makes the body {metres:.3g} m tall, not a human height")
    height = estimate_stature(joints) * scale
    joints = joints * scale
    # Huge OFFSETs or channel values overflow forward kinematics, or the float32 result.
    bad = ~np.isfinite(joints).all(axis=(1, 2)) | (np.abs(joints) > MAX_POSITION_M).any(axis=(1, 2))
    if bad.any():
        raise ValueError(f"{where}: joint positions overflow or leave ±{MAX_POSITION_M:g} m at frame "
                         f"{int(np.flatnonzero(bad)[0])} (absurd OFFSET or channel values)")
    out_fps = src_fps if fps is None else float(fps)
    if fps is not None:
        frames_out = (len(joints) - 1) * out_fps / src_fps + 1
        if frames_out > MAX_IMPORT_FRAMES:   # before resample allocates them
            raise ValueError(f"{where}: {len(joints)} frames at {src_fps:.6g} fps resampled to {out_fps:g} fps are "
                             f"{frames_out:,.0f} frames, more than {MAX_IMPORT_FRAMES:,}: check the frame rate "
                             "(the BVH's Frame Time or fps=)")
        joints = resample(joints, src_fps, out_fps)
    if len(joints) < 2:
        raise ValueError(f"{where}: fewer than 2 frames after resampling to {out_fps:g} fps")
    if floor == "keep" or (floor == "auto" and ours):
        floor_note = "kept as in the file" + (" (our own export: already in the model's frame)" if ours else "")
    else:
        rot = floor_rotation(joints, out_fps)
        tilt = ""
        if rot is not None:
            pivot = joints[:, 0].mean(axis=0)
            joints = (joints - pivot) @ rot.T + pivot
            tilt = f"levelled (the capture floor was tilted by {np.degrees(np.arccos(np.clip(rot[1, 1], -1, 1))):.2f}°); "
        shift = float(joints[:, list(FEET), 1].min())
        joints = joints.copy()
        joints[..., 1] -= shift
        floor_note = f"{tilt}lowest foot point moved to y = 0 (by {-shift:+.3f} m)"
    return joints, {"up": axis, "tpose": (drop, kind), "scale": float(scale), "unit": unit,
                    "height": float(height), "fps": out_fps, "floor": floor_note, "unit_note": unit_note}


def _report(source: str, fmt: str, frames_in: int, fps_in: float, joints: np.ndarray, info: dict[str, Any],
            joint_map: str, reason: str, mapping: dict | None, root_offset=None, notes=(), details=None
            ) -> ImportReport:
    up: UpAxis = info["up"]
    return ImportReport(
        source=source, format=fmt, frames_in=frames_in, fps_in=round(float(fps_in), 6), frames=len(joints),
        fps=info["fps"], joint_map=joint_map, joint_map_reason=reason, mapping=mapping, units=info["unit"],
        scale=info["scale"], height_m=round(info["height"], 4), up_axis=up.axis, up_axis_detected=up.detected,
        up_confidence=round(up.confidence, 3), tpose_frames=info["tpose"][0], tpose_kind=info["tpose"][1],
        floor=info["floor"], start_xz=(round(float(joints[0, 0, 0]), 4), round(float(joints[0, 0, 2]), 4)),
        root_offset=root_offset, notes=tuple(notes) + ((info["unit_note"],) if info["unit_note"] else ()),
        details=details or {})


def import_bvh(path: str | os.PathLike, joint_map: Mapping[str, JointSpec] | str | os.PathLike | None = None,
               fps: float | None = 20, *, scale: float | None = None, up_axis: str | None = None,
               trim_tpose: bool | None = None, floor: str = "auto") -> ImportedMotion:
    """A BVH take as the 22 SMPL joints, with its :class:`ImportReport`.

    Args:
        path: ``.bvh`` or ``.bvh.gz``.
        joint_map: None (auto), a dict / JSON path in the :mod:`omni.io.bvh_maps` format, or a
            built-in convention name (``"mixamo"``, ``"cmu_asf"``, ... or ``"topology"``).
        fps: output frame rate (None keeps the file's).
        scale: metres per file unit (None: from the body's height).
        up_axis: ``"y"``, ``"z"``, ``"-z"``... (None: detected).
        trim_tpose: drop a leading calibration pose (None: yes, except for our own exports).
        floor: ``"auto"`` (level it and put the lowest foot at y = 0, except for our own
            exports), ``"lowest_foot"`` (always), ``"keep"``.
    """
    _check_number(fps, "fps")
    _check_number(scale, "scale")
    if floor not in FLOOR_MODES:
        raise ValueError(f"floor must be one of {', '.join(FLOOR_MODES)}, got {floor!r}")
    bvh = read_bvh(path)
    where = bvh.path
    if bvh.num_frames < 2:
        raise ValueError(f"{where}: a motion needs at least 2 frames, the file has {bvh.num_frames}")
    notes = []
    relative = detect_relative_positions(bvh)
    if relative:
        bvh.relative_positions[relative] = True
        notes.append(f"position channels of {', '.join(bvh.joint_names[j] for j in relative)} are ~0 while their "
                     "OFFSET is not: read as offsets added to the OFFSET")
    choice = resolve_joint_map(bvh, joint_map, bvh.forward_kinematics(calibration_frames(bvh)))
    joints = np.einsum("ij,fjc->fic", choice.weights, bvh.forward_kinematics())
    real = {n for n, end in zip(bvh.joint_names, bvh.is_end_site) if not end}
    ours = choice.name == "smplx" and real == set(sk.JOINT_NAMES)
    # Resample with the file's exact rate (the dataset's bits stay as they were); report it snapped.
    joints, info = _finish(joints, bvh.fps, fps, where, up=up_axis, scale=scale, default_unit=None,
                           trim=(not ours) if trim_tpose is None else bool(trim_tpose), floor=floor, ours=ours)
    root = int(np.flatnonzero(bvh.parents < 0)[0])
    offset = tuple(float(v) for v in bvh.offsets[root])
    if any(offset):
        has_pos = any(c.endswith("position") for c in bvh.channels[root])
        notes.append(f"the root {bvh.joint_names[root]!r} has a non-zero OFFSET "
                     + ("(its position channels give the absolute position, so it is not added)" if has_pos
                        else "(no position channels: it is the root's position)"))
    if ours:
        notes.append("written by OmniControl Studio (our 22 joint names): coordinates kept")
    info["fps"] = snap_fps(info["fps"])
    return ImportedMotion(joints.astype(np.float32), info["fps"], _report(
        where, "bvh", bvh.num_frames, snap_fps(bvh.fps), joints, info, choice.name, choice.reason, choice.mapping,
        root_offset=offset, notes=notes, details=choice.details))


def _npy_layout(arr: np.ndarray, where: str, sample: int) -> tuple[np.ndarray, str, str]:
    """(array, format, layout note) for the shapes we accept."""
    shape = tuple(arr.shape)
    if arr.ndim == 4 and shape[2:] == (sk.NUM_JOINTS, 3):
        if not 0 <= sample < shape[0]:
            raise ValueError(f"{where}: sample={sample} is outside 0..{shape[0] - 1} (the file holds {shape[0]} motions)")
        return arr[sample], "joints_npy", f"sample {sample} of {shape[0]} motions (N, T, 22, 3)"
    if arr.ndim == 3 and shape[1:] == (sk.NUM_JOINTS, 3):
        return arr, "joints_npy", "joints (T, 22, 3)"
    if arr.ndim == 3 and shape[:2] == (sk.NUM_JOINTS, 3):
        return np.moveaxis(arr, 2, 0), "joints_npy", "MDM layout (22, 3, T), transposed"
    if arr.ndim == 2 and shape[1] == sk.FEATURE_DIM:
        return arr, "features_npy", "HumanML3D 263-d features (T, 263)"
    raise ValueError(f"{where}: expected joints (T, 22, 3) or 263-d features (T, 263), got an array of shape {shape}")


def _read_npy(path: Path, where: str) -> np.ndarray:
    """A plain numeric array from a .npy file. The header is read and checked first (version,
    dtype, and a shape the file's bytes can hold), so a crafted header neither unpickles
    anything nor allocates what it claims."""
    from numpy.lib import format as npy_format

    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            version = npy_format.read_magic(fh)
            if version not in ((1, 0), (2, 0)):
                raise ValueError(f"version {version[0]}.{version[1]} is not supported")
            read_header = npy_format.read_array_header_1_0 if version == (1, 0) else npy_format.read_array_header_2_0
            shape, _, dtype = read_header(fh)
            data_bytes = size - fh.tell()
    except OSError as exc:
        raise ValueError(f"{where}: cannot read .npy ({exc.strerror or exc})") from None
    except Exception as exc:  # noqa: BLE001 - numpy's header parser raises ValueError, TokenError, SyntaxError...
        raise ValueError(f"{where}: not a valid .npy file ({type(exc).__name__}: {str(exc)[:120]})") from None
    if dtype.hasobject:
        raise ValueError(f"{where}: not a plain numeric .npy (an object array, which needs pickle: never loaded)")
    if not np.issubdtype(dtype, np.number):
        raise ValueError(f"{where}: expected a numeric array, got dtype {dtype}")
    if int(np.prod(shape, dtype=object)) * dtype.itemsize > data_bytes:
        raise ValueError(f"{where}: the header says shape {shape} of {dtype} but the file holds only "
                         f"{data_bytes:,} bytes of data (truncated?)")
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, EOFError, ValueError) as exc:
        raise ValueError(f"{where}: cannot read .npy ({str(exc)[:120]})") from None


def import_npy(path: str | os.PathLike, fps: float | None = 20, *, src_fps: float = sk.FPS, sample: int = 0,
               scale: float | None = None, up_axis: str | None = None, floor: str = "auto") -> ImportedMotion:
    """A NumPy motion (joints or 263-d features, see the module docstring) with its report.

    Features must be un-normalised (as HumanML3D's ``new_joint_vecs`` or our pipeline's
    ``GenerationResult.features``); normalised ones decode to a body of the wrong size and are
    refused. The floor is kept unless ``floor="lowest_foot"``.
    """
    _check_number(fps, "fps")
    _check_number(src_fps, "src_fps", allow_none=False)
    _check_number(scale, "scale")
    if floor not in FLOOR_MODES:
        raise ValueError(f"floor must be one of {', '.join(FLOOR_MODES)}, got {floor!r}")
    where = str(path)
    arr = _read_npy(Path(path), where)
    data, fmt, layout = _npy_layout(arr, where, sample)
    data = np.asarray(data, dtype=np.float64)
    if len(data) < 2:
        raise ValueError(f"{where}: a motion needs at least 2 frames, the file has {len(data)}")
    if not np.isfinite(data).all():
        t = int(np.argwhere(~np.isfinite(data))[0, 0])
        raise ValueError(f"{where}: NaN or inf at frame {t}")
    notes = []
    if fmt == "features_npy":
        from omni.motion.representation import features_to_joints

        joints = features_to_joints(data)
        femur = np.linalg.norm(joints[:, sk.JOINT_INDEX["left_hip"]] - joints[:, sk.JOINT_INDEX["left_knee"]], axis=-1)
        if not (0.3 <= np.median(femur) <= 0.55 and femur.std() < 0.05):
            raise ValueError(f"{where}: these 263-d features do not decode to a human skeleton (thigh "
                             f"{np.median(femur):.3g} ± {femur.std():.2g} m): are they normalised? De-normalise "
                             "with Mean.npy / Std.npy (x * Std + Mean) before importing")
        notes.append("decoded with features_to_joints (HumanML3D recover_from_ric)")
    else:
        joints = data
    joints, info = _finish(joints, float(src_fps), fps, where, up=up_axis, scale=scale, default_unit="m",
                           trim=False, floor="keep" if floor == "auto" else floor, ours=False)
    return ImportedMotion(joints.astype(np.float32), info["fps"], _report(
        where, fmt, len(data), src_fps, joints, info, fmt, layout, None,
        notes=[f"no frame rate in a .npy: {src_fps:g} fps assumed (src_fps=)"] + notes))


def load_motion(path: str | os.PathLike, **options: Any) -> ImportedMotion:
    """Import a BVH (:func:`import_bvh`) or a .npy (:func:`import_npy`), told apart by content."""
    p = Path(path)
    kind = _sniff(p)
    allowed = ({"joint_map", "fps", "scale", "up_axis", "trim_tpose", "floor"} if kind == "bvh"
               else {"fps", "src_fps", "sample", "scale", "up_axis", "floor"})
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise ValueError(f"{p}: option {unknown[0]!r} does not apply to a {kind} file; options: {', '.join(sorted(allowed))}")
    return import_bvh(p, **options) if kind == "bvh" else import_npy(p, **options)


def load_bvh_joints(path: str | os.PathLike, joint_map: Mapping[str, JointSpec] | str | os.PathLike | None = None,
                    fps: float | None = 20, *, scale: float | None = None) -> np.ndarray:
    """World positions of the 22 SMPL joints from a BVH take, ready for ``joints_to_features``.

    The array of :func:`import_bvh` (the dataset builder's entry point): (T, 22, 3) float32,
    metres, y up, the floor levelled and at y = 0 (the lowest foot/toe point over the take),
    a leading T-pose (CMU's, and the converter's blend out of it) dropped.
    """
    return import_bvh(path, joint_map, fps, scale=scale).joints
