"""Scene meshes: load, validate, measure signed distance, find surfaces, export.

A scene is a set of closed triangle meshes (furniture, walls, steps) in the motion's world
frame: metres, y up, the floor at y = 0 (the floor itself is not part of the scene: the GLB
export draws it, and the realism metrics measure it), the motion starting at the x–z origin
facing +z. ``Scene.load`` reads GLB / glTF, OBJ and PLY with trimesh and refuses files that are
too large, empty, not meshes, out of scale, or not closed (signed distance needs a closed
surface); every error names the file.

Two distances, one meaning (> 0 outside, < 0 inside, metres):

* :meth:`Scene.signed_distance` — exact: the closest point on any triangle, inside / outside
  from the generalised winding number. Used by reports and contact helpers.
* :meth:`Scene.sdf_grid` — a voxel grid of the same signed distance (:class:`SDFGrid`, pitch
  ``SDF_PITCH``, inside from ray parity per connected component, distances from Euclidean
  distance transforms), queried with differentiable trilinear interpolation inside spatial
  guidance (:mod:`omni.constraints`, ``no_penetration``). Accurate to about one voxel.
"""
from __future__ import annotations

import hashlib
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

__all__ = ["Scene", "ScenePart", "SDFGrid", "SurfaceHit", "load_scene", "MAX_SCENE_BYTES", "MAX_SCENE_FACES",
           "SCENE_SUFFIXES", "SDF_PITCH"]

MAX_SCENE_BYTES: int = 8 * 2**20      # uploads and library loads alike
MAX_SCENE_FACES: int = 100_000
MAX_COMPONENTS: int = 512
SCENE_SUFFIXES: tuple[str, ...] = (".glb", ".gltf", ".obj", ".ply")
XZ_LIMIT: float = 20.0                # as omni.control
Y_RANGE: tuple[float, float] = (-1.0, 5.0)
SDF_PITCH: float = 0.03               # metres: voxel size of the guidance grid
SDF_PAD: float = 0.3                  # grid margin around the scene
MAX_VOXELS: int = 3_000_000           # a larger scene gets a coarser grid
_CHUNK = 250_000                      # point-triangle pairs per numpy batch (~100 MB of temporaries)
_GRIDS: dict[tuple[str, float], "SDFGrid"] = {}   # fingerprint, pitch -> grid (a few MB each)
_MAX_GRIDS = 8
_PALETTE = ((0.72, 0.58, 0.42, 1.0), (0.55, 0.62, 0.70, 1.0), (0.80, 0.76, 0.68, 1.0),
            (0.60, 0.70, 0.55, 1.0), (0.75, 0.55, 0.55, 1.0))


@dataclass(frozen=True)
class ScenePart:
    """One named closed mesh: ``vertices (V, 3)`` float64 metres, ``faces (F, 3)`` int64 (outward
    winding), ``color`` RGBA in 0..1."""
    name: str
    vertices: np.ndarray
    faces: np.ndarray
    color: tuple[float, float, float, float] = _PALETTE[0]


@dataclass(frozen=True)
class SurfaceHit:
    """A point on the scene's surface, its outward unit normal and the part it belongs to."""
    point: np.ndarray
    normal: np.ndarray
    part: str


class SDFGrid:
    """Signed distance sampled on a regular grid: ``values [nz, ny, nx]`` float32 metres at
    ``origin + (ix, iy, iz)·pitch``. :meth:`query` interpolates trilinearly (differentiable);
    points beyond the grid get the border value (≥ ``SDF_PAD`` − pitch from any surface)."""

    def __init__(self, values: np.ndarray, origin: np.ndarray, pitch: float) -> None:
        self.values = np.asarray(values, dtype=np.float32)
        self.origin = np.asarray(origin, dtype=np.float64)
        self.pitch = float(pitch)
        self._volume: dict[tuple[torch.device, torch.dtype], torch.Tensor] = {}

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.values.shape)  # type: ignore[return-value]

    def query(self, points: torch.Tensor) -> torch.Tensor:
        """``points [..., 3]`` metres → signed distance ``[...]`` (same dtype / device)."""
        key = (points.device, points.dtype)
        if key not in self._volume:
            self._volume[key] = torch.as_tensor(self.values, dtype=points.dtype, device=points.device)[None, None]
        vol = self._volume[key]
        nz, ny, nx = self.values.shape
        size = points.new_tensor([nx - 1, ny - 1, nz - 1])
        idx = (points - points.new_tensor(self.origin)) / self.pitch
        norm = 2.0 * idx / size - 1.0                          # x → W, y → H, z → D
        grid = norm.reshape(1, -1, 1, 1, 3)
        out = torch.nn.functional.grid_sample(vol, grid, mode="bilinear", padding_mode="border", align_corners=True)
        return out.reshape(points.shape[:-1])


class Scene:
    """Closed meshes in the motion's world frame. Build with :meth:`load` or :meth:`from_parts`."""

    def __init__(self, parts: Sequence[ScenePart], name: str = "scene") -> None:
        if not parts:
            raise ValueError(f"scene {name!r}: has no mesh")
        self.name = str(name)
        self.parts = tuple(parts)
        offsets = np.cumsum([0] + [len(p.vertices) for p in self.parts])
        self.vertices = np.concatenate([p.vertices for p in self.parts]).astype(np.float64)
        self.faces = np.concatenate([p.faces + o for p, o in zip(self.parts, offsets[:-1])]).astype(np.int64)
        self.part_of_face = np.concatenate([np.full(len(p.faces), i) for i, p in enumerate(self.parts)])
        self._tri = self.vertices[self.faces]                  # (F, 3, 3)
        self._components = _components(self.faces)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_parts(cls, parts: Sequence[tuple[str, Any] | ScenePart], name: str = "scene") -> "Scene":
        """Parts as :class:`ScenePart` or ``(name, trimesh.Trimesh | (vertices, faces))``; each
        must be closed (validated as for :meth:`load`)."""
        out = []
        for i, p in enumerate(parts):
            if isinstance(p, ScenePart):
                out.append(p)
                continue
            pname, mesh = p
            if isinstance(mesh, tuple):
                v, f = mesh
            else:
                v, f = mesh.vertices, mesh.faces
            out.append(ScenePart(str(pname), np.asarray(v, np.float64), np.asarray(f, np.int64),
                                 _PALETTE[i % len(_PALETTE)]))
        scene = cls(out, name)
        scene.validate(name)
        return scene

    @classmethod
    def load(cls, path: str | Path, name: str | None = None, max_bytes: int = MAX_SCENE_BYTES) -> "Scene":
        """Read a GLB / glTF / OBJ / PLY file (≤ ``max_bytes``); ValueError naming the file."""
        p = Path(path)
        label = name or p.name
        if p.suffix.lower() not in SCENE_SUFFIXES:
            raise ValueError(f"scene {label}: must be one of {', '.join(SCENE_SUFFIXES)}, got {p.suffix or 'no suffix'!r}")
        try:
            size = p.stat().st_size
        except OSError:
            raise ValueError(f"scene {label}: file not found") from None
        if size == 0:
            raise ValueError(f"scene {label}: the file is empty")
        if size > max_bytes:
            raise ValueError(f"scene {label}: {size / 2**20:.1f} MB is more than the {max_bytes / 2**20:g} MB limit")
        import trimesh

        suffix = p.suffix.lower()
        data = p.read_bytes()
        if suffix in (".glb", ".gltf"):
            _check_gltf(data, suffix, label)
        try:
            # From memory with no resolver: nothing the file names (glTF buffers, OBJ mtllib) is
            # read from the server's disk, and trimesh's messages carry no server path.
            loaded = trimesh.load(io.BytesIO(data), file_type=suffix.lstrip("."), force="scene", process=False,
                                  resolver=None)
            parts = []
            for node in loaded.graph.nodes_geometry:
                transform, gname = loaded.graph[node]
                geom = loaded.geometry.get(gname)
                if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
                    continue
                vertices, faces = np.asarray(geom.vertices, np.float64), np.asarray(geom.faces, np.int64)
                if not np.isfinite(vertices).all() or not np.isfinite(np.asarray(transform, np.float64)).all():
                    raise ValueError(f"scene {label}: has NaN or infinite vertices")
                if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= len(vertices):
                    raise ValueError(f"scene {label}: a face refers to a vertex the file does not have")
                mesh = geom.copy()
                mesh.apply_transform(transform)
                mesh.merge_vertices(merge_tex=True, merge_norm=True)
                part = str(node)[len("scene_"):] if str(node).startswith("scene_") else str(node)  # our own GLBs
                parts.append(ScenePart(part[:80], np.asarray(mesh.vertices, np.float64),
                                       np.asarray(mesh.faces, np.int64), _part_color(geom, len(parts))))
                if sum(len(q.faces) for q in parts) > MAX_SCENE_FACES:
                    raise ValueError(f"scene {label}: more than {MAX_SCENE_FACES:,} triangles")
        except ValueError as err:
            if str(err).startswith(f"scene {label}:"):
                raise
            raise ValueError(f"scene {label}: not a readable mesh file (ValueError: {str(err)[:120]})") from None
        except Exception as err:  # noqa: BLE001 - trimesh raises many kinds for a broken file
            raise ValueError(f"scene {label}: not a readable mesh file ({type(err).__name__}: {str(err)[:120]})") from None
        if not parts:
            raise ValueError(f"scene {label}: contains no triangle mesh")
        scene = cls(parts, Path(label).stem)
        scene.validate(label)
        return scene

    def validate(self, label: str) -> None:
        """Finite, within the world's limits, every connected component closed and oriented."""
        if not np.isfinite(self.vertices).all():
            raise ValueError(f"scene {label}: has NaN or infinite vertices")
        if len(self.faces) > MAX_SCENE_FACES:
            raise ValueError(f"scene {label}: {len(self.faces):,} triangles is more than {MAX_SCENE_FACES:,}")
        lo, hi = self.vertices.min(0), self.vertices.max(0)
        if max(abs(lo[0]), abs(hi[0]), abs(lo[2]), abs(hi[2])) > XZ_LIMIT or lo[1] < Y_RANGE[0] or hi[1] > Y_RANGE[1]:
            raise ValueError(f"scene {label}: spans x {lo[0]:.2f}..{hi[0]:.2f}, y {lo[1]:.2f}..{hi[1]:.2f}, "
                             f"z {lo[2]:.2f}..{hi[2]:.2f} m; scenes are metres with y up, within ±{XZ_LIMIT:g} m "
                             f"in x / z and {Y_RANGE[0]:g}..{Y_RANGE[1]:g} m in y (centimetres or z-up?)")
        if len(self._components) > MAX_COMPONENTS:
            raise ValueError(f"scene {label}: {len(self._components)} separate pieces is more than {MAX_COMPONENTS}")
        for comp in self._components:
            open_edges = _open_edges(self.faces[comp])
            if open_edges:
                part = self.parts[int(self.part_of_face[comp[0]])].name
                raise ValueError(f"scene {label}: part {part!r} is not a closed, manifold surface ({open_edges} edges "
                                 "are not shared by exactly two triangles); signed distance needs closed meshes")
        volumes = np.array([_volume(self._tri[c]) for c in self._components])
        flipped = volumes < 0
        if flipped.any():        # inward winding: turn those components inside out
            for c in (c for c, f in zip(self._components, flipped) if f):
                self.faces[c] = self.faces[c][:, ::-1]
            self._tri = self.vertices[self.faces]
        if (np.abs(volumes) < 1e-9).any():
            raise ValueError(f"scene {label}: has a piece with no volume (flat or degenerate)")

    # ------------------------------------------------------------------ queries
    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(0), self.vertices.max(0)

    @property
    def fingerprint(self) -> str:
        h = hashlib.sha1(self.vertices.astype(np.float32).tobytes())
        h.update(self.faces.astype(np.int32).tobytes())
        return h.hexdigest()[:16]

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Exact signed distance ``(P,)`` of ``points (P, 3)`` (metres; > 0 outside).

        Outside, the distance to the nearest triangle; inside (total winding number > ½), minus
        it. Where closed parts touch or overlap, a point inside is measured to the nearest face
        of any part, a lower bound of its depth in their union (the grid measures the union)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        dist = np.full(len(p), np.inf)
        wind = np.zeros(len(p))
        tri = self._tri
        step = max(1, _CHUNK // max(len(tri), 1))
        for i in range(0, len(p), step):
            q = p[i:i + step]
            closest = _closest_on_triangles(q, tri)                  # (Q, F, 3)
            dist[i:i + step] = np.linalg.norm(closest - q[:, None], axis=-1).min(1)
            wind[i:i + step] = _winding(q, tri)
        return np.where(wind > 0.5, -dist, dist)

    def contains(self, points: np.ndarray) -> np.ndarray:
        return self.signed_distance(points) < 0

    def surface_below(self, x: float, z: float, y_from: float | None = None) -> SurfaceHit | None:
        """The highest upward-facing surface point at (x, z) below ``y_from`` (None: any height),
        e.g. a chair's seat or a step's tread; None when the column misses the scene."""
        tri = self._tri
        hit = _vertical_hits(np.array([[x, z]], np.float64), tri)    # (1, F) y or nan
        ys = hit[0]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        up = n[:, 1] > 1e-12
        ok = np.isfinite(ys) & up
        if y_from is not None:
            ok &= ys <= y_from + 1e-9
        if not ok.any():
            return None
        f = int(np.argmax(np.where(ok, ys, -np.inf)))
        normal = n[f] / np.linalg.norm(n[f])
        return SurfaceHit(np.array([x, ys[f], z]), normal, self.parts[int(self.part_of_face[f])].name)

    def closest_surface(self, point: Sequence[float]) -> SurfaceHit:
        """The surface point nearest to ``point`` with its outward normal."""
        q = np.asarray(point, np.float64).reshape(1, 3)
        closest = _closest_on_triangles(q, self._tri)[0]             # (F, 3)
        d = np.linalg.norm(closest - q[0], axis=-1)
        f = int(np.argmin(d))
        n = np.cross(self._tri[f, 1] - self._tri[f, 0], self._tri[f, 2] - self._tri[f, 0])
        return SurfaceHit(closest[f], n / np.linalg.norm(n), self.parts[int(self.part_of_face[f])].name)

    def height_map(self, resolution: float = 0.05, bounds: tuple[Sequence[float], Sequence[float]] | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Top-down heights: ``(heights [nz, nx] metres (0 where empty), xs [nx], zs [nz])``."""
        lo, hi = self.bounds if bounds is None else (np.asarray(bounds[0]), np.asarray(bounds[1]))
        xs = np.arange(lo[0], hi[0] + resolution / 2, resolution)
        zs = np.arange(lo[2], hi[2] + resolution / 2, resolution)
        cols = np.stack(np.meshgrid(xs, zs), -1).reshape(-1, 2)
        ys = _vertical_hits(cols, self._tri)
        top = np.where(np.isfinite(ys), ys, -np.inf).max(1)
        return np.where(np.isfinite(top), np.maximum(top, 0.0), 0.0).reshape(len(zs), len(xs)), xs, zs

    # ------------------------------------------------------------------ the guidance grid
    def sdf_grid(self, pitch: float = SDF_PITCH) -> SDFGrid:
        """The signed distance on a voxel grid around the scene (cached per geometry and pitch:
        the same scene loaded twice is gridded once)."""
        key = (self.fingerprint, float(pitch))
        if key in _GRIDS:
            return _GRIDS[key]
        from scipy.ndimage import distance_transform_edt

        lo, hi = self.bounds
        lo, hi = lo - SDF_PAD, hi + SDF_PAD
        step = max(pitch, (float(np.prod(hi - lo)) / MAX_VOXELS) ** (1 / 3))
        n = np.maximum(np.ceil((hi - lo) / step).astype(int) + 1, 2)
        xs, ys, zs = (lo[a] + step * np.arange(n[a]) for a in range(3))
        inside = np.zeros((n[2], n[1], n[0]), bool)             # [z, y, x]
        cols = np.stack(np.meshgrid(xs, zs), -1).reshape(-1, 2)  # (nz * nx, 2): x fastest
        # Ray parity per closed component (overlapping components would cancel each other out).
        for comp in self._components:
            tri = self._tri[comp]
            tlo, thi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
            sel = ((cols[:, 0] >= tlo[0] - step) & (cols[:, 0] <= thi[0] + step) &
                   (cols[:, 1] >= tlo[2] - step) & (cols[:, 1] <= thi[2] + step))
            if not sel.any():
                continue
            hits = _vertical_hits(cols[sel], tri)               # (C, Fc) y or nan
            counts = np.zeros((int(sel.sum()), n[1] + 1), np.int32)
            r, c = np.nonzero(np.isfinite(hits))
            cell = np.clip(np.ceil((hits[r, c] - ys[0]) / step).astype(int), 0, n[1])
            np.add.at(counts, (r, cell), 1)
            parity = (np.cumsum(counts, 1)[:, :n[1]] % 2).astype(bool)   # crossings below each y
            block = np.zeros((n[2] * n[0], n[1]), bool)
            block[sel] = parity
            inside |= block.reshape(n[2], n[0], n[1]).transpose(0, 2, 1)
        outside_d = distance_transform_edt(~inside, sampling=step)
        inside_d = distance_transform_edt(inside, sampling=step)
        values = np.where(inside, -(inside_d - step / 2), outside_d - step / 2)
        grid = SDFGrid(values.astype(np.float32), lo, step)
        while len(_GRIDS) >= _MAX_GRIDS:
            _GRIDS.pop(next(iter(_GRIDS)))
        _GRIDS[key] = grid
        return grid

    # ------------------------------------------------------------------ export
    def glb_parts(self) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray, tuple[float, ...]]]:
        """Flat-shaded parts for :func:`omni.export.glb.build_gltf`: ``(name, positions (3F, 3),
        normals (3F, 3), indices (3F,) uint32, rgba)``."""
        out = []
        for p in self.parts:
            tri = p.vertices[p.faces]                                 # (F, 3, 3)
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
            pos = tri.reshape(-1, 3).astype(np.float32)
            nrm = np.repeat(n, 3, 0).astype(np.float32)
            out.append((p.name, pos, nrm, np.arange(len(pos), dtype=np.uint32), tuple(p.color)))
        return out

    def write_glb(self, path: str | Path) -> Path:
        """The scene alone as a static GLB (its parts as named nodes), written atomically."""
        import pygltflib as g

        from omni.export.glb import atomic_path, scene_gltf

        gltf: g.GLTF2 = scene_gltf(self.glb_parts())
        with atomic_path(path) as tmp:
            gltf.save_binary(str(tmp))
        return Path(path)

    def summary(self) -> dict[str, Any]:
        lo, hi = self.bounds
        return {"name": self.name, "parts": [p.name for p in self.parts], "triangles": int(len(self.faces)),
                "bounds_m": [lo.round(3).tolist(), hi.round(3).tolist()]}


def load_scene(path: str | Path, name: str | None = None) -> Scene:
    """Shorthand for :meth:`Scene.load`."""
    return Scene.load(path, name)


# ---------------------------------------------------------------------------- file checks
def _check_gltf(data: bytes, suffix: str, label: str) -> None:
    """Refuse a GLB / glTF whose container lies about its sizes or that names other files
    (``buffers[i].uri`` / ``images[i].uri`` other than embedded ``data:``): an upload is one
    file, and nothing on the server's disk may be read in its name."""
    if suffix == ".glb":
        if len(data) < 20 or data[:4] != b"glTF":
            raise ValueError(f"scene {label}: not a readable mesh file (no GLB header)")
        total, json_len = int.from_bytes(data[8:12], "little"), int.from_bytes(data[12:16], "little")
        if total > len(data) or json_len > len(data) - 20 or data[16:20] != b"JSON":
            raise ValueError(f"scene {label}: not a readable mesh file (the GLB header claims {total:,} bytes with a "
                             f"{json_len:,}-byte JSON chunk but the file has {len(data):,}: truncated or corrupt)")
        doc_bytes = data[20:20 + json_len]
    else:
        doc_bytes = data
    try:
        doc = json.loads(doc_bytes)
    except (ValueError, RecursionError):
        raise ValueError(f"scene {label}: not a readable mesh file (malformed glTF JSON)") from None
    if not isinstance(doc, dict):
        raise ValueError(f"scene {label}: not a readable mesh file (the glTF JSON is not an object)")
    for key in ("buffers", "images"):
        items = doc.get(key) or []
        if not isinstance(items, list):
            raise ValueError(f"scene {label}: glTF {key} must be a list")
        for i, item in enumerate(items):
            uri = item.get("uri") if isinstance(item, dict) else None
            if uri is not None and not (isinstance(uri, str) and uri.startswith("data:")):
                raise ValueError(f"scene {label}: glTF {key}[{i}].uri names another file ({str(uri)[:60]!r}); "
                                 "upload a .glb, or a .gltf with its data embedded")
            length = item.get("byteLength") if isinstance(item, dict) and key == "buffers" else 0
            if not isinstance(length, int) or isinstance(length, bool) or not 0 <= length <= len(data):
                raise ValueError(f"scene {label}: glTF buffers[{i}].byteLength {length!r} does not fit in the "
                                 f"{len(data):,}-byte file")


# ---------------------------------------------------------------------------- geometry kernels
def _part_color(geom: Any, i: int) -> tuple[float, float, float, float]:
    try:
        mat = geom.visual.material
        c = getattr(mat, "baseColorFactor", None)
        if c is not None and len(c) == 4:
            c = np.asarray(c, float)
            return tuple((c / 255.0 if c.max() > 1 else c).tolist())  # type: ignore[return-value]
    except AttributeError:
        pass
    return _PALETTE[i % len(_PALETTE)]


def _components(faces: np.ndarray) -> list[np.ndarray]:
    """Face indices of each connected component (faces sharing a vertex)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    nv = int(faces.max()) + 1
    f = np.arange(len(faces))
    graph = coo_matrix((np.ones(3 * len(faces)), (np.repeat(f, 3), faces.reshape(-1))), shape=(len(faces), nv))
    adjacency = (graph @ graph.T).tocsr()
    _, labels = connected_components(adjacency, directed=False)
    return [np.nonzero(labels == k)[0] for k in range(labels.max() + 1)]


def _open_edges(faces: np.ndarray) -> int:
    """Undirected edges not shared by exactly two faces (0 for a closed 2-manifold)."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int((counts != 2).sum())


def _volume(tri: np.ndarray) -> float:
    """Signed volume of a closed triangle set ``(F, 3, 3)`` (> 0 for outward winding)."""
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def _closest_on_triangles(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Closest point on each triangle ``tri (F, 3, 3)`` to each point ``p (P, 3)`` → ``(P, F, 3)``
    (Ericson, Real-Time Collision Detection §5.1.5, vectorised)."""
    a, b, c = tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]
    q = p[:, None]
    ab, ac, ap = b - a, c - a, q - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp = q - b
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    cp = q - c
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v_in, w_in = vb * denom, vc * denom
        out = a + ab * v_in[..., None] + ac * w_in[..., None]                      # interior
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    cases = [
        ((d1 <= 0) & (d2 <= 0), a + 0 * ab),                                          # vertex a
        ((d3 >= 0) & (d4 <= d3), b + 0 * ab),                                         # vertex b
        ((d6 >= 0) & (d5 <= d6), c + 0 * ab),                                         # vertex c
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * np.nan_to_num(t_ab)[..., None]),  # edge ab
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * np.nan_to_num(t_ac)[..., None]),  # edge ac
        ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), b + (c - b) * np.nan_to_num(t_bc)[..., None]),  # edge bc
    ]
    done = np.zeros(out.shape[:-1], bool)
    for cond, value in cases:
        take = cond & ~done
        out = np.where(take[..., None], value, out)
        done |= take
    return out


def _winding(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Generalised winding number ``(P,)`` of outward-wound closed triangles at points ``p``
    (Jacobson et al. 2013: Σ solid angles / 4π; ≈ 1 inside, ≈ 0 outside)."""
    a = tri[None, :, 0] - p[:, None]
    b = tri[None, :, 1] - p[:, None]
    c = tri[None, :, 2] - p[:, None]
    la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    div = la * lb * lc + (a * b).sum(-1) * lc + (b * c).sum(-1) * la + (c * a).sum(-1) * lb
    return (2.0 * np.arctan2(det, div)).sum(1) / (4.0 * math.pi)


def _vertical_hits(cols: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Heights where vertical lines through ``cols (C, 2)`` (x, z) cross each triangle
    ``(F, 3, 3)``: ``(C, F)``, NaN where they miss. Columns are nudged by an irrational
    sub-micrometre offset so that a line never runs exactly along an edge."""
    c = cols + np.array([3.1e-7, 1.7e-7])
    out = np.full((len(c), len(tri)), np.nan)
    step = max(1, _CHUNK // max(len(tri), 1))
    x0, z0 = tri[None, :, 0, 0], tri[None, :, 0, 2]
    e1x, e1z = tri[None, :, 1, 0] - x0, tri[None, :, 1, 2] - z0
    e2x, e2z = tri[None, :, 2, 0] - x0, tri[None, :, 2, 2] - z0
    det = e1x * e2z - e2x * e1z
    flat = np.abs(det) < 1e-14                                   # vertical triangles never cross
    y0, e1y, e2y = tri[None, :, 0, 1], tri[None, :, 1, 1] - tri[None, :, 0, 1], tri[None, :, 2, 1] - tri[None, :, 0, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(flat, 0.0, 1.0 / np.where(flat, 1.0, det))
        for i in range(0, len(c), step):
            px, pz = c[i:i + step, 0:1] - x0, c[i:i + step, 1:2] - z0
            u = (px * e2z - e2x * pz) * inv
            v = (e1x * pz - px * e1z) * inv
            ok = (u >= 0) & (v >= 0) & (u + v <= 1) & ~flat
            out[i:i + step] = np.where(ok, y0 + u * e1y + v * e2y, np.nan)
    return out
