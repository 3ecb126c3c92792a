"""Kalibr ``camchain.yaml`` / ``camchain-imucam.yaml`` rigs.

``camN.T_cn_cnm1`` is camN_from_camN-1, ``camN.T_cam_imu`` is camN_from_imu, and ``timeshift_cam_imu`` means
t_imu = t_cam + shift, i.e. time_offset_ms = 1000 * shift. The rig frame is the IMU when every camera has
``T_cam_imu`` (a camchain-imucam file, paired with IMU/VIO trajectories), otherwise cam0. Models: pinhole +
none/radtan/equidistant/fov -> PINHOLE/OPENCV/OPENCV_FISHEYE/FOV; omni, ds and eucm have no COLMAP model and
keep null intrinsics (noted).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geometry import compose, invert, rotation_error_deg
from lsi_tools.ingest.readers.lined import get_field, get_numbers, line_of
from lsi_tools.ingest.readers.rig_model import Rig, RigCamera, rigid_matrix

CHAIN_TOL_M, CHAIN_TOL_DEG = 1e-3, 0.01
KALIBR_DISTORTION = {"none": ("PINHOLE", 0), "radtan": ("OPENCV", 4), "equidistant": ("OPENCV_FISHEYE", 4),
                     "fov": ("FOV", 1)}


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


def read_kalibr_rig(path: Path, doc: Any, rig_frame: str) -> Rig:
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
        q, t = rigid_matrix(path, cam, "T_cn_cnm1")
        qc, tc = compose(q, t, q_c0[-1], t_c0[-1])
        q_c0.append(qc[0])
        t_c0.append(tc[0])
    out = []
    for k, (name, cam) in enumerate(zip(names, cams, strict=True)):
        if frame == "imu":
            q_cam_from_imu, t_cam_from_imu = rigid_matrix(path, cam, "T_cam_imu")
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
