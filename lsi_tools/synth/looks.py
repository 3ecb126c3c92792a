"""What makes one place of the synthetic floor look unlike another: per-cell colour tables and posters.

Without these the floor is the same wall colour, tiles and ceiling everywhere, and no image method can
tell places (or directions along a corridor) apart. Here, drawn from the seed:

- every wall face is painted by *segment*: each straight run of wall faces is cut into stretches of 2 to
  6 m, each stretch one uniform colour (so large untextured walls remain, but they differ from wall to
  wall and from one side of a corridor to the other). The hues follow a wayfinding scheme: the ring
  corridor runs once round the colour circle (the hue says where on the ring one is), each room has a
  hue of its own, and every stretch is a little off its place's hue. About two thirds of the stretches
  carry a wallpaper (stripes, bands, checks, dots of their own period and second colour), which an
  ImageNet backbone, being texture-minded, tells apart far better than shades of paint;
- the floor is laid in zones (blocks of about 3 m x 2.5 m of corridor, one zone per room), each with its
  own colour and tile pattern; the ceiling tiles take a faint tint of the zone below;
- posters come in several procedural families (blocks, stripes, rings, checks, dots, gradients).

The two stairwells stay identical: every table is made symmetric under the half turn about ``CENTRE``
for cells of the stairwells (cell (i, j) <-> (NX - 1 - i, NY - 1 - j), a face looking +x <-> one
looking -x), so the deliberate ambiguity of the plan survives.
"""

from __future__ import annotations

import numpy as np

# Face directions of a wall cell: the free neighbour it looks into is (i + DI[d], j + DJ[d]).
DI = np.array([1, -1, 0, 0])
DJ = np.array([0, 0, 1, -1])
TURNED_DIR = np.array([1, 0, 3, 2])   # a face looking +x turns into one looking -x, and so on
WALL_PATTERNS = ("plain", "vertical stripes", "horizontal bands", "diagonal stripes", "checks", "dots")


def hsv_to_rgb(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 3) RGB in [0, 1] of hue h in [0, 1), saturation s and value v (the usual hexcone model)."""
    h6 = (np.asarray(h) % 1.0) * 6.0
    k = np.stack([(5.0 + h6) % 6.0, (3.0 + h6) % 6.0, (1.0 + h6) % 6.0], axis=1)
    ramp = np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0)
    return (np.asarray(v)[:, None] * (1.0 - np.asarray(s)[:, None] * ramp)).astype(np.float32)


def random_colours(n: int, rng: np.random.Generator, sat: tuple[float, float], val: tuple[float, float]
                   ) -> np.ndarray:
    return hsv_to_rgb(rng.uniform(0, 1, n), rng.uniform(*sat, n), rng.uniform(*val, n))


def _mirror_stairs(table: np.ndarray, stairs_east: np.ndarray) -> None:
    """Copy the west stairwell's entries onto the east one's, turned (cells where ``stairs_east``)."""
    j, i = np.nonzero(stairs_east)
    ny, nx = stairs_east.shape
    table[j, i] = table[ny - 1 - j, nx - 1 - i]


def wall_looks(region: np.ndarray, hue: np.ndarray, rng: np.random.Generator, stairs_code: int,
               centre_i: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Paint of the face of each wall cell looking in direction d (see DI/DJ): (NY, NX, 4, 3) colour,
    (NY, NX, 4, 3) second colour, (NY, NX, 4) pattern code (WALL_PATTERNS) and (NY, NX, 4) period (m).

    ``hue`` (NY, NX) is the base hue of each free cell; a stretch of wall takes the mean base hue of the
    cells it faces, a little off it (a random shift), its own saturation and brightness, and a pattern:
    plain paint for about a third of the stretches, else a wallpaper in the second colour.
    """
    ny, nx = region.shape
    free = np.pad(region > 0, 1)
    jj, ii = np.mgrid[0:ny, 0:nx]
    # A straight run of faces shares its line (the row for faces looking along y, else the column);
    # along it, stretches of 4 to 14 cells (2 to 7 m) start at a per-line random offset.
    n_lines = max(nx, ny)
    length = rng.integers(4, 15, size=(4, n_lines))
    offset = rng.integers(0, 14, size=(4, n_lines))
    keys, cells = [], []
    for d in range(4):
        j, i = np.nonzero((region == 0) & free[1 + jj + DJ[d], 1 + ii + DI[d]])
        line, along = (j, i) if d >= 2 else (i, j)
        seg = (along + offset[d, line]) // length[d, line]
        keys.append((d * n_lines + line) * 1000 + seg)
        cells.append(np.stack([j, i, np.full(len(j), d)]))
    uniq, inv = np.unique(np.concatenate(keys), return_inverse=True)
    inv, n = inv.ravel(), len(uniq)
    fj, fi, fd = np.concatenate(cells, axis=1)
    # Mean of the faced cells' hues on the colour circle (hues wrap around at 1).
    ang = 2 * np.pi * hue[fj + DJ[fd], fi + DI[fd]]
    seg_hue = (np.arctan2(np.bincount(inv, np.sin(ang)), np.bincount(inv, np.cos(ang))) / (2 * np.pi)
               + rng.normal(0.0, 0.035, n))
    val = rng.uniform(0.5, 0.92, n)
    pal = hsv_to_rgb(seg_hue, rng.uniform(0.25, 0.65, n), val)
    other = np.where(rng.uniform(size=n) < 0.3, seg_hue + 0.5, seg_hue + rng.normal(0, 0.05, n))
    pal2 = hsv_to_rgb(other, rng.uniform(0.2, 0.8, n), np.clip(val + rng.choice([-0.35, 0.3], n), 0.15, 1.0))
    pat = np.where(rng.uniform(size=n) < 0.35, 0, rng.integers(1, len(WALL_PATTERNS), n)).astype(np.int8)
    period = rng.uniform(0.15, 0.6, n).astype(np.float32)
    tables: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] = (
        np.full((ny, nx, 4, 3), 0.7, np.float32), np.full((ny, nx, 4, 3), 0.7, np.float32),
        np.zeros((ny, nx, 4), np.int8), np.ones((ny, nx, 4), np.float32))
    # Stairwell faces: those looking into a stairwell cell; the east twin copies the west, turned.
    east = (region[fj + DJ[fd], fi + DI[fd]] == stairs_code) & (fi + DI[fd] > centre_i)
    values_of: tuple[np.ndarray, ...] = (pal, pal2, pat, period)
    for table, values in zip(tables, values_of, strict=True):
        table[fj, fi, fd] = values[inv]
        table[fj[east], fi[east], fd[east]] = table[ny - 1 - fj[east], nx - 1 - fi[east], TURNED_DIR[fd[east]]]
    return tables


def floor_zones(region: np.ndarray, rng: np.random.Generator, stairs_code: int, centre_i: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """(NY, NX, 3) floor colour and (NY, NX) tile pattern code (0..3) per cell, by zone.

    Corridor cells are zoned in blocks of 6 x 5 cells; each room (region code) is one zone; both
    stairwells share one zone, mirrored.
    """
    ny, nx = region.shape
    jj, ii = np.mgrid[0:ny, 0:nx]
    zone = (jj // 5) * ((nx + 5) // 6) + ii // 6 + 100
    zone = np.where(region > 1, region, zone)            # rooms and stairs: one zone per region code
    uniq, inv = np.unique(zone, return_inverse=True)
    col = random_colours(len(uniq), rng, (0.1, 0.55), (0.35, 0.75))[inv.reshape(ny, nx)]
    pat = rng.integers(0, 4, len(uniq)).astype(np.int8)[inv.reshape(ny, nx)]
    east = (region == stairs_code) & (ii > centre_i)
    _mirror_stairs(col, east)
    _mirror_stairs(pat, east)
    return col, pat


def _pattern(kind: int, rng: np.random.Generator, yy: np.ndarray, xx: np.ndarray) -> np.ndarray:
    th, tw = yy.shape
    c = random_colours(4, rng, (0.2, 1.0), (0.15, 1.0))
    img = np.broadcast_to(c[0], (th, tw, 3)).copy()
    u, v = xx / tw, yy / th
    if kind == 0:      # coloured blocks and a disc
        for k in range(rng.integers(2, 6)):
            r0, c0 = rng.integers(0, th - 3), rng.integers(0, tw - 3)
            img[r0:r0 + rng.integers(3, th // 2), c0:c0 + rng.integers(3, tw // 2)] = c[1 + k % 3]
        cy, cx, rad = rng.uniform(0.2, 0.8) * th, rng.uniform(0.2, 0.8) * tw, rng.uniform(0.1, 0.25) * th
        img[(yy - cy) ** 2 + (xx - cx) ** 2 < rad ** 2] = c[3]
    elif kind == 1:    # stripes at a random angle, two or three colours
        a, period = rng.uniform(0, np.pi), rng.uniform(0.12, 0.4)
        band = np.floor((u * np.cos(a) + v * np.sin(a)) / period).astype(np.int64) % rng.integers(2, 4)
        img = c[1 + band]
    elif kind == 2:    # concentric rings about a random centre
        r = np.hypot(u - rng.uniform(0.2, 0.8), (v - rng.uniform(0.2, 0.8)) * th / tw)
        img = c[np.floor(r / rng.uniform(0.06, 0.15)).astype(np.int64) % 3]
    elif kind == 3:    # checks of a random cell size
        n = rng.integers(2, 7)
        img = c[1 + (np.floor(u * n) + np.floor(v * n)).astype(np.int64) % 2]
    elif kind == 4:    # a grid of dots
        n = rng.integers(3, 7)
        fu, fv = (u * n) % 1.0 - 0.5, (v * n) % 1.0 - 0.5
        img[fu ** 2 + fv ** 2 < rng.uniform(0.04, 0.16)] = c[1]
    else:              # a two-colour gradient with a triangle
        g = (u * rng.uniform(-1, 1) + v * rng.uniform(-1, 1)) % 1.0
        img = c[1] * g[..., None] + c[2] * (1 - g[..., None])
        img[(v > rng.uniform(0.3, 0.6)) & (np.abs(u - 0.5) < (v - 0.3) * 0.8)] = c[3]
    return np.asarray(img, np.float32)


def poster_images(n: int, rng: np.random.Generator, th: int = 32, tw: int = 40) -> np.ndarray:
    """(n, th, tw, 3) procedural posters, families drawn at random; most carry a band of 'text' marks."""
    yy, xx = np.mgrid[0:th, 0:tw].astype(np.float64)
    out = np.empty((n, th, tw, 3), dtype=np.float32)
    for p in range(n):
        img = _pattern(int(rng.integers(0, 6)), rng, yy, xx)
        if rng.uniform() < 0.7:
            top = rng.uniform() < 0.5
            rows = (yy < 5) if top else (yy >= th - 5)
            img[rows & (xx % 3 != 0) & (rng.uniform(size=(th, tw)) < 0.7)] = 0.08
        out[p] = img
    return out
