"""Fitting the regressor's head on cached backbone features: the configuration, the epoch loop with model
selection on a validation part, and the refit on every training image, which runs beside the selection in a
worker process where two cores are free.

Positions are regressed in normalised units, ``(t - t_mean) / scale`` with the training split's mean
centre and RMS spread (``dataset.pose_stats``), so ``beta`` in the loss weighs the quaternion error
against a position error measured in spreads of the training trajectory, whatever the site's size.
Each epoch every training image contributes one of its cached views (crops) chosen at random.
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch

from lsi_tools.core.errors import LsiError
from lsi_tools.torch.memory import reuse_freed_memory
from lsi_tools.torch.model import ModelConfig, build_model, pose_loss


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
    threads: int | None = 1       # torch threads while fitting the head (None: torch's default): one, as
    #                               the selection run and its refit train side by side in two processes
    #                               (two threads for one run gained 1.7x, two processes 2x; the LSTMs take
    #                               many tiny steps)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> TrainConfig:
        known = {f for f in TrainConfig.__dataclass_fields__}
        return TrainConfig(**{**{k: v for k, v in d.items() if k in known}, "model": ModelConfig(**d["model"])})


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
        loss = _epoch(self.model, self.opt, self.feats, self.t, self.q, self.cfg, self.gen)
        check_finite(self.model, loss, epoch)
        return loss


class TrainingDiverged(LsiError):
    pass


def check_finite(model: torch.nn.Module, loss: float, epoch: int) -> None:
    """A run whose loss or weights stopped being finite cannot recover (every later step is NaN too): stop
    it now, so no NaN model is saved and no more epochs are spent."""
    if math.isfinite(loss) and all(bool(torch.isfinite(p).all()) for p in model.parameters()):
        return
    what = f"loss {loss:.4g}, weights not finite" if math.isfinite(loss) else f"loss {loss}"
    raise TrainingDiverged(f"training diverged at epoch {epoch + 1} ({what}); try a smaller --lr")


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


def refit_beside(recv: Callable[[], tuple[int, bool, bool]], feats: np.ndarray, q: np.ndarray, t: np.ndarray,
                 stats: dict[str, Any], cfg: dict[str, Any]) -> dict[str, np.ndarray] | None:
    """The refit run of ``train_regressor`` (in a worker process), in step with the selection run.

    ``recv()`` gives the selection's verdict on each epoch in turn: (epoch, is it the best so far, does the run
    stop there). After each of its epochs the refit waits for that epoch's verdict and
    keeps its weights when it is the best. Verdicts are read as they come (a thread), so once the last one is
    in, the refit trains no epoch after the chosen one; it usually runs behind (it fits more images). The kept
    weights are those a refit of (best + 1) epochs run on its own ends with: the same seeds, rates and batches.
    """
    import queue
    import threading

    config = TrainConfig.from_dict(cfg)
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    inbox: queue.Queue[tuple[int, bool, bool] | BaseException] = queue.Queue()
    chosen: list[int] = []  # the final best epoch, once the selection has stopped

    gone: list[BaseException] = []  # the caller closed the pipe early: stop now, not after the queued verdicts

    def read() -> None:
        best = 0
        try:
            while True:
                v = recv()
                best = v[0] if v[1] else best
                if v[2]:
                    chosen.append(best)
                inbox.put(v)
                if v[2]:
                    return
        except BaseException as e:  # noqa: BLE001 - handed to the training loop, which raises it
            gone.append(e)
            inbox.put(e)

    threading.Thread(target=read, daemon=True).start()
    run = _Run(feats, q, t, stats, config)
    kept: dict[str, np.ndarray] | None = None
    with reuse_freed_memory():
        for epoch in range(config.epochs):
            if gone:
                raise gone[0]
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


class RefitBeside:
    """A refit (on all training images) running in a worker process beside the selection run."""

    def __init__(self, feats: np.ndarray, q: np.ndarray, t: np.ndarray, stats: dict[str, Any],
                 cfg: TrainConfig) -> None:
        from lsi_tools.torch.worker import Child

        # The child's thread count is the selection's (fit() leaves torch's own when cfg.threads is None): the
        # weights depend on it in the last bits.
        threads = cfg.threads if cfg.threads is not None else torch.get_num_threads()
        self.child = Child("lsi_tools.torch.fit:refit_beside", "refit", feats=feats, q=q, t=t, stats=stats,
                           cfg={**cfg.to_dict(), "threads": threads})

    def verdict(self, epoch: int, is_best: bool, stop: bool) -> None:
        if not self.child.alive():
            self.child.result()  # it died (killed, out of memory): say so now, not after the selection's epochs
        self.child.send((epoch, is_best, stop))

    def result(self, cfg: TrainConfig) -> torch.nn.Module:
        value = self.child.result()
        if value is None:
            raise LsiError("the refit run in a second process kept no epoch")
        model = build_model(cfg.model)
        model.load_state_dict({k: torch.from_numpy(v) for k, v in value.items()})
        return model.eval()

    def close(self) -> None:
        self.child.close()


__all__ = ["TrainConfig", "TrainingDiverged", "check_finite", "denormalise", "fit", "learning_rate", "normalise",
           "parallel_default", "predict",
           "refit_beside", "selection_score"]
