"""The reference pose regressors on top of frozen backbone features.

``PoseLSTM`` follows the structured-feature idea of Walch et al. (ICCV 2017, the TUM-LSI paper): a fully
connected layer to 2048 values, read as a 32x64 grid, summarised by four LSTMs that sweep the grid up,
down, left and right; their final states are concatenated and fed to one linear head for the position
and one for the quaternion. ``PoseNetLinear`` is the ablation without the LSTMs (PoseNet's regressor).
Both predict the position in normalised units (see ``train``) and an unnormalised quaternion.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn


@dataclass(frozen=True)
class ModelConfig:
    head: str = "lstm"      # 'lstm' (PoseLSTM-style) or 'linear' (PoseNet-style ablation)
    in_dim: int = 1280      # backbone feature size
    fc: int = 2048          # width of the first fully connected layer (= rows * cols for the LSTM)
    rows: int = 32          # grid the FC output is read as
    cols: int = 64
    hidden: int = 64        # hidden size of each of the four directional LSTMs (128 was no better
    #                         on the demo's control split and costs twice the time: benchmarks/RESULTS.md)
    dropout: float = 0.5

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class PoseLSTM(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if cfg.rows * cfg.cols != cfg.fc:
            raise ValueError(f"rows * cols ({cfg.rows} * {cfg.cols}) must equal fc ({cfg.fc})")
        self.cfg = cfg
        self.fc = nn.Sequential(nn.Linear(cfg.in_dim, cfg.fc), nn.ReLU())
        # One bidirectional LSTM over the rows = the 'down' and 'up' sweeps; one over the columns =
        # 'right' and 'left'. Each step sees a whole row (or column) of the grid.
        self.vertical = nn.LSTM(cfg.cols, cfg.hidden, batch_first=True, bidirectional=True)
        self.horizontal = nn.LSTM(cfg.rows, cfg.hidden, batch_first=True, bidirectional=True)
        self.drop = nn.Dropout(cfg.dropout)
        self.head_t = nn.Linear(4 * cfg.hidden, 3)
        self.head_q = nn.Linear(4 * cfg.hidden, 4)

    def forward(self, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        grid = self.fc(feats).view(-1, self.cfg.rows, self.cfg.cols)
        _, (h_v, _) = self.vertical(grid)                     # h_v: (2, B, hidden), both directions
        _, (h_h, _) = self.horizontal(grid.transpose(1, 2))
        z = torch.cat([h_v[0], h_v[1], h_h[0], h_h[1]], dim=1)
        z = self.drop(z)
        return self.head_t(z), self.head_q(z)


class PoseNetLinear(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.fc = nn.Sequential(nn.Linear(cfg.in_dim, cfg.fc), nn.ReLU(), nn.Dropout(cfg.dropout))
        self.head_t = nn.Linear(cfg.fc, 3)
        self.head_q = nn.Linear(cfg.fc, 4)

    def forward(self, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.fc(feats)
        return self.head_t(z), self.head_q(z)


def build_model(cfg: ModelConfig) -> nn.Module:
    if cfg.head == "lstm":
        return PoseLSTM(cfg)
    if cfg.head == "linear":
        return PoseNetLinear(cfg)
    raise ValueError(f"unknown head {cfg.head!r} (expected 'lstm' or 'linear')")


def pose_loss(t_pred: torch.Tensor, q_pred: torch.Tensor, t_true: torch.Tensor, q_true: torch.Tensor,
              beta: float) -> torch.Tensor:
    """Batch mean of ||t - t^|| + beta * min(||q - u||, ||q + u||) with u = q^ / ||q^|| (Euclidean norms).

    PoseNet's loss compares q with u directly, but q and -q are one rotation: targets are stored with
    w >= 0, so two views a few degrees apart across w = 0 get opposite targets, and a network fitting both
    averages them towards zero. Taking the nearer of the two signs makes the loss a function of the rotation.
    """
    q_unit = q_pred / q_pred.norm(dim=1, keepdim=True).clamp_min(1e-12)
    dq = torch.minimum((q_true - q_unit).norm(dim=1), (q_true + q_unit).norm(dim=1))
    return ((t_true - t_pred).norm(dim=1) + beta * dq).mean()
