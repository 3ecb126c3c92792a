"""Rig calibration readers: the project's rig file, Kalibr ``camchain.yaml`` and COLMAP ``rig_config.json``.

Every reader returns a ``Rig`` whose cameras carry ``rig_from_cam`` (rotation w, x, y, z and the camera
centre in the rig frame, metres), COLMAP model name and parameters where the source has them, and the
camera's time offset (``t_trajectory = t_image + time_offset_ms / 1000``).

- lsi rig file (YAML or JSON): ``{lsi_rig: 1, rig_id, cameras: [{id, model, width, height, params,
  rig_from_cam: {q_wxyz, t}, time_offset_ms?, is_ceiling?}]}``; see converters/rig.md.
- Kalibr: ``camN.T_cn_cnm1`` is camN_from_camN-1, ``camN.T_cam_imu`` is camN_from_imu, and
  ``timeshift_cam_imu`` means t_imu = t_cam + shift, i.e. time_offset_ms = 1000 * shift. The rig frame is
  the IMU when every camera has ``T_cam_imu`` (a camchain-imucam file, paired with IMU/VIO trajectories),
  otherwise cam0. Models: pinhole + none/radtan/equidistant/fov -> PINHOLE/OPENCV/OPENCV_FISHEYE/FOV;
  omni, ds and eucm have no COLMAP model and keep null intrinsics (noted).
- COLMAP (>= 3.12) ``rig_config.json``: one rig; ``cam_from_rig_rotation`` [w, x, y, z] and
  ``cam_from_rig_translation``, the ``ref_sensor`` is the rig frame; camera id = last folder of
  ``image_prefix``. Sizes are not in that file (null).

A rotation is accepted when it is within rounding of a rotation (quaternion |norm - 1| <= 1e-3, matrix
entries within 1e-3 of the nearest rotation, det > 0) and is then made exact; anything else is refused with
the file and line.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.errors import SourceLayoutError
from lsi_tools.geometry import compose, invert, matrix_to_quat, orthonormalize, quat_normalize, rotation_error_deg

RIG_FORMATS = ("lsi", "kalibr", "colmap")
QUAT_TOL = 1e-3
MATRIX_TOL = 1e-3
CHAIN_TOL_M, CHAIN_TOL_DEG = 1e-3, 0.01
COLMAP_PARAMS = {"SIMPLE_PINHOLE": 3, "PINHOLE": 4, "SIMPLE_RADIAL": 4, "RADIAL": 5, "OPENCV": 8,
                 "OPENCV_FISHEYE": 8, "FULL_OPENCV": 12, "FOV": 5, "SIMPLE_RADIAL_FISHEYE": 4,
                 "RADIAL_FISHEYE": 5, "THIN_PRISM_FISHEYE": 12, "RAD_TAN_THIN_PRISM_FISHEYE": 16,
                 "SIMPLE_DIVISION": 4, "DIVISION": 5, "SIMPLE_FISHEYE": 3, "FISHEYE": 4}
KALIBR_DISTORTION = {"none": ("PINHOLE", 0), "radtan": ("OPENCV", 4), "equidistant": ("OPENCV_FISHEYE", 4),
                     "fov": ("FOV", 1)}


@dataclass(frozen=True)
class RigCamera:
    id: str
    q_rig_from_cam: np.ndarray   # (4,) w, x, y, z
    t_rig_from_cam: np.ndarray   # (3,) camera centre in the rig frame, m
    model: str | None = None
    width: int | None = None
    height: int | None = None
    params: tuple[float, ...] | None = None
    time_offset_ms: float = 0.0
    is_ceiling: bool | None = None


@dataclass(frozen=True)
class Rig:
    rig_id: str
    cameras: tuple[RigCamera, ...]
    path: Path
    format: str
    rig_frame: str
    notes: list[str] = field(default_factory=list)

    def camera_ids(self) -> list[str]:
        return [c.id for c in self.cameras]

    def to_json(self) -> dict[str, Any]:
        return {"rig_id": self.rig_id, "source_format": self.format, "rig_frame": self.rig_frame,
                "cameras": {c.id: {"rig_from_cam_q": c.q_rig_from_cam.tolist(),
                                   "rig_from_cam_t": c.t_rig_from_cam.tolist(), "model": c.model,
                                   "width": c.width, "height": c.height,
                                   "params": list(c.params) if c.params is not None else None,
                                   "time_offset_ms": c.time_offset_ms, "is_ceiling": c.is_ceiling}
                            for c in self.cameras}}


# --------------------------------------------------------------------------- YAML/JSON with line numbers
class _Map(dict):  # type: ignore[type-arg]
    line: int = 0
    lines: dict[Any, int]


class _Seq(list):  # type: ignore[type-arg]
    line: int = 0
    lines: list[int]


def _loader() -> type:
    import yaml

    class LineLoader(yaml.SafeLoader):
        pass

    def mapping(loader: Any, node: Any) -> _Map:
        loader.flatten_mapping(node)
        out = _Map()
        out.line, out.lines = node.start_mark.line + 1, {}
        for k, v in node.value:
            key = loader.construct_object(k, deep=True)
            out[key] = loader.construct_object(v, deep=True)
            out.lines[key] = k.start_mark.line + 1
        return out

    def sequence(loader: Any, node: Any) -> _Seq:
        out = _Seq(loader.construct_object(v, deep=True) for v in node.value)
        out.line, out.lines = node.start_mark.line + 1, [v.start_mark.line + 1 for v in node.value]
        return out

    LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, sequence)
    return LineLoader


def load_lined(path: Path) -> Any:
    """YAML or JSON, with ``.line`` (and per key/item ``.lines``) on every mapping and list."""
    import yaml

    text = Path(path).read_text(encoding="utf-8", errors="replace")
    if path.suffix.lower() == ".json":
        try:
            json.loads(text)
        except json.JSONDecodeError as e:
            raise SourceLayoutError(path, e.lineno, "valid JSON", e.msg) from None
        text = text.replace("\t", " ")  # JSON allows tabs where YAML does not; lines stay the same
    try:
        return yaml.load(text, Loader=_loader())  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        raise SourceLayoutError(path, mark.line + 1 if mark else None, "valid YAML",
                                str(getattr(e, "problem", e))) from None


def line_of(obj: Any, key: Any = None) -> int | None:
    if key is not None and hasattr(obj, "lines"):
        try:
            return int(obj.lines[key])
        except (KeyError, IndexError, TypeError):
            pass
    return getattr(obj, "line", None)


def get_field(path: Path, obj: Any, key: str, kind: type | tuple[type, ...], what: str, default: Any = ...) -> Any:
    if not isinstance(obj, dict):
        raise SourceLayoutError(path, line_of(obj), f"a mapping with {key!r}", type(obj).__name__)
    if key not in obj:
        if default is not ...:
            return default
        raise SourceLayoutError(path, line_of(obj), f"{key!r} ({what})", "no such key")
    v = obj[key]
    bool_ok = kind is bool or (isinstance(kind, tuple) and bool in kind)
    if not isinstance(v, kind) or (isinstance(v, bool) and not bool_ok):
        raise SourceLayoutError(path, line_of(obj, key), f"{key!r}: {what}", repr(v)[:60])
    return v


def get_numbers(path: Path, obj: Any, key: str, n: int | None, what: str) -> np.ndarray:
    v = get_field(path, obj, key, list, what)
    if (n is not None and len(v) != n) or not all(isinstance(x, int | float) and not isinstance(x, bool)
                                                  for x in v):
        raise SourceLayoutError(path, line_of(obj, key), f"{key!r}: {what}", repr(v)[:60])
    return np.asarray(v, dtype=np.float64)


def _unit_quat(path: Path, line: int | None, q: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(q))
    if not abs(norm - 1.0) <= QUAT_TOL:
        raise SourceLayoutError(path, line, f"a rotation quaternion (|norm - 1| <= {QUAT_TOL:g})", f"norm {norm:.6g}")
    return quat_normalize(q)[0]


def _rigid(path: Path, obj: Any, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(q, t) of a 4x4 row-major rigid transform (Kalibr's T_*), refusing a non-rotation."""
    rows = get_field(path, obj, key, list, "a 4x4 matrix")
    m = np.asarray(rows, dtype=object)
    if m.shape != (4, 4) or not all(isinstance(x, int | float) for x in m.ravel()):
        raise SourceLayoutError(path, line_of(obj, key), f"{key!r}: a 4x4 matrix of numbers", repr(rows)[:60])
    m = m.astype(np.float64)
    rot, dev = orthonormalize(m[:3, :3])
    if not dev[0] <= MATRIX_TOL or not np.allclose(m[3], [0, 0, 0, 1]):
        raise SourceLayoutError(path, line_of(obj, key), f"{key!r}: a rotation (entries within {MATRIX_TOL:g} of "
                                "an orthonormal matrix with det +1) and a last row 0 0 0 1",
                                f"deviation {dev[0]:.3g}")
    return matrix_to_quat(rot)[0], m[:3, 3].copy()


# --------------------------------------------------------------------------- readers
def read_rig(path: Path, fmt: str = "auto", rig_frame: str = "auto") -> Rig:
    """Read a rig file in ``fmt`` (lsi, kalibr, colmap) or detect the format from its content."""
    path = Path(path)
    if not path.is_file():
        raise SourceLayoutError(path, None, "a rig calibration file", "no such file")
    doc = load_lined(path)
    if fmt == "auto":
        fmt = detect_rig_format(path, doc)
    if fmt == "lsi":
        return _read_lsi(path, doc)
    if fmt == "kalibr":
        return _read_kalibr(path, doc, rig_frame)
    if fmt == "colmap":
        return _read_colmap(path, doc)
    raise SourceLayoutError(path, None, f"a rig format among {', '.join(RIG_FORMATS)}", fmt)


def detect_rig_format(path: Path, doc: Any) -> str:
    if isinstance(doc, dict) and "lsi_rig" in doc:
        return "lsi"
    if isinstance(doc, dict) and any(re.fullmatch(r"cam\d+", str(k)) for k in doc):
        return "kalibr"
    if isinstance(doc, list) and doc and isinstance(doc[0], dict) and "cameras" in doc[0]:
        return "colmap"
    raise SourceLayoutError(path, line_of(doc), "an lsi rig file (lsi_rig: 1), a Kalibr camchain (cam0: ...) or a "
                            "COLMAP rig_config.json (a list of {cameras: [...]})", type(doc).__name__)


def _check_unique(path: Path, ids: list[str], lines: list[int | None]) -> None:
    seen: set[str] = set()
    for i, line in zip(ids, lines, strict=True):
        if i in seen:
            raise SourceLayoutError(path, line, "unique camera ids", f"{i!r} twice")
        seen.add(i)


def _intrinsics(path: Path, cam: Any) -> tuple[str | None, int | None, int | None, tuple[float, ...] | None]:
    model = get_field(path, cam, "model", (str, type(None)), "a COLMAP camera model name or null", None)
    if model is None:
        return None, None, None, None
    if model not in COLMAP_PARAMS:
        raise SourceLayoutError(path, line_of(cam, "model"), "a COLMAP camera model name", repr(model))
    width = get_field(path, cam, "width", int, "the image width in pixels")
    height = get_field(path, cam, "height", int, "the image height in pixels")
    params = get_numbers(path, cam, "params", COLMAP_PARAMS[model], f"{COLMAP_PARAMS[model]} numbers for {model}")
    return model, width, height, tuple(float(x) for x in params)


def _read_lsi(path: Path, doc: Any) -> Rig:
    version = get_field(path, doc, "lsi_rig", int, "the rig file version 1")
    if version != 1:
        raise SourceLayoutError(path, line_of(doc, "lsi_rig"), "lsi_rig: 1", str(version))
    rig_id = str(get_field(path, doc, "rig_id", (str, int), "the rig's name"))
    cams = get_field(path, doc, "cameras", list, "a list of cameras")
    if not cams:
        raise SourceLayoutError(path, line_of(doc, "cameras"), "at least one camera", "an empty list")
    out = []
    for cam in cams:
        cid = str(get_field(path, cam, "id", (str, int), "the camera id used in the image list"))
        pose = get_field(path, cam, "rig_from_cam", dict, "a mapping with q_wxyz (w, x, y, z) and t (x, y, z)")
        q = _unit_quat(path, line_of(pose, "q_wxyz"), get_numbers(path, pose, "q_wxyz", 4, "4 numbers (w, x, y, z)"))
        t = get_numbers(path, pose, "t", 3, "the camera centre (x, y, z) in the rig frame (m)")
        model, width, height, params = _intrinsics(path, cam)
        offset = float(get_field(path, cam, "time_offset_ms", (int, float), "milliseconds", 0.0))
        ceiling = get_field(path, cam, "is_ceiling", (bool, type(None)), "true or false", None)
        out.append(RigCamera(cid, q, t, model, width, height, params, offset, ceiling))
    _check_unique(path, [c.id for c in out], [line_of(c) for c in cams])
    return Rig(rig_id, tuple(out), path, "lsi", "as defined by the rig file")


def _kalibr_intrinsics(path: Path, name: str, cam: Any, notes: list[str]
                       ) -> tuple[str | None, int | None, int | None, tuple[float, ...] | None]:
    res = get_numbers(path, cam, "resolution", 2, "(width, height)")
    width, height = int(res[0]), int(res[1])
    model = get_field(path, cam, "camera_model", str, "pinhole, omni, ds or eucm")
    dist = get_field(path, cam, "distortion_model", str, "none, radtan, equidistant or fov", "none")
    intr = get_numbers(path, cam, "intrinsics", None, "a list of numbers")
    if model != "pinhole" or dist not in KALIBR_DISTORTION:
        notes.append(f"warning: {name}: Kalibr model {model}/{dist} has no COLMAP equivalent; intrinsics left null")
        return None, width, height, None
    colmap, n_dist = KALIBR_DISTORTION[dist]
    coeffs = get_numbers(path, cam, "distortion_coeffs", None, "distortion coefficients") if n_dist else np.zeros(0)
    if len(intr) != 4 or len(coeffs) != n_dist:
        raise SourceLayoutError(path, line_of(cam, "intrinsics"), f"4 intrinsics and {n_dist} {dist} coefficients",
                                f"{len(intr)} and {len(coeffs)}")
    return colmap, width, height, tuple(float(x) for x in np.concatenate([intr, coeffs]))


def _read_kalibr(path: Path, doc: Any, rig_frame: str) -> Rig:
    names = sorted((k for k in doc if re.fullmatch(r"cam\d+", str(k))), key=lambda k: int(k[3:]))
    if names != [f"cam{i}" for i in range(len(names))]:
        raise SourceLayoutError(path, line_of(doc), "cameras cam0, cam1, ... without holes", ", ".join(names))
    cams = [doc[n] for n in names]
    has_imu = all(isinstance(c, dict) and "T_cam_imu" in c for c in cams)
    frame = ("imu" if has_imu else "cam0") if rig_frame == "auto" else rig_frame
    if frame == "imu" and not has_imu:
        raise SourceLayoutError(path, line_of(doc), "T_cam_imu for every camera (rig frame imu)", "missing")
    notes: list[str] = []
    # camN_from_cam0 along the chain: camN_from_cam0 = camN_from_camN-1 * camN-1_from_cam0
    missing = [(n, c) for n, c in zip(names[1:], cams[1:], strict=True) if "T_cn_cnm1" not in c]
    if missing and frame == "cam0":
        raise SourceLayoutError(path, line_of(missing[0][1]), f"{missing[0][0]}.T_cn_cnm1 (camN_from_camN-1)",
                                "missing")
    q_c0, t_c0 = [np.array([1.0, 0, 0, 0])], [np.zeros(3)]
    for cam in cams[1:] if not missing else []:
        q, t = _rigid(path, cam, "T_cn_cnm1")
        qc, tc = compose(q, t, q_c0[-1], t_c0[-1])
        q_c0.append(qc[0])
        t_c0.append(tc[0])
    out = []
    for k, (name, cam) in enumerate(zip(names, cams, strict=True)):
        if frame == "imu":
            q_cam_from_imu, t_cam_from_imu = _rigid(path, cam, "T_cam_imu")
            q_rc, t_rc = invert(q_cam_from_imu, t_cam_from_imu)
        else:
            q_rc, t_rc = invert(q_c0[k], t_c0[k])
        model, width, height, params = _kalibr_intrinsics(path, name, cam, notes)
        shift = float(get_field(path, cam, "timeshift_cam_imu", (int, float), "seconds", 0.0))
        out.append(RigCamera(name, q_rc[0], t_rc[0], model, width, height, params, 1000.0 * shift))
    if frame == "imu" and len(q_c0) == len(names):
        _check_chain(out, q_c0, t_c0, notes)
    return Rig(path.stem, tuple(out), path, "kalibr", frame, notes)


def _check_chain(cams: list[RigCamera], q_c0: list[np.ndarray], t_c0: list[np.ndarray], notes: list[str]) -> None:
    """With both T_cam_imu and the chain given, say when they disagree (the IMU calibration is used)."""
    q_imu_c0, t_imu_c0 = cams[0].q_rig_from_cam, cams[0].t_rig_from_cam
    for k in range(1, len(cams)):
        q_c0_ck, t_c0_ck = invert(q_c0[k], t_c0[k])
        q, t = compose(q_imu_c0, t_imu_c0, q_c0_ck, t_c0_ck)
        dm = float(np.linalg.norm(t[0] - cams[k].t_rig_from_cam))
        dd = float(rotation_error_deg(q, cams[k].q_rig_from_cam)[0])
        if dm > CHAIN_TOL_M or dd > CHAIN_TOL_DEG:
            notes.append(f"warning: {cams[k].id}: T_cn_cnm1 chain and T_cam_imu disagree by {dm * 1000:.3f} mm / "
                         f"{dd:.4f} deg; T_cam_imu used")


def _read_colmap(path: Path, doc: Any) -> Rig:
    if len(doc) != 1:
        raise SourceLayoutError(path, line_of(doc), "exactly one rig in rig_config.json", f"{len(doc)} rigs")
    cams = get_field(path, doc[0], "cameras", list, "a list of cameras")
    out, lines = [], []
    for cam in cams:
        prefix = get_field(path, cam, "image_prefix", str, "the image path prefix of this camera")
        cid = prefix.strip("/").split("/")[-1]
        if cam.get("ref_sensor") is True:
            q_rc, t_rc = np.array([1.0, 0, 0, 0]), np.zeros(3)
        else:
            line = line_of(cam, "cam_from_rig_rotation")
            q = _unit_quat(path, line, get_numbers(path, cam, "cam_from_rig_rotation", 4, "4 numbers (w, x, y, z)"))
            t = get_numbers(path, cam, "cam_from_rig_translation", 3, "3 numbers (x, y, z)")
            q_cam_from_rig, t_cam_from_rig = q, t
            qi, ti = invert(q_cam_from_rig, t_cam_from_rig)
            q_rc, t_rc = qi[0], ti[0]
        model, params = cam.get("camera_model_name"), cam.get("camera_params")
        if model is not None and model not in COLMAP_PARAMS:
            raise SourceLayoutError(path, line_of(cam, "camera_model_name"), "a COLMAP camera model", repr(model))
        if model is not None:
            params = tuple(float(x) for x in get_numbers(path, cam, "camera_params", COLMAP_PARAMS[model], model))
        out.append(RigCamera(cid, q_rc, t_rc, model, None, None, params if model else None))
        lines.append(line_of(cam))
    if sum(1 for c in cams if isinstance(c, dict) and c.get("ref_sensor") is True) != 1:
        raise SourceLayoutError(path, line_of(doc[0]), "exactly one camera with ref_sensor: true", "none or several")
    _check_unique(path, [c.id for c in out], lines)
    ref = next(c.id for c, raw in zip(out, cams, strict=True) if raw.get("ref_sensor") is True)
    return Rig(path.stem, tuple(out), path, "colmap", ref)
