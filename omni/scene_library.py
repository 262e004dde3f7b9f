"""The example scenes we build ourselves (closed boxes, metres, y up, floor at y = 0).

``python scripts/build_scenes.py`` writes them to ``examples/scenes/*.glb``; the scene presets
(``examples/scenes/*.json``) and the tests use those files, and ``tests/test_scene.py`` checks
that they are exactly what these functions build.

* ``room`` — a 5 × 5 m room (walls behind, left, right and ahead of the start) with an armchair
  whose seat centre is the official "walk to a chair and sit" demo's point (1.0, ·, 1.2), facing
  back towards the start, and a table at (−1.0, 2.2).
* ``low_doorway`` — a thick wall ahead with a 0.9 m wide, 1.0 m deep passage whose ceiling is
  at 1.45 m: a standing head (≈ 1.6 m) has to duck under it.
* ``stairs`` — four 15 cm steps (30 cm treads) up to a 60 cm landing, straight ahead.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from omni.scene import Scene, ScenePart

__all__ = ["EXAMPLE_SCENES", "room", "low_doorway", "stairs", "CHAIR", "SEAT_HEIGHT", "ARMREST_HEIGHT"]

WOOD = (0.62, 0.45, 0.30, 1.0)
FABRIC = (0.36, 0.46, 0.62, 1.0)
WALL = (0.82, 0.80, 0.76, 0.35)    # see-through: the room's furniture shows from any side
STONE = (0.66, 0.66, 0.70, 1.0)

SEAT_HEIGHT: float = 0.45          # top of the chair's seat
ARMREST_HEIGHT: float = 0.66       # top of its armrests
TABLE_HEIGHT: float = 0.76
CHAIR: dict[str, float] = {"x": 1.0, "z": 1.2, "yaw_deg": math.degrees(math.atan2(-1.0, -1.2))}
"""Seat centre (the official demo's pelvis point) and facing (its front looks back at the start)."""


OVERLAP: float = 0.005   # touching boxes overlap by 5 mm: no two share a corner, so a loaded
                         # (vertex-merged) scene keeps every box a separate closed component


def _box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-wound axis-aligned box: (vertices (8, 3), faces (12, 3))."""
    lo_, hi_ = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    v = lo_ + corners * (hi_ - lo_)
    # index = 4x + 2y + z
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],      # x = lo, x = hi
                      [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],      # y = lo, y = hi
                      [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])     # z = lo, z = hi
    return v, faces


def _merge(boxes: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    vs, fs, off = [], [], 0
    for v, f in boxes:
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(fs)


def _place(mesh: tuple[np.ndarray, np.ndarray], yaw_deg: float, x: float, z: float) -> tuple[np.ndarray, np.ndarray]:
    """Turn about +y by ``yaw_deg`` (local +z → (sin, 0, cos)) and move to (x, ·, z)."""
    v, f = mesh
    a = math.radians(yaw_deg)
    rot = np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]])
    return v @ rot.T + np.array([x, 0.0, z]), f


def chair_parts(x: float = CHAIR["x"], z: float = CHAIR["z"], yaw_deg: float = CHAIR["yaw_deg"]) -> list[ScenePart]:
    """An armchair in its own frame (seat centre at the origin, front towards +z), then placed."""
    s, t = 0.23, 0.04                      # half seat width, thickness of boards
    seat = [_box((-s, SEAT_HEIGHT - t, -s), (s, SEAT_HEIGHT, s))]
    legs = [_box((cx - 0.02, 0.0, cz - 0.02), (cx + 0.02, SEAT_HEIGHT - t, cz + 0.02))
            for cx in (-s + 0.025, s - 0.025) for cz in (-s + 0.025, s - 0.025)]
    back = [_box((-s, SEAT_HEIGHT - OVERLAP, -s), (s, 0.92, -s + t))]
    arms = []
    for side in (-1, 1):
        x0, x1 = sorted((side * s, side * (s + 0.05)))
        arms += [_box((x0, ARMREST_HEIGHT - t, -s), (x1, ARMREST_HEIGHT, s - 0.03)),       # the rest
                 _box((x0, SEAT_HEIGHT - t, s - 0.09), (x1, ARMREST_HEIGHT - t + OVERLAP, s - 0.03))]  # its post
    out = []
    for name, boxes, color in (("chair_seat", seat, FABRIC), ("chair_legs", legs, WOOD),
                               ("chair_back", back, FABRIC), ("chair_arms", arms, WOOD)):
        v, f = _place(_merge(boxes), yaw_deg, x, z)
        out.append(ScenePart(name, v, f, color))
    return out


def room() -> Scene:
    """The room with the armchair and a table (see the module docstring)."""
    walls = [_box((-2.6, 0.0, -1.1), (2.6, 2.5, -1.0)),    # behind the start
             _box((-2.6, 0.0, 4.0), (2.6, 2.5, 4.1)),      # ahead
             _box((-2.6, 0.0, -1.0 - OVERLAP), (-2.5, 2.5, 4.0 + OVERLAP)),    # right (−x)
             _box((2.5, 0.0, -1.0 - OVERLAP), (2.6, 2.5, 4.0 + OVERLAP))]      # left (+x)
    tx, tz = -1.0, 2.2
    table = [_box((tx - 0.5, TABLE_HEIGHT - 0.04, tz - 0.3), (tx + 0.5, TABLE_HEIGHT, tz + 0.3))]
    table += [_box((tx + cx - 0.025, 0.0, tz + cz - 0.025), (tx + cx + 0.025, TABLE_HEIGHT - 0.04, tz + cz + 0.025))
              for cx in (-0.45, 0.45) for cz in (-0.25, 0.25)]
    parts = [ScenePart("walls", *_merge(walls), WALL), *chair_parts(), ScenePart("table", *_merge(table), WOOD)]
    return Scene.from_parts(parts, "room")


def low_doorway(ceiling: float = 1.45) -> Scene:
    """A wall 2 m ahead with a low, 1 m deep passage (ceiling at ``ceiling`` metres)."""
    z0, z1, half = 2.0, 3.0, 0.45
    wall = [_box((-2.0, 0.0, z0), (-half, 2.3, z1)), _box((half, 0.0, z0), (2.0, 2.3, z1))]
    lintel = [_box((-half - OVERLAP, ceiling, z0), (half + OVERLAP, 2.3, z1))]
    return Scene.from_parts([ScenePart("wall", *_merge(wall), WALL), ScenePart("low_ceiling", *_merge(lintel), STONE)],
                            "low_doorway")


def stairs(rise: float = 0.15, run: float = 0.30, steps: int = 4, start_z: float = 1.2) -> Scene:
    """``steps`` solid steps straight ahead (+z) from ``start_z``, then a 1 m landing."""
    blocks = [_box((-0.6, 0.0, start_z + k * run - (OVERLAP if k else 0.0)),
                   (0.6, rise * (k + 1), start_z + (k + 1) * run)) for k in range(steps)]
    landing = _box((-0.6, 0.0, start_z + steps * run - OVERLAP), (0.6, rise * steps, start_z + steps * run + 1.0))
    return Scene.from_parts([ScenePart("steps", *_merge(blocks), STONE), ScenePart("landing", *landing, STONE)],
                            "stairs")


EXAMPLE_SCENES: dict[str, Callable[[], Scene]] = {"room": room, "low_doorway": low_doorway, "stairs": stairs}
