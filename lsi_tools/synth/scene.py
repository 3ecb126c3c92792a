"""The synthetic indoor floor: a ring corridor, two rooms, two identical stairwells, posters and doors.

World frame: metres, z up, floor at z = 0, ceiling at ``CEILING_M``. The plan lives on a 0.5 m grid of
free and wall cells (free rectangles are carved out of solid rock); every wall cell that touches free
space becomes part of a box (trimesh), merged along grid rows to keep the triangle count small.
Stairwell 2 is stairwell 1 turned 180 degrees about the vertical axis through ``CENTRE`` (the whole grid
is symmetric under that turn), so a camera in one sees exactly what the turned camera sees in the other:
the ambiguity real buildings have.

Every triangle carries a material, a base colour and a texture frame (origin, u and v axes scaled so that
``((p - o) . u, (p - o) . v)`` runs over [0, 1] across a poster or door): the renderer shades from these.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

CELL = 0.5
CEILING_M = 3.0
X0, Y0, NX, NY = -5.5, -0.5, 66, 22          # grid: x in [-5.5, 27.5], y in [-0.5, 10.5]
CENTRE = (11.0, 5.0)                          # the grid (and the stairwells) are symmetric about it

FLAT, FLOOR, CEILING, POSTER, DOOR = 0, 1, 2, 3, 4
CORRIDOR, ROOM_A, ROOM_B, STAIRS = 1, 2, 3, 4   # region codes of free cells (0 = wall)

# Free rectangles (x0, x1, y0, y1, region), in metres on the grid.
FREE = [
    (0.0, 22.0, 0.0, 2.5, CORRIDOR), (0.0, 22.0, 7.5, 10.0, CORRIDOR),
    (0.0, 2.5, 0.0, 10.0, CORRIDOR), (19.5, 22.0, 0.0, 10.0, CORRIDOR),
    (3.0, 9.5, 3.0, 7.0, ROOM_A), (5.5, 7.0, 2.5, 3.0, ROOM_A),                  # room A, door south
    (10.0, 19.0, 3.0, 7.0, ROOM_B), (13.0, 14.5, 7.0, 7.5, ROOM_B), (16.0, 17.5, 2.5, 3.0, ROOM_B),
    (-5.0, -0.5, 3.0, 7.0, STAIRS), (-0.5, 0.0, 4.0, 6.0, STAIRS),               # stairwell 1 + doorway
    (22.5, 27.0, 3.0, 7.0, STAIRS), (22.0, 22.5, 4.0, 6.0, STAIRS),              # its 180-degree twin
]
WALL_RGB = {CORRIDOR: (0.80, 0.78, 0.72), ROOM_A: (0.58, 0.70, 0.84), ROOM_B: (0.70, 0.82, 0.60),
            STAIRS: (0.62, 0.62, 0.66)}
FLOOR_RGB = np.array([[0.3, 0.3, 0.3], [0.55, 0.55, 0.58], [0.62, 0.46, 0.30], [0.45, 0.52, 0.62],
                      [0.50, 0.50, 0.48]])  # indexed by region code
# Faces of corridor walls that carry posters and doors: (axis of the wall plane, its coordinate, normal
# sign, along-wall range); doorways and corners are kept clear by DOORWAYS.
CORRIDOR_WALLS = [("y", 0.0, 1, (0.0, 22.0)), ("y", 10.0, -1, (0.0, 22.0)), ("x", 0.0, 1, (0.0, 10.0)),
                  ("x", 22.0, -1, (0.0, 10.0)), ("y", 2.5, -1, (2.5, 19.5)), ("y", 7.5, 1, (2.5, 19.5)),
                  ("x", 2.5, -1, (2.5, 7.5)), ("x", 19.5, 1, (2.5, 7.5))]
DOORWAYS = {("y", 2.5): [(5.5, 7.0), (16.0, 17.5)], ("y", 7.5): [(13.0, 14.5)], ("x", 0.0): [(4.0, 6.0)],
            ("x", 22.0): [(4.0, 6.0)]}
FURNITURE = [(7.5, 9.0, 3.5, 5.0, 0.75, (0.45, 0.30, 0.20)), (3.2, 4.2, 6.0, 6.8, 1.8, (0.85, 0.85, 0.80)),
             (17.5, 18.7, 5.2, 6.8, 1.1, (0.30, 0.35, 0.55)), (10.3, 12.0, 6.0, 6.8, 0.75, (0.45, 0.30, 0.20))]


@dataclass(frozen=True)
class Scene:
    vertices: np.ndarray     # (V, 3) float64
    faces: np.ndarray        # (F, 3) int
    normals: np.ndarray      # (F, 3) unit face normals
    material: np.ndarray     # (F,) int8
    rgb: np.ndarray          # (F, 3) float32 base colour
    tex_id: np.ndarray       # (F,) int32 poster texture index (posters only)
    tex_o: np.ndarray        # (F, 3) texture frame origin
    tex_u: np.ndarray        # (F, 3) texture u axis / width
    tex_v: np.ndarray        # (F, 3) texture v axis / height
    posters: np.ndarray      # (P, TH, TW, 3) float32 poster images
    region: np.ndarray       # (NY, NX) int8 region code per grid cell (0 = wall)


def region_grid() -> np.ndarray:
    grid = np.zeros((NY, NX), dtype=np.int8)
    xc = X0 + CELL * (np.arange(NX) + 0.5)
    yc = Y0 + CELL * (np.arange(NY) + 0.5)
    for x0, x1, y0, y1, code in FREE:
        sel_y = (yc > y0) & (yc < y1)
        sel_x = (xc > x0) & (xc < x1)
        grid[np.ix_(sel_y, sel_x)] = code
    return grid


def cell_region(grid: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Region code of the cell under each (N, 2) point (0 outside the grid or in a wall)."""
    i = np.floor((xy[:, 0] - X0) / CELL).astype(np.int64)
    j = np.floor((xy[:, 1] - Y0) / CELL).astype(np.int64)
    ok = (i >= 0) & (i < NX) & (j >= 0) & (j < NY)
    out = np.zeros(len(xy), dtype=np.int8)
    out[ok] = grid[j[ok], i[ok]]
    return out


class _Parts:
    """Collects trimesh boxes with per-face attributes, then flattens them into one Scene."""

    def __init__(self) -> None:
        self.meshes: list = []
        self.attrs: list[tuple[int, tuple, int, np.ndarray, np.ndarray, np.ndarray]] = []

    def box(self, lo: tuple, hi: tuple, material: int, rgb: tuple, tex_id: int = -1,
            frame: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        import trimesh

        lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
        tf = np.eye(4)
        tf[:3, 3] = (lo_a + hi_a) / 2
        self.meshes.append(trimesh.creation.box(extents=hi_a - lo_a, transform=tf))
        zero = np.zeros(3)
        o, u, v = frame if frame is not None else (zero, zero, zero)
        self.attrs.append((material, rgb, tex_id, o, u, v))


def _wall_boxes(parts: _Parts, grid: np.ndarray) -> None:
    """One box per row run of wall cells that touch free space (the rest is never seen)."""
    free = grid > 0
    pad = np.pad(free, 1)
    near = np.zeros_like(free)
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            near |= pad[1 + dj:1 + dj + NY, 1 + di:1 + di + NX]
    wall = ~free & near
    for j in range(NY):
        row = np.concatenate([[False], wall[j], [False]])
        edges = np.flatnonzero(np.diff(row.astype(np.int8)))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            parts.box((X0 + CELL * a, Y0 + CELL * j, 0.0), (X0 + CELL * b, Y0 + CELL * (j + 1), CEILING_M),
                      FLAT, (0.7, 0.7, 0.7))


def _item_frame(axis: str, coord: float, normal: int, a0: float, width: float, z0: float, height: float
                ) -> tuple[tuple, tuple, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Box corners and texture frame of a flat item (poster, door) on a wall face, 2 cm proud of it.

    The texture u axis runs along the wall, left to right for a viewer facing the wall (facing -y, the
    viewer's right is -x; facing -x it is +y), and starts at that viewer's left edge of the item.
    """
    depth = 0.02
    front = (coord, coord + depth) if normal > 0 else (coord - depth, coord)
    if axis == "y":
        lo, hi = (a0, front[0], z0), (a0 + width, front[1], z0 + height)
        along = np.array([-float(normal), 0.0, 0.0])
        start = np.array([a0 + width if normal > 0 else a0, coord, z0])
    else:
        lo, hi = (front[0], a0, z0), (front[1], a0 + width, z0 + height)
        along = np.array([0.0, float(normal), 0.0])
        start = np.array([coord, a0 if normal > 0 else a0 + width, z0])
    return lo, hi, (start, along / width, np.array([0.0, 0.0, 1.0 / height]))


def _clear(axis: str, coord: float, a0: float, a1: float, lim: tuple[float, float]) -> bool:
    if a0 < lim[0] + 0.6 or a1 > lim[1] - 0.6:
        return False
    return all(a1 < d0 - 0.3 or a0 > d1 + 0.3 for d0, d1 in DOORWAYS.get((axis, coord), []))


def _wall_items(parts: _Parts, rng: np.random.Generator, n_tex: list[int]) -> None:
    """Posters and closed doors along the corridor walls, placed in 2.5 m slots by the seed."""
    for axis, coord, normal, lim in CORRIDOR_WALLS:
        for a in np.arange(lim[0] + 0.8, lim[1] - 0.8, 2.5):
            kind = rng.choice(3, p=[0.5, 0.3, 0.2])
            if kind == 0:
                w, h, z0 = rng.uniform(0.6, 1.1), rng.uniform(0.7, 1.2), rng.uniform(1.0, 1.4)
                if _clear(axis, coord, a, a + w, lim):
                    lo, hi, fr = _item_frame(axis, coord, normal, a, w, z0, h)
                    parts.box(lo, hi, POSTER, (1.0, 1.0, 1.0), n_tex[0], fr)
                    n_tex[0] += 1
            elif kind == 1 and _clear(axis, coord, a, a + 0.95, lim):
                lo, hi, fr = _item_frame(axis, coord, normal, a, 0.95, 0.0, 2.1)
                hue = rng.uniform(0.8, 1.1)
                parts.box(lo, hi, DOOR, (0.55 * hue, 0.36 * hue, 0.20), -1, fr)


def _room_items(parts: _Parts, n_tex: list[int]) -> None:
    for x0, x1, y0, y1, h, rgb in FURNITURE:
        parts.box((x0, y0, 0.0), (x1, y1, h), FLAT, rgb)
    for axis, coord, normal, a0 in [("y", 7.0, -1, 4.0), ("x", 3.0, 1, 3.5), ("y", 3.0, 1, 11.0),
                                    ("x", 19.0, -1, 3.6), ("y", 7.0, -1, 15.5)]:
        lo, hi, fr = _item_frame(axis, coord, normal, a0, 1.2, 1.2, 0.9)
        parts.box(lo, hi, POSTER, (1.0, 1.0, 1.0), n_tex[0], fr)
        n_tex[0] += 1


def _stairwell(parts: _Parts, sign_tex: int) -> None:
    """Stairs along the far wall of stairwell 1 and one sign, then the same turned into stairwell 2."""
    first = len(parts.meshes)
    for k in range(12):
        y1 = 6.8 - 0.3 * k
        parts.box((-5.0, y1 - 0.3, 0.0), (-3.9, y1, 0.17 * (k + 1)), FLAT, (0.55 - 0.01 * k, 0.55, 0.57))
    parts.box((-5.0, 3.0, 0.0), (-3.9, 3.2, 2.2), FLAT, (0.25, 0.25, 0.28))  # landing support
    lo, hi, fr = _item_frame("y", 7.0, -1, -2.8, 0.8, 1.3, 0.6)
    parts.box(lo, hi, POSTER, (1.0, 1.0, 1.0), sign_tex, fr)
    turn = np.diag([-1.0, -1.0, 1.0, 1.0])
    turn[:2, 3] = 2 * np.array(CENTRE)
    for i in range(first, len(parts.meshes)):
        m = parts.meshes[i].copy()
        m.apply_transform(turn)
        parts.meshes.append(m)
        mat, rgb, tid, o, u, v = parts.attrs[i]
        parts.attrs.append((mat, rgb, tid, turn[:3, :3] @ o + turn[:3, 3], turn[:3, :3] @ u, turn[:3, :3] @ v))


def _floor_and_ceiling(parts: _Parts) -> None:
    x1, y1 = X0 + CELL * NX, Y0 + CELL * NY
    parts.box((X0, Y0, -0.1), (x1, y1, 0.0), FLOOR, (1.0, 1.0, 1.0))
    parts.box((X0, Y0, CEILING_M), (x1, y1, CEILING_M + 0.1), CEILING, (0.92, 0.92, 0.90))


def poster_images(n: int, rng: np.random.Generator, th: int = 24, tw: int = 32) -> np.ndarray:
    """Procedural posters: a background, a few coloured blocks, a disc and a band of 'text' marks."""
    yy, xx = np.mgrid[0:th, 0:tw]
    out = np.empty((n, th, tw, 3), dtype=np.float32)
    for p in range(n):
        img = np.broadcast_to(rng.uniform(0.2, 1.0, 3), (th, tw, 3)).copy()
        for _ in range(rng.integers(2, 5)):
            r0, c0 = rng.integers(0, th - 4), rng.integers(0, tw - 4)
            img[r0:r0 + rng.integers(3, th // 2), c0:c0 + rng.integers(3, tw // 2)] = rng.uniform(0, 1, 3)
        cy, cx, rad = rng.uniform(4, th - 4), rng.uniform(4, tw - 4), rng.uniform(2.5, 6)
        img[(yy - cy) ** 2 + (xx - cx) ** 2 < rad ** 2] = rng.uniform(0, 1, 3)
        marks = (yy < 4) & (xx % 3 != 0) & (rng.uniform(size=(th, tw)) < 0.7)
        img[marks] = 0.08
        out[p] = img
    return out


def build_scene(seed: int) -> Scene:
    """The whole floor for a seed: the plan is fixed, posters, doors and their looks come from the seed."""
    import trimesh

    rng = np.random.default_rng([seed, 5])
    grid = region_grid()
    parts = _Parts()
    n_tex = [1]  # texture 0 is the stairwell sign, shared by both stairwells
    _wall_boxes(parts, grid)
    n_wall_parts = len(parts.meshes)
    _floor_and_ceiling(parts)
    _wall_items(parts, rng, n_tex)
    _room_items(parts, n_tex)
    _stairwell(parts, 0)
    counts = [len(m.faces) for m in parts.meshes]
    mesh: Any = trimesh.util.concatenate(parts.meshes)
    rep = np.repeat(np.arange(len(counts)), counts)
    mat = np.array([a[0] for a in parts.attrs], dtype=np.int8)[rep]
    rgb = np.array([a[1] for a in parts.attrs], dtype=np.float32)[rep]
    tex = np.array([a[2] for a in parts.attrs], dtype=np.int32)[rep]
    o, u, v = (np.array([a[k] for a in parts.attrs], dtype=np.float64)[rep] for k in (3, 4, 5))
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    # Walls take the colour of the region their face looks into (a wall between two rooms has two colours).
    centres = np.asarray(mesh.triangles_center) + 0.25 * normals
    looks_into = cell_region(grid, centres[:, :2])
    for code, col in WALL_RGB.items():
        rgb[(mat == FLAT) & (looks_into == code) & (np.abs(normals[:, 2]) < 0.5) & (rep < n_wall_parts)] = col
    return Scene(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), normals, mat, rgb, tex,
                 o, u, v, poster_images(n_tex[0], rng), grid)
