"""A kapture 1.1 folder -> lsi_tools frames (``lsi convert kapture``).

Source layout (FORMATS.md "kapture text layout"; readers in ``readers/kapture.py``)::

    SRC/sensors/sensors.txt            cameras: COLMAP model, width, height, parameters
    SRC/sensors/rigs.txt               optional: sensor_from_rig per (rig, sensor)
    SRC/sensors/trajectories.txt       device_from_world per (timestamp, device); device = a sensor or a rig
    SRC/sensors/records_camera.txt     (timestamp, camera, image path under SRC/sensors/records_data/)

Pose chain per image (timestamp ts, camera c): if the trajectory holds c at ts, ``cam_from_world`` is that
pose; if c belongs to rig r and the trajectory holds r at ts, ``cam_from_world = cam_from_rig *
rig_from_world`` (what kapture's ``rigs_remove_inplace`` computes); both at once must agree within 1e-6 m /
1e-6 deg (the camera's own pose is then used), else the image is refused (one image, two poses). Then
``world_from_cam = inverse(cam_from_world)``. An image whose timestamp has no pose is left out and reported
(manifest ``left_out`` + a warning), or with ``--interpolate`` placed on the device's trajectory as the rig
route does (``core.interpolate``: slerp, linear device centre, never extrapolated, left out inside gaps longer
than ``--max-gap-ms``; ``world_from_cam = world_from_device * device_from_cam``).

One capture location per (timestamp, rig) shot (``<scene>/<rig>/<timestamp>``; a camera outside any rig is
its own device); ``sequence`` is the device id, ``camera_id`` the sensor id. ``timestamp_us`` from the integer
timestamps in ``--time-unit`` (kapture does not fix the unit; microseconds is the common choice). The world
frame is the kapture's own; GNSS records are not read, so nothing is geo-referenced, and ``is_ceiling`` is
False (a kapture world has no known up axis).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from lsi_tools.core.errors import LsiError, SourceLayoutError
from lsi_tools.core.geometry import compose, invert, rotation_error_deg
from lsi_tools.core.interpolate import AFTER_END, BEFORE_START, GAP_TOO_LONG, interpolate_trajectory
from lsi_tools.core.values import positive_float
from lsi_tools.ingest.base import FrameChunk, option
from lsi_tools.ingest.kit import SourceRoot, base_manifest, missing_note, sha256_file
from lsi_tools.ingest.readers import kapture as kr
from lsi_tools.ingest.readers.text import optional_file
from lsi_tools.ingest.readers.trajectories import NS_PER_UNIT

LEFT_OUT_LISTED = 10_000
NO_POSE = 9  # a reason code of our own: no pose at the timestamp and no --interpolate
REASONS = {NO_POSE: "no_pose_at_timestamp", BEFORE_START: "before_trajectory_start",
           AFTER_END: "after_trajectory_end", GAP_TOO_LONG: "in_gap_longer_than_max"}
AGREE_M, AGREE_DEG = 1e-6, 1e-6  # a camera's own pose and its rig's composed pose count as one within these
FILES = ("sensors.txt", "rigs.txt", "trajectories.txt", "records_camera.txt")


def _index_in(values: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Position of each value in ``keys`` (strings), -1 where absent."""
    idx = pc.index_in(pa.array(values, pa.string()), value_set=pa.array(keys, pa.string()))
    return pc.fill_null(idx, -1).to_numpy(zero_copy_only=False).astype(np.int64)


def lookup(traj: kr.Poses, device: np.ndarray, ts: np.ndarray) -> np.ndarray:
    """Row of ``traj`` holding (ts[i], device[i]), or -1; vectorised per device (devices are few)."""
    out = np.full(len(ts), -1, np.int64)
    for d in set(device.tolist()) - {None}:
        rows = np.flatnonzero(traj.device == d)
        want = np.flatnonzero(device == d)
        if not len(rows) or not len(want):
            continue
        rows = rows[np.argsort(traj.key[rows], kind="stable")]
        times = traj.key[rows]
        pos = np.minimum(np.searchsorted(times, ts[want]), len(times) - 1)
        hit = times[pos] == ts[want]
        out[want[hit]] = rows[pos[hit]]
    return out


@dataclass(frozen=True)
class Kapture:
    """Converter of a kapture 1.1 folder (sensors, rigs, trajectories, camera records)."""

    src: Path = option("the kapture folder (holding sensors/)", positional=True)
    interpolate: bool = option("place images whose timestamp has no pose on their device's trajectory "
                               "(slerp + linear centre; never extrapolated)", default=False)
    max_gap_ms: float = option("with --interpolate: leave out images inside a trajectory interval longer than this",
                               default=200.0, type=positive_float)
    time_unit: str = option("unit of the kapture's integer timestamps", choices=tuple(NS_PER_UNIT), default="us")
    scene: str = option("scene name written to every frame", default="kapture")
    _state: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def frames(self) -> Iterator[FrameChunk]:
        sdir = Path(self.src) / "sensors"
        if not sdir.is_dir():
            raise SourceLayoutError(self.src, None, "a kapture folder holding sensors/", "no sensors folder")
        sensors = kr.read_sensors(sdir / "sensors.txt")
        rigs = kr.read_rigs(sdir / "rigs.txt", sensors) if optional_file(sdir / "rigs.txt") else None
        rig_ids = set(rigs.key.tolist()) if rigs is not None else set()
        traj = kr.read_trajectories(sdir / "trajectories.txt", set(sensors.types) | rig_ids)
        rec = kr.read_records_camera(sdir / "records_camera.txt", sensors)
        unit = NS_PER_UNIT[self.time_unit]
        why = f"from --time-unit {self.time_unit}"
        kr.to_ns(rec.path, rec.line, rec.timestamp, self.time_unit, unit, why)  # timestamp_us below then fits
        kr.to_ns(traj.path, traj.line, traj.key, self.time_unit, unit, why)     # and trajectory time differences
        root = SourceRoot(sdir / "records_data")

        def locate(i: int) -> tuple[Path, int]:
            return rec.path, rec.line(i)

        rel = root.clean(rec.image, locate)
        root.refuse_duplicates(rel, locate)
        m = _index_in(rec.device, rigs.device if rigs is not None else np.zeros(0, object))  # row of rigs.txt
        rig_of = np.full(len(m), None, object)
        if rigs is not None:
            rig_of[m >= 0] = rigs.key[m[m >= 0]]
        own, via = lookup(traj, rec.device, rec.timestamp), lookup(traj, rig_of, rec.timestamp)
        self._state["notes"] = []
        if rigs is not None:
            self._one_pose_each(traj, rigs, rec, m, rig_of, own, via)
        q_wc, t_wc, interval, reason = self._poses(traj, rigs, rec, m, rig_of, own, via)
        keep = np.flatnonzero(reason == 0)
        device = np.where(m >= 0, rig_of, rec.device)
        self._state.update(left=self._left_out(rel, rec, reason), files={
            f"sensors/{f}": sha256_file(sdir / f) for f in FILES if (sdir / f).is_file()},
            cameras=len(sensors.cameras), rigs=sorted(rig_ids), poses=len(traj.key))
        if not len(keep):
            raise LsiError(f"{rec.path}: no image has a pose: all {len(reason)} are left out")
        yield self._chunk(sensors, rec, rel[keep], root, keep, device[keep], q_wc[keep], t_wc[keep],
                          interval[keep])

    def _one_pose_each(self, traj: kr.Poses, rigs: kr.Poses, rec: kr.RecordsCamera, m: np.ndarray,
                       rig_of: np.ndarray, own: np.ndarray, via: np.ndarray) -> None:
        """An image posed both directly and through its rig: the two must agree (then the camera's own pose is
        used: ``via`` is cleared in place), else it is refused."""
        both = np.flatnonzero((own >= 0) & (via >= 0))
        if not len(both):
            return
        q_v, t_v = compose(rigs.q[m[both]], rigs.t[m[both]], traj.q[via[both]], traj.t[via[both]])
        q_o, c_o = invert(traj.q[own[both]], traj.t[own[both]])
        q_v, c_v = invert(q_v, t_v)
        bad = np.flatnonzero((np.linalg.norm(c_o - c_v, axis=1) > AGREE_M) | (rotation_error_deg(q_o, q_v) > AGREE_DEG))
        if len(bad):
            i = int(both[bad[0]])
            raise SourceLayoutError(traj.path, traj.line(int(via[i])), f"one pose for image {rec.image[i]} (at "
                                    f"{rec.path.name}:{rec.line(i)}), or two that agree", f"poses of both camera "
                                    f"{rec.device[i]} (line {traj.line(int(own[i]))}) and its rig {rig_of[i]}")
        via[both] = -1
        self._state["notes"].append(f"{len(both)} images posed both directly and through their rig (agreeing "
                                    f"within {AGREE_M:g} m / {AGREE_DEG:g} deg): the camera's own pose is used")

    def _poses(self, traj: kr.Poses, rigs: kr.Poses | None, rec: kr.RecordsCamera, m: np.ndarray,
               rig_of: np.ndarray, own: np.ndarray, via: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """world_from_cam per record (NaN where none), interval (ms, 0 for an exact pose) and reason codes."""
        n = len(own)
        q_cw, t_cw = np.full((n, 4), np.nan), np.full((n, 3), np.nan)
        o = np.flatnonzero(own >= 0)
        q_cw[o], t_cw[o] = traj.q[own[o]], traj.t[own[o]]
        v = np.flatnonzero(via >= 0)
        if len(v) and rigs is not None:  # cam_from_world = cam_from_rig * rig_from_world
            q_cw[v], t_cw[v] = compose(rigs.q[m[v]], rigs.t[m[v]], traj.q[via[v]], traj.t[via[v]])
        q_wc, t_wc = np.full((n, 4), np.nan), np.full((n, 3), np.nan)
        have = np.flatnonzero((own >= 0) | (via >= 0))
        q_wc[have], t_wc[have] = invert(q_cw[have], t_cw[have])
        interval = np.zeros(n)
        reason = np.where((own >= 0) | (via >= 0), 0, NO_POSE).astype(np.int8)
        if self.interpolate and (reason != 0).any():
            self._interpolate(traj, rigs, rec, m, rig_of, reason, q_wc, t_wc, interval)
        return q_wc, t_wc, interval, reason

    def _interpolate(self, traj: kr.Poses, rigs: kr.Poses | None, rec: kr.RecordsCamera, m: np.ndarray,
                     rig_of: np.ndarray, reason: np.ndarray, q_wc: np.ndarray, t_wc: np.ndarray,
                     interval: np.ndarray) -> None:
        """Fill the records without an exact pose from their device's trajectory (in place)."""
        # the rig's trajectory when it has one, else the camera's own
        on_rig = (m >= 0) & np.isin(rig_of.astype(str), list(set(traj.device.tolist())))
        device = np.where(on_rig, rig_of, rec.device)
        unit_ms = NS_PER_UNIT[self.time_unit] / 1e6
        for d in set(device[reason != 0].tolist()):
            want = np.flatnonzero((reason != 0) & (device == d))
            rows = np.flatnonzero(traj.device == d)
            if not len(rows):
                continue  # no trajectory for this device at all: stays "no pose"
            rows = rows[np.argsort(traj.key[rows], kind="stable")]
            origin = traj.key[rows[0]]
            q_wd, c_wd = invert(traj.q[rows], traj.t[rows])   # world_from_device
            res = interpolate_trajectory((traj.key[rows] - origin) * unit_ms, q_wd, c_wd,
                                         (rec.timestamp[want] - origin) * unit_ms, max_gap=self.max_gap_ms)
            q, t = res.q, res.centre
            in_rig = on_rig[want]
            if in_rig.any() and rigs is not None:  # world_from_cam = world_from_rig * rig_from_cam
                q_rc, t_rc = invert(rigs.q[m[want[in_rig]]], rigs.t[m[want[in_rig]]])
                q[in_rig], t[in_rig] = compose(q[in_rig], t[in_rig], q_rc, t_rc)
            reason[want] = res.reason
            ok = want[res.valid]
            q_wc[ok], t_wc[ok], interval[ok] = q[res.valid], t[res.valid], res.interval[res.valid]

    def _chunk(self, sensors: kr.Sensors, rec: kr.RecordsCamera, rel: np.ndarray, root: SourceRoot,
               keep: np.ndarray, device: np.ndarray, q_wc: np.ndarray, t_wc: np.ndarray, interval: np.ndarray
               ) -> FrameChunk:
        exists = root.find(rel, lambda i: (rec.path, rec.line(int(keep[i]))))
        sources = root.sources(rel, exists)
        cams = list(sensors.cameras.values())
        cidx = pa.array(_index_in(rec.device[keep], np.array([c.id for c in cams], object)))
        ts = rec.timestamp[keep]
        n = len(keep)
        self._state.update(n=n, missing=n - int(exists.sum()), first=str(rel[0]) if n else None)
        rel_a, dev_a = pa.array(rel, pa.string()), pa.array(device, pa.string())
        return FrameChunk({
            "image_id": pc.binary_join_element_wise(self.scene + "/", pc.replace_substring_regex(
                rel_a, r"\.[^./]*$", ""), ""),
            "dataset": pa.repeat("kapture", n), "scene": pa.repeat(self.scene, n),
            "sequence": dev_a, "camera_id": pa.array(rec.device[keep], pa.string()),
            "location_id": pc.binary_join_element_wise(self.scene + "/", dev_a, "/",
                                                       pc.cast(pa.array(ts), pa.string()), ""),
            "timestamp_us": (ts * NS_PER_UNIT[self.time_unit] + 500) // 1000,
            "world_from_cam_q": q_wc, "world_from_cam_t": t_wc, "is_ceiling": np.zeros(n, bool),
            "camera_model": pa.array([c.model for c in cams], pa.string()).take(cidx),
            "width": pa.array([c.width for c in cams], pa.int32()).take(cidx),
            "height": pa.array([c.height for c in cams], pa.int32()).take(cidx),
            "params": pa.array([list(c.params) if c.params else None for c in cams],
                               pa.list_(pa.float64())).take(cidx),
            "interp_interval_ms": interval if self.interpolate else pa.nulls(n, pa.float64()),
            "image_path": pc.if_else(pa.array(exists), pc.binary_join_element_wise("images/", rel_a, ""),
                                     pa.nulls(n, pa.string())),
        }, sources)

    def _left_out(self, rel: np.ndarray, rec: kr.RecordsCamera, reason: np.ndarray) -> dict[str, Any]:
        bad = np.flatnonzero(reason != 0)
        counts = {name: int((reason == code).sum()) for code, name in REASONS.items()}
        listed = [{"image": str(rel[i]), "camera": str(rec.device[i]), "timestamp": int(rec.timestamp[i]),
                   "reason": REASONS[int(reason[i])]} for i in bad[:LEFT_OUT_LISTED]]
        return {"count": int(len(bad)), "by_reason": counts, "images": listed,
                "truncated": bool(len(bad) > LEFT_OUT_LISTED)}

    def manifest(self) -> dict[str, Any]:
        s = self._state
        notes = list(s["notes"])
        left = s["left"]
        if left["count"]:
            what = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in left["by_reason"].items() if v)
            first = ", ".join(x["image"] for x in left["images"][:3])
            notes.append(f"warning: {left['count']} of {left['count'] + s['n']} images left out, not guessed "
                         f"({what}), e.g. {first}; all in dataset.json 'left_out'")
        if note := missing_note(s["missing"], s["n"], "sensors/records_data", s["first"]):
            notes.append(note)
        return base_manifest(
            f"kapture/{self.scene}", "kapture", "kapture 1.1 (text)", Path(self.src) / "sensors" / "records_data",
            s["files"], licence="as provided by the data's owner (not stated in the kapture folder)",
            world_frame=("kapture-world", "the kapture's own world frame (trajectories.txt is device_from_world "
                                          "in it); not geo-referenced here"),
            notes=notes, left_out=left,
            poses={"interpolate": self.interpolate, "max_gap_ms": self.max_gap_ms if self.interpolate else None,
                   "time_unit": self.time_unit, "trajectory_poses": s["poses"], "rigs": s["rigs"],
                   "cameras": s["cameras"]})
