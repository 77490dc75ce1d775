"""The detector: mean-VFE voxel features -> sparse 3D encoder -> BEV neck -> CenterHead.

Voxelization and the (parameter-free) mean VFE run in the data pipeline (:mod:`det3d.dataset`), so the
model's input is a :class:`~det3d.structures.DetBatch` of voxel features and coordinates.
"""
from __future__ import annotations

import torch
from torch import nn

from det3d.backbone import SparseEncoder
from det3d.config import DetectorConfig
from det3d.decode import decode_predictions
from det3d.head import CenterHead
from det3d.neck import BEVNeck
from det3d.structures import DetBatch, TaskPrediction
from scenes.config import ConfigError
from scenes.structures import Boxes3D


class CenterPoint(nn.Module):
    def __init__(self, cfg: DetectorConfig):
        super().__init__()
        if cfg.points.channels is None:
            raise ConfigError("points.channels", "unresolved: build the model from a config resolved against its "
                                                 "input (det3d.dataset.input_config)")
        self.cfg = cfg
        self.encoder = SparseEncoder(cfg.points.channels, cfg.voxel.grid_size, cfg.backbone)
        self.neck = BEVNeck(self.encoder.out_channels, cfg.neck)
        self.head = CenterHead(self.neck.out_channels, cfg.head)
        # PyTorch's default init everywhere: a kaiming-normal output conv would saturate the heatmap
        # logits at the start and swamp the -2.19 prior; the head sets that bias itself.

    def forward(self, features: torch.Tensor, coords: torch.Tensor, batch_size: int) -> list[TaskPrediction]:
        """features [V, C], coords [V, 4] (batch, z, y, x) -> per-task predictions on [B, *, H, W]."""
        bev = self.encoder(features, coords, batch_size)             # [B, C_bev, H, W]
        return self.head(self.neck(bev))

    def loss(self, batch: DetBatch) -> dict[str, torch.Tensor]:
        preds = self(batch.features, batch.coords, batch.batch_size)
        return self.head.loss(preds, batch.targets)

    @torch.no_grad()
    def predict(self, batch: DetBatch) -> list[Boxes3D]:
        """Boxes per sample in the LiDAR frame (eval mode expected)."""
        return decode_predictions(self(batch.features, batch.coords, batch.batch_size), self.cfg)
