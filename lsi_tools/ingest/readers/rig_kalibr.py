"""Kalibr ``camchain.yaml`` / ``camchain-imucam.yaml`` rigs, in every form in use.

Transforms (4x4 row-major): ``camN.T_cn_cnm1`` is camN_from_camN-1; a top-level ``T_camN_camM`` (4Seasons'
camchain writes ``T_cam1_cam0`` there instead of ``cam1.T_cn_cnm1``) is camN_from_camM; ``camN.T_cam_imu`` is
camN_from_imu. ``timeshift_cam_imu`` means t_imu = t_cam + shift, i.e. time_offset_ms = 1000 * shift (applied
or not by the caller's time base: ``lsi convert rig --time-base``).

Rig frame (``rig_frame``): ``imu`` (every camera needs ``T_cam_imu``), ``camN`` for any camera N, or ``auto``:
the IMU when every camera has ``T_cam_imu`` (a camchain-imucam file, paired with IMU/VIO trajectories),
otherwise cam0. A camera frame uses the camera chain when it reaches every camera, else ``T_cam_imu``. When
both the chain and ``T_cam_imu`` are given they are compared, and a disagreement above 1 mm / 0.01 deg is a
warning note (4Seasons: about 4 mm / 0.03 deg); so is a redundant chain transform that disagrees.

Models: pinhole + none/radtan/equidistant/fov -> PINHOLE/OPENCV/OPENCV_FISHEYE/FOV; omni, ds and eucm have no
COLMAP model and keep null intrinsics (noted). A NaN or infinity anywhere is refused at its line.
"""

from __future__ import annotations

import heapq
import re
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geometry import compose, invert, rotation_error_deg
from lsi_tools.ingest.readers.lined import get_field, get_numbers, line_of
from lsi_tools.ingest.readers.rig_model import (
    MAX_SIDE,
    Rig,
    RigCamera,
    check_camera_count,
    rigid_matrices,
    rigid_matrix,
)

CHAIN_TOL_M, CHAIN_TOL_DEG = 1e-3, 0.01
KALIBR_DISTORTION = {"none": ("PINHOLE", 0), "radtan": ("OPENCV", 4), "equidistant": ("OPENCV_FISHEYE", 4),
                     "fov": ("FOV", 1)}
RIG_FRAME_RE = re.compile(r"auto|imu|cam[0-9]{1,6}")
_CAM_RE = re.compile(r"cam[0-9]{1,6}")  # ASCII digits, a bounded count: int() of them is cheap and cannot fail
_PAIR_RE = re.compile(r"T_cam([0-9]{1,6})_cam([0-9]{1,6})")

Pose = tuple[np.ndarray, np.ndarray]   # (q (4,), t (3,)) of one a_from_b transform


def _kalibr_intrinsics(path: Path, name: str, cam: Any, notes: list[str]
                       ) -> tuple[str | None, int | None, int | None, tuple[float, ...] | None]:
    res = get_numbers(path, cam, "resolution", 2, "(width, height)")
    if not ((res > 0) & (res <= MAX_SIDE) & (res == np.round(res))).all():
        raise SourceLayoutError(path, line_of(cam, "resolution"), f"'resolution': two whole pixel counts in "
                                f"1..{MAX_SIDE}", repr(res.tolist())[:60])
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


def _chain_edges(path: Path, doc: Any, names: list[str]) -> list[tuple[int, int, Pose, str]]:
    """Every camera-to-camera transform the file gives: (a, b, a_from_b, where it came from)."""
    ks = [k for k in range(1, len(names)) if "T_cn_cnm1" in doc[names[k]]]
    q, t = rigid_matrices(path, [doc[names[k]] for k in ks], "T_cn_cnm1")   # one batch for the whole chain
    edges = [(k, k - 1, (q[i], t[i]), f"{names[k]}.T_cn_cnm1") for i, k in enumerate(ks)]
    pairs = [(k, m) for k in doc if isinstance(k, str) and (m := _PAIR_RE.fullmatch(k)) is not None]
    if len(pairs) > len(names):  # a chain needs len(names) - 1; more is no calibration but work per entry
        raise SourceLayoutError(path, line_of(doc, pairs[len(names)][0]), f"at most {len(names)} top-level "
                                "T_camN_camM transforms (one per camera)", f"{len(pairs)}")
    for key, m in pairs:
        a, b = int(m.group(1)), int(m.group(2))
        if a == b or a >= len(names) or b >= len(names):
            raise SourceLayoutError(path, line_of(doc, key), f"T_camN_camM between two cameras of the file "
                                    f"({', '.join(names)})", str(key))
        edges.append((a, b, rigid_matrix(path, doc, str(key)), str(key)))
    return edges


def _rel_all(a_from_c: Pose, b_from_c: Pose) -> Pose:
    """a_from_b = a_from_c * inv(b_from_c), for batches (N, 4) / (N, 3) or one pose broadcast over them."""
    q_cb, t_cb = invert(b_from_c[0], b_from_c[1])
    return compose(a_from_c[0], a_from_c[1], q_cb, t_cb)


def _rel(a_from_c: Pose, b_from_c: Pose) -> Pose:
    q, t = _rel_all(a_from_c, b_from_c)
    return q[0], t[0]


def _disagreement_all(a: Pose, b: Pose) -> tuple[np.ndarray, np.ndarray]:
    """(metres, degrees) between a_from_b transforms: the distance between the origins of frame a they put in
    frame b (camera centres), and the angle between their rotations; batches like ``_rel_all``."""
    ca, cb = invert(a[0], a[1])[1], invert(b[0], b[1])[1]
    return np.linalg.norm(ca - cb, axis=-1), rotation_error_deg(a[0], b[0])


def _disagreement(a: Pose, b: Pose) -> tuple[float, float]:
    dm, dd = _disagreement_all(a, b)
    return float(dm[0]), float(dd[0])


def _from_cam0(edges: list[tuple[int, int, Pose, str]], names: list[str], notes: list[str]) -> dict[int, Pose]:
    """camk_from_cam0 for every camera the chain reaches from cam0; a transform that closes a loop is
    checked against the others (a warning when it disagrees). Edges are taken in file order among those that
    touch a known camera (a heap of their indices), so each edge is looked at once: O(e log e), not O(e^2)."""
    known: dict[int, Pose] = {0: (np.array([1.0, 0, 0, 0]), np.zeros(3))}
    touching: dict[int, list[int]] = {}
    for i, (a, b, _, _) in enumerate(edges):
        touching.setdefault(a, []).append(i)
        touching.setdefault(b, []).append(i)
    heap = list(touching.get(0, []))
    heapq.heapify(heap)
    done: set[int] = set()
    while heap:
        i = heapq.heappop(heap)
        if i in done:
            continue
        done.add(i)
        a, b, a_from_b, where = edges[i]
        if a in known and b in known:
            dm, dd = _disagreement(a_from_b, _rel(known[a], known[b]))
            if dm > CHAIN_TOL_M or dd > CHAIN_TOL_DEG:
                notes.append(f"warning: {where} disagrees with the rest of the camera chain by "
                             f"{dm * 1000:.3f} mm / {dd:.4f} deg; the first transform reaching {names[a]} used")
            continue
        if b in known:
            q, t = compose(a_from_b[0], a_from_b[1], known[b][0], known[b][1])
            new = a
        else:
            q_ba, t_ba = invert(a_from_b[0], a_from_b[1])
            q, t = compose(q_ba, t_ba, known[a][0], known[a][1])
            new = b
        known[new] = (q[0], t[0])
        for j in touching[new]:
            if j not in done:
                heapq.heappush(heap, j)
    return known


def read_kalibr_rig(path: Path, doc: Any, rig_frame: str) -> Rig:
    if not isinstance(doc, dict):
        raise SourceLayoutError(path, line_of(doc), "a Kalibr camchain: a mapping of cam0, cam1, ...",
                                type(doc).__name__)
    names = [k for k in doc if isinstance(k, str) and _CAM_RE.fullmatch(k)]
    check_camera_count(path, line_of(doc), len(names))
    names.sort(key=lambda k: int(k[3:]))
    if names != [f"cam{i}" for i in range(len(names))]:
        raise SourceLayoutError(path, line_of(doc), "cameras cam0, cam1, ... without holes", ", ".join(names))
    cams = [doc[n] for n in names]
    for name, cam in zip(names, cams, strict=True):
        if not isinstance(cam, dict):
            raise SourceLayoutError(path, line_of(doc, name), f"{name}: a mapping", type(cam).__name__)
    has_imu = all("T_cam_imu" in c for c in cams)
    frame = ("imu" if has_imu else "cam0") if rig_frame == "auto" else rig_frame
    if frame != "imu" and frame not in names:
        raise SourceLayoutError(path, line_of(doc), f"camera {frame} (--rig-frame {frame})",
                                f"cameras {', '.join(names)}")
    if frame == "imu" and not has_imu:
        miss = next(n for n, c in zip(names, cams, strict=True) if "T_cam_imu" not in c)
        raise SourceLayoutError(path, line_of(doc, miss), f"{miss}.T_cam_imu (rig frame imu)", "missing")
    notes: list[str] = []
    chain = _from_cam0(_chain_edges(path, doc, names), names, notes)
    imu = rigid_matrices(path, cams, "T_cam_imu") if has_imu else None   # camk_from_imu, (N, 4) and (N, 3)
    complete = len(chain) == len(names)
    if frame != "imu" and not complete and imu is None:
        k = min(set(range(len(names))) - set(chain))
        raise SourceLayoutError(path, line_of(doc, names[k]), f"{names[k]}.T_cn_cnm1 (camN_from_camN-1), a top-level "
                                f"T_{names[k]}_camM or T_cam_imu for every camera", "none of them")
    if frame == "imu":
        rig_from = invert(*imu)  # type: ignore[misc]
        used = "T_cam_imu"
    elif complete:
        f = int(frame[3:])
        from_cam0 = (np.stack([chain[k][0] for k in range(len(names))]),
                     np.stack([chain[k][1] for k in range(len(names))]))
        rig_from = _rel_all((from_cam0[0][f], from_cam0[1][f]), from_cam0)
        used = "the camera chain"
    else:  # imu is set here: the chain is incomplete and the check above refused a file without T_cam_imu
        f = int(frame[3:])
        rig_from = _rel_all((imu[0][f], imu[1][f]), imu)  # type: ignore[index, arg-type]
        used = "T_cam_imu"
    if imu is not None and complete:
        _check_chain(names, chain, imu, used, notes)
    out = []
    for k, (name, cam) in enumerate(zip(names, cams, strict=True)):
        model, width, height, params = _kalibr_intrinsics(path, name, cam, notes)
        shift = float(get_field(path, cam, "timeshift_cam_imu", (int, float), "seconds", 0.0))
        out.append(RigCamera(name, rig_from[0][k], rig_from[1][k], model, width, height, params, 1000.0 * shift))
    return Rig(path.stem, tuple(out), path, "kalibr", frame, notes)


def _check_chain(names: list[str], chain: dict[int, Pose], imu: Pose, used: str, notes: list[str]) -> None:
    """With both the camera chain and T_cam_imu given, say where they disagree (``used`` is the one taken)."""
    if len(names) < 2:
        return
    via_imu = _rel_all((imu[0][1:], imu[1][1:]), (imu[0][0], imu[1][0]))  # camk_from_imu * inv(cam0_from_imu)
    by_chain = (np.stack([chain[k][0] for k in range(1, len(names))]),
                np.stack([chain[k][1] for k in range(1, len(names))]))
    dms, dds = _disagreement_all(by_chain, via_imu)
    for k, dm, dd in zip(range(1, len(names)), dms.tolist(), dds.tolist(), strict=True):
        if dm > CHAIN_TOL_M or dd > CHAIN_TOL_DEG:
            notes.append(f"warning: {names[k]}: the camera chain and T_cam_imu disagree by {dm * 1000:.3f} mm / "
                         f"{dd:.4f} deg; {used} used")
