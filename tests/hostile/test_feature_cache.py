"""A damaged feature cache (a NaN row from a bit flip or a hand edit, a foreign file) is derived data: those
images are computed again, never trained on. Before, a NaN row reached training and was reported as 'training
diverged ... try a smaller --lr', pointing at the wrong cause."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from test_torch_train import ColourBackbone, labels_every_fifth  # noqa: E402
from torch_fakes import image_dataset  # noqa: E402

from lsi_tools.torch.features import cached_features  # noqa: E402


class Counting(ColourBackbone):
    calls = 0

    def forward(self, x):  # type: ignore[no-untyped-def]
        Counting.calls += len(x)
        return super().forward(x)


def test_non_finite_cached_rows_are_computed_again(tmp_path):
    root = image_dataset(tmp_path, labels_every_fifth(10), h=8, w=8, spacing=0.25)
    ids, feats = cached_features(root, "s", ["train"], 1, 8, 8, 0, ColourBackbone)
    path = next((root / "cache" / "features").glob("*.npz"))
    with np.load(path) as z:
        saved_ids, saved = z["ids"], z["feats"].copy()
    saved[3, 0, 5] = np.nan
    saved[5] = np.inf
    np.savez(path, ids=saved_ids, feats=saved)
    Counting.calls = 0
    ids2, feats2 = cached_features(root, "s", ["train"], 1, 8, 8, 0, Counting)
    assert Counting.calls == 2  # exactly the two damaged rows, once each
    assert np.isfinite(feats2).all() and np.array_equal(feats2, feats) and list(ids2) == list(ids)


def test_a_cache_of_the_wrong_shape_is_computed_again(tmp_path):
    root = image_dataset(tmp_path, labels_every_fifth(10), h=8, w=8, spacing=0.25)
    ids, feats = cached_features(root, "s", ["train"], 1, 8, 8, 0, ColourBackbone)
    path = next((root / "cache" / "features").glob("*.npz"))
    np.savez(path, ids=np.array(["x"]), feats=np.zeros((1, 1280)))  # 2-D: not (N, views, 1280)
    Counting.calls = 0
    _, feats2 = cached_features(root, "s", ["train"], 1, 8, 8, 0, Counting)
    assert Counting.calls == len(ids) and np.array_equal(feats2, feats)
