"""Readers of the NavVis Indoor Dataset XML files (``poses/<scan>_poses.xml``, ``geo-reference.xml``).

Poses files are read in two tiers. The fast tier accepts a document only when it has exactly the
release's layout: an optional XML declaration, ``<poses>``, ``<pose>`` blocks of the fixed shape,
``</poses>``, and every ``<`` of the body inside one of those blocks (counted: 22 per block), no ``&``,
ASCII only, no characters XML forbids. Such a document is well-formed XML of that layout, so nothing is lost
by not building an element tree; its numbers are converted in one numpy call. Anything else (comments,
entities, attributes, a typo) goes to the standard library's parser, which checks the element sequence at
once and, when that fails, walks the poses to name the first offending element.

Quaternions (poses and the geo-reference's dataset poses) are renormalised when their norm is within
``NORM_REFUSE`` (1e-5) of 1 and refused beyond it; those further than ``NORM_COUNT`` (1e-6, more than the
~25 printed digits explain) are counted: the real release has five cam5 poses of one 2014 scan at
1 + 1.02e-6 ... 1.39e-6.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lsi_tools.core import numbers
from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geo import MAX_ANGLE_RAD, MAX_COORD_M, MAX_HEIGHT_M, out_of_range
from lsi_tools.ingest.kit import unit_quaternions
from lsi_tools.ingest.readers.text import decode_lines, read_text

POSE_TAGS = ["pose", "id", "translation", "x", "y", "z", "rotation", "w", "x", "y", "z"]
POSE_PATHS = ["", "id", "translation", "translation/x", "translation/y", "translation/z", "rotation",
              "rotation/w", "rotation/x", "rotation/y", "rotation/z"]
NUMERIC = [3, 4, 5, 7, 8, 9, 10]  # offsets of x y z w x y z inside one pose's 11 elements
ID_RE = re.compile(r"^(\d{5})-(cam\d+)$")
_ALL_IDS_RE = re.compile(r"(?:\d{5}-cam\d+\n)*\d{5}-cam\d+")


def _pose_pattern(capture: bool) -> bytes:
    """One <pose> block of the release's exact shape; ``capture`` keeps the id and the seven numbers."""
    text = rb"([^<&]*)" if capture else rb"[^<&]*"

    def el(tag: bytes) -> bytes:
        return rb"\s*<" + tag + b">" + text + b"</" + tag + b">"

    return (rb"\s*<pose>" + el(b"id") + rb"\s*<translation>" + el(b"x") + el(b"y") + el(b"z")
            + rb"\s*</translation>\s*<rotation>" + el(b"w") + el(b"x") + el(b"y") + el(b"z")
            + rb"\s*</rotation>\s*</pose>")


_POSE_RE = re.compile(_pose_pattern(capture=True))
# The fast tier takes a declaration only without an encoding or with UTF-8/ASCII; any other goes to expat.
_HEAD_RE = re.compile(rb"(?:\xef\xbb\xbf)?(?:<\?xml(?![^>]*encoding\s*=\s*[\"'](?!(?i:utf-8|us-ascii|ascii)[\"']))"
                      rb"[^<>&]*\?>)?\s*")
_ENCODING_RE = re.compile(rb"(?:\xef\xbb\xbf)?\s*<\?xml[^>]*?encoding\s*=\s*[\"']([^\"']*)[\"']")
_NOT_XML_CHAR_RE = re.compile(rb"[\x00-\x08\x0b\x0c\x0e-\x1f]")
_LT_PER_POSE = 22  # '<' characters in one <pose> block of the fixed shape
SCAN_RE = re.compile(r"^\d{4}-\d{2}-\d{2}_\d{2}\.\d{2}\.\d{2}$")
_XML_BLANKS = " \t\r\n"
NORM_REFUSE = 1e-5  # |norm - 1| beyond this is not rounding but a wrong rotation
NORM_COUNT = 1e-6   # |norm - 1| beyond this is renormalised and counted (reported)


@dataclass(frozen=True)
class ScanPoses:
    ids: list[str]          # '00000-cam0', ...
    locations: list[str]    # '00000', ...
    cameras: list[str]      # 'cam0', ...
    q: np.ndarray           # (N, 4) scan_from_cam, w x y z, normalised
    t: np.ndarray           # (N, 3) camera centre in the scan frame
    max_norm_error: float   # largest |norm(q) - 1| before normalising
    renormalised: int = 0   # how many had |norm(q) - 1| > NORM_COUNT (all <= NORM_REFUSE)


@dataclass(frozen=True)
class GeoReference:
    proj: str
    angle_rad: float
    z: float
    scans: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (q root_from_scan, t)
    renormalised: tuple[str, ...] = ()  # scans whose dataset quaternion was off by more than NORM_COUNT


def _parse(path: Path, data: bytes) -> ET.Element:
    try:
        return ET.fromstring(data)
    except ET.ParseError as e:
        line, col = e.position
        raise SourceLayoutError(path, line, "well-formed XML", f"{e.msg.split(':')[0]} at column {col + 1}") from None
    except (LookupError, ValueError, TypeError):  # expat knows no such encoding (encoding="foo")
        m = _ENCODING_RE.match(data)
        found = repr(m.group(1).decode("ascii", "replace")) if m else "one it cannot decode"
        raise SourceLayoutError(path, 1, "an XML encoding declaration that names a known encoding (UTF-8)",
                                f"encoding {found}") from None


def _float(path: Path, where: str, text: str | None) -> float:
    """The number an element holds (``core.numbers``: ASCII digits, no '_', finite; XML blanks around it)."""
    tok = (text or "").strip(_XML_BLANKS)
    try:
        return numbers.to_float(tok)
    except ValueError:
        finite = "finite " if numbers.non_finite_word(tok) or numbers.is_float(tok) else ""
        raise SourceLayoutError(path, where, f"a {finite}number", repr(tok[:60])) from None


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


def _fast_poses(data: bytes) -> tuple[list[str], np.ndarray, np.ndarray] | None:
    """(ids, (N, 7) values, (N, 8) raw texts) when the document has exactly the release's layout, else None."""
    start, end = data.find(b"<poses>"), data.rfind(b"</poses>")
    if start < 0 or end < start or _HEAD_RE.fullmatch(data, 0, start) is None or data[end + 8:].strip():
        return None
    body = data[start + 7:end]
    fields = _POSE_RE.findall(body)
    if (not fields or body.count(b"<") != _LT_PER_POSE * len(fields) or b"&" in body or numbers.maybe_extra(body)
            or _NOT_XML_CHAR_RE.search(body)):  # maybe_extra: non-ASCII or '_', which numpy's float reads
        return None
    try:
        arr = np.array(fields, dtype=object)
        values = arr[:, 1:].astype(np.float64)
        ids = [b.decode("ascii").strip() for b in arr[:, 0]]
    except (ValueError, UnicodeDecodeError):
        return None  # the slow path names the offending element
    return ids, values, arr


def read_poses(path: Path, data: bytes | None = None) -> ScanPoses:
    """One ``<scan>_poses.xml``: ids, scan_from_cam quaternions (normalised) and camera centres."""
    data = read_text(path, "a NavVis poses XML file", "xml_bytes", lines=False) if data is None else data
    fast = _fast_poses(data)
    if fast is not None:
        ids, values, raw = fast
        return _finish_poses(path, ids, values, lambda i, k: repr(raw[i, 1 + k].decode("ascii").strip()))
    root = _parse(path, data)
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
    nums = [texts[k::11] for k in NUMERIC]
    # float() reads the grammar, the inf/nan words (refused as non-finite below) and, only in text holding a '_'
    # or a non-ASCII character, more: only then is every token matched (the walk names the first offender).
    if numbers.maybe_extra("".join(t or "" for col in nums for t in col)) and not numbers.all_floats(
            [(t or "").encode() for col in nums for t in col]):
        _locate_pose_error(path, root)
    try:
        values = np.array([[float(v) for v in col] for col in nums], dtype=np.float64).T  # type: ignore[arg-type]
    except (TypeError, ValueError):
        _locate_pose_error(path, root)
        raise  # unreachable: the walk raises
    ids = [(texts[11 * i + 1] or "").strip() for i in range(n)]
    return _finish_poses(path, ids, values, lambda i, k: repr((texts[11 * i + NUMERIC[k]] or "").strip()))


def _finish_poses(path: Path, ids: list[str], values: np.ndarray, shown: Callable[[int, int], str]) -> ScanPoses:
    """Checks shared by both tiers: finite values, id format, unique ids, unit quaternions (within
    NORM_REFUSE; renormalised and counted)."""
    n = len(ids)
    finite = np.isfinite(values)
    if not finite.all():
        i, k = np.argwhere(~finite)[0]
        raise SourceLayoutError(path, f"pose[{i}] (id {ids[i]!r})/{POSE_PATHS[NUMERIC[k]]}",
                                "a finite number", shown(int(i), int(k)))
    # One regex over all ids at once; the per-id loop only runs to name an offender.
    if _ALL_IDS_RE.fullmatch("\n".join(ids)) is None:
        for i, s in enumerate(ids):
            if ID_RE.match(s) is None:
                raise SourceLayoutError(path, f"pose[{i}]/id", "an id like '00000-cam0'", repr(s))
    locs = [s[:5] for s in ids]
    cams = [s[6:] for s in ids]
    if len(set(ids)) != n:
        seen: set[str] = set()
        for i, s in enumerate(ids):
            if s in seen:
                raise SourceLayoutError(path, f"pose[{i}]/id", "a unique id", f"{s!r} again")
            seen.add(s)
    units = unit_quaternions(values[:, 3:7], lambda i: (path, f"pose[{i}] (id {ids[i]!r})/rotation"),
                             refuse_above=NORM_REFUSE)
    return ScanPoses(ids, locs, cams, units.q, values[:, :3].copy(), units.max_error, units.beyond(NORM_COUNT))


def _child(path: Path, elem: ET.Element, tag: str, where: str) -> ET.Element:
    found = elem.find(tag)
    if found is None:
        raise SourceLayoutError(path, where, f"a <{tag}> element", "none")
    return found


def _pose_of(path: Path, elem: ET.Element, where: str) -> tuple[np.ndarray, np.ndarray, float]:
    pose = _child(path, elem, "pose", where)
    tr = _child(path, pose, "translation", f"{where}/pose")
    ro = _child(path, pose, "rotation", f"{where}/pose")
    t = np.array([_float(path, f"{where}/pose/translation/{a}", _child(path, tr, a, f"{where}/pose/translation").text)
                  for a in "xyz"])
    q = np.array([_float(path, f"{where}/pose/rotation/{a}", _child(path, ro, a, f"{where}/pose/rotation").text)
                  for a in "wxyz"])
    if out_of_range(t, "offset") is not None:
        raise SourceLayoutError(path, f"{where}/pose/translation", f"an offset within +-{MAX_COORD_M:g} m",
                                " ".join(f"{v:g}" for v in t))
    units = unit_quaternions(q, lambda i: (path, f"{where}/pose/rotation"), refuse_above=NORM_REFUSE)
    return units.q[0], t, units.max_error


def read_georeference(path: Path, data: bytes | None = None) -> GeoReference:
    data = read_text(path, "the release's geo-reference.xml", "xml_bytes", lines=False) if data is None else data
    root = _parse(path, data)
    if root.tag != "bundle":
        raise SourceLayoutError(path, root.tag, "a <bundle> root element", f"<{root.tag}>")
    geo = _child(path, root, "georeference", "bundle")
    proj = (_child(path, geo, "proj", "bundle/georeference").text or "").strip()
    if not proj.startswith("+proj="):
        raise SourceLayoutError(path, "bundle/georeference/proj", "a PROJ string like '+proj=tmerc ...'", repr(proj))
    angle = _float(path, "bundle/georeference/angle", _child(path, geo, "angle", "bundle/georeference").text)
    z_el = geo.find("z")
    z = 0.0 if z_el is None else _float(path, "bundle/georeference/z", z_el.text)
    if not abs(angle) <= MAX_ANGLE_RAD:  # a finite but absurd value would pass every later check
        raise SourceLayoutError(path, "bundle/georeference/angle", f"an angle in radians within +-{MAX_ANGLE_RAD:.6g}",
                                repr(angle))
    if not abs(z) <= MAX_HEIGHT_M:
        raise SourceLayoutError(path, "bundle/georeference/z", f"a height offset within +-{MAX_HEIGHT_M:g} m",
                                repr(z))
    scans: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    renormalised: list[str] = []
    for i, ds in enumerate(root.findall("dataset")):
        where = f"bundle/dataset[{i}]"
        name = (_child(path, ds, "name", where).text or "").strip()
        if not SCAN_RE.match(name):
            raise SourceLayoutError(path, f"{where}/name", "a scan id like '2015-08-16_15.34.11'", repr(name))
        if name in scans:
            raise SourceLayoutError(path, f"{where}/name", "each scan once", f"{name!r} again")
        q, t, err = _pose_of(path, ds, f"{where} ({name})")
        scans[name] = (q, t)
        if err > NORM_COUNT:
            renormalised.append(name)
    return GeoReference(proj, angle, z, scans, tuple(renormalised))


def read_split_list(path: Path, scans: set[str]) -> dict[str, tuple[str, int]]:
    """Official list -> {image_id ('<scan>/<id>'): (path name, line number)}, for the scans being converted
    (lines of other scans are skipped: TUM-LSI is one scan of a larger release)."""
    out: dict[str, tuple[str, int]] = {}
    for lineno, raw in enumerate(decode_lines(path, read_text(path, "an official split list")), start=1):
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
