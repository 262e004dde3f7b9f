"""Animated GLB (binary glTF 2.0) export of a skeleton motion as a skinned rig, with its control targets.

Scene layout (all names are stable, tests and the studio rely on them):

- ``OmniControl`` — a scene root node holding the rig and the optional overlays:
  - one joint node per joint, named by ``skeleton.JOINT_NAMES``, nested following
    ``skeleton.PARENTS`` (the pelvis under ``OmniControl``). Their rest pose (every rotation
    identity) is the rig's bind pose: the rest skeleton of :func:`omni.io.bvh_writer.solve_pose`
    (the BVH export's, so both files carry the same bones): a T-pose facing +z
    (``skeleton.TPOSE_DIRECTIONS``) with the take's mean bone lengths, standing on y = 0. The animation
    gives every joint a *rotation* channel and the pelvis a *translation* channel; a joint whose
    bone length is not constant over the take (generated motions are not perfectly rigid) also
    gets a translation channel (bones within 1 mm of rigid do not: at most 7 mm off at a wrist), so
    every joint lands where it was generated.
  - one marker node per control keyframe, named ``target_<joint>_f<frame>`` (optional): a static
    sphere at the target position (free axes take the generated joint's value at that frame),
    whose scale pulses around its keyframe (scale animation) so the viewer sees *when* it applies.
  - ``floor`` (optional): a quad at y = 0 covering the motion's footprint plus a margin.
  - ``scene_<part>`` (optional, ``scene=``): static meshes of a scene (:mod:`omni.scene`), one
    node and material per part, so the motion is shown in its room / doorway / stairs.
- ``body`` — a second scene root (glTF ignores a skinned mesh's own transform, so it sits at
  the root): the capsule body of :mod:`omni.export.body_mesh` skinned to the 22 joints
  (skin ``skeleton``, inverse bind matrices), one primitive per body side.

Animation duration: the clip has ``T`` keyframes at ``t_i = i / fps``, so it lasts
``(T − 1) / fps`` seconds (the time of the last frame). Materials are PBR metallic-roughness.
The file passes the Khronos glTF validator with no errors or warnings (tests/test_glb.py);
Blender imports it as one armature of 22 bones (tests/test_blender.py).
"""
from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pygltflib as g

from omni.export.body_mesh import bind_positions, capsule_body
from omni.io.bvh_writer import solve_pose
from omni.motion.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS

_FLOAT = g.FLOAT
_USHORT = g.UNSIGNED_SHORT
_UINT = g.UNSIGNED_INT
# Marker pulse: markers are drawn at full size this many frames around their keyframe.
_PULSE_FRAMES = 4
# Above this many markers the pulse animation would dominate the file; markers stay static.
_MAX_ANIMATED_MARKERS = 400
# A bone whose length wanders less than this (m) is animated by rotation alone: retargeting tools
# expect rotations only, and even the deepest chain (pelvis -> wrist, 7 bones) then stays within
# 7 mm of the generated joints. Generated bones drift by about a millimetre; the BVH writer is
# stricter (0.05 mm) because its readers cannot tell a position channel from an offset anyway.
_RIG_RIGID_TOL = 1e-3

_COLORS: dict[str, tuple[float, float, float, float]] = {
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


def validate_motion_inputs(joints, target, target_mask, fps) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Checked float32 joints (T >= 2, 22, 3), target (T, 22, 3) | None, mask (T, 22, 3) bool | None;
    ValueError naming the field otherwise. A target without a mask: its finite non-zero rows."""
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


def _quaternions(rot: np.ndarray) -> np.ndarray:
    """Rotation matrices (T, 3, 3) -> glTF unit quaternions (T, 4) as (x, y, z, w).

    Consecutive quaternions are kept in one hemisphere (q and −q are the same rotation), so a
    viewer's slerp between keys never takes the long way round.
    """
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(rot).as_quat()  # scipy's order is scalar-last, like glTF
    for t in range(1, len(q)):
        if q[t] @ q[t - 1] < 0:
            q[t] = -q[t]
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
    joints, target, target_mask = validate_motion_inputs(joints, target, target_mask, fps)
    if scene is not None and hasattr(scene, "glb_parts"):
        scene = scene.glb_parts()
    T = joints.shape[0]
    b = _Builder()
    mats = {k: b.material(k) for k in _COLORS}

    times = b.accessor(np.arange(T, dtype=np.float32) / np.float32(fps), g.SCALAR, minmax=True)
    anim = g.Animation(name="motion", channels=[], samplers=[])

    def animate(node: int, path: str, values: np.ndarray, interpolation: str = "LINEAR") -> None:
        out = b.accessor(values.astype(np.float32), g.VEC4 if path == "rotation" else g.VEC3)
        anim.samplers.append(g.AnimationSampler(input=times, output=out, interpolation=interpolation))
        anim.channels.append(g.AnimationChannel(sampler=len(anim.samplers) - 1,
                                                target=g.AnimationChannelTarget(node=node, path=path)))

    # The rig: the BVH writer's rotation solve on one rest skeleton; the node rest pose is the bind pose.
    pose = solve_pose(joints)
    bind = bind_positions(pose.offsets)                        # (22, 3) joint positions, feet on y = 0
    drift = np.abs(pose.local_t - pose.offsets).max(axis=(0, 2))   # (22,) m; the root's is its travel
    drift[0] = np.inf
    joint_nodes = []
    for j, name in enumerate(JOINT_NAMES):
        rest = bind[0] if j == 0 else pose.offsets[j]
        n = b.node(name=name, translation=rest.tolist(), children=[])
        joint_nodes.append(n)
        animate(n, "rotation", _quaternions(pose.local_rot[j]))
        if drift[j] > _RIG_RIGID_TOL:                          # the root, and bones that change length
            animate(n, "translation", pose.local_t[:, j])
    for j in range(1, NUM_JOINTS):
        b.gltf.nodes[joint_nodes[PARENTS[j]]].children.append(joint_nodes[j])
    root_children = [joint_nodes[0]]

    # Inverse bind matrices: the bind pose has no rotations, so each is a translation by −bind[j]
    # (column-major 4x4, as glTF stores matrices).
    ibm = np.tile(np.eye(4, dtype=np.float32), (NUM_JOINTS, 1, 1))
    ibm[:, :3, 3] = -bind
    ibm_acc = b.accessor(np.ascontiguousarray(ibm.transpose(0, 2, 1)).reshape(NUM_JOINTS, 16), g.MAT4)
    b.gltf.skins.append(g.Skin(name="omni_rig", joints=joint_nodes, skeleton=joint_nodes[0],
                               inverseBindMatrices=ibm_acc))
    primitives = []
    for part in capsule_body(bind):
        attrs = g.Attributes(POSITION=b.accessor(part.positions, g.VEC3, g.ARRAY_BUFFER, minmax=True),
                             NORMAL=b.accessor(part.normals, g.VEC3, g.ARRAY_BUFFER),
                             JOINTS_0=b.accessor(part.joints, g.VEC4, g.ARRAY_BUFFER),
                             WEIGHTS_0=b.accessor(part.weights, g.VEC4, g.ARRAY_BUFFER))
        indices = b.accessor(part.indices, g.SCALAR, g.ELEMENT_ARRAY_BUFFER, minmax=True)
        primitives.append(g.Primitive(attributes=attrs, indices=indices, material=mats[part.side]))
    b.gltf.meshes.append(g.Mesh(name="body", primitives=primitives))
    body = b.node(name="body", mesh=len(b.gltf.meshes) - 1, skin=0)

    # Control targets as markers; free axes follow the generated joint at that frame.
    if target_mask is not None and target_mask.any():
        keys = np.argwhere(target_mask.any(-1))  # (K, 2): frame, joint
        marker_mesh = b.mesh("target", b.geometry(*_uv_sphere(0.055)), mats["target"])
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
    b.gltf.scenes.append(g.Scene(name="motion", nodes=[root, body]))
    b.gltf.scene = 0
    b.gltf.buffers.append(g.Buffer(byteLength=len(b.blob)))
    b.gltf.set_binary_blob(bytes(b.blob))
    return b.gltf


def write_glb(path: str | os.PathLike, joints: np.ndarray, target: np.ndarray | None = None,
              target_mask: np.ndarray | None = None, fps: float = 20, floor: bool = True,
              scene: Sequence[tuple] | None = None) -> Path:
    """Write the animated GLB rig of ``joints`` (T, 22, 3) metres, atomically; returns the path.

    target / target_mask (T, 22, 3): control targets and which axes are constrained; the
    markers appear at keyframes (any axis masked). Duration = (T − 1) / fps seconds.
    scene: a :class:`omni.scene.Scene` (or its ``glb_parts()``) shown with the motion.
    """
    gltf = build_gltf(joints, target, target_mask, fps=fps, floor=floor, scene=scene)
    with atomic_path(path) as tmp:
        gltf.save_binary(str(tmp))
    return Path(path)
