"""Ray-cast rendering of the synthetic floor with open3d's CPU ``RaycastingScene``.

Pixel (u, v) of a stored image (column u, row v, pixel centres at +0.5) looks along the camera-frame
direction ((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1), rotated into the world by world_from_cam. That
direction has unit z, so the hit distance open3d returns is the z-depth of the hit in the camera frame.

Shading: a head-light Lambert term (the trolley carries the light, as a flash would), a mild distance
fall-off, and per-material colour: flat walls, tiled floors coloured by region, a ceiling with a tile grid
and light panels (which glow, unshaded), procedural posters and wooden doors. Walls, floor zones and
the ceiling's tint are looked up per grid cell in the scene's colour tables (``looks``), so colours can
change along one long wall box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lsi_tools.core.errors import MissingExtraError
from lsi_tools.core.geometry import quat_to_matrix
from lsi_tools.synth import scene as sc


def _open3d():  # type: ignore[no-untyped-def]
    try:
        import open3d as o3d
    except ImportError:
        raise MissingExtraError("open3d", "3d") from None
    return o3d


def camera_rays(q_world_from_cam: np.ndarray, centres: np.ndarray, params: np.ndarray, width: int,
                height: int) -> np.ndarray:
    """(C * H * W, 6) float32 rays (origin, direction) for C cameras, rows of each image in order."""
    fx, fy, cx, cy = params
    v, u = np.mgrid[0:height, 0:width]
    d_cam = np.stack([(u.ravel() + 0.5 - cx) / fx, (v.ravel() + 0.5 - cy) / fy, np.ones(u.size)], axis=1)
    rot = quat_to_matrix(q_world_from_cam)                          # (C, 3, 3)
    n = width * height
    rays = np.empty((len(rot) * n, 6), dtype=np.float32)
    for k in range(len(rot)):  # einsum, not BLAS: a 3x3 product does not pay for BLAS threads on a busy box
        rays[k * n:(k + 1) * n, 3:] = np.einsum("pj,ij->pi", d_cam, rot[k])
        rays[k * n:(k + 1) * n, :3] = np.asarray(centres, dtype=np.float64).reshape(-1, 3)[k]
    return rays


@dataclass
class Renderer:
    scene: sc.Scene

    def __post_init__(self) -> None:
        o3d = _open3d()
        self._rc = o3d.t.geometry.RaycastingScene()
        self._rc.add_triangles(o3d.core.Tensor(self.scene.vertices.astype(np.float32)),
                               o3d.core.Tensor(self.scene.faces.astype(np.uint32)))
        self._normals = self.scene.normals.astype(np.float32)

    def cast(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(hit distance along each ray's direction, inf on a miss; triangle index, -1 on a miss)."""
        o3d = _open3d()
        ans = self._rc.cast_rays(o3d.core.Tensor(rays))
        t = ans["t_hit"].numpy()
        prim = ans["primitive_ids"].numpy().astype(np.int64)
        prim[~np.isfinite(t)] = -1
        return t, prim

    def render(self, q_world_from_cam: np.ndarray, centres: np.ndarray, params: np.ndarray, width: int,
               height: int) -> tuple[np.ndarray, np.ndarray]:
        """(C, H, W, 3) uint8 images and (C, H, W) float32 z-depth (inf where nothing was hit)."""
        rays = camera_rays(q_world_from_cam, centres, params, width, height)
        t, prim = self.cast(rays)
        rgb = self.shade(rays, t, prim)
        c = len(np.asarray(q_world_from_cam).reshape(-1, 4))
        return rgb.reshape(c, height, width, 3), t.reshape(c, height, width)

    def shade(self, rays: np.ndarray, t: np.ndarray, prim: np.ndarray) -> np.ndarray:
        """(N, 3) uint8 colours of N cast rays (black where a ray hits nothing)."""
        s = self.scene
        miss = prim < 0
        f = np.where(miss, 0, prim)
        d = rays[:, 3:]
        th = np.where(miss, 0.0, t).astype(np.float32)
        p = rays[:, :3] + d * th[:, None]
        col = s.rgb[f]
        mat = s.material[f]
        self._walls(col, mat == sc.WALL, f, p)
        self._floor(col, mat == sc.FLOOR, p)
        glow = self._ceiling(col, mat == sc.CEILING, p)
        self._textured(col, mat, f, p)
        d_len = np.sqrt(np.einsum("ij,ij->i", d, d))
        lambert = np.abs(np.einsum("ij,ij->i", self._normals[f], d)) / d_len
        light = (0.35 + 0.65 * lambert) / (1.0 + 0.004 * (th * d_len) ** 2)
        light[glow] = 1.0
        light[miss] = 0.0
        col *= light[:, None]
        np.clip(col, 0.0, 1.0, out=col)
        return (col * 255.0 + 0.5).astype(np.uint8)

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        i = np.clip(np.floor((xy[:, 0] - sc.X0) / sc.CELL).astype(np.int64), 0, sc.NX - 1)
        j = np.clip(np.floor((xy[:, 1] - sc.Y0) / sc.CELL).astype(np.int64), 0, sc.NY - 1)
        return j, i

    def _walls(self, col: np.ndarray, sel: np.ndarray, f: np.ndarray, p: np.ndarray) -> None:
        """Paint of the wall cell behind each hit, for the direction its face looks in.

        Wallpapers are functions of the height and of r, the offset from CENTRE along the wall towards
        the viewer's right (facing the wall): r is unchanged by the half turn between the stairwells.
        """
        s = self.scene
        n = self._normals[f[sel]]
        vertical = np.abs(n[:, 2]) < 0.5
        idx = np.flatnonzero(sel)[vertical]
        n = n[vertical]
        q = p[idx]
        j, i = self._cells(q[:, :2] - 0.25 * n[:, :2])   # a quarter cell behind the face: its wall cell
        along_x = np.abs(n[:, 0]) > np.abs(n[:, 1])
        d = np.where(along_x, np.where(n[:, 0] > 0, 0, 1), np.where(n[:, 1] > 0, 2, 3))
        r = np.where(along_x, q[:, 1] - sc.CENTRE[1], q[:, 0] - sc.CENTRE[0]) * np.array([1, -1, -1, 1])[d]
        z = q[:, 2]
        pat = s.wall_pat[j, i, d]
        k = 2 * np.pi / s.wall_period[j, i, d]
        fr, fz = (r / s.wall_period[j, i, d]) % 1.0 - 0.5, (z / s.wall_period[j, i, d]) % 1.0 - 0.5
        mark = np.select([pat == 1, pat == 2, pat == 3, pat == 4, pat == 5],
                         [np.cos(k * r) > 0, np.cos(k * z) > 0, np.cos(k * (r + z) * 0.7071) > 0,
                          np.cos(k * r) * np.cos(k * z) > 0, fr * fr + fz * fz < 0.09], False)
        col[idx] = np.where(mark[:, None], s.wall_rgb2[j, i, d], s.wall_rgb[j, i, d])

    def _floor(self, col: np.ndarray, sel: np.ndarray, p: np.ndarray) -> None:
        """Zone colour times the zone's tile pattern. Patterns are even functions of the offset from
        CENTRE, so they are unchanged by the half turn that maps one stairwell onto the other."""
        q = p[sel]
        j, i = self._cells(q[:, :2])
        gx, gy = (q[:, 0] - sc.CENTRE[0]) * np.pi, (q[:, 1] - sc.CENTRE[1]) * np.pi
        pat = self.scene.floor_pat[j, i]
        checker = np.cos(2 * gx) * np.cos(2 * gy) > 0                 # 0.5 m tiles
        small = np.cos(4 * gx) * np.cos(4 * gy) > 0                   # 0.25 m tiles
        stripe = np.where(pat == 1, np.cos(2.5 * gx), np.cos(2.5 * gy)) > 0.3
        dark = np.select([pat == 0, pat == 3], [checker, small], stripe)
        col[sel] = self.scene.floor_rgb[j, i] * np.where(dark, 0.8, 1.0)[:, None]

    def _ceiling(self, col: np.ndarray, sel: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Tile grid lines and light panels; returns which of ALL hits glow.

        The pattern is laid out about the plan's centre and is symmetric under the half turn about it
        (cell c maps to -c - 1; c % 5 == 2 and c % 3 == 1 are kept by that), so both stairwells match.
        """
        q = p[sel]
        gx, gy = (q[:, 0] - sc.CENTRE[0]) / 0.6, (q[:, 1] - sc.CENTRE[1]) / 0.6
        line = (np.abs(gx - np.round(gx)) < 0.025) | (np.abs(gy - np.round(gy)) < 0.025)
        panel = (np.floor(gx) % 5 == 2) & (np.floor(gy) % 3 == 1) & ~line
        j, i = self._cells(q[:, :2])
        c = 0.8 * col[sel] + 0.2 * self.scene.floor_rgb[j, i]   # a faint tint of the floor zone below
        c[line] *= 0.65
        c[panel] = 1.0
        col[sel] = c
        glow = np.zeros(len(col), dtype=bool)
        glow[np.flatnonzero(sel)[panel]] = True
        return glow

    def _textured(self, col: np.ndarray, mat: np.ndarray, f: np.ndarray, p: np.ndarray) -> None:
        s = self.scene
        sel = np.flatnonzero((mat == sc.POSTER) | (mat == sc.DOOR))
        if not len(sel):
            return
        ff = f[sel]
        rel = p[sel] - s.tex_o[ff]
        a = np.clip(np.einsum("ij,ij->i", rel, s.tex_u[ff]), 0.0, 0.9999)
        b = np.clip(np.einsum("ij,ij->i", rel, s.tex_v[ff]), 0.0, 0.9999)
        poster = mat[sel] == sc.POSTER
        th, tw = s.posters.shape[1:3]
        ps = sel[poster]
        col[ps] = s.posters[s.tex_id[ff[poster]], ((1.0 - b[poster]) * th).astype(np.int64).clip(0, th - 1),
                            (a[poster] * tw).astype(np.int64)]
        dr = sel[~poster]
        ad, bd = a[~poster], b[~poster]
        grain = 0.85 + 0.15 * np.sin(ad * 44.0 + 3.0 * np.sin(bd * 9.0))
        frame = (ad < 0.06) | (ad > 0.94) | (bd > 0.96)
        c = col[dr] * np.where(frame, 0.55, grain)[:, None]
        handle = (ad - 0.86) ** 2 + ((bd - 0.48) * 0.45) ** 2 < 0.0016
        c[handle] = (0.85, 0.85, 0.8)
        col[dr] = c
