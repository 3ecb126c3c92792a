"""The split verdict: the requested split evaluated beside a leaky control of the same dataset.

A regressor's error on one split says little by itself: 1.1x the mean pose could be a broken model or a
split that tests places training never saw. The control answers it: the same dataset split at random by
location with the same test share (test places interleaved with training ones). A model that is good on the
control and poor on the requested split shows that the requested split tests new places; poor on both is a
model (or data) problem. ``interpretation`` writes that reading as one line; ``report_section`` draws the
numbers: cumulative error curves per method, error against the distance to the nearest training image,
rotation against the 90 deg chance level of a random heading, and the half-turn cases.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.checked import open_dataset, open_split
from lsi_tools.core.errors import LsiError

MAX_HALF = 60        # half-turn cases listed in the page (all are in the JSON)
CHANCE_DEG = 90.0     # mean rotation error of a random heading about the vertical
LEAKY_MAX = 0.50      # regressor / mean pose at or below this: it learns the places training covers
CONTRAST_MIN = 3.0    # requested ratio at least this many times the control's: the split tests new places
COLOURS = {"regressor": "#1f77b4", "retrieval": "#ff7f0e", "structure": "#2ca02c", "pose": "#9467bd",
           "mean": "#7f7f7f"}


def control_name(split_name: str) -> str:
    return f"{split_name}-control"


def ensure_control(root: str | Path, split_name: str, name: str | None = None) -> str:
    """The control split's name, making ``splits/NAME.parquet`` (random by location, the requested split's
    test share and seed) when it does not exist; an existing one must be a random split of that share."""
    from lsi_tools.core.io import write_split
    from lsi_tools.split import random_split

    ds = open_dataset(root)
    _, info = open_split(ds, split_name)
    params = info.get("params", {})
    # The share the split asked for (what a user would give the control), else what it achieved.
    share = params.get("test_fraction") or info.get("achieved", {}).get("test_fraction_locations") or 0.2
    share = float(round(share, 3))
    name = name or control_name(split_name)
    if name == split_name:
        raise LsiError(f"the control split must differ from the split it controls ({name!r})")
    path = Path(root) / "splits" / f"{name}.parquet"
    if path.exists():
        _, cinfo = open_split(ds, name)
        cp = cinfo.get("params", {})
        if cp.get("mode") != "random" or abs(float(cp.get("test_fraction", -1)) - share) > 0.02:
            raise LsiError(f"{path}: a control must be a random split with test fraction {share:g}; this one is "
                           f"{cp.get('mode')!r} with {cp.get('test_fraction')!r} (name another with --control)")
        return name
    keep = bool(params.get("keep_ceiling", False))
    res = random_split(ds.frames, share, int(params.get("seed", 0)), keep_ceiling=keep)
    info = {**res.info, "params": {**res.info["params"], "control_of": split_name}}
    write_split(root, name, res.image_ids, res.labels, info, frames=ds.frames)
    return name


def evaluate_with_control(root: str | Path, split_name: str, model_path: str | Path, *,
                          control: str | None = None, use_control: bool = True, control_model: str | Path | None = None,
                          methods: tuple[str, ...] | None = None, overwrite: bool = False,
                          on_stage: Callable[[str], None] | None = None, background: bool | None = None,
                          **kw: Any) -> dict[str, Any]:
    """Evaluate ``split_name`` with its model, then (unless ``use_control`` is False) the control split with a
    model trained on it with the same configuration (made at ``control_model``, default beside the first
    model, unless that file exists). Backbone features are cached per image, so the control reuses them.

    With ``background`` (default: when this process may use two cores or more) the control's model trains in
    a worker process (``lsi_tools.torch.worker``, its refit in one more beside it) while the first split is
    evaluated (its SIFT baseline is the long part), after its features were computed here.
    Returns {"split", "control", "splits", "interpretation"}."""
    from lsi_tools.torch.evaluate import METHODS, STRUCTURE, evaluable_config, evaluate, structure_run
    from lsi_tools.torch.features import cached_features, load_backbone
    from lsi_tools.torch.train import load_model, parallel_default, save_model, train_regressor
    from lsi_tools.torch.worker import Child

    methods = methods or METHODS
    stage = on_stage or (lambda _s: None)
    cname, cpath, job = None, None, None
    if use_control:
        cname = ensure_control(root, split_name, control)
        cfg = evaluable_config(model_path, load_model(model_path).meta)
        cpath = Path(control_model) if control_model else Path(model_path).with_name(f"{cname}-{cfg.model.head}.pt")
        if overwrite or not cpath.exists():
            feats_kw = {k: v for k, v in kw.items() if k in ("backbone", "on_image")}
            stage(f"train {cname}")
            use_bg = background if background is not None else parallel_default()
            if use_bg:
                cached_features(root, cname, ["train"], cfg.views, cfg.size, cfg.crop, cfg.seed,
                                kw.get("backbone", load_backbone), kw.get("workers", 0), kw.get("on_image"))
                job = Child("lsi_tools.torch.verdict:train_job", f"training of {cname}", root=str(root),
                            split_name=cname, cfg=cfg.to_dict(), path=str(cpath), overwrite=overwrite)
            else:
                save_model(cpath, train_regressor(root, cname, cfg, **feats_kw), overwrite=overwrite)
    early = None
    try:
        stage(f"evaluate {split_name}")
        first = evaluate(root, split_name, model_path, methods=methods, on_stage=on_stage, **kw)
        if job is not None:
            if "sift" in methods and cname is not None:  # needs no model: done while the control's trains
                stage(f"{STRUCTURE} on {cname}")
                early = structure_run(root, cname, cfg, on_stage=on_stage, **kw)
            job.result()
    finally:
        if job is not None:
            job.close()  # on a failure here, the child sees its input close and stops, leaving nothing behind
    splits = {split_name: first}
    if cname is not None and cpath is not None:
        stage(f"evaluate {cname}")
        splits[cname] = evaluate(root, cname, cpath, methods=methods, on_stage=on_stage, structure=early, **kw)
    return {"split": split_name, "control": cname, "splits": splits,
            "interpretation": interpretation(first, splits.get(cname) if cname else None)}


def train_job(recv: Callable[[], Any], root: str, split_name: str, cfg: dict[str, Any], path: str,
              overwrite: bool) -> None:
    """Train and save a model (the control's, in a worker process: its features are cached already, so no
    backbone is loaded); it stops if the caller goes away."""
    from lsi_tools.torch.train import TrainConfig, save_model, train_regressor
    from lsi_tools.torch.worker import stop_when_input_closes

    stop_when_input_closes(recv)
    save_model(path, train_regressor(root, split_name, TrainConfig.from_dict(cfg)), overwrite=overwrite)


def ratio(metrics: dict[str, Any]) -> float | None:
    """Median position error of the regressor / that of the mean pose."""
    m = metrics["methods"]
    head, mean = m.get(f"regressor ({metrics['head']})", {}), m.get("mean pose", {})
    a, b = head.get("median_position_m"), mean.get("median_position_m")
    return float(a / b) if a is not None and b else None


def interpretation(split: dict[str, Any], control: dict[str, Any] | None) -> dict[str, Any]:
    """One line reading the regressor's ratio to the mean pose on the split against that on the control."""
    r = ratio(split)
    name = split["split"]
    if r is None:
        return {"level": "unknown", "line": f"on {name} the regressor or the mean pose has no error to compare"}
    if control is None:
        return {"level": "unknown", "ratio": r,
                "line": f"on {name} the regressor is {r:.2f}x the mean pose; no control split was evaluated"}
    c = ratio(control)
    if c is None:
        return {"level": "unknown", "ratio": r, "line": f"on {name} the regressor is {r:.2f}x the mean pose; "
                f"the control {control['split']} has no error to compare"}
    head = f"on {name} the regressor is {r:.2f}x the mean pose while on the control it is {c:.2f}x"
    if c > LEAKY_MAX:
        level, tail = "model", ("the regressor does not learn even interleaved places here, so its split verdict "
                                "is not informative (too little data, too few epochs, or a broken model)")
    elif r >= CONTRAST_MIN * c:
        level, tail = "new-places", f"{name} tests places the training set does not cover"
    elif r <= LEAKY_MAX:
        level, tail = "covered", f"{name} tests places the training set covers (it behaves like a leaky split)"
    else:
        level, tail = "partly", f"{name} is harder than the control but still partly covered by training"
    return {"level": level, "ratio": r, "control_ratio": c, "line": f"{head}: {tail}"}


def _colour(method: str) -> str:
    return COLOURS.get(method.split()[0], "#8c564b")


def _cdf(ax: Any, values: list[float | None], **kw: Any) -> None:
    v = np.sort(np.array([np.inf if x is None else x for x in values], float))
    if len(v):
        ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", **kw)


def _figures(result: dict[str, Any]) -> list[dict[str, Any]]:
    from lsi_tools.validate.report import figure_entry, new_figure
    from lsi_tools.validate.report import label as as_text

    main, control = result["splits"][result["split"]], result["splits"].get(result.get("control") or "")
    shown = [(main, "-")] + ([(control, "--")] if control else [])
    figs = []
    fig = new_figure(10.5, 3.8)
    axes = fig.subplots(1, 2)
    for metrics, style in shown:
        for name, errs in metrics["per_image"]["methods"].items():
            label = as_text(f"{name}, {metrics['split']}", 80)  # a split named '$$' is no mathtext
            _cdf(axes[0], errs["position_m"], color=_colour(name), ls=style, label=label)
            _cdf(axes[1], errs["rotation_deg"], color=_colour(name), ls=style, label=label)
    axes[0].set_xscale("log")
    axes[0].set_xlim(0.01, 100)
    axes[0].set_xlabel("position error (m, log)")
    axes[1].set_xlim(0, 180)
    axes[1].axvline(CHANCE_DEG, color="#444444", lw=1, ls=":")
    axes[1].text(CHANCE_DEG + 2, 0.03, "chance: random heading (90 deg)", fontsize=7, color="#444444")
    axes[1].set_xlabel("rotation error (deg)")
    for ax in axes:
        ax.set_ylabel("share of test images")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=6.5, loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    figs.append(figure_entry(fig, "Cumulative errors per method (solid: the split; dashed: its control). A curve "
                                  "that stays right of the 90 deg line guesses the heading no better than chance."))
    fig = new_figure(10.5, 3.6)
    axes = fig.subplots(1, len(shown), squeeze=False)[0]
    for ax, (metrics, _) in zip(axes, shown, strict=True):
        d = np.asarray(metrics["per_image"]["nearest_train_m"], float)
        for name, errs in metrics["per_image"]["methods"].items():
            if name in ("mean pose",):
                continue
            e = np.array([np.nan if x is None else x for x in errs["position_m"]], float)
            ax.scatter(d, np.maximum(e, 1e-3), s=9, alpha=0.6, color=_colour(name), label=name)
        ax.set_yscale("log")
        ax.set_xlabel("distance of the test image to the nearest training image (m)")
        ax.set_ylabel("position error (m, log)")
        ax.set_title(as_text(metrics["split"], 80), fontsize=9)
        ax.grid(alpha=0.3)
    axes[-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    figs.append(figure_entry(fig, "Test error against the distance to the nearest training image: methods that "
                                  "copy or interpolate training poses grow with it"))
    return figs


def _rows(metrics: dict[str, Any]) -> list[list[Any]]:
    def r(v: Any, nd: int) -> Any:
        return None if v is None else round(float(v), nd)

    rows = []
    for name, s in metrics["methods"].items():
        rows.append([metrics["split"], name, s["n"], r(s.get("placed_share"), 3), r(s["median_position_m"], 3),
                     r(s["median_rotation_deg"], 2),
                     r(s["median_rotation_deg"] / CHANCE_DEG if s["median_rotation_deg"] is not None else None, 2),
                     *(r(w["share"], 3) for w in s["within"])])
    for name, s in metrics.get("train_methods", {}).items():
        rows.append([metrics["split"], f"{name} on its training images", s["n"], 1.0, r(s["median_position_m"], 3),
                     r(s["median_rotation_deg"], 2), r(s["median_rotation_deg"] / CHANCE_DEG, 2),
                     *(r(w["share"], 3) for w in s["within"])])
    return rows


def report_section(result: dict[str, Any], split_name: str | None = None) -> dict[str, Any]:
    """The 'regressor' section of a split's validation report: every method on the split and its control,
    the interpretation line, the pictures and the half-turn cases. ``data.methods`` holds the methods of
    ``split_name`` (default: the requested split), so each split's report reads its own."""
    from lsi_tools.core.metrics import THRESHOLDS

    own = split_name or result["split"]
    splits = result["splits"]
    first = splits[own]
    cols = ["split", "method", "test images", "placed share", "median position (m)", "median rotation (deg)",
            "rotation / chance", *(f"within {p:g} m, {d:g} deg" for p, d in THRESHOLDS)]
    rows = [row for m in splits.values() for row in _rows(m)]
    counts = {m["split"]: {k: sum(1 for h in m["half_turns"] if h["method"] == k) for k in m["methods"]}
              for m in splits.values()}
    # Listed by image for the methods that look at images (the oracle and the mean pose copy a pose: their
    # half-turns are the trolley's two walking directions, counted but not listed); all are in the JSON.
    half = [h | {"split": m["split"]} for m in splits.values() for h in m["half_turns"]
            if h["method"] not in ("pose oracle", "mean pose")]
    by_method = "; ".join(f"{split}: " + ", ".join(f"{k} {v}" for k, v in c.items()) for split, c in counts.items())
    text = [result["interpretation"]["line"],
            f"{first['head'].upper()} regressor on frozen EfficientNet-Lite0 features; the epoch count was chosen on "
            f"a {first.get('val_mode') or 'spatial'} validation part of the training split (position and rotation), "
            "then the model was trained again on every training image for that many epochs.",
            "Retrieval copies the pose of the most similar training image (cosine of backbone features); "
            "structure (sift) matches SIFT features to points triangulated from the training images with their "
            "known poses; the oracle and mean pose use training poses only. Images a method cannot place count "
            "as infinitely wrong.",
            f"Half-turns (rotation error > 150 deg) per method: {by_method}. Those of the image methods are "
            f"listed below ({min(len(half), MAX_HALF)} of {len(half)}), each with the training image its estimate "
            "came from (retrieval) or lies nearest to; every case is in the JSON."]
    tables = [{"title": "Every method on the split and its control", "columns": cols, "rows": rows},
              {"title": "Half-turn cases (> 150 deg)", "columns": ["split", "method", "test image", "paired image",
                                                                    "rotation (deg)", "position (m)"],
               "rows": [[h["split"], h["method"], h["test_image"], h["pair_image"], h["rotation_deg"],
                         h["position_m"]] for h in half[:MAX_HALF]]}]
    data = {**first, "splits": {k: {kk: vv for kk, vv in v.items() if kk != "per_image"} for k, v in splits.items()},
            "interpretation": result["interpretation"], "half_turn_counts": counts}
    return {"id": "regressor", "title": "Split verdict: regressor and baselines on the split and a leaky control",
            "text": text, "tables": tables, "figures": _figures(result), "data": data}
