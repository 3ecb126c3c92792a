"""A 4Seasons recording (Wenzel et al., GCPR 2020) -> lsi_tools frames (``lsi convert 4seasons``).

Layout (FORMATS.md "4Seasons"; readers in ``readers/fourseasons.py``)::

    REC/GNSSPoses.txt            world_from_cam0 in the SLAM world per key frame (header names the columns)
    REC/result.txt               VIO world_from_cam0 per frame (``--poses vio``)
    REC/Transformations.txt      transform_S_AS, transform_w_gpsw, transform_e_gpsw, GNSS scale
    REC/times.txt                frame_id_ns t_s exposure (else the frame ids are taken from the cam0 file names)
    REC/undistorted_images/cam0|cam1/<frame_id_ns>.png
    CAL/undistorted_calib_0.txt, _1.txt, undistorted_calib_stereo.txt   (CAL: --calibration, default REC/../calibration)

Pose chain (``--poses gnss``, the default; the chain kapture's importer uses):
``ECEF_from_slam = e_gpsw * inverse(w_gpsw) * S_AS * scale(GNSS scale)`` (the scale applies to the GNSSPoses
centres), so ``ECEF_from_cam0 = ECEF_from_slam * slam_from_cam0``. The world frame is local and metric: East-
North-Up at the first posed frame's cam0 centre (its geodetic latitude/longitude on WGS84), so
``world_from_cam0 = inverse(ECEF_from_world) * ECEF_from_cam0`` and the manifest's georef holds
``{crs: EPSG:4978, crs_from_world: ECEF_from_world}`` (ECEF is recoverable exactly); lat/lon/height per image
via pyproj EPSG:4978 -> EPSG:4979 (ellipsoidal height). ``--poses vio``: result.txt's VIO frame as it is, not
geo-referenced (the published chain is for GNSSPoses).

cam1: ``world_from_cam1 = world_from_cam0 * inverse(cam1_from_cam0)`` with cam1_from_cam0 the stereo matrix.
Poses are keyed by camera time (frame ids); no IMU time shift is applied. A GNSS pose belongs to the frame with
the same id; a VIO pose to the frame whose time (times.txt t_s) is within 1 ms. Frames without a pose (GNSSPoses
holds key frames only) are left out and reported. One location per frame, shared by cam0 and cam1.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError, SourceLayoutError
from lsi_tools.core.geo import first_off_earth
from lsi_tools.core.geometry import Sim3, compose, invert, matrix_to_quat, upright_quarter_turns
from lsi_tools.ingest.base import FrameChunk, option
from lsi_tools.ingest.kit import SourceRoot, base_manifest, sha256_file
from lsi_tools.ingest.readers import fourseasons as fs
from lsi_tools.ingest.readers.text import optional_file

VIO_MATCH_NS = 1_000_000
LEFT_OUT_LISTED = 10_000
LICENCE = "4Seasons: Creative Commons Attribution-NonCommercial-ShareAlike 4.0 (CC BY-NC-SA 4.0)"
CITATION = ("P. Wenzel, R. Wang, N. Yang, Q. Cheng, Q. Khan, L. von Stumberg, N. Zeller, D. Cremers: 4Seasons: A "
            "Cross-Season Dataset for Multi-Weather SLAM in Autonomous Driving. GCPR 2020.")


def ecef_from_enu(lat_deg: float, lon_deg: float) -> np.ndarray:
    """Rotation whose columns are the East, North and Up axes at a geodetic latitude/longitude, in ECEF."""
    la, lo = np.radians(lat_deg), np.radians(lon_deg)
    return np.array([[-np.sin(lo), -np.sin(la) * np.cos(lo), np.cos(la) * np.cos(lo)],
                     [np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la) * np.sin(lo)],
                     [0.0, np.cos(la), np.sin(la)]])


def geodetic(ecef: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lat, lon, ellipsoidal height) of (N, 3) ECEF points (EPSG:4978 -> EPSG:4979)."""
    from pyproj import Transformer

    lon, lat, h = Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True).transform(
        ecef[:, 0], ecef[:, 1], ecef[:, 2])
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)


@dataclass(frozen=True)
class FourSeasons:
    """Converter of one 4Seasons recording (the two rectified cameras)."""

    src: Path = option("the recording folder (recording_YYYY-MM-DD_hh-mm-ss)", positional=True)
    calibration: Path | None = option("the calibration folder (default: REC/../calibration)", default=None,
                                      type=Path)
    poses: str = option("pose source: gnss (GNSSPoses.txt, geo-referenced) or vio (result.txt)",
                        choices=("gnss", "vio"), default="gnss")
    scene: str = option("scene name written to every frame", default="4seasons")
    _state: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def _calib_dir(self) -> Path:
        return Path(self.calibration) if self.calibration is not None else Path(self.src).parent / "calibration"

    def _frames(self, rec: Path, root: SourceRoot) -> tuple[np.ndarray, np.ndarray, Path]:
        """Frame ids (ns) and frame times (ns), from times.txt or the cam0 file names."""
        if optional_file(rec / "times.txt"):
            ids, t_ns, _ = fs.read_times(rec / "times.txt")
            return ids, t_ns, rec / "times.txt"
        names = [n for n in root.names("undistorted_images/cam0") if re.fullmatch(r"\d{1,19}\.png", n)]
        if not names:
            raise SourceLayoutError(rec, None, "times.txt or frames undistorted_images/cam0/<frame_id_ns>.png",
                                    "neither")
        ids = np.sort(np.array([int(n[:-4]) for n in names], np.int64))
        return ids, ids, rec / "undistorted_images" / "cam0"

    def _match(self, poses: fs.Timed, ids: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
        """Index into ``ids`` of each pose's frame, -1 where none."""
        key = ids if self.poses == "gnss" else t_ns
        pos = np.clip(np.searchsorted(key, poses.times_ns), 1, max(len(key) - 1, 1))
        cand = np.stack([pos - 1, np.minimum(pos, len(key) - 1)], 1)
        dist = np.abs(key[cand] - poses.times_ns[:, None])
        best = cand[np.arange(len(cand)), np.argmin(dist, 1)]
        ok = dist.min(1) <= (0 if self.poses == "gnss" else VIO_MATCH_NS)
        frame = np.where(ok, best, -1)
        by_frame = np.argsort(frame, kind="stable")
        f = frame[by_frame]
        dup = np.flatnonzero((f[1:] == f[:-1]) & (f[1:] >= 0))
        if len(dup):
            i = int(by_frame[dup[0] + 1])
            raise SourceLayoutError(poses.path, int(poses.lines[i]), "one pose per frame",
                                    f"a second pose for frame {ids[frame[i]]}")
        return frame

    def _georef(self, rec: Path, poses: fs.Timed) -> tuple[Sim3, list[str]]:
        """ECEF_from_slam (with the GNSS scale) from Transformations.txt, and notes."""
        path = rec / "Transformations.txt"
        blocks, scale = fs.read_transformations(path)
        self._state["files"]["Transformations.txt"] = sha256_file(path)
        rigid = {k: Sim3(1.0, q, t) for k, (q, t) in blocks.items()}
        ecef_from_slam = rigid["transform_e_gpsw"].compose(rigid["transform_w_gpsw"].inverse()).compose(
            rigid["transform_S_AS"]).compose(Sim3(scale, np.array([1.0, 0, 0, 0]), np.zeros(3)))
        notes = []
        if poses.scale is not None and not np.allclose(poses.scale, scale, rtol=1e-9, atol=0):
            notes.append(f"warning: the scale column of GNSSPoses.txt differs from the GNSS scale {scale!r} of "
                         "Transformations.txt (the latter is used)")
        return ecef_from_slam, notes

    def frames(self) -> Iterator[FrameChunk]:
        rec, cal = Path(self.src), self._calib_dir()
        if not rec.is_dir():
            raise SourceLayoutError(rec, None, "a 4Seasons recording folder", "no such folder")
        cams = [fs.read_pinhole(cal / f"undistorted_calib_{k}.txt") for k in (0, 1)]
        q_10, t_10 = fs.read_stereo(cal / "undistorted_calib_stereo.txt")   # cam1_from_cam0
        files = {f"calibration/undistorted_calib_{k}.txt": sha256_file(cal / f"undistorted_calib_{k}.txt")
                 for k in (0, 1)}
        files["calibration/undistorted_calib_stereo.txt"] = sha256_file(cal / "undistorted_calib_stereo.txt")
        pose_file = rec / ("GNSSPoses.txt" if self.poses == "gnss" else "result.txt")
        poses = fs.read_gnss_poses(pose_file) if self.poses == "gnss" else fs.read_vio(pose_file)
        files[pose_file.name] = sha256_file(pose_file)
        self._state.update(files=files, notes=[], georef=None)
        root = SourceRoot(rec)
        ids, t_ns, frames_from = self._frames(rec, root)
        if frames_from.name == "times.txt":
            files["times.txt"] = sha256_file(frames_from)
        frame = self._match(poses, ids, t_ns)
        unmatched = int((frame < 0).sum())
        if unmatched:
            self._state["notes"].append(f"warning: {unmatched} poses of {pose_file.name} match no frame of "
                                        f"{frames_from.name} (not used)")
        use = np.flatnonzero(frame >= 0)
        if not len(use):
            raise LsiError(f"{pose_file}: no pose matches a frame of {frames_from}")
        order = use[np.argsort(frame[use])]
        q_s0, c_s0 = poses.q_world_from_cam0[order], poses.centre[order]   # slam (or VIO) world_from_cam0
        fid = ids[frame[order]]
        if self.poses == "gnss":
            q_w0, c_w0, geo = self._to_enu(rec, poses, q_s0, c_s0)
        else:
            q_w0, c_w0, geo = q_s0, c_s0, None
        q_01, t_01 = invert(q_10[None], t_10[None])                        # cam0_from_cam1
        q_w1, c_w1 = compose(q_w0, c_w0, q_01, t_01)
        finite = np.isfinite(np.hstack([q_w0, c_w0, q_w1, c_w1])).all(1)
        if not finite.all():  # a huge but finite coordinate overflows on the way to ECEF and ENU
            i = int(np.flatnonzero(~finite)[0])
            raise SourceLayoutError(pose_file, int(poses.lines[order[i]]), "a pose that stays finite once placed "
                                    "in the world frame (a centre within reach of the globe)",
                                    f"centre {c_s0[i].tolist()}")
        self._state["left"] = self._left_out(ids, set(fid.tolist()))
        self._state.update(n_frames=len(ids), cams=cams, q_01=q_01[0], t_01=t_01[0])
        yield self._chunk(rec, root, fid, cams, [(q_w0, c_w0), (q_w1, c_w1)], geo)

    def _to_enu(self, rec: Path, poses: fs.Timed, q_s0: np.ndarray, c_s0: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, Sim3]:
        """world_from_cam0 in the ENU frame at the first posed frame, and ECEF_from_world."""
        ecef_from_slam, notes = self._georef(rec, poses)
        self._state["notes"] += notes
        origin = ecef_from_slam.apply(c_s0[:1])
        lat, lon, h = geodetic(origin)
        if first_off_earth(lat, lon, h) is not None or not np.isfinite(origin).all():
            raise SourceLayoutError(rec / "Transformations.txt", None, "transforms that place the first posed frame "
                                    "on the globe (ECEF metres)", f"ECEF {origin[0].tolist()}")
        ecef_from_world = Sim3(1.0, matrix_to_quat(ecef_from_enu(float(lat[0]), float(lon[0]))[None])[0], origin[0])
        world_from_slam = ecef_from_world.inverse().compose(ecef_from_slam)
        q_w0, c_w0 = world_from_slam.apply_poses(q_s0, c_s0)
        self._state["georef"] = {"crs": "EPSG:4978", "crs_from_world": ecef_from_world.to_json(),
                                 "vertical_datum": "WGS84 ellipsoid (EPSG:4979 heights)",
                                 "doc": "ECEF_from_world: world = East-North-Up at the first posed frame's cam0"}
        return q_w0, c_w0, ecef_from_world

    def _chunk(self, rec: Path, root: SourceRoot, fid: np.ndarray, cams: list[fs.Pinhole],
               poses: list[tuple[np.ndarray, np.ndarray]], geo: Sim3 | None) -> FrameChunk:
        n, seq = len(fid), rec.resolve().name
        rel = np.array([f"undistorted_images/cam{k}/{f}.png" for k in (0, 1) for f in fid.tolist()], object)
        exists = root.find(root.clean(rel, lambda i: (rec, None)), lambda i: (rec / str(rel[i]), None))
        q = np.concatenate([poses[0][0], poses[1][0]])
        c = np.concatenate([poses[0][1], poses[1][1]])
        cam = [f"cam{k}" for k in (0, 1) for _ in range(n)]
        self._state.update(n=2 * n, missing=2 * n - int(exists.sum()))
        cols: dict[str, Any] = {
            "image_id": [f"{seq}/{r[len('undistorted_images/'):-4]}" for r in rel.tolist()],
            "dataset": ["4seasons"] * (2 * n), "scene": [self.scene] * (2 * n), "sequence": [seq] * (2 * n),
            "location_id": [f"{seq}/{f}" for f in fid.tolist()] * 2, "camera_id": cam,
            "timestamp_us": (np.concatenate([fid, fid]) + 500) // 1000,
            "world_from_cam_q": q, "world_from_cam_t": c, "is_ceiling": np.zeros(2 * n, bool),
            "camera_model": ["PINHOLE"] * (2 * n),
            "width": [cams[k].width for k in (0, 1) for _ in range(n)],
            "height": [cams[k].height for k in (0, 1) for _ in range(n)],
            "params": [[cams[k].fx, cams[k].fy, cams[k].cx, cams[k].cy] for k in (0, 1) for _ in range(n)],
            "image_path": [f"images/{r}" if e else None for r, e in zip(rel.tolist(), exists, strict=True)],
        }
        if geo is not None:
            cols["lat"], cols["lon"], cols["geo_height"] = lat, lon, h = geodetic(geo.apply(c))
            if (i := first_off_earth(lat, lon, h)) is not None:  # cam0 rows first: a cam1 row blames the baseline
                blame = rec / "GNSSPoses.txt" if i < n else self._calib_dir() / "undistorted_calib_stereo.txt"
                raise SourceLayoutError(blame, None, "poses and a stereo baseline that keep every camera on "
                                        "the globe", f"{rel[i]} at lat {lat[i]:.6g}, lon {lon[i]:.6g}")
            cols["upright_quarter_turns"] = upright_quarter_turns(q)
        return FrameChunk(cols, root.sources(rel, exists))

    def _left_out(self, ids: np.ndarray, posed: set[int]) -> dict[str, Any]:
        bad = [int(f) for f in ids.tolist() if f not in posed]
        return {"count": 2 * len(bad), "by_reason": {"no_pose_for_frame": 2 * len(bad)},
                "frames": bad[:LEFT_OUT_LISTED], "truncated": len(bad) > LEFT_OUT_LISTED}

    def manifest(self) -> dict[str, Any]:
        s = self._state
        notes = list(s["notes"])
        if s["left"]["count"]:
            notes.append(f"warning: {s['left']['count'] // 2} of {s['n_frames']} frames have no pose in "
                         f"{'GNSSPoses.txt (key frames only)' if self.poses == 'gnss' else 'result.txt'}: their "
                         f"{s['left']['count']} images are left out, not guessed; all in dataset.json 'left_out'")
        if s["missing"]:
            notes.append(f"{s['missing']} of {s['n']} images missing under undistorted_images (poses kept)")
        world = (("4seasons-enu", "East-North-Up (metres) at the first posed frame's cam0 centre; georef "
                  "crs_from_world maps it to ECEF (EPSG:4978)") if self.poses == "gnss" else
                 ("4seasons-vio", "the VIO world frame of result.txt (not geo-referenced)"))
        rig = {"cam0": {"rig_from_cam_q": [1.0, 0.0, 0.0, 0.0], "rig_from_cam_t": [0.0, 0.0, 0.0]},
               "cam1": {"rig_from_cam_q": s["q_01"].tolist(), "rig_from_cam_t": s["t_01"].tolist()}}
        return base_manifest(
            f"4seasons/{Path(self.src).resolve().name}", "4seasons", f"4Seasons recording ({self.poses} poses)",
            Path(self.src), s["files"], licence=LICENCE, citation=CITATION, world_frame=world,
            georef=s["georef"], notes=notes, left_out=s["left"],
            rigs={"4seasons-stereo": {"rig_frame": "cam0", "cameras": rig}},
            poses={"source": self.poses, "time_shift_applied": False,
                   "chain": "ECEF_from_cam0 = e_gpsw * inv(w_gpsw) * S_AS * scale(GNSS scale) * slam_from_cam0"
                   if self.poses == "gnss" else "result.txt world_from_cam0 as given"})
