"""Run inside Blender (``blender -b --factory-startup --python tests/blender_import.py -- GLB BVH OUT FRAMES``):
import a studio download with Blender's own importers and write where every joint is.

OUT gets JSON: for each file, what was imported (armatures, bone / object names, the action's
frame range, each armature's rest pose as ``rest_heads[bone] = [x, y, z]``) and
``positions[file][frame][joint] = [x, y, z]`` in our frame (metres, y up),
converted back from Blender's z-up world (Blender x, y, z = ours x, −z, y).
Joints are looked up as pose bones of an armature first, then as objects named by the joint.
For a skinned mesh, ``skin_centres[file][frame][group]`` is the mean of the deformed vertices
weighted to each of ``SKIN_GROUPS`` (the rig's head and hand spheres, owned by those leaf joints
alone), i.e. where Blender's own skinning puts them.
"""
import json
import sys

import bpy
import numpy

# Blender 3.4's glTF add-on still uses numpy.bool, which numpy 1.24 removed (Debian bookworm ships
# that pair: apt blender + python3-numpy). Restore the alias for the add-on; nothing else uses it.
if not hasattr(numpy, "bool"):
    numpy.bool = bool


def _bvh_importer_py311_shim():
    """Blender 3.4's BVH add-on opens files with mode 'rU', which Python 3.11 removed (Debian's
    blender runs on the system 3.11): give the add-on an ``open`` that drops the 'U'."""
    import builtins

    from io_anim_bvh import import_bvh

    def open_(file, mode="r", *args, **kwargs):
        return builtins.open(file, mode.replace("U", ""), *args, **kwargs)

    import_bvh.open = open_

JOINTS = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
          "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
          "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist"]


SKIN_GROUPS = ["head", "left_wrist", "right_wrist"]


def ours(v):
    return [float(v[0]), float(v[2]), float(-v[1])]


def clear():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = 20


def joint_positions(frames, first=0):
    """Joint positions at our frames ``frames``; our frame 0 is Blender frame ``first``."""
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    out = {}
    for f in frames:
        bpy.context.scene.frame_set(first + f)
        bpy.context.view_layer.update()
        pos = {}
        for j in JOINTS:
            for arm in arms:
                if j in arm.pose.bones:
                    pos[j] = ours(arm.matrix_world @ arm.pose.bones[j].head)
                    break
            else:
                obj = bpy.context.scene.objects.get(j)
                if obj is not None:
                    pos[j] = ours(obj.matrix_world.translation)
        out[str(f)] = pos
    return out


def skin_centres(frames, first=0):
    """Mean deformed vertex of each ``SKIN_GROUPS`` vertex group of every skinned mesh, per frame."""
    meshes = [o for o in bpy.context.scene.objects
              if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers)]
    out = {}
    for f in frames:
        bpy.context.scene.frame_set(first + f)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        centres = {}
        for obj in meshes:
            groups = {g.index: g.name for g in obj.vertex_groups if g.name in SKIN_GROUPS}
            evaluated = obj.evaluated_get(depsgraph)
            mesh = evaluated.to_mesh()
            sums = {}
            for v_orig, v_eval in zip(obj.data.vertices, mesh.vertices):
                for ge in v_orig.groups:
                    if ge.group in groups and ge.weight > 0.999:
                        acc = sums.setdefault(groups[ge.group], [0.0, 0.0, 0.0, 0])
                        w = obj.matrix_world @ v_eval.co
                        acc[0] += w[0]; acc[1] += w[1]; acc[2] += w[2]; acc[3] += 1
            evaluated.to_mesh_clear()
            for name, (x, y, z, n) in sums.items():
                centres[name] = ours([x / n, y / n, z / n])
        out[str(f)] = centres
    return out


def summary():
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    ranges = [list(a.frame_range) for a in bpy.data.actions]
    return {"armatures": [{"name": a.name, "bones": [b.name for b in a.data.bones],
                           "rest_heads": {b.name: ours(a.matrix_world @ b.head_local) for b in a.data.bones}}
                          for a in arms],
            "objects": len(bpy.context.scene.objects), "action_frame_ranges": ranges,
            "meshes_skinned": sum(1 for o in bpy.context.scene.objects
                                  if o.type == "MESH" and any(m.type == "ARMATURE" for m in o.modifiers))}


def main():
    glb, bvh, out_path, frames = sys.argv[sys.argv.index("--") + 1:]
    frames = [int(f) for f in frames.split(",")]
    result = {}
    clear()
    bpy.ops.import_scene.gltf(filepath=glb)
    # glTF keys sit at t * fps; our clip starts at t = 0 → Blender frame 0.
    result["glb"] = {**summary(), "positions": joint_positions(frames), "skin_centres": skin_centres(frames)}
    clear()
    _bvh_importer_py311_shim()
    bpy.ops.import_anim.bvh(filepath=bvh, frame_start=1, use_fps_scale=False, update_scene_fps=True,
                            update_scene_duration=True, global_scale=1.0)
    # The add-on keys the file's first frame wherever it likes (frame_start + 1 in 3.4): read it.
    first = int(min(a.frame_range[0] for a in bpy.data.actions))
    result["bvh"] = {**summary(), "positions": joint_positions(frames, first), "fps": bpy.context.scene.render.fps,
                     "first_frame": first}
    with open(out_path, "w") as f:
        json.dump(result, f)


main()
