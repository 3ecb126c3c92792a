"""Writers of the synthetic capture's files: the NavVis Indoor release layout and the rig capture.

Numbers are written as Python's repr (the shortest text that reads back as the same float64), so a
converter reading these files gets back the very poses of the ground truth.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from lsi_tools.synth.rig import Rig


def _g(v: float) -> str:
    """Shortest text that reads back as the same float64 (Python's repr)."""
    return repr(float(v))


def write_navvis_poses(path: Path, ids: list[str], q_scan_from_cam: np.ndarray, centres: np.ndarray) -> None:
    """poses/<scan>_poses.xml: per image its id, camera centre and scan_from_cam quaternion (w, x, y, z)."""
    vals = np.concatenate([centres, q_scan_from_cam], axis=1)
    txt = [[_g(v) for v in row] for row in vals]
    body = "".join(
        f"\t<pose>\n\t\t<id>{i}</id>\n\t\t<translation>\n\t\t\t<x>{r[0]}</x>\n\t\t\t<y>{r[1]}</y>\n"
        f"\t\t\t<z>{r[2]}</z>\n\t\t</translation>\n\t\t<rotation>\n\t\t\t<w>{r[3]}</w>\n\t\t\t<x>{r[4]}</x>\n"
        f"\t\t\t<y>{r[5]}</y>\n\t\t\t<z>{r[6]}</z>\n\t\t</rotation>\n\t</pose>\n"
        for i, r in zip(ids, txt, strict=True))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<poses>\n' + body + "</poses>\n")


def write_navvis_georeference(path: Path, proj: str, angle_rad: float, z: float, scan: str) -> None:
    """geo-reference.xml with an identity root_from_scan: the scan frame IS the root (world) frame."""
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<bundle>\n\t<georeference>\n'
        f"\t\t<proj>{proj}</proj>\n\t\t<angle>{_g(angle_rad)}</angle>\n\t\t<z>{_g(z)}</z>\n"
        "\t\t<comment>synthetic capture: made-up origin; angle in radians</comment>\n\t</georeference>\n"
        f"\t<dataset>\n\t\t<name>{scan}</name>\n\t\t<pose>\n"
        "\t\t\t<translation><x>0</x><y>0</y><z>0</z></translation>\n"
        "\t\t\t<rotation><w>1</w><x>0</x><y>0</y><z>0</z></rotation>\n"
        "\t\t</pose>\n\t</dataset>\n</bundle>\n")


def write_split_lists(root: Path, image_ids: list[str], split: list[str | None]) -> None:
    """tum-lsi_train.txt / tum-lsi_test.txt: '<scan>/<loc>-cam<k>.jpg' per line."""
    for name in ("train", "test"):
        lines = [f"{i}.jpg\n" for i, s in zip(image_ids, split, strict=True) if s == name]
        (root / f"tum-lsi_{name}.txt").write_text("".join(lines))


class _NoAliases(yaml.SafeDumper):
    """Every value written out: lsi's YAML reader refuses the anchors PyYAML writes for an object used twice."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def write_rig_yaml(path: Path, rig: Rig, rig_id: str) -> None:
    cams = []
    for k, cam in enumerate(rig.cameras):
        cams.append({
            "id": cam, "model": "PINHOLE", "width": rig.width, "height": rig.height,
            "params": [float(v) for v in rig.params],
            "rig_from_cam": {"q_wxyz": [float(v) for v in rig.q_rig_from_cam[k]],
                             "t": [float(v) for v in rig.t_rig_from_cam[k]]},
            "time_offset_ms": float(rig.time_offset_ms[k]), "is_ceiling": bool(rig.is_ceiling[k]),
        })
    head = ("# Synthetic trolley rig. rig_from_cam maps camera (OpenCV) points into the rig frame "
            "(x forward, y left, z up);\n# t is the camera centre in the rig frame (m). The trajectory is "
            "looked up at t_image + time_offset_ms / 1000.\n")
    doc = {"lsi_rig": 1, "rig_id": rig_id, "cameras": cams}
    path.write_text(head + yaml.dump(doc, Dumper=_NoAliases, sort_keys=False, width=1000))


def write_trajectory(path: Path, times: np.ndarray, q_world_from_rig: np.ndarray, t: np.ndarray) -> None:
    """TUM format: 'timestamp tx ty tz qx qy qz qw' (w LAST), world_from_rig, seconds."""
    data = np.column_stack([times, t, q_world_from_rig[:, 1:], q_world_from_rig[:, :1]])
    body = "\n".join(" ".join(map(repr, row)) for row in data.tolist())
    path.write_text("# world_from_rig of the synthetic trolley, TUM format: timestamp tx ty tz qx qy qz qw\n"
                    + body + "\n")


def write_image_list(path: Path, times: np.ndarray, cams: list[str], rel_paths: list[str]) -> None:
    """images.txt: 'timestamp_s camera_id path' (path relative to this file's folder)."""
    body = "".join(f"{_g(t)} {c} {p}\n" for t, c, p in zip(times, cams, rel_paths, strict=True))
    path.write_text("# timestamp_s camera_id path (image clock; relative to this folder)\n" + body)


def write_georef_yaml(path: Path, proj: str, q_crs_from_world: np.ndarray, t: np.ndarray) -> None:
    doc = {"crs": proj, "crs_from_world": {"scale": 1.0, "q_wxyz": [float(v) for v in q_crs_from_world],
                                           "t": [float(v) for v in t]}}
    path.write_text("# [E, N, H] = crs_from_world(p_world); the same chain as geo-reference.xml\n"
                    + yaml.dump(doc, Dumper=_NoAliases, sort_keys=False, width=1000))


def write_ground_truth(path: Path, cols: dict[str, Any], meta: dict[str, str]) -> None:
    """ground_truth.parquet: one row per image, float64 everywhere (see capture.GROUND_TRUTH_DOC)."""
    arrays = {}
    for k, v in cols.items():
        a = np.asarray(v)
        if a.ndim == 2:
            arrays[k] = pa.FixedSizeListArray.from_arrays(pa.array(a.reshape(-1), pa.float64()), a.shape[1])
        else:
            arrays[k] = pa.array(a.tolist() if a.dtype.kind in "USO" else a)
    table = pa.table(arrays).replace_schema_metadata({k.encode(): v.encode() for k, v in meta.items()})
    pq.write_table(table, path)
