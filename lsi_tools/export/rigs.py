"""The rig model the rig-aware exports share (COLMAP, kapture, LaMAR): cameras, rigs, frames.

- **Cameras** (sensors): one per (camera_id, intrinsics) of a multi-camera sequence, keyed by the sequence too
  (two scans of one trolley are two rigs); a single-camera sequence's camera is shared across sequences when
  its camera_id and intrinsics agree (7-Scenes' one Kinect), and a camera whose intrinsics vary per image
  (Cambridge's per-image focal) becomes one camera per distinct intrinsics.
- **Rigs**: one per multi-camera sequence, its frame the frame of its reference camera (the camera seen at
  the most locations; COLMAP wants the reference sensor at identity). ``cam_from_rig`` comes from the
  manifest's ``rigs`` section when it covers every camera of the sequence, else it is recovered from the poses
  as ``lsi_tools.core.rig_recovery`` does it (the mean over locations of ``inv(world_from_ref) @
  world_from_cam``; export may not import ingest, so it is a few lines here). A single-camera sequence gets
  one trivial rig per camera.
- **Frames**: the images of one rig at one capture location, with ``world_from_rig`` the mean over them of
  ``world_from_cam @ cam_from_rig``. A frame is kept only where ``world_from_rig @ rig_from_cam`` reproduces
  every one of its images within ``tol_m`` / ``tol_deg`` (default 1 um, 1e-4 degrees); a location the rig
  misses (cameras that fired at different times while the rig moved, or a rig recovered from poses that are
  not exactly rigid, as NavVis' per-image poses) is split into one frame per image, so every exported pose
  stays the dataset's. ``summary()`` says how many locations were split and by how much the rig missed them;
  a larger tolerance keeps them as frames, their images then within the tolerance of the dataset's poses.
- **Timestamps** (microseconds): a frame's time is the earliest ``timestamp_us`` of its images. Frames without
  one get a synthetic clock: ``1 + the latest real time`` (0 where there is none) plus the frame's index among
  the timeless frames, so they follow every real time and keep the frame table's order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError
from lsi_tools.core.geometry import compose, invert, position_error, rotation_error_deg
from lsi_tools.core.io import Dataset
from lsi_tools.core.rig_recovery import mean_poses, recover_rig
from lsi_tools.core.schema import column_array, pose_arrays

IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])


@dataclass
class RigModel:
    cameras: list[tuple]            # (sequence or None, camera_id, (model, width, height, params))
    camera_of_row: np.ndarray       # (R,) index into cameras, per exported row
    rigs: list[str]                 # rig names
    rig_of_camera: np.ndarray       # (C,) index into rigs
    ref_camera: np.ndarray          # (K,) the reference camera of each rig
    cam_from_rig_q: np.ndarray      # (C, 4) sensor_from_rig (identity for a reference camera)
    cam_from_rig_t: np.ndarray      # (C, 3)
    frame_of_row: np.ndarray        # (R,) index into frames
    frame_rig: np.ndarray           # (F,) rig of each frame
    frame_single: np.ndarray        # (F,) bool: one image of a location the rig missed
    frame_first_row: np.ndarray     # (F,) the frame's first image (its only one where frame_single)
    world_from_rig_q: np.ndarray    # (F, 4)
    world_from_rig_t: np.ndarray    # (F, 3)
    frame_time_us: np.ndarray       # (F,) int64
    frame_time_synthetic: np.ndarray  # (F,) bool
    split_locations: int            # locations split into one frame per image (the rig missed them)
    max_miss_m: float               # largest miss of those
    max_miss_deg: float

    def camera_names(self) -> list[str]:
        """A unique, file-safe sensor id per camera: its camera_id, prefixed by its sequence where several
        multi-camera sequences are exported, suffixed ``_<k>`` where that name is taken already (a camera
        whose intrinsics vary, or the same camera_id on two rigs)."""
        n_seq = len({s for s, _, _ in self.cameras if s is not None})
        names: list[str] = []
        taken: set[str] = set()
        for s, c, _ in self.cameras:
            base = (f"{s}_{c}" if s is not None and n_seq > 1 else str(c))
            base = base.replace("/", "_").replace(" ", "_").replace(",", "_")
            name, k = base, 0
            while name in taken:
                k += 1
                name = f"{base}_{k}"
            taken.add(name)
            names.append(name)
        return names

    def summary(self) -> dict[str, Any]:
        return {"rigs": len(self.rigs), "cameras": len(self.cameras), "frames": int(len(self.frame_rig)),
                "images": int(len(self.frame_of_row)), "locations_split_into_single_image_frames":
                self.split_locations, "max_miss_m": self.max_miss_m, "max_miss_deg": self.max_miss_deg,
                "synthetic_times": int(self.frame_time_synthetic.sum())}


def _recover(seq: str, ref: str, cams: np.ndarray, loc: np.ndarray, q: np.ndarray, t: np.ndarray
             ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{camera_id: ref_from_cam}: the mean over the locations that have the reference camera."""
    rig = recover_rig(loc, cams, q, t, reference=ref)
    missing = sorted(set(map(str, cams)) - set(rig.cameras))
    if missing:
        raise LsiError(f"cannot export the rig of sequence {seq!r}: camera {missing[0]!r} is never seen at "
                       f"a location with the reference camera {ref!r}, so its place on the rig is unknown")
    return {c: (rig.q[i], rig.t[i]) for i, c in enumerate(rig.cameras)}


def _calibration(ds: Dataset, seq: str, cams: np.ndarray, loc: np.ndarray, q: np.ndarray, t: np.ndarray
                 ) -> tuple[str, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """(reference camera, {camera_id: ref_from_cam}) of one multi-camera sequence."""
    names, counts = np.unique(cams, return_counts=True)
    ref = str(names[np.argmax(counts)])  # np.unique sorts: ties go to the first name
    known = ((ds.manifest.get("rigs") or {}).get(seq) or {}).get("cameras") or {}
    if all(str(c) in known for c in names):
        rig_from = {str(c): (np.array(known[str(c)]["rig_from_cam_q"], float),
                             np.array(known[str(c)]["rig_from_cam_t"], float)) for c in names}
    else:
        rig_from = _recover(seq, ref, cams, loc, q, t)
    q_ref_rig, t_ref_rig = invert(*rig_from[ref])
    return ref, {c: compose(q_ref_rig, t_ref_rig, qc, tc) for c, (qc, tc) in rig_from.items()}


def _frame_times(stamps: np.ndarray, frame: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.full(n, np.inf)
    np.minimum.at(t, frame, np.where(np.isnan(stamps), np.inf, stamps))
    synthetic = ~np.isfinite(t)
    base = 1 + int(t[~synthetic].max()) if (~synthetic).any() else 0
    t[synthetic] = base + np.arange(int(synthetic.sum()))
    return t.astype(np.int64), synthetic


def rig_model(ds: Dataset, rows: np.ndarray, intr: list[tuple], tol_m: float = 1e-6, tol_deg: float = 1e-4
              ) -> RigModel:
    """The rig model of the exported ``rows`` (``intr``: their intrinsics, one tuple per row)."""
    f = ds.frames
    seq, cam = column_array(f, "sequence")[rows], column_array(f, "camera_id")[rows]
    loc = column_array(f, "location_id")[rows]
    q_all, t_all = pose_arrays(f)
    q, t = q_all[rows], t_all[rows]
    multi = {s: len(set(cam[seq == s])) > 1 for s in dict.fromkeys(seq)}
    keys = [(s if multi[s] else None, c, k) for s, c, k in zip(seq, cam, intr, strict=True)]
    cam_index = {k: i for i, k in enumerate(dict.fromkeys(keys))}
    cameras = list(cam_index)
    camera_of_row = np.array([cam_index[k] for k in keys], dtype=np.int64)
    rig_key = [k[0] if k[0] is not None else k for k in cameras]
    rig_index = {k: i for i, k in enumerate(dict.fromkeys(rig_key))}
    rig_of_camera = np.array([rig_index[k] for k in rig_key], dtype=np.int64)
    rigs = [k if isinstance(k, str) else f"{k[1]}_{i}" for k, i in rig_index.items()]
    cq, ct = np.tile(IDENTITY_Q, (len(cameras), 1)), np.zeros((len(cameras), 3))
    ref_camera = np.unique(rig_of_camera, return_index=True)[1]  # rigs are numbered as their cameras appear
    for s in (s for s, m in multi.items() if m):
        sel = seq == s
        ref, ref_from_cam = _calibration(ds, s, cam[sel], loc[sel], q[sel], t[sel])
        for i, (ks, kc, _) in enumerate(cameras):
            if ks == s:
                qi, ti = invert(*ref_from_cam[kc])
                cq[i], ct[i] = qi[0], ti[0]
        ref_camera[rig_index[s]] = next(i for i, k in enumerate(cameras) if k[0] == s and k[1] == ref)
    stamps = f.column("timestamp_us").to_numpy(zero_copy_only=False)[rows].astype(float)
    return RigModel(cameras, camera_of_row, rigs, rig_of_camera, ref_camera, cq, ct,
                    **_frames(q, t, loc, stamps, rig_of_camera[camera_of_row], cq[camera_of_row],
                              ct[camera_of_row], tol_m, tol_deg))


def _frames(q: np.ndarray, t: np.ndarray, loc: np.ndarray, stamps: np.ndarray, rig_row: np.ndarray,
            q_cr: np.ndarray, t_cr: np.ndarray, tol_m: float, tol_deg: float) -> dict[str, Any]:
    """Frames of the rows: rig and location group them unless the rig misses one of its images."""
    q_wr, t_wr = compose(q, t, q_cr, t_cr)  # world_from_rig seen by each image: world_from_cam @ cam_from_rig
    _, group = np.unique(np.stack([rig_row.astype(str), loc.astype(str)]), axis=1, return_inverse=True)
    group = group.ravel()
    n = int(group.max()) + 1 if len(group) else 0
    qm, tm, _ = mean_poses(group, n, q_wr, t_wr)
    q_back, t_back = compose(qm[group], tm[group], *invert(q_cr, t_cr))
    miss_m, miss_deg = position_error(t_back, t), rotation_error_deg(q_back, q)
    bad = np.zeros(n, bool)
    np.logical_or.at(bad, group, (miss_m > tol_m) | (miss_deg > tol_deg))
    single = bad[group]
    key = np.where(single, n + np.arange(len(group)), group)  # a missed location: one frame per image
    _, first, frame = np.unique(key, return_index=True, return_inverse=True)
    frame = np.argsort(np.argsort(first))[frame.ravel()]  # frames numbered as their first image appears
    nf = len(first)
    first_row = np.empty(nf, np.int64)
    first_row[frame[::-1]] = np.arange(len(frame))[::-1]
    fq, ft = np.empty((nf, 4)), np.empty((nf, 3))
    fq[frame[single]], ft[frame[single]] = q_wr[single], t_wr[single]
    fq[frame[~single]], ft[frame[~single]] = qm[group[~single]], tm[group[~single]]
    times, synthetic = _frame_times(stamps, frame, nf)
    single_frame = np.zeros(nf, bool)
    single_frame[frame[single]] = True
    return {"frame_of_row": frame, "frame_rig": rig_row[first_row], "frame_single": single_frame,
            "frame_first_row": first_row, "world_from_rig_q": fq,
            "world_from_rig_t": ft, "frame_time_us": times, "frame_time_synthetic": synthetic,
            "split_locations": int(bad.sum()), "max_miss_m": float(miss_m[single].max(initial=0.0)),
            "max_miss_deg": float(miss_deg[single].max(initial=0.0))}
