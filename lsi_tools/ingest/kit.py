"""The converter kit: what every converter needs besides reading its own format.

- ``sha256_file`` / ``sha256_bytes``: source checksums for the manifest's ``source.files``;
- ``unit_quaternions``: refuse zero, non-finite or too-far-off quaternions at their source line, normalise
  the rest and say how far off they were;
- ``SourceRoot`` (in ``ingest.paths``, re-exported here): relative image paths checked against the source
  root once per folder, found by listing, duplicates refused;
- ``image_sizes``: width and height from the headers of the images that exist;
- ``find_images``: all of the above for the image names a source lists, in one call (an ``Images``);
- ``single_camera_columns``: the frame columns of a format with one camera per image (each image its own
  capture location), from its images and world_from_cam poses;
- ``refuse_non_finite``, ``expect_first_line``: row and magic-line checks at the source line;
- ``missing_note``: the manifest note on listed images that are not there (one wording for every converter);
- ``base_manifest``: the skeleton of a converter's part of dataset.json.

A converter that uses these writes only what is particular to its format (see converters/README.md).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.core.geometry import quat_canonical
from lsi_tools.core.imagesize import image_size
from lsi_tools.core.io import file_sha256 as sha256_file  # one streamed file hash for io and converters
from lsi_tools.ingest.paths import Locate, SourceRoot

__all__ = ["Images", "Locate", "QuatNorms", "SourceRoot", "base_manifest", "expect_first_line", "find_images",
           "image_sizes", "missing_note", "refuse_non_finite", "sha256_bytes", "sha256_file", "single_camera_columns",
           "unit_quaternions"]

ROUNDING = 1e-9  # |norm - 1| below this is float rounding, not worth a word


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class QuatNorms:
    """Unit quaternions and how far each input was from unit norm."""

    q: np.ndarray          # (N, 4) normalised
    error: np.ndarray      # (N,) |norm - 1| of the input

    @property
    def max_error(self) -> float:
        return float(self.error.max(initial=0.0))

    def beyond(self, tol: float = ROUNDING) -> int:
        """How many inputs were further than ``tol`` from unit norm (renormalised for more than rounding)."""
        return int(np.count_nonzero(self.error > tol))


def unit_quaternions(q: np.ndarray, locate: Locate, refuse_above: float | None = None,
                     what: str = "rotation quaternion") -> QuatNorms:
    """Normalise (N, 4) quaternions; a zero, non-finite or (with ``refuse_above``) too-far-off one is refused
    at the line ``locate`` gives for it."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    norm = np.linalg.norm(q, axis=1)
    err = np.abs(norm - 1.0)
    zero = ~np.isfinite(norm) | (norm == 0)
    if zero.any():
        i = int(np.flatnonzero(zero)[0])
        path, line = locate(i)
        raise SourceLayoutError(path, line, f"a non-zero, finite {what}", " ".join(f"{v:g}" for v in q[i]))
    if refuse_above is not None and not (err <= refuse_above).all():
        i = int(np.flatnonzero(~(err <= refuse_above))[0])
        path, line = locate(i)
        raise SourceLayoutError(path, line, f"a unit {what} (|norm - 1| <= {refuse_above:g})",
                                f"norm {norm[i]:.9g}")
    return QuatNorms(q / norm[:, None], err)


def image_sizes(sources: Sequence[str | Path | None]) -> tuple[list[int | None], list[int | None]]:
    """(widths, heights) from the headers of the images that exist (None where a row has none)."""
    sizes = [image_size(p) if p is not None else (None, None) for p in sources]
    return [s[0] for s in sizes], [s[1] for s in sizes]


def refuse_non_finite(values: np.ndarray, locate: Locate, what: str) -> None:
    """Refuse the first row of ``values`` (N, k) holding NaN or infinity, at its source line."""
    bad = ~np.isfinite(np.asarray(values, dtype=np.float64).reshape(len(values), -1)).all(axis=1)
    if bad.any():
        path, line = locate(int(np.flatnonzero(bad)[0]))
        raise SourceLayoutError(path, line, f"a finite {what}", "NaN or infinity")


def expect_first_line(path: str | Path, data: bytes, magic: str) -> None:
    """The file's first line must be exactly ``magic`` (a format's signature line, e.g. 'NVM_V3')."""
    first = data.split(b"\n", 1)[0].rstrip(b"\r")
    if first != magic.encode("utf-8"):
        raise SourceLayoutError(path, 1, f"the first line {magic!r}", repr(first[:60].decode("utf-8", "replace")))


@dataclass(frozen=True)
class Images:
    """The images a source lists: cleaned relative names, which exist, their absolute sources and sizes."""

    rel: np.ndarray                  # (N,) one spelling each, relative to the source root
    exists: np.ndarray               # (N,) bool
    sources: list[str | None]        # absolute path where the image exists (what io transfers)
    widths: list[int | None]
    heights: list[int | None]

    @property
    def missing(self) -> int:
        return int(len(self.rel) - self.exists.sum())

    def out_paths(self, prefix: str = "images/") -> list[str | None]:
        """Each image's path inside OUT (``prefix`` + its source name) where it exists, else None."""
        return [prefix + r if e else None for r, e in zip(self.rel.tolist(), self.exists.tolist(), strict=True)]


def find_images(root: str | Path | SourceRoot, names: Sequence[str] | np.ndarray, locate: Locate) -> Images:
    """Clean the image names a source lists, refuse duplicates, find which exist (links only inside the root)
    and read their sizes from the headers."""
    sroot = root if isinstance(root, SourceRoot) else SourceRoot(root)
    rel = sroot.clean(names, locate)
    sroot.refuse_duplicates(rel, locate)
    exists = sroot.find(rel, locate)
    sources = sroot.sources(rel, exists)
    widths, heights = image_sizes(sources)
    return Images(rel, exists, sources, widths, heights)


def single_camera_columns(fmt: str, scene: str, images: Images, q_world_from_cam: np.ndarray, centres: np.ndarray,
                          camera: Sequence[str] | np.ndarray | None = None,
                          sequence: Sequence[str] | np.ndarray | None = None
                          ) -> dict[str, Any]:
    """Frame columns for a format with one camera per image: image_id '<scene>/<name without suffix>' (also the
    location_id), sequence = the image's folder unless given, camera 'cam0' unless given, never ceiling,
    image_path 'images/<scene>/<name>' where the image exists. Add format columns (source_split, intrinsics)."""
    n = len(images.rel)
    rel = images.rel.tolist()
    ids = [f"{scene}/{r.rsplit('.', 1)[0] if '.' in r.rsplit('/', 1)[-1] else r}" for r in rel]
    return {
        "image_id": ids, "location_id": ids, "dataset": [fmt] * n, "scene": [scene] * n,
        "sequence": list(sequence) if sequence is not None else [r.rpartition("/")[0] for r in rel],
        "camera_id": list(camera) if camera is not None else ["cam0"] * n,
        "world_from_cam_q": quat_canonical(np.asarray(q_world_from_cam, np.float64)),
        "world_from_cam_t": np.asarray(centres, np.float64), "is_ceiling": np.zeros(n, bool),
        "width": images.widths, "height": images.heights, "image_path": images.out_paths(f"images/{scene}/"),
    }


def missing_note(missing: int, n: int, where: str | Path, first: str | None = None) -> str | None:
    """'M of N images missing under WHERE (poses kept)', or None when none is. When every image is missing the
    conversion still succeeds (poses only, as with a release whose images are downloaded separately), but the
    note is a warning naming the first path looked for: a list whose paths are all wrong is the usual cause."""
    if not missing:
        return None
    if missing < n:
        return f"{missing} of {n} images missing under {where} (poses kept)"
    eg = f", e.g. {first}" if first else ""
    return (f"warning: all {n} of {n} images missing under {where}{eg}: poses only (are the image paths relative "
            "to that folder?)")


def base_manifest(name: str, fmt: str, version: str, root: str | Path, files: dict[str, str], *, licence: str,
                  world_frame: tuple[str, str], citation: str | None = None,
                  georef: dict[str, Any] | None = None, notes: Sequence[str] = (), **extra: Any) -> dict[str, Any]:
    """A converter's part of dataset.json: what every manifest needs, then the format's own keys (``extra``;
    a key ``source_extra`` is merged into ``source``). io adds versions, counts and provenance."""
    source = {"format": fmt, "version": version, "root": str(Path(root).resolve()), "files": files,
              **extra.pop("source_extra", {})}
    out: dict[str, Any] = {"name": name, "source": source, "licence": licence}
    if citation is not None:
        out["citation"] = citation
    out["world_frame"] = {"name": world_frame[0], "doc": world_frame[1]}
    out["georef"] = georef
    out.update(extra)
    out["notes"] = list(notes)
    return out
