"""SIFT keypoints of a dataset's images (pycolmap's CPU extractor), cached per image file, descriptor matching
and a small bag-of-words retrieval, both in numpy.

Choices the task left open (kept small for speed: the demo's images are 320x240 renders):
- extraction at the stored resolution (``first_octave`` 0, no upsampling: 3x faster than COLMAP's default -1)
  with a lower peak threshold (0.004 instead of 0.0067) so that the sparse-textured renders still give ~150
  keypoints, at most ``max_features`` per image;
- matching is mutual nearest neighbour with Lowe's ratio test (0.8) on the L2-normalised descriptors;
- retrieval, where the caller gives no global features, is a tf-idf bag of visual words: k-means (``words``
  centres, seeded) on the training images' descriptors only.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lsi_tools.core.atomic import atomic_file
from lsi_tools.core.errors import LsiError

SIFT_DEFAULTS: dict[str, Any] = {"extractor": "auto", "max_features": 1024, "first_octave": -1,
                                 "peak_threshold": 0.004}
EXTRACTORS = ("colmap", "opencv")
CACHE_VERSION = 1


@dataclass
class Features:
    """Keypoints (x, y in pixels, COLMAP's convention: pixel centres at +0.5) and unit descriptors, per image
    in the order asked for; image ``i`` owns rows ``offsets[i]:offsets[i + 1]``."""

    offsets: np.ndarray  # (n + 1,) int64
    xy: np.ndarray  # (M, 2) float32
    desc: np.ndarray  # (M, 128) uint8, as COLMAP stores them

    def __post_init__(self) -> None:
        d = self.desc.astype(np.float32)
        self.unit = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)

    def count(self, i: int) -> int:
        return int(self.offsets[i + 1] - self.offsets[i])

    def xy_of(self, i: int) -> np.ndarray:
        return self.xy[self.offsets[i]:self.offsets[i + 1]]

    def unit_of(self, i: int) -> np.ndarray:
        return self.unit[self.offsets[i]:self.offsets[i + 1]]


def _stamp(path: Path) -> tuple[int, int]:
    st = path.stat()
    return int(st.st_size), int(st.st_mtime_ns)


def _load_cache(cache: Path, key: str) -> dict[str, tuple[tuple[int, int], np.ndarray, np.ndarray]]:
    """name -> (stamp, xy, desc) of a cache written with the same options; {} when absent or foreign."""
    if not cache.is_file():
        return {}
    try:
        with np.load(cache, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return {}
            names, stamps, off = z["names"], z["stamps"], z["offsets"]
            xy, desc = z["xy"], z["desc"]
    except (OSError, ValueError, KeyError):  # a broken cache is rebuilt, not trusted
        return {}
    return {str(n): ((int(s[0]), int(s[1])), xy[off[i]:off[i + 1]], desc[off[i]:off[i + 1]])
            for i, (n, s) in enumerate(zip(names, stamps, strict=True))}


class _OpenCV:
    """OpenCV's SIFT (the ``[torch]`` extra brings it), 3x cheaper than pycolmap's CPU SIFT with the same
    upsampled first octave; keypoints moved to COLMAP's pixel convention (+0.5), descriptors as RootSIFT
    scaled to uint8 like COLMAP's."""

    def __init__(self, max_features: int, peak_threshold: float) -> None:
        import cv2

        cv2.setNumThreads(1)
        self.cv2 = cv2
        # OpenCV's contrast threshold is per octave layer count (3): its 0.04 is COLMAP's 0.0133 * 3
        self.sift = cv2.SIFT_create(nfeatures=max_features, contrastThreshold=3.0 * peak_threshold)  # type: ignore[attr-defined]

    def __call__(self, path: Path) -> tuple[np.ndarray, np.ndarray] | None:
        img = self.cv2.imread(str(path), self.cv2.IMREAD_GRAYSCALE) if path.is_file() else None  # no cv2 warning
        if img is None:
            return None
        kp, de = self.sift.detectAndCompute(img, None)
        if de is None or not len(kp):
            return np.zeros((0, 2), np.float32), np.zeros((0, 128), np.uint8)
        xy = np.array([k.pt for k in kp], dtype=np.float32) + 0.5
        d = np.sqrt(de / np.maximum(de.sum(axis=1, keepdims=True), 1e-12))
        return xy, np.clip(np.round(d * 512.0), 0, 255).astype(np.uint8)


class _Colmap:
    def __init__(self, max_features: int, first_octave: int, peak_threshold: float) -> None:
        import pycolmap

        opts = pycolmap.FeatureExtractionOptions()
        opts.sift.max_num_features = int(max_features)
        opts.sift.first_octave = int(first_octave)
        opts.sift.peak_threshold = float(peak_threshold)
        opts.num_threads = 1
        self.pycolmap = pycolmap
        self.ex = pycolmap.FeatureExtractor.create(opts, pycolmap.Device.cpu)

    def __call__(self, path: Path) -> tuple[np.ndarray, np.ndarray] | None:
        bitmap = self.pycolmap.Bitmap.read(str(path), False)
        if bitmap is None:
            return None
        kp, de = self.ex.extract(bitmap)
        xy = self.pycolmap.keypoints_to_matrix(kp)[:, :2].astype(np.float32)
        return xy, np.asarray(de.data, dtype=np.uint8).reshape(-1, 128)


def extract(root: Path, names: Sequence[str], cache: Path | None, *, extractor: str = "colmap",
            max_features: int = 1024, first_octave: int = -1, peak_threshold: float = 0.004
            ) -> tuple[Features, int]:
    """SIFT of ``root/<name>`` for each name; reuses ``cache`` entries made from the same file (size and
    modification time) with the same options, and rewrites the cache when anything was extracted.
    Returns the features and how many images were extracted (not read from the cache)."""
    import pycolmap

    if extractor not in EXTRACTORS:
        raise LsiError(f"unknown SIFT extractor {extractor!r}; expected one of {', '.join(EXTRACTORS)}")
    key = json.dumps({"v": CACHE_VERSION, "extractor": extractor, "max_features": max_features,
                      "first_octave": first_octave, "peak_threshold": peak_threshold,
                      "colmap": str(pycolmap.__version__)}, sort_keys=True)
    known = _load_cache(cache, key) if cache is not None else {}
    run: Any = None
    xys, descs, stamps, fresh = [], [], [], 0
    for name in names:
        path = root / name
        stamp = _stamp(path)
        hit = known.get(name)
        if hit is not None and hit[0] == stamp:
            xy, desc = hit[1], hit[2]
        else:
            if run is None:
                run = (_Colmap(max_features, first_octave, peak_threshold) if extractor == "colmap"
                       else _OpenCV(max_features, peak_threshold))
            got = run(path)
            if got is None:
                raise LsiError(f"{path}: not an image {extractor} can read (the structure baseline needs the "
                               "dataset's images)")
            xy, desc = got
            fresh += 1
        xys.append(xy)
        descs.append(desc)
        stamps.append(stamp)
    offsets = np.concatenate([[0], np.cumsum([len(x) for x in xys])]).astype(np.int64)
    feats = Features(offsets, np.concatenate(xys) if xys else np.zeros((0, 2), np.float32),
                     np.concatenate(descs) if descs else np.zeros((0, 128), np.uint8))
    if cache is not None and fresh:
        with atomic_file(cache) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, key=np.array(key), names=np.array(list(names), dtype=str),
                     stamps=np.array(stamps, dtype=np.int64).reshape(-1, 2), offsets=offsets,
                     xy=feats.xy, desc=feats.desc)
    return feats, fresh


def _match_block(sim: np.ndarray, max_ratio: float) -> np.ndarray:
    if sim.shape[0] < 2 or sim.shape[1] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    best_b = np.argmax(sim, axis=1)
    best_a = np.argmax(sim, axis=0)
    mutual = best_a[best_b] == np.arange(sim.shape[0])
    top2 = -np.partition(-sim, 1, axis=1)[:, :2]  # best and second best similarity per row of a
    d = np.sqrt(np.maximum(2.0 - 2.0 * top2, 0.0))
    ok = mutual & (d[:, 0] < max_ratio * d[:, 1])
    ia = np.flatnonzero(ok)
    return np.stack([ia, best_b[ia]], axis=1).astype(np.int64)


def match(a: np.ndarray, b: np.ndarray, max_ratio: float = 0.8) -> np.ndarray:
    """(K, 2) indices (into a, into b) of mutual nearest neighbours that pass the ratio test, for unit
    descriptors a (n, 128) and b (m, 128)."""
    return _match_block(a @ b.T, max_ratio)


def match_many(a: np.ndarray, bs: Sequence[np.ndarray], max_ratio: float = 0.8) -> list[np.ndarray]:
    """``match(a, b)`` for each b, the same matches, vectorised: the b's are padded with zero vectors to one
    length and compared with one matrix product. A padding vector has similarity 0 to everything, at most that
    of any real keypoint (SIFT descriptors are non-negative), so it is never a match; as a second best it can
    only make the ratio test stricter, and only for an image whose real keypoints are all orthogonal to a."""
    k = len(bs)
    if not k or len(a) < 2:
        return [np.zeros((0, 2), dtype=np.int64) for _ in bs]
    n, width = len(a), max(len(b) for b in bs)
    pad = np.zeros((k, max(width, 2), a.shape[1]), dtype=np.float32)
    for j, b in enumerate(bs):
        pad[j, :len(b)] = b
    width = pad.shape[1]
    sim = (a @ pad.reshape(k * width, -1).T).reshape(n, k, width)
    best_b = np.argmax(sim, axis=2)  # (n, k)
    rows, blocks = np.arange(n)[:, None], np.arange(k)[None, :]
    top1 = sim[rows, blocks, best_b]
    col_max = sim.max(axis=0)  # (k, width): a reduction over rows is fast; an argmax over them is not
    sim[rows, blocks, best_b] = -np.inf
    top2 = sim.max(axis=2)
    sim[rows, blocks, best_b] = top1
    d1 = np.sqrt(np.maximum(2.0 - 2.0 * top1, 0.0))
    d2 = np.sqrt(np.maximum(2.0 - 2.0 * top2, 0.0))
    sizes = np.array([len(b) for b in bs])
    ok = (d1 < max_ratio * d2) & (sizes[None, :] >= 2) & (best_b < sizes[None, :])
    # Mutual: row i must be argmax (the first row attaining the maximum) of its best column. Reaching the
    # column's maximum is checked for all; the first-row rule only for those candidates' columns.
    ok &= top1 >= col_max[blocks, best_b]
    ii, jj = np.nonzero(ok)
    if len(ii):
        first = np.argmax(sim[:, jj, best_b[ii, jj]], axis=0)
        ok[ii[first != ii], jj[first != ii]] = False
    return [np.stack([np.flatnonzero(ok[:, j]), best_b[ok[:, j], j]], axis=1).astype(np.int64) for j in range(k)]


def bow_vectors(feats: Features, images: np.ndarray, vocab_images: np.ndarray, words: int = 128,
                iterations: int = 8, seed: int = 0) -> np.ndarray:
    """(len(images), words) L2-normalised tf-idf histograms of visual words; the vocabulary and the idf
    weights come from ``vocab_images`` (training images) only."""
    rng = np.random.default_rng(seed)
    train = np.concatenate([feats.unit_of(int(i)) for i in vocab_images]) if len(vocab_images) else feats.unit[:0]
    if len(train) < words:
        words = max(1, len(train))
    sample = train[rng.choice(len(train), size=min(len(train), 20_000), replace=False)] if len(train) else train
    if not len(sample):
        return np.zeros((len(images), 1))
    centres = sample[rng.choice(len(sample), size=words, replace=False)]
    for _ in range(iterations):  # spherical k-means: assign by cosine, centres re-normalised
        lab = np.argmax(sample @ centres.T, axis=1)
        sums = np.zeros_like(centres)
        for w in np.unique(lab):
            sums[w] = sample[lab == w].sum(axis=0)
        norm = np.linalg.norm(sums, axis=1, keepdims=True)
        centres = np.where(norm > 0, sums / np.maximum(norm, 1e-12), centres)

    owner = np.repeat(np.arange(len(feats.offsets) - 1), np.diff(feats.offsets))
    word = np.concatenate([np.argmax(feats.unit[k:k + 50_000] @ centres.T, axis=1)
                           for k in range(0, len(feats.unit), 50_000)]) if len(feats.unit) else owner
    counts = np.bincount(owner * words + word, minlength=(len(feats.offsets) - 1) * words)
    counts = counts.reshape(-1, words).astype(np.float64)
    idf = np.log((len(vocab_images) + 1.0) / ((counts[vocab_images] > 0).sum(axis=0) + 1.0))
    h = counts[images] * idf
    return h / np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-12)


def top_k(query: np.ndarray, base: np.ndarray, k: int) -> np.ndarray:
    """(n_query, min(k, n_base)) indices of the most similar base rows by cosine similarity, best first."""
    q = np.asarray(query, dtype=np.float64)
    b = np.asarray(base, dtype=np.float64)
    q = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
    b = b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-12)
    sim = q @ b.T
    k = min(k, len(b))
    # stable order: by similarity, ties by index, so a result never depends on sort internals
    return np.lexsort((np.broadcast_to(np.arange(len(b)), sim.shape), -sim), axis=1)[:, :k]
