"""Fuzz every parser of uploaded files: BVH, motion .npy, scene meshes. Only ValueError, never hangs.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/fuzz_uploads.py [--cases 10000] [--real 4] [--seed 0]

Parsers (``--cases`` each for the BVH ones, ``--small-cases`` for the others):

* ``read_bvh`` (the library's reader, plain text and gzip),
* ``load_motion (BVH)``: the whole import (joint map, up axis, units, T-pose, fps, floor) with
  random import options now and then,
* ``import_upload (studio card)``: what ``/import_motion`` runs; its messages must name the
  upload and never the server's path,
* ``load_motion (.npy)``: joints / features arrays, crafted headers, pickled objects,
* ``Scene.load (GLB/OBJ/PLY)``: what the scene card and ``generate-scene`` run.

Seeds: BVH files this repository writes itself (``omni.io.write_bvh`` and the synthetic rigs of
``tests/synthetic_rigs.py`` driven by a procedural walk), plus ``--real`` real takes from
``../shared/mocap`` (read in place, cut to their first 150 frames); .npy arrays of that walk; the
example scenes written as GLB / OBJ / PLY. Mutations: truncation, byte flips, binary junk, wrong
channel counts, huge / negative / non-numeric frame counts and frame times, NaN and inf, deeply
nested and very wide hierarchies, a zero-channel skeleton claiming 2,000,000,000 frames, long
takes, gzip (truncated, a 300 MB gzip bomb), crafted .npy headers (huge shapes, object arrays),
mesh headers claiming 2e9 vertices, out-of-range face indices, external glTF buffers.

A case passes when the parser returns or raises ``ValueError`` whose message names the file,
within ``--time-limit`` seconds (SIGALRM) and under ``--mem-mb`` of new allocations (tracemalloc
peak). Prints a table and writes ``benchmarks/results/fuzz_uploads.json``.
"""
from __future__ import annotations

import argparse
import gzip
import io
import json
import random
import re
import shlex
import shutil
import signal
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any, Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(ROOT / "tests"))
MOCAP = ROOT.parent / "shared" / "mocap"

BVH_PARSERS = ("read_bvh", "load_motion (BVH)", "import_upload (studio card)")
SMALL_PARSERS = ("load_motion (.npy)", "Scene.load (GLB/OBJ/PLY)")
WEIRD_NUMBERS = ["nan", "-nan", "inf", "-inf", "1e309", "-1e400", "NaN", "0x1p3", "1e-320", "99999999999999999999",
                 "", "--1", "1.2.3", "1,5", "\x00", "٣"]
HUGE_COUNTS = ["2000000000", "99999999999999999999999", "-1", "0", "1e9", "abc", "", "2147483648", "18446744073709551617"]
FRAME_TIMES = ["0", "-0.01", "nan", "inf", "1e-300", "1e6", "1e300", "abc", "", "0.0333333", "1e-9", "3600"]


class Hang(Exception):
    pass


def _alarm(signum, frame):  # noqa: ARG001
    raise Hang()


# ------------------------------------------------------------------------------------------ seeds
def synthetic_walk(frames: int = 60, fps: float = 20.0) -> np.ndarray:
    """A procedural walk on the 22 SMPL joints: (frames, 22, 3) metres, y up, facing +z.

    Legs and arms swing in opposition (hips ±25°, knees bending in swing), the pelvis moves
    forward at 1.2 m/s and bobs 2 cm: enough of a body for every detector of the importer."""
    from omni.motion.skeleton import JOINT_INDEX as J

    t = np.arange(frames) / fps
    phase = 2 * np.pi * 0.9 * t
    out = np.zeros((frames, 22, 3))

    def rot_x(a: np.ndarray, v) -> np.ndarray:            # (F,) radians, (3,) -> (F, 3)
        v = np.asarray(v, float)
        return np.stack([np.full_like(a, v[0]), np.cos(a) * v[1] - np.sin(a) * v[2],
                         np.sin(a) * v[1] + np.cos(a) * v[2]], -1)

    out[:, J["pelvis"]] = np.stack([0.02 * np.sin(phase / 2), 0.93 + 0.02 * np.cos(2 * phase), 1.2 * t], -1)
    pelvis = out[:, J["pelvis"]]
    for name, up in (("spine1", 0.11), ("spine2", 0.13), ("spine3", 0.06), ("neck", 0.21), ("head", 0.10)):
        parent = {"spine1": pelvis, "spine2": out[:, J["spine1"]], "spine3": out[:, J["spine2"]],
                  "neck": out[:, J["spine3"]], "head": out[:, J["neck"]]}[name]
        out[:, J[name]] = parent + [0.0, up, 0.01]
    for side, sx, sign in (("left", 0.09, 1.0), ("right", -0.09, -1.0)):
        swing = sign * np.radians(25) * np.sin(phase)
        knee = np.radians(35) * np.clip(np.sin(phase + (0 if sign > 0 else np.pi) + np.pi / 2), 0, None)
        hip = pelvis + [sx, -0.07, 0.0]
        out[:, J[f"{side}_hip"]] = hip
        out[:, J[f"{side}_knee"]] = hip + rot_x(-swing, [0, -0.40, 0])
        out[:, J[f"{side}_ankle"]] = out[:, J[f"{side}_knee"]] + rot_x(-swing + knee, [0, -0.41, 0])
        out[:, J[f"{side}_foot"]] = out[:, J[f"{side}_ankle"]] + [0.0, -0.05, 0.13]
        spine3 = out[:, J["spine3"]]
        collar = spine3 + [sx * 0.8, 0.12, 0.0]
        out[:, J[f"{side}_collar"]] = collar
        out[:, J[f"{side}_shoulder"]] = collar + [sx * 1.3, 0.01, 0.0]
        out[:, J[f"{side}_elbow"]] = out[:, J[f"{side}_shoulder"]] + rot_x(swing, [0, -0.27, 0])
        out[:, J[f"{side}_wrist"]] = out[:, J[f"{side}_elbow"]] + rot_x(swing + 0.3, [0, -0.25, 0])
    out[..., 1] -= out[:, [J["left_foot"], J["right_foot"], J["left_ankle"], J["right_ankle"]], 1].min()
    return out


def _cut_bvh(text: str, frames: int) -> str:
    """The first ``frames`` frames of a BVH text (its Frames: header rewritten)."""
    head, _, motion = text.partition("MOTION")
    lines = motion.strip("\n").split("\n")
    rows = [ln for ln in lines[2:] if ln.strip()][:frames]
    return f"{head}MOTION\nFrames: {len(rows)}\n{lines[1].strip()}\n" + "\n".join(rows) + "\n"


def bvh_seeds(work: Path, real: int = 0) -> list[tuple[str, str]]:
    """(label, BVH text): our own exports and synthetic rigs, plus ``real`` takes from ../shared/mocap."""
    from omni.io import write_bvh
    from synthetic_rigs import RIGS, write_rig

    walk = synthetic_walk()
    seeds = []
    write_bvh(work / "ours.bvh", walk)
    seeds.append(("ours", (work / "ours.bvh").read_text()))
    for rig in ("mixamo", "cmu_asf", "bandai", "biped"):
        write_rig(work / f"{rig}.bvh", RIGS[rig](), walk)
        seeds.append((rig, (work / f"{rig}.bvh").read_text()))
    if real and MOCAP.is_dir():
        takes = sorted(MOCAP.rglob("*.bvh*"))
        for take in random.Random(0).sample(takes, min(real, len(takes))):
            raw = take.read_bytes()
            text = gzip.decompress(raw).decode("utf-8", "replace") if raw[:2] == b"\x1f\x8b" else raw.decode("utf-8", "replace")
            seeds.append((f"real:{take.name}", _cut_bvh(text, 150)))
    return seeds


def _gzip_bomb() -> bytes:
    """300 gzip members of 1 MB of spaces each after a valid header: 300 MB decompressed, ~300 kB."""
    member = gzip.compress(b" " * 2**20, compresslevel=9)
    head = gzip.compress(b"HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n}\n")
    return head + member * 300


# ------------------------------------------------------------------------------------ BVH mutations
def _deep_hierarchy(rng: random.Random) -> str:
    depth = rng.choice([50, 200, 1000, 3000, 20000])
    chans = rng.choice(["CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 0", ""])
    lines = ["HIERARCHY", "ROOT root", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    for i in range(depth):
        lines += [f"JOINT j{i}", "{", f"OFFSET 0 {rng.choice(['0.1', '1', '0'])} 0"] + ([chans] if chans else [])
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * rng.choice([depth + 1, depth, depth + 2])
    n_chan = 6 + depth * (3 if chans.startswith("CHANNELS 3") else 0)
    frames = rng.choice([1, 2, 3])
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.05"]
    lines += [" ".join("0" for _ in range(n_chan))] * frames
    return "\n".join(lines) + "\n"


def _wide_hierarchy(rng: random.Random) -> str:
    width = rng.choice([100, 1000, 5000])
    lines = ["HIERARCHY", "ROOT root", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition"]
    for i in range(width):
        lines += [f"JOINT k{i}" if rng.random() < 0.5 else "End Site", "{", "OFFSET 1 0 0", "}"]
    lines += ["}", "MOTION", "Frames: 2", "Frame Time: 0.05", "0 0 0", "0 0 0"]
    return "\n".join(lines) + "\n"


def _zero_channel_claim(rng: random.Random) -> str:
    """A skeleton with no channels at all whose header claims 2e9 frames (nothing to count)."""
    from omni.motion.skeleton import JOINT_NAMES, PARENTS, RAW_OFFSETS

    children = {i: [c for c, p in enumerate(PARENTS) if p == i] for i in range(len(PARENTS))}
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        out.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {JOINT_NAMES[j]}")
        out.append(pad + "{")
        out.append(f"{pad}  OFFSET {' '.join(str(v * 0.2) for v in RAW_OFFSETS[j])}")
        out.append(f"{pad}  CHANNELS 0")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            out.extend([pad + "  End Site", pad + "  {", pad + "    OFFSET 0 0.1 0", pad + "  }"])
        out.append(pad + "}")
    emit(0, 0)
    out += ["MOTION", f"Frames: {rng.choice(['2000000000', '50000000', '2'])}", "Frame Time: 0.0083333"]
    return "\n".join(out) + "\n"


def _numbers_in_motion(text: str) -> tuple[int, list[re.Match]]:
    start = text.find("Frame Time")
    start = text.find("\n", start) if start >= 0 else len(text)
    return start, list(re.finditer(r"-?\d+\.?\d*(?:e-?\d+)?", text[start:start + 20_000]))


def mutate_bvh(text: str, rng: random.Random) -> tuple[bytes, str]:
    """One hostile variant of a BVH text: (bytes, name of the mutation)."""
    kind = rng.choice(["truncate", "channels", "frames", "frame_time", "nan", "junk", "binary", "flip", "lines",
                       "deep", "wide", "zero_claim", "long", "gzip", "names", "offset", "crlf", "braces", "frame_width"])
    if kind == "truncate":
        out = text[: rng.randrange(len(text))]
    elif kind == "channels":
        found = list(re.finditer(r"CHANNELS (\d+)([^\n]*)", text))
        m = rng.choice(found)
        names = m.group(2).split()
        variant = rng.randrange(4)
        if variant == 0:
            rep = f"CHANNELS {rng.choice([0, 1, 2, 4, 6, 7, 99, -3, 10**12])}{m.group(2)}"
        elif variant == 1:
            rep = f"CHANNELS {len(names) - 1} {' '.join(names[:-1])}"
        elif variant == 2:
            rep = f"CHANNELS {len(names) + 1} {' '.join(names)} {rng.choice(['Wrotation', 'Xposition', 'xrotation', 'Xrot'])}"
        else:
            rep = f"CHANNELS {m.group(1)}"
        out = text[:m.start()] + rep + text[m.end():]
    elif kind == "frames":
        out = re.sub(r"Frames:[^\n]*", "Frames: " + rng.choice(HUGE_COUNTS), text, count=1)
    elif kind == "frame_time":
        out = re.sub(r"Frame Time:[^\n]*", "Frame Time: " + rng.choice(FRAME_TIMES), text, count=1)
    elif kind == "nan":
        start, nums = _numbers_in_motion(text)
        chars = list(text)
        for m in sorted(rng.sample(nums, min(len(nums), rng.randint(1, 5))), key=lambda m: -m.start()):
            chars[start + m.start():start + m.end()] = rng.choice(WEIRD_NUMBERS)
        out = "".join(chars)
    elif kind == "junk":
        pos = rng.randrange(len(text))
        junk = bytes(rng.randrange(256) for _ in range(rng.randint(1, 300))).decode("latin-1")
        out = text[:pos] + junk + text[pos:]
    elif kind == "binary":
        blob = bytes(rng.randrange(256) for _ in range(rng.randint(0, 4000)))
        return (b"HIERARCHY\n" + blob if rng.random() < 0.5 else blob), kind
    elif kind == "flip":
        raw = bytearray(text.encode("utf-8"))
        for _ in range(rng.randint(1, 20)):
            raw[rng.randrange(len(raw))] = rng.randrange(256)
        return bytes(raw), kind
    elif kind == "lines":
        lines = text.split("\n")
        for _ in range(rng.randint(1, 4)):
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
            op = rng.randrange(3)
            if op == 0:
                del lines[i]
            elif op == 1:
                lines.insert(i, lines[j])
            else:
                lines[i], lines[j] = lines[j], lines[i]
            if not lines:
                break
        out = "\n".join(lines)
    elif kind == "deep":
        out = _deep_hierarchy(rng)
    elif kind == "wide":
        out = _wide_hierarchy(rng)
    elif kind == "zero_claim":
        out = _zero_channel_claim(rng)
    elif kind == "long":
        head, _, motion = text.partition("MOTION")
        lines = [ln for ln in motion.split("\n")[3:] if ln.strip()]
        times = rng.choice([10, 100, 400]) if lines else 1
        rows = (lines * times)[: max(1, 800_000 // max(1, len(lines[0]) if lines else 1))]
        ft = re.search(r"Frame Time:[^\n]*", text)
        out = f"{head}MOTION\nFrames: {len(rows)}\n{ft.group(0) if ft else 'Frame Time: 0.05'}\n" + "\n".join(rows) + "\n"
    elif kind == "gzip":
        raw = gzip.compress(mutate_bvh(text, rng)[0] if rng.random() < 0.3 else text.encode())
        variant = rng.randrange(3)
        if variant == 0:
            return raw[: rng.randrange(len(raw))], "gzip_truncated"
        if variant == 1:
            return _BOMB, "gzip_bomb"
        return raw, "gzip"
    elif kind == "names":
        names = list(re.finditer(r"(JOINT|ROOT) ([^\n]*)", text))
        m = rng.choice(names)
        other = rng.choice(names).group(2)
        new = rng.choice([other, "", "x" * 100_000, "😀\u0000\u202e", "{", "}", "End Site", "MOTION"])
        out = text[:m.start()] + f"{m.group(1)} {new}" + text[m.end():]
    elif kind == "offset":
        found = list(re.finditer(r"OFFSET[^\n]*", text))
        m = rng.choice(found)
        rep = rng.choice(["OFFSET nan 0 0", "OFFSET 1e309 0 0", "OFFSET 0 0", "OFFSET 0 0 0 0", "OFFSET", "OFFSET a b c",
                          "OFFSET 1e300 1e300 1e300", "OFFSET -1e-300 0 0"])
        out = text[:m.start()] + rep + text[m.end():]
    elif kind == "crlf":
        out = text.replace("\n", rng.choice(["\r\n", "\r", "\n\n", "\t\n"]))
    elif kind == "braces":
        idx = [m.start() for m in re.finditer(r"[{}]", text.partition("MOTION")[0])]
        i = rng.choice(idx)
        out = text[:i] + rng.choice(["", "{", "}", "{{", "}}"]) + text[i + 1:]
    else:  # frame_width: one frame line longer or shorter
        start, _ = _numbers_in_motion(text)
        lines = text[start:].split("\n")
        rows = [i for i, ln in enumerate(lines) if ln.strip()]
        if rows:
            i = rng.choice(rows)
            tokens = lines[i].split()
            lines[i] = " ".join(tokens[:-rng.randint(1, 3)] if rng.random() < 0.5 else tokens + ["0"] * rng.randint(1, 3))
        out = text[:start] + "\n".join(lines)
    if rng.random() < 0.15 and kind not in ("deep", "wide", "zero_claim"):
        return mutate_bvh(out, rng)[0], kind + "+"
    return out.encode("utf-8", "surrogatepass"), kind


_BOMB = b""


# ------------------------------------------------------------------------------------ .npy mutations
def npy_seeds() -> list[np.ndarray]:
    from omni.motion.representation import joints_to_features

    walk = synthetic_walk(40).astype(np.float32)
    return [walk, walk[None], np.moveaxis(walk, 0, 2), joints_to_features(walk)]


def _npy_bytes(arr: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=allow_pickle)
    return buf.getvalue()


def mutate_npy(seeds: list[np.ndarray], rng: random.Random) -> tuple[bytes, str]:
    arr = rng.choice(seeds)
    kind = rng.choice(["values", "shape", "dtype", "header", "truncate", "flip", "pickle", "junk", "npz", "empty"])
    if kind == "values":
        a = arr.astype(np.float64).copy()
        flat = a.reshape(-1)
        for _ in range(rng.randint(1, 5)):
            flat[rng.randrange(flat.size)] = rng.choice([np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0])
        if rng.random() < 0.3:
            a = a * rng.choice([100.0, 0.01, -1.0, 1e30, 0.0])
        return _npy_bytes(a), kind
    if kind == "shape":
        shapes = [(0, 22, 3), (1, 22, 3), (2, 22, 3), (40, 21, 3), (40, 22, 4), (40, 263, 1), (40, 262), (3,), (),
                  (2, 2, 22, 3), (1, 1, 1, 1, 1), (22, 3, 1), (100_000, 22, 3)]
        shape = rng.choice(shapes)
        return _npy_bytes(np.zeros(shape, np.float32) if np.prod(shape) < 10_000_000 else np.zeros((1,), np.float32)), kind
    if kind == "dtype":
        dt = rng.choice([np.bool_, np.int8, np.uint64, np.float16, np.complex128, "U4", "S3", "M8[s]",
                         [("x", "f4"), ("y", "f4")], np.object_])
        try:
            a = arr.astype(dt)
        except (TypeError, ValueError):
            a = np.zeros(arr.shape, dt)
        return _npy_bytes(a, allow_pickle=a.dtype == object), kind
    if kind in ("header", "truncate", "flip", "junk"):
        raw = bytearray(_npy_bytes(arr))
        if kind == "header":
            head_len = int.from_bytes(raw[8:10], "little")
            header = raw[10:10 + head_len].decode("latin-1")
            header = rng.choice([
                lambda h: re.sub(r"'shape': \([^)]*\)", "'shape': (2000000000, 22, 3)", h),
                lambda h: re.sub(r"'shape': \([^)]*\)", "'shape': (99999999999, 99999999999)", h),
                lambda h: re.sub(r"'shape': \([^)]*\)", "'shape': (-1, 22, 3)", h),
                lambda h: h.replace("'descr': '<f4'", "'descr': '|O'"),
                lambda h: h.replace("'descr': '<f4'", "'descr': '<f8'"),
                lambda h: h.replace("False", "True"),
                lambda h: h.replace("{", "{'x': __import__('os').system('true'), "),
                lambda h: "[" * 5000,
            ])(header)
            body = raw[10 + head_len:]
            raw = bytearray(raw[:8] + len(header.encode("latin-1")).to_bytes(2, "little")) + header.encode("latin-1") + body
            if rng.random() < 0.2:
                raw[8:10] = (65535).to_bytes(2, "little")
        elif kind == "truncate":
            raw = raw[: rng.randrange(len(raw))]
        elif kind == "flip":
            for _ in range(rng.randint(1, 10)):
                raw[rng.randrange(min(len(raw), 200 if rng.random() < 0.7 else len(raw)))] = rng.randrange(256)
        else:
            raw = raw[:rng.randrange(len(raw))] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 500)))
        return bytes(raw), kind
    if kind == "pickle":
        return _npy_bytes(np.array([{"a": 1}, None], dtype=object), allow_pickle=True), kind
    if kind == "npz":
        buf = io.BytesIO()
        np.savez(buf, joints=arr)
        return buf.getvalue(), kind
    return b"\x93NUMPY" + bytes(rng.randrange(256) for _ in range(rng.randint(0, 40))), kind


# ------------------------------------------------------------------------------------ mesh mutations
def mesh_seeds(work: Path) -> list[tuple[str, bytes]]:
    """(suffix, bytes): the example scenes as GLB (ours), OBJ and PLY (trimesh's writers)."""
    import trimesh

    from omni.scene_library import EXAMPLE_SCENES

    out = []
    for name, make in EXAMPLE_SCENES.items():
        scene = make()
        scene.write_glb(work / f"{name}.glb")
        out.append((".glb", (work / f"{name}.glb").read_bytes()))
        mesh = trimesh.Trimesh(scene.vertices, scene.faces, process=False)
        out.append((".obj", mesh.export(file_type="obj").encode() if isinstance(mesh.export(file_type="obj"), str)
                    else mesh.export(file_type="obj")))
        out.append((".ply", mesh.export(file_type="ply", encoding=random.Random(0).choice(["binary", "ascii"]))))
        out.append((".ply", mesh.export(file_type="ply", encoding="ascii")))
    return out


def _glb_json(raw: bytes) -> tuple[dict, bytes] | None:
    if raw[:4] != b"glTF":
        return None
    n = int.from_bytes(raw[12:16], "little")
    return json.loads(raw[20:20 + n]), raw[20 + n:]


def _glb_pack(doc: dict, rest: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = len(js).to_bytes(4, "little") + b"JSON" + js + rest
    return b"glTF" + (2).to_bytes(4, "little") + (12 + len(body)).to_bytes(4, "little") + body


def mutate_mesh(seeds: list[tuple[str, bytes]], rng: random.Random) -> tuple[bytes, str, str]:
    suffix, raw = rng.choice(seeds)
    kind = rng.choice(["truncate", "flip", "junk", "header", "values", "indices", "gltf", "empty", "wrong_suffix"])
    if kind == "truncate":
        return raw[: rng.randrange(len(raw))], suffix, kind
    if kind == "flip":
        b = bytearray(raw)
        for _ in range(rng.randint(1, 30)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        return bytes(b), suffix, kind
    if kind == "junk":
        return bytes(rng.randrange(256) for _ in range(rng.randint(1, 5000))), suffix, kind
    if kind == "empty":
        return rng.choice([b"", b" ", b"\n" * 1000]), suffix, kind
    if kind == "wrong_suffix":
        return raw, rng.choice([".glb", ".obj", ".ply", ".gltf"]), kind
    if suffix == ".glb":
        parsed = _glb_json(raw)
        doc, rest = parsed
        if kind in ("header", "gltf"):
            target = rng.choice(["accessor_count", "buffer_len", "view_len", "uri", "offset", "chunk_len"])
            if target == "accessor_count":
                doc["accessors"][rng.randrange(len(doc["accessors"]))]["count"] = rng.choice([2_000_000_000, -1, 0, 10**20])
            elif target == "buffer_len":
                doc["buffers"][0]["byteLength"] = rng.choice([2_000_000_000, -5, 0])
            elif target == "view_len":
                doc["bufferViews"][rng.randrange(len(doc["bufferViews"]))]["byteLength"] = rng.choice([2**31, 10**12, 1])
            elif target == "uri":
                doc["buffers"][0]["uri"] = rng.choice(["/dev/zero", "../../../etc/passwd", "/etc/passwd",
                                                       "data:application/octet-stream;base64,AAAA", "http://127.0.0.1:1/x"])
            elif target == "offset":
                doc["bufferViews"][rng.randrange(len(doc["bufferViews"]))]["byteOffset"] = rng.choice([2**40, -8, 3])
            else:
                out = bytearray(_glb_pack(doc, rest))
                out[12:16] = rng.choice([2**31, 0, 1]).to_bytes(4, "little")
                return bytes(out), suffix, kind + ":" + target
            return _glb_pack(doc, rest), suffix, kind + ":" + target
        return mutate_mesh(seeds, rng)
    if suffix == ".ply" and raw.startswith(b"ply"):
        head, sep, body = raw.partition(b"end_header\n")
        if kind == "header":
            head = re.sub(rb"element (vertex|face) \d+", lambda m: b"element " + m.group(1) + b" "
                          + rng.choice([b"2000000000", b"0", b"-1", b"99999999999999"]), head, count=1)
            return head + sep + body, suffix, kind
        if kind == "indices" and b"ascii" in head:
            lines = body.split(b"\n")
            face_lines = [i for i, ln in enumerate(lines) if ln.startswith(b"3 ")]
            if face_lines:
                i = rng.choice(face_lines)
                lines[i] = rng.choice([b"3 0 1 99999999", b"3 -1 0 1", b"300 0 1 2", b"3 0 0", b"3 a b c"])
            return b"\n".join(lines), suffix, kind
        if kind == "values" and b"ascii" in head:
            lines = body.split(b"\n")
            i = rng.randrange(len(lines))
            lines[i] = rng.choice([b"nan nan nan", b"1e309 0 0", b"100 100 100", b"0 0"])
            return b"\n".join(lines), suffix, kind
        return head + sep + body[: rng.randrange(max(1, len(body)))], suffix, kind + ":cut"
    if suffix == ".obj":
        lines = raw.split(b"\n")
        if kind == "indices":
            faces = [i for i, ln in enumerate(lines) if ln.startswith(b"f ")]
            i = rng.choice(faces)
            lines[i] = rng.choice([b"f 1 2 99999999", b"f -99999 1 2", b"f 0 0 0", b"f 1", b"f a b c", b"f 1/2/3/4 5 6"])
        elif kind == "values":
            verts = [i for i, ln in enumerate(lines) if ln.startswith(b"v ")]
            i = rng.choice(verts)
            lines[i] = rng.choice([b"v nan 0 0", b"v 1e309 1 1", b"v 500 500 500", b"v 1", b"v"])
        else:
            faces = [i for i, ln in enumerate(lines) if ln.startswith(b"f ")]
            del lines[rng.choice(faces)]                      # an open mesh
        return b"\n".join(lines), suffix, kind
    return raw[: rng.randrange(len(raw))], suffix, kind + ":cut"


# ------------------------------------------------------------------------------------ the fuzz loop
class Fuzzer:
    """Seeds, a work folder and one ``case`` method per parser."""

    def __init__(self, work: Path, real: int, rng: random.Random) -> None:
        global _BOMB
        from ui.outputs import OutputStore

        self.work, self.rng = work, rng
        self.bvh = bvh_seeds(work, real)
        self.npy = npy_seeds()
        self.mesh = mesh_seeds(work)
        self.store = OutputStore(work / "outputs", max_age_s=3600, max_bytes=50 * 2**20)
        if not _BOMB:
            _BOMB = _gzip_bomb()
        self.counter = 0

    def _file(self, data: bytes, suffix: str) -> Path:
        self.counter += 1
        folder = self.work / "in" / f"u{self.counter % 50}"
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.iterdir():
            old.unlink()
        path = folder / f"upload{suffix}"
        path.write_bytes(data)
        self.last_path = path
        return path

    def _bvh_file(self) -> tuple[Path, str]:
        label, text = self.rng.choice(self.bvh)
        data, kind = mutate_bvh(text, self.rng)
        suffix = ".bvh.gz" if data[:2] == b"\x1f\x8b" else ".bvh"
        return self._file(data, suffix), f"{label}/{kind}"

    def _options(self) -> dict[str, Any]:
        r = self.rng
        if r.random() > 0.2:
            return {}
        key = r.choice(["fps", "scale", "up_axis", "trim_tpose", "floor", "joint_map"])
        value = r.choice({"fps": [0, -1, 1e-9, 1e9, float("nan"), "20", None, 120, True],
                          "scale": [0, -1, 1e-9, 1e9, float("inf"), 0.01, None],
                          "up_axis": ["y", "z", "-x", "w", "", None, 3],
                          "trim_tpose": [True, False, None, "yes"],
                          "floor": ["auto", "keep", "lowest_foot", "", None, 1],
                          "joint_map": ["mixamo", "topology", "nope", "", {}, {"pelvis": "Hips"}, {"pelvis": 3},
                                        {"pelvis": {"Hips": 2.0}}, "/etc/passwd", "{not json"]}[key])
        return {key: value}

    def case(self, parser: str) -> tuple[Callable[[], Any], str, list[str], list[str]]:
        """(call, mutation label, strings the message must contain one of, strings it must not)."""
        from omni.io import load_motion, read_bvh
        from omni.scene import Scene
        from ui.motion_import import import_upload

        if parser == "read_bvh":
            path, label = self._bvh_file()
            return (lambda: read_bvh(path)), label, [path.name], []
        if parser == "load_motion (BVH)":
            path, label = self._bvh_file()
            opts = self._options()
            return (lambda: load_motion(path, **opts)), label + (f" {opts}" if opts else ""), [path.name, *opts], []
        if parser == "import_upload (studio card)":
            path, label = self._bvh_file()
            if self.counter % 200 == 0:
                self.store.prune()
            return (lambda: import_upload(str(path), None, self.store, name="my take.bvh")), label, \
                ["my take.bvh"], [str(self.work), str(path.parent)]
        if parser == "load_motion (.npy)":
            data, label = mutate_npy(self.npy, self.rng)
            path = self._file(data, ".npy")
            opts = {k: v for k, v in self._options().items() if k in ("fps", "scale", "up_axis", "floor")}
            return (lambda: load_motion(path, **opts)), label + (f" {opts}" if opts else ""), [path.name, *opts], []
        data, suffix, label = mutate_mesh(self.mesh, self.rng)
        path = self._file(data, suffix)
        return (lambda: Scene.load(path, name="my scene" + suffix)), f"{suffix}/{label}", ["my scene"], \
            [str(self.work), str(path.parent)]


def fuzz(counts: dict[str, int], seed: int = 0, real: int = 0, time_limit: float = 10.0, mem_mb: float = 256.0,
         keep: Path | None = None) -> dict[str, Any]:
    """Run ``counts[parser]`` cases of each parser (names: ``BVH_PARSERS + SMALL_PARSERS``) in a
    shuffled order; returns the per-parser counts (see the module docstring). ``keep``: a folder
    to copy every failing input to."""
    rng = random.Random(seed)
    work = Path(tempfile.mkdtemp(prefix="fuzz_uploads_"))
    per: dict[str, dict[str, Any]] = {}
    old_handler = signal.signal(signal.SIGALRM, _alarm)
    t0 = time.perf_counter()
    try:
        fz = Fuzzer(work, real, rng)
        setup_s = time.perf_counter() - t0
        unknown = set(counts) - set(BVH_PARSERS + SMALL_PARSERS)
        if unknown:
            raise ValueError(f"counts: unknown parser {sorted(unknown)[0]!r}")
        plan = [p for p, n in counts.items() for _ in range(n)]
        rng.shuffle(plan)
        for done, parser in enumerate(plan):
            if done and done % 1000 == 0:
                print(f"{done:,} / {len(plan):,} cases, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            row = per.setdefault(parser, {"cases": 0, "accepted": 0, "value_errors": 0, "crashes": 0, "hangs": 0,
                                          "over_memory": 0, "unnamed_errors": 0, "leaks": 0, "seconds": 0.0, "max_seconds": 0.0,
                                          "max_mb": 0.0, "examples": []})
            call, label, named, private = fz.case(parser)
            row["cases"] += 1
            tracemalloc.start()       # traced only while the parser runs (tracing slows Python ~3x)
            start = time.perf_counter()
            signal.setitimer(signal.ITIMER_REAL, time_limit)
            try:
                call()
                row["accepted"] += 1
            except ValueError as e:
                signal.setitimer(signal.ITIMER_REAL, 0)
                row["value_errors"] += 1
                msg = str(e)
                if not any(n in msg for n in named) or len(msg) < 12:
                    row["unnamed_errors"] += 1
                    _example(row, f"unnamed [{label}]: {msg[:160]}")
                if any(p in msg for p in private) or "Traceback" in msg:
                    row["leaks"] += 1
                    _example(row, f"leak [{label}]: {msg[:160]}")
            except Hang:
                row["hangs"] += 1
                _example(row, f"hang [{label}]")
            except Exception as e:  # noqa: BLE001 - what the fuzzer is looking for
                signal.setitimer(signal.ITIMER_REAL, 0)
                row["crashes"] += 1
                _example(row, f"{type(e).__name__} [{label}]: {str(e)[:160]}")
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            failed = sum(row[k] for k in ("crashes", "hangs", "unnamed_errors", "leaks"))
            row["seconds"] = round(row["seconds"] + time.perf_counter() - start, 3)
            row["max_seconds"] = round(max(row["max_seconds"], time.perf_counter() - start), 3)
            peak = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
            row["max_mb"] = round(max(row["max_mb"], peak), 1)
            if peak > mem_mb:
                row["over_memory"] += 1
                _example(row, f"over memory {peak:.0f} MB [{label}]")
            if keep is not None and (peak > mem_mb or failed > row.get("_failed", 0)):
                keep.mkdir(parents=True, exist_ok=True)
                shutil.copy(fz.last_path, keep / f"{parser.split(' ')[0]}_{row['cases']}{''.join(fz.last_path.suffixes)}")
            row["_failed"] = failed
    finally:
        tracemalloc.stop()
        signal.signal(signal.SIGALRM, old_handler)
        shutil.rmtree(work, ignore_errors=True)
    for row in per.values():
        row.pop("_failed", None)
    return {"cases": sum(r["cases"] for r in per.values()), "seed": seed, "real_takes": real,
            "seconds": round(time.perf_counter() - t0, 1), "setup_seconds": round(setup_s, 1), "time_limit_s": time_limit, "mem_limit_mb": mem_mb,
            "parsers": per}


def merge(reports: list[dict[str, Any]]) -> dict[str, Any]:
    """One report from runs of the fuzzer on disjoint parsers or seeds (counts add up)."""
    out = {"command": " && ".join(r["command"] for r in reports), "cases": 0, "seed": [r["seed"] for r in reports],
           "real_takes": max(r["real_takes"] for r in reports), "seconds": 0.0, "setup_seconds": 0.0,
           "time_limit_s": min(r["time_limit_s"] for r in reports), "mem_limit_mb": min(r["mem_limit_mb"] for r in reports),
           "parsers": {}}
    for r in reports:
        out["cases"] += r["cases"]
        out["seconds"] = round(out["seconds"] + r["seconds"], 1)
        out["setup_seconds"] = round(out["setup_seconds"] + r.get("setup_seconds", 0.0), 1)
        for name, row in r["parsers"].items():
            acc = out["parsers"].setdefault(name, {k: (0.0 if isinstance(v, float) else [] if isinstance(v, list) else 0)
                                                   for k, v in row.items()})
            for k, v in row.items():
                if k in ("max_seconds", "max_mb"):
                    acc[k] = max(acc[k], v)
                elif k == "examples":
                    acc[k] = (acc[k] + v)[:5]
                else:
                    acc[k] = round(acc[k] + v, 3) if isinstance(v, float) else acc[k] + v
    return out


def _example(row: dict[str, Any], text: str) -> None:
    if len(row["examples"]) < 5:
        row["examples"].append(text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000, help="cases for each BVH parser")
    ap.add_argument("--small-cases", type=int, default=2_000, help="cases for the .npy and mesh parsers")
    ap.add_argument("--real", type=int, default=4, help="real takes from ../shared/mocap among the seeds")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit", type=float, default=10.0)
    ap.add_argument("--mem-mb", type=float, default=256.0)
    ap.add_argument("--parsers", default="", help="comma-separated subset (default: all)")
    ap.add_argument("--counts", default="", help='JSON cases per parser, e.g. \'{"read_bvh": 10000}\' (overrides)')
    ap.add_argument("--merge", type=Path, nargs="+", default=None,
                    help="write the sum of these reports (runs of disjoint parsers / seeds) to --out and exit")
    ap.add_argument("--keep", type=Path, default=None, help="copy failing inputs to this folder")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "fuzz_uploads.json")
    args = ap.parse_args()
    if args.merge:
        rep = merge([json.loads(p.read_text()) for p in args.merge])
        args.out.write_text(json.dumps(rep, indent=1))
        print(f"merged {len(args.merge)} reports ({rep['cases']} cases) into {args.out}")
        return 0
    counts = {p: args.cases if p in BVH_PARSERS else args.small_cases for p in BVH_PARSERS + SMALL_PARSERS
              if not args.parsers or p.split(" ")[0] in args.parsers.split(",")}
    counts = {**counts, **json.loads(args.counts)} if args.counts else counts
    counts = {p: n for p, n in counts.items() if n > 0}
    rep = fuzz(counts, args.seed, args.real, args.time_limit, args.mem_mb, args.keep)
    print("parser | cases | accepted | ValueError | crashes | hangs | over memory | unnamed | leaks | max s | max MB")
    for name, r in rep["parsers"].items():
        print(f"{name} | {r['cases']} | {r['accepted']} | {r['value_errors']} | {r['crashes']} | {r['hangs']} | "
              f"{r['over_memory']} | {r['unnamed_errors']} | {r['leaks']} | {r['max_seconds']} | {r['max_mb']}")
        for ex in r["examples"]:
            print(f"    {ex}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"command": shlex.join(["python", "benchmarks/fuzz_uploads.py", *sys.argv[1:]]), **rep},
                                   indent=1))
    bad = sum(r["crashes"] + r["hangs"] + r["over_memory"] + r["unnamed_errors"] + r["leaks"]
              for r in rep["parsers"].values())
    print(f"{rep['cases']} cases in {rep['seconds']} s; crashes + hangs + over memory + unnamed + leaks: {bad}; "
          f"wrote {args.out}")
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
