"""Training the reference regressor: features of a split's train images (cached), a validation part
carved from them by location (never from test), the fit and its refit (``torch.fit``), and the model file.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import torch

from lsi_tools.core.atomic import atomic_file
from lsi_tools.core.checked import open_dataset, open_split
from lsi_tools.core.errors import LsiError, OutputExistsError
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.torch.dataset import pose_stats, select_split
from lsi_tools.torch.features import BACKBONE, cached_features, load_backbone
from lsi_tools.torch.fit import (  # TrainConfig, fit, predict ... were defined here; importers keep working
    RefitBeside,
    TrainConfig,
    denormalise,
    fit,
    learning_rate,
    normalise,
    parallel_default,
    predict,
    refit_beside,
    selection_score,
)
from lsi_tools.torch.model import build_model

MODEL_FORMAT = "lsi-pose-regressor/1"


@dataclass
class TrainResult:
    model: torch.nn.Module
    meta: dict[str, Any]      # everything saved beside the weights (config, stats, history, selection)


def validation_mode(cfg_mode: str, split_params: dict[str, Any]) -> str:
    """'spatial' for a spatial split (validation must extrapolate as its test does), else 'random'
    (official and random splits test interpolation between training places)."""
    if cfg_mode in ("random", "spatial"):
        return cfg_mode
    if cfg_mode != "auto":
        raise LsiError(f"validation mode must be auto, random or spatial, got {cfg_mode!r}")
    return "spatial" if split_params.get("mode") == "spatial" else "random"


def carve_validation(frames: pa.Table, split_table: pa.Table, fraction: float, min_gap: float, seed: int,
                     region_size: float | None = None, mode: str = "spatial") -> tuple[np.ndarray, np.ndarray]:
    """(fit ids, validation ids) from the split's train images, by whole locations.

    ``spatial``: a spatial split of the training locations (whole regions of ``region_size`` metres,
    locations within ``min_gap`` of validation dropped), so selection sees held-out places the way a spatial
    test does. ``random``: a seeded random share of the training locations (``min_gap`` unused), matching a
    split whose test locations are interleaved with the training ones."""
    from lsi_tools.split import random_split, spatial_split

    if not 0.0 < fraction < 1.0:
        raise LsiError(f"--val-fraction must be between 0 and 1 (exclusive), got {fraction:g}")
    rows = select_split(frames, split_table, ["train"])
    sub = frames.take(pa.array(rows))
    if mode == "random":
        res = random_split(sub, fraction, seed, keep_ceiling=True)
    else:
        res = spatial_split(sub, fraction, min_gap, seed, region_size=region_size, keep_ceiling=True)
    fit, val = res.image_ids[res.labels == "train"], res.image_ids[res.labels == "test"]
    if len(fit) == 0 or len(val) == 0:
        raise LsiError(f"carving a validation part ({fraction:g} of {len(rows)} training images, {mode}, min gap "
                       f"{min_gap:g} m) left {len(fit)} to fit and {len(val)} to validate: need both")
    return fit, val


def _mean_pose_reference(q_fit: np.ndarray, t_fit: np.ndarray, cam_fit: np.ndarray, q_val: np.ndarray,
                         t_val: np.ndarray, cam_val: np.ndarray) -> tuple[float, float] | None:
    """Median position and rotation error of the fit part's mean pose on the validation images."""
    from lsi_tools.core.metrics import pose_errors, summarise_errors
    from lsi_tools.split.leakage import mean_pose

    mq, mt, ok = mean_pose(q_fit, t_fit, cam_fit, cam_val)
    if not ok.any():
        return None
    s = summarise_errors(*pose_errors(mq[ok], mt[ok], q_val[ok], t_val[ok]))
    return float(s["median_position_m"]), float(s["median_rotation_deg"])


def train_regressor(root: str | Path, split_name: str, cfg: TrainConfig = TrainConfig(),  # noqa: B008 (frozen)
                    backbone: Callable[[], torch.nn.Module] = load_backbone,
                    on_image: Callable[[int], None] | None = None,
                    on_epoch: Callable[[int, dict[str, Any]], None] | None = None,
                    parallel: bool | None = None) -> TrainResult:
    """Features of the split's train images (cached), a validation part carved from them, and training.
    ``parallel``: run the refit beside the selection run in a second process (default: with two cores)."""
    t0 = time.perf_counter()
    root = Path(root)
    ds = open_dataset(root)
    split_table, info = open_split(ds, split_name)
    stats = pose_stats(ds.frames, split_table)
    params = info.get("params", {})
    mode = validation_mode(cfg.val_mode, params)
    gap = cfg.val_min_gap if cfg.val_min_gap is not None else float(params.get("min_gap_m", 0.0))
    region = cfg.val_region_size if cfg.val_region_size is not None else params.get("region_size_m")
    fit_ids, val_ids = carve_validation(ds.frames, split_table, cfg.val_fraction, gap, cfg.seed, region, mode)
    ids, feats = cached_features(root, split_name, ["train"], cfg.views, cfg.size, cfg.crop, cfg.seed,
                                 backbone, cfg.workers, on_image)
    t1 = time.perf_counter()
    pos = {k: i for i, k in enumerate(ids.tolist())}
    fi = np.asarray([pos[k] for k in fit_ids.tolist()])
    vi = np.asarray([pos[k] for k in val_ids.tolist()])
    rows = select_split(ds.frames, split_table, ["train"])
    sub = ds.frames.take(pa.array(rows))
    q_all, t_all = pose_arrays(sub)  # same order as ids (frames order)
    cam = column_array(sub, "camera_id")
    ref = _mean_pose_reference(q_all[fi], t_all[fi], cam[fi], q_all[vi], t_all[vi], cam[vi])
    # The refit (the chosen epoch count, on every training image: validation and gap ones included) runs in
    # a second process beside the selection run where two cores are free, else after it; the weights are equal.
    beside = RefitBeside(feats, q_all, t_all, stats, cfg) if cfg.refit and (
        parallel if parallel is not None else parallel_default()) else None
    try:
        model, hist = fit(feats[fi], q_all[fi], t_all[fi], feats[vi, 0], q_all[vi], t_all[vi], stats, cfg,
                          on_epoch, val_ref=ref, on_verdict=beside.verdict if beside else None)
        t2 = time.perf_counter()
        refit_epochs = None
        if cfg.refit:
            refit_epochs = hist["best_epoch"] + 1
            if beside is not None:
                model = beside.result(cfg)
            else:
                model, _ = fit(feats, q_all, t_all, None, None, None, stats, cfg, epochs=refit_epochs)
    finally:
        if beside is not None:
            beside.close()
    t3 = time.perf_counter()
    # Every image the model saw (fit and validation): evaluate refuses a test set that shares any of them.
    meta = {"format": MODEL_FORMAT, "backbone": BACKBONE, "split": split_name, "config": cfg.to_dict(),
            "train_image_ids": [str(i) for i in ids.tolist()],
            "stats": stats, "n_fit": int(len(fi)), "n_val": int(len(vi)), "val_mode": mode, "val_min_gap_m": gap,
            "val_region_size_m": region, "val_reference_mean_pose": ref, "refit_epochs": refit_epochs,
            "n_refit": int(len(ids)) if refit_epochs else 0,
            "refit_beside": beside is not None, **hist,
            "seconds": {"features": t1 - t0, "training": t2 - t1, "refit": t3 - t2, "total": t3 - t0}}
    return TrainResult(model, meta)


def save_model(path: str | Path, result: TrainResult, overwrite: bool = False) -> Path:
    """Weights plus metadata in one torch file, written atomically; refuses to replace unless asked."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputExistsError(path)
    with atomic_file(path, overwrite=overwrite, lock=True) as tmp:
        try:
            torch.save({"meta": result.meta, "state_dict": result.model.state_dict()}, tmp)
        except RuntimeError as e:  # torch reports a short write (disk full) as RuntimeError, not OSError
            why = " ".join(str(e).split())[:120]
            raise LsiError(f"{path}: could not write the model ({why}); is the disk full?") from None
    return path


def load_model(path: str | Path) -> TrainResult:
    """A model file, checked as data (``torch.model_file``) before anything of it is used."""
    from lsi_tools.torch.model_file import read_model_file

    meta, cfg, state = read_model_file(path, MODEL_FORMAT)
    model = build_model(cfg.model)
    model.load_state_dict(state)
    model.eval()
    return TrainResult(model, meta)


__all__ = ["TrainConfig", "TrainResult", "carve_validation", "denormalise", "fit", "learning_rate", "load_model",
           "normalise", "parallel_default", "predict", "refit_beside", "save_model", "selection_score",
           "train_regressor", "validation_mode"]
