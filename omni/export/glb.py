"""Animated GLB (binary glTF 2.0) export of a skeleton motion with its control targets.

Scene layout (all names are stable, tests and the studio rely on them):

- ``OmniControl`` — the scene root node.
- one node per joint, named by ``skeleton.JOINT_NAMES``, nested following ``skeleton.PARENTS``.
  Joint nodes carry only an animated *translation* (the offset from the parent joint; the
  pelvis' is its world position), so the hierarchy is exact without any rotations. Each joint
  node shows a small sphere coloured by body side.
- one bone node per parent→child pair, named ``bone_<parent>__<child>``, directly under the
  root. A bone is a unit cylinder along +Y whose translation (midpoint), rotation (+Y → bone
  direction) and scale ((1, length, 1)) are animated, so it stretches between the joints.
- one marker node per control keyframe, named ``target_<joint>_f<frame>``: a static sphere at
  the target position (free axes take the generated joint's value at that frame), whose scale
  pulses around its keyframe (scale animation) so the viewer sees *when* it applies.
- ``floor``: a quad at y = 0 covering the motion's footprint plus a margin.
- ``scene_<part>`` (optional, ``scene=``): static meshes of a scene (:mod:`omni.scene`), one
  node and material per part, so the motion is shown in its room / doorway / stairs.

Animation duration: the clip has ``T`` keyframes at ``t_i = i / fps``, so it lasts
``(T − 1) / fps`` seconds (the time of the last frame). Materials are PBR metallic-roughness.
The file passes the Khronos glTF validator with no errors (tests/test_glb.py).
"""
from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pygltflib as g

from omni.motion.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS

_FLOAT = g.FLOAT
_USHORT = g.UNSIGNED_SHORT
_UINT = g.UNSIGNED_INT
# Marker pulse: markers are drawn at full size this many frames around their keyframe.
_PULSE_FRAMES = 4
# Above this many markers the pulse animation would dominate the file; markers stay static.
_MAX_ANIMATED_MARKERS = 400

_COLORS: dict[str, tuple[float, float, float, float]] = {
    "bone": (0.80, 0.82, 0.86, 1.0),
    "center": (0.95, 0.77, 0.30, 1.0),
    "left": (0.26, 0.55, 0.95, 1.0),
    "right": (0.93, 0.33, 0.33, 1.0),
    "target": (0.20, 0.85, 0.45, 1.0),   # green, like the official demo's hint dots (#80B79A)
    "floor": (0.30, 0.33, 0.38, 1.0),
}


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; move it over ``path`` only if the block succeeds.

    Readers never see a half-written file, and a failure leaves any previous file intact.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; exports are meant to be shared/served
        os.replace(tmp, final)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _check_array(name: str, value: np.ndarray | None, frames: int | None) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value)
    if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"{name} must have shape (T, {NUM_JOINTS}, 3), got {arr.shape}")
    if frames is not None and arr.shape[0] != frames:
        raise ValueError(f"{name} has {arr.shape[0]} frames but joints has {frames}")
    return arr


def _validate(joints, target, target_mask, fps) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    j = _check_array("joints", joints, None)
    if j.shape[0] < 2:
        raise ValueError(f"joints needs at least 2 frames for an animation, got {j.shape[0]}")
    j = j.astype(np.float32)
    if not np.isfinite(j).all():
        raise ValueError("joints contains NaN or inf")
    if not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    t = _check_array("target", target, j.shape[0])
    m = _check_array("target_mask", target_mask, j.shape[0])
    if t is not None and m is None:
        # Without a mask, finite non-zero rows are the targets (never "zero = free" per axis).
        m = np.isfinite(t) & (np.abs(np.nan_to_num(t)).sum(-1, keepdims=True) > 0)
    if m is not None and t is None:
        raise ValueError("target_mask was given without target")
    if m is not None:
        m = m.astype(bool)
        if not np.isfinite(t[m]).all():
            raise ValueError("target contains NaN or inf at masked entries")
        t = t.astype(np.float32)
    return j, t, m


def _uv_sphere(radius: float, rings: int = 8, segments: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions (V,3), normals (V,3), triangle indices (F*3,)) of a UV sphere."""
    theta = np.linspace(0, np.pi, rings + 1)
    phi = np.linspace(0, 2 * np.pi, segments + 1)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    normals = np.stack([np.sin(th) * np.cos(ph), np.cos(th), np.sin(th) * np.sin(ph)], -1).reshape(-1, 3)
    idx = []
    for r in range(rings):
        for s in range(segments):
            a, b = r * (segments + 1) + s, (r + 1) * (segments + 1) + s
            if r != 0:
                idx += [a, a + 1, b]
            if r != rings - 1:
                idx += [a + 1, b + 1, b]
    return (normals * radius).astype(np.float32), normals.astype(np.float32), np.array(idx, np.uint16)


def _cylinder(radius: float, segments: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Open unit cylinder along +Y centred at the origin (height 1), with side normals."""
    ang = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(ang), np.zeros_like(ang), np.sin(ang)], -1)
    pos = np.concatenate([ring * radius + [0, -0.5, 0], ring * radius + [0, 0.5, 0]]).astype(np.float32)
    nrm = np.concatenate([ring, ring]).astype(np.float32)
    idx = []
    for s in range(segments):
        n = (s + 1) % segments
        idx += [s, segments + s, n, n, segments + s, segments + n]
    return pos, nrm, np.array(idx, np.uint16)


def _quat_from_y(d: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) rotating +Y onto the unit directions ``d`` (..., 3)."""
    y = np.array([0.0, 1.0, 0.0])
    w = 1.0 + d @ y
    q = np.concatenate([np.cross(np.broadcast_to(y, d.shape), d), w[..., None]], -1)
    flip = w < 1e-6  # d ≈ −Y: any half-turn about a horizontal axis works
    q[flip] = [1.0, 0.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


class _Builder:
    """Accumulates one binary buffer plus the accessor/bufferView bookkeeping."""

    def __init__(self) -> None:
        self.gltf = g.GLTF2(asset=g.Asset(generator="omnicontrol-studio", version="2.0"))
        self.blob = bytearray()

    def accessor(self, data: np.ndarray, kind: str, target: int | None = None, minmax: bool = False) -> int:
        data = np.ascontiguousarray(data)
        comp = {np.dtype(np.uint16): _USHORT, np.dtype(np.uint32): _UINT}.get(data.dtype, _FLOAT)
        while len(self.blob) % 4:
            self.blob.append(0)
        view = g.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=data.nbytes, target=target)
        self.blob += data.tobytes()
        self.gltf.bufferViews.append(view)
        count = data.shape[0]
        acc = g.Accessor(bufferView=len(self.gltf.bufferViews) - 1, componentType=comp, count=count, type=kind)
        if minmax:
            flat = data.reshape(count, -1)
            acc.min = [float(v) if comp == _FLOAT else int(v) for v in flat.min(0)]
            acc.max = [float(v) if comp == _FLOAT else int(v) for v in flat.max(0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def material(self, name: str, color: tuple[float, ...] | None = None) -> int:
        rgba = list(_COLORS[name] if color is None else color)
        self.gltf.materials.append(g.Material(
            name=name, doubleSided=True, alphaMode="BLEND" if rgba[3] < 1 else "OPAQUE",
            pbrMetallicRoughness=g.PbrMetallicRoughness(baseColorFactor=rgba, metallicFactor=0.0,
                                                        roughnessFactor=0.6)))
        return len(self.gltf.materials) - 1

    def mesh(self, name: str, geom: tuple[int, int, int], material: int) -> int:
        pos, nrm, idx = geom
        prim = g.Primitive(attributes=g.Attributes(POSITION=pos, NORMAL=nrm), indices=idx, material=material)
        self.gltf.meshes.append(g.Mesh(name=name, primitives=[prim]))
        return len(self.gltf.meshes) - 1

    def geometry(self, pos: np.ndarray, nrm: np.ndarray, idx: np.ndarray) -> tuple[int, int, int]:
        return (self.accessor(pos, g.VEC3, g.ARRAY_BUFFER, minmax=True),
                self.accessor(nrm, g.VEC3, g.ARRAY_BUFFER),
                self.accessor(idx, g.SCALAR, g.ELEMENT_ARRAY_BUFFER, minmax=True))

    def node(self, **kw) -> int:
        self.gltf.nodes.append(g.Node(**kw))
        return len(self.gltf.nodes) - 1


def _side(name: str) -> str:
    return "left" if name.startswith("left_") else "right" if name.startswith("right_") else "center"


def _add_scene(b: _Builder, parts: Sequence[tuple], root_children: list[int]) -> None:
    """Static scene meshes ``(name, positions (V, 3), normals (V, 3), indices (K,) uint32, rgba)``."""
    for name, pos, nrm, idx, rgba in parts:
        geom = b.geometry(np.asarray(pos, np.float32), np.asarray(nrm, np.float32), np.asarray(idx, np.uint32))
        mat = b.material("floor", tuple(float(c) for c in rgba))
        b.gltf.materials[mat].name = f"scene_{name}"
        root_children.append(b.node(name=f"scene_{name}", mesh=b.mesh(f"scene_{name}", geom, mat)))


def scene_gltf(parts: Sequence[tuple]) -> g.GLTF2:
    """A static glTF of scene parts only (``omni.scene.Scene.glb_parts``)."""
    b = _Builder()
    children: list[int] = []
    _add_scene(b, parts, children)
    b.gltf.scenes.append(g.Scene(name="scene", nodes=[b.node(name="OmniScene", children=children)]))
    b.gltf.scene = 0
    b.gltf.buffers.append(g.Buffer(byteLength=len(b.blob)))
    b.gltf.set_binary_blob(bytes(b.blob))
    return b.gltf


def build_gltf(joints: np.ndarray, target: np.ndarray | None = None, target_mask: np.ndarray | None = None,
               fps: float = 20, floor: bool = True, scene: Sequence[tuple] | None = None) -> g.GLTF2:
    """Build the animated glTF in memory (see the module docstring); ``write_glb`` saves it.

    joints (T, 22, 3) metres; target (T, 22, 3) metres; target_mask (T, 22, 3) bool;
    scene: ``omni.scene.Scene.glb_parts()`` (or a Scene) merged in as static meshes.
    """
    joints, target, target_mask = _validate(joints, target, target_mask, fps)
    if scene is not None and hasattr(scene, "glb_parts"):
        scene = scene.glb_parts()
    T = joints.shape[0]
    b = _Builder()
    mats = {k: b.material(k) for k in _COLORS}
    sphere = b.geometry(*_uv_sphere(0.035))
    marker = b.geometry(*_uv_sphere(0.055))
    cyl = b.geometry(*_cylinder(0.022))
    joint_mesh = {s: b.mesh(f"joint_{s}", sphere, mats[s]) for s in ("center", "left", "right")}
    bone_mesh = b.mesh("bone", cyl, mats["bone"])
    marker_mesh = b.mesh("target", marker, mats["target"])

    times = b.accessor(np.arange(T, dtype=np.float32) / np.float32(fps), g.SCALAR, minmax=True)
    anim = g.Animation(name="motion", channels=[], samplers=[])

    def animate(node: int, path: str, values: np.ndarray, interpolation: str = "LINEAR") -> None:
        out = b.accessor(values.astype(np.float32), g.VEC4 if path == "rotation" else g.VEC3)
        anim.samplers.append(g.AnimationSampler(input=times, output=out, interpolation=interpolation))
        anim.channels.append(g.AnimationChannel(sampler=len(anim.samplers) - 1,
                                                target=g.AnimationChannelTarget(node=node, path=path)))

    # Joint hierarchy: local translation = offset from the parent joint (pelvis: world position).
    local = joints.copy()
    parents = np.array(PARENTS)
    local[:, 1:] -= joints[:, parents[1:]]
    joint_nodes = []
    for j, name in enumerate(JOINT_NAMES):
        n = b.node(name=name, mesh=joint_mesh[_side(name)], translation=local[0, j].tolist(), children=[])
        joint_nodes.append(n)
        animate(n, "translation", local[:, j])
    for j in range(1, NUM_JOINTS):
        b.gltf.nodes[joint_nodes[PARENTS[j]]].children.append(joint_nodes[j])
    root_children = [joint_nodes[0]]

    # Bones: world-space TRS per frame between parent and child.
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        vec = (joints[:, j] - joints[:, p]).astype(np.float64)
        length = np.linalg.norm(vec, axis=-1)
        direction = np.where(length[:, None] > 1e-6, vec / np.maximum(length, 1e-9)[:, None], [0.0, 1.0, 0.0])
        mid = (joints[:, j] + joints[:, p]) / 2
        rot = _quat_from_y(direction)
        scale = np.stack([np.ones(T), np.maximum(length, 1e-4), np.ones(T)], -1)
        n = b.node(name=f"bone_{JOINT_NAMES[p]}__{JOINT_NAMES[j]}", mesh=bone_mesh,
                   translation=mid[0].tolist(), rotation=rot[0].tolist(), scale=scale[0].tolist())
        root_children.append(n)
        animate(n, "translation", mid)
        animate(n, "rotation", rot)
        animate(n, "scale", scale)

    # Control targets as markers; free axes follow the generated joint at that frame.
    if target_mask is not None:
        keys = np.argwhere(target_mask.any(-1))  # (K, 2): frame, joint
        pulse = len(keys) <= _MAX_ANIMATED_MARKERS
        frames = np.arange(T)
        for f, j in keys:
            pos = np.where(target_mask[f, j], target[f, j], joints[f, j])
            n = b.node(name=f"target_{JOINT_NAMES[j]}_f{int(f)}", mesh=marker_mesh, translation=pos.tolist())
            root_children.append(n)
            if pulse:
                # Full size near the keyframe, 45 % elsewhere: the whole path stays visible.
                s = np.where(np.abs(frames - f) <= _PULSE_FRAMES, 1.0, 0.45)
                animate(n, "scale", np.repeat(s[:, None], 3, 1))

    if scene:
        _add_scene(b, scene, root_children)
    if floor:
        lo = np.minimum(joints[..., [0, 2]].reshape(-1, 2).min(0), 0) - 1.0
        hi = np.maximum(joints[..., [0, 2]].reshape(-1, 2).max(0), 0) + 1.0
        if scene:   # the floor runs under the whole scene too
            pts = np.concatenate([np.asarray(p[1])[:, [0, 2]] for p in scene])
            lo, hi = np.minimum(lo, pts.min(0) - 0.3), np.maximum(hi, pts.max(0) + 0.3)
        if target_mask is not None and target_mask.any():
            pts = target[target_mask.any(-1)][:, [0, 2]]
            lo, hi = np.minimum(lo, pts.min(0) - 0.5), np.maximum(hi, pts.max(0) + 0.5)
        quad = np.array([[lo[0], 0, lo[1]], [hi[0], 0, lo[1]], [hi[0], 0, hi[1]], [lo[0], 0, hi[1]]], np.float32)
        geom = b.geometry(quad, np.tile([[0, 1, 0]], (4, 1)).astype(np.float32), np.array([0, 2, 1, 0, 3, 2], np.uint16))
        root_children.append(b.node(name="floor", mesh=b.mesh("floor", geom, mats["floor"])))

    root = b.node(name="OmniControl", children=root_children)
    b.gltf.animations.append(anim)
    b.gltf.scenes.append(g.Scene(name="motion", nodes=[root]))
    b.gltf.scene = 0
    b.gltf.buffers.append(g.Buffer(byteLength=len(b.blob)))
    b.gltf.set_binary_blob(bytes(b.blob))
    return b.gltf


def write_glb(path: str | os.PathLike, joints: np.ndarray, target: np.ndarray | None = None,
              target_mask: np.ndarray | None = None, fps: float = 20, floor: bool = True,
              scene: Sequence[tuple] | None = None) -> Path:
    """Write an animated GLB of ``joints`` (T, 22, 3) metres, atomically; returns the path.

    target / target_mask (T, 22, 3): control targets and which axes are constrained; the
    markers appear at keyframes (any axis masked). Duration = (T − 1) / fps seconds.
    scene: a :class:`omni.scene.Scene` (or its ``glb_parts()``) shown with the motion.
    """
    gltf = build_gltf(joints, target, target_mask, fps=fps, floor=floor, scene=scene)
    with atomic_path(path) as tmp:
        gltf.save_binary(str(tmp))
    return Path(path)
