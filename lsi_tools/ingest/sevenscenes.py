"""Microsoft RGB-D 7-Scenes -> lsi_tools frames.

Source layout (SRC holds one folder per scene, or SRC is itself one scene folder)::

    <scene>/TrainSplit.txt, TestSplit.txt     lines 'sequence1' meaning seq-01 (CRLF in the release)
    <scene>/seq-XX/frame-XXXXXX.pose.txt      4x4 world_from_cam of the DEPTH sensor, row-major, metres
    <scene>/seq-XX/frame-XXXXXX.color.png     640x480 RGB
    <scene>/seq-XX/frame-XXXXXX.depth.png     640x480 uint16 millimetres (65535 = invalid), not registered

Pose convention: ``pose.txt`` maps depth-camera points to the scene's world frame (``world_from_depth``),
so its last column is the camera centre. The published rotation blocks are not exactly orthonormal (up to
~1.5e-4); each is replaced by its nearest rotation (polar factor) and the largest deviation is
reported.

``--poses raw`` (default, what PoseNet-style papers evaluate against) keeps the depth-sensor pose for the
colour image. ``--poses rgb`` moves it to the colour camera: ``world_from_rgb = world_from_depth *
depth_from_rgb`` with ``rgb_from_depth`` = (R, T) below, the Kinect depth-to-colour extrinsics that
kapture's 7-Scenes importer (kapture 1.1.12, ``kapture_import_7scenes.py``) puts in its rig as the transform
from the rig (= depth sensor) to the colour camera; kapture credits the LIRIS Kinect calibration page
(projet.liris.cnrs.fr/voir/activities-dataset/kinect-calibration.html). ``p_rgb = R @ p_depth + T``.

Colour intrinsics: PINHOLE f f 320 240 with f = 525 by default (the nominal Kinect colour focal, used by
kapture for its colour camera and by DSAC*/ACE); 585 is the depth camera's focal from the authors'
KinectFusion setup and describes the depth images, not the colour ones.
"""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import SourceLayoutError, UsageError
from lsi_tools.core.geometry import compose, invert, matrix_to_quat, orthonormalize
from lsi_tools.core.numbers import to_float
from lsi_tools.ingest.base import FrameChunk, option, scene_dirs
from lsi_tools.ingest.kit import SourceRoot, base_manifest, sha256_file
from lsi_tools.ingest.readers.text import decode_lines, matrix_files, read_all, read_text

SCENES = ("chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs")
SPLIT_FILES = {"train": "TrainSplit.txt", "test": "TestSplit.txt"}
SEQ_RE = re.compile(r"seq-(\d{2})\Z")
SPLIT_LINE_RE = re.compile(r"sequence([0-9]{1,6})\Z")  # ASCII digits (\d takes any script's), int()-safe
POSE_SUFFIX = ".pose.txt"
COLOUR_SUFFIX = ".color.png"
WIDTH, HEIGHT = 640, 480
MAX_DEVIATION = 1e-2  # beyond this a block is not a noisy rotation but a broken file
WARN_DEVIATION = 1e-3  # the release's own blocks stay below ~1.5e-4

# rgb_from_depth of the Kinect, exactly as in kapture's importer (R row-major, T in metres).
RGB_FROM_DEPTH_R = np.array([
    [9.9996518012567637e-01, 2.6765126468950343e-03, -7.9041012313000904e-03],
    [-2.7409311281316700e-03, 9.9996302803027592e-01, -8.1504520778013286e-03],
    [7.8819942130445332e-03, 8.1718328771890631e-03, 9.9993554558014031e-01]])
RGB_FROM_DEPTH_T = np.array([-2.5558943178152542e-02, 1.0109636268061706e-04, 2.0318321729487039e-03])

LICENCE = "Microsoft Research 7-Scenes: non-commercial research use only (see the dataset's licence page)"
CITATION = ("J. Shotton, B. Glocker, C. Zach, S. Izadi, A. Criminisi, A. Fitzgibbon: Scene Coordinate "
            "Regression Forests for Camera Relocalization in RGB-D Images. CVPR 2013.")


def depth_from_rgb() -> tuple[np.ndarray, np.ndarray]:
    """(q, t) of depth_from_rgb: the inverse of kapture's rgb_from_depth, R made exactly orthonormal."""
    rot, _ = orthonormalize(RGB_FROM_DEPTH_R)
    return invert(matrix_to_quat(rot), RGB_FROM_DEPTH_T)


def nearest_rotations(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest rotation to each (3, 3) block and max |entry change|, like geometry.orthonormalize.

    Three Newton-Schulz steps ``X <- X (3I - X^T X) / 2`` converge to the orthogonal polar factor (the
    nearest orthogonal matrix) quadratically from blocks this close to orthonormal, several times faster
    than a batched SVD; any block that has not converged to 1e-12, or is a reflection, goes through the SVD.
    """
    # Work on (3, 3, N) so each product is 27 multiplications over N-long rows (numpy's batched matmul
    # pays a per-matrix overhead for 3x3 blocks).
    a = np.ascontiguousarray(m.transpose(1, 2, 0))
    x = a
    for _ in range(3):
        x = 1.5 * x - 0.5 * _mul(x, _mul(x.transpose(1, 0, 2), x))
    resid = np.abs(_mul(x.transpose(1, 0, 2), x) - np.eye(3)[:, :, None]).max(axis=(0, 1))
    slow = ~(resid < 1e-12) | ~(np.linalg.det(m) > 0)
    dev = np.abs(a - x).max(axis=(0, 1))
    rot = np.ascontiguousarray(x.transpose(2, 0, 1))
    if slow.any():
        rot[slow], dev[slow] = orthonormalize(m[slow])
    return rot, dev


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Matrix product of (3, 3, N) stacks."""
    return (a[:, :, None, :] * b[None, :, :, :]).sum(axis=1)


def positive_focal(text: str) -> float:
    """The ``--focal`` value: a finite number of pixels above zero (argparse names the option otherwise)."""
    try:
        v = to_float(text)  # the one number grammar ('5_25' or full-width digits are no focal length)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of pixels, found {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a finite focal length above 0 pixels, found {text!r}")
    return v


def read_split_file(path: Path) -> list[tuple[str, int]]:
    """[(seq-XX, line)] of a TrainSplit/TestSplit file; blank lines are skipped."""
    out = []
    for n, line in enumerate(decode_lines(path, read_text(path, "the scene's split file")), start=1):
        s = line.strip()
        if not s:
            continue
        m = SPLIT_LINE_RE.match(s)
        if not m:
            raise SourceLayoutError(path, n, "a line like 'sequence1'", repr(s))
        out.append((f"seq-{int(m.group(1)):02d}", n))
    return out


def _refuse_colour_without_pose(folder: Path, names: list[str], poses: list[str]) -> None:
    """A colour image without its pose file (a folder or nothing of that name) is refused, not skipped.

    Counted first (one C-level count over the joined names): only a folder with more colour images than
    pose files pays for finding which one. A folder where one frame lacks a pose and another lacks its
    colour image has equal counts and is not caught here (the second is noted as a missing image).
    """
    if ("\n".join(names) + "\n").count(COLOUR_SUFFIX + "\n") <= len(poses):
        return
    have = {n[: -len(POSE_SUFFIX)] for n in poses}
    stem = min(n[: -len(COLOUR_SUFFIX)] for n in names if n.endswith(COLOUR_SUFFIX)
               and n[: -len(COLOUR_SUFFIX)] not in have)
    what = "a folder" if (folder / (stem + POSE_SUFFIX)).is_dir() else "no such file"
    raise SourceLayoutError(folder / (stem + POSE_SUFFIX), None, f"the pose file of {stem}{COLOUR_SUFFIX}", what)


@dataclass(frozen=True)
class SevenScenes:
    """Converter of Microsoft RGB-D 7-Scenes (one or more scene folders)."""

    src: Path = option("folder holding the scene folders (chess, fire, ...) or one scene folder",
                       positional=True)
    scenes: tuple[str, ...] = option("convert only this scene (repeatable; default: every scene found)",
                                     flag="--scene", repeat=True)
    poses: str = option("raw: the published depth-sensor poses; rgb: moved to the colour camera",
                        choices=("raw", "rgb"), default="raw")
    focal: float = option("colour focal length in pixels (525 nominal colour; 585 is the depth camera's)",
                          default=525.0, type=positive_focal)
    _state: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def frames(self) -> Iterator[FrameChunk]:
        if not (math.isfinite(self.focal) and self.focal > 0):
            raise UsageError(f"focal: expected a finite focal length above 0 pixels, found {self.focal!r}")
        self._state.update(notes=[], files={}, deviation=(0.0, ""), scenes=[])
        for scene, sdir in scene_dirs(Path(self.src), self.scenes, SCENES, SPLIT_FILES["train"], "7-Scenes"):
            yield self._scene_chunk(scene, sdir)
        dev, where = self._state["deviation"]
        level = "warning: " if dev > WARN_DEVIATION else ""
        self._state["notes"].append(f"{level}rotation blocks orthonormalised; largest deviation {dev:.3g} "
                                    f"(max |entry change|) in {where}")

    def _splits(self, sdir: Path, seqs: set[str]) -> dict[str, str]:
        """seq-XX -> 'train' | 'test' from the scene's split files (each must name existing sequences)."""
        out: dict[str, str] = {}
        for split, fname in SPLIT_FILES.items():
            path = sdir / fname
            read_text(path, "the scene's split file", lines=False)  # regular, within the size limit, before hashing
            self._state["files"][str(path.relative_to(Path(self.src)))] = sha256_file(path)
            for seq, n in read_split_file(path):
                if seq not in seqs:
                    raise SourceLayoutError(path, n, f"a sequence of {sdir.name}", f"{seq}, which has no folder")
                if seq in out:
                    raise SourceLayoutError(path, n, "each sequence in one split only", f"{seq} again")
                out[seq] = split
        return out

    def _scene_chunk(self, scene: str, sdir: Path) -> FrameChunk:
        seqs = sorted(p.name for p in os.scandir(sdir) if p.is_dir() and SEQ_RE.match(p.name))
        if not seqs:
            raise SourceLayoutError(sdir, None, "seq-XX folders", "none")
        splits = self._splits(sdir, set(seqs))
        unlisted = [s for s in seqs if s not in splits]
        if unlisted:
            self._state["notes"].append(f"{scene}: {', '.join(unlisted)} in neither split file (no source_split)")
        seq_col, stems, paths, regular = [], [], [], []
        sroot = SourceRoot(sdir)
        for seq in seqs:
            names = sroot.names(seq)
            typed = sroot.regular_names(seq)
            poses = sorted([n for n in names if n.endswith(POSE_SUFFIX)])
            if not poses:
                raise SourceLayoutError(sdir / seq, None, "frame-XXXXXX.pose.txt files", "none")
            _refuse_colour_without_pose(sdir / seq, names, poses)
            seq_col += [seq] * len(poses)
            stems += [n[: -len(POSE_SUFFIX)] for n in poses]
            base = f"{sdir}/{seq}/"
            paths += [base + n for n in poses]
            regular += [n in typed for n in poses]
        mats = matrix_files(read_all(paths, regular=regular), paths, 4, 4)
        q, t = self._poses(mats, paths)
        return self._chunk(scene, sroot, seq_col, stems, paths, q, t, splits)

    def _poses(self, mats: np.ndarray, paths: list[str]) -> tuple[np.ndarray, np.ndarray]:
        bottom = np.abs(mats[:, 3, :] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
        if (bottom > 1e-9).any():
            i = int(np.argmax(bottom > 1e-9))
            raise SourceLayoutError(paths[i], 4, "the last row 0 0 0 1", " ".join(f"{v:g}" for v in mats[i, 3]))
        big = np.abs(mats[:, :3, :3]).max(axis=(1, 2)) > 1.0 + MAX_DEVIATION  # no rotation has such an entry
        if big.any():
            i = int(np.argmax(big))
            raise SourceLayoutError(paths[i], None, "a rotation block (entries within [-1, 1])",
                                    f"an entry {np.abs(mats[i, :3, :3]).max():.6g}")
        rot, dev = nearest_rotations(mats[:, :3, :3])
        worst = int(np.argmax(dev))
        if dev[worst] > MAX_DEVIATION:
            det = float(np.linalg.det(mats[worst, :3, :3]))
            found = (f"a reflection (determinant {det:.3g})" if det <= 0 else f"deviation {dev[worst]:.3g}")
            raise SourceLayoutError(paths[worst], None, f"a rotation block (orthonormal within {MAX_DEVIATION:g})",
                                    found)
        if dev[worst] >= self._state["deviation"][0]:
            self._state["deviation"] = (float(dev[worst]), str(Path(paths[worst]).relative_to(Path(self.src))))
        q = matrix_to_quat(rot)
        t = np.ascontiguousarray(mats[:, :3, 3])
        if self.poses == "rgb":
            q, t = compose(q, t, *depth_from_rgb())
        return q, t

    def _chunk(self, scene: str, sroot: SourceRoot, seq_col: list[str], stems: list[str], pose_paths: list[str],
               q: np.ndarray, t: np.ndarray, splits: dict[str, str]) -> FrameChunk:
        n = len(stems)
        rel = [f"{s}/{f}" for s, f in zip(seq_col, stems, strict=True)]
        ids = [f"{scene}/{r}" for r in rel]
        color = np.array([r + ".color.png" for r in rel], dtype=object)
        depth = np.array([r + ".depth.png" for r in rel], dtype=object)
        have = sroot.find(np.concatenate([color, depth]), lambda i: (pose_paths[i % n], None))  # one pass
        have_color, have_depth = have[:n], have[n:]
        # Plain strings, not Path objects: 43,000 Path constructions cost more than parsing the poses, and
        # io only hands each source to os/shutil functions that take either.
        sources = sroot.sources(color, have_color)
        depth_sources = sroot.sources(depth, have_depth)
        cols: dict[str, Any] = {
            "image_id": ids, "dataset": ["7scenes"] * n, "scene": [scene] * n, "sequence": seq_col,
            "location_id": ids, "camera_id": ["kinect"] * n, "world_from_cam_q": q, "world_from_cam_t": t,
            "camera_model": ["PINHOLE"] * n, "width": [WIDTH] * n, "height": [HEIGHT] * n,
            "params": [[self.focal, self.focal, WIDTH / 2, HEIGHT / 2]] * n, "is_ceiling": [False] * n,
            "source_split": [splits.get(s) for s in seq_col],
            "image_path": [f"images/{scene}/{r}.color.png" if c else None
                           for r, c in zip(rel, have_color, strict=True)],
            "depth_path": [f"images/{scene}/{r}.depth.png" if d else None
                           for r, d in zip(rel, have_depth, strict=True)],
        }
        missing = n - int(have_color.sum())
        if missing:
            self._state["notes"].append(f"{scene}: {missing} of {n} colour images missing (poses kept)")
        self._state["scenes"].append(scene)
        return FrameChunk(cols, sources, depth_sources)

    def manifest(self) -> dict[str, Any]:
        s = self._state
        q, t = depth_from_rgb()
        return base_manifest(
            "7scenes", "7scenes", "RGB-D Dataset 7-Scenes (Microsoft Research)", self.src, s["files"],
            licence=LICENCE, citation=CITATION, notes=s["notes"], source_extra={"scenes": s["scenes"]},
            world_frame=("7scenes-scene",
                         "each scene's own KinectFusion world frame (metres); scenes do not share one"),
            poses={
                "mode": self.poses,
                "doc": ("raw: world_from_cam is pose.txt (the depth sensor), orthonormalised" if self.poses == "raw"
                        else "rgb: world_from_cam = pose.txt * depth_from_rgb (kapture 1.1.12 Kinect extrinsics)"),
                "depth_from_rgb": {"q_wxyz": q[0].tolist(), "t": t[0].tolist()},
                "max_orthonormal_deviation": s["deviation"][0], "max_deviation_file": s["deviation"][1],
            },
            intrinsics={"model": "PINHOLE", "focal": self.focal, "principal_point": [WIDTH / 2, HEIGHT / 2]},
            depth="depth_path names the depth map inside OUT (brought in with the colour images)")
