"""Writers of tiny Cambridge Landmarks scenes in the real formats (dataset_*.txt and NVM_V3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from kit import write_png

HEADER = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"


def unit(q: tuple[float, ...]) -> tuple[float, ...]:
    a = np.asarray(q, dtype=float)
    return tuple(float(v) for v in a / np.linalg.norm(a))


def write_list(path: Path, rows: list[tuple[str, tuple, tuple]], eol: str = "\n", header: str = HEADER) -> None:
    """rows: (name, (X, Y, Z), (W, P, Q, R)); repr keeps every float exact."""
    path.parent.mkdir(parents=True, exist_ok=True)
    body = "".join(f"{n} {' '.join(repr(float(v)) for v in (*c, *q))}\n" for n, c, q in rows)
    path.write_bytes((header + body).replace("\n", eol).encode())


def write_nvm(path: Path, cams: list[tuple[str, float, float]]) -> None:
    """cams: (name as in the NVM, with .jpg; focal; radial). Pose fields are dummies (unused)."""
    lines = ["NVM_V3 ", "", str(len(cams))]
    lines += [f"{n} {f!r} 1 0 0 0 0 0 0 {r!r} 0" for n, f, r in cams]
    lines += ["", "1", "0 0 0 255 255 255 1 0 0 0.5 0.5", "", "0", ""]
    path.write_text("\n".join(lines))


TRAIN = [
    ("seq1/frame00001.png", (1.5, -2.25, 3.0), unit((0.9, 0.1, -0.3, 0.2))),
    ("seq1/frame00002.png", (10.0, 20.0, -5.5), unit((0.5, 0.5, 0.5, 0.5))),
]
TEST = [
    ("seq2/frame00001.png", (-7.125, 0.0, 1.0), unit((0.2, -0.6, 0.7, 0.1))),
]


def tiny_scene(root: Path, scene: str = "KingsCollege", nvm: bool = True, images: bool = False,
               train: list | None = None, test: list | None = None, eol: str = "\n") -> Path:
    sdir = root / scene
    write_list(sdir / "dataset_train.txt", TRAIN if train is None else train, eol)
    write_list(sdir / "dataset_test.txt", TEST if test is None else test, eol)
    if nvm:
        names = [n for n, _, _ in (TRAIN if train is None else train) + (TEST if test is None else test)]
        write_nvm(sdir / "reconstruction.nvm",
                  [(n.replace(".png", ".jpg"), 1600.0 + k, -0.01 * (k + 1)) for k, n in enumerate(names)])
    if images:
        for n, _, _ in (TRAIN if train is None else train) + (TEST if test is None else test):
            write_png(sdir / n, 64, 36)
    return sdir
