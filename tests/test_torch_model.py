"""The regressor heads, the loss, model files and retrieval, with hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from lsi_tools.core.errors import LsiError, OutputExistsError  # noqa: E402
from lsi_tools.torch.evaluate import retrieve  # noqa: E402
from lsi_tools.torch.model import ModelConfig, PoseLSTM, build_model, pose_loss  # noqa: E402
from lsi_tools.torch.train import (  # noqa: E402
    TrainConfig,
    TrainResult,
    denormalise,
    fit,
    load_model,
    normalise,
    predict,
    save_model,
)

TINY = ModelConfig(in_dim=16, fc=32, rows=4, cols=8, hidden=6, dropout=0.0)


@pytest.mark.parametrize("head", ["lstm", "linear"])
def test_head_shapes(head):
    m = build_model(ModelConfig(head=head, in_dim=16, fc=32, rows=4, cols=8, hidden=6))
    t, q = m(torch.randn(5, 16))
    assert t.shape == (5, 3) and q.shape == (5, 4)


def test_lstm_reads_the_grid_four_ways():
    m = PoseLSTM(TINY)
    # Rows are sequences of cols-wide vectors (up/down), columns of rows-high vectors (left/right).
    assert m.vertical.input_size == 8 and m.horizontal.input_size == 4
    assert m.vertical.bidirectional and m.horizontal.bidirectional
    assert m.head_t.in_features == 4 * 6
    # The default is the paper's: FC 2048 read as 32 x 64.
    d = ModelConfig()
    assert (d.fc, d.rows, d.cols) == (2048, 32, 64)
    with pytest.raises(ValueError, match="rows \\* cols"):
        PoseLSTM(ModelConfig(fc=100, rows=4, cols=8))


def test_loss_by_hand():
    t = torch.zeros(2, 3)
    q = torch.tensor([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    t_hat = torch.tensor([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])       # errors 5 and 0
    q_hat = torch.tensor([[2.0, 0, 0, 0], [0.0, 1.0, 0, 0]])        # unit: exact, then sqrt(2) away
    loss = pose_loss(t_hat, q_hat, t, q, beta=10.0)
    assert float(loss) == pytest.approx((5 + 0 + 10 * (0 + np.sqrt(2))) / 2, rel=1e-6)


def test_normalisation_round_trip():
    stats = {"t_mean": [1.0, 2.0, 3.0], "scale": 4.0}
    t = np.array([[5.0, 2.0, 3.0], [1.0, -2.0, 3.0]])
    assert normalise(t, stats).tolist() == [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    assert np.array_equal(denormalise(normalise(t, stats), stats), t)


def _toy(n, rng):
    t = np.zeros((n, 3))
    t[:, 0] = rng.uniform(0, 10, n)
    feats = np.cos(t[:, :1] * np.linspace(0.1, 1.5, 16)[None]).astype(np.float32)
    return feats, t


def test_fit_learns_and_selects_on_validation(tmp_path):
    rng = np.random.default_rng(0)
    f, t = _toy(160, rng)
    vf, vt = _toy(30, rng)
    q = np.tile([1.0, 0, 0, 0], (160, 1))
    stats = {"t_mean": t.mean(0).tolist(), "scale": float(np.sqrt(((t - t.mean(0)) ** 2).sum(1).mean()))}
    cfg = TrainConfig(model=TINY, epochs=20, batch_size=32, lr=1e-2, beta=1.0)
    model, hist = fit(f[:, None], q, t, vf, q[:30], vt, stats, cfg)
    meds = [h["val_median_position_m"] for h in hist["history"]]
    # Without a reference the score is metres + degrees / 10; the kept epoch is the one that minimises it.
    scores = [h["val_median_position_m"] + h["val_median_rotation_deg"] / 10 for h in hist["history"]]
    assert [h["val_score"] for h in hist["history"]] == pytest.approx(scores)
    assert hist["best_epoch"] == int(np.argmin(scores))
    assert hist["val"]["median_position_m"] == pytest.approx(meds[hist["best_epoch"]])
    # Mean-position guess: median |x - 5| for x uniform in [0, 10] is 2.5 m; learning beats it clearly.
    assert min(meds) < 1.0
    q_hat, t_hat = predict(model, vf, stats)
    assert q_hat.dtype == np.float64 and np.allclose(np.linalg.norm(q_hat, axis=1), 1.0)
    assert (q_hat[:, 0] >= 0).all()
    res = TrainResult(model, {"format": "lsi-pose-regressor/1", "config": cfg.to_dict(), "split": "s",
                              "stats": stats})
    path = save_model(tmp_path / "m.pt", res)
    with pytest.raises(OutputExistsError):
        save_model(path, res)
    again = load_model(path)
    assert np.array_equal(predict(again.model, vf, stats)[1], t_hat)
    assert TrainConfig.from_dict(again.meta["config"]) == cfg


def test_load_model_refuses_other_files(tmp_path):
    with pytest.raises(LsiError, match="no such model"):
        load_model(tmp_path / "none.pt")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(LsiError, match="not a model"):
        load_model(tmp_path / "junk.pt")
    torch.save({"meta": {"format": "other"}}, tmp_path / "other.pt")
    with pytest.raises(LsiError, match="expected a model of format"):
        load_model(tmp_path / "other.pt")


def test_retrieval_uses_cosine_not_distance():
    train = np.array([[1.0, 0.0], [0.0, 1.0], [5.0, 5.0]])
    query = np.array([[10.0, 1.0], [0.1, 5.0], [0.5, 0.5]])
    # [0.5, 0.5] is nearest to [1, 0]/[0, 1] in distance but points exactly like [5, 5].
    assert retrieve(train, query).tolist() == [0, 1, 2]
