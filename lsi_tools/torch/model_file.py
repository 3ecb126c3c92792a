"""A model file read as DATA: every key, type, range, tensor shape and value checked before any of it is used.

``torch.load(weights_only=True)`` already refuses pickled code, but what it returns is whatever the file says:
a missing ``config``, a head name nobody knows, a shape that does not match, NaN weights. Each is refused here
with one line naming the file and the key path, e.g. ``m.pt: state['head_t.weight']: expected shape (3, 64),
found (3, 3)``. The order: the file's size (limit ``model_bytes``) and its zip directory (every member stored
uncompressed, as torch writes them, so no member can expand past the file's size), then the load, then the
metadata, then the configuration (ranges below), then the weights against the state_dict of the model that
configuration builds (built on torch's ``meta`` device: shapes without memory).
"""

from __future__ import annotations

import math
import warnings
import zipfile
from pathlib import Path
from typing import Any

import torch

from lsi_tools.core.errors import LsiError
from lsi_tools.core.limits import limit, refusal
from lsi_tools.torch.fit import TrainConfig
from lsi_tools.torch.model import ModelConfig, build_model

HEADS = ("lstm", "linear")
MAX_MEMBERS = 10_000  # a model has a few dozen tensors; torch writes one zip member per storage


def _int(lo: int, hi: int) -> tuple[str, int, int]:
    return ("int", lo, hi)


def _float(lo: float, hi: float, lo_open: bool = False) -> tuple[str, float, float, bool]:
    return ("float", lo, hi, lo_open)


# key -> (kind, bounds...) or a tuple of allowed strings; a None default means the value may be None.
MODEL_RULES: dict[str, Any] = {
    "head": HEADS, "in_dim": _int(1, 1 << 16), "fc": _int(1, 1 << 16), "rows": _int(1, 1 << 16),
    "cols": _int(1, 1 << 16), "hidden": _int(1, 1 << 12), "dropout": ("float", 0.0, 1.0, False),
}
TRAIN_RULES: dict[str, Any] = {
    "epochs": _int(1, 100_000), "batch_size": _int(1, 65_536), "lr": _float(0.0, 10.0, True),
    "weight_decay": _float(0.0, 10.0), "beta": _float(0.0, 1e6), "val_fraction": _float(0.0, 1.0, True),
    "val_min_gap": _float(0.0, 1e9), "val_region_size": _float(0.0, 1e9, True),
    "val_mode": ("auto", "random", "spatial"), "refit": ("bool",), "patience": _int(0, 100_000),
    "schedule": ("cosine", "constant"), "views": _int(1, 64), "size": _int(4, 8192), "crop": _int(1, 8192),
    "seed": _int(0, 2**32 - 1), "workers": _int(0, 256), "threads": _int(1, 1024),
}
NULLABLE = {"val_min_gap", "val_region_size", "patience", "threads"}


def _refuse(path: Path, where: str, expected: str, found: Any) -> LsiError:
    shown = found if isinstance(found, str) else repr(found)
    return LsiError(f"{path}: {where}: expected {expected}, found {shown[:80]}")


def _kind(v: Any) -> str:
    return type(v).__name__


def _check_value(path: Path, where: str, rule: Any, v: Any) -> None:
    if rule == ("bool",):
        if not isinstance(v, bool):
            raise _refuse(path, where, "true or false", _kind(v))
        return
    if rule[0] == "int":
        if isinstance(v, bool) or not isinstance(v, int):
            raise _refuse(path, where, "an integer", _kind(v))
        if not rule[1] <= v <= rule[2]:
            raise _refuse(path, where, f"an integer between {rule[1]} and {rule[2]}", v)
        return
    if rule[0] == "float":
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise _refuse(path, where, "a number", _kind(v))
        lo, hi, lo_open = rule[1], rule[2], rule[3]
        if not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
            raise _refuse(path, where, f"a finite number in {'(' if lo_open else '['}{lo:g}, {hi:g}]", v)
        return
    if not isinstance(v, str) or v not in rule:
        raise _refuse(path, where, f"one of {', '.join(rule)}", v if isinstance(v, str) else _kind(v))


def _check_fields(path: Path, where: str, d: Any, rules: dict[str, Any], required: tuple[str, ...]) -> None:
    if not isinstance(d, dict):
        raise _refuse(path, where, "a mapping", _kind(d))
    for key in required:
        if key not in d:
            raise _refuse(path, f"{where}[{key!r}]", "a value", "none (missing)")
    for key, rule in rules.items():
        if key in d and not (d[key] is None and key in NULLABLE):
            _check_value(path, f"{where}[{key!r}]", rule, d[key])


def check_config(path: Path, d: Any) -> TrainConfig:
    """The TrainConfig a model's ``meta['config']`` describes, every value in its range (keys a newer lsi
    added take their defaults; keys lsi does not know are ignored)."""
    _check_fields(path, "meta['config']", d, TRAIN_RULES, ("model",))
    m = d["model"]
    _check_fields(path, "meta['config']['model']", m, MODEL_RULES, ("head",))
    cfg = TrainConfig.from_dict(d)
    mc = cfg.model
    if mc.head == "lstm" and mc.rows * mc.cols != mc.fc:
        raise _refuse(path, "meta['config']['model']", f"rows * cols = fc ({mc.fc})", f"{mc.rows} * {mc.cols}")
    if cfg.crop > cfg.size:
        raise _refuse(path, "meta['config']['crop']", f"at most the size ({cfg.size})", cfg.crop)
    return cfg


def _check_stats(path: Path, s: Any) -> None:
    if not isinstance(s, dict):
        raise _refuse(path, "meta['stats']", "a mapping", _kind(s))
    t = s.get("t_mean")
    if not isinstance(t, list | tuple) or len(t) != 3 or not all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in t):
        raise _refuse(path, "meta['stats']['t_mean']", "3 finite numbers", t if t is not None else "none")
    _check_value(path, "meta['stats']['scale']", _float(0.0, 1e12, True), s.get("scale"))


def _check_meta(path: Path, meta: Any, format_name: str) -> None:
    if not isinstance(meta, dict):
        raise _refuse(path, "meta", "a mapping", _kind(meta))
    if meta.get("format") != format_name:
        raise _refuse(path, "meta['format']", f"a model of format {format_name}", repr(meta.get("format")))
    split = meta.get("split")
    if not isinstance(split, str) or not split or len(split.encode("utf-8", "replace")) > 255:
        raise _refuse(path, "meta['split']", "a split name", split if split is not None else "none")
    ids = meta.get("train_image_ids")  # none: evaluate refuses it with its own reason
    if ids is not None and (not isinstance(ids, list) or not all(isinstance(i, str) for i in ids)):
        raise _refuse(path, "meta['train_image_ids']", "a list of image ids",
                      _kind(ids) if not isinstance(ids, list) else "a list holding other values")
    _check_stats(path, meta.get("stats"))
    for key, lo in (("best_epoch", 0), ("refit_epochs", 1)):  # copied into the metrics JSON
        if meta.get(key) is not None:
            _check_value(path, f"meta[{key!r}]", _int(lo, 100_000), meta[key])
    if meta.get("val_mode") is not None:
        _check_value(path, "meta['val_mode']", ("random", "spatial"), meta["val_mode"])
    if meta.get("val") is not None:
        _check_numbers(path, "meta['val']", meta["val"])


def _check_numbers(path: Path, where: str, doc: Any) -> None:
    """A small JSON-like tree (it is copied into the metrics JSON): finite numbers, strings, none; walked
    without recursion, at most 4 levels and 10,000 values."""
    stack, seen = [(where, doc, 0)], 0
    while stack:
        at, v, depth = stack.pop()
        seen += 1
        if depth > 4 or seen > 10_000:
            raise _refuse(path, at, "a small table of numbers", "a deeper or larger structure")
        if isinstance(v, dict):
            stack.extend((f"{at}[{k!r}]", x, depth + 1) for k, x in v.items())
        elif isinstance(v, list | tuple):
            stack.extend((f"{at}[{i}]", x, depth + 1) for i, x in enumerate(v))
        elif not (v is None or isinstance(v, str) or (isinstance(v, int | float) and math.isfinite(v))):
            raise _refuse(path, at, "a finite number or none", v if isinstance(v, float) else _kind(v))


def check_state(path: Path, state: Any, cfg: ModelConfig) -> None:
    """Same keys, dtypes and shapes as the state_dict of the model ``cfg`` builds, and every value finite."""
    if not isinstance(state, dict):
        raise _refuse(path, "state", "a mapping of tensors", _kind(state))
    with torch.device("meta"):
        want = build_model(cfg).state_dict()
    extra = sorted(str(k) for k in state if k not in want)
    if extra:
        raise _refuse(path, f"state[{extra[0]!r}]", f"only the {len(want)} tensors of a {cfg.head} head",
                      "a key it does not have")
    for key, ref in want.items():
        where = f"state[{key!r}]"
        if key not in state:
            raise _refuse(path, where, f"a tensor of shape {tuple(ref.shape)}", "none (missing)")
        t = state[key]
        if not isinstance(t, torch.Tensor) or t.layout != torch.strided:
            raise _refuse(path, where, "a dense tensor", _kind(t))
        if t.dtype != ref.dtype:
            raise _refuse(path, where, f"dtype {str(ref.dtype).removeprefix('torch.')}",
                          str(t.dtype).removeprefix("torch."))
        if tuple(t.shape) != tuple(ref.shape):
            raise _refuse(path, where, f"shape {tuple(ref.shape)}", str(tuple(t.shape)))
        if not bool(torch.isfinite(t).all()):
            raise _refuse(path, where, "finite values", "NaN or infinity")


def _check_archive(path: Path) -> None:
    size = path.stat().st_size
    if size > limit("model_bytes"):
        raise _refuse(path, "the file", f"a model of at most {limit('model_bytes'):,} bytes",
                      refusal("model_bytes", f"{size:,} bytes"))
    try:
        with zipfile.ZipFile(path) as z:
            members = z.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        raise LsiError(f"{path}: not a model written by 'lsi train' (not a torch zip archive: "
                       f"{type(e).__name__})") from None
    if len(members) > MAX_MEMBERS:
        raise _refuse(path, "the archive", f"at most {MAX_MEMBERS:,} members", f"{len(members):,}")
    for m in members:  # torch stores every member as is; a compressed one could expand without bound
        if m.compress_type != zipfile.ZIP_STORED or m.file_size > size:
            raise _refuse(path, f"member {m.filename[:60]!r}", "an uncompressed member inside the file's size",
                          f"{m.file_size:,} bytes, compression {m.compress_type}")


def read_model_file(path: str | Path, format_name: str) -> tuple[dict[str, Any], TrainConfig, dict[str, Any]]:
    """(meta, config, state_dict) of a model file, all checked (module doc); LsiError naming the key otherwise."""
    path = Path(path)
    if not path.is_file():
        raise LsiError(f"{path}: no such model file (make one with 'lsi train')")
    _check_archive(path)
    try:
        with warnings.catch_warnings():  # torch warns about foreign files; the error below says it once
            warnings.simplefilter("ignore")
            blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds for a file that is not one of its own
        raise LsiError(f"{path}: not a model written by 'lsi train' ({type(e).__name__})") from None
    if not isinstance(blob, dict) or "meta" not in blob:
        raise _refuse(path, "the top level", "a mapping with 'meta' and 'state_dict'",
                      _kind(blob) if not isinstance(blob, dict) else f"keys {sorted(map(str, blob))[:6]}")
    meta = blob["meta"]
    _check_meta(path, meta, format_name)
    if "state_dict" not in blob:
        raise _refuse(path, "the top level", "a mapping with 'meta' and 'state_dict'", "no 'state_dict'")
    if "config" not in meta:
        raise _refuse(path, "meta['config']", "a mapping", "none (missing)")
    cfg = check_config(path, meta["config"])
    check_state(path, blob["state_dict"], cfg.model)
    return meta, cfg, blob["state_dict"]
