"""Readers of the NavVis Indoor Dataset XML files (``poses/<scan>_poses.xml``, ``geo-reference.xml``).

The fast path parses with the standard library's C parser and checks the whole element sequence at
once; only when that check fails does a slow walk run, to name the first offending element.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lsi_tools.errors import SourceLayoutError

POSE_TAGS = ["pose", "id", "translation", "x", "y", "z", "rotation", "w", "x", "y", "z"]
POSE_PATHS = ["", "id", "translation", "translation/x", "translation/y", "translation/z", "rotation",
              "rotation/w", "rotation/x", "rotation/y", "rotation/z"]
NUMERIC = [3, 4, 5, 7, 8, 9, 10]  # offsets of x y z w x y z inside one pose's 11 elements
ID_RE = re.compile(r"^(\d{5})-(cam\d+)$")
SCAN_RE = re.compile(r"^\d{4}-\d{2}-\d{2}_\d{2}\.\d{2}\.\d{2}$")


@dataclass(frozen=True)
class ScanPoses:
    ids: list[str]          # '00000-cam0', ...
    locations: list[str]    # '00000', ...
    cameras: list[str]      # 'cam0', ...
    q: np.ndarray           # (N, 4) scan_from_cam, w x y z, normalised
    t: np.ndarray           # (N, 3) camera centre in the scan frame
    max_norm_error: float   # largest |norm(q) - 1| before normalising


@dataclass(frozen=True)
class GeoReference:
    proj: str
    angle_rad: float
    z: float
    scans: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (q root_from_scan, t)


def _parse(path: Path, data: bytes) -> ET.Element:
    try:
        return ET.fromstring(data)
    except ET.ParseError as e:
        line, col = e.position
        raise SourceLayoutError(path, line, "well-formed XML", f"{e.msg.split(':')[0]} at column {col + 1}") from None


def _float(path: Path, where: str, text: str | None) -> float:
    try:
        v = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise SourceLayoutError(path, where, "a number", repr(text)) from None
    if not np.isfinite(v):
        raise SourceLayoutError(path, where, "a finite number", repr(text.strip() if text else text))
    return v


def _locate_pose_error(path: Path, root: ET.Element) -> None:
    """Walk the poses one by one and raise for the first element that breaks the layout."""
    for i, pose in enumerate(root):
        where = f"pose[{i}]"
        if pose.tag != "pose":
            raise SourceLayoutError(path, where, "a <pose> element", f"<{pose.tag}>")
        flat = list(pose.iter())
        tags = [e.tag for e in flat]
        if tags != POSE_TAGS:
            raise SourceLayoutError(path, where, "<id>, <translation><x/><y/><z/>, <rotation><w/><x/><y/><z/>",
                                    "<" + "><".join(tags[1:]) + ">")
        for k in NUMERIC:
            _float(path, f"{where}/{POSE_PATHS[k]}", flat[k].text)
    raise SourceLayoutError(path, None, "<pose> elements", "an unexpected layout")


def read_poses(path: Path, data: bytes | None = None) -> ScanPoses:
    """One ``<scan>_poses.xml``: ids, scan_from_cam quaternions (normalised) and camera centres."""
    root = _parse(path, path.read_bytes() if data is None else data)
    if root.tag != "poses":
        raise SourceLayoutError(path, root.tag, "a <poses> root element", f"<{root.tag}>")
    elems = list(root.iter())[1:]
    tags = [e.tag for e in elems]
    n = len(root)
    if n == 0:
        raise SourceLayoutError(path, "poses", "at least one <pose>", "none")
    if len(tags) != 11 * n or tags != POSE_TAGS * n:
        _locate_pose_error(path, root)
    texts = [e.text for e in elems]
    try:
        values = np.array([list(map(float, texts[k::11])) for k in NUMERIC], dtype=np.float64).T
    except (TypeError, ValueError):
        _locate_pose_error(path, root)
        raise  # unreachable: the walk raises
    finite = np.isfinite(values)
    if not finite.all():
        i, k = np.argwhere(~finite)[0]
        raise SourceLayoutError(path, f"pose[{i}] (id {texts[11 * i + 1]!r})/{POSE_PATHS[NUMERIC[k]]}",
                                "a finite number", repr(texts[11 * i + NUMERIC[k]].strip()))
    ids = [(texts[11 * i + 1] or "").strip() for i in range(n)]
    locs, cams = [], []
    for i, s in enumerate(ids):
        m = ID_RE.match(s)
        if m is None:
            raise SourceLayoutError(path, f"pose[{i}]/id", "an id like '00000-cam0'", repr(s))
        locs.append(m.group(1))
        cams.append(m.group(2))
    if len(set(ids)) != n:
        seen: set[str] = set()
        for i, s in enumerate(ids):
            if s in seen:
                raise SourceLayoutError(path, f"pose[{i}]/id", "a unique id", f"{s!r} again")
            seen.add(s)
    q = values[:, 3:7]
    norm = np.linalg.norm(q, axis=1)
    bad = np.abs(norm - 1.0) > 1e-6
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise SourceLayoutError(path, f"pose[{i}] (id {ids[i]!r})/rotation", "a unit quaternion",
                                f"norm {norm[i]:.9g}")
    return ScanPoses(ids, locs, cams, q / norm[:, None], values[:, :3].copy(),
                     float(np.abs(norm - 1.0).max()))


def _child(path: Path, elem: ET.Element, tag: str, where: str) -> ET.Element:
    found = elem.find(tag)
    if found is None:
        raise SourceLayoutError(path, where, f"a <{tag}> element", "none")
    return found


def _pose_of(path: Path, elem: ET.Element, where: str) -> tuple[np.ndarray, np.ndarray]:
    pose = _child(path, elem, "pose", where)
    tr = _child(path, pose, "translation", f"{where}/pose")
    ro = _child(path, pose, "rotation", f"{where}/pose")
    t = np.array([_float(path, f"{where}/pose/translation/{a}", _child(path, tr, a, f"{where}/pose/translation").text)
                  for a in "xyz"])
    q = np.array([_float(path, f"{where}/pose/rotation/{a}", _child(path, ro, a, f"{where}/pose/rotation").text)
                  for a in "wxyz"])
    norm = np.linalg.norm(q)
    if abs(norm - 1.0) > 1e-6:
        raise SourceLayoutError(path, f"{where}/pose/rotation", "a unit quaternion", f"norm {norm:.9g}")
    return q / norm, t


def read_georeference(path: Path) -> GeoReference:
    root = _parse(path, path.read_bytes())
    if root.tag != "bundle":
        raise SourceLayoutError(path, root.tag, "a <bundle> root element", f"<{root.tag}>")
    geo = _child(path, root, "georeference", "bundle")
    proj = (_child(path, geo, "proj", "bundle/georeference").text or "").strip()
    if not proj.startswith("+proj="):
        raise SourceLayoutError(path, "bundle/georeference/proj", "a PROJ string like '+proj=tmerc ...'", repr(proj))
    angle = _float(path, "bundle/georeference/angle", _child(path, geo, "angle", "bundle/georeference").text)
    z_el = geo.find("z")
    z = 0.0 if z_el is None else _float(path, "bundle/georeference/z", z_el.text)
    scans: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for i, ds in enumerate(root.findall("dataset")):
        where = f"bundle/dataset[{i}]"
        name = (_child(path, ds, "name", where).text or "").strip()
        if not SCAN_RE.match(name):
            raise SourceLayoutError(path, f"{where}/name", "a scan id like '2015-08-16_15.34.11'", repr(name))
        if name in scans:
            raise SourceLayoutError(path, f"{where}/name", "each scan once", f"{name!r} again")
        scans[name] = _pose_of(path, ds, f"{where} ({name})")
    return GeoReference(proj, angle, z, scans)


def read_split_list(path: Path, scans: set[str]) -> dict[str, tuple[str, int]]:
    """Official list -> {image_id ('<scan>/<id>'): (path name, line number)}, for the scans being converted
    (lines of other scans are skipped: TUM-LSI is one scan of a larger release)."""
    out: dict[str, tuple[str, int]] = {}
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        parts = line.split("/")
        if len(parts) != 2 or not SCAN_RE.match(parts[0]) or not parts[1].endswith(".jpg") \
                or not ID_RE.match(parts[1][:-4]):
            raise SourceLayoutError(path, lineno, "a line like '2015-08-16_15.34.11/00000-cam0.jpg'", repr(line))
        if parts[0] in scans:
            image_id = f"{parts[0]}/{parts[1][:-4]}"
            if image_id in out:
                raise SourceLayoutError(path, lineno, "each image once", f"{image_id} again (line {out[image_id][1]})")
            out[image_id] = (str(path), lineno)
    return out
