"""Training the reference regressor on cached backbone features, with model selection on a validation
part carved from the *training* split by location (never on test).

Positions are regressed in normalised units, ``(t - t_mean) / scale`` with the training split's mean
centre and RMS spread (``dataset.pose_stats``), so ``beta`` in the loss weighs the quaternion error
against a position error measured in spreads of the training trajectory, whatever the site's size.
Each epoch every training image contributes one of its cached views (crops) chosen at random.
"""

from __future__ import annotations

import copy
import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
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
from lsi_tools.torch.memory import reuse_freed_memory
from lsi_tools.torch.model import ModelConfig, build_model, pose_loss

MODEL_FORMAT = "lsi-pose-regressor/1"


@dataclass(frozen=True)
class TrainConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    epochs: int = 100             # at most: patience usually stops the selection run earlier
    batch_size: int = 32
    lr: float = 3e-3
    weight_decay: float = 1e-4
    beta: float = 0.3             # weight of the quaternion term (positions are normalised, see above)
    val_fraction: float = 0.15    # share of training locations held out for model selection
    val_min_gap: float | None = None  # metres between fit and validation locations (default: the split's)
    val_region_size: float | None = None  # size of the validation regions (default: the split's region size)
    val_mode: str = "auto"        # how validation is carved: 'random' or 'spatial'; auto: like the split
    refit: bool = True            # after selection, train again on ALL training images for the chosen epochs
    patience: int | None = 15     # stop selecting after this many epochs without a better validation score
    schedule: str = "cosine"      # learning rate per epoch: 'constant', or 'cosine' from lr to 0 over `epochs`
    views: int = 4                # cached crops per training image (view 0 = centre)
    size: int = 256
    crop: int = 224
    seed: int = 0
    workers: int = 0              # DataLoader workers for feature extraction
    threads: int | None = 1       # torch threads while fitting the head (None: torch's default); the
    #                               LSTMs take many tiny steps, where thread synchronisation costs more than
    #                               it gains on a few (shared) cores

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> TrainConfig:
        known = {f for f in TrainConfig.__dataclass_fields__}
        return TrainConfig(**{**{k: v for k, v in d.items() if k in known}, "model": ModelConfig(**d["model"])})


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


def normalise(t: np.ndarray, stats: dict[str, Any]) -> np.ndarray:
    return (t - np.asarray(stats["t_mean"])) / stats["scale"]


def denormalise(t: np.ndarray, stats: dict[str, Any]) -> np.ndarray:
    return t * stats["scale"] + np.asarray(stats["t_mean"])


def predict(model: torch.nn.Module, feats: np.ndarray, stats: dict[str, Any], batch: int = 256
            ) -> tuple[np.ndarray, np.ndarray]:
    """(q (N, 4) unit w >= 0, t (N, 3) metres) float64 world_from_cam for (N, 1280) features."""
    from lsi_tools.core.geometry import quat_canonical

    model.eval()
    ts, qs = [], []
    with torch.inference_mode():
        for i in range(0, len(feats), batch):
            t, q = model(torch.from_numpy(np.ascontiguousarray(feats[i:i + batch], np.float32)))
            ts.append(t.double().numpy())
            qs.append(q.double().numpy())
    t = np.concatenate(ts) if ts else np.zeros((0, 3))
    q = np.concatenate(qs) if qs else np.zeros((0, 4))
    q = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
    return quat_canonical(q), denormalise(t, stats)


def _validate(model: torch.nn.Module, feats: np.ndarray, q: np.ndarray, t: np.ndarray,
              stats: dict[str, Any]) -> dict[str, Any]:
    from lsi_tools.core.metrics import pose_errors, summarise_errors

    q_hat, t_hat = predict(model, feats, stats)
    return summarise_errors(*pose_errors(q_hat, t_hat, q, t))


def _epoch(model: torch.nn.Module, opt: torch.optim.Optimizer, feats: torch.Tensor, t: torch.Tensor,
           q: torch.Tensor, cfg: TrainConfig, gen: torch.Generator) -> float:
    model.train()
    order = torch.randperm(len(feats), generator=gen)
    view = torch.randint(0, feats.shape[1], (len(feats),), generator=gen)
    total = 0.0
    for i in range(0, len(order), cfg.batch_size):
        idx = order[i:i + cfg.batch_size]
        t_hat, q_hat = model(feats[idx, view[idx]])
        loss = pose_loss(t_hat, q_hat, t[idx], q[idx], cfg.beta)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        total += float(loss.detach()) * len(idx)
    return total / max(1, len(order))


def learning_rate(cfg: TrainConfig, epoch: int) -> float:
    """The rate of ``epoch`` (counted from 0): constant, or a half cosine from ``lr`` down to 0 at ``epochs``."""
    if cfg.schedule == "constant":
        return cfg.lr
    if cfg.schedule == "cosine":
        return cfg.lr * 0.5 * (1.0 + math.cos(math.pi * epoch / max(1, cfg.epochs)))
    raise LsiError(f"unknown learning-rate schedule {cfg.schedule!r} (expected constant or cosine)")


def selection_score(val: dict[str, Any], ref: tuple[float, float] | None) -> float:
    """One number for choosing the epoch from position AND rotation: each validation median divided by that
    of a reference (the mean-pose baseline on the same images), summed; without a reference, metres plus
    degrees / 10."""
    pos, rot = val["median_position_m"], val["median_rotation_deg"]
    if pos is None or rot is None:
        return float("inf")
    if ref is None or not (ref[0] > 0 and ref[1] > 0):
        return float(pos + rot / 10.0)
    return float(pos / ref[0] + rot / ref[1])


def fit(feats: np.ndarray, q: np.ndarray, t: np.ndarray, val_feats: np.ndarray | None, val_q: np.ndarray | None,
        val_t: np.ndarray | None, stats: dict[str, Any], cfg: TrainConfig,
        on_epoch: Callable[[int, dict[str, Any]], None] | None = None, *, epochs: int | None = None,
        val_ref: tuple[float, float] | None = None,
        on_verdict: Callable[[int, bool, bool], None] | None = None) -> tuple[torch.nn.Module, dict[str, Any]]:
    """Adam on (N, views, D) features for ``epochs`` (default cfg.epochs). With validation data, keeps the
    epoch with the best ``selection_score`` (position and rotation); without, returns the last epoch.
    ``on_verdict(epoch, is_best, stop)`` hears after every epoch whether it is the best so far and whether the
    run stops there (a refit running beside it keeps its state of that epoch). Returns the model and the
    training history."""
    before = torch.get_num_threads()
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    try:
        with reuse_freed_memory():
            return _fit(feats, q, t, val_feats, val_q, val_t, stats, cfg, on_epoch, epochs or cfg.epochs, val_ref,
                        on_verdict)
    finally:
        torch.set_num_threads(before)


class _Run:
    """One training run advanced epoch by epoch. Its model's initial weights and its dropout masks come from
    torch's global generator (seeded here) and its batch order from its own, so two runs in one process
    must not be interleaved; a refit beside a selection run lives in a process of its own."""

    def __init__(self, feats: np.ndarray, q: np.ndarray, t: np.ndarray, stats: dict[str, Any],
                 cfg: TrainConfig) -> None:
        torch.manual_seed(cfg.seed)
        self.cfg = cfg
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.model = build_model(cfg.model)
        # The fused (one kernel for all parameters) Adam: 1.6x faster steps of this small head on one CPU thread.
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
        self.feats = torch.from_numpy(np.ascontiguousarray(feats, np.float32))
        self.t = torch.from_numpy(normalise(t, stats).astype(np.float32))
        self.q = torch.from_numpy(q.astype(np.float32))

    def epoch(self, epoch: int) -> float:
        for group in self.opt.param_groups:  # the schedule runs over cfg.epochs, so a refit for fewer epochs
            group["lr"] = learning_rate(self.cfg, epoch)  # sees exactly the rates the selection run saw
        return _epoch(self.model, self.opt, self.feats, self.t, self.q, self.cfg, self.gen)


def _fit(feats: np.ndarray, q: np.ndarray, t: np.ndarray, val_feats: np.ndarray | None, val_q: np.ndarray | None,
         val_t: np.ndarray | None, stats: dict[str, Any], cfg: TrainConfig,
         on_epoch: Callable[[int, dict[str, Any]], None] | None, epochs: int,
         val_ref: tuple[float, float] | None,
         on_verdict: Callable[[int, bool, bool], None] | None = None) -> tuple[torch.nn.Module, dict[str, Any]]:
    run = _Run(feats, q, t, stats, cfg)
    model = run.model
    history, best, best_key, best_state = [], epochs - 1 if val_feats is None else 0, np.inf, None
    for epoch in range(epochs):
        loss = run.epoch(epoch)
        row: dict[str, Any] = {"epoch": epoch, "loss": loss}
        if val_feats is not None:
            val = _validate(model, val_feats, val_q, val_t, stats)  # type: ignore[arg-type]
            key = selection_score(val, val_ref)
            row.update(val_median_position_m=val["median_position_m"],
                       val_median_rotation_deg=val["median_rotation_deg"], val_score=key)
            if key < best_key:
                best, best_key, best_state = epoch, key, copy.deepcopy(model.state_dict())
        history.append(row)
        if on_epoch is not None:
            on_epoch(epoch, row)
        # no better validation score for `patience` epochs: later ones are not chosen either
        stop = (epoch == epochs - 1 or (val_feats is not None and cfg.patience is not None
                                         and epoch - best >= cfg.patience))
        if on_verdict is not None:
            on_verdict(epoch, epoch == best, stop)
        if stop:
            break
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    out: dict[str, Any] = {"history": history, "best_epoch": best}
    if val_feats is not None:
        out["val"] = _validate(model, val_feats, val_q, val_t, stats)  # type: ignore[arg-type]
    return model, out


def refit_beside(recv: Callable[[], tuple[int, bool, bool, int]], feats: np.ndarray, q: np.ndarray, t: np.ndarray,
                 stats: dict[str, Any], cfg: dict[str, Any]) -> dict[str, np.ndarray] | None:
    """The refit run of ``train_regressor`` (in a worker process), in step with the selection run.

    ``recv()`` gives the selection's verdict on each epoch in turn: (epoch, is it the best so far, does the run
    stop there, the best epoch so far). After each of its epochs the refit waits for that epoch's verdict and
    keeps its weights when it is the best. Verdicts are read as they come (a thread), so once the last one is
    in, the refit trains no epoch after the chosen one; it usually runs behind (it fits more images). The kept
    weights are those a refit of (best + 1) epochs run on its own ends with: the same seeds, rates and batches.
    """
    import queue
    import threading

    config = TrainConfig.from_dict(cfg)
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    inbox: queue.Queue[tuple[int, bool, bool, int] | BaseException] = queue.Queue()
    chosen: list[int] = []  # the final best epoch, once the selection has stopped

    def read() -> None:
        try:
            while True:
                v = recv()
                if v[2]:
                    chosen.append(v[3])
                inbox.put(v)
                if v[2]:
                    return
        except BaseException as e:  # noqa: BLE001 - handed to the training loop, which raises it
            inbox.put(e)

    threading.Thread(target=read, daemon=True).start()
    run = _Run(feats, q, t, stats, config)
    kept: dict[str, np.ndarray] | None = None
    with reuse_freed_memory():
        for epoch in range(config.epochs):
            if chosen and epoch > chosen[0]:
                break  # the chosen epoch's weights are kept already; later epochs cannot matter
            run.epoch(epoch)
            v = inbox.get()
            if isinstance(v, BaseException):
                raise v
            if v[0] != epoch:
                raise LsiError(f"refit: verdict for epoch {v[0]} while at epoch {epoch}")
            if v[1]:
                kept = {k: w.detach().numpy().copy() for k, w in run.model.state_dict().items()}
            if v[2]:
                break
    return kept


def parallel_default() -> bool:
    """Whether a refit runs beside its selection run: when this process may use two cores or more."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return cores >= 2


class _Beside:
    """A refit (on all training images) running in a worker process beside the selection run."""

    def __init__(self, feats: np.ndarray, q: np.ndarray, t: np.ndarray, stats: dict[str, Any],
                 cfg: TrainConfig) -> None:
        from lsi_tools.torch.worker import Child

        self.child = Child("refit", feats=feats, q=q, t=t, stats=stats, cfg=cfg.to_dict())
        self.best = 0

    def verdict(self, epoch: int, is_best: bool, stop: bool) -> None:
        if is_best:
            self.best = epoch
        self.child.send((epoch, is_best, stop, self.best))

    def result(self, cfg: TrainConfig) -> torch.nn.Module:
        value = self.child.result()
        if value is None:
            raise LsiError("the refit run in a second process kept no epoch")
        model = build_model(cfg.model)
        model.load_state_dict({k: torch.from_numpy(v) for k, v in value.items()})
        return model.eval()

    def close(self) -> None:
        self.child.close()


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


def train_regressor(root: str | Path, split_name: str, cfg: TrainConfig = TrainConfig(),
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
    beside = _Beside(feats, q_all, t_all, stats, cfg) if cfg.refit and (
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
    path = Path(path)
    if not path.is_file():
        raise LsiError(f"{path}: no such model file (make one with 'lsi train')")
    try:
        with warnings.catch_warnings():  # torch warns about foreign files; the error below says it once
            warnings.simplefilter("ignore")
            blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds for a file that is not one of its own
        raise LsiError(f"{path}: not a model written by 'lsi train' ({type(e).__name__})") from None
    meta = blob.get("meta", {}) if isinstance(blob, dict) else {}
    if meta.get("format") != MODEL_FORMAT:
        raise LsiError(f"{path}: expected a model of format {MODEL_FORMAT}, found {meta.get('format')!r}")
    cfg = TrainConfig.from_dict(meta["config"])
    model = build_model(cfg.model)
    model.load_state_dict(blob["state_dict"])
    model.eval()
    return TrainResult(model, meta)


__all__ = ["TrainConfig", "TrainResult", "carve_validation", "fit", "load_model", "predict", "refit_beside",
           "save_model", "selection_score", "train_regressor", "validation_mode"]
