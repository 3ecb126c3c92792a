"""NavVis Indoor Dataset (the TUM-LSI release) -> lsi_tools frames.

Source layout (SRC)::

    poses/<scan>_poses.xml               scan_from_cam: translation = camera centre, rotation (w, x, y, z)
    geo-reference.xml                    root geo-reference + root_from_scan per scan
    images/<scan>/<loc>-cam<k>.jpg       optional (by licence request)
    tum-lsi_train.txt, tum-lsi_test.txt  optional official split, '<scan>/<loc>-cam<k>.jpg' per line

World frame: the root frame of geo-reference.xml (metric, z up, one frame for all scans):
``world_from_cam = root_from_scan * scan_from_cam``. Geo chain (FORMATS.md, verified):
``[E, N] = Rz(angle) @ p_root[:2]`` with the angle in radians, then the inverse of the PROJ string gives
lon/lat; height = p_root.z + <z> (datum unknown: "height above ground"). So ``crs_from_world`` is the
rigid transform Rz(angle) with translation (0, 0, z), scale 1.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError, SourceLayoutError, UsageError
from lsi_tools.core.geo import Georef, crs_kind, crs_to_lonlat, first_off_earth
from lsi_tools.core.geometry import Sim3, compose, elevation_deg, upright_quarter_turns
from lsi_tools.core.rig_recovery import recover_rig
from lsi_tools.core.values import float_in
from lsi_tools.ingest.base import FrameChunk, option
from lsi_tools.ingest.kit import SourceRoot, base_manifest, image_sizes, sha256_bytes
from lsi_tools.ingest.readers.navvis_xml import (
    NORM_COUNT,
    NORM_REFUSE,
    SCAN_RE,
    read_georeference,
    read_poses,
    read_split_list,
)
from lsi_tools.ingest.readers.text import optional_file, read_text

RIGID_TOL_M = 1e-3
RIGID_TOL_DEG = 0.01
SPLIT_FILES = {"train": "tum-lsi_train.txt", "test": "tum-lsi_test.txt"}

LICENCE = ("NavVis Indoor Dataset End-User License Agreement (poses and geo-reference public; images by "
           "licence request from NavVis)")
CITATION = ("F. Walch, C. Hazirbas, L. Leal-Taixe, T. Sattler, S. Hilsenbeck, D. Cremers: Image-based "
            "localization using LSTMs for structured feature correlation. ICCV 2017.")


@dataclass(frozen=True)
class NavvisIndoor:
    """Converter of a NavVis Indoor Dataset release."""

    src: Path = option("release folder (holds poses/ and geo-reference.xml)", positional=True)
    scans: tuple[str, ...] = option("convert only this scan (repeatable; default: every poses file)",
                                    flag="--scan", repeat=True)
    ceiling_elevation_deg: float = option("optical-axis elevation above which a camera counts as ceiling",
                                          flag="--ceiling-elevation", default=45.0, type=float_in(-90.0, 90.0))
    ceiling_cameras: tuple[str, ...] = option(
        "camera id that is a ceiling camera whatever its elevation (repeatable; replaces the elevation test)",
        flag="--ceiling-camera", repeat=True)
    scene: str = option("scene name written to every frame", flag="--scene", default="navvis-indoor")
    _state: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def _scan_files(self) -> list[tuple[str, Path]]:
        poses_dir = Path(self.src) / "poses"
        if not poses_dir.is_dir():
            raise SourceLayoutError(poses_dir, None, "a folder of <scan>_poses.xml files", "no such folder")
        found = {}
        for p in sorted(poses_dir.glob("*_poses.xml")):
            scan = p.name[: -len("_poses.xml")]
            if not SCAN_RE.match(scan):
                raise SourceLayoutError(p, None, "a file name like '2015-08-16_15.34.11_poses.xml'", p.name)
            found[scan] = p
        if self.scans:
            missing = [s for s in self.scans if s not in found]
            if missing:
                raise LsiError(f"{poses_dir}: no poses file for scan(s) {', '.join(missing)}")
            return [(s, found[s]) for s in dict.fromkeys(self.scans)]
        if not found:
            raise SourceLayoutError(poses_dir, None, "at least one <scan>_poses.xml", "none")
        return list(found.items())

    def frames(self) -> Iterator[FrameChunk]:
        src = Path(self.src)
        geo_path = src / "geo-reference.xml"
        geo_bytes = read_text(geo_path, "the release's geo-reference.xml", "xml_bytes", lines=False)
        geo = read_georeference(geo_path, geo_bytes)
        files = {"geo-reference.xml": sha256_bytes(geo_bytes)}
        scans = self._scan_files()
        for scan, _ in scans:
            if scan not in geo.scans:
                raise SourceLayoutError(geo_path, "bundle", f"a <dataset> for scan {scan}", "none")
        crs_from_world = Sim3(1.0, np.array([np.cos(geo.angle_rad / 2), 0.0, 0.0, np.sin(geo.angle_rad / 2)]),
                              np.array([0.0, 0.0, geo.z]))
        try:
            crs_to_lonlat(geo.proj, np.zeros(1), np.zeros(1))  # refuse an unusable CRS before any work
            kind = crs_kind(geo.proj)
        except LsiError:
            raise SourceLayoutError(geo_path, "bundle/georeference/proj", "a PROJ string pyproj accepts",
                                    repr(geo.proj)) from None
        if kind != "projected":  # the chain makes (E, N) in metres: degrees or ECEF would be misread
            raise SourceLayoutError(geo_path, "bundle/georeference/proj", "a projected PROJ string in metres (the "
                                    "release's is +proj=tmerc)", f"{geo.proj!r}, a {kind} CRS")
        georef = Georef(geo.proj, crs_from_world, "unknown (height above the ground of the root frame)",
                        "[E, N, H] = Rz(angle) @ p_world + (0, 0, z), then inverse PROJ for lon/lat. Accuracy: on "
                        "the real release this chain agrees with independent lat/lon of the building up to a "
                        "constant offset of about 3 m: lat/lon are good to metres, not centimetres")
        splits = self._official_split(src, scans)
        self._state.update(georef=georef, files=files, rigs={}, sequences={}, notes=[],
                           has_split=splits is not None, renormalised={},
                           georef_renormalised=[s for s, _ in scans if s in geo.renormalised])
        for scan, path in scans:
            data = read_text(path, "a NavVis poses XML file", "xml_bytes", lines=False)
            files[f"poses/{path.name}"] = sha256_bytes(data)
            yield self._scan_chunk(src, scan, path, data, geo.scans[scan], georef, splits)

    def _official_split(self, src: Path, scans: list[tuple[str, Path]]) -> dict[str, Any] | None:
        """{image_id: (split, file, line)} from the official lists, or None when the release has none."""
        present = {k: src / v for k, v in SPLIT_FILES.items() if optional_file(src / v)}
        if not present:
            return None
        names = {s for s, _ in scans}
        out: dict[str, Any] = {}
        for split, path in present.items():
            for image_id, (fname, lineno) in read_split_list(path, names).items():
                if image_id in out:
                    raise SourceLayoutError(path, lineno, "each image in only one official list",
                                            f"{image_id}, also in {Path(out[image_id][1]).name}")
                out[image_id] = (split, fname, lineno)
        return out

    def _scan_chunk(self, src: Path, scan: str, path: Path, data: bytes, root_from_scan: tuple[np.ndarray, np.ndarray],
                    georef: Georef, splits: dict[str, Any] | None) -> FrameChunk:
        poses = read_poses(path, data)
        if poses.renormalised:
            self._state["renormalised"][scan] = poses.renormalised
        q, t = compose(root_from_scan[0], root_from_scan[1], poses.q, poses.t)
        n = len(poses.ids)
        cams = np.array(poses.cameras)
        image_ids = [f"{scan}/{i}" for i in poses.ids]
        if self.ceiling_cameras:
            unknown = sorted(set(self.ceiling_cameras) - set(cams.tolist()))
            if unknown:
                raise UsageError(f"--ceiling-camera {unknown[0]}: scan {scan} has no such camera "
                                 f"(it has {', '.join(sorted(set(cams.tolist())))})")
            ceiling = np.isin(cams, list(self.ceiling_cameras))
        else:
            ceiling = elevation_deg(q) > self.ceiling_elevation_deg
        turns = upright_quarter_turns(q)
        lat, lon, h = georef.wgs84(t)
        if (i := first_off_earth(lat, lon, h)) is not None:
            raise SourceLayoutError(path, f"pose[{i}]/translation", "a camera centre that geo-reference.xml "
                                    "places on the globe", f"centre {t[i].tolist()} m in the root frame, at lat "
                                    f"{lat[i]:.6g}, lon {lon[i]:.6g}, height {h[i]:.6g}")
        rig = recover_rig(np.array(poses.locations), cams, q, t, reference="cam0")
        self._record_rig(scan, rig, cams, ceiling, turns, root_from_scan)
        self._state["sequences"][scan]["quaternions"] = {
            "renormalised": poses.renormalised, "max_norm_error": poses.max_norm_error,
            "rule": f"|norm - 1| <= {NORM_REFUSE:g} renormalised (counted above {NORM_COUNT:g}), beyond refused"}
        cols: dict[str, Any] = {
            "image_id": image_ids, "dataset": ["navvis-indoor"] * n, "scene": [self.scene] * n,
            "sequence": [scan] * n, "location_id": [f"{scan}/{loc}" for loc in poses.locations],
            "camera_id": poses.cameras, "world_from_cam_q": q, "world_from_cam_t": t,
            "lat": lat, "lon": lon, "geo_height": h, "is_ceiling": ceiling,
            "upright_quarter_turns": [None if c else int(k) for c, k in zip(ceiling, turns, strict=True)],
        }
        if splits is not None:
            known = set(image_ids)
            for image_id, (_, fname, lineno) in splits.items():
                if image_id.startswith(scan + "/") and image_id not in known:
                    raise SourceLayoutError(fname, lineno, f"an image of scan {scan}",
                                            f"{image_id.split('/')[1]}.jpg, which {path.name} lacks")
            cols["source_split"] = [splits[i][0] if i in splits else None for i in image_ids]
        img_dir = src / "images" / scan
        sources: list[str | None] | None = None
        if img_dir.is_dir():
            sroot = SourceRoot(src)
            rel = np.array([f"images/{scan}/{i}.jpg" for i in poses.ids], dtype=object)
            exists = sroot.find(rel, lambda i: (path, f"pose[{i}] (id {poses.ids[i]!r})"))
            sources = sroot.sources(rel, exists)
            cols["image_path"] = [r if e else None for r, e in zip(rel.tolist(), exists, strict=True)]
            cols["width"], cols["height"] = image_sizes(sources)
            if not exists.all():
                self._state["notes"].append(f"{scan}: {n - int(exists.sum())} of {n} images missing in {img_dir}")
        return FrameChunk(cols, sources, headers_read=True)

    def _record_rig(self, scan: str, rig: Any, cams: np.ndarray, ceiling: np.ndarray, turns: np.ndarray,
                    root_from_scan: tuple[np.ndarray, np.ndarray]) -> None:
        info = rig.to_json()
        for cam, entry in info["cameras"].items():
            sel = cams == cam
            entry["is_ceiling"] = bool(ceiling[sel].any())
            vals, counts = np.unique(turns[sel], return_counts=True)
            entry["upright_quarter_turns"] = None if entry["is_ceiling"] else int(vals[np.argmax(counts)])
        self._state["rigs"][scan] = info
        self._state["sequences"][scan] = {
            "world_from_sequence": {"q_wxyz": root_from_scan[0].tolist(), "t": root_from_scan[1].tolist()},
            "rig": scan,
        }
        if info["max_deviation_m"] > RIGID_TOL_M or info["max_deviation_deg"] > RIGID_TOL_DEG:
            self._state["notes"].append(
                f"warning: scan {scan} is not rigid: cameras deviate from the mean rig by up to "
                f"{info['max_deviation_m'] * 1000:.3f} mm / {info['max_deviation_deg']:.4f} deg "
                f"(tolerance {RIGID_TOL_M * 1000:g} mm / {RIGID_TOL_DEG:g} deg)")

    def _renormalised_note(self) -> list[str]:
        """One warning for the whole conversion naming every scan whose quaternions were renormalised."""
        s = self._state
        parts = [f"{scan} ({k} pose{'s' if k > 1 else ''})" for scan, k in s["renormalised"].items()]
        parts += [f"{scan} (its geo-reference dataset pose)" for scan in s["georef_renormalised"]]
        if not parts:
            return []
        return [f"warning: quaternions with |norm - 1| between {NORM_COUNT:g} and {NORM_REFUSE:g} renormalised "
                f"(more than rounding of the printed digits; counted per scan under 'sequences'): "
                + ", ".join(parts)]

    def manifest(self) -> dict[str, Any]:
        s = self._state
        return base_manifest(
            "navvis-indoor", "navvis-indoor", "NavVis Indoor Dataset release (poses XML)", self.src, s["files"],
            licence=LICENCE, citation=CITATION, notes=s["notes"] + self._renormalised_note(),
            georef=s["georef"].to_json(),
            source_extra={"official_split": s["has_split"]},
            world_frame=("navvis-root", "root frame of geo-reference.xml (metric, z up); world_from_scan per scan "
                                        "is under 'sequences'"),
            sequences=s["sequences"], rigs=s["rigs"],
            ceiling={"rule": "camera ids" if self.ceiling_cameras else "elevation",
                     "elevation_deg": self.ceiling_elevation_deg, "camera_ids": list(self.ceiling_cameras)})
