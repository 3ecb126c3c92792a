"""Writers of tiny rig-capture inputs (rig files, trajectories, image lists, geo-references) in tmp_path."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml
from kit import jpeg_bytes

S = 0.5 ** 0.5  # cos(45 deg) = sin(45 deg)


class _NoAliases(yaml.SafeDumper):
    """PyYAML writes an object used twice as an anchor + alias, which lsi's YAML reader refuses; write it out."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def camera(cid: str, q: tuple = (1.0, 0.0, 0.0, 0.0), t: tuple = (0.0, 0.0, 0.0), **extra: Any) -> dict[str, Any]:
    cam = {"id": cid, "model": "PINHOLE", "width": 640, "height": 480, "params": [500.0, 500.0, 320.0, 240.0],
           "rig_from_cam": {"q_wxyz": list(q), "t": list(t)}}
    cam.update(extra)
    return cam


def write_lsi_rig(path: Path, cameras: list[dict[str, Any]], rig_id: str = "trolley") -> Path:
    doc = {"lsi_rig": 1, "rig_id": rig_id, "cameras": cameras}
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".json":
        path.write_text(json.dumps(doc, indent=2))
    else:
        path.write_text(yaml.dump(doc, Dumper=_NoAliases, sort_keys=False))
    return path


def write_tum(path: Path, rows: list[tuple[float, tuple, tuple]], header: bool = True) -> Path:
    """rows: (t, centre xyz, q_world_from_rig wxyz); written as 't tx ty tz qx qy qz qw'."""
    lines = ["# timestamp tx ty tz qx qy qz qw"] if header else []
    for t, c, q in rows:
        lines.append(f"{t!r} {c[0]!r} {c[1]!r} {c[2]!r} {q[1]!r} {q[2]!r} {q[3]!r} {q[0]!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def write_image_list(path: Path, rows: list[tuple[float, str, str]], make_files: bool = False) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("# timestamp_s camera_id path\n" + "".join(f"{t!r} {c} {p}\n" for t, c, p in rows))
    if make_files:
        for _, _, p in rows:
            f = path.parent / p
            f.parent.mkdir(parents=True, exist_ok=True)
            f.write_bytes(jpeg_bytes(640, 480))  # a header of the fake cameras' size (io reads it)
    return path


def two_sample_capture(root: Path, cameras: list[dict[str, Any]], images: list[tuple[float, str, str]],
                       traj: list[tuple[float, tuple, tuple]] | None = None) -> dict[str, Path]:
    """Rig + trajectory (default: t=0 identity at the origin, t=1 Rz(90) at x=2) + image list."""
    if traj is None:
        traj = [(0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)), (1.0, (2.0, 0.0, 0.0), (S, 0.0, 0.0, S))]
    return {"rig": write_lsi_rig(root / "rig.yaml", cameras), "trajectory": write_tum(root / "trajectory.txt", traj),
            "images": write_image_list(root / "images.txt", images)}


def kalibr_camchain(path: Path, cams: dict[str, dict[str, Any]]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.dump(cams, Dumper=_NoAliases, default_flow_style=None, sort_keys=False))
    return path


def kalibr_cam(t_cn_cnm1: list[list[float]] | None = None, t_cam_imu: list[list[float]] | None = None,
               model: str = "pinhole", dist: str = "radtan", intr: list[float] | None = None,
               coeffs: list[float] | None = None, shift: float | None = None) -> dict[str, Any]:
    cam: dict[str, Any] = {"camera_model": model, "intrinsics": intr or [460.0, 458.0, 367.0, 248.0],
                           "distortion_model": dist, "distortion_coeffs": coeffs or [-0.28, 0.07, 0.0002, 0.00002],
                           "resolution": [752, 480], "rostopic": "/cam/image_raw"}
    if t_cn_cnm1 is not None:
        cam["T_cn_cnm1"] = t_cn_cnm1
    if t_cam_imu is not None:
        cam["T_cam_imu"] = t_cam_imu
    if shift is not None:
        cam["timeshift_cam_imu"] = shift
    return cam


def write_georef(path: Path, doc: dict[str, Any]) -> Path:
    path.write_text(yaml.dump(doc, Dumper=_NoAliases, sort_keys=False))
    return path
