"""Evaluating a trained regressor on the split's test images, beside the baselines, in one table:

- **retrieval**: the training image whose backbone feature (centre crop) has the largest cosine
  similarity with the test image's, its pose copied (what regressors were shown to approximate);
- **structure (sift)**: SIFT matches against a model triangulated from the training images with their known
  poses, then absolute pose (``lsi_tools.localize``, the [colmap] extra); images it cannot place count as
  failures (infinite errors), and the share it places is reported;
- **pose oracle** and **mean pose**: the validation report's image-free baselines (``lsi_tools.split.leakage``).

Nothing but the scoring reads a test pose: every method sees the training poses and the test images only,
except the pose oracle, which by definition is told where the test camera stood (it bounds what copying the
nearest training pose could achieve; it is never a method a user could run).
Errors follow FORMATS.md (Evaluation conventions); ``summarise`` counts an image a method could not place as
infinitely wrong (medians and threshold shares over ALL test images; means over the placed ones).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import torch
from scipy.spatial import cKDTree

from lsi_tools.core.atomic import atomic_file
from lsi_tools.core.checked import open_dataset, open_split
from lsi_tools.core.errors import LsiError
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.torch.dataset import select_split
from lsi_tools.torch.features import FEATURE_DIM, cached_features, load_backbone
from lsi_tools.torch.train import TrainConfig, load_model, predict

METHODS = ("regressor", "retrieval", "sift", "oracle", "mean")
STRUCTURE = "structure (sift)"
HALF_TURN_DEG = 150.0


def retrieve(train_feats: np.ndarray, query_feats: np.ndarray, chunk: int = 1024, k: int = 1) -> np.ndarray:
    """Index of the training feature(s) with the largest cosine similarity for each query feature:
    (N,) for k == 1, else (N, k) best first."""
    def unit(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, np.float64)
        return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)

    a, b = unit(train_feats), unit(query_feats)
    k = min(k, len(a))
    out = np.empty((len(b), k), dtype=np.int64)
    for i in range(0, len(b), chunk):
        sim = b[i:i + chunk] @ a.T
        top = np.argpartition(-sim, k - 1, axis=1)[:, :k] if k < len(a) else np.tile(np.arange(len(a)), (len(sim), 1))
        order = np.argsort(-np.take_along_axis(sim, top, axis=1), axis=1, kind="stable")
        out[i:i + chunk] = np.take_along_axis(top, order, axis=1)
    return out[:, 0] if k == 1 else out


def summarise(pos: np.ndarray, rot: np.ndarray, ok: np.ndarray) -> dict[str, Any]:
    """``core.metrics.summarise_errors`` with the images a method did not place counted as infinitely wrong:
    medians and threshold shares over all images (None when more than half are failures), means over the
    placed ones; plus ``n_placed`` and ``placed_share``."""
    from lsi_tools.core.metrics import summarise_errors

    n = len(ok)
    p = np.where(ok, pos, np.inf)
    r = np.where(ok, rot, np.inf)
    s = summarise_errors(p, r)
    placed = summarise_errors(pos[ok], rot[ok])
    for key in ("median_position_m", "median_rotation_deg"):
        if s[key] is not None and not np.isfinite(s[key]):
            s[key] = None
    s["mean_position_m"], s["mean_rotation_deg"] = placed["mean_position_m"], placed["mean_rotation_deg"]
    s["n_placed"] = int(ok.sum())
    s["placed_share"] = float(ok.mean()) if n else None
    return s


def _baselines(frames: pa.Table, rows_tr: np.ndarray, rows_te: np.ndarray
               ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per test image (q, t, placed, source training index) of the pose oracle and the mean pose."""
    from lsi_tools.split import locations
    from lsi_tools.split.leakage import mean_pose, pose_oracle

    q, t = pose_arrays(frames)
    cam = column_array(frames, "camera_id")
    loc = locations(frames)
    centre = loc.centre[loc.row_loc]
    o = pose_oracle(cam[rows_tr], centre[rows_tr], cam[rows_te], centre[rows_te])
    src = rows_tr[np.maximum(o, 0)]
    mq, mt, ok = mean_pose(q[rows_tr], t[rows_tr], cam[rows_tr], cam[rows_te])
    return {"pose oracle": (q[src], t[src], o >= 0, np.maximum(o, 0)),
            "mean pose": (mq, mt, ok, np.full(len(rows_te), -1))}


def _check_model_images(model_path: str | Path, meta: dict[str, Any], frames: pa.Table, rows_te: np.ndarray) -> None:
    """The split's name is not enough: a split made again, or another dataset, can put training images in test."""
    seen = meta.get("train_image_ids")
    if seen is None:
        raise LsiError(f"{model_path}: this model does not record its training images; train it again")
    ids = frames.column("image_id").to_numpy(zero_copy_only=False)
    test = set(ids[rows_te].tolist())
    leaked = [i for i in seen if i in test]
    if leaked:
        raise LsiError(f"{model_path}: {len(leaked)} of the split's test images were training images of this "
                       f"model (e.g. {leaked[0]!r}): the split changed since training; train again on it")
    known = set(ids.tolist())
    missing = sum(1 for i in seen if i not in known)
    if missing:
        raise LsiError(f"{model_path}: {missing} of its {len(seen)} training images are not in this dataset: "
                       "it was trained on another dataset")


def _nearest_to_estimate(t_tr: np.ndarray, t_est: np.ndarray) -> np.ndarray:
    """Per estimate, the training image nearest its position (the 'pair' a half-turn is listed with)."""
    if len(t_est) == 0:
        return np.zeros(0, np.int64)
    _, j = cKDTree(t_tr).query(np.nan_to_num(t_est, nan=0.0, posinf=0.0, neginf=0.0), k=1)
    return np.asarray(j, np.int64)


def structure_run(root: str | Path, split_name: str, cfg: TrainConfig,
                  backbone: Callable[[], torch.nn.Module] = load_backbone, workers: int = 0,
                  on_image: Callable[[int], None] | None = None, work_dir: str | Path | None = None,
                  intrinsics: dict[str, Any] | None = None, on_stage: Callable[[str], None] | None = None,
                  features: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, Any]:
    """The structure (sift) baseline of a split, retrieving with the backbone features of ``cfg`` (view 0,
    cached; or ``features``, the (train, test) ones a caller read already): ``localize.structure.
    structure_baseline``'s result. It uses no regressor, so it can run before the split's model exists."""
    from lsi_tools.localize.structure import structure_baseline

    root = Path(root)
    if features is None:
        common = (cfg.size, cfg.crop, cfg.seed, backbone, workers, on_image)
        features = (cached_features(root, split_name, ["train"], cfg.views, *common)[1],
                    cached_features(root, split_name, ["test"], 1, *common)[1])
    f_tr, f_te = features
    work = Path(work_dir) if work_dir else root / "cache" / "structure"
    return structure_baseline(root, split_name, work, query_global=f_te[:, 0], train_global=f_tr[:, 0],
                              intrinsics=intrinsics, seed=cfg.seed, on_progress=on_stage)


def evaluate(root: str | Path, split_name: str, model_path: str | Path,
             backbone: Callable[[], torch.nn.Module] = load_backbone, workers: int = 0,
             on_image: Callable[[int], None] | None = None, methods: Sequence[str] = METHODS,
             work_dir: str | Path | None = None, on_stage: Callable[[str], None] | None = None,
             intrinsics: dict[str, Any] | None = None, structure: dict[str, Any] | None = None) -> dict[str, Any]:
    """Metrics of the model and the baselines on the split's test images (a JSON-ready dict), with per-image
    errors (``per_image``), the regressor's error on its own training images (``train_methods``) and the
    half-turn cases (``half_turns``). ``methods`` picks among METHODS (the regressor always runs).
    ``structure``: the split's ``structure_run`` result made earlier (it needs no model), else it runs here."""
    from lsi_tools.core.metrics import pose_errors

    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise LsiError(f"unknown method(s) {', '.join(unknown)} (expected some of {', '.join(METHODS)})")
    root = Path(root)
    trained = load_model(model_path)
    meta = trained.meta
    if meta["split"] != split_name:
        raise LsiError(f"{model_path}: trained on split {meta['split']!r}; testing it on {split_name!r} could "
                       "count its training images as test images")
    cfg = evaluable_config(model_path, meta)
    ds = open_dataset(root)
    frames = ds.frames
    split_table, _ = open_split(ds, split_name)
    rows_tr = select_split(frames, split_table, ["train"])
    rows_te = select_split(frames, split_table, ["test"])
    if len(rows_te) == 0:
        raise LsiError(f"split {split_name!r} has no test images")
    _check_model_images(model_path, meta, frames, rows_te)
    common = (cfg.size, cfg.crop, cfg.seed, backbone, workers, on_image)
    _, f_tr = cached_features(root, split_name, ["train"], cfg.views, *common)  # first: it serves view 0 too
    _, f_te = cached_features(root, split_name, ["test"], 1, *common)
    q_gt, t_gt = pose_arrays(frames.take(pa.array(rows_te)))
    q_tr, t_tr = pose_arrays(frames.take(pa.array(rows_tr)))
    ids = frames.column("image_id").to_numpy(zero_copy_only=False)
    name = f"regressor ({cfg.model.head})"
    q_hat, t_hat = predict(trained.model, f_te[:, 0], meta["stats"])
    everyone = np.ones(len(rows_te), bool)
    estimates = {name: (q_hat, t_hat, everyone, _nearest_to_estimate(t_tr, t_hat))}
    if "retrieval" in methods:
        nn = retrieve(f_tr[:, 0], f_te[:, 0])
        estimates["retrieval"] = (q_tr[nn], t_tr[nn], everyone, nn)
    extra: dict[str, Any] = {}
    if "sift" in methods:
        if on_stage is not None:
            on_stage(STRUCTURE)
        work = Path(work_dir) if work_dir else root / "cache" / "structure"
        sb = structure if structure is not None else structure_run(
            root, split_name, cfg, work_dir=work, intrinsics=intrinsics, on_stage=on_stage, features=(f_tr, f_te))
        if not (np.array_equal(sb["rows_test"], rows_te) and np.array_equal(sb["rows_train"], rows_tr)):
            raise LsiError(f"split {split_name!r}: the structure baseline read other rows than the evaluation")
        sok = np.asarray(sb["ok"], bool)
        sq, st = np.nan_to_num(sb["q"]), np.nan_to_num(sb["t"])
        estimates[STRUCTURE] = (sq, st, sok, _nearest_to_estimate(t_tr, st))
        points = work / f"{split_name}-points.npz"  # the triangulated model, for a 3-D view or an export
        work.mkdir(parents=True, exist_ok=True)
        with atomic_file(points, overwrite=True) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, xyz=np.asarray(sb["points_xyz"], np.float64), rgb=np.asarray(sb["points_rgb"], np.uint8))
        info = {"n_points": int(len(sb["points_xyz"])), "points_file": str(points), "extractor": sb["extractor"],
                "counts": sb["counts"],
                "seconds": sb["seconds"], "n_inliers": np.asarray(sb["n_inliers"]).tolist()}
        extra["structure"] = info
    base = _baselines(frames, rows_tr, rows_te)
    estimates.update({k: v for k, v in base.items() if k.split()[-1] in methods or k.split()[0] in methods})
    dist_m, _ = cKDTree(t_tr).query(t_gt, k=1)
    out_methods, per_image, half = {}, {}, []
    for key, (q, t, ok, src) in estimates.items():
        pos, rot = pose_errors(np.where(ok[:, None], q, [1.0, 0, 0, 0]), np.where(ok[:, None], t, 0.0), q_gt, t_gt)
        out_methods[key] = summarise(pos, rot, ok)
        per_image[key] = {"position_m": _finite(pos, ok), "rotation_deg": _finite(rot, ok),
                          "q": [v if o else None for v, o in zip(q.tolist(), ok.tolist(), strict=True)],
                          "t": [v if o else None for v, o in zip(t.tolist(), ok.tolist(), strict=True)]}
        for i in np.flatnonzero(ok & (rot > HALF_TURN_DEG)).tolist():
            pair = ids[rows_tr[src[i]]] if src[i] >= 0 else None
            half.append({"method": key, "test_image": str(ids[rows_te[i]]), "pair_image": pair,
                         "rotation_deg": round(float(rot[i]), 2), "position_m": round(float(pos[i]), 3)})
    tq, tt = predict(trained.model, f_tr[:, 0], meta["stats"])
    train_pos, train_rot = pose_errors(tq, tt, q_tr, t_tr)
    return {"split": split_name, "model": str(model_path), "head": cfg.model.head, "n_test": int(len(rows_te)),
            "n_train": int(len(rows_tr)), "best_epoch": meta.get("best_epoch"),
            "refit_epochs": meta.get("refit_epochs"),
            "val": meta.get("val"), "val_mode": meta.get("val_mode"), "methods": out_methods,
            "train_methods": {name: summarise(train_pos, train_rot, np.ones(len(rows_tr), bool))},
            "per_image": {"image_id": [str(i) for i in ids[rows_te]],
                          "nearest_train_m": np.round(dist_m, 4).tolist(), "methods": per_image},
            "half_turns": half, **extra}


def evaluable_config(model_path: str | Path, meta: dict[str, Any]) -> TrainConfig:
    """The model's config, if its head reads the backbone's features (a library user may train a head on
    other features: it loads, but neither it nor a control trained like it can be evaluated here)."""
    cfg = TrainConfig.from_dict(meta["config"])
    if cfg.model.in_dim != FEATURE_DIM:
        raise LsiError(f"{model_path}: meta['config']['model']['in_dim']: expected {FEATURE_DIM} (the backbone's "
                       f"feature size), found {cfg.model.in_dim}")
    return cfg


def _finite(v: np.ndarray, ok: np.ndarray) -> list[float | None]:
    return [round(float(x), 4) if o else None for x, o in zip(v.tolist(), ok.tolist(), strict=True)]


def regressor_name(metrics: dict[str, Any]) -> str:
    return f"regressor ({metrics['head']})"
