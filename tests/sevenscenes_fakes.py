"""Writers of tiny 7-Scenes trees in the real file formats.

The release's ``pose.txt`` files use CRLF line ends, tab separators (with a trailing tab) and C-style
three-digit exponents (``9.9935108e-001``); the split files hold CRLF lines like ``sequence1``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from kit import png_bytes


def c_exp(v: float, digits: int = 7) -> str:
    """A number the way the release prints it: mantissa with ``digits`` decimals, exponent of 3 digits."""
    mant, exp = f"{v:.{digits}e}".split("e")
    return f"{mant}e{int(exp):+04d}"


def pose_text(mat: np.ndarray, digits: int = 7, sep: str = "\t", eol: str = "\r\n") -> str:
    return "".join(sep.join(c_exp(float(v), digits) for v in row) + sep + eol for row in np.asarray(mat))


def write_pose(path: Path, mat: np.ndarray, digits: int = 16) -> None:
    """A pose.txt; 16 decimals keep every float exact, so tests can compare with ==."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pose_text(mat, digits).encode())


def write_split(path: Path, seq_numbers: list[int], eol: str = "\r\n") -> None:
    path.write_bytes("".join(f"sequence{k}{eol}" for k in seq_numbers).encode())


def rot_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def noisy_pose(r: np.ndarray, t: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """4x4 whose rotation block is r @ (I + eps*S), S symmetric: its nearest rotation is exactly r."""
    s = np.array([[1.0, 0.5, -0.3], [0.5, -0.7, 0.2], [-0.3, 0.2, 0.4]])
    m = np.eye(4)
    m[:3, :3] = r @ (np.eye(3) + eps * s)
    m[:3, 3] = t
    return m


def write_frame(seq_dir: Path, k: int, mat: np.ndarray, color: bool = True, depth: bool = True) -> None:
    stem = seq_dir / f"frame-{k:06d}"
    write_pose(Path(f"{stem}.pose.txt"), mat)
    if color:
        Path(f"{stem}.color.png").write_bytes(png_bytes(640, 480))
    if depth:
        Path(f"{stem}.depth.png").write_bytes(png_bytes(640, 480))


def tiny_scene(root: Path, scene: str = "chess", train: tuple[int, ...] = (1,), test: tuple[int, ...] = (2,),
               frames: int = 2) -> dict[str, np.ndarray]:
    """A scene with sequences seq-01.. (poses: rotation about z by 10*k deg, centre (k, 2k, 0.5)).

    Returns {image_id: 4x4 matrix as written}.
    """
    sdir = root / scene
    sdir.mkdir(parents=True, exist_ok=True)
    write_split(sdir / "TrainSplit.txt", list(train))
    write_split(sdir / "TestSplit.txt", list(test))
    out = {}
    for seq in (*train, *test):
        for k in range(frames):
            m = noisy_pose(rot_z(10.0 * k + seq), np.array([k + 0.25, 2.0 * k - seq, 0.5]))
            write_frame(sdir / f"seq-{seq:02d}", k, m)
            out[f"{scene}/seq-{seq:02d}/frame-{k:06d}"] = m
    return out
