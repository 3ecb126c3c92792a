"""``PoseDataset``: the images and world_from_cam poses of one split of a dataset folder, torchvision style.

Each item is ``(image, target)``. ``image`` is what ``transform`` makes of the upright (C, H, W) uint8
tensor; ``target`` is a dict (what ``target_transform`` makes of it):

- ``t``: (3,) float64 camera centre in the world frame, metres (``world_from_cam_t``);
- ``q``: (4,) float64 unit quaternion (w, x, y, z), w >= 0, of ``world_from_cam``;
- ``K``: (3, 3) float64 pinhole matrix of the *stored* image at full resolution, NaN when the dataset has
  no intrinsics; ``has_K`` says which. (The upright rotation and the transforms change pixels only: the
  pose is always that of the stored camera, so predictions compare directly with frames.parquet.)
  With ``undistorted=True``: the PINHOLE matrix of the undistorted image (same size and orientation as the
  stored one) that ``lsi prepare --undistort`` recorded.
- ``image_id`` (str) and ``index`` (int, the item's position in this dataset).

Pose statistics (``stats``) always come from the split's ``train`` images, whichever part is loaded.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import torch

from lsi_tools.core.checked import open_dataset, open_split
from lsi_tools.core.errors import LsiError
from lsi_tools.core.io import FRAMES
from lsi_tools.core.schema import pose_arrays
from lsi_tools.torch.decode import read_rgb, resize_short, upright
from lsi_tools.torch.prepare import cached_intrinsics, cached_path, relative_inside

# Camera models whose params start (f, cx, cy) and those that start (fx, fy, cx, cy), as COLMAP orders them.
_ONE_FOCAL = {"SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE"}
_TWO_FOCAL = {"PINHOLE", "OPENCV", "OPENCV_FISHEYE", "FULL_OPENCV", "FOV", "THIN_PRISM_FISHEYE"}


def select_split(frames: pa.Table, split_table: pa.Table, parts: Sequence[str]) -> np.ndarray:
    """Row indices into ``frames`` of the images whose split label is in ``parts`` (in frames order)."""
    labels = split_table.filter(pc.is_in(split_table.column("split"), value_set=pa.array(list(parts))))
    rows = pc.index_in(labels.column("image_id"), value_set=frames.column("image_id"))
    if rows.null_count:
        raise LsiError(f"the split names {rows.null_count} image_id(s) that frames.parquet does not have "
                       "(was the dataset converted again after the split was made?)")
    return np.sort(rows.to_numpy(zero_copy_only=False).astype(np.int64))


def pose_stats(frames: pa.Table, split_table: pa.Table) -> dict[str, Any]:
    """Position statistics of the split's training images: mean centre, per-axis std and ``scale``, the
    RMS distance from the mean (one number, so normalising keeps distances isotropic)."""
    rows = select_split(frames, split_table, ["train"])
    if len(rows) == 0:
        raise LsiError("the split has no 'train' images: pose statistics need them")
    _, t = pose_arrays(frames.take(rows))
    mean = t.mean(axis=0)
    scale = float(np.sqrt(((t - mean) ** 2).sum(axis=1).mean()))
    return {"t_mean": mean.tolist(), "t_std": t.std(axis=0).tolist(), "scale": scale if scale > 0 else 1.0,
            "n_train": int(len(rows))}


def intrinsics_matrices(models: Sequence[str | None], params: Sequence[Sequence[float] | None]) -> np.ndarray:
    """(N, 3, 3) pinhole matrices from COLMAP camera models and params; NaN where unknown."""
    K = np.full((len(models), 3, 3), np.nan)
    for i, (m, p) in enumerate(zip(models, params, strict=True)):
        if p is None or m is None:
            continue
        if m in _ONE_FOCAL and len(p) >= 3:
            fx = fy = p[0]
            cx, cy = p[1], p[2]
        elif m in _TWO_FOCAL and len(p) >= 4:
            fx, fy, cx, cy = p[:4]
        else:
            continue
        K[i] = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    return K


class PoseDataset(torch.utils.data.Dataset):
    """Images and poses of ``split`` (a label or labels: 'train', 'test', 'val', 'buffer') of split
    ``split_name``. A label the split file does not use is an error, and so is an empty selection.

    ``decode_size``: shorter side the transforms will resize to; large JPEGs are decoded at the coarsest
    reduced scale that still covers it (None decodes full size). ``upright`` applies each frame's
    ``upright_quarter_turns``. ``use_cache`` reads ``lsi prepare``'s images when they exist for
    ``decode_size`` (already upright and at that size). ``ids`` restricts the items to those image ids.
    ``undistorted`` reads only ``lsi prepare --undistort``'s cache for ``decode_size`` (an image missing
    from it is an error) and hands out the pinhole intrinsics recorded there as ``K``.
    """

    def __init__(self, root: str | Path, split_name: str, split: str | Sequence[str] = "train",
                 transform: Callable[[torch.Tensor], Any] | None = None,
                 target_transform: Callable[[dict[str, Any]], Any] | None = None, *,
                 decode_size: int | None = 256, upright: bool = True, use_cache: bool = True,
                 ids: Sequence[str] | None = None, undistorted: bool = False) -> None:
        self.root = Path(root)
        ds = open_dataset(self.root)
        split_table, self.split_info = open_split(ds, split_name)
        self.split_name = split_name
        self.parts = (split,) if isinstance(split, str) else tuple(split)
        used = set(split_table.column("split").to_pylist())
        unknown = [p for p in self.parts if p not in used]
        if unknown:
            raise LsiError(f"split {split_name!r} has no {', '.join(map(repr, unknown))} images "
                           f"(its labels: {', '.join(sorted(used))})")
        self.stats = pose_stats(ds.frames, split_table)
        rows = select_split(ds.frames, split_table, self.parts)
        if ids is not None:
            wanted = pc.is_in(ds.frames.column("image_id").take(pa.array(rows)), value_set=pa.array(list(ids)))
            rows = rows[wanted.to_numpy(zero_copy_only=False)]
        if len(rows) == 0:
            raise LsiError(f"split {split_name!r}: no images left for {', '.join(self.parts)} with the given ids")
        self._init_rows(ds.frames.take(pa.array(rows, pa.int64())))
        self.transform, self.target_transform = transform, target_transform
        self.decode_size, self.upright, self.use_cache = decode_size, upright, use_cache
        self.undistorted = undistorted
        if undistorted:
            if decode_size is None or not use_cache:
                raise LsiError("undistorted=True reads the cache of 'lsi prepare --undistort': it needs a "
                               "decode_size and use_cache=True")
            self.K = cached_intrinsics(self.root, decode_size, self.image_ids)

    def _init_rows(self, frames: pa.Table) -> None:
        where = self.root / FRAMES
        self.image_ids = np.asarray(frames.column("image_id").to_pylist(), dtype=object)
        paths = frames.column("image_path").to_pylist()
        missing = [i for i, p in enumerate(paths) if p is None]
        if missing:
            raise LsiError(f"{where}: {len(missing)} of {len(paths)} selected frames have no image_path "
                           f"(a poses-only dataset?), e.g. {self.image_ids[missing[0]]!r}")
        self.image_paths = np.asarray([relative_inside(p, where, i) for p, i in
                                       zip(paths, self.image_ids, strict=True)], dtype=object)
        self.q, self.t = pose_arrays(frames)
        self.K = intrinsics_matrices(frames.column("camera_model").to_pylist(), frames.column("params").to_pylist())
        w = frames.column("width").to_numpy(zero_copy_only=False)
        h = frames.column("height").to_numpy(zero_copy_only=False)
        self.sizes = np.stack([np.nan_to_num(np.asarray(w, float), nan=-1),
                               np.nan_to_num(np.asarray(h, float), nan=-1)], 1).astype(np.int64)
        turns = frames.column("upright_quarter_turns").to_numpy(zero_copy_only=False)
        self.quarter_turns = np.nan_to_num(np.asarray(turns, float), nan=0).astype(np.int64)

    def __len__(self) -> int:
        return len(self.image_ids)

    def load_image(self, index: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB, upright if requested, at least ``decode_size`` on the shorter side."""
        k = int(self.quarter_turns[index]) if self.upright else 0
        if self.use_cache and self.decode_size is not None:
            cached = cached_path(self.root, self.decode_size, self.image_paths[index], self.undistorted)
            if cached.is_file():
                img = read_rgb(cached)  # stored upright: undo the turn if the caller wants stored pixels
                return img if self.upright else upright(img, -int(self.quarter_turns[index]))
            if self.undistorted:
                raise LsiError(f"{cached}: not in the undistorted cache; run 'lsi prepare {self.root} "
                               f"--size {self.decode_size} --undistort'")
        w, h = self.sizes[index]
        size = (int(w), int(h)) if w > 0 and h > 0 else None
        path = self.root / self.image_paths[index]
        if self.decode_size is None:
            return upright(read_rgb(path), k)
        return upright(read_rgb(path, self.decode_size, size), k)

    def target(self, index: int) -> dict[str, Any]:
        K = self.K[index]
        return {"t": torch.from_numpy(self.t[index].copy()), "q": torch.from_numpy(self.q[index].copy()),
                "K": torch.from_numpy(K.copy()), "has_K": bool(np.isfinite(K).all()),
                "image_id": str(self.image_ids[index]), "index": int(index)}

    def __getitem__(self, index: int) -> tuple[Any, Any]:
        img = torch.from_numpy(self.load_image(index)).permute(2, 0, 1).contiguous()
        target = self.target(index)
        if self.transform is not None:
            img = self.transform(img)
        if self.target_transform is not None:
            target = self.target_transform(target)
        return img, target


def mean_image(dataset: PoseDataset, size: int = 256, limit: int | None = None) -> torch.Tensor:
    """PoseNet's mean image: the per-pixel mean (float32 in [0, 1], (3, H, W)) of the images of
    ``dataset`` with the shorter side at ``size``; pass the *training* part. All must share one shape."""
    n = len(dataset) if limit is None else min(limit, len(dataset))
    if n == 0:
        raise LsiError("mean image of an empty dataset")
    total = torch.from_numpy(resize_short(dataset.load_image(0), size)).permute(2, 0, 1).to(torch.float64)
    for i in range(1, n):
        img = torch.from_numpy(resize_short(dataset.load_image(i), size)).permute(2, 0, 1)
        if img.shape != total.shape:
            raise LsiError(f"mean image: {dataset.image_ids[i]} is {tuple(img.shape[1:])} after resizing, "
                           f"others {tuple(total.shape[1:])}; a mean image needs one image shape")
        total += img
    return (total / (255.0 * n)).to(torch.float32)
