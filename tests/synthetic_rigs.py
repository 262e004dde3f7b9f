"""Synthetic BVH files in each naming convention, generated from a 22-joint motion (test helper).

A rig is a list of joints ``(name, parent, placement)``; a placement puts the joint on the
22-joint body: at an SMPL joint, on (or beyond) one SMPL bone, or as a fixed blend inside one
of SMPL's two rigid groups (pelvis + hips + spine1; spine3 + neck + collars). Every rig bone
then keeps its length over the take, so one rotation per joint (3 channels, solved here)
reproduces the placements exactly, like a real mocap export. Rest offsets are a standing
T-pose with the motion's bone lengths (or LAFAN1-style bones along local +x), written in the
rig's units (cm, inches, metres) and up axis (Y or Z).

``write_rig(path, rig, joints)`` writes the file and returns the rig joints' world positions
(metres, y up) so tests can compare what an import gives back.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from omni.motion.skeleton import JOINT_INDEX, JOINT_NAMES

J = JOINT_INDEX
GROUP_A = ("pelvis", "left_hip", "right_hip", "spine1")
GROUP_B = ("spine3", "neck", "left_collar", "right_collar")


def at(name: str) -> dict[str, float]:
    return {name: 1.0}


def lerp(a: str, b: str, t: float) -> dict[str, float]:
    return {a: 1.0 - t, b: t} if a != b else {a: 1.0}


def blend(**weights: float) -> dict[str, float]:
    return dict(weights)


@dataclass
class RigJoint:
    name: str
    parent: str | None
    place: dict[str, float]            # SMPL joint -> weight (sums to 1)
    end: bool = False                  # an End Site
    positions: bool = False            # has position channels (its bone is not rigid)
    floor: bool = False                # projected onto the floor (y = 0), like Unreal's root


@dataclass
class Rig:
    joints: list[RigJoint]
    unit: float = 0.01                 # metres per file unit
    up: str = "y"                      # "y" or "z"
    fps: float = 30.0
    order: str = "ZXY"                 # rotation channel order
    rest: str = "tpose"                # "tpose" or "along_x" (LAFAN1)
    notes: dict = field(default_factory=dict)


def _place(place, joints: np.ndarray) -> np.ndarray:
    """Placement -> positions: a blend {joint: weight}, or a callable(joints) -> (..., 3)."""
    if callable(place):
        return place(joints)
    return sum(w * joints[..., J[n], :] for n, w in place.items())


def toe_tip(side: str, length: float):
    """The tip of the toes: ``length`` foot-bone lengths from the ball, level with the floor
    (ankle -> ball points down, so the toes bend at the ball)."""
    def place(joints: np.ndarray) -> np.ndarray:
        a, b = joints[..., J[f"{side}_ankle"], :], joints[..., J[f"{side}_foot"], :]
        d = b - a
        size = np.linalg.norm(d, axis=-1, keepdims=True)
        flat = d * np.array([1.0, 0.0, 1.0])
        return b + length * size * flat / np.maximum(np.linalg.norm(flat, axis=-1, keepdims=True), 1e-9)
    return place


def finger(side: str, length: float):
    """A point ``length`` forearm-lengths from the wrist, bent 30° off the forearm (in the elbow's
    bend plane): a fixed distance from the wrist, so the hand bone is rigid, and the wrist bends."""
    def place(joints: np.ndarray) -> np.ndarray:
        s, e, w = (joints[..., J[f"{side}_{n}"], :] for n in ("shoulder", "elbow", "wrist"))
        fore = w - e
        size = np.linalg.norm(fore, axis=-1, keepdims=True)
        fore = fore / size
        n = np.cross(e - s, fore)
        alt = np.cross(fore, np.broadcast_to([0.0, 1.0, 0.0], fore.shape))
        n = np.where(np.linalg.norm(n, axis=-1, keepdims=True) > 1e-3 * size, n, alt)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        d = np.cos(np.radians(30)) * fore + np.sin(np.radians(30)) * np.cross(n, fore)
        return w + length * size * d
    place.side, place.length = side, length
    return place


def _tpose(joints: np.ndarray) -> np.ndarray:
    """(22, 3) rest pose: the two rigid groups as in the motion but upright facing +z, the
    spine vertical, legs down, arms out sideways; bone lengths from the motion's frame 0."""
    f0 = joints[0]
    rest = np.zeros((22, 3))

    def frame(up_from: str, up_to: str, left: str, right: str) -> np.ndarray:
        y = f0[J[up_to]] - f0[J[up_from]]
        y /= np.linalg.norm(y)
        x = f0[J[left]] - f0[J[right]]
        x -= (x @ y) * y
        x /= np.linalg.norm(x)
        return np.stack([x, y, np.cross(x, y)])      # rows: world axes of the group

    def length(a: str, b: str) -> float:
        return float(np.linalg.norm(f0[J[a]] - f0[J[b]]))

    ra = frame("pelvis", "spine1", "left_hip", "right_hip")
    rest[J["pelvis"]] = [0.0, 1.0, 0.0]
    for n in GROUP_A[1:]:
        rest[J[n]] = rest[J["pelvis"]] + ra @ (f0[J[n]] - f0[J["pelvis"]])
    rest[J["spine2"]] = rest[J["spine1"]] + [0, length("spine1", "spine2"), 0]
    rest[J["spine3"]] = rest[J["spine2"]] + [0, length("spine2", "spine3"), 0]
    rb = frame("spine3", "neck", "left_collar", "right_collar")
    for n in GROUP_B[1:]:
        rest[J[n]] = rest[J["spine3"]] + rb @ (f0[J[n]] - f0[J["spine3"]])
    rest[J["head"]] = rest[J["neck"]] + [0, length("neck", "head"), 0]
    for side, sign in (("left", 1.0), ("right", -1.0)):
        rest[J[f"{side}_knee"]] = rest[J[f"{side}_hip"]] - [0, length(f"{side}_hip", f"{side}_knee"), 0]
        rest[J[f"{side}_ankle"]] = rest[J[f"{side}_knee"]] - [0, length(f"{side}_knee", f"{side}_ankle"), 0]
        rest[J[f"{side}_foot"]] = rest[J[f"{side}_ankle"]] + np.array([0, -0.35, 0.94]) * length(f"{side}_ankle", f"{side}_foot")
        prev = f"{side}_collar"
        for n in (f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist"):
            rest[J[n]] = rest[J[prev]] + [sign * length(prev, n), 0, 0]
            prev = n
    return rest


def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(F, 3, 3) smallest rotations taking unit vectors a (F, 3) to b (F, 3)."""
    v = np.cross(a, b)
    c = (a * b).sum(-1)
    out = np.empty(a.shape[:-1] + (3, 3))
    for i in range(len(a)):
        if np.linalg.norm(v[i]) < 1e-12:
            out[i] = np.eye(3) if c[i] > 0 else Rotation.from_rotvec(np.pi * _perp(a[i])).as_matrix()
        else:
            out[i] = Rotation.from_rotvec(v[i] / np.linalg.norm(v[i]) * np.arctan2(np.linalg.norm(v[i]), c[i])).as_matrix()
    return out


def _perp(a: np.ndarray) -> np.ndarray:
    p = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
    return p / np.linalg.norm(p)


def _kabsch(rest: np.ndarray, actual: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations R minimising sum |R rest_k - actual_fk|^2; rest (K, 3), actual (F, K, 3)."""
    h = np.einsum("kc,fkd->fcd", rest, actual)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, 1, 2) @ np.swapaxes(u, 1, 2)))
    fix = np.ones((len(actual), 3))
    fix[:, 2] = d
    return np.swapaxes(vt, 1, 2) @ (fix[:, :, None] * np.swapaxes(u, 1, 2))


def _z_up(p: np.ndarray) -> np.ndarray:
    """y-up (x, y, z) -> z-up (x, -z, y)."""
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], -1)


def write_rig(path: Path, rig: Rig, joints: np.ndarray, src_fps: float = 20.0) -> np.ndarray:
    """Write ``rig`` driven by ``joints`` (T, 22, 3) metres y-up at ``src_fps`` to ``path``.

    Rotations are solved at ``src_fps`` and slerped to ``rig.fps`` (root and position channels
    interpolated linearly), so the file is a rigid motion whose frames at multiples of
    ``rig.fps / src_fps`` are the source frames. Returns (F, R, 3): the rig's (non-End-Site)
    joint positions read back from the file, metres, y up, in ``rig.joints`` order.
    """
    from scipy.spatial.transform import Slerp

    from omni.io.bvh_reader import read_bvh

    joints = np.asarray(joints, dtype=np.float64)
    names = [rj.name for rj in rig.joints]
    index = {n: i for i, n in enumerate(names)}
    parents = [index[rj.parent] if rj.parent is not None else -1 for rj in rig.joints]
    world = np.stack([_place(rj.place, joints) for rj in rig.joints], 1)          # (F, R, 3)
    rest22 = _tpose(joints)
    rest_world = np.stack([_place(rj.place, rest22) for rj in rig.joints])         # (R, 3)
    for i, rj in enumerate(rig.joints):
        if rj.floor:
            world[:, i, 1] = 0.0
            rest_world[i, 1] = 0.0
    offsets = np.zeros((len(names), 3))
    for i, p in enumerate(parents):
        if p >= 0:
            offsets[i] = rest_world[i] - rest_world[p]
    if rig.rest == "along_x":   # LAFAN1: every single-child bone along its parent's local +x
        for i, p in enumerate(parents):
            if p >= 0 and sum(q == p for q in parents) == 1:
                offsets[i] = [np.linalg.norm(offsets[i]), 0.0, 0.0]
    children = [[c for c, q in enumerate(parents) if q == i] for i in range(len(names))]
    n_frames = len(joints)
    eye = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
    rot_world = np.zeros((len(names), n_frames, 3, 3))
    local_rot = np.zeros_like(rot_world)
    for i, rj in enumerate(rig.joints):
        parent_rot = rot_world[parents[i]] if parents[i] >= 0 else eye
        kids = [c for c in children[i] if np.linalg.norm(offsets[c]) > 1e-9 and not rig.joints[c].positions]
        if len(kids) >= 2 and np.linalg.matrix_rank(offsets[kids], tol=1e-6) >= 2:
            rot_world[i] = _kabsch(offsets[kids], world[:, kids] - world[:, i:i + 1])
        elif kids:
            c = kids[0]
            a = np.einsum("fab,b->fa", parent_rot, offsets[c])
            b = world[:, c] - world[:, i]
            a /= np.linalg.norm(a, axis=-1, keepdims=True)
            b /= np.linalg.norm(b, axis=-1, keepdims=True)
            rot_world[i] = _swing(a, b) @ parent_rot
        else:
            rot_world[i] = parent_rot
        local_rot[i] = np.swapaxes(parent_rot, 1, 2) @ rot_world[i]
    axes = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]) if rig.up == "z" else np.eye(3)   # y-up -> file
    t_src = np.arange(n_frames) / src_fps
    n_out = int(np.floor(t_src[-1] * rig.fps + 1e-6)) + 1
    t_out = np.arange(n_out) / rig.fps
    columns, channels = [], []
    for i, rj in enumerate(rig.joints):
        if rj.end:
            channels.append(())
            continue
        chans = []
        if parents[i] < 0 or rj.positions:
            parent_rot = rot_world[parents[i]] if parents[i] >= 0 else eye
            rel = world[:, i] - (world[:, parents[i]] if parents[i] >= 0 else 0.0)
            local_t = np.einsum("fba,fb->fa", parent_rot, rel) @ axes.T / rig.unit
            columns.append(np.stack([np.interp(t_out, t_src, local_t[:, k]) for k in range(3)], -1))
            chans += ["Xposition", "Yposition", "Zposition"]
        rots = Slerp(t_src, Rotation.from_matrix(axes @ local_rot[i] @ axes.T))(t_out)
        columns.append(rots.as_euler(rig.order, degrees=True))
        chans += [f"{a}rotation" for a in rig.order]
        channels.append(tuple(chans))
    motion = np.concatenate(columns, axis=1)
    path.write_text(_format(names, parents, offsets @ axes.T / rig.unit, channels, [rj.end for rj in rig.joints],
                            motion, 1.0 / rig.fps))
    bvh = read_bvh(path)
    pos = bvh.forward_kinematics() @ axes * rig.unit                              # back to y-up metres
    return pos[:, [bvh.joint_names.index(rj.name) for rj in rig.joints if not rj.end]]


def _format(names, parents, offsets, channels, ends, motion, frame_time) -> str:
    out = ["HIERARCHY"]
    kids = [[c for c, p in enumerate(parents) if p == i] for i in range(len(names))]
    order: list[int] = []

    def emit(i: int, depth: int) -> None:
        pad = "\t" * depth
        if ends[i]:
            out.extend([f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET " + " ".join(f"{v:.6f}" for v in offsets[i]),
                        f"{pad}}}"])
            return
        order.append(i)
        out.append(f"{pad}{'ROOT' if parents[i] < 0 else 'JOINT'} {names[i]}")
        out.append(f"{pad}{{")
        out.append(f"{pad}\tOFFSET " + " ".join(f"{v:.6f}" for v in offsets[i]))
        out.append(f"{pad}\tCHANNELS {len(channels[i])} {' '.join(channels[i])}")
        for c in kids[i]:
            emit(c, depth + 1)
        if not kids[i]:
            out.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET 0.000000 0.000000 0.000000", f"{pad}\t}}"])
        out.append(f"{pad}}}")

    emit(0, 0)
    starts = np.concatenate([[0], np.cumsum([len(c) for c in channels])])
    cols = np.concatenate([np.arange(starts[i], starts[i + 1]) for i in order])
    out += ["MOTION", f"Frames: {len(motion)}", f"Frame Time: {frame_time:.8f}"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in motion[:, cols]]
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------------- rigs

def _sided(spec: list[tuple], sides: tuple[str, str]) -> list[RigJoint]:
    """Expand ``{S}`` / ``{side}`` placeholders for left and right."""
    out = []
    for tok, side in zip(sides, ("left", "right")):
        for name, parent, place, *flags in spec:
            fill = lambda s: s.replace("{S}", tok).replace("{side}", side) if isinstance(s, str) else s  # noqa: E731
            placed = ({"finger": finger, "toe": toe_tip}[place[0]](side, place[1]) if isinstance(place, tuple)
                      else {fill(k): v for k, v in place.items()})
            out.append(RigJoint(fill(name), fill(parent), placed,
                                end="end" in flags, positions="pos" in flags, floor="floor" in flags))
    return out


def _leg(hip: str, knee: str, ankle: str, toe: str | None, parent: str, extra: list[tuple] = ()) -> list[tuple]:
    spec = [*extra, (hip, parent, at("{side}_hip")), (knee, hip, at("{side}_knee")), (ankle, knee, at("{side}_ankle"))]
    if toe:
        spec += [(toe, ankle, at("{side}_foot")), (toe + "_End", toe, ("toe", 0.5), "end")]
    else:
        spec += [(ankle + "_End", ankle, at("{side}_foot"), "end")]
    return spec


def _arm(collar: str | None, shoulder: str, elbow: str, wrist: str, parent: str, fingers: tuple[str, ...] = ()
         ) -> list[tuple]:
    spec = []
    if collar:
        spec.append((collar, parent, at("{side}_collar")))
    spec += [(shoulder, collar or parent, at("{side}_shoulder")), (elbow, shoulder, at("{side}_elbow")),
             (wrist, elbow, at("{side}_wrist"))]
    prev = wrist
    for k, f in enumerate(fingers):   # a finger chain, bent at the wrist
        spec.append((f, prev, ("finger", 0.3 + 0.1 * k)))
        prev = f
    spec.append((prev + "_End", prev, ("finger", 0.35 + 0.1 * len(fingers)), "end"))
    return spec


def _centre(spec: list[tuple]) -> list[RigJoint]:
    return [RigJoint(n, p, pl, end="end" in fl, positions="pos" in fl, floor="floor" in fl) for n, p, pl, *fl in spec]


HIPS = blend(pelvis=0.45, left_hip=0.275, right_hip=0.275)   # a Hips joint at about hip height


def mixamo(prefix: str = "mixamorig:") -> Rig:
    c = _centre([("Hips", None, HIPS), ("Spine", "Hips", at("spine1")), ("Spine1", "Spine", at("spine2")),
                 ("Spine2", "Spine1", at("spine3")), ("Neck", "Spine2", at("neck")),
                 ("Head", "Neck", lerp("neck", "head", 0.5)), ("HeadTop_End", "Head", lerp("neck", "head", 1.9)),
                 ("HeadTop_End_End", "HeadTop_End", lerp("neck", "head", 2.0), "end")])
    limbs = _sided(_leg("{S}UpLeg", "{S}Leg", "{S}Foot", "{S}ToeBase", "Hips")
                   + _arm("{S}Shoulder", "{S}Arm", "{S}ForeArm", "{S}Hand", "Spine2",
                          ("{S}HandIndex1", "{S}HandIndex2", "{S}HandIndex3")), ("Left", "Right"))
    joints = c + limbs
    for rj in joints:
        rj.name = prefix + rj.name
        rj.parent = prefix + rj.parent if rj.parent else None
    return Rig(joints, unit=0.01, fps=30)


def cmu_asf() -> Rig:
    c = _centre([("hip", None, HIPS), ("lowerback", "hip", at("spine1")), ("upperback", "lowerback", at("spine2")),
                 ("thorax", "upperback", at("spine3")), ("lowerneck", "thorax", at("neck")),
                 ("upperneck", "lowerneck", lerp("neck", "head", 0.3)), ("head", "upperneck", lerp("neck", "head", 0.55)),
                 ("head_End", "head", lerp("neck", "head", 1.8), "end")])
    limbs = _sided(_leg("{S}femur", "{S}tibia", "{S}foot", "{S}toes", "{S}hipjoint",
                        extra=[("{S}hipjoint", "hip", at("pelvis"))])
                   + _arm("{S}clavicle", "{S}humerus", "{S}radius", "{S}wrist", "thorax", ("{S}hand", "{S}fingers")),
                   ("l", "r"))
    return Rig(c + limbs, unit=0.0254, fps=120)


def cmu_mb() -> Rig:
    c = _centre([("Hips", None, HIPS), ("LowerBack", "Hips", lerp("pelvis", "spine1", 0.5)),
                 ("Spine", "LowerBack", at("spine1")), ("Spine1", "Spine", at("spine3")),
                 ("Neck", "Spine1", at("neck")), ("Neck1", "Neck", lerp("neck", "head", 0.3)),
                 ("Head", "Neck1", lerp("neck", "head", 0.55)), ("Head_End", "Head", lerp("neck", "head", 1.8), "end")])
    c[3].positions = True     # Spine1 (the thorax) at spine3: Spine -> Spine1 spans two SMPL bones
    legs = _sided(_leg("{S}UpLeg", "{S}Leg", "{S}Foot", "{S}ToeBase", "{H}HipJoint",
                       extra=[("{H}HipJoint", "Hips", at("pelvis"))]), ("Left", "Right"))
    for rj, h in zip(legs, ["L"] * 6 + ["R"] * 6):
        rj.name, rj.parent = rj.name.replace("{H}", h), rj.parent.replace("{H}", h)
    arms = _sided(_arm("{S}Shoulder", "{S}Arm", "{S}ForeArm", "{S}Hand", "Spine1", ("{S}FingerBase", "{S}HandIndex1")),
                  ("Left", "Right"))
    return Rig(c + legs + arms, unit=0.01, fps=120)


def lafan1() -> Rig:
    c = _centre([("Hips", None, HIPS), ("Spine", "Hips", at("spine1")), ("Spine1", "Spine", at("spine2")),
                 ("Spine2", "Spine1", at("spine3")), ("Neck", "Spine2", at("neck")),
                 ("Head", "Neck", lerp("neck", "head", 0.5)), ("Head_End", "Head", lerp("neck", "head", 1.9), "end")])
    limbs = _sided(_leg("{S}UpLeg", "{S}Leg", "{S}Foot", "{S}Toe", "Hips")
                   + _arm("{S}Shoulder", "{S}Arm", "{S}ForeArm", "{S}Hand", "Spine2"), ("Left", "Right"))
    return Rig(c + limbs, unit=0.01, fps=30, order="ZYX", rest="along_x")


def smpl(prefix: str = "", up: str = "z", unit: float = 1.0) -> Rig:
    c = _centre([(prefix + "Pelvis", None, at("pelvis")), (prefix + "Spine1", prefix + "Pelvis", at("spine1")),
                 (prefix + "Spine2", prefix + "Spine1", at("spine2")), (prefix + "Spine3", prefix + "Spine2", at("spine3")),
                 (prefix + "Neck", prefix + "Spine3", at("neck")), (prefix + "Head", prefix + "Neck", at("head")),
                 (prefix + "Head_End", prefix + "Head", lerp("neck", "head", 1.8), "end")])
    limbs = _sided([(prefix + n, prefix + p if p else None, pl, *f) for n, p, pl, *f in
                    _leg("{S}_Hip", "{S}_Knee", "{S}_Ankle", "{S}_Foot", "Pelvis")
                    + _arm("{S}_Collar", "{S}_Shoulder", "{S}_Elbow", "{S}_Wrist", "Spine3", ("{S}_Hand",))], ("L", "R"))
    return Rig(c + limbs, unit=unit, fps=60, up=up)


def biped() -> Rig:
    c = _centre([("Bip01", None, at("pelvis")), ("Bip01 Pelvis", "Bip01", at("pelvis")),
                 ("Bip01 Spine", "Bip01 Pelvis", lerp("pelvis", "spine1", 0.4)), ("Bip01 Spine1", "Bip01 Spine", at("spine1")),
                 ("Bip01 Spine2", "Bip01 Spine1", at("spine2")), ("Bip01 Spine3", "Bip01 Spine2", at("spine3")),
                 ("Bip01 Neck", "Bip01 Spine3", at("neck")), ("Bip01 Head", "Bip01 Neck", lerp("neck", "head", 0.5)),
                 ("Bip01 HeadNub", "Bip01 Head", lerp("neck", "head", 1.8), "end")])
    limbs = _sided(_leg("Bip01 {S} Thigh", "Bip01 {S} Calf", "Bip01 {S} Foot", "Bip01 {S} Toe0", "Bip01 Spine")
                   + _arm("Bip01 {S} Clavicle", "Bip01 {S} UpperArm", "Bip01 {S} Forearm", "Bip01 {S} Hand",
                          "Bip01 Spine3", ("Bip01 {S} Finger0",)), ("L", "R"))
    return Rig(c + limbs, unit=0.0254, fps=30, up="z", order="XYZ")


def unreal() -> Rig:
    c = _centre([("root", None, at("pelvis"), "floor"), ("pelvis", "root", at("pelvis"), "pos"),
                 ("spine_01", "pelvis", lerp("pelvis", "spine1", 0.5)), ("spine_02", "spine_01", at("spine1")),
                 ("spine_03", "spine_02", at("spine2")), ("spine_04", "spine_03", at("spine3")),
                 ("neck_01", "spine_04", at("neck")), ("head", "neck_01", lerp("neck", "head", 0.5))])
    limbs = _sided(_leg("thigh_{S}", "calf_{S}", "foot_{S}", "ball_{S}", "pelvis")
                   + [("thigh_twist_01_{S}", "thigh_{S}", lerp("{side}_hip", "{side}_knee", 0.5))]
                   + _arm("clavicle_{S}", "upperarm_{S}", "lowerarm_{S}", "hand_{S}", "spine_04", ("index_01_{S}",))
                   + [("upperarm_twist_01_{S}", "upperarm_{S}", lerp("{side}_shoulder", "{side}_elbow", 0.5))],
                   ("l", "r"))
    return Rig(c + limbs, unit=0.01, fps=30, up="z")


def rokoko() -> Rig:
    c = _centre([("Hips", None, HIPS), ("Spine1", "Hips", lerp("pelvis", "spine1", 0.6)), ("Spine2", "Spine1", at("spine1")),
                 ("Spine3", "Spine2", at("spine2")), ("Spine4", "Spine3", at("spine3")), ("Neck", "Spine4", at("neck")),
                 ("Head", "Neck", lerp("neck", "head", 0.5)), ("HeadEnd", "Head", lerp("neck", "head", 1.8), "end")])
    limbs = _sided(_leg("{S}Thigh", "{S}Shin", "{S}Foot", "{S}Toe", "Hips")
                   + _arm("{S}Shoulder", "{S}Arm", "{S}ForeArm", "{S}Hand", "Spine4", ("{S}Finger2Proximal",)),
                   ("Left", "Right"))
    return Rig(c + limbs, unit=0.01, fps=60)


def truebones() -> Rig:
    c = _centre([("Hips", None, HIPS), ("Chest", "Hips", lerp("pelvis", "spine1", 0.6)), ("Chest2", "Chest", at("spine1")),
                 ("Chest3", "Chest2", at("spine2")), ("Chest4", "Chest3", at("spine3")), ("Neck", "Chest4", at("neck")),
                 ("Head", "Neck", lerp("neck", "head", 0.5)), ("Head_End", "Head", lerp("neck", "head", 1.8), "end")])
    limbs = _sided(_leg("{S}Hip", "{S}Knee", "{S}Ankle", "{S}Toe", "Hips")
                   + _arm("{S}Collar", "{S}Shoulder", "{S}Elbow", "{S}Wrist", "Chest4"), ("Left", "Right"))
    return Rig(c + limbs, unit=1.0, fps=30, order="YXZ")


def biovision() -> Rig:
    c = _centre([("Hips", None, HIPS), ("Chest", "Hips", at("spine1")), ("Chest2", "Chest", at("spine3")),
                 ("Neck", "Chest2", at("neck")), ("Head", "Neck", lerp("neck", "head", 0.5)),
                 ("Head_End", "Head", lerp("neck", "head", 1.8), "end")])
    c[2].positions = True     # spine1 -> spine3 spans two SMPL bones
    limbs = _sided(_leg("{S}UpLeg", "{S}LowLeg", "{S}Foot", None, "Hips")
                   + _arm("{S}Collar", "{S}UpArm", "{S}LowArm", "{S}Hand", "Chest2"), ("Left", "Right"))
    return Rig(c + limbs, unit=0.0254, fps=30)


def bandai() -> Rig:
    c = _centre([("joint_Root", None, HIPS), ("Hips", "joint_Root", HIPS), ("Spine", "Hips", at("spine1")),
                 ("Chest", "Spine", at("spine3")), ("Neck", "Chest", at("neck")), ("Head", "Neck", lerp("neck", "head", 0.5)),
                 ("Head_End", "Head", lerp("neck", "head", 1.5), "end")])
    c[3].positions = True
    limbs = _sided(_leg("UpperLeg_{S}", "LowerLeg_{S}", "Foot_{S}", "Toes_{S}", "Hips")
                   + _arm("Shoulder_{S}", "UpperArm_{S}", "LowerArm_{S}", "Hand_{S}", "Chest"), ("L", "R"))
    return Rig(c + limbs, unit=0.01, fps=30)


def daz() -> Rig:
    c = _centre([("hip", None, HIPS), ("abdomen", "hip", at("spine1")), ("chest", "abdomen", at("spine3")),
                 ("neck", "chest", at("neck")), ("head", "neck", lerp("neck", "head", 0.5)),
                 ("head_End", "head", lerp("neck", "head", 1.5), "end")])
    c[2].positions = True
    limbs = _sided(_leg("{S}Thigh", "{S}Shin", "{S}Foot", None, "{S}Buttock",
                        extra=[("{S}Buttock", "hip", lerp("pelvis", "{side}_hip", 0.5))])
                   + _arm("{S}Collar", "{S}Shldr", "{S}ForeArm", "{S}Hand", "chest"), ("l", "r"))
    return Rig(c + limbs, unit=0.0254, fps=120)


def daz_genesis() -> Rig:
    c = _centre([("hip", None, HIPS), ("pelvis", "hip", at("pelvis")), ("abdomenLower", "hip", lerp("pelvis", "spine1", 0.5)),
                 ("abdomenUpper", "abdomenLower", at("spine1")), ("chestLower", "abdomenUpper", at("spine2")),
                 ("chestUpper", "chestLower", at("spine3")), ("neckLower", "chestUpper", at("neck")),
                 ("neckUpper", "neckLower", lerp("neck", "head", 0.3)), ("head", "neckUpper", lerp("neck", "head", 0.55)),
                 ("head_End", "head", lerp("neck", "head", 1.6), "end")])
    legs = _sided([("{S}ThighBend", "pelvis", at("{side}_hip")),
                   ("{S}ThighTwist", "{S}ThighBend", lerp("{side}_hip", "{side}_knee", 0.45)),
                   ("{S}Shin", "{S}ThighTwist", at("{side}_knee")), ("{S}Foot", "{S}Shin", at("{side}_ankle")),
                   ("{S}Metatarsals", "{S}Foot", lerp("{side}_ankle", "{side}_foot", 0.5)),
                   ("{S}Toe", "{S}Metatarsals", at("{side}_foot")),
                   ("{S}Toe_End", "{S}Toe", ("toe", 0.4), "end")], ("l", "r"))
    arms = _sided([("{S}Collar", "chestUpper", at("{side}_collar")), ("{S}ShldrBend", "{S}Collar", at("{side}_shoulder")),
                   ("{S}ShldrTwist", "{S}ShldrBend", lerp("{side}_shoulder", "{side}_elbow", 0.5)),
                   ("{S}ForearmBend", "{S}ShldrTwist", at("{side}_elbow")),
                   ("{S}ForearmTwist", "{S}ForearmBend", lerp("{side}_elbow", "{side}_wrist", 0.5)),
                   ("{S}Hand", "{S}ForearmTwist", at("{side}_wrist")),
                   ("{S}Hand_End", "{S}Hand", ("finger", 0.35), "end")], ("l", "r"))
    return Rig(c + legs + arms, unit=0.01, fps=30)


RIGS = {"mixamo": mixamo, "m_avg": lambda: smpl("m_avg_", up="y", unit=0.01), "cmu_asf": cmu_asf, "cmu_mb": cmu_mb, "lafan1": lafan1, "smpl": smpl,
        "biped": biped, "unreal": unreal, "rokoko": rokoko, "truebones": truebones, "biovision": biovision,
        "bandai": bandai, "daz": daz, "daz_genesis": daz_genesis}


def renamed(rig: Rig, seed: int = 0) -> Rig:
    """The same rig with every joint renamed to an unrelated name (for the topology fallback)."""
    rng = np.random.default_rng(seed)
    ids = rng.permutation(len(rig.joints)) + 100
    new = {rj.name: f"bone{int(i)}" for rj, i in zip(rig.joints, ids)}
    joints = [RigJoint(new[rj.name], new[rj.parent] if rj.parent else None, rj.place, rj.end, rj.positions, rj.floor)
              for rj in rig.joints]
    return Rig(joints, rig.unit, rig.up, rig.fps, rig.order, rig.rest)


def smpl_index(rig: Rig, smpl_joint: str) -> int | None:
    """The rig joint placed exactly at ``smpl_joint`` (None when there is none)."""
    return next((i for i, rj in enumerate(rig.joints) if rj.place == {smpl_joint: 1.0} and not rj.end), None)


__all__ = ["Rig", "RigJoint", "RIGS", "write_rig", "renamed", "smpl_index", "JOINT_NAMES"]
