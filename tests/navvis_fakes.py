"""Writers of tiny NavVis Indoor release trees in the real XML layout."""

from __future__ import annotations

import math
from pathlib import Path

POSE = """\t<pose>
\t\t<id>{id}</id>
\t\t<translation>
\t\t\t<x>{t[0]}</x>
\t\t\t<y>{t[1]}</y>
\t\t\t<z>{t[2]}</z>
\t\t</translation>
\t\t<rotation>
\t\t\t<w>{q[0]}</w>
\t\t\t<x>{q[1]}</x>
\t\t\t<y>{q[2]}</y>
\t\t\t<z>{q[3]}</z>
\t\t</rotation>
\t</pose>
"""

DATASET = """\t<dataset>
\t\t<name>{name}</name>
\t\t<pose>
\t\t\t<translation><x>{t[0]}</x><y>{t[1]}</y><z>{t[2]}</z></translation>
\t\t\t<rotation><w>{q[0]}</w><x>{q[1]}</x><y>{q[2]}</y><z>{q[3]}</z></rotation>
\t\t</pose>
\t</dataset>
"""


def write_poses(path: Path, poses: list[tuple[str, tuple, tuple]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    body = "".join(POSE.format(id=i, t=t, q=q) for i, t, q in poses)
    path.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<poses>\n' + body + "</poses>\n")


def write_georef(path: Path, scans: dict[str, tuple[tuple, tuple]], angle: float = 0.0, z: float = 0.0,
                 proj: str = "+proj=tmerc +ellps=WGS84 +lon_0=11.5 +lat_0=48.1") -> None:
    body = "".join(DATASET.format(name=n, t=t, q=q) for n, (t, q) in scans.items())
    path.write_text(f'<?xml version="1.0" encoding="UTF-8"?>\n<bundle>\n\t<georeference>\n\t\t<proj>{proj}</proj>\n'
                    f"\t\t<angle>{angle!r}</angle>\n\t\t<z>{z!r}</z>\n\t\t<comment/>\n\t</georeference>\n"
                    + body + "</bundle>\n")


def sideways_rig_pose(loc: int, cam: int, x0: float = 0.0) -> tuple[str, tuple, tuple]:
    """Camera ``cam`` at location ``loc``: identity rotation for cam0, 180 deg about x for cam1."""
    q = (1.0, 0.0, 0.0, 0.0) if cam == 0 else (0.0, 1.0, 0.0, 0.0)
    return f"{loc:05d}-cam{cam}", (x0 + loc * 1.0, 0.0, 1.8 + 0.1 * cam), q


def tiny_release(root: Path, scan: str = "2020-01-01_10.00.00", n_loc: int = 3) -> Path:
    write_poses(root / "poses" / f"{scan}_poses.xml",
                [sideways_rig_pose(i, k) for i in range(n_loc) for k in range(2)])
    write_georef(root / "geo-reference.xml", {scan: ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))})
    return root


def six_camera_pose(loc: int, cam: int, norm: float = 1.0) -> tuple[str, tuple, tuple]:
    """The release's trolley: cam0..cam4 horizontal, 72 deg apart in yaw (Rz(72 k) * Rx(-90)), cam5 looking
    up (identity: its optical axis is the scan's z). The quaternion is written with the given norm."""
    if cam == 5:
        q = (1.0, 0.0, 0.0, 0.0)
    else:
        c, s = math.cos(math.radians(36.0 * cam)), math.sin(math.radians(36.0 * cam))
        h = 0.5 ** 0.5
        q = (h * c, -h * c, -h * s, h * s)   # Rz(72 k) * Rx(-90), worked out by hand
    return f"{loc:05d}-cam{cam}", (loc * 1.1, 0.0, 1.85), tuple(norm * v for v in q)


def release_with_norms(root: Path, scans: dict[str, int], norms: dict[tuple[str, int], float],
                       georef_norms: dict[str, float] | None = None) -> Path:
    """A multi-scan release of six-camera locations; ``norms[(scan, cam)]`` is the norm every quaternion of
    that camera is written with (default 1), ``georef_norms[scan]`` that of the scan's dataset pose."""
    for scan, n_loc in scans.items():
        write_poses(root / "poses" / f"{scan}_poses.xml",
                    [six_camera_pose(i, k, norms.get((scan, k), 1.0)) for i in range(n_loc) for k in range(6)])
    g = georef_norms or {}
    write_georef(root / "geo-reference.xml",
                 {s: ((0.0, 0.0, 0.0), (g.get(s, 1.0), 0.0, 0.0, 0.0)) for s in scans})
    return root
