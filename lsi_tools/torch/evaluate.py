"""Evaluating a trained regressor on the split's test images, beside three baselines in one table:

- **retrieval**: the training image whose backbone feature (centre crop) has the largest cosine
  similarity with the test image's, its pose copied (what regressors were shown to approximate);
- **pose oracle** and **mean pose**: the validation report's image-free baselines (``lsi_tools.split.leakage``).

Errors and summaries are the shared ones of ``lsi_tools.split.leakage`` (FORMATS.md, Evaluation conventions).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import torch

from lsi_tools.core.checked import open_dataset, open_split
from lsi_tools.core.errors import LsiError
from lsi_tools.core.schema import column_array, pose_arrays
from lsi_tools.torch.dataset import select_split
from lsi_tools.torch.features import cached_features, load_backbone
from lsi_tools.torch.train import TrainConfig, load_model, predict


def retrieve(train_feats: np.ndarray, query_feats: np.ndarray, chunk: int = 1024) -> np.ndarray:
    """Index of the training feature with the largest cosine similarity for each query feature."""
    def unit(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, np.float64)
        return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)

    a, b = unit(train_feats), unit(query_feats)
    out = np.empty(len(b), dtype=np.int64)
    for i in range(0, len(b), chunk):
        out[i:i + chunk] = np.argmax(b[i:i + chunk] @ a.T, axis=1)
    return out


def _baselines(frames: pa.Table, rows_tr: np.ndarray, rows_te: np.ndarray
               ) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per test image (q, t, has-a-value) of the pose oracle and the mean pose."""
    from lsi_tools.split import locations
    from lsi_tools.split.leakage import mean_pose, pose_oracle

    q, t = pose_arrays(frames)
    cam = column_array(frames, "camera_id")
    loc = locations(frames)
    centre = loc.centre[loc.row_loc]
    o = pose_oracle(cam[rows_tr], centre[rows_tr], cam[rows_te], centre[rows_te])
    src = rows_tr[np.maximum(o, 0)]
    mq, mt, ok = mean_pose(q[rows_tr], t[rows_tr], cam[rows_tr], cam[rows_te])
    return {"pose oracle": (q[src], t[src], o >= 0), "mean pose": (mq, mt, ok)}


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


def evaluate(root: str | Path, split_name: str, model_path: str | Path,
             backbone: Callable[[], torch.nn.Module] = load_backbone, workers: int = 0,
             on_image: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Metrics of the model and the baselines on the split's test images (a JSON-ready dict)."""
    from lsi_tools.core.metrics import pose_errors, summarise_errors

    root = Path(root)
    trained = load_model(model_path)
    meta = trained.meta
    if meta["split"] != split_name:
        raise LsiError(f"{model_path}: trained on split {meta['split']!r}; testing it on {split_name!r} could "
                       "count its training images as test images")
    cfg = TrainConfig.from_dict(meta["config"])
    ds = open_dataset(root)
    frames = ds.frames
    split_table, _ = open_split(ds, split_name)
    rows_tr = select_split(frames, split_table, ["train"])
    rows_te = select_split(frames, split_table, ["test"])
    if len(rows_te) == 0:
        raise LsiError(f"split {split_name!r} has no test images")
    _check_model_images(model_path, meta, frames, rows_te)
    common = (cfg.size, cfg.crop, cfg.seed, backbone, workers, on_image)
    _, f_te = cached_features(root, split_name, ["test"], 1, *common)
    _, f_tr = cached_features(root, split_name, ["train"], cfg.views, *common)
    q_gt, t_gt = pose_arrays(frames.take(pa.array(rows_te)))
    q_tr, t_tr = pose_arrays(frames.take(pa.array(rows_tr)))
    name = f"regressor ({cfg.model.head})"
    estimates = {name: (*predict(trained.model, f_te[:, 0], meta["stats"]), np.ones(len(rows_te), bool))}
    nn = retrieve(f_tr[:, 0], f_te[:, 0])
    estimates["retrieval"] = (q_tr[nn], t_tr[nn], np.ones(len(rows_te), bool))
    estimates.update(_baselines(frames, rows_tr, rows_te))
    methods = {}
    for key, (q, t, ok) in estimates.items():
        methods[key] = summarise_errors(*pose_errors(q[ok], t[ok], q_gt[ok], t_gt[ok]))
    return {"split": split_name, "model": str(model_path), "head": cfg.model.head, "n_test": int(len(rows_te)),
            "n_train": int(len(rows_tr)), "best_epoch": meta.get("best_epoch"), "val": meta.get("val"),
            "methods": methods}


def report_section(metrics: dict[str, Any]) -> dict[str, Any]:
    """The 'regressor' section of the validation report (same table layout as its baselines)."""
    from lsi_tools.split.leakage import BASELINE_COLUMNS, baseline_rows

    rows = [r for name, s in metrics["methods"].items() for r in baseline_rows(name, s)]
    head = metrics["methods"][f"regressor ({metrics['head']})"]
    mean = metrics["methods"]["mean pose"]
    ratio = (head["median_position_m"] / mean["median_position_m"]
             if head["median_position_m"] is not None and mean["median_position_m"] else None)
    text = [f"{metrics['head'].upper()} regressor on frozen EfficientNet-Lite0 features, {metrics['n_train']} "
            f"training and {metrics['n_test']} test images of split {metrics['split']!r}; the epoch was chosen on "
            "a validation part of the training split.",
            "Retrieval copies the pose of the training image with the most similar backbone feature (cosine)."]
    if ratio is not None:
        text.append(f"Median position error: {ratio:.2f} x that of the mean-pose baseline.")
    return {"id": "regressor", "title": "Pose regressor and baselines (test images)", "text": text,
            "tables": [{"title": "Regressor and baselines", "columns": ["method", *BASELINE_COLUMNS[1:]],
                        "rows": rows}],
            "figures": [], "data": metrics}
