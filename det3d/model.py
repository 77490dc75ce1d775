"""The detector: VFE (mean or pointnet) -> sparse 3D encoder -> BEV neck -> CenterHead.

Voxelization, the (parameter-free) mean VFE and the pointnet VFE's decorated points run in the data pipeline
(:mod:`det3d.dataset`), so the model's input is a :class:`~det3d.structures.DetBatch` of voxel features and
coordinates (plus, for the pointnet VFE, the points and their voxel).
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
from det3d.vfe import build_vfe
from scenes.config import ConfigError
from scenes.structures import Boxes3D


class CenterPoint(nn.Module):
    def __init__(self, cfg: DetectorConfig):
        super().__init__()
        if cfg.points.channels is None:
            raise ConfigError("points.channels", "unresolved: build the model from a config resolved against its "
                                                 "input (det3d.dataset.input_config)")
        self.cfg = cfg
        self.vfe = build_vfe(cfg.points.channels, cfg.vfe)
        self.encoder = SparseEncoder(self.vfe.out_channels, cfg.voxel.grid_size, cfg.backbone)
        self.neck = BEVNeck(self.encoder.out_channels, cfg.neck)
        self.head = CenterHead(self.neck.out_channels, cfg.head)
        # PyTorch's default init everywhere: a kaiming-normal output conv would saturate the heatmap
        # logits at the start and swamp the -2.19 prior; the head sets that bias itself.

    def forward(self, features: torch.Tensor, coords: torch.Tensor, batch_size: int,
                point_features: torch.Tensor | None = None, point_voxel: torch.Tensor | None = None
                ) -> list[TaskPrediction]:
        """features [V, C], coords [V, 4] (batch, z, y, x) [, point_features [P, C + 6], point_voxel [P]]
        -> per-task predictions on [B, *, H, W]."""
        voxel_features = self.vfe(features, point_features, point_voxel)
        bev = self.encoder(voxel_features, coords, batch_size)        # [B, C_bev, H, W]
        return self.head(self.neck(bev))

    def loss(self, batch: DetBatch) -> dict[str, torch.Tensor]:
        return self.head.loss(self(*batch.inputs), batch.targets)

    @torch.no_grad()
    def predict(self, batch: DetBatch) -> list[Boxes3D]:
        """Boxes per sample in the LiDAR frame (eval mode expected)."""
        return decode_predictions(self(*batch.inputs), self.cfg)
