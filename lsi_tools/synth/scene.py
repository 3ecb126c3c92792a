"""The synthetic indoor floor: a ring corridor, two rooms, two identical stairwells, posters and doors.

World frame: metres, z up, floor at z = 0, ceiling at ``CEILING_M``. The plan lives on a 0.5 m grid of
free and wall cells (free rectangles are carved out of solid rock); every wall cell that touches free
space becomes part of a box (trimesh), merged along grid rows to keep the triangle count small.
Stairwell 2 is stairwell 1 turned 180 degrees about the vertical axis through ``CENTRE`` (the whole grid
is symmetric under that turn), so a camera in one sees exactly what the turned camera sees in the other:
the ambiguity real buildings have.

Every triangle carries a material, a base colour and a texture frame (origin, u and v axes scaled so that
``((p - o) . u, (p - o) . v)`` runs over [0, 1] across a poster or door): the renderer shades from these.
Walls and floors are painted from per-cell tables instead (``looks``: stretches of paint and wallpaper, floor
zones), because one merged wall box spans many metres and should not be one colour.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lsi_tools.synth import looks

CELL = 0.5
CEILING_M = 3.0
X0, Y0, NX, NY = -5.5, -0.5, 66, 22          # grid: x in [-5.5, 27.5], y in [-0.5, 10.5]
CENTRE = (11.0, 5.0)                          # the grid (and the stairwells) are symmetric about it

FLAT, FLOOR, CEILING, POSTER, DOOR, WALL = 0, 1, 2, 3, 4, 5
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
# Faces of corridor walls that carry posters and doors: (axis of the wall plane, its coordinate, normal
# sign, along-wall range); doorways and corners are kept clear by DOORWAYS.
CORRIDOR_WALLS = [("y", 0.0, 1, (0.0, 22.0)), ("y", 10.0, -1, (0.0, 22.0)), ("x", 0.0, 1, (0.0, 10.0)),
                  ("x", 22.0, -1, (0.0, 10.0)), ("y", 2.5, -1, (2.5, 19.5)), ("y", 7.5, 1, (2.5, 19.5)),
                  ("x", 2.5, -1, (2.5, 7.5)), ("x", 19.5, 1, (2.5, 7.5))]
# Room faces: (axis, coordinate, normal sign, along-wall range, region code of the room).
ROOM_WALLS = [("y", 3.0, 1, (3.0, 9.5)), ("y", 7.0, -1, (3.0, 9.5)), ("x", 3.0, 1, (3.0, 7.0)),
              ("x", 9.5, -1, (3.0, 7.0)), ("y", 3.0, 1, (10.0, 19.0)), ("y", 7.0, -1, (10.0, 19.0)),
              ("x", 10.0, 1, (3.0, 7.0)), ("x", 19.0, -1, (3.0, 7.0))]
DOORWAYS = {("y", 2.5): [(5.5, 7.0), (16.0, 17.5)], ("y", 7.5): [(13.0, 14.5)], ("x", 0.0): [(4.0, 6.0)],
            ("x", 22.0): [(4.0, 6.0)], ("y", 3.0): [(5.5, 7.0), (16.0, 17.5)], ("y", 7.0): [(13.0, 14.5)]}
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
    wall_rgb: np.ndarray     # (NY, NX, 4, 3) colour of each wall cell's face looking +x, -x, +y, -y
    wall_rgb2: np.ndarray    # (NY, NX, 4, 3) second colour of its wallpaper
    wall_pat: np.ndarray     # (NY, NX, 4) int8 wallpaper code (looks.WALL_PATTERNS; 0 = plain)
    wall_period: np.ndarray  # (NY, NX, 4) float32 wallpaper period, metres
    floor_rgb: np.ndarray    # (NY, NX, 3) floor colour per cell (by zone)
    floor_pat: np.ndarray    # (NY, NX) int8 tile pattern code per cell (by zone)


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
                      WALL, (0.7, 0.7, 0.7))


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


def _poster(parts: _Parts, n_tex: list[int], wall: tuple, a: float, w: float, z0: float, h: float) -> None:
    axis, coord, normal = wall[:3]
    lo, hi, fr = _item_frame(axis, coord, normal, a, w, z0, h)
    parts.box(lo, hi, POSTER, (1.0, 1.0, 1.0), n_tex[0], fr)
    n_tex[0] += 1


def _door(parts: _Parts, rng: np.random.Generator, n_tex: list[int], wall: tuple, a: float) -> None:
    """A closed door of its own colour, with a small name plate (a poster of its own) beside it."""
    axis, coord, normal = wall[:3]
    lo, hi, fr = _item_frame(axis, coord, normal, a, 0.95, 0.0, 2.1)
    parts.box(lo, hi, DOOR, tuple(looks.random_colours(1, rng, (0.3, 0.9), (0.35, 0.85))[0]), -1, fr)
    _poster(parts, n_tex, wall, a + (1.05 if normal > 0 else -0.37), 0.32, 1.45, 0.22)


def _object(parts: _Parts, rng: np.random.Generator, wall: tuple, a: float, w: float) -> None:
    """A box standing against a corridor wall (cabinet, bin, crate): at most 0.4 m deep."""
    axis, coord, normal = wall[:3]
    depth, height = rng.uniform(0.25, 0.4), rng.uniform(0.4, 1.3)
    across = (coord, coord + normal * depth)
    lo_c, hi_c = min(across), max(across)
    lo, hi = ((a, lo_c, 0.0), (a + w, hi_c, height)) if axis == "y" else ((lo_c, a, 0.0), (hi_c, a + w, height))
    parts.box(lo, hi, FLAT, tuple(looks.random_colours(1, rng, (0.3, 0.95), (0.3, 0.9))[0]))


def _wall_items(parts: _Parts, rng: np.random.Generator, n_tex: list[int]) -> None:
    """Posters (several sizes and heights), doors and objects along every corridor and room wall.

    Slots 0.6 to 2.2 m apart; about a fifth of them stay empty, so bare stretches of wall remain. Doors and
    objects only in corridors; room posters hang at 0.9 m or higher.
    """
    for wall in CORRIDOR_WALLS + ROOM_WALLS:
        axis, coord, _, lim = wall[:4]
        in_room = wall in ROOM_WALLS
        a = lim[0] + rng.uniform(0.6, 1.4)
        while a < lim[1] - 0.8:
            kind = rng.choice(4, p=[0.6, 0.12, 0.1, 0.18])
            w = rng.uniform(0.4, 1.4)
            if in_room and kind in (1, 2):
                kind = 0
            if kind == 0 and _clear(axis, coord, a, a + w, lim):
                z0 = rng.uniform(0.9 if in_room else 0.3, 1.8)
                _poster(parts, n_tex, wall, a, w, z0, min(rng.uniform(0.4, 1.2), 2.7 - z0))
            elif kind == 1 and _clear(axis, coord, a - 0.4, a + 1.4, lim):
                _door(parts, rng, n_tex, wall, a)
                w = 1.35
            elif kind == 2 and _clear(axis, coord, a, a + w, lim):
                _object(parts, rng, wall, a, w)
                if rng.uniform() < 0.5:  # something hangs above it
                    _poster(parts, n_tex, wall, a, w, 1.5, rng.uniform(0.4, 0.9))
            a += w + rng.uniform(0.2, 0.8)


def _room_items(parts: _Parts, rng: np.random.Generator) -> None:
    for x0, x1, y0, y1, h, _ in FURNITURE:
        parts.box((x0, y0, 0.0), (x1, y1, h), FLAT, tuple(looks.random_colours(1, rng, (0.2, 0.8), (0.3, 0.85))[0]))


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


def _base_hue(grid: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(NY, NX) wall hue of each free cell: the angle round the plan's centre on the ring corridor (one
    turn of the colour circle, from a seeded start), one seeded hue per room and for the stairwells."""
    xc = X0 + CELL * (np.arange(NX) + 0.5)
    yc = Y0 + CELL * (np.arange(NY) + 0.5)
    gx, gy = np.meshgrid((xc - CENTRE[0]) / 11.0, (yc - CENTRE[1]) / 5.0)
    hue = (np.arctan2(gy, gx) / (2 * np.pi) + rng.uniform()) % 1.0
    for code in (ROOM_A, ROOM_B, STAIRS):
        hue[grid == code] = rng.uniform()
    return hue


def build_scene(seed: int) -> Scene:
    """The whole floor for a seed: the plan is fixed, posters, doors and their looks come from the seed."""
    import trimesh

    rng = np.random.default_rng([seed, 5])
    grid = region_grid()
    parts = _Parts()
    n_tex = [1]  # texture 0 is the stairwell sign, shared by both stairwells
    _wall_boxes(parts, grid)
    _floor_and_ceiling(parts)
    _wall_items(parts, rng, n_tex)
    _room_items(parts, rng)
    _stairwell(parts, 0)
    counts = [len(m.faces) for m in parts.meshes]
    mesh: Any = trimesh.util.concatenate(parts.meshes)
    rep = np.repeat(np.arange(len(counts)), counts)
    mat = np.array([a[0] for a in parts.attrs], dtype=np.int8)[rep]
    rgb = np.array([a[1] for a in parts.attrs], dtype=np.float32)[rep]
    tex = np.array([a[2] for a in parts.attrs], dtype=np.int32)[rep]
    o, u, v = (np.array([a[k] for a in parts.attrs], dtype=np.float64)[rep] for k in (3, 4, 5))
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    centre_i = (CENTRE[0] - X0) / CELL
    walls = looks.wall_looks(grid, _base_hue(grid, rng), rng, STAIRS, centre_i)
    floor_rgb, floor_pat = looks.floor_zones(grid, rng, STAIRS, centre_i)
    return Scene(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), normals, mat, rgb, tex,
                 o, u, v, looks.poster_images(n_tex[0], rng), grid, *walls, floor_rgb, floor_pat)
