"""Rig capture with a SLAM trajectory -> lsi_tools frames (``lsi convert rig``).

Inputs (formats in lsi_tools.ingest.readers.rigs / lsi_tools.ingest.readers.trajectories, card converters/rig.md)::

    --rig RIG            rig_from_cam per camera (+ intrinsics, time offsets, is_ceiling)
    --trajectory TRAJ    world_from_rig over time (TUM, EuRoC, 4Seasons, kapture, LaMAR; read by its header;
                         converted to world_from_rig)
    --images LIST        'timestamp_s camera_id path' lines (paths relative to LIST's folder) or EuRoC cam*/
    --georef FILE        optional: CRS + crs_from_world, or control points (Umeyama fit)

Per image: ``t_traj = t_image + (camera.time_offset_ms + --time-offset-ms) / 1000`` (image clock ->
trajectory clock; a Kalibr ``timeshift_cam_imu`` is the camera's offset only with ``--time-base imu``);
world_from_rig(t_traj) is interpolated (slerp rotation, linear rig centre) between the
bracketing trajectory samples, never extrapolated, and refused inside an interval longer than
``--max-gap-ms``; ``world_from_cam = world_from_rig * rig_from_cam``. Refused images are left out, counted
and listed in the manifest (``left_out``). World frame: the trajectory's frame (metres as the SLAM gives
them); with ``--georef`` the CRS placement goes into the manifest and lat/lon/height into the frames.

``location_id`` (one rig shot): images whose trajectory-clock times (after all offsets, so cameras with
different clock offsets still group) are within ``--shot-tolerance-ms`` of the previous one, chained in
time order. ``timestamp_us`` is the image's own timestamp (image clock). Sizes and intrinsics come from
the rig file (images are not opened). ``is_ceiling``: the rig file's value, else optical-axis elevation
above ``--ceiling-elevation`` measured against the local up when geo-referenced (the CRS z axis of a projected
CRS, the ellipsoid normal at the camera for a geocentric one), the world z axis if not.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from lsi_tools.core.errors import LsiError, SourceLayoutError, UsageError
from lsi_tools.core.geo import first_off_earth
from lsi_tools.core.geometry import compose, elevation_deg, quat_canonical, quat_multiply, upright_quarter_turns
from lsi_tools.core.interpolate import AFTER_END, BEFORE_START, GAP_TOO_LONG, interpolate_trajectory
from lsi_tools.core.values import float_in, non_negative_float, positive_float
from lsi_tools.ingest.base import FrameChunk, option
from lsi_tools.ingest.kit import SourceRoot, missing_note, sha256_file
from lsi_tools.ingest.readers.georef_file import GeorefFile, read_georef_file
from lsi_tools.ingest.readers.image_list import ImageList, read_image_list
from lsi_tools.ingest.readers.rig_kalibr import RIG_FRAME_RE
from lsi_tools.ingest.readers.rigs import RIG_FORMATS, Rig, read_rig
from lsi_tools.ingest.readers.trajectories import NS_PER_UNIT, TRAJECTORY_FORMATS, read_trajectory

CHUNK_ROWS = 250_000
LEFT_OUT_LISTED = 10_000  # the manifest lists this many left-out images by name; all are counted
REASONS = {BEFORE_START: "before_trajectory_start", AFTER_END: "after_trajectory_end",
           GAP_TOO_LONG: "in_gap_longer_than_max"}


def _rig_frame_arg(text: str) -> str:
    """--rig-frame: auto, imu or camN (a bad spelling is bad usage; a camera the rig lacks, the file's fault)."""
    if RIG_FRAME_RE.fullmatch(text) is None:
        raise argparse.ArgumentTypeError(f"must be auto, imu or camN (N a camera number), got {text!r}")
    return text


@dataclass(frozen=True)
class RigCapture:
    """Multi-camera rig capture with a timestamped SLAM trajectory."""

    IMAGE_TRANSFER_FLAG = "--image-mode"  # --images is the image list here

    rig: Path = option("rig calibration: lsi rig .yaml/.json, Kalibr camchain.yaml or COLMAP rig_config.json")
    trajectory: Path = option("rig trajectory: TUM, EuRoC ground-truth CSV, kapture or LaMAR trajectories.txt")
    images: Path = option("image list 'timestamp_s camera_id path', an EuRoC cam*/data.csv or their folder")
    max_gap_ms: float = option("refuse images inside a trajectory interval longer than this", default=200.0,
                                type=positive_float)
    time_offset_ms: float = option("global offset added to every camera's own (image clock -> trajectory clock)",
                                   default=0.0)
    georef: Path | None = option("geo-reference file: CRS + crs_from_world, or control points", default=None,
                                 type=Path)
    trajectory_format: str = option("trajectory format", choices=("auto", *TRAJECTORY_FORMATS), default="auto")
    rig_format: str = option("rig file format", choices=("auto", *RIG_FORMATS), default="auto")
    rig_frame: str = option("Kalibr rig frame: auto (imu when every camera has T_cam_imu, else cam0), imu, or "
                            "camN for any camera N (the frame the trajectory's poses are of)", default="auto",
                            type=_rig_frame_arg)
    time_base: str = option("clock the trajectory is keyed by, for a Kalibr timeshift_cam_imu (t_imu = t_cam + "
                            "shift): imu applies the shift, camera does not; auto: imu for rig frame imu, camera "
                            "for a camera rig frame", choices=("auto", "camera", "imu"), default="auto")
    trajectory_time_unit: str = option("unit of kapture/LaMAR integer timestamps", choices=tuple(NS_PER_UNIT),
                                       default="us")
    device: str | None = option("device id to take from a kapture/LaMAR trajectory", default=None, type=str)
    shot_tolerance_ms: float = option("images this close in trajectory time form one rig shot", default=1.0,
                                       type=non_negative_float)
    sequence: str | None = option("sequence name; None means the rig id", default=None, type=str)
    scene: str = option("scene name written to every frame", default="rig")
    ceiling_elevation_deg: float = option("optical-axis elevation above which a camera counts as ceiling",
                                          flag="--ceiling-elevation", default=45.0, type=float_in(-90.0, 90.0))
    _state: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def frames(self) -> Iterator[FrameChunk]:
        if RIG_FRAME_RE.fullmatch(self.rig_frame) is None:
            raise UsageError(f"--rig-frame must be auto, imu or camN (N a camera number), got {self.rig_frame!r}")
        rig = read_rig(self.rig, self.rig_format, self.rig_frame)
        if rig.format != "kalibr" and (self.rig_frame != "auto" or self.time_base != "auto"):
            raise UsageError(f"--rig-frame and --time-base apply to Kalibr camchains only; {self.rig} is a rig file "
                             f"of format {rig.format} (its own rig frame and time offsets are used)")
        rig, time_base = _time_base(rig, self.time_base)
        traj = read_trajectory(self.trajectory, self.trajectory_format, self.device, self.trajectory_time_unit)
        imgs = read_image_list(self.images)
        geo = read_georef_file(self.georef) if self.georef is not None else None
        seq = self.sequence or rig.rig_id
        cam_idx = _camera_index(imgs, rig)
        sroot = SourceRoot(imgs.root)
        imgs = dataclasses.replace(imgs, rel_path=sroot.clean(imgs.rel_path, imgs.line_of))
        sroot.refuse_duplicates(imgs.rel_path, imgs.line_of)
        offsets = np.array([c.time_offset_ms for c in rig.cameras]) + self.time_offset_ms
        # Seconds since the first trajectory sample, from exact integer nanoseconds: epoch seconds as
        # float64 would keep only ~0.2 us, a visible error in the interpolation weight at 200 Hz.
        origin = traj.times_ns[0]
        query = (imgs.times_ns - origin) / 1e9 + offsets[cam_idx] / 1000.0
        res = interpolate_trajectory((traj.times_ns - origin) / 1e9, traj.q_world_from_device,
                                     traj.centre_world, query, max_gap=self.max_gap_ms / 1000.0)
        gid = _shot_groups(query, self.shot_tolerance_ms / 1000.0)
        notes = list(rig.notes)
        shot_cam = np.sort(gid * len(rig.cameras) + cam_idx)
        if (np.diff(shot_cam) == 0).any():
            notes.append(f"warning: some rig shots hold two images of one camera: --shot-tolerance-ms "
                         f"{self.shot_tolerance_ms:g} is too large for this capture")
        keep = np.flatnonzero(res.valid)
        left = self._left_out(imgs, res.reason, notes)
        if not len(keep):
            raise LsiError(f"{self.images}: no image has a pose: all {len(query)} are outside the trajectory "
                           f"{self.trajectory} or in gaps longer than {self.max_gap_ms:g} ms")
        # keyed "<role>:<path>" (the inputs need not share a folder)
        inputs = [("rig", Path(self.rig)), ("trajectory", Path(self.trajectory)),
                  *(("images", f) for f in imgs.files), *([("georef", Path(self.georef))] if self.georef else [])]
        files = {f"{role}:{p}": sha256_file(p) for role, p in inputs}
        self._state.update(rig=rig, traj=traj, geo=geo, seq=seq, notes=notes, files=files, left=left,
                           root=imgs.root, time_base=time_base)
        existing = sroot.find(imgs.rel_path[keep], lambda i: imgs.line_of(int(keep[i])))
        if note := missing_note(len(keep) - int(existing.sum()), len(keep), imgs.root, str(imgs.rel_path[keep[0]])):
            notes.append(note)
        sources = sroot.sources(imgs.rel_path[keep], existing) if existing.any() else None
        q_wr, t_wr = res.q[keep], res.centre[keep]
        for s in range(0, len(keep), CHUNK_ROWS):
            rows = keep[s:s + CHUNK_ROWS]
            yield self._chunk(rig, imgs, geo, seq, rows, cam_idx[rows], gid[rows], q_wr[s:s + CHUNK_ROWS],
                              t_wr[s:s + CHUNK_ROWS], res.interval[rows], existing[s:s + CHUNK_ROWS],
                              sources[s:s + CHUNK_ROWS] if sources is not None else None)

    def _chunk(self, rig: Rig, imgs: ImageList, geo: GeorefFile | None, seq: str, rows: np.ndarray,
               cidx: np.ndarray, gid: np.ndarray, q_wr: np.ndarray, t_wr: np.ndarray, interval: np.ndarray,
               existing: np.ndarray, sources: list[str | None] | None) -> FrameChunk:
        q_rc = np.stack([c.q_rig_from_cam for c in rig.cameras])
        t_rc = np.stack([c.t_rig_from_cam for c in rig.cameras])
        q_wc, t_wc = compose(q_wr, t_wr, q_rc[cidx], t_rc[cidx])  # world_from_cam = world_from_rig * rig_from_cam
        # level_from_cam: the CRS axes (projected) or east-north-up at the camera (geocentric) have z up
        q_up = q_wc if geo is None else quat_canonical(quat_multiply(geo.georef.level_from_world_q(t_wc), q_wc))
        fixed = np.array([-1 if c.is_ceiling is None else int(c.is_ceiling) for c in rig.cameras])[cidx]
        ceiling = np.where(fixed >= 0, fixed == 1, elevation_deg(q_up) > self.ceiling_elevation_deg)
        turns = pa.array(upright_quarter_turns(q_up), pa.int8(), mask=ceiling)
        rel = pa.array(imgs.rel_path[rows], pa.string())
        n = len(rows)
        cols: dict[str, Any] = {
            "image_id": pc.binary_join_element_wise(seq + "/", pc.replace_substring_regex(rel, r"\.[^./]*$", ""),
                                                    ""),
            "dataset": pa.repeat("rig", n), "scene": pa.repeat(self.scene, n), "sequence": pa.repeat(seq, n),
            "location_id": pc.binary_join_element_wise(
                seq + "/", pc.utf8_lpad(pc.cast(pa.array(gid), pa.string()), 6, "0"), ""),
            "camera_id": pa.array(imgs.camera[rows], pa.string()),
            "timestamp_us": (imgs.times_ns[rows] + 500) // 1000,
            "world_from_cam_q": q_wc, "world_from_cam_t": t_wc,
            "camera_model": pa.array([c.model for c in rig.cameras], pa.string()).take(cidx),
            "width": pa.array([c.width for c in rig.cameras], pa.int32()).take(cidx),
            "height": pa.array([c.height for c in rig.cameras], pa.int32()).take(cidx),
            "params": pa.array([list(c.params) if c.params else None for c in rig.cameras],
                               pa.list_(pa.float64())).take(cidx),
            "is_ceiling": ceiling, "upright_quarter_turns": turns,
            "interp_interval_ms": interval * 1000.0,
            "image_path": pc.if_else(pa.array(existing), pc.binary_join_element_wise(f"images/{seq}/", rel, ""),
                                     pa.nulls(n, pa.string())),
        }
        if geo is not None:
            cols["lat"], cols["lon"], cols["geo_height"] = lat, lon, h = geo.georef.wgs84(t_wc)
            if (i := first_off_earth(lat, lon, h)) is not None:
                raise SourceLayoutError(self.georef or "--georef", None, "a geo-reference that places every camera "
                                        "on the globe", f"image {imgs.rel_path[rows[i]]} (centre {t_wc[i].tolist()} m) "
                                        f"at lat {lat[i]:.6g}, lon {lon[i]:.6g}, height {h[i]:.6g}")
        return FrameChunk(cols, sources)

    def _left_out(self, imgs: ImageList, reason: np.ndarray, notes: list[str]) -> dict[str, Any]:
        bad = np.flatnonzero(reason != 0)
        counts = {name: int((reason == code).sum()) for code, name in REASONS.items()}
        listed = [{"image": str(imgs.rel_path[i]), "camera": str(imgs.camera[i]),
                   "timestamp_s": float(imgs.times_ns[i] / 1e9), "reason": REASONS[int(reason[i])]}
                  for i in bad[:LEFT_OUT_LISTED]]
        if len(bad):
            what = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in counts.items() if v)
            first = ", ".join(str(x["image"]) for x in listed[:3])
            notes.append(f"warning: {len(bad)} of {len(reason)} images left out, not guessed ({what}; max gap "
                         f"{self.max_gap_ms:g} ms), e.g. {first}; all in dataset.json 'left_out'")
        return {"count": int(len(bad)), "by_reason": counts, "images": listed,
                "truncated": bool(len(bad) > LEFT_OUT_LISTED)}

    def manifest(self) -> dict[str, Any]:
        s = self._state
        rig, traj, geo = s["rig"], s["traj"], s["geo"]
        notes = list(s["notes"])
        if geo is None:
            notes.append("not geo-referenced (no --georef): is_ceiling and upright use the trajectory's z as up")
        return {
            "name": f"{self.scene}/{s['seq']}",
            "source": {"format": "rig", "version": f"rig {rig.format}, trajectory {traj.format}",
                       "root": str(Path(s["root"]).resolve()), "files": s["files"]},
            "licence": "as provided by the capture's owner (not stated in the inputs)",
            "world_frame": {"name": "slam", "doc": f"frame of the {traj.format} trajectory {Path(traj.path).name}"
                                                   " (world_from_rig, metres as given by the SLAM)"},
            "georef": geo.georef.to_json() | {"fit": geo.to_json()} if geo is not None else None,
            "sequences": {s["seq"]: {
                "rig": rig.rig_id, "trajectory_format": traj.format, "trajectory_device": traj.device_id,
                "trajectory_poses": len(traj.times_ns), "trajectory_start_s": float(traj.times_ns[0] / 1e9),
                "trajectory_end_s": float(traj.times_ns[-1] / 1e9), "max_gap_ms": self.max_gap_ms,
                "time_offset_ms": self.time_offset_ms, "shot_tolerance_ms": self.shot_tolerance_ms,
                "time_offset_rule": "t_trajectory = t_image + (camera time_offset_ms + time_offset_ms) / 1000",
                "time_base": s["time_base"]}},
            "rigs": {rig.rig_id: rig.to_json()},
            "left_out": s["left"],
            "notes": notes,
        }


def _time_base(rig: Rig, choice: str) -> tuple[Rig, str | None]:
    """Apply the time base to a Kalibr rig: 'camera' drops timeshift_cam_imu (the trajectory is keyed by
    camera time already, as 4Seasons poses are), 'imu' keeps it. Other rigs keep their own offsets (None)."""
    if rig.format != "kalibr":
        return rig, None
    base = choice if choice != "auto" else ("imu" if rig.rig_frame == "imu" else "camera")
    if base == "imu":
        return rig, base
    shifted = {c.id: c.time_offset_ms for c in rig.cameras if c.time_offset_ms != 0.0}
    cams = tuple(dataclasses.replace(c, time_offset_ms=0.0) for c in rig.cameras)
    notes = list(rig.notes)
    if shifted:
        notes.append("time base camera: timeshift_cam_imu not applied (" + ", ".join(
            f"{k} {v:+.6g} ms" for k, v in shifted.items()) + "); the trajectory is taken as keyed by camera time")
    return dataclasses.replace(rig, cameras=cams, notes=notes), base


def _camera_index(imgs: ImageList, rig: Rig) -> np.ndarray:
    ids = rig.camera_ids()
    idx = pc.index_in(pa.array(imgs.camera, pa.string()), value_set=pa.array(ids, pa.string()))
    if idx.null_count:
        i = int(np.flatnonzero(pc.is_null(idx).to_numpy(zero_copy_only=False))[0])
        path, line = imgs.line_of(i)
        raise SourceLayoutError(path, line, f"a camera of the rig ({', '.join(ids)})", repr(imgs.camera[i]))
    return idx.to_numpy().astype(np.intp)


def _shot_groups(t: np.ndarray, tol: float) -> np.ndarray:
    """Group index per image: sorted by time, a new group starts where the step exceeds ``tol``."""
    order = np.argsort(t, kind="stable")
    new = np.concatenate([[0], (np.diff(t[order]) > tol).astype(np.int64)])
    gid = np.empty(len(t), np.int64)
    gid[order] = np.cumsum(new)
    return gid
