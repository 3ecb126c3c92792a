"""Cambridge Landmarks (the PoseNet scenes) -> lsi_tools frames.

Source layout (SRC holds one folder per scene, or SRC is itself one scene folder)::

    <scene>/dataset_train.txt, dataset_test.txt   3 header lines, then 'seqN/frameXXXXX.png X Y Z W P Q R'
    <scene>/seqN/frameXXXXX.png                   1920x1080 images
    <scene>/reconstruction.nvm                    optional VisualSfM model: per-image focal and radial term

Pose convention: X Y Z is the camera centre in the scene's SfM frame (metres, approximately: the frame was
scaled to metres by the authors) and W P Q R is the unit quaternion, w first, of **camera_from_world** (the
VisualSfM/NVM convention). So ``world_from_cam_t = (X, Y, Z)`` and ``world_from_cam_q = conj(W, P, Q, R)``.

Known faults of the release: a GreatCourt pose with |t| > 1e4 and quaternions with norms off by up to a
factor 2 (Street, St Mary's). Each faulty line (|t| > 1e4 or |norm - 1| > 1%) is reported by file and line;
quaternions are normalised (always) and ``--drop-faulty`` drops faulty lines instead, counting them.

Intrinsics from ``reconstruction.nvm`` when present: COLMAP SIMPLE_RADIAL ``f cx cy k`` with f the NVM's
per-image focal, the principal point at the image centre (VisualSfM's assumption) and ``k = -r`` for the NVM
radial coefficient r (VisualSfM's r undistorts measured points, COLMAP's k distorts ideal ones; -r is the
first-order inverse, and the mapping COLMAP's ExportNVM writes, in colmap/scene/reconstruction_io.cc).
The NVM names images ``.jpg``; the dataset ships ``.png``: names are matched without their extension.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import LsiError, SourceLayoutError
from lsi_tools.core.geometry import quat_canonical, quat_conjugate
from lsi_tools.ingest.base import FrameChunk, option, scene_dirs
from lsi_tools.ingest.kit import SourceRoot, base_manifest, image_sizes, sha256_file, unit_quaternions
from lsi_tools.ingest.readers.nvm import read_nvm_cameras
from lsi_tools.ingest.readers.text import decode_lines, optional_file, parse_number, read_text, split_fields

SCENES = ("GreatCourt", "KingsCollege", "OldHospital", "ShopFacade", "StMarysChurch", "Street")
SPLIT_FILES = {"train": "dataset_train.txt", "test": "dataset_test.txt"}
HEADER = ("Visual Landmark Dataset V1", "ImageFile, Camera Position [X Y Z W P Q R]")
NVM = "reconstruction.nvm"
DEFAULT_SIZE = (1920, 1080)  # FORMATS.md: every released image is 1920x1080
MAX_CENTRE = 1e4
NORM_TOL = 0.01
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")
_COUNT = re.compile(r"[0-9]+")

LICENCE = "Cambridge Landmarks: Creative Commons Attribution-NonCommercial-ShareAlike 4.0 (CC BY-NC-SA 4.0)"
CITATION = ("A. Kendall, M. Grimes, R. Cipolla: PoseNet: A Convolutional Network for Real-Time 6-DOF Camera "
            "Relocalization. ICCV 2015.")


@dataclass(frozen=True)
class PoseList:
    """One dataset_*.txt file: names, (N, 3) centres, (N, 4) camera_from_world quaternions, line numbers."""

    path: Path
    names: list[str]
    centres: np.ndarray
    q_cam_from_world: np.ndarray
    lines: list[int]


def read_pose_list(path: Path, scene: SourceRoot) -> PoseList:
    """Parse a Cambridge dataset_*.txt strictly: header, 8 fields a line, finite numbers, names inside."""
    lines = decode_lines(path, read_text(path, "the scene's pose list"))
    for k, expected in enumerate(HEADER):
        found = lines[k].strip() if k < len(lines) else "end of file"
        if " ".join(found.split()) != expected:
            raise SourceLayoutError(path, k + 1, f"the header line {expected!r}", repr(found))
    if len(lines) > 2 and lines[2].strip():
        raise SourceLayoutError(path, 3, "a blank third header line", repr(lines[2].strip()))
    names, nums, linenos = [], [], []
    for n, line in enumerate(lines[3:], start=4):
        toks = split_fields(line)
        if not toks:
            continue
        if len(toks) != 8:
            raise SourceLayoutError(path, n, "8 fields 'IMAGE X Y Z W P Q R'", f"{len(toks)} fields")
        if _CONTROL.search(toks[0]):
            raise SourceLayoutError(path, n, "an image name without control characters", repr(toks[0]))
        names.append(toks[0])
        nums.append([parse_number(v, path, n, f) for v, f in zip(toks[1:], "XYZWPQR", strict=True)])
        linenos.append(n)
    arr = np.array(nums, dtype=np.float64).reshape(-1, 7)
    clean = scene.clean(names, lambda i: (path, linenos[i])).tolist()
    return PoseList(path, clean, arr[:, :3].copy(), arr[:, 3:].copy(), linenos)


@dataclass(frozen=True)
class Cambridge:
    """Converter of Cambridge Landmarks (PoseNet) scenes."""

    src: Path = option("folder holding the scene folders (KingsCollege, ...) or one scene folder", positional=True)
    scenes: tuple[str, ...] = option("convert only this scene (repeatable; default: every scene found)",
                                     flag="--scene", repeat=True)
    drop_faulty: bool = option("drop faulty poses (|t| > 1e4 or quaternion norm off by > 1%) instead of "
                               "normalising them", flag="--drop-faulty", default=False)
    _state: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def frames(self) -> Iterator[FrameChunk]:
        self._state.update(notes=[], files={}, scenes=[], dropped=0, faulty=0, intrinsics={})
        for scene, sdir in scene_dirs(Path(self.src), self.scenes, SCENES, SPLIT_FILES["train"], "Cambridge Landmarks"):
            yield self._scene_chunk(scene, sdir)
        if self._state["faulty"]:
            what = "dropped" if self.drop_faulty else "kept (quaternions normalised)"
            self._state["notes"].append(f"warning: {self._state['faulty']} faulty pose(s) {what}")

    def _read_lists(self, scene: str, sroot: SourceRoot) -> list[tuple[str, PoseList]]:
        lists = []
        for split, fname in SPLIT_FILES.items():
            path = sroot.root / fname
            read_text(path, "the scene's pose list", lines=False)  # regular, within the size limit, before hashing
            self._state["files"][f"{scene}/{fname}"] = sha256_file(path)
            lists.append((split, read_pose_list(path, sroot)))
        where = [(pl.path, n) for _, pl in lists for n in pl.lines]
        sroot.refuse_duplicates(np.array([nm for _, pl in lists for nm in pl.names], dtype=object),
                                lambda i: where[i])
        return lists

    def _faulty(self, pl: PoseList) -> tuple[np.ndarray, np.ndarray]:
        """Flag and report each faulty line of one list: (boolean mask, unit camera_from_world quaternions)."""
        with np.errstate(over="ignore", invalid="ignore"):  # 1e300 overflows the norms: refused or flagged below
            norms = unit_quaternions(pl.q_cam_from_world, lambda i: (pl.path, pl.lines[i]), what="quaternion W P Q R")
            norm = np.linalg.norm(pl.q_cam_from_world, axis=1)
            far = np.linalg.norm(pl.centres, axis=1) > MAX_CENTRE
        off = norms.error > NORM_TOL
        bad = far | off
        for i in np.flatnonzero(bad):
            what = []
            if far[i]:
                what.append(f"camera centre |t| = {np.linalg.norm(pl.centres[i]):.6g} > {MAX_CENTRE:g}")
            if off[i]:
                what.append(f"quaternion norm {norm[i]:.6g}")
            action = "dropped" if self.drop_faulty else ("normalised" if off[i] else "kept")
            self._state["notes"].append(f"warning: {pl.path.parent.name}/{pl.path.name}:{pl.lines[i]}: "
                                        f"{pl.names[i]}: {', '.join(what)} ({action})")
        self._state["faulty"] += int(bad.sum())
        return bad, norms.q

    def _scene_chunk(self, scene: str, sdir: Path) -> FrameChunk:
        sroot = SourceRoot(sdir)
        nvm = read_nvm_cameras(sdir / NVM) if optional_file(sdir / NVM) else None
        if nvm is not None:
            self._state["files"][f"{scene}/{NVM}"] = sha256_file(sdir / NVM)
        names: list[str] = []
        splits: list[str] = []
        where: list[tuple[Path, int]] = []
        centres, quats = [], []
        listed = 0
        for split, pl in self._read_lists(scene, sroot):
            listed += len(pl.names)
            bad, q_unit = self._faulty(pl)
            keep = ~bad if self.drop_faulty else np.ones(len(pl.names), bool)
            rows = np.flatnonzero(keep).tolist()
            names += [pl.names[i] for i in rows]
            where += [(pl.path, pl.lines[i]) for i in rows]
            splits += [split] * len(rows)
            centres.append(pl.centres[keep])
            quats.append(q_unit[keep])
        if not names:
            if listed:  # --drop-faulty dropped them all: a scene of 0 frames is no conversion
                raise LsiError(f"{sdir}: every pose of {scene} is faulty ({listed} line(s)); nothing written "
                               "(convert without --drop-faulty to keep them, normalised)")
            raise SourceLayoutError(sdir / SPLIT_FILES["train"], None, "at least one pose line in the scene's "
                                    "dataset_train.txt or dataset_test.txt", "none")
        t = np.concatenate(centres).reshape(-1, 3)
        q = quat_canonical(quat_conjugate(np.concatenate(quats).reshape(-1, 4)))
        rel = np.array(names, dtype=object)
        exists = sroot.find(rel, lambda i: where[i])
        return self._chunk(scene, names, splits, q, t, nvm, sroot.sources(rel, exists), exists)

    def _chunk(self, scene: str, names: list[str], splits: list[str], q: np.ndarray, t: np.ndarray,
               nvm: dict[str, tuple[float, float]] | None, sources: list[str | None], exists: np.ndarray
               ) -> FrameChunk:
        n = len(names)
        stems = [nm.rsplit(".", 1)[0] for nm in names]
        widths, heights = image_sizes(sources)
        cols: dict[str, Any] = {
            "image_id": [f"{scene}/{s}" for s in stems], "dataset": ["cambridge"] * n, "scene": [scene] * n,
            "sequence": [s.split("/", 1)[0] if "/" in s else "" for s in stems],
            "location_id": [f"{scene}/{s}" for s in stems], "camera_id": ["cam0"] * n,
            "world_from_cam_q": q, "world_from_cam_t": t, "is_ceiling": [False] * n, "source_split": splits,
            "image_path": [f"images/{scene}/{nm}" if e else None for nm, e in zip(names, exists, strict=True)],
        }
        if nvm is not None:
            self._add_intrinsics(cols, scene, stems, list(zip(widths, heights, strict=True)), nvm)
        elif exists.any():
            cols["width"], cols["height"] = widths, heights
        missing = n - int(exists.sum())
        if missing:
            self._state["notes"].append(f"{scene}: {missing} of {n} images missing (poses kept)")
        self._state["scenes"].append(scene)
        return FrameChunk(cols, sources, headers_read=True)

    def _add_intrinsics(self, cols: dict[str, Any], scene: str, stems: list[str], sizes: list[tuple[Any, Any]],
                        nvm: dict[str, tuple[float, float]]) -> None:
        sizes = [(w, h) if w is not None else DEFAULT_SIZE for w, h in sizes]
        absent = [s for s in stems if s not in nvm]
        if absent:
            self._state["notes"].append(f"{scene}: {len(absent)} image(s) not in {NVM} (no intrinsics), "
                                        f"e.g. {absent[0]}")
        have = [s in nvm for s in stems]
        cols["camera_model"] = ["SIMPLE_RADIAL" if h else None for h in have]
        cols["width"] = [w if h else None for (w, _), h in zip(sizes, have, strict=True)]
        cols["height"] = [ht if h else None for (_, ht), h in zip(sizes, have, strict=True)]
        cols["params"] = [[nvm[s][0], w / 2, ht / 2, -nvm[s][1]] if h else None
                          for s, (w, ht), h in zip(stems, sizes, have, strict=True)]
        self._state["intrinsics"][scene] = int(sum(have))

    def manifest(self) -> dict[str, Any]:
        s = self._state
        return base_manifest(
            "cambridge", "cambridge", "Cambridge Landmarks (Visual Landmark Dataset V1)", self.src, s["files"],
            licence=LICENCE, citation=CITATION, notes=s["notes"], source_extra={"scenes": s["scenes"]},
            world_frame=("cambridge-sfm", "each scene's own VisualSfM frame, scaled to about metres; scenes do not "
                                          "share one and none is geo-referenced"),
            faulty={"count": s["faulty"], "dropped": self.drop_faulty, "max_centre_m": MAX_CENTRE,
                    "norm_tolerance": NORM_TOL},
            intrinsics={"source": NVM, "model": "SIMPLE_RADIAL f cx cy k (k = -NVM radial)", "per_image": True,
                        "frames_per_scene": s["intrinsics"]})
