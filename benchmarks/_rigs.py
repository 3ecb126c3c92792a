"""The rig file shared by the rig benchmarks (run as `python benchmarks/<script>.py`, so this folder is on
sys.path): N pinhole 640x480 cameras in a ring, turned 0.6283 rad (36 deg) apart about the rig's y axis."""

from __future__ import annotations

import numpy as np


def ring_rig_yaml(rig_id: str, n_cams: int) -> str:
    cams = "".join(
        f"  - id: cam{k}\n    model: PINHOLE\n    width: 640\n    height: 480\n"
        f"    params: [500.0, 500.0, 320.0, 240.0]\n    rig_from_cam:\n"
        f"      q_wxyz: [{float(np.cos(k * 0.6283))!r}, 0.0, {float(np.sin(k * 0.6283))!r}, 0.0]\n"
        f"      t: [0.1, {0.02 * k!r}, 1.8]\n" for k in range(n_cams))
    return f"lsi_rig: 1\nrig_id: {rig_id}\ncameras:\n{cams}"
