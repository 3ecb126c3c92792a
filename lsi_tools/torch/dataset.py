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

from lsi_tools.core.checked import open_dataset, open_split_rows, select_split
from lsi_tools.core.columns import StringColumn
from lsi_tools.core.errors import LsiError, UsageError
from lsi_tools.core.io import FRAMES
from lsi_tools.core.schema import centre_array
from lsi_tools.torch.decode import read_rgb, resize_short, upright
from lsi_tools.torch.prepare import cached_intrinsics, cached_path, relative_inside

# Camera models whose params start (f, cx, cy) and those that start (fx, fy, cx, cy), as COLMAP orders them.
_ONE_FOCAL = {"SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE"}
_TWO_FOCAL = {"PINHOLE", "OPENCV", "OPENCV_FISHEYE", "FULL_OPENCV", "FOV", "THIN_PRISM_FISHEYE"}


# The frame columns a PoseDataset reads (open_dataset(columns=...) checks exactly these).
DATASET_COLUMNS = ("image_id", "image_path", "world_from_cam_q", "world_from_cam_t", "camera_model", "params",
                   "width", "height", "upright_quarter_turns")


def _labelled(split_table: pa.Table, parts: Sequence[str]) -> np.ndarray:
    return np.asarray(pc.is_in(split_table.column("split"), value_set=pa.array(list(parts))
                               ).to_numpy(zero_copy_only=False), dtype=bool)


def _stats(t: np.ndarray) -> dict[str, Any]:
    if len(t) == 0:
        raise LsiError("the split has no 'train' images: pose statistics need them")
    mean = t.mean(axis=0)
    scale = float(np.sqrt(((t - mean) ** 2).sum(axis=1).mean()))
    return {"t_mean": mean.tolist(), "t_std": t.std(axis=0).tolist(), "scale": scale if scale > 0 else 1.0,
            "n_train": int(len(t))}


def pose_stats(frames: pa.Table, split_table: pa.Table) -> dict[str, Any]:
    """Position statistics of the split's training images: mean centre, per-axis std and ``scale``, the
    RMS distance from the mean (one number, so normalising keeps distances isotropic)."""
    return _stats(centre_array(frames)[select_split(frames, split_table, ["train"])])


def pinhole_params(frames: pa.Table) -> np.ndarray:
    """(N, 4) float64 (fx, fy, cx, cy) of every row from its COLMAP camera model and params; NaN where the
    model is unknown, missing or not one whose params start with the focal length(s) and principal point."""
    out = np.full((frames.num_rows, 4), np.nan)
    models = pc.dictionary_encode(frames.column("camera_model")).combine_chunks()
    params = frames.column("params").combine_chunks()
    if not len(models):
        return out
    code = pc.fill_null(models.indices, -1).to_numpy(zero_copy_only=False)
    lens = pc.fill_null(pc.list_value_length(params), 0).to_numpy(zero_copy_only=False)
    starts = pc.fill_null(params.offsets.slice(0, len(params)), 0).to_numpy(zero_copy_only=False)
    flat = np.asarray(params.values.to_numpy(zero_copy_only=False), dtype=np.float64)
    for k, name in enumerate(models.dictionary.to_pylist()):
        pick = [0, 0, 1, 2] if name in _ONE_FOCAL else [0, 1, 2, 3] if name in _TWO_FOCAL else None
        need = 3 if name in _ONE_FOCAL else 4
        rows = np.flatnonzero((code == k) & (lens >= need)) if pick is not None else np.zeros(0, np.int64)
        if len(rows):
            out[rows] = flat[starts[rows, None] + np.asarray(pick)[None, :]]
    return out


def intrinsics_matrices(models: Sequence[str | None], params: Sequence[Sequence[float] | None]) -> np.ndarray:
    """(N, 3, 3) pinhole matrices from COLMAP camera models and params; NaN where unknown."""
    table = pa.table({"camera_model": pa.array(list(models), pa.string()),
                      "params": pa.array(list(params), pa.list_(pa.float64()))})
    return _matrices(pinhole_params(table))


def _matrices(f: np.ndarray) -> np.ndarray:
    K = np.zeros((len(f), 3, 3))
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = f[:, 0], f[:, 1], f[:, 2], f[:, 3], 1.0
    K[~np.isfinite(f).all(1)] = np.nan
    return K


def shard(rows: np.ndarray, rank: int | None, world_size: int | None) -> np.ndarray:
    """The share of ``rows`` that ``DistributedSampler(shuffle=False)`` gives ``rank`` of ``world_size``: the
    rows padded cyclically to a multiple of world_size, then every world_size-th from ``rank``."""
    if rank is None and world_size is None:
        return rows
    if rank is None or world_size is None or world_size < 1 or not 0 <= rank < world_size:
        raise UsageError(f"rank {rank} of world_size {world_size}: give both, with 0 <= rank < world_size")
    total = -(-len(rows) // world_size) * world_size
    return np.resize(rows, total)[rank::world_size]


class PoseDataset(torch.utils.data.Dataset):
    """Images and poses of ``split`` (a label or labels: 'train', 'test', 'val', 'buffer') of split
    ``split_name``. A label the split file does not use is an error, and so is an empty selection.

    ``decode_size``: shorter side the transforms will resize to; large JPEGs are decoded at the coarsest
    reduced scale that still covers it (None decodes full size). ``upright`` applies each frame's
    ``upright_quarter_turns``. ``use_cache`` reads ``lsi prepare``'s images when they exist for
    ``decode_size`` (already upright and at that size). ``ids`` restricts the items to those image ids.
    ``undistorted`` reads only ``lsi prepare --undistort``'s cache for ``decode_size`` (an image missing
    from it is an error) and hands out the pinhole intrinsics recorded there as ``K``.

    ``rank``/``world_size``: keep only this rank's share of the items, the one ``DistributedSampler(
    shuffle=False)`` would give it (padded the same way, so every rank has the same length); shuffle it
    with an ordinary sampler. ``stats`` still come from the whole split.

    Everything per item is held in numpy or Arrow arrays (ids and paths as ``StringColumn``); only the
    columns in ``DATASET_COLUMNS`` are read.
    """

    def __init__(self, root: str | Path, split_name: str, split: str | Sequence[str] = "train",
                 transform: Callable[[torch.Tensor], Any] | None = None,
                 target_transform: Callable[[dict[str, Any]], Any] | None = None, *,
                 decode_size: int | None = 256, upright: bool = True, use_cache: bool = True,
                 ids: Sequence[str] | None = None, rank: int | None = None, world_size: int | None = None,
                 undistorted: bool = False) -> None:
        self.root = Path(root)
        ds = open_dataset(self.root, DATASET_COLUMNS)
        split_table, self.split_info, at = open_split_rows(ds, split_name)
        self.split_name = split_name
        self.parts = (split,) if isinstance(split, str) else tuple(split)
        used = set(pc.unique(split_table.column("split")).to_pylist())
        unknown = [p for p in self.parts if p not in used]
        if unknown:
            raise LsiError(f"split {split_name!r} has no {', '.join(map(repr, unknown))} images "
                           f"(its labels: {', '.join(sorted(used))})")
        self.stats = _stats(centre_array(ds.frames)[at[_labelled(split_table, ["train"])]])
        rows = np.sort(at[_labelled(split_table, self.parts)])
        del at, split_table
        if ids is not None:
            wanted = pc.is_in(ds.frames.column("image_id").take(pa.array(rows)), value_set=pa.array(list(ids)))
            rows = rows[wanted.to_numpy(zero_copy_only=False)]
        if len(rows) == 0:
            raise LsiError(f"split {split_name!r}: no images left for {', '.join(self.parts)} with the given ids")
        columns = {name: ds.frames.column(name) for name in DATASET_COLUMNS}
        del ds  # from here on each column is freed as soon as its rows are taken
        self._init_rows(columns, shard(rows, rank, world_size))
        pa.default_memory_pool().release_unused()  # hand the reading's freed buffers back: a rank lives long
        self.transform, self.target_transform = transform, target_transform
        self.decode_size, self.upright, self.use_cache = decode_size, upright, use_cache
        self.undistorted = undistorted
        if undistorted:
            if decode_size is None or not use_cache:
                raise LsiError("undistorted=True reads the cache of 'lsi prepare --undistort': it needs a "
                               "decode_size and use_cache=True")
            K = cached_intrinsics(self.root, decode_size, self.image_ids.arrow())
            self.pinhole = np.stack([K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2]], axis=1)

    def _init_rows(self, columns: dict[str, pa.ChunkedArray], rows: np.ndarray) -> None:
        """Take ``rows`` of each column into the item arrays, dropping each source column once taken."""
        where = self.root / FRAMES
        take = pa.array(rows, pa.int64())

        def taken(name: str) -> pa.Array:
            return columns.pop(name).take(take).combine_chunks()

        self.image_ids = StringColumn(taken("image_id"))
        paths = taken("image_path")
        if paths.null_count:
            first = int(np.flatnonzero(paths.is_null().to_numpy(zero_copy_only=False))[0])
            raise LsiError(f"{where}: {paths.null_count} of {len(paths)} selected frames have no image_path "
                           f"(a poses-only dataset?), e.g. {self.image_ids[first]!r}")
        self.image_paths = StringColumn(paths)  # checked inside the folder by open_dataset; normalised per item
        self.q = np.asarray(taken("world_from_cam_q").flatten().to_numpy(zero_copy_only=False)).reshape(-1, 4)
        self.t = np.asarray(taken("world_from_cam_t").flatten().to_numpy(zero_copy_only=False)).reshape(-1, 3)
        self.pinhole = pinhole_params(pa.table({"camera_model": taken("camera_model"), "params": taken("params")}))
        w = taken("width").to_numpy(zero_copy_only=False)
        h = taken("height").to_numpy(zero_copy_only=False)
        self.sizes = np.stack([np.nan_to_num(np.asarray(w, float), nan=-1),
                               np.nan_to_num(np.asarray(h, float), nan=-1)], 1).astype(np.int32)
        turns = taken("upright_quarter_turns")
        self.quarter_turns = np.asarray(pc.fill_null(turns, 0).to_numpy(zero_copy_only=False), np.int8)

    @property
    def K(self) -> np.ndarray:
        """(N, 3, 3) pinhole matrices of every item (built on each access; ``target`` builds one)."""
        return _matrices(self.pinhole)

    def __len__(self) -> int:
        return len(self.image_ids)

    def image_path(self, index: int) -> str:
        """The item's image path relative to the dataset folder, normalised."""
        return relative_inside(self.image_paths[index], self.root / FRAMES, self.image_ids[index])

    def load_image(self, index: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB, upright if requested, at least ``decode_size`` on the shorter side."""
        k = int(self.quarter_turns[index]) if self.upright else 0
        rel = self.image_path(index)
        if self.use_cache and self.decode_size is not None:
            cached = cached_path(self.root, self.decode_size, rel, self.undistorted)
            if cached.is_file():
                img = read_rgb(cached)  # stored upright: undo the turn if the caller wants stored pixels
                return img if self.upright else upright(img, -int(self.quarter_turns[index]))
            if self.undistorted:
                raise LsiError(f"{cached}: not in the undistorted cache; run 'lsi prepare {self.root} "
                               f"--size {self.decode_size} --undistort'")
        w, h = self.sizes[index]
        size = (int(w), int(h)) if w > 0 and h > 0 else None
        path = self.root / rel
        if self.decode_size is None:
            return upright(read_rgb(path), k)
        return upright(read_rgb(path, self.decode_size, size), k)

    def target(self, index: int) -> dict[str, Any]:
        K = _matrices(self.pinhole[index:index + 1])[0]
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
