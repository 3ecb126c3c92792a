"""Multi-camera rigs: recovering ``rig_from_cam`` from per-image poses, and checking rigidity.

The rig frame is the reference camera's frame (cam0 unless told otherwise): rig_from_cam_k =
inv(world_from_cam_ref) * world_from_cam_k at every location that has both, averaged over locations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError
from lsi_tools.core.geometry import compose, invert, quat_canonical, quat_normalize, rotation_error_deg


@dataclass(frozen=True)
class RecoveredRig:
    reference: str
    cameras: list[str]
    q: np.ndarray                 # (C, 4) rig_from_cam
    t: np.ndarray                 # (C, 3)
    max_dev_m: np.ndarray         # (C,) largest distance of one location's rig_from_cam_t from the mean
    max_dev_deg: np.ndarray       # (C,) largest rotation difference from the mean
    n_locations: np.ndarray       # (C,)

    def to_json(self) -> dict[str, Any]:
        return {
            "reference_camera": self.reference,
            "max_deviation_m": float(self.max_dev_m.max(initial=0.0)),
            "max_deviation_deg": float(self.max_dev_deg.max(initial=0.0)),
            "cameras": {
                c: {"rig_from_cam_q": self.q[i].tolist(), "rig_from_cam_t": self.t[i].tolist(),
                    "max_deviation_m": float(self.max_dev_m[i]), "max_deviation_deg": float(self.max_dev_deg[i]),
                    "locations": int(self.n_locations[i])}
                for i, c in enumerate(self.cameras)
            },
        }


def mean_poses(group: np.ndarray, n: int, q: np.ndarray, t: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per group 0..n-1: the mean rotation (each quaternion sign-aligned to its group's first one, since q and
    -q are one rotation; then normalised, w >= 0), the mean centre, and the group's size. Empty groups: zeros."""
    counts = np.bincount(group, minlength=n)
    first = np.full(n, -1)
    first[group[::-1]] = np.arange(len(group))[::-1]
    sign = np.sign(np.sum(q * q[first[group]], axis=1))
    sign[sign == 0] = 1.0
    q_mean, t_mean = np.zeros((n, 4)), np.zeros((n, 3))
    np.add.at(q_mean, group, q * sign[:, None])
    np.add.at(t_mean, group, t)
    present = counts > 0
    q_mean[present] = quat_canonical(quat_normalize(q_mean[present]))
    t_mean[present] /= counts[present, None]
    return q_mean, t_mean, counts


def recover_rig(location: np.ndarray, camera: np.ndarray, q_world_from_cam: np.ndarray,
                t_world_from_cam: np.ndarray, reference: str = "cam0") -> RecoveredRig:
    """Rig calibration from the poses of one rigid rig seen at many locations."""
    location, camera = np.asarray(location), np.asarray(camera)
    loc_codes, loc_idx = np.unique(location, return_inverse=True)
    cams, cam_idx = np.unique(camera, return_inverse=True)
    if reference not in cams:
        raise LsiError(f"reference camera {reference!r} not found among {list(cams)}")
    ref_row = np.full(len(loc_codes), -1)
    is_ref = camera == reference
    ref_row[loc_idx[is_ref]] = np.flatnonzero(is_ref)
    usable = ref_row[loc_idx] >= 0
    rows = np.flatnonzero(usable)
    q_rw, t_rw = invert(q_world_from_cam[ref_row[loc_idx[rows]]], t_world_from_cam[ref_row[loc_idx[rows]]])
    q_rc, t_rc = compose(q_rw, t_rw, q_world_from_cam[rows], t_world_from_cam[rows])
    ci = cam_idx[rows]
    c = len(cams)
    q_mean, t_mean, counts = mean_poses(ci, c, q_rc, t_rc)
    present = counts > 0
    dev_m, dev_deg = np.zeros(c), np.zeros(c)
    np.maximum.at(dev_m, ci, np.linalg.norm(t_rc - t_mean[ci], axis=1))
    np.maximum.at(dev_deg, ci, rotation_error_deg(q_rc, q_mean[ci]))
    keep = np.flatnonzero(present)
    return RecoveredRig(reference, [str(cams[i]) for i in keep], q_mean[keep], t_mean[keep],
                        dev_m[keep], dev_deg[keep], counts[keep])
