"""The six-camera trolley rig, shaped like the TUM-LSI one (FORMATS.md, NavVis Indoor Dataset).

Rig frame: x forward (driving direction), y left, z up, origin on the floor under the camera head, so
``world_from_rig`` of a trolley on a flat floor has z = 0. Cameras use OpenCV axes (x right, y down,
z forward). cam0..cam4 look horizontally, 72 degrees apart (plus a small mounting error each); cam5 looks
up, tilted 4 degrees forward (elevation 86 degrees). Images are stored sideways as in the release: the
horizontal cameras' x axis points to world up, so the stored image is landscape (width > height) while
its content is portrait, and ``np.rot90(image, 1)`` makes it upright.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lsi_tools.core.geometry import matrix_to_quat

CAMERAS = ("cam0", "cam1", "cam2", "cam3", "cam4", "cam5")
YAW_DEG = (0.0, 72.4, 143.7, 216.2, 287.5)     # mounting yaw of the horizontal cameras
HEIGHT_M = (1.85, 1.852, 1.849, 1.851, 1.848, 1.90)   # the release: 1.81-1.92 m
RADIUS_M = 0.09                                 # horizontal cameras sit on a ring around the mast
UP_TILT_DEG = 4.0
# Image clock minus trajectory clock, per camera (ms): the trajectory is looked up at t_image + offset.
TIME_OFFSET_MS = (2.0, -1.5, 3.0, -2.5, 1.0, -3.5)
FOCAL_FRACTION = 0.45                            # fx = fy = 0.45 * stored width: about 80 deg across the content


@dataclass(frozen=True)
class Rig:
    cameras: tuple[str, ...]
    q_rig_from_cam: np.ndarray   # (6, 4) w, x, y, z
    t_rig_from_cam: np.ndarray   # (6, 3) camera centres in the rig frame (m)
    params: np.ndarray           # (4,) fx, fy, cx, cy of the stored image (pixels), the same for all cameras
    width: int
    height: int
    time_offset_ms: tuple[float, ...]
    is_ceiling: tuple[bool, ...]


def _horizontal(yaw_deg: float) -> np.ndarray:
    """rig_from_cam rotation of a sideways horizontal camera: columns are the camera axes in the rig frame."""
    y = np.radians(yaw_deg)
    z_axis = np.array([np.cos(y), np.sin(y), 0.0])
    x_axis = np.array([0.0, 0.0, 1.0])           # image columns run towards world up (sideways storage)
    return np.stack([x_axis, np.cross(z_axis, x_axis), z_axis], axis=1)


def _upward() -> np.ndarray:
    a = np.radians(UP_TILT_DEG)
    z_axis = np.array([np.sin(a), 0.0, np.cos(a)])
    x_axis = np.array([0.0, -1.0, 0.0])
    return np.stack([x_axis, np.cross(z_axis, x_axis), z_axis], axis=1)


def make_rig(width: int, height: int) -> Rig:
    """The rig for stored images of ``width`` x ``height`` pixels (width > height: landscape storage)."""
    rots = [_horizontal(y) for y in YAW_DEG] + [_upward()]
    centres = [(RADIUS_M * np.cos(np.radians(y)), RADIUS_M * np.sin(np.radians(y)), h)
               for y, h in zip(YAW_DEG, HEIGHT_M[:5], strict=True)] + [(0.0, 0.0, HEIGHT_M[5])]
    f = FOCAL_FRACTION * width
    params = np.array([f, f, width / 2.0, height / 2.0])
    return Rig(CAMERAS, matrix_to_quat(np.stack(rots)), np.array(centres, dtype=np.float64), params,
               width, height, TIME_OFFSET_MS, (False,) * 5 + (True,))
