"""``glb``: ``DEST/cameras.glb``, the dataset to look at in any glTF viewer (Blender, three.js, trimesh):

- one frustum per image (a pyramid with its apex at the camera centre, opening along the optical axis with
  the image's aspect and field of view, or 4:3 and 60 degrees where intrinsics are missing), one mesh per
  split label, coloured train blue, val green, test red, buffer orange, anything else grey; the mesh is named
  ``frustums_<label>``, ``frustums_left_out`` for images the split leaves out (ceiling cameras) and
  ``frustums_all`` when the dataset has no split at all;
- the trajectory as a polyline per sequence (``trajectory_<sequence>``) through its capture locations' mean
  camera centres, in time order (frame-table order where there are no timestamps);
- ``points`` when the caller has any (an (N, 3) array in the dataset's world frame; no dataset folder stores
  points yet).

Coordinates are the dataset's world frame in metres (glTF's y-up convention is not imposed: viewers show the
world as stored). The frustum depth is 2 % of the cameras' bounding-box diagonal, clipped to 5-50 cm. Needs
the ``[3d]`` extra (trimesh).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lsi_tools.core.errors import MissingExtraError
from lsi_tools.core.geometry import quat_rotate
from lsi_tools.core.io import Dataset
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.export.common import split_groups

COLOURS = {"train": (31, 119, 180), "val": (44, 160, 44), "test": (214, 39, 40), "buffer": (255, 127, 14)}
OTHER = (127, 127, 127)
# pyramid: apex 0, image-plane corners 1-4; four sides and the image plane (two triangles)
FACES = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [1, 3, 2], [1, 4, 3]])


def frustum_corners(ds: Dataset, depth: float) -> np.ndarray:
    """(N, 4, 3) image-plane corners in camera axes (x right, y down, z forward) at ``depth``."""
    f = ds.frames
    n = f.num_rows
    w = np.array([v if v is not None else 4 for v in f.column("width").to_pylist()], dtype=float)
    h = np.array([v if v is not None else 3 for v in f.column("height").to_pylist()], dtype=float)
    fx = np.array([(p[0] if p else None) for p in f.column("params").to_pylist()], dtype=float)
    missing = np.isnan(fx) | (w <= 0) | (h <= 0)
    fx = np.where(missing, (w / 2) / np.tan(np.radians(30.0)), fx)  # 60 degrees across where unknown
    half_x, half_y = depth * w / 2 / fx, depth * h / 2 / fx
    sx, sy = np.array([-1, 1, 1, -1.0]), np.array([-1, -1, 1, 1.0])
    return np.stack([half_x[:, None] * sx, half_y[:, None] * sy, np.full((n, 4), depth)], axis=2)


def _trajectories(ds: Dataset, centres: np.ndarray) -> dict[str, np.ndarray]:
    f = ds.frames
    seq, loc = column_array(f, "sequence"), column_array(f, "location_id")
    stamps = f.column("timestamp_us").to_numpy(zero_copy_only=False).astype(float)
    out = {}
    for s in dict.fromkeys(seq):
        rows = np.flatnonzero(seq == s)
        locs, first, inv = np.unique(loc[rows], return_index=True, return_inverse=True)
        inv = inv.ravel()
        mean = np.zeros((len(locs), 3))
        np.add.at(mean, inv, centres[rows])
        mean /= np.bincount(inv, minlength=len(locs))[:, None]
        when = np.full(len(locs), np.inf)
        np.minimum.at(when, inv, np.where(np.isnan(stamps[rows]), np.inf, stamps[rows]))
        order = np.lexsort((first, when)) if np.isfinite(when).all() else np.argsort(first)
        if len(order) >= 2:
            out[str(s)] = mean[order]
    return out


def write_glb(ds: Dataset, tmp: Path, split: str | None, points: np.ndarray | None = None) -> list[Path]:
    try:
        import trimesh
    except ImportError:
        raise MissingExtraError("trimesh", "3d") from None
    q, centres = pose_arrays(ds.frames)
    n = len(centres)
    diag = float(np.linalg.norm(np.ptp(centres, axis=0))) if n else 0.0
    depth = float(np.clip(0.02 * diag, 0.05, 0.5))
    corners = frustum_corners(ds, depth)
    world = quat_rotate(np.repeat(q, 4, axis=0), corners.reshape(-1, 3)).reshape(n, 4, 3) + centres[:, None]
    verts = np.concatenate([centres[:, None], world], axis=1)  # (N, 5, 3)
    groups = split_groups(ds, split)
    scene = trimesh.Scene()
    none = "all" if all(g is None for g in groups) else "left_out"  # left out of the split (ceiling cameras)
    labels = np.array([g if g is not None else none for g in groups], dtype=object)
    for label in dict.fromkeys(labels):
        rows = np.flatnonzero(labels == label)
        faces = (FACES[None] + 5 * np.arange(len(rows))[:, None, None]).reshape(-1, 3)
        colour = np.array([*COLOURS.get(label, OTHER), 255], dtype=np.uint8)
        mesh = trimesh.Trimesh(vertices=verts[rows].reshape(-1, 3), faces=faces, process=False,
                               face_colors=np.tile(colour, (len(faces), 1)))
        scene.add_geometry(mesh, geom_name=f"frustums_{label}")
    for s, line in _trajectories(ds, centres).items():
        scene.add_geometry(trimesh.load_path(line), geom_name=f"trajectory_{s}")
    if points is not None and len(points):
        scene.add_geometry(trimesh.PointCloud(np.asarray(points, dtype=np.float64)), geom_name="points")
    (tmp / "cameras.glb").write_bytes(scene.export(file_type="glb"))
    return [Path("cameras.glb")]
